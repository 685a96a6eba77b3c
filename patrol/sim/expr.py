"""The C expressions of flight plans (``cond``, ``until``, ``radius``...), compiled to Python closures.

Only what the simulator can evaluate is accepted: arithmetic, comparisons, ``&& || !``, numbers, the
names and functions the caller lists. Anything else is an :class:`ExprError` at compile time, so a
plan's unsupported condition is reported once when it is loaded rather than at every cycle.
"""

from __future__ import annotations

import ast
import operator
import re
from typing import Any
from collections.abc import Callable, Collection, Mapping

Env = tuple[Mapping[str, Callable[..., float]], Callable[[str], float]]
"""(functions by name, value of a name)."""


class ExprError(ValueError):
    """An expression the simulator cannot evaluate."""


_BIN = {ast.Add: operator.add, ast.Sub: operator.sub, ast.Mult: operator.mul, ast.Div: operator.truediv,
        ast.Mod: operator.mod}
_CMP = {ast.Gt: operator.gt, ast.GtE: operator.ge, ast.Lt: operator.lt, ast.LtE: operator.le, ast.Eq: operator.eq,
        ast.NotEq: operator.ne}


def to_python(text: str) -> str:
    """C operators to Python's: ``&&`` and, ``||`` or, ``!`` not (``!=`` stays)."""
    text = text.replace("&&", " and ").replace("||", " or ")
    return re.sub(r"!(?!=)", " not ", text).strip()


def compile_expr(text: str, functions: Collection[str], names: Collection[str]) -> Callable[[Env], Any]:
    """A closure ``f(env)`` evaluating the C expression ``text``."""
    try:
        tree = ast.parse(to_python(text), mode="eval").body
    except SyntaxError:
        raise ExprError(f"cannot parse {text!r}") from None

    def build(node) -> Callable[[Env], Any]:
        if isinstance(node, ast.Constant) and isinstance(node.value, (int, float)) and not isinstance(node.value, bool):
            value = float(node.value)
            return lambda env: value
        if isinstance(node, ast.Name):
            name = node.id
            if name not in names:
                raise ExprError(f"unknown name {name!r} in {text!r}")
            return lambda env: env[1](name)
        if isinstance(node, ast.Call) and isinstance(node.func, ast.Name) and not node.keywords:
            fname = node.func.id
            if fname not in functions:
                raise ExprError(f"unknown function {fname}() in {text!r}")
            args = [build(a) for a in node.args]
            return lambda env: env[0][fname](*(a(env) for a in args))
        if isinstance(node, ast.BinOp) and type(node.op) in _BIN:
            op, a, b = _BIN[type(node.op)], build(node.left), build(node.right)
            return lambda env: op(a(env), b(env))
        if isinstance(node, ast.UnaryOp):
            a = build(node.operand)
            if isinstance(node.op, ast.Not):
                return lambda env: not a(env)
            if isinstance(node.op, ast.USub):
                return lambda env: -a(env)
            if isinstance(node.op, ast.UAdd):
                return a
        if isinstance(node, ast.BoolOp):
            parts = [build(v) for v in node.values]
            if isinstance(node.op, ast.And):
                return lambda env: all(p(env) for p in parts)
            return lambda env: any(p(env) for p in parts)
        if isinstance(node, ast.Compare) and all(type(o) in _CMP for o in node.ops):
            first = build(node.left)
            rest = [(_CMP[type(o)], build(c)) for o, c in zip(node.ops, node.comparators)]

            def compare(env):
                left = first(env)
                for op, right in rest:
                    r = right(env)
                    if not op(left, r):
                        return False
                    left = r
                return True

            return compare
        raise ExprError(f"unsupported construct in {text!r}")

    return build(tree)

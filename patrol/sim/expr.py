"""The C expressions of flight plans (``cond``, ``until``, ``radius``...), compiled to Python closures.

Only what the simulator can evaluate is accepted: arithmetic, comparisons, ``&& || !``, numbers, the
names and functions the caller lists. Anything else is an :class:`ExprError` at compile time, so a
plan's unsupported condition is reported once when it is loaded rather than at every cycle; or, when
the caller gives ``unknown``, a name or function it does not list gets the constant ``unknown``
says (a payload routine the simulator cannot know, listed once by the caller).

The text is first read as Paparazzi's expression lexer reads it (sw/lib/ocaml/expr_lexer.mll): the
XML-safe operators ``@GT @LT @GEQ @LEQ @AND @OR @NOT @DEREF`` are ``> < >= <= && || ! ->``, a
``for`` variable ``$i`` is the generated ``_var_i``, and ``a->b`` or ``a.b`` is the field ``a.b``.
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


AT_OPERATORS = {"@GEQ": ">=", "@LEQ": "<=", "@GT": ">", "@LT": "<", "@AND": "&&", "@OR": "||", "@NOT": "!",
                "@DEREF": "->"}
"""Paparazzi's XML-safe spellings of C operators (the lexer's table)."""
_AT = re.compile("|".join(re.escape(k) for k in AT_OPERATORS))
Unknown = Callable[[str, str], float]
"""``unknown(kind, name) -> value``: the constant an unlisted ``"name"`` or ``"function"`` stands for."""


def for_variable(name: str) -> str:
    """The C variable a ``<for var="i">`` loop counts in (``$i`` in its expressions)."""
    return "_var_" + name.lstrip("$")


def to_python(text: str) -> str:
    """C operators to Python's: the ``@`` spellings first, ``&&`` and, ``||`` or, ``!`` not (``!=``
    stays), ``->`` a field, ``$i`` the for variable, ``TRUE``/``FALSE`` (any case) 1/0."""
    text = _AT.sub(lambda m: f" {AT_OPERATORS[m.group(0)]} ", text)
    text = text.replace("->", ".").replace("&&", " and ").replace("||", " or ")
    text = re.sub(r"\$(\w+)", lambda m: for_variable(m.group(1)), text)
    text = re.sub(r"\b(?:TRUE|true|True)\b", " 1 ", re.sub(r"\b(?:FALSE|false|False)\b", " 0 ", text))
    return re.sub(r"!(?!=)", " not ", text).strip()


def _dotted(node: ast.AST) -> str | None:
    """``a.b.c`` (or ``f().b``) as one name, the way a flight plan writes a field."""
    if isinstance(node, ast.Name):
        return node.id
    if isinstance(node, ast.Call) and isinstance(node.func, ast.Name) and not node.args:
        return node.func.id + "()"
    if isinstance(node, ast.Attribute):
        base = _dotted(node.value)
        return None if base is None else f"{base}.{node.attr}"
    return None


def compile_expr(text: str, functions: Collection[str], names: Collection[str],
                 unknown: Unknown | None = None) -> Callable[[Env], Any]:
    """A closure ``f(env)`` evaluating the C expression ``text``."""
    try:
        tree = ast.parse(to_python(text), mode="eval").body
    except SyntaxError:
        raise ExprError(f"cannot parse {text!r}") from None

    def constant(kind: str, name: str) -> Callable[[Env], Any]:
        if unknown is None:
            what = f"function {name}()" if kind == "function" else f"name {name!r}"
            raise ExprError(f"unknown {what} in {text!r}")
        value = float(unknown(kind, name))
        return lambda env: value

    def build(node) -> Callable[[Env], Any]:
        if isinstance(node, ast.Constant) and isinstance(node.value, (int, float)) and not isinstance(node.value, bool):
            value = float(node.value)
            return lambda env: value
        if isinstance(node, (ast.Name, ast.Attribute)):
            name = _dotted(node)
            if name is None:
                raise ExprError(f"unsupported construct in {text!r}")
            if name not in names:
                return constant("name", name)
            return lambda env: env[1](name)
        if isinstance(node, ast.Call) and isinstance(node.func, ast.Name) and not node.keywords:
            fname = node.func.id
            if fname not in functions:
                for arg in node.args:  # the arguments must still make sense
                    build(arg)
                return constant("function", fname)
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

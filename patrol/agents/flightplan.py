"""Paparazzi flight plans: block and waypoint ids by name, the stages of each block, and the
mission-specific copy of the patrol's own plan.

One reader serves the simulator (which flies the plan) and the environment agent (which moves its
waypoints and jumps to its blocks), so both number things as Paparazzi's generator does
(paparazzi-protocol.md section 4): waypoints from 1 in file order (0 is the generated dummy),
blocks from 0 in file order with a ``HOME`` safety block appended, stages from 0 in each block
(``eight``, ``oval`` and ``survey_rectangle`` take two numbers, the first being their init; a
``for`` three and a ``while`` two around its body: its test and the closing ``goto``).
An expanded plan (the generator's dump, blocks carrying ``no="..."``) is read as it stands.

Before numbering, the plan is preprocessed as Paparazzi's ``fp_proc.ml`` does: each ``<include>``
brings in its ``<procedure>`` file (found next to the plan): its waypoints, sectors, exceptions and
blocks are appended, the blocks renamed ``<include name>.<block>`` and every deroute inside to the
same prefix unless a ``<with from= to=>`` says where it goes instead, and the procedure's
``<param>`` names replaced in its expressions by the include's ``<arg>`` values (or their
``default_value``); then each ``<path wpts="A, B, C">`` becomes the stages ``go from=A wp=B
hmode=route``, ``go from=B wp=C hmode=route`` (one ``go wp=A`` for a single waypoint).
:func:`flat_stages` gives a block's stages as the generated code runs them (loops as tests and jumps).

Real plans of the 2000s carry raw ``&&``, ``<`` and ``>`` inside attribute values, which strict XML
rejects; the reader escapes them first, keeping line numbers. Whatever it cannot make sense of is a
:class:`FlightPlanError` naming the file, the line and the element.
"""

from __future__ import annotations

import math
import os
import re
import stat
import time
from functools import cached_property
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import TYPE_CHECKING
from collections.abc import Iterator, Mapping, Sequence
from xml.parsers import expat

from .geo import LocalFrame

if TYPE_CHECKING:
    from .mission import Mission

PATROL_PLAN = "patrol.xml"
HOME = "HOME"
MAX_PLAN_BYTES = 4_000_000
"""A flight plan larger than this is refused (the biggest competition plans are a few hundred kB)."""
MAX_READ_SECONDS = 2.0
"""Reading a flight plan that takes longer than this is given up."""


class FlightPlanError(ValueError):
    """A flight plan that cannot be read or interpreted; says where (file, line, element) and why."""

    def __init__(self, reason: str, path: str = "", line: int | None = None, element: str = ""):
        self.reason, self.path, self.line, self.element = reason, path, line, element
        where = ":".join(str(p) for p in (path, line) if p not in ("", None))
        super().__init__(" ".join(p for p in (where + ":" if where else "", f"<{element}>:" if element else "",
                                                reason) if p))


# ------------------------------------------------------------------------------------------------
# XML with line numbers, after escaping what old plans leave raw inside attribute values.

_ENTITY = re.compile(r"&(#[0-9]+|#x[0-9a-fA-F]+|[A-Za-z_][\w.-]*);")


def _escape_value(text: str) -> str:
    out, i = [], 0
    for m in _ENTITY.finditer(text):
        out.append(text[i:m.start()].replace("&", "&amp;").replace("<", "&lt;").replace(">", "&gt;"))
        out.append(m.group(0))
        i = m.end()
    out.append(text[i:].replace("&", "&amp;").replace("<", "&lt;").replace(">", "&gt;"))
    return "".join(out)


def escape_raw(text: str) -> str:
    """The same document with raw ``&``, ``<``, ``>`` escaped inside attribute values and in the
    C ``<header>``; newlines are kept, so line numbers still point at the original file."""
    out: list[str] = []
    i, n = 0, len(text)
    while i < n:
        if text.startswith("<!--", i):
            j = text.find("-->", i)
            j = n if j < 0 else j + 3
        elif text.startswith("<![CDATA[", i):
            j = text.find("]]>", i)
            j = n if j < 0 else j + 3
        elif text.startswith("<?", i) or text.startswith("<!", i):
            j = text.find(">", i)
            j = n if j < 0 else j + 1
        elif text[i] == "<":
            j, quote, start = i + 1, "", i
            parts = []
            while j < n and (quote or text[j] != ">"):
                if quote and text[j] == quote:
                    parts.append(_escape_value(text[start:j]) + quote)
                    start, quote = j + 1, ""
                elif not quote and text[j] in "\"'":
                    parts.append(text[start:j + 1])
                    start, quote = j + 1, text[j]
                j += 1
            parts.append(text[start:j + 1])
            out.append("".join(parts))
            i = j + 1
            if re.match(r"<header\b[^>]*[^/]>$|<header>$", out[-1]):
                end = text.find("</header>", i)
                end = n if end < 0 else end
                out.append(_escape_value(text[i:end]))
                i = end
            continue
        else:
            j = text.find("<", i)
            j = n if j < 0 else j
            out.append(_escape_value(text[i:j]))
            i = j
            continue
        out.append(text[i:j])
        i = j
    return "".join(out)


@dataclass
class Node:
    """An XML element with the line it starts on (``tag`` is ``#comment`` for a comment)."""

    tag: str
    attrs: dict[str, str]
    line: int
    children: list[Node] = field(default_factory=list)
    text: str = ""

    def elements(self) -> Iterator[Node]:
        return (c for c in self.children if c.tag != "#comment")

    def child(self, tag: str) -> Node | None:
        return next((c for c in self.children if c.tag == tag), None)


def parse_xml(text: str, path: str = "") -> Node:
    """The element tree of a document (raw ``&&``/``<``/``>`` in attributes accepted)."""
    parser = expat.ParserCreate()
    root: list[Node] = []
    stack: list[Node] = []

    def start(tag, attrs):
        node = Node(tag, dict(attrs), parser.CurrentLineNumber)
        (stack[-1].children if stack else root).append(node)
        stack.append(node)

    def end(tag):
        stack.pop()

    def chars(data):
        if stack:
            stack[-1].text += data

    def comment(data):
        if stack:
            stack[-1].children.append(Node("#comment", {}, parser.CurrentLineNumber, text=data))

    parser.StartElementHandler, parser.EndElementHandler = start, end
    parser.CharacterDataHandler, parser.CommentHandler = chars, comment
    try:
        parser.Parse(escape_raw(text), True)
    except expat.ExpatError as e:
        raise FlightPlanError(f"not well-formed XML: {expat.ErrorString(e.code)} (column {e.offset + 1})",
                              path, e.lineno) from None
    return root[0]


def _quote(value: str) -> str:
    return value.replace("&", "&amp;").replace("<", "&lt;").replace(">", "&gt;").replace('"', "&quot;")


def to_xml(node: Node, indent: str = "") -> str:
    """The element as strict XML text (what Paparazzi's generator and any XML parser accept)."""
    if node.tag == "#comment":
        return f"{indent}<!--{node.text}-->\n"
    attrs = "".join(f' {k}="{_quote(v)}"' for k, v in node.attrs.items())
    children = [c for c in node.children]
    text = node.text.strip()
    if not children and not text:
        return f"{indent}<{node.tag}{attrs}/>\n"
    if not children:
        return f"{indent}<{node.tag}{attrs}>{_quote(node.text)}</{node.tag}>\n"
    inner = "".join(to_xml(c, indent + "  ") for c in children)
    return f"{indent}<{node.tag}{attrs}>\n{inner}{indent}</{node.tag}>\n"


# ------------------------------------------------------------------------------------------------
# The plan as Paparazzi numbers it.


@dataclass(frozen=True)
class Waypoint:
    """A waypoint: its id (from 1), metres east/north of lat0/lon0 (UTM frame), altitude MSL."""

    id: int
    name: str
    x: float
    y: float
    alt: float
    line: int = 0


@dataclass(frozen=True)
class Stage:
    """One stage of a block: the element (``go``, ``circle``, ``eight``...) and its attributes as
    written (C expressions are left to whoever flies them); ``no`` is Paparazzi's stage number."""

    kind: str
    attrs: Mapping[str, str]
    no: int
    line: int = 0
    children: tuple[Stage, ...] = ()
    """The stages inside a ``while`` or ``for``."""
    target: int = -1
    """In :func:`flat_stages`: where a loop test (when the loop ends) or a ``goto`` jumps, an index
    into the flat list."""

    def get(self, name: str, default: str | None = None) -> str | None:
        return self.attrs.get(name, default)


@dataclass(frozen=True)
class PlanException:
    """``<exception cond=... deroute=...>``: jump to ``deroute`` when ``cond`` holds (C expression)."""

    cond: str
    deroute: str
    line: int = 0
    exec: str | None = None


@dataclass(frozen=True)
class Block:
    id: int
    name: str
    stages: tuple[Stage, ...]
    exceptions: tuple[PlanException, ...] = ()
    line: int = 0


@dataclass(frozen=True)
class Variable:
    """A flight-plan variable; ``setting`` when it has min/max/step, i.e. it can be set by DL_SETTING."""

    name: str
    init: str
    setting: bool
    line: int = 0
    min: float | None = None
    max: float | None = None


@dataclass(frozen=True)
class Sector:
    """``<sector name>``: the polygon of its corner waypoints (the generator's ``Inside<Name>(x, y)``)."""

    name: str
    corners: tuple[str, ...]
    line: int = 0


@dataclass(frozen=True)
class FlightPlan:
    name: str
    lat0: float
    lon0: float
    alt: float
    ground_alt: float
    security_height: float
    max_dist_from_home: float
    waypoints: tuple[Waypoint, ...]
    blocks: tuple[Block, ...]
    exceptions: tuple[PlanException, ...] = ()
    variables: tuple[Variable, ...] = ()
    path: str = ""
    sectors: tuple[Sector, ...] = ()

    @cached_property
    def frame(self) -> LocalFrame:
        """The plan's local frame, made once: the environment reads it for every waypoint report."""
        return LocalFrame(self.lat0, self.lon0)

    def waypoint(self, name: str) -> Waypoint:
        for w in self.waypoints:
            if w.name == name:
                return w
        raise KeyError(f"no waypoint {name!r} in flight plan {self.name!r}")

    def waypoint_id(self, name: str) -> int:
        return self.waypoint(name).id

    def block(self, name: str) -> Block:
        for b in self.blocks:
            if b.name == name:
                return b
        raise KeyError(f"no block {name!r} in flight plan {self.name!r}")

    def block_id(self, name: str) -> int:
        return self.block(name).id

    @property
    def settings(self) -> tuple[str, ...]:
        """The variables DL_SETTING can change, in index order."""
        return tuple(v.name for v in self.variables if v.setting)

    def setting_index(self, name: str) -> int:
        try:
            return self.settings.index(name)
        except ValueError:
            raise KeyError(f"no setting {name!r} in flight plan {self.name!r}") from None


_ROOT_NUMBERS = ("lat0", "lon0", "alt", "ground_alt", "security_height", "max_dist_from_home")
_TOP = {"header", "waypoints", "sectors", "variables", "modules", "includes", "exceptions", "blocks"}
_SIMPLE = {"return", "goto", "deroute", "exit_block", "follow", "call", "call_once", "home", "heading",
           "attitude", "manual", "go", "stay", "xyz", "set", "circle", "guided", "survey_rectangle_dynamic"}
_DOUBLE = {"survey_rectangle", "eight", "oval"}
_LOOPS = {"while", "for"}
_REQUIRED = {
    "go": ("wp",), "circle": ("wp", "radius"), "eight": ("center", "turn_around", "radius"),
    "oval": ("p1", "p2", "radius"), "survey_rectangle": ("wp1", "wp2", "grid"), "set": ("var", "value"),
    "call": ("fun",), "call_once": ("fun",), "deroute": ("block",), "stay": ("wp",), "attitude": ("roll",),
    "heading": ("course",), "follow": ("ac_id", "distance", "height"), "for": ("var", "from", "to"),
}
_WAYPOINT_ATTRS = {"go": ("wp", "from"), "circle": ("wp",), "eight": ("center", "turn_around"),
                   "oval": ("p1", "p2"), "survey_rectangle": ("wp1", "wp2"), "stay": ("wp",)}


def _number(node: Node, key: str, path: str, default: float | None = None) -> float:
    text = node.attrs.get(key)
    if text is None:
        if default is not None:
            return default
        raise FlightPlanError(f"missing attribute {key!r}", path, node.line, node.tag)
    try:
        value = float(text)
    except ValueError:
        raise FlightPlanError(f"{key}={text!r} is not a number", path, node.line, node.tag) from None
    if not math.isfinite(value):
        raise FlightPlanError(f"{key}={text!r} is not a finite number", path, node.line, node.tag)
    return value


def read_flight_plan(path: str | Path, within: Sequence[Path] | None = None, *, max_bytes: int = MAX_PLAN_BYTES,
                     timeout: float = MAX_READ_SECONDS) -> FlightPlan:
    """Read a Paparazzi flight plan file (or the generator's expanded dump).

    Only a regular file (no FIFO, device or directory), under one of the folders ``within`` when it
    is given (symbolic links followed, and refused when they lead out), at most ``max_bytes`` long
    and read in at most ``timeout`` s: anything else is a :class:`FlightPlanError` saying why, at once.
    """
    path = Path(path)
    return parse_flight_plan(_read_limited(path, within, max_bytes, timeout), str(path))


def _read_limited(path: Path, within: Sequence[Path] | None, max_bytes: int, timeout: float) -> str:
    try:
        real = path.resolve(strict=True)
    except (OSError, RuntimeError) as e:
        raise FlightPlanError(f"cannot read the flight plan: {getattr(e, 'strerror', None) or e}", str(path)) from None
    if within is not None and not any(real.is_relative_to(Path(d).resolve()) for d in within):
        raise FlightPlanError(f"{real} is outside the flight-plan folders ({', '.join(map(str, within))})", str(path))
    try:
        # Non-blocking and no link followed: a FIFO or a file swapped in meanwhile cannot hang us.
        fd = os.open(real, os.O_RDONLY | os.O_NONBLOCK | getattr(os, "O_NOFOLLOW", 0))
    except OSError as e:
        raise FlightPlanError(f"cannot read the flight plan: {e.strerror or e}", str(path)) from None
    try:
        info = os.fstat(fd)
        if not stat.S_ISREG(info.st_mode):
            raise FlightPlanError("not a regular file", str(path))
        if info.st_size > max_bytes:
            raise FlightPlanError(f"{info.st_size} bytes, more than the {max_bytes} allowed", str(path))
        deadline = time.monotonic() + timeout
        chunks, size = [], 0
        while chunk := os.read(fd, 65536):
            size += len(chunk)
            if size > max_bytes:
                raise FlightPlanError(f"more than the {max_bytes} bytes allowed", str(path))
            if time.monotonic() > deadline:
                raise FlightPlanError(f"not read within {timeout:g} s", str(path))
            chunks.append(chunk)
    except OSError as e:
        raise FlightPlanError(f"cannot read the flight plan: {e.strerror or e}", str(path)) from None
    finally:
        os.close(fd)
    return b"".join(chunks).decode("utf-8", errors="replace")


def parse_flight_plan(text: str, path: str = "") -> FlightPlan:
    """A :class:`FlightPlan` from XML text (``<include>`` files are looked for next to ``path``);
    :class:`FlightPlanError` for anything it cannot interpret."""
    root = parse_xml(text, path)
    if root.tag == "dump":  # gen_flight_plan -dump: <dump><flight_plan .../><stages/></dump>
        inner = root.child("flight_plan")
        if inner is None:
            raise FlightPlanError("a dump without a <flight_plan>", path, root.line, "dump")
        root = inner
    if root.tag != "flight_plan":
        raise FlightPlanError(f"the root element is <{root.tag}>, expected <flight_plan>", path, root.line, root.tag)
    numbers = {k: _number(root, k, path) for k in _ROOT_NUMBERS}
    try:
        frame = LocalFrame(numbers["lat0"], numbers["lon0"])
    except ValueError as e:
        raise FlightPlanError(str(e), path, root.line, "flight_plan") from None
    for node in root.elements():
        if node.tag not in _TOP:
            raise FlightPlanError("unknown element (expected one of " + ", ".join(sorted(_TOP)) + ")",
                                  path, node.line, node.tag)
    _process_includes(root, path)
    _process_paths(root, path)

    waypoints = _waypoints(root, path, frame, numbers)
    names = {w.name for w in waypoints}
    variables = _variables(root, path)
    blocks_node = root.child("blocks")
    if blocks_node is None or not any(True for _ in blocks_node.elements()):
        raise FlightPlanError("no <blocks>", path, root.line, "flight_plan")
    raw_blocks = [b for b in blocks_node.elements()]
    numbered = ["no" in b.attrs for b in raw_blocks]
    if any(numbered) and not all(numbered):
        b = raw_blocks[numbered.index(False)]
        raise FlightPlanError("some blocks carry no=\"...\" and this one does not", path, b.line, "block")
    blocks: list[Block] = []
    for i, b in enumerate(raw_blocks):
        if b.tag != "block":
            raise FlightPlanError("only <block> elements belong in <blocks>", path, b.line, b.tag)
        name = b.attrs.get("name")
        if not name:
            raise FlightPlanError("a block needs a name", path, b.line, "block")
        if any(x.name == name for x in blocks):
            raise FlightPlanError(f"block {name!r} defined twice", path, b.line, "block")
        block_id = int(_number(b, "no", path)) if all(numbered) else i
        if block_id != i:
            raise FlightPlanError(f"block {name!r} has no={block_id} but is number {i} in the file",
                                  path, b.line, "block")
        counter = [-1]
        stages, exceptions = [], []
        for s in b.elements():
            if s.tag == "exception":
                exceptions.append(_exception(s, path))
            else:
                stages.append(_stage(s, path, counter))
        blocks.append(Block(block_id, name, tuple(stages), tuple(exceptions), b.line))
    if not all(numbered):
        blocks.append(Block(len(blocks), HOME, (Stage("home", {}, 0),)))
    exc_node = root.child("exceptions")
    plan_exceptions = tuple(_exception(e, path) for e in exc_node.elements()) if exc_node is not None else ()

    block_names = {b.name for b in blocks}
    for exc in plan_exceptions + tuple(e for b in blocks for e in b.exceptions):
        if exc.deroute not in block_names:
            raise FlightPlanError(f"deroute to unknown block {exc.deroute!r}", path, exc.line, "exception")
    for block in blocks:
        for st in _walk(block.stages):
            if st.kind == "deroute" and st.attrs["block"] not in block_names:
                raise FlightPlanError(f"deroute to unknown block {st.attrs['block']!r}", path, st.line, "deroute")
            for key in _WAYPOINT_ATTRS.get(st.kind, ()):
                if key in st.attrs and st.attrs[key] not in names:
                    raise FlightPlanError(f"{key}={st.attrs[key]!r} is not a waypoint of the plan", path, st.line,
                                          st.kind)
    sectors = _sectors(root, path, names)
    return FlightPlan(name=root.attrs.get("name", ""), waypoints=waypoints, blocks=tuple(blocks),
                      exceptions=plan_exceptions, variables=variables, path=path, sectors=sectors, **numbers)


# ------------------------------------------------------------------------------------------------
# Paparazzi's preprocessing (sw/lib/ocaml/fp_proc.ml): includes, then paths.

_NOT_EXPRESSIONS = {"go": {"wp", "from", "hmode", "vmode"}, "circle": {"wp", "hmode", "vmode"},
                    "eight": {"center", "turn_around", "radius"}, "stay": {"wp", "vmode"},
                    "heading": {"vmode"}, "attitude": {"vmode"}, "return": {"reset_stage"},
                    "call": {"var"}, "call_once": {"var"}, "set": {"var"}, "deroute": {"block"},
                    "exception": {"deroute"}}
"""Per stage, the attributes fp_proc leaves as written (the others are expressions, params replaced)."""
_IDENT = re.compile(r"\$?[A-Za-z_]\w*")


def _substitute(text: str, env: Mapping[str, str]) -> str:
    """The expression with each identifier that is a param replaced by its value (fp_proc's
    ``subst_expression``: whole identifiers only, never inside a longer name or a number)."""
    if not env:
        return text
    return _IDENT.sub(lambda m: env.get(m.group(0), m.group(0)) if not _after_digit(text, m.start())
                      else m.group(0), text)


def _after_digit(text: str, i: int) -> bool:
    return i > 0 and (text[i - 1].isdigit() or text[i - 1] == ".")


def _process_includes(root: Node, path: str) -> None:
    """Replace ``<includes>`` by what the procedures bring, in file order."""
    includes = root.child("includes")
    if includes is None:
        return
    root.children.remove(includes)
    here = Path(path).parent if path else Path(".")
    for inc in includes.elements():
        if inc.tag != "include":
            raise FlightPlanError("only <include> elements belong in <includes>", path, inc.line, inc.tag)
        for key in ("name", "procedure"):
            if not inc.attrs.get(key):
                raise FlightPlanError(f"missing attribute {key!r}", path, inc.line, "include")
        file = _find_procedure(here, inc.attrs["procedure"])
        if file is None:
            raise FlightPlanError(f"procedure {inc.attrs['procedure']!r} found neither next to the plan nor in "
                                  "the flight plans' folder", path, inc.line, "include")
        try:
            text = file.read_text(encoding="utf-8", errors="replace")
        except OSError as e:
            raise FlightPlanError(f"cannot read procedure {str(file)!r}: {e.strerror or e}", path, inc.line,
                                  "include") from None
        proc = parse_xml(text, str(file))
        if proc.tag != "procedure":
            raise FlightPlanError(f"the root element is <{proc.tag}>, expected <procedure>", str(file), proc.line,
                                  proc.tag)
        prefix = inc.attrs["name"] + "."
        reroutes = {w.attrs.get("from", ""): w.attrs.get("to", "") for w in inc.elements() if w.tag == "with"}
        args = {a.attrs.get("name", ""): a.attrs.get("value", "") for a in inc.elements() if a.tag == "arg"}
        env: dict[str, str] = {}
        for p in proc.elements():
            if p.tag != "param":
                continue
            name = p.attrs.get("name", "")
            if name in args:
                env[name] = args[name]
            elif "default_value" in p.attrs:
                env[name] = p.attrs["default_value"]
            else:
                raise FlightPlanError(f"value required for param {name!r} of {inc.attrs['procedure']}",
                                      path, inc.line, "include")

        for tag in ("waypoints", "blocks", "modules", "exceptions", "sectors"):
            part = proc.child(tag)
            if part is None:
                continue
            new = [c for c in part.elements()]
            if tag == "blocks":
                new = [Node("block", {**b.attrs, "name": prefix + b.attrs.get("name", "")}, b.line,
                            [_transform(c, prefix, reroutes, env) for c in b.children], b.text) for b in new]
            elif tag == "exceptions":
                new = [_transform(e, prefix, reroutes, env) for e in new]
            mine = root.child(tag)
            if mine is None:
                mine = Node(tag, {}, part.line)
                _insert(root, mine)
            mine.children.extend(new)


def _transform(node: Node, prefix: str, reroutes: Mapping[str, str], env: Mapping[str, str]) -> Node:
    """A procedure's stage or exception as fp_proc.ml includes it: params replaced in its expressions,
    its deroutes prefixed (or rerouted by ``<with>``)."""
    keep = _NOT_EXPRESSIONS.get(node.tag, set())
    attrs = {k: (v if k.lower() in keep else _substitute(v, env)) for k, v in node.attrs.items()}
    key = {"exception": "deroute", "deroute": "block"}.get(node.tag)
    if key and key in attrs:
        attrs[key] = reroutes.get(attrs[key], prefix + attrs[key])
    return Node(node.tag, attrs, node.line, [_transform(c, prefix, reroutes, env) for c in node.children], node.text)


def _find_procedure(here: Path, name: str) -> Path | None:
    """Where Paparazzi finds a procedure: next to the plan, else in the flight plans' folder
    (conf/flight_plans; here the nearest folder above the plan that holds flight_plan.dtd)."""
    folders = [here] + [d for d in here.parents if (d / "flight_plan.dtd").is_file()][:1]
    return next((d / name for d in folders if (d / name).is_file()), None)


_ORDER = ("header", "waypoints", "sectors", "variables", "modules", "includes", "exceptions", "blocks")


def _insert(root: Node, node: Node) -> None:
    """Add a top element where the DTD puts it."""
    rank = _ORDER.index(node.tag)
    at = next((i for i, c in enumerate(root.children) if c.tag in _ORDER and _ORDER.index(c.tag) > rank),
              len(root.children))
    root.children.insert(at, node)


_PATH_SPLIT = re.compile(r"[ \t,]+")


def _process_paths(root: Node, path: str) -> None:
    """Each ``<path wpts=...>`` (in blocks and loops) becomes its ``go`` stages, its other
    attributes on each."""
    def expand(children: list[Node]) -> list[Node]:
        out: list[Node] = []
        for c in children:
            if c.tag == "path":
                wpts = [w for w in _PATH_SPLIT.split(c.attrs.get("wpts", "")) if w]
                if not wpts:
                    raise FlightPlanError("a path needs at least one waypoint in wpts", path, c.line, "path")
                rest = {k: v for k, v in c.attrs.items() if k != "wpts"}
                if len(wpts) == 1:
                    out.append(Node("go", {"wp": wpts[0], **rest}, c.line))
                for a, b in zip(wpts, wpts[1:]):
                    out.append(Node("go", {"from": a, "hmode": "route", "wp": b, **rest}, c.line))
            else:
                if c.tag in _LOOPS:
                    c.children = expand(c.children)
                out.append(c)
        return out

    blocks = root.child("blocks")
    for b in blocks.elements() if blocks is not None else ():
        b.children = expand(b.children)


def _sectors(root: Node, path: str, names: set[str]) -> tuple[Sector, ...]:
    node = root.child("sectors")
    out: list[Sector] = []
    for s in node.elements() if node is not None else ():
        if s.tag != "sector":
            continue  # <kml>: not simulated
        corners = tuple(c.attrs.get("name", "") for c in s.elements() if c.tag == "corner")
        for c in corners:
            if c not in names:
                raise FlightPlanError(f"corner {c!r} is not a waypoint of the plan", path, s.line, "sector")
        if len(corners) < 3:
            raise FlightPlanError("a sector needs at least three corners", path, s.line, "sector")
        out.append(Sector(s.attrs.get("name", ""), corners, s.line))
    return tuple(out)


def flat_stages(stages: tuple[Stage, ...]) -> tuple[Stage, ...]:
    """A block's stages as the generated C runs them (gen_flight_plan.ml ``print_stage``): a
    ``while`` is its test (``kind`` ``while``, ``target`` past the loop), its body and a ``goto``
    back to the test; a ``for`` is ``for_init`` (its stage number the one before), the test
    (``kind`` ``for``), the body and the ``goto``. Other stages are as they are."""
    out: list[Stage] = []

    def add(s: Stage) -> None:
        if s.kind not in _LOOPS:
            out.append(s)
            return
        if s.kind == "for":
            out.append(Stage("for_init", s.attrs, s.no - 1, s.line))
        test = len(out)
        out.append(s)
        last = s.no
        for c in s.children:
            add(c)
            last = max(last, out[-1].no)
        out.append(Stage("goto", {}, last + 1, s.line, target=test))
        out[test] = Stage(s.kind, s.attrs, s.no, s.line, s.children, target=len(out))

    for s in stages:
        add(s)
    return tuple(out)


def _walk(stages: tuple[Stage, ...]) -> Iterator[Stage]:
    for s in stages:
        yield s
        yield from _walk(s.children)


def _waypoints(root: Node, path: str, frame: LocalFrame, numbers: dict) -> tuple[Waypoint, ...]:
    node = root.child("waypoints")
    if node is None:
        raise FlightPlanError("no <waypoints>", path, root.line, "flight_plan")
    out: list[Waypoint] = []
    for i, w in enumerate(node.elements(), 1):
        if w.tag != "waypoint":
            raise FlightPlanError("only <waypoint> elements belong in <waypoints>", path, w.line, w.tag)
        name = w.attrs.get("name")
        if not name:
            raise FlightPlanError("a waypoint needs a name", path, w.line, "waypoint")
        if any(x.name == name for x in out):
            raise FlightPlanError(f"waypoint {name!r} defined twice", path, w.line, "waypoint")
        if "lat" in w.attrs or "lon" in w.attrs:
            x, y = frame.to_xy(_number(w, "lat", path), _number(w, "lon", path))
        else:
            x, y = _number(w, "x", path), _number(w, "y", path)
        if "alt" in w.attrs:
            alt = _number(w, "alt", path)
        elif "height" in w.attrs:
            alt = numbers["ground_alt"] + _number(w, "height", path)
        else:
            alt = numbers["alt"]
        out.append(Waypoint(i, name, x, y, alt, w.line))
    if not any(w.name == HOME for w in out):
        raise FlightPlanError("a waypoint named HOME is required", path, node.line, "waypoints")
    return tuple(out)


def _variables(root: Node, path: str) -> tuple[Variable, ...]:
    node = root.child("variables")
    if node is None:
        return ()
    out = []
    for v in node.elements():
        if v.tag == "abi_binding":
            continue
        if v.tag != "variable" or not v.attrs.get("var"):
            raise FlightPlanError("expected <variable var=...>", path, v.line, v.tag)
        setting = all(k in v.attrs for k in ("min", "max", "step"))
        bounds = [_number(v, k, path) if setting else None for k in ("min", "max")]
        out.append(Variable(v.attrs["var"], v.attrs.get("init", "0"), setting, v.line, *bounds))
    return tuple(out)


def _exception(node: Node, path: str) -> PlanException:
    if node.tag != "exception":
        raise FlightPlanError("only <exception> elements belong here", path, node.line, node.tag)
    for key in ("cond", "deroute"):
        if not node.attrs.get(key):
            raise FlightPlanError(f"missing attribute {key!r}", path, node.line, "exception")
    return PlanException(node.attrs["cond"], node.attrs["deroute"], node.line, node.attrs.get("exec"))


def _stage(node: Node, path: str, counter: list[int]) -> Stage:
    kind = node.tag
    if kind not in _SIMPLE | _DOUBLE | _LOOPS:
        raise FlightPlanError("unknown stage", path, node.line, kind)
    for key in _REQUIRED.get(kind, ()):
        if key not in node.attrs:
            raise FlightPlanError(f"missing attribute {key!r}", path, node.line, kind)
    if kind == "survey_rectangle" and node.attrs.get("orientation", "NS") not in ("NS", "WE"):
        raise FlightPlanError(f"orientation must be NS or WE, got {node.attrs['orientation']!r}", path, node.line, kind)
    attrs = {k: v for k, v in node.attrs.items() if k != "no"}
    if kind in _LOOPS:
        counter[0] += 2 if kind == "for" else 1
        no = counter[0]
        children = tuple(_stage(c, path, counter) for c in node.elements() if c.tag != "exception")
        counter[0] += 1
        return Stage(kind, attrs, no, node.line, children)
    counter[0] += 2 if kind in _DOUBLE else 1
    if any(True for _ in node.elements()):
        raise FlightPlanError("this stage takes no child elements", path, node.line, kind)
    return Stage(kind, attrs, counter[0], node.line)


# ------------------------------------------------------------------------------------------------
# The patrol's own plan, and its copy placed on a mission's field.


def patrol_plan_path() -> Path:
    """The patrol's flight plan shipped with the package (MAV07 field)."""
    return Path(str(resources.files("patrol.flight_plans").joinpath(PATROL_PLAN)))


def mission_flight_plan(mission: Mission, source: str | Path | None = None) -> str:
    """The text of ``source`` (default: the patrol's plan) placed on the mission's field: lat0/lon0,
    ground_alt, cruise altitude (``alt``) and HOME from the mission, every other waypoint moved with
    HOME so the plan keeps its shape."""
    source = Path(source) if source else patrol_plan_path()
    text = source.read_text(encoding="utf-8")
    parse_flight_plan(text, str(source))  # any problem is reported against the source file
    root = parse_xml(text, str(source))
    plan_root = root.child("flight_plan") if root.tag == "dump" else root
    assert plan_root is not None
    wps = plan_root.child("waypoints")
    assert wps is not None
    home = next(w for w in wps.elements() if w.attrs.get("name") == HOME)
    frame = LocalFrame(float(plan_root.attrs["lat0"]), float(plan_root.attrs["lon0"]))
    hx, hy = _node_xy(home, frame)
    dx, dy = mission.home.x - hx, mission.home.y - hy
    for w in wps.elements():
        x, y = _node_xy(w, frame)
        for k in ("lat", "lon"):
            w.attrs.pop(k, None)
        w.attrs["x"], w.attrs["y"] = f"{x + dx:.1f}", f"{y + dy:.1f}"
        if w is home:
            w.attrs["x"], w.attrs["y"] = f"{mission.home.x:.2f}", f"{mission.home.y:.2f}"
    plan_root.attrs.update(lat0=f"{mission.lat0:.7f}", lon0=f"{mission.lon0:.7f}",
                           ground_alt=f"{mission.ground_alt:g}", alt=f"{mission.ground_alt + mission.height:g}")
    title = (mission.name or "mission").replace("--", "-")
    header = f'<!DOCTYPE flight_plan SYSTEM "flight_plan.dtd">\n\n<!-- {title}: {source.name} placed on the ' \
             "mission's field by patrol -->\n"
    return header + to_xml(plan_root)


def write_flight_plan(mission: Mission, path: str | Path, source: str | Path | None = None) -> Path:
    """Write :func:`mission_flight_plan` to ``path`` (the file CONFIG names in a run)."""
    path = Path(path)
    path.write_text(mission_flight_plan(mission, source), encoding="utf-8")
    return path


def _node_xy(node: Node, frame: LocalFrame) -> tuple[float, float]:
    if "lat" in node.attrs and "lon" in node.attrs:
        return frame.to_xy(float(node.attrs["lat"]), float(node.attrs["lon"]))
    return float(node.attrs["x"]), float(node.attrs["y"])

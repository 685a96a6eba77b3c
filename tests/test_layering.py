"""The layers of docs/design.md, checked on every import of the package (module- and function-level).

- The simulator stands in for Paparazzi: under ``patrol/sim`` nothing but the shared kernel below is
  imported, so it never flies what the agents think rather than what the flight plan says.
- Nothing under ``patrol/agents`` imports what wires everything together (simulator, benchmarks,
  command line, launcher, runner, experiments, reports).
- No agent (environment, reactive, deliberative) imports another: they meet only on the bus.
- No import cycle, counting imports inside functions too.
"""

from __future__ import annotations

import ast
from pathlib import Path

import patrol

SIM_KERNEL = (
    "patrol.agents.mission", "patrol.agents.missionfile", "patrol.agents.geo",  # the mission and its files
    "patrol.agents.timing",  # the paths it flies (the planner's, design.md), a package's submodules too
    "patrol.agents.protocol", "patrol.agents.vocabulary",  # the messages it speaks
    "patrol.agents.flightplan",  # the flight plan it flies
    "patrol.agents.bus",  # the Ivy shell (patrol sim)
    "patrol.agents.core",  # the no-op hooks every shell calls, should the simulator's take them
    "patrol.stats",  # lag quantiles
    "patrol.args",  # patrol sim's argument types, UsageError and load
)
"""What the simulator may use. Not the planning problem and plans (``problem``, ``plan``) nor the
agents: the simulator judges the agents' plans by flying the flight plan, never by sharing their code."""
WIRING = ("patrol.sim", "patrol.bench", "patrol.cli", "patrol.args", "patrol.__main__", "patrol.launch",
          "patrol.runner", "patrol.experiment", "patrol.report")
"""What the agents must not import."""
AGENTS = ("patrol.agents.environment", "patrol.agents.reactive", "patrol.agents.deliberative")


def _within(name: str, prefixes: tuple[str, ...]) -> bool:
    return any(name == p or name.startswith(p + ".") for p in prefixes)


def modules(root: Path, package: str) -> dict[str, Path]:
    """Every module of the package under ``root`` (a package is its ``__init__``), by dotted name."""
    out = {}
    for path in sorted((root / package).rglob("*.py")):
        parts = path.relative_to(root).with_suffix("").parts
        out[".".join(parts[:-1] if parts[-1] == "__init__" else parts)] = path
    return out


def imports(root: Path, package: str) -> dict[str, set[tuple[str, int]]]:
    """For each module, the modules of the package it imports anywhere in it, with the line."""
    known = modules(root, package)
    graph: dict[str, set[tuple[str, int]]] = {}
    for name, path in known.items():
        here = name if path.name == "__init__.py" else name.rpartition(".")[0]
        found = graph.setdefault(name, set())
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"), str(path))):
            if isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                base = node.module or ""
                if node.level:
                    anchor = here.split(".")[: len(here.split(".")) - node.level + 1]
                    base = ".".join([*anchor, *([base] if base else [])])
                # ``from pkg import mod`` imports the module pkg.mod; ``from mod import name``, mod.
                targets = [f"{base}.{a.name}" if f"{base}.{a.name}" in known else base for a in node.names]
            else:
                continue
            for target in targets:
                while target and target not in known:  # ``import a.b.c`` of a package's name
                    target = target.rpartition(".")[0]
                if target and target != name:
                    found.add((target, node.lineno))
    return graph


def cycles(graph: dict[str, set[tuple[str, int]]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    out: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        for w, _ in graph.get(v, ()):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                out.append(sorted(component))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def violations(graph: dict[str, set[tuple[str, int]]]) -> list[str]:
    """Every import that breaks a rule of this module's docstring, and every cycle."""
    out = []
    for module, found in sorted(graph.items()):
        for target, line in sorted(found):
            where = f"{module}:{line} imports {target}"
            if _within(module, ("patrol.sim",)) and not _within(target, ("patrol.sim", *SIM_KERNEL)):
                out.append(f"{where}: the simulator uses only the shared kernel")
            if _within(module, ("patrol.agents",)) and _within(target, WIRING):
                out.append(f"{where}: the agents do not import what wires them together")
            for agent in AGENTS:
                if _within(module, AGENTS) and not _within(module, (agent,)) and _within(target, (agent,)):
                    out.append(f"{where}: one agent does not import another")
    out += [f"import cycle: {' -> '.join(c)}" for c in cycles(graph)]
    return out


def test_the_package_keeps_its_layers():
    root = Path(patrol.__file__).parent.parent
    graph = imports(root, "patrol")
    # It sees module-level and function-level imports of the real package.
    assert "patrol.agents.timing" in {t for t, _ in graph["patrol.sim.simulator"]}
    assert "patrol.sim.cli" in {t for t, _ in graph["patrol.cli"]}  # inside build_parser
    assert violations(graph) == []


def _tree(tmp_path: Path, files: dict[str, str]) -> Path:
    for name, text in files.items():
        path = tmp_path / name
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text)
    return tmp_path


CLEAN = {
    "patrol/__init__.py": "",
    "patrol/report.py": "import json\n",
    "patrol/stats.py": "",
    "patrol/agents/__init__.py": "",
    "patrol/agents/mission.py": "",
    "patrol/agents/reactive/__init__.py": "from .core import Reactive\n",
    "patrol/agents/reactive/core.py": "from ..mission import Mission\nclass Reactive: pass\n",
    "patrol/agents/deliberative/__init__.py": "",
    "patrol/agents/deliberative/solve.py": "from patrol.agents import mission\n",
    "patrol/sim/__init__.py": "",
    "patrol/sim/simulator.py": "from ..agents.mission import Mission\nfrom . import shell\nfrom .. import stats\n",
    "patrol/sim/shell.py": "def run():\n    from ..stats import quantiles\n",
}


def test_the_checker_passes_a_clean_tree_and_resolves_relative_imports(tmp_path):
    graph = imports(_tree(tmp_path, CLEAN), "patrol")
    assert {t for t, _ in graph["patrol.sim.simulator"]} == {"patrol.agents.mission", "patrol.sim.shell",
                                                             "patrol.stats"}
    assert {t for t, _ in graph["patrol.agents.reactive"]} == {"patrol.agents.reactive.core"}
    assert {t for t, _ in graph["patrol.agents.deliberative.solve"]} == {"patrol.agents.mission"}
    assert {t for t, _ in graph["patrol.sim.shell"]} == {"patrol.stats"}
    assert violations(graph) == []


def test_the_checker_finds_forbidden_imports_and_cycles(tmp_path):
    bad = dict(CLEAN)
    bad["patrol/sim/shell.py"] = "def run():\n    from ..report import make\n"  # sim -> not the kernel
    bad["patrol/agents/reactive/core.py"] = "import patrol.agents.deliberative.solve\n"  # agent -> agent
    bad["patrol/agents/mission.py"] = "def f():\n    from patrol.sim import simulator\n"  # agents -> sim
    bad["patrol/stats.py"] = "from .report import x\n"  # a cycle, through a function-level import
    bad["patrol/report.py"] = "def g():\n    from . import stats\n"
    found = violations(imports(_tree(tmp_path, bad), "patrol"))
    assert "patrol.sim.shell:2 imports patrol.report: the simulator uses only the shared kernel" in found
    assert ("patrol.agents.reactive.core:1 imports patrol.agents.deliberative.solve: one agent does not import "
            "another") in found
    assert "patrol.agents.mission:2 imports patrol.sim.simulator: the agents do not import what wires them together" \
        in found
    assert "import cycle: patrol.report -> patrol.stats" in found
    assert "import cycle: patrol.agents.mission -> patrol.sim.simulator" in found  # it imports the mission
    assert len(found) == 5, found

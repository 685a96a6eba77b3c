"""The ``patrol`` command line: one sub-command per job, user mistakes as exit code 2 with no traceback."""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

from .agents.mission import Mission, MissionError, default_mission, load_mission


class UsageError(Exception):
    """A mistake of the user's, reported in one clear message (exit code 2)."""


def _positive(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number of seconds, got {text!r}") from None
    if not math.isfinite(value) or value < 0:
        raise argparse.ArgumentTypeError(f"expected a number of seconds >= 0, got {text!r}")
    return value


def load(path: str | None) -> Mission:
    """The mission of a file, or the embedded default mission when no file is given."""
    if path is None or path == "default":
        return default_mission()
    return load_mission(path)


def _out(text: str) -> None:
    sys.stdout.write(text if text.endswith("\n") else text + "\n")
    sys.stdout.flush()


def cmd_generate(args) -> int:
    from .agents.mission import dumps_mission
    from .bench.instances import generate

    try:
        mission = generate(args.name, args.seed)
    except ValueError as e:
        raise UsageError(str(e)) from None
    text = dumps_mission(mission)
    if args.output:
        Path(args.output).write_text(text)
        print(f"wrote {args.output}: {len(mission.drones)} drones, {len(mission.targets)} targets", file=sys.stderr)
    else:
        _out(text)
    return 0


def cmd_solve(args) -> int:
    from .agents.deliberative import solve
    from .agents.plan import validate
    from .agents.problem import Problem
    from .tables import describe_mission, plan_table

    mission = load(args.mission)
    problem = Problem.initial(mission)
    progress = None
    if not args.quiet:
        print(describe_mission(mission), file=sys.stderr)

        def progress(plan, bound):
            print(f"  {plan.makespan:10.1f} s  (bound {bound:.1f} s)", file=sys.stderr, flush=True)

    try:
        result = solve(problem, method=args.method, time_limit=args.time_limit, on_improvement=progress,
                       seed=args.seed)
    except ValueError as e:
        raise UsageError(str(e)) from None
    if result.plan is not None:
        errors = validate(problem, result.plan)
        if errors:  # a solver bug: say so loudly rather than print a wrong plan
            print("patrol: internal error, the plan is invalid:\n  " + "\n  ".join(errors), file=sys.stderr)
            return 1
    if args.json:
        _out(json.dumps(result.to_json(), indent=2))
    else:
        _out(plan_table(result))
    return 0 if result.plan is not None else 1


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="patrol", description=__doc__.split("\n")[0] if __doc__ else None)
    parser.add_argument("--version", action="version", version=f"patrol {__import__('patrol').__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True

    p = sub.add_parser("generate", help="write a random mission MAV{M}-{N} of the paper's kind")
    p.add_argument("name", help="MAV{drones}-{targets}, e.g. MAV3-14")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("-o", "--output", help="mission file to write (default: standard output)")
    p.set_defaults(func=cmd_generate)

    p = sub.add_parser("solve", help="plan a mission before take-off and print the plan")
    p.add_argument("mission", nargs="?", help="mission file (TOML); default: the embedded default mission")
    p.add_argument("--method", choices=("greedy", "exact", "lns", "auto"), default="auto")
    p.add_argument("--time-limit", type=_positive, default=10.0, metavar="S", help="seconds (default 10)")
    p.add_argument("--seed", type=int, default=0, help="random seed of the LNS")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress on standard error")
    p.set_defaults(func=cmd_solve)

    from .bench.cli import add_bench_parser
    from .sim.cli import add_parsers as add_sim_parsers

    add_sim_parsers(sub)
    add_bench_parser(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return args.func(args)
    except MissionError as e:
        where = getattr(args, "mission", None) or "mission"
        print(f"patrol: error: bad mission {where}:", file=sys.stderr)
        for field, reason in e.problems:
            print(f"  {field}: {reason}" if field else f"  {reason}", file=sys.stderr)
        return 2
    except UsageError as e:
        print(f"patrol: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("patrol: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        return 0


if __name__ == "__main__":
    sys.exit(main())

"""``patrol bench ...``: the sub-commands that reproduce the paper's results and race OR-Tools."""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

from ..args import UsageError, load, output_file, seconds

CACHE_HELP = "JSON file of OR-Tools' makespans by instance and budget: read if there, else run and written"


def add_bench_parser(sub: argparse._SubParsersAction) -> None:  # noqa: SLF001 (argparse names no public type)
    bench = sub.add_parser("bench", help="benchmarks: table1, fig9, scale, mtsplib, fidelity, sim-lag, latency, "
                                         "uncertainty")
    bsub = bench.add_subparsers(dest="bench", metavar="BENCH")
    bsub.required = True

    p = bsub.add_parser("table1", help="the paper's Table 1 on generated MAV{2,3,4}-{08,12,14,16} (+ MAV4-20)")
    p.add_argument("--time-limit", type=seconds, default=10.0, metavar="S",
                   help="LNS budget per instance (default 10; the paper used 60)")
    p.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    p.add_argument("--instances", nargs="+", help="instead of the paper's rows and MAV4-20")
    p.add_argument("--jobs", type=int, default=2, help="processes (default 2)")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_table1)

    p = bsub.add_parser("fig9", help="the paper's Figure 9 (convergence on MAV3-14 and MAV4-16) as a PNG")
    p.add_argument("--time-limit", type=seconds, default=10.0, metavar="S", help="LNS budget (default 10)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--instances", nargs="+", default=["MAV3-14", "MAV4-16"])
    p.add_argument("-o", "--output", type=output_file, help="PNG to write (default bench-out/fig9.png)")
    p.add_argument("--jobs", type=int, default=2)
    p.set_defaults(func=cmd_fig9)

    p = bsub.add_parser("scale", help="5 x 50 and 10 x 100 against OR-Tools routing at the same budget")
    p.add_argument("--time-limit", type=seconds, default=30.0, metavar="S", help="per solver and instance (default 30)")
    p.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    p.add_argument("--jobs", type=int, default=2)
    p.add_argument("--json", action="store_true")
    p.add_argument("--ortools-cache", type=Path, metavar="FILE", help=CACHE_HELP)
    p.set_defaults(func=cmd_scale)

    p = bsub.add_parser("mtsplib", help="min-max mTSP instances (mTSPLib, m = 2, 3, 5, 7) against OR-Tools")
    p.add_argument("--time-limit", type=seconds, default=60.0, metavar="S", help="per solver and instance (default 60)")
    p.add_argument("--dir", type=Path, help="folder of .tsp files (default: shared/benchmarks/mtsplib)")
    p.add_argument("--only", nargs="+", help="instances to run, e.g. eil51 or eil51-m2")
    p.add_argument("--jobs", type=int, default=2)
    p.add_argument("--json", action="store_true")
    p.add_argument("--ortools-cache", type=Path, metavar="FILE", help=CACHE_HELP)
    p.set_defaults(func=cmd_mtsplib)

    p = bsub.add_parser("fidelity", help="a mission flown in the simulator: each take-off, leg, task and landing "
                                         "against the timing model")
    p.add_argument("--mission", help="a mission file, or a generated MAV{M}-{N} (default: the embedded default "
                                     "mission)")
    p.add_argument("--nav", choices=("model", "paparazzi"), default="paparazzi",
                   help="how the simulator navigates: Paparazzi's carrots (default) or the timing model's paths")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_fidelity)

    p = bsub.add_parser("sim-lag", help="20 aircraft at 20x over a real Ivy bus: how far the simulator falls behind")
    p.add_argument("--aircraft", type=int, default=20)
    p.add_argument("--speed", type=float, default=20.0)
    p.add_argument("--seconds", type=seconds, default=30.0, metavar="S", help="wall seconds to run (default 30)")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_sim_lag)

    _add_latency(bsub)
    _add_log_read(bsub)
    _add_flown_again(bsub)
    _add_real_flights(bsub)
    _add_uncertainty(bsub)


SHARED_FLIGHT = Path(__file__).resolve().parents[2].parent / "shared" / "data" / "paparazzi" / "logs" / \
    "14_07_20__18_46_01.data"


def _add_real_flights(bsub: argparse._SubParsersAction) -> None:  # noqa: SLF001
    p = bsub.add_parser("real-flights", help="laps and route segments of real Paparazzi flights against the timing "
                                             "model: real and predicted durations, error")
    p.add_argument("logs", nargs="*", metavar="LOG", default=[str(SHARED_FLIGHT)],
                   help="Paparazzi logs (.data or .log; default: the shared 2014 flight)")
    p.add_argument("--drone", metavar="TOML", help="a mission file whose drone (patrol calibrate) is the model's: its "
                                                   "circle factor and carrot, at each stretch's true airspeed and wind")
    p.add_argument("--since", type=float, default=float("-inf"), metavar="S", help="only stretches from this log time")
    p.add_argument("--until", type=float, default=float("inf"), metavar="S", help="only stretches up to this log time")
    p.add_argument("--messages", metavar="XML", help="for a .data without its .log: pprzlink's messages.xml")
    p.add_argument("--split", action="store_true", help="also calibrate on each half of the flight (by time) and "
                                                        "check on the other: the stand-in for another flight")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_real_flights)


def cmd_real_flights(args: argparse.Namespace) -> int:
    from ..agents.missionfile import load_mission
    from ..logs.flight import open_flight
    from ..logs.realflights import compare, cross_check, exclusion_notes, stretches, summary, table

    drone = None
    if args.drone:
        drones = load_mission(args.drone).drones
        drone = drones[0]
    out = sys.stderr if args.json else sys.stdout
    figures = []
    for log in args.logs:
        try:
            flight = open_flight(log, args.messages)
        except ValueError as e:
            raise UsageError(str(e)) from None
        rows = compare(stretches(flight, args.since, args.until), drone)
        if not rows:
            raise UsageError(f"{log}: no circle lap or route segment flown in AUTO2")
        print(f"{log}: " + ("model defaults at the pitot airspeed, in the ground's wind" if drone is None else
                            f"drone {drone.id} of {args.drone} at the true airspeed, in the wind triangle's wind"),
              file=out)
        print(table(rows), file=out)
        for note in exclusion_notes(flight, rows):
            print(f"  {note}", file=out)
        entry = {"log": str(log), **summary(rows), "rows": _rows(rows)}
        if args.split:
            try:
                middle, checks = cross_check(flight)
            except ValueError as e:
                raise UsageError(f"{log}: {e}") from None
            split: list[dict] = []
            entry["split"] = {"middle": round(middle, 1), "checks": split}
            for what, calibration, checked in checks:
                d = calibration.drone
                print(f"\n{what} (middle {middle:.0f} s): airspeed {d.airspeed:.2f} m/s, circle factor "
                      f"{d.circle_factor:.3f}, carrot {d.carrot:.2f} s", file=out)
                print(table(checked), file=out)
                split.append({"what": what, "airspeed": round(d.airspeed, 3),
                                                 "circle_factor": round(d.circle_factor, 4),
                                                 "carrot": round(d.carrot, 3), **summary(checked),
                                                 "rows": _rows(checked)})
        figures.append(entry)
    return _report({"real_flights": figures}, args.json)


def _rows(rows: list) -> list[dict]:
    """The real-flights rows as JSON: each stretch, its durations, error and exclusion."""
    return [{"kind": r.stretch.kind, "start": round(r.stretch.start, 3), "real": round(r.stretch.duration, 3),
             "predicted": round(r.predicted, 3), "error": round(r.error, 2), "excluded": r.stretch.excluded}
            for r in rows]


def _add_uncertainty(bsub: argparse._SubParsersAction) -> None:  # noqa: SLF001
    from ..agents.deliberative.robust import EVALUATIONS, FUTURES
    from .uncertainty import APPROACHES, LOSS_RATES, MISSIONS, PLANNING_TIME, PROBABILITIES

    p = bsub.add_parser("uncertainty", help="reactive, offline, optimistic and failure-aware online in sampled "
                                            "futures of failures (p 0..0.3) and losses (0, 1 an hour)")
    p.add_argument("--futures", type=int, default=200, help="futures per setting (default 200)")
    p.add_argument("--first", type=int, default=0, metavar="N",
                   help="number of the first future (default 0; 20 extends a run of 20 with new ones, and with "
                        "--flown the run's file: its futures and the new ones are reported together)")
    p.add_argument("--missions", nargs="+", default=list(MISSIONS), help="default, MAV{M}-{N} names (default: "
                                                                         f"{' '.join(MISSIONS)})")
    p.add_argument("--no-paper", action="store_true", help="leave out the paper's scenarios 2 and 5")
    p.add_argument("--failures", nargs="+", type=float, default=list(PROBABILITIES), metavar="P",
                   help=f"failure probabilities per attempt to fly, in [0, 1) (default "
                        f"{' '.join(map(str, PROBABILITIES))})")
    p.add_argument("--losses", nargs="+", type=float, default=list(LOSS_RATES), metavar="R",
                   help=f"drone loss rates per hour to fly, 0 or more (default {' '.join(map(str, LOSS_RATES))})")
    p.add_argument("--approaches", nargs="+", choices=APPROACHES, default=list(APPROACHES),
                   help="those to fly (default: all; a change to one needs only its flights again)")
    p.add_argument("--jobs", type=int, default=2, help="processes (default 2)")
    p.add_argument("--planning-time", type=seconds, default=PLANNING_TIME, metavar="S",
                   help=f"the optimistic planner's budget per request (default {PLANNING_TIME:g})")
    p.add_argument("--samples", type=int, default=FUTURES, metavar="N",
                   help=f"futures the failure-aware planner samples per request (default {FUTURES})")
    p.add_argument("--evaluations", type=int, default=EVALUATIONS, metavar="N",
                   help=f"plans the failure-aware planner judges per request at most (default {EVALUATIONS})")
    p.add_argument("--added", type=int, metavar="N",
                   help="instead: N futures of each mission with a target added at a random time, against the "
                        "optimum with it known at take-off")
    p.add_argument("-o", "--output", type=output_file, help="PNG to write (default bench-out/uncertainty.png)")
    p.add_argument("--flown", type=output_file, metavar="FILE",
                   help="JSON file to write every future's (makespan, undone) per setting and approach (with "
                        "--first N, the file of futures 0..N-1, extended)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=cmd_uncertainty)


def cmd_uncertainty(args: argparse.Namespace) -> int:
    from ..agents.deliberative.robust import Budget
    from .instances import parse_name
    from .uncertainty import (APPROACHES, added_table, extend, measure, measure_added, paired_table, plot, summaries,
                              table)

    if args.futures < 1:
        raise UsageError("--futures must be at least 1")
    if args.first < 0:
        raise UsageError("--first must be at least 0")
    for name in args.missions:
        if name != "default":
            try:
                parse_name(name)
            except ValueError as e:
                raise UsageError(str(e)) from None
    if not all(0.0 <= p < 1.0 for p in args.failures):
        raise UsageError("--failures: each probability must be in [0, 1)")
    if not all(0.0 <= r < math.inf for r in args.losses):
        raise UsageError("--losses: each rate must be 0 or more (and finite)")
    try:
        budget = Budget(args.samples, args.evaluations)
    except ValueError as e:
        raise UsageError(str(e)) from None
    if args.added is not None:
        if args.added < 1:
            raise UsageError("--added must be at least 1")
        figures = {}
        for name in args.missions:
            figures.update(measure_added(args.added, name, _jobs(args), planning_time=args.planning_time))
        if not args.json:
            print(added_table(figures))
        return _report(figures, args.json)
    earlier = None
    if args.flown and args.first > 0:  # a run extended: its file holds the futures before --first
        try:
            earlier = json.loads(args.flown.read_text())
        except (OSError, ValueError) as e:
            raise UsageError(f"--first {args.first} extends the run in {args.flown}, which cannot be read: "
                             f"{e}") from None
        if not isinstance(earlier, dict) or not all(isinstance(by, dict) for by in earlier.values()):
            raise UsageError(f"{args.flown}: not a file --flown wrote")
        counts = {len(results) for by in earlier.values() for results in by.values()}
        if counts != {args.first}:  # before flying anything
            raise UsageError(f"{args.flown}: the file holds {'/'.join(map(str, sorted(counts)))} futures per setting, "
                             f"so --first should be that, not {args.first}")
    flown: dict = {}
    figures = measure(args.futures, args.missions, _jobs(args), paper=not args.no_paper,
                      planning_time=args.planning_time, budget=budget, flown=flown, first=args.first,
                      approaches=[a for a in APPROACHES if a in args.approaches],
                      probabilities=sorted(set(args.failures)), loss_rates=sorted(set(args.losses)))
    if earlier is not None:
        try:
            flown = extend(earlier, flown, args.first)
        except ValueError as e:
            raise UsageError(f"{args.flown}: {e}") from None
        figures.update(summaries(flown))  # every future of the file, the new ones with them
    plot(figures, args.output or Path("bench-out/uncertainty.png"))
    if args.flown:
        args.flown.write_text(json.dumps(flown))
    if not args.json:
        print(table(figures))
        print(paired_table(figures, flown))
    return _report(figures, args.json)


def _add_latency(bsub) -> None:
    p = bsub.add_parser("latency", help="event-to-order latency with 20 drones over the real Ivy bus (or event to "
                                        "mission accepted over MAVLink)")
    p.add_argument("--drones", type=int, default=20, help="drones in the generated mission (default 20)")
    p.add_argument("--targets", type=int, default=60, help="targets in the generated mission (default 60)")
    p.add_argument("--speed", type=float, default=5.0, help="simulation speed (default 5)")
    p.add_argument("--mode", choices=("online", "offline", "reactive"), default="online",
                   help="how the reactive agent decides (default online)")
    p.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2], help="missions to fly (default 0 1 2)")
    p.add_argument("--link", choices=("paparazzi", "mavlink"), default="paparazzi",
                   help="paparazzi: event to order on the Ivy bus (default); mavlink: the aircraft over MAVLink, "
                        "event to the vehicle's MISSION_ACK of the order's upload")
    p.add_argument("--json", action="store_true", help="print the figures as JSON (the table goes to stderr)")
    p.set_defaults(func=cmd_latency)


def _add_log_read(bsub) -> None:
    p = bsub.add_parser("log-read", help="read a 100 MB Paparazzi .data (the shared logs, concatenated): lines/s")
    p.add_argument("--megabytes", type=float, default=100.0, help="size of each concatenated log (default 100)")
    p.add_argument("--data", default=str(Path(__file__).resolve().parents[2].parent / "shared" / "data"),
                   help="the shared data folder (default ../shared/data beside the repository)")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_log_read)


def _add_flown_again(bsub) -> None:
    p = bsub.add_parser("flown-again", help="a real Paparazzi flight (.log + .data) flown again in the simulator: "
                                            "laps, segments and track against the real ones")
    p.add_argument("log", nargs="?", help="the flight's .log or .data (default: the shared 2014 OpenUAS flight)")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_flown_again)


def cmd_flown_again(args: argparse.Namespace) -> int:
    from .flownagain import SHARED_LOG, bench_flown_again
    from .runs import find_shared

    path = args.log
    if path is None:
        shared = find_shared(*Path(SHARED_LOG).parent.parts)
        if shared is None:
            raise UsageError(f"no shared log found: give the .log (expected shared/{SHARED_LOG} beside the checkout)")
        path = Path(shared) / Path(SHARED_LOG).name
    try:
        figures = bench_flown_again(path, out=sys.stderr if args.json else sys.stdout)
    except ValueError as e:
        raise UsageError(str(e)) from None
    return _report({"flown_again": figures}, args.json)


def cmd_log_read(args: argparse.Namespace) -> int:
    from .logread import SOURCES, measure

    root = Path(args.data)
    missing = [s for s in SOURCES if not (root / s).is_file()]
    if missing or args.megabytes <= 0:
        raise UsageError(f"--megabytes > 0 and the shared logs under --data, please (missing: {missing})")
    figures = measure(root, args.megabytes)
    for f in figures:
        print(f"{f['log']}: {f['megabytes']} MB, {f['lines']} lines in {f['seconds']} s: {f['lines_per_s']} lines/s, "
              f"{f['mb_per_s']} MB/s; {f['messages']} messages, {f['gps_fixes']} GPS fixes, {f['unknown']} unknown, "
              f"{f['malformed']} malformed", file=sys.stderr if args.json else sys.stdout)
    return _report({"log_read": figures}, args.json)


def cmd_latency(args: argparse.Namespace) -> int:
    from .latency import measure

    if not 1 <= args.drones <= 50 or args.targets < 1 or args.speed <= 0:
        raise UsageError("--drones 1..50, --targets >= 1 and --speed > 0, please")
    out = sys.stderr if args.json else sys.stdout
    return _report(measure(args.drones, args.targets, args.speed, args.mode, tuple(args.seeds), out=out,
                           link=args.link), args.json)


def _jobs(args) -> int:

    if args.jobs < 1:
        raise UsageError("--jobs must be at least 1")
    return args.jobs


def _report(figures: dict, as_json: bool) -> int:
    if as_json:
        print(json.dumps(figures, indent=2))
    return 0


def cmd_table1(args: argparse.Namespace) -> int:
    from .instances import parse_name
    from .table1 import BEYOND, PAPER, table1

    names = args.instances or [*PAPER, *BEYOND]
    for n in names:
        try:
            parse_name(n)
        except ValueError as e:
            raise UsageError(str(e)) from None
    out = sys.stderr if args.json else sys.stdout
    return _report(table1(names, args.seeds, args.time_limit, _jobs(args), out=out), args.json)


def cmd_fig9(args: argparse.Namespace) -> int:
    from .instances import parse_name
    from .table1 import fig9

    for n in args.instances:
        try:
            parse_name(n)
        except ValueError as e:
            raise UsageError(str(e)) from None
    fig9(args.instances, args.seed, args.time_limit, args.output or Path("bench-out/fig9.png"), _jobs(args))
    return 0


def _cache(path: Path | None) -> Path | None:
    """The ``--ortools-cache`` file, checked before any solver runs."""
    from .scale import CacheError, load_cache

    if path is not None:
        try:
            load_cache(path)
        except CacheError as e:
            raise UsageError(str(e)) from None
    return path


def cmd_scale(args: argparse.Namespace) -> int:
    from .scale import scale_instances, versus

    out = sys.stderr if args.json else sys.stdout
    cache = _cache(args.ortools_cache)
    figures = versus(scale_instances(args.seeds), args.time_limit, _jobs(args), out=out, cache=cache)
    return _report(figures, args.json)


def cmd_mtsplib(args: argparse.Namespace) -> int:
    from .runs import find_shared
    from .scale import mtsplib_instances, versus

    folder = args.dir or find_shared("benchmarks", "mtsplib")
    if folder is None or not Path(folder).is_dir():
        raise UsageError("no mTSPLib folder found: pass --dir (expected shared/benchmarks/mtsplib beside the checkout)")
    try:
        instances = mtsplib_instances(Path(folder), only=set(args.only) if args.only else None)
    except (FileNotFoundError, ValueError) as e:
        raise UsageError(str(e)) from None
    if not instances:
        raise UsageError(f"no instance matches {' '.join(args.only)}")
    out = sys.stderr if args.json else sys.stdout
    figures = versus(instances, args.time_limit, _jobs(args), out=out, cache=_cache(args.ortools_cache))
    if args.json:
        figures = {k: {"patrol": v["patrol"], "ortools": v["ortools"]} for k, v in figures.items()}
    return _report(figures, args.json)


def cmd_fidelity(args: argparse.Namespace) -> int:
    from .fidelity import bench_fidelity

    from .instances import NAME

    mission = None
    if args.mission is not None and NAME.match(args.mission):
        from .instances import generate

        try:
            mission = generate(args.mission)
        except ValueError as e:
            raise UsageError(str(e)) from None
    elif args.mission is not None:
        mission = load(args.mission)
    return _report(bench_fidelity(out=sys.stderr if args.json else sys.stdout, nav=args.nav, mission=mission),
                   args.json)


def cmd_sim_lag(args: argparse.Namespace) -> int:
    from .simlag import bench_sim_lag

    if args.aircraft < 1 or args.aircraft > 255:
        raise UsageError("--aircraft must be in 1..255")
    if not args.speed > 0:
        raise UsageError("--speed must be positive")
    out = sys.stderr if args.json else sys.stdout
    return _report(bench_sim_lag(args.aircraft, args.speed, args.seconds, out=out), args.json)

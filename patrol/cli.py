"""The ``patrol`` command line: one sub-command per job, user mistakes as exit code 2 with no traceback."""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

from .agents.mission import MissionError
from .args import UsageError, add_signing, bus, key, load, output_file, seconds, speed, signing


MODE_HELP = ("how the reactive agent decides: online re-plans after every change (default), offline plans once "
             "before take-off and follows that plan while it can, reactive never plans")


def _out(text: str) -> None:
    sys.stdout.write(text if text.endswith("\n") else text + "\n")
    sys.stdout.flush()


def cmd_generate(args: argparse.Namespace) -> int:
    from .agents.missionfile import dumps_mission
    from .bench.instances import generate

    try:
        mission = generate(args.name, args.seed)
    except ValueError as e:
        raise UsageError(str(e)) from None
    text = dumps_mission(mission)
    if args.output:
        try:
            args.output.write_text(text)
        except OSError as e:
            raise UsageError(f"cannot write {args.output}: {e.strerror or e}") from None
        print(f"wrote {args.output}: {len(mission.drones)} drones, {len(mission.targets)} targets", file=sys.stderr)
    else:
        _out(text)
    return 0


def cmd_solve(args: argparse.Namespace) -> int:
    from .agents.deliberative import solve
    from .agents.deliberative.agent import no_plan_reason
    from .agents.plan import validate
    from .agents.problem import Problem
    from .agents.timing import time_table
    from .tables import describe_mission, plan_table

    mission = load(args.mission)
    problem = Problem.initial(mission)
    def progress(plan, bound):
        print(f"  {plan.makespan:10.1f} s  (bound {bound:.1f} s)", file=sys.stderr, flush=True)

    if not args.quiet:
        print(describe_mission(mission), file=sys.stderr)
    try:
        result = solve(problem, method=args.method, time_limit=args.time_limit,
                       on_improvement=None if args.quiet else progress, seed=args.seed)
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
    if result.plan is None:
        print(f"patrol: no plan: {no_plan_reason(time_table(problem), result)}", file=sys.stderr)
    return 0 if result.plan is not None else 1


def cmd_export(args: argparse.Namespace) -> int:
    from .export import export, read_plan

    mission = load(args.mission)
    try:
        written = export(read_plan(Path(args.plan), mission), mission, args.format, Path(args.output))
    except ValueError as e:
        raise UsageError(str(e)) from None
    print("wrote " + (", ".join(str(p) for p in written) or "nothing: no drone has a target"), file=sys.stderr)
    return 0


def _logging(verbose: bool) -> None:
    import logging

    logging.basicConfig(level=logging.INFO if verbose else logging.WARNING,
                        format="%(asctime)s %(name)s %(levelname)s %(message)s")


def _key(args: argparse.Namespace) -> bytes | None:
    """The key an agent was given, or None with a warning: unsigned, it trusts every peer on the bus."""
    if args.key is None:
        import logging

        logging.getLogger("patrol").warning("no --key: lines of ours are neither signed nor checked, any peer "
                                            "on the bus can act as a patrol agent")
    return args.key


def cmd_key(args: argparse.Namespace) -> int:
    from .agents.auth import KeyFileError, new_key

    try:
        path = new_key(Path(args.output), force=args.force)
    except KeyFileError as e:
        raise UsageError(str(e)) from None
    print(f"wrote {path} (readable by you only): give it to every agent with --key {path}", file=sys.stderr)
    return 0


def cmd_key_mavlink(args: argparse.Namespace) -> int:
    from .agents.auth import KeyFileError, mavlink_key, new_key

    try:
        path = new_key(Path(args.output), force=args.force, key=mavlink_key(args.passphrase))
    except KeyFileError as e:
        raise UsageError(str(e)) from None
    print(f"wrote {path} (readable by you only): give it to the vehicles and the environment with --mavlink-key "
          f"{path}; MAVProxy: signing key <passphrase>", file=sys.stderr)
    return 0


def cmd_environment(args: argparse.Namespace) -> int:
    from .agents.bus import default_bus
    from .agents.environment.main import serve
    from .agents.flightplan import patrol_plan_path

    _logging(True)
    # Default: the patrol's own plan's folder and the run folder (the mission file's, else here).
    folders = [Path(d) for d in args.flight_plans] if args.flight_plans else [
        patrol_plan_path().parent, Path(args.mission).resolve().parent if args.mission else Path.cwd()]
    mission = load(args.mission)
    try:
        serve(mission, args.bus or default_bus(), speed=args.speed, lost_after=args.lost_after,
              flight_plans=folders, journal=Path(args.journal) if args.journal else None, key=_key(args),
              link=args.link, endpoint=args.endpoint,
              mavlink_key=signing(args, "mavlink" in mission.links(args.link).values()))
    except ValueError as e:
        raise UsageError(str(e)) from None
    return 0


def cmd_reactive(args: argparse.Namespace) -> int:
    from .agents.bus import default_bus
    from .agents.reactive.journal import JournalError
    from .agents.reactive.main import serve

    _logging(True)
    try:
        serve(load(args.mission), args.bus or default_bus(), args.mode, Path(args.journal), speed=args.speed,
              key=_key(args))
    except JournalError as e:
        raise UsageError(str(e)) from None
    return 0


def cmd_deliberative(args: argparse.Namespace) -> int:
    from .agents.bus import default_bus
    from .agents.deliberative.main import serve

    _logging(True)
    serve(load(args.mission), args.bus or default_bus(), speed=args.speed, method=args.method,
          max_time=args.max_time, key=_key(args), planning=args.planning)
    return 0


def cmd_run(args: argparse.Namespace) -> int:
    import time as _time

    from .agents.bus import free_bus
    from .launch import ABORTED, BUS_TAKEN, BusInUse, Interrupted, LaunchError, exit_code, launch, stopped_by_signals
    from .report import ReportError, make_report
    from .sim.scenario import load_scenario

    mission = load(args.mission)
    try:
        scenario = load_scenario(args.scenario, mission)
    except ValueError as e:
        raise UsageError(str(e)) from None
    bus = args.bus or free_bus()
    stamp = _time.strftime("%Y%m%d-%H%M%S")
    run_dir = Path(args.out) if args.out else Path("runs") / f"{stamp}-{scenario.name}-{args.mode}"
    with stopped_by_signals():  # to the end: a signal during the report is an interruption too
        try:
            result = launch(mission, args.scenario, args.mode, args.speed, bus, run_dir, planning=args.planning,
                            link=args.link, nav=args.nav)
            try:
                table = make_report(run_dir).outcome.table()
            except (ReportError, ValueError) as e:  # the mission's outcome stands without its pictures
                print(f"patrol: no map or Gantt chart: {e}", file=sys.stderr)
                table = result.table()
        except Interrupted as e:
            print(f"patrol: interrupted ({e}); every process stopped, the journal is in {run_dir}", file=sys.stderr)
            return e.exit_code
        except BusInUse as e:
            print(f"patrol: error: {e}", file=sys.stderr)
            return BUS_TAKEN
        except LaunchError as e:
            print(f"patrol: error: {e}; every process stopped, the journal is in {run_dir}", file=sys.stderr)
            return ABORTED
        except (ValueError, OSError) as e:
            raise UsageError(str(e)) from None
    print()
    print(table)
    print(f"\nrun folder {run_dir}: journal.sqlite, map.png, gantt.png, agent logs")
    return exit_code(result)


def cmd_report(args: argparse.Namespace) -> int:
    from .report import ReportError, make_report

    source = Path(args.run_dir)
    if source.suffix in (".data", ".log", ".tlog") and not source.is_dir():
        from .logs.report import make_log_report

        try:
            log_report = make_log_report(source, args.output, args.messages, args.aircraft)
        except ValueError as e:
            raise UsageError(str(e)) from None
        print("wrote " + ", ".join(str(p) for p in log_report.pngs))
        return 0
    if args.output or args.messages or args.aircraft:
        raise UsageError("-o, --messages and --aircraft are for a Paparazzi log; a run folder's report goes into it")
    try:
        report = make_report(source)
    except ReportError as e:
        raise UsageError(str(e)) from None
    print(report.outcome.table())
    print(f"\nwrote {report.map_png} and {report.gantt_png}")
    return 0


def cmd_calibrate(args: argparse.Namespace) -> int:
    from .agents.missionfile import dumps_mission
    from .logs.flight import open_flight
    from .logs.realflights import calibrate, drone_mission, stretches

    try:
        flight = open_flight(args.log, args.messages, args.aircraft)
        found = stretches(flight, args.since, args.until)
        calibration = calibrate(flight, found)
        mission = drone_mission(flight, calibration)
    except ValueError as e:
        raise UsageError(str(e)) from None
    d = calibration.drone
    print(f"{flight.name or 'aircraft'} {flight.ac_id}: {calibration.laps} laps, {calibration.segments} segments")
    print(f"  true airspeed {d.airspeed:.2f} m/s (laps {min(calibration.true_airspeed):.1f}.."
          f"{max(calibration.true_airspeed):.1f}); the pitot reads {100 * (calibration.pitot_ratio - 1):+.1f} %")
    print(f"  circle factor {d.circle_factor:.3f}, carrot {d.carrot:.2f} s, climb {d.climb_rate:.2f} m/s, "
          f"descent {d.descent_rate:.2f} m/s, take-off {d.takeoff if d.takeoff is None else round(d.takeoff, 1)} s, "
          f"landing {d.landing if d.landing is None else round(d.landing, 1)} s, endurance {d.endurance:.0f} s "
          "(the flight's airborne time: a lower bound)")
    for note in calibration.notes:
        print(f"  note: {note}")
    Path(args.output).write_text(dumps_mission(mission), encoding="utf-8")
    print(f"wrote {args.output}")
    return 0


def cmd_experiment(args: argparse.Namespace) -> int:
    from .experiment import table2

    figures = table2(bus=args.bus, speed=args.speed, out_png=args.output or Path("bench-out/table2.png"),
                     out=sys.stderr if args.json else sys.stdout, nav=args.nav)
    if args.json:
        _out(json.dumps(figures, indent=2))
    return 0


PLANNING_HELP = ("optimistic: every attempt succeeds and every drone comes home (the paper's); robust: plans judged "
                 "on sampled futures of the failures and losses the reactive agent believes in (default optimistic)")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="patrol", description=__doc__.split("\n")[0] if __doc__ else None)
    parser.add_argument("--version", action="version", version=f"patrol {__import__('patrol').__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True

    p = sub.add_parser("generate", help="write a random mission MAV{M}-{N} of the paper's kind")
    p.add_argument("name", help="MAV{drones}-{targets}, e.g. MAV3-14")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("-o", "--output", type=output_file, help="mission file to write (default: standard output)")
    p.set_defaults(func=cmd_generate)

    p = sub.add_parser("solve", help="plan a mission before take-off and print the plan")
    p.add_argument("mission", nargs="?", help="mission file (TOML); default: the embedded default mission")
    p.add_argument("--method", choices=("greedy", "exact", "lns", "auto"), default="auto")
    p.add_argument("--time-limit", type=seconds, default=10.0, metavar="S", help="seconds (default 10)")
    p.add_argument("--seed", type=int, default=0, help="random seed of the LNS")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress on standard error")
    p.set_defaults(func=cmd_solve)

    p = sub.add_parser("export", help="a solved plan as each drone's mission file for a MAVLink ground station",
                       description="Write each drone's whole mission (take-off, its tasks in order, landing, each "
                                   "order as the MAVLink link uploads it) as a QGroundControl .plan or a QGC WPL 110 "
                                   ".waypoints file, one per drone with a target (docs/mavlink.md).")
    p.add_argument("plan", metavar="PLAN", help="the output of patrol solve --json, for the mission given")
    p.add_argument("--mission", help="the plan's mission file (default: the embedded default mission)")
    p.add_argument("--format", choices=("plan", "waypoints"), default="plan",
                   help="plan: QGroundControl's JSON .plan (default); waypoints: QGC WPL 110 text")
    p.add_argument("-o", "--output", required=True, metavar="DIR", help="the folder for the files (made if need be)")
    p.set_defaults(func=cmd_export)

    from .agents.deliberative.robust import PLANNINGS
    from .agents.reactive import MODES
    from .sim.aircraft import NAV_HELP, NAVS

    p = sub.add_parser("run", help="fly a mission: simulator and the three agents as processes on an Ivy bus",
                       description="Fly a mission in the simulator: the simulator and the environment, reactive and "
                                   "deliberative agents, each a process on one Ivy bus, with a scenario's "
                                   "failures, crashes, link losses and wind changes; then report the run (per-drone "
                                   "times, map and Gantt chart in the run folder). An agent or the simulator that "
                                   "dies is started again (at most 3 times each).",
                       epilog="exit codes: 0 every target done (drones lost or not); 3 targets left; 4 targets "
                              "left and every drone lost; 5 aborted (a process kept dying, or the patrol never "
                              "came down); 6 the bus already carries a patrol (nothing started); 2 a usage "
                              "error; 128 + the signal when interrupted: 130 SIGINT (Ctrl-C), 143 SIGTERM, "
                              "129 SIGHUP (every process stopped, the journal readable by patrol report).")
    p.add_argument("--mission", help="mission file (default: the embedded default mission)")
    p.add_argument("--scenario", default="scenario0", help="scenario file or name, scenario0..scenario5 (default 0)")
    p.add_argument("--mode", choices=MODES, default="online", help=MODE_HELP)
    p.add_argument("--speed", type=speed, default=20.0, help="simulation speed factor (default 20, at most 100)")
    p.add_argument("-b", "--bus", type=bus, help="Ivy bus addr:port (default: a free loopback port of its own)")
    p.add_argument("-o", "--out", help="run folder (default runs/<time>-<scenario>-<mode>)")
    p.add_argument("--nav", choices=NAVS, default="paparazzi", help=NAV_HELP)
    p.add_argument("--planning", choices=PLANNINGS, default="optimistic", help=PLANNING_HELP)
    p.add_argument("--link", choices=("paparazzi", "mavlink"), default="paparazzi",
                   help="how the environment reaches the simulated aircraft the mission does not place (a "
                        "drone's link): paparazzi (the simulator as Paparazzi's server on the bus, default) or "
                        "mavlink (ArduPlane-like vehicles on a free loopback UDP port); a mission that mixes "
                        "them starts both simulators (docs/mavlink.md)")
    p.set_defaults(func=cmd_run)

    for name, func, what in (("environment", cmd_environment, "the environment agent"),
                             ("reactive", cmd_reactive, "the reactive agent"),
                             ("deliberative", cmd_deliberative, "the deliberative agent")):
        p = sub.add_parser(name, help=f"run {what} alone on a bus (e.g. a real ground station's)")
        p.add_argument("--mission", help="mission file (default: the embedded default mission)")
        p.add_argument("-b", "--bus", type=bus, help="Ivy bus addr:port (default: IVY_BUS or 127.255.255.255:2010)")
        p.add_argument("--speed", type=speed, default=1.0,
                       help="how much faster than real time the patrol flies (1; at most 100)")
        p.add_argument("--key", type=key, help="the patrol's key file (patrol key new): sign our lines, reject "
                                              "forged ones")
        p.set_defaults(func=func)
        if name == "environment":
            p.add_argument("--lost-after", type=seconds, default=10.0, metavar="S",
                           help="no telemetry for this long (mission s): the aircraft is lost (default 10)")
            p.add_argument("--flight-plans", action="append", metavar="DIR",
                           help="a folder flight plans may be read from (repeatable; default: the patrol's "
                                "plan folder and the run folder, the mission file's)")
            p.add_argument("--journal", metavar="FILE",
                           help="the reactive agent's journal, read-only: a restarted agent resumes the patrol")
            p.add_argument("--link", choices=("paparazzi", "mavlink"), default="paparazzi",
                           help="how the aircraft the mission does not place (a drone's link) are reached: "
                                "paparazzi (ground messages on the bus, default) or mavlink (--endpoint; "
                                "docs/mavlink.md)")
            p.add_argument("--endpoint", default="udpin:127.0.0.1:14550",
                           help="for the drones on MAVLink: udpin:HOST:PORT (listen, the vehicles send there; default "
                                "udpin:127.0.0.1:14550) or udpout:HOST:PORT (we speak first)")
            add_signing(p)
        elif name == "reactive":
            p.add_argument("--mode", choices=MODES, default="online", help=MODE_HELP)
            p.add_argument("--journal", default="journal.sqlite", help="the mission journal (resumed if it exists)")
        else:
            p.add_argument("--method", choices=("greedy", "exact", "lns", "auto"), default="auto")
            p.add_argument("--max-time", type=seconds, default=10.0, metavar="S",
                           help="most wall seconds per plan request (default 10)")
            p.add_argument("--planning", choices=PLANNINGS, default="optimistic", help=PLANNING_HELP)

    p = sub.add_parser("key", help="the patrol's key, which authenticates its agents' lines on the bus")
    ksub = p.add_subparsers(dest="key_command", metavar="ACTION")
    ksub.required = True
    k = ksub.add_parser("new", help="write a new random key, readable by you only (mode 0600)")
    k.add_argument("-o", "--output", required=True, help="the key file to write")
    k.add_argument("--force", action="store_true", help="replace the file if it exists")
    k.set_defaults(func=cmd_key)
    k = ksub.add_parser("mavlink", help="write the MAVLink 2 signing key of a passphrase (its SHA-256, as MAVProxy "
                                        "and QGroundControl derive it), readable by you only")
    k.add_argument("-o", "--output", required=True, help="the key file to write")
    k.add_argument("--passphrase", required=True, help="one ASCII word, the one given to MAVProxy's signing setup "
                                                       "(visible to other users in the process list while it runs)")
    k.add_argument("--force", action="store_true", help="replace the file if it exists")
    k.set_defaults(func=cmd_key_mavlink)

    p = sub.add_parser("report", help="per-drone times, map and Gantt chart of a run folder; or the PNGs of a real "
                                      "flight from its Paparazzi log or MAVLink .tlog")
    p.add_argument("run_dir", metavar="NAME", help="a run folder, a Paparazzi log's .data (or .log), or a .tlog")
    p.add_argument("-o", "--output", metavar="DIR", help="for a log: the folder for the PNGs (default <log>.report/)")
    p.add_argument("--messages", metavar="XML", help="for a .data without its .log: pprzlink's messages.xml")
    p.add_argument("--aircraft", metavar="AC_ID", help="for a log of several aircraft (default: the most GPS fixes; "
                                                         "for a .tlog, a MAVLink system id)")
    p.set_defaults(func=cmd_report)

    p = sub.add_parser("calibrate", help="fit a drone's parameters (true airspeed, circle factor, carrot, climb, "
                                         "descent, take-off, landing) to a real flight; write them as a mission file")
    p.add_argument("log", help="the Paparazzi log's .data (or .log)")
    p.add_argument("--aircraft", metavar="AC_ID", help="the aircraft in the log (default: the most GPS fixes)")
    p.add_argument("--messages", metavar="XML", help="for a .data without its .log: pprzlink's messages.xml")
    p.add_argument("--since", type=float, default=-math.inf, metavar="S", help="only stretches from this log time")
    p.add_argument("--until", type=float, default=math.inf, metavar="S", help="only stretches up to this log time")
    p.add_argument("-o", "--output", required=True, help="the mission file (TOML) to write, its drone calibrated")
    p.set_defaults(func=cmd_calibrate)

    p = sub.add_parser("experiment", help="the paper's experiments: table2")
    esub = p.add_subparsers(dest="experiment", metavar="EXPERIMENT")
    esub.required = True
    e = esub.add_parser("table2", help="six scenarios x three modes on the default mission")
    e.add_argument("--json", action="store_true", help="print {scenario: {mode: [times or null]}}")
    e.add_argument("--bus", action="store_true", help="over the real Ivy bus (processes) instead of in-process")
    e.add_argument("--speed", type=speed, default=10.0, help="with --bus: simulation speed (default 10, at most 100)")
    e.add_argument("-o", "--output", type=output_file, help="bar chart PNG (default bench-out/table2.png)")
    e.add_argument("--nav", choices=NAVS, default="paparazzi", help=NAV_HELP)
    e.set_defaults(func=cmd_experiment)

    from .bench.cli import add_bench_parser
    from .logs.cli import add_log_parser
    from .recordings.cli import add_parsers as add_recording_parsers
    from .operator import add_parser as add_target_parser
    from .sim.cli import add_parsers as add_sim_parsers

    add_sim_parsers(sub)
    add_bench_parser(sub)
    add_log_parser(sub)
    add_recording_parsers(sub)
    add_target_parser(sub)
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

"""``patrol record`` and ``patrol replay``: the bus (or an in-process run) into a recording, and back."""

from __future__ import annotations

import argparse
import sys
import threading
from pathlib import Path

from ..args import UsageError, bus, load, speed


def add_parsers(sub: argparse._SubParsersAction) -> None:  # noqa: SLF001 (argparse names no public type)
    """The ``record`` and ``replay`` commands."""
    from ..agents.bus import default_bus
    from ..agents.reactive import MODES

    p = sub.add_parser("record", help="record every line of an Ivy bus (or of an in-process run) with its time",
                       description="Record every line heard on an Ivy bus, ground messages and ours, one per line "
                                   "as '<wall time> <mission time or -> <line>' (docs/recordings.md), until Ctrl-C "
                                   "or SIGTERM. With --run, fly the mission in-process instead and record that run "
                                   "(what 'patrol replay --check' replays).")
    p.add_argument("-o", "--output", required=True, metavar="NAME", help="the recording (gzip if NAME ends in .gz)")
    p.add_argument("--gzip", action="store_true", help="compress whatever NAME is")
    p.add_argument("-b", "--bus", type=bus, help=f"Ivy bus addr:port (default: IVY_BUS or {default_bus()})")
    p.add_argument("--run", metavar="SCENARIO", help="record an in-process run under this scenario (name or file) "
                                                     "instead of a bus")
    p.add_argument("--mission", help="with --run: mission file (default: the embedded default mission)")
    p.add_argument("--mode", choices=MODES, default="online", help="with --run: the reactive agent's mode")
    p.add_argument("--heard-only", action="store_true",
                   help="with --run: keep only the lines some part subscribes to (smaller; enough for --check)")
    p.set_defaults(func=cmd_record)

    p = sub.add_parser("replay", help="play a recording or a Paparazzi .data log on an Ivy bus (a MAVLink .tlog "
                                      "to a MAVLink endpoint), or --check a run",
                       description="Play a recording back on an Ivy bus with its timing, or a Paparazzi server log "
                                   "(.data with its .log, or --messages) as the server would publish it. With "
                                   "--check, replay a recorded run into fresh agents in-process and print how "
                                   "their lines differ from the recorded ones (exit code 1 if they do). A MAVLink "
                                   ".tlog is played to --endpoint instead, its frames as recorded.")
    p.add_argument("recording", help="a recording (patrol record), a Paparazzi log's .data / .log, or a .tlog")
    p.add_argument("-b", "--bus", type=bus, help=f"Ivy bus addr:port (default: IVY_BUS or {default_bus()})")
    p.add_argument("--speed", type=speed, default=1.0, help="times the recorded pace (default 1)")
    p.add_argument("--wait-for", metavar="AGENT", help="send nothing before this agent is on the bus "
                                                       "(default: any agent)")
    p.add_argument("--name", default="Paparazzi server", help="the player's name on the bus (default: the server's)")
    p.add_argument("--messages", metavar="XML", help="pprzlink messages.xml, for a .data without its .log")
    p.add_argument("--check", action="store_true", help="replay a recorded run into fresh agents and compare")
    p.add_argument("--endpoint", metavar="udpout:HOST:PORT", help="for a .tlog: the MAVLink endpoint to play it to")
    p.set_defaults(func=cmd_replay)


def _say(text: str) -> None:
    print(text, file=sys.stderr, flush=True)


def cmd_record(args: argparse.Namespace) -> int:
    from .record import record_run

    compress = True if args.gzip else None
    if args.run is None:
        if args.mission or args.heard_only or args.mode != "online":
            raise UsageError("--mission, --mode and --heard-only go with --run")
        return _record_bus(args, compress)
    if args.bus:
        raise UsageError("--run records an in-process run, which has no bus: give --run or -b, not both")
    try:
        n = record_run(load(args.mission), args.run, args.output, args.mode, args.heard_only, compress)
    except (ValueError, OSError) as e:
        raise UsageError(str(e)) from None
    _say(f"patrol record: {args.run}: {n} lines into {args.output}")
    return 0


def _record_bus(args, compress: bool | None) -> int:
    from ..agents.bus import IvyBus, default_bus
    from ..agents.shell import stop_on_signals
    from .record import AGENT_NAME, record_bus

    stop = threading.Event()
    stop_on_signals(stop)
    ivy = IvyBus(AGENT_NAME, args.bus or default_bus())
    _say(f"patrol record on {ivy.bus} into {args.output} (Ctrl-C to stop)")
    try:
        n = record_bus(ivy, args.output, stop, compress, progress=lambda count: _say(f"recorded {count} lines"))
    except OSError as e:
        raise UsageError(f"cannot record into {args.output}: {e}") from None
    _say(f"patrol record: stopped, {n} lines in {args.output}")
    return 0


def cmd_replay(args: argparse.Namespace) -> int:
    from ..logs.tlog import is_tlog

    if is_tlog(args.recording) or args.endpoint:
        return _replay_tlog(args)
    if args.check:
        return _check(args)
    from ..agents.bus import IvyBus, default_bus
    from ..agents.shell import stop_on_signals
    from .replay import entries, play

    try:
        source = entries(args.recording, args.messages)
    except ValueError as e:
        raise UsageError(str(e)) from None
    stop = threading.Event()
    stop_on_signals(stop)
    ivy = IvyBus(args.name, args.bus or default_bus(), ready="READY")
    who = args.wait_for or "an agent"
    _say(f"patrol replay {args.recording} on {ivy.bus} at x{args.speed:g}: waiting for {who} (Ctrl-C to stop)")
    try:
        n = play(source, ivy, stop, args.speed, args.wait_for,
                 progress=lambda lines, t: _say(f"replayed {lines} lines, {t:.1f} s of the recording"))
    except ValueError as e:
        raise UsageError(str(e)) from None
    _say(f"patrol replay: {'stopped' if stop.is_set() else 'done'}, {n} lines sent")
    return 0


def _replay_tlog(args) -> int:
    from ..agents.shell import stop_on_signals
    from ..logs.tlog import is_tlog
    from .replay import play_tlog

    if not is_tlog(args.recording) or not args.endpoint:
        raise UsageError("a .tlog is played to a MAVLink endpoint: give both the .tlog and --endpoint "
                         "(e.g. --endpoint udpout:127.0.0.1:14550)")
    if args.check or args.bus or args.wait_for or args.messages:
        raise UsageError("-b, --wait-for, --messages and --check are for Ivy recordings, not a .tlog")
    stop = threading.Event()
    stop_on_signals(stop)
    _say(f"patrol replay {args.recording} to {args.endpoint} at x{args.speed:g} (Ctrl-C to stop)")
    try:
        n = play_tlog(args.recording, args.endpoint, stop, args.speed,
                      progress=lambda frames, t: _say(f"replayed {frames} frames, {t:.1f} s of the log"))
    except ValueError as e:
        raise UsageError(str(e)) from None
    _say(f"patrol replay: {'stopped' if stop.is_set() else 'done'}, {n} frames sent")
    return 0


def _check(args) -> int:
    from .check import check
    from .format import Recording
    from .replay import is_log

    if is_log(args.recording):
        raise UsageError("--check replays a recorded run (patrol record --run), not a Paparazzi log")
    try:
        found = check(Recording(Path(args.recording)))
    except ValueError as e:
        raise UsageError(str(e)) from None
    for line in found.diff + found.plans:
        print(line)
    what = f"{found.lines} lines of the agents, {found.planned} plan requests re-planned"
    print(f"patrol replay --check: {what}: " + ("the same" if found.equal else "DIFFERENT"),
          file=sys.stderr if found.equal else sys.stdout)
    return 0 if found.equal else 1

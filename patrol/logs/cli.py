"""``patrol log info LOG``: what a Paparazzi log (or a MAVLink ``.tlog``) holds, for a look before
feeding it to the agents."""

from __future__ import annotations

import argparse
import sys
from collections import defaultdict

from ..args import UsageError
from .flight import extend_spans
from .ground import FIXED_WING_MODES
from .reader import Log
from .tlog import Tlog, is_tlog


def add_log_parser(sub: argparse._SubParsersAction) -> None:  # noqa: SLF001 (argparse names no public type)
    """The ``log`` command and its sub-commands."""
    p = sub.add_parser("log", help="read Paparazzi server logs (.log + .data) and MAVLink telemetry logs (.tlog)")
    lsub = p.add_subparsers(dest="log", metavar="ACTION")
    lsub.required = True
    i = lsub.add_parser("info", help="aircraft, duration, message counts, unknown/malformed lines (bad frames), "
                                     "modes over time")
    i.add_argument("log", help="the .data or .log of a log, or a .tlog")
    i.add_argument("--messages", metavar="XML", help="pprzlink messages.xml, for a .data without its .log")
    i.set_defaults(func=cmd_log_info)


def modes(log: Log) -> dict[str, list[tuple[float, float, str]]]:
    """Each aircraft's autopilot modes over time, (from, to, mode), from its PPRZ_MODE messages."""
    out: dict[str, list[tuple[float, float, str]]] = defaultdict(list)
    for r in log.records(("PPRZ_MODE",)):
        try:
            i = r.get("ap_mode")
        except ValueError:
            continue  # counted by nothing else: a bad mode is just not a change
        extend_spans(out[r.ac_id], r.time, FIXED_WING_MODES[i] if 0 <= i < len(FIXED_WING_MODES) else f"UNK({i})")
    return dict(out)


def info(log: Log) -> str:
    """The summary ``patrol log info`` prints."""
    spans = modes(log)  # one pass: it fills log.counts too
    c = log.counts
    lines = [f"{log.data}: {c.lines} lines, {c.good} messages, {sum(c.unknown.values())} unknown, "
             f"{sum(c.malformed.values())} malformed"]
    if c.first is not None and c.last is not None:
        lines.append(f"time {c.first:.3f} .. {c.last:.3f} s: {c.last - c.first:.1f} s"
                     + (f" (log started at Unix time {log.start:.2f})" if log.start else ""))
    by_ac: dict[str, dict[str, int]] = defaultdict(dict)
    for (ac, name), n in c.messages.items():
        by_ac[ac][name] = n
    for ac in sorted(by_ac, key=lambda a: (not a.isdigit(), int(a) if a.isdigit() else 0, a)):
        conf = log.aircraft.get(ac)
        lines.append(f"aircraft {ac}" + (f" ({conf.name})" if conf else "") + f": {sum(by_ac[ac].values())} messages")
        counts = sorted(by_ac[ac].items(), key=lambda kv: (-kv[1], kv[0]))
        lines.append("  " + ", ".join(f"{name} {n}" for name, n in counts))
        for start, end, mode in spans.get(ac, []):
            lines.append(f"  {start:9.3f} .. {end:9.3f} s  {mode}")
    for title, counter in (("unknown", c.unknown), ("malformed", c.malformed)):
        for what, n in sorted(counter.items(), key=lambda kv: (-kv[1], kv[0])):
            lines.append(f"{title}: {what}: {n}")
    return "\n".join(lines)


def cmd_log_info(args: argparse.Namespace) -> int:
    if is_tlog(args.log):
        from .tlog import info as tlog_info

        if args.messages:
            raise UsageError("--messages is for a Paparazzi .data; a .tlog's messages are MAVLink's")
        try:
            summary = tlog_info(Tlog(args.log))
        except ValueError as e:
            raise UsageError(str(e)) from None
        sys.stdout.write(summary + "\n")
        return 0
    try:
        log = Log.open(args.log, args.messages)
    except ValueError as e:
        raise UsageError(str(e)) from None
    sys.stdout.write(info(log) + "\n")
    return 0

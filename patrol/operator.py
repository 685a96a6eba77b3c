"""The operator's commands: add a target to the patrol in flight, or withdraw one.

``patrol target add`` / ``patrol target withdraw`` join the bus as the operator's agent
(``patrol_operator``), wait for the reactive agent (Ivy drops what is sent before the handshake),
send one signed line (``PATROL_TARGET_ADD`` / ``PATROL_TARGET_WITHDRAW``, docs/messages.md) and wait
for the reactive agent's ``PATROL_TARGET_ACK`` to it. The line is said again every ``RESEND``
seconds until then: the reactive agent answers a repeat as it answered the first.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from dataclasses import replace

from .agents.bus import IvyBus, default_bus
from .agents.mission import Kind, Mission, MissionError, Point, Target
from .agents.protocol import (OPERATOR, REACTIVE, TARGET_ACK, TARGET_ADD, TARGET_WITHDRAW, Answer, BadMessage,
                              target_fields)
from .args import UsageError, bus, key, load, seconds

ACCEPTED, REJECTED, NO_ANSWER = 0, 3, 5
"""Exit codes: the reactive agent took the line in; it rejected it (the reason is printed); no
reactive agent on the bus, or no answer in time (2 is a usage error, as everywhere)."""
RESEND = 2.0
"""Wall seconds between two sayings of the line while no answer has come."""


class NoAnswer(Exception):
    """No reactive agent on the bus, or no answer from it in time."""


def new_target(mission: Mission, args: argparse.Namespace) -> Target:
    """The target the arguments describe, checked against the mission (UsageError if it is not one:
    the reactive agent would reject it for the same reasons)."""
    kind = Kind(args.kind)
    frame = mission.frame

    def point(prefix: str) -> Point:
        """The position given as ``--{prefix}lat/lon`` or ``--{prefix}x/y``, one way only."""
        lat, lon, x, y = (getattr(args, prefix.replace("-", "_") + name) for name in ("lat", "lon", "x", "y"))
        if (lat is None) != (lon is None) or (x is None) != (y is None) or (lat is None) == (x is None):
            raise UsageError(f"the {kind} target needs --{prefix}lat/--{prefix}lon or --{prefix}x/--{prefix}y")
        return Point(*frame.to_xy(lat, lon)) if lat is not None else Point(x, y)

    try:
        if kind is Kind.SCAN:
            sw, ne = point("sw-"), point("ne-")
            target = Target(args.id, kind, sw=sw, ne=ne, grid=args.grid)
        else:
            target = Target(args.id, kind, position=point(""),
                            radius=args.radius)
        replace(mission, targets=(*mission.targets, target))
    except MissionError as e:
        raise UsageError("bad target: " + "; ".join(f"{f}: {r}" if f else r for f, r in e.problems)) from None
    return target


def say(line: str, seq: int, bus_address: str, key_bytes: bytes | None, timeout: float) -> tuple[Answer, str]:
    """Send the operator's ``line`` (number ``seq``) and return the reactive agent's answer and reason;
    NoAnswer after ``timeout`` wall seconds without one."""
    ivy = IvyBus(OPERATOR, bus_address, key=key_bytes)
    ivy.subscribe(TARGET_ACK.pattern())
    deadline = time.monotonic() + timeout
    with ivy:
        if not ivy.wait_for(REACTIVE, timeout=timeout):
            raise NoAnswer(f"no reactive agent on the bus {bus_address} within {timeout:g} s")
        next_say = time.monotonic()
        while True:
            now = time.monotonic()
            if now >= next_say:
                ivy.send(line)
                next_say = now + RESEND
            if now >= deadline:
                hint = "" if key_bytes is not None else " (without --key the line is unsigned: a keyed patrol drops it)"
                raise NoAnswer(f"no answer from the reactive agent within {timeout:g} s{hint}")
            got = ivy.get(timeout=max(0.0, min(next_say, deadline) - now))
            if got is None:
                continue
            try:
                ack = TARGET_ACK.parse(got)
            except BadMessage:
                continue
            if ack.seq == seq:
                return ack.answer, ack.reason


def _seq() -> int:
    """A number for this line: the wall clock's milliseconds (one operator command at a time)."""
    return time.time_ns() // 1_000_000


def _answer(target: str, what: str, answer: Answer, reason: str) -> int:
    if answer is Answer.ACCEPTED:
        print(f"target {target} {what}: accepted by the reactive agent")
        return ACCEPTED
    print(f"patrol: target {target} not {what}: {reason}", file=sys.stderr)
    return REJECTED


def cmd_target(args: argparse.Namespace) -> int:
    """``patrol target add`` / ``patrol target withdraw``."""
    seq = _seq()
    if args.action == "add":
        mission = load(args.mission)
        target = new_target(mission, args)
        line, what = TARGET_ADD.format(seq, *target_fields(target, mission.frame)), "added"
    else:
        line, what = TARGET_WITHDRAW.format(seq, args.id), "withdrawn"
    try:
        answer, reason = say(line, seq, args.bus or default_bus(), args.key, args.timeout)
    except NoAnswer as e:
        print(f"patrol: error: {e}", file=sys.stderr)
        return NO_ANSWER
    return _answer(args.id, what, answer, reason)


def _target_id(text: str) -> str:
    from .agents.mission import ID_PATTERN

    if not ID_PATTERN.match(text):
        raise argparse.ArgumentTypeError(f"a target id is a word of letters, digits, '_', '.', '-', got {text!r}")
    return text


def _number(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"expected a finite number, got {text!r}")
    return value


def add_parser(sub: argparse._SubParsersAction) -> None:
    """``patrol target add|withdraw``."""
    p = sub.add_parser("target", help="add a target to a patrol in flight, or withdraw one (the operator)",
                       epilog=f"exit codes: {ACCEPTED} accepted; {REJECTED} rejected by the reactive agent (the "
                              f"reason is printed); {NO_ANSWER} no reactive agent on the bus or no answer in time; "
                              "2 a usage error")
    tsub = p.add_subparsers(dest="action", metavar="ACTION")
    tsub.required = True
    for action, text in (("add", "add a target: it becomes pending, the deliberation starts again"),
                         ("withdraw", "withdraw a target: it leaves pendings (under way, its drone finishes it)")):
        a = tsub.add_parser(action, help=text)
        a.add_argument("-b", "--bus", type=bus, help="Ivy bus addr:port (default: IVY_BUS or 127.255.255.255:2010)")
        a.add_argument("--key", type=key, help="the patrol's key file (its agents drop unsigned lines)")
        a.add_argument("--id", type=_target_id, required=True, help="the target's id")
        a.add_argument("--timeout", type=seconds, default=30.0, metavar="S",
                       help="wall seconds to wait for the reactive agent and its answer (default 30)")
        a.set_defaults(func=cmd_target)
        if action == "withdraw":
            continue
        a.add_argument("--mission", help="the patrol's mission file (default: the embedded default mission)")
        a.add_argument("--kind", choices=[k.value for k in Kind], required=True)
        for name, what in (("lat", "latitude (deg)"), ("lon", "longitude (deg)"), ("x", "m east of the mission's "
                           "reference point"), ("y", "m north of it")):
            a.add_argument(f"--{name}", type=_number, help=f"identify, drop: the position, {what}")
            for corner in ("sw", "ne"):
                a.add_argument(f"--{corner}-{name}", type=_number, help=f"scan: the {corner} corner, {what}")
        a.add_argument("--radius", type=_number, help="identify: the eight's radius (m; default the mission's)")
        a.add_argument("--grid", type=_number, help="scan: the survey grid (m; default the mission's)")

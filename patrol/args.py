"""What every sub-command of the command line shares: argument types, one each (a mistake becomes
argparse's clear usage error), :class:`UsageError` and :func:`load`.

``patrol.cli`` and the sub-commands it adds (``patrol.sim.cli``, ``patrol.bench.cli``) all import
these from here, so that none of them imports ``patrol.cli`` back.
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

from .agents.mission import Mission
from .agents.missionfile import default_mission, load_mission


class UsageError(Exception):
    """A mistake of the user's, reported in one clear message (exit code 2)."""


def load(path: str | None) -> Mission:
    """The mission of a file, or the embedded default mission when no file is given."""
    if path is None or path == "default":
        return default_mission()
    return load_mission(path)


def seconds(text: str) -> float:
    """A number of seconds >= 0."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number of seconds, got {text!r}") from None
    if not math.isfinite(value) or value < 0:
        raise argparse.ArgumentTypeError(f"expected a number of seconds >= 0, got {text!r}")
    return value


MAX_SPEED = 100.0
"""The fastest simulation speed. Measured at 20x (``patrol bench sim-lag``, docs/simulator.md): 20
aircraft make about 6300 lines/s and the simulator's sender lags 4.5 ms (p50), 27 ms at worst. At
100x a lag of 27 ms is already 2.7 s of mission time, a quarter of the environment's 10 s
lost-aircraft timeout: beyond, a lag would be taken for a lost drone."""


def speed(text: str) -> float:
    """A simulation speed factor in (0, ``MAX_SPEED``]."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a speed factor, got {text!r}") from None
    if not math.isfinite(value) or value <= 0:
        raise argparse.ArgumentTypeError(f"the speed factor must be > 0, got {text!r}")
    if value > MAX_SPEED:
        raise argparse.ArgumentTypeError(f"the speed factor must be at most {MAX_SPEED:g} (the simulator cannot "
                                         f"keep up beyond), got {text!r}")
    return value


def output_file(text: str) -> Path:
    """A file to write, in a folder that exists (a mistyped folder is not created somewhere else)."""
    path = Path(text)
    if path.is_dir():
        raise argparse.ArgumentTypeError(f"{text} is a folder, not a file")
    if not path.parent.is_dir():
        raise argparse.ArgumentTypeError(f"no folder {path.parent} for {text} (create it first)")
    return path


def bus(text: str) -> str:
    """An Ivy bus ``addr:port``."""
    from .agents.bus import check_bus

    try:
        return check_bus(text)
    except ValueError as e:
        raise argparse.ArgumentTypeError(str(e)) from None


def key(text: str) -> bytes:
    """The patrol's key, from a file made by ``patrol key new`` and readable by its owner only."""
    from .agents.auth import KeyFileError, load_key

    try:
        return load_key(Path(text))
    except KeyFileError as e:
        raise argparse.ArgumentTypeError(str(e)) from None


def add_signing(p: argparse.ArgumentParser) -> None:
    """The MAVLink signing options of a command with ``--link mavlink`` (docs/mavlink.md "Signing")."""
    p.add_argument("--mavlink-key", type=key, metavar="FILE",
                   help="for the drones on MAVLink: the MAVLink 2 signing key (patrol key mavlink): sign every frame, "
                        "refuse those not rightly signed")
    p.add_argument("--insecure", action="store_true",
                   help="for the drones on MAVLink: no signing, for vehicles that lack it (anyone on the link can "
                        "command them)")


def signing(args: argparse.Namespace, on_mavlink: bool) -> bytes | None:
    """The MAVLink key, or None with a warning for ``--insecure``; signing is on unless turned off.
    ``on_mavlink``: whether any drone is on MAVLink (else no key is needed: None)."""
    if not on_mavlink:
        return None
    if args.insecure and args.mavlink_key is not None:
        raise UsageError("--mavlink-key and --insecure exclude each other")
    if not args.insecure and args.mavlink_key is None:
        raise UsageError("MAVLink frames are signed: give --mavlink-key FILE (made by patrol key mavlink), "
                         "or --insecure for vehicles without signing")
    if args.insecure:
        import logging

        logging.getLogger("patrol").warning("--insecure: MAVLink frames are neither signed nor checked, anyone on "
                                            "the link can command the vehicles")
    return args.mavlink_key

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


def speed(text: str) -> float:
    """A simulation speed factor > 0."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a speed factor, got {text!r}") from None
    if not math.isfinite(value) or value <= 0:
        raise argparse.ArgumentTypeError(f"the speed factor must be > 0, got {text!r}")
    return value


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

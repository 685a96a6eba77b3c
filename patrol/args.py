"""Argument types of the command line, one each: a mistake becomes argparse's clear usage error."""

from __future__ import annotations

import argparse
import math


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

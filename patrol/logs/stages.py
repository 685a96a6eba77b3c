"""When a route stage of a real Paparazzi flight ended, to a fraction of a second.

The telemetry says which stage the aircraft is in only now and then: NAVIGATION (cur_block,
cur_stage) about once a second and SEGMENT (the route's two waypoints) every 1.2 s, so the change
lies between the last message showing the old stage and the first showing the new one, a window of
0.7-2 s (longer where messages were lost). Route stages last 8-14 s on a 200-350 m square, so a
stage timed by its NAVIGATION messages alone is off by up to 2 s, 10-25 %.

Paparazzi ends a ``go`` stage when the aircraft is *approaching* its waypoint
(``nav_approaching_xy`` in ``firmwares/fixedwing/nav.c``): closer to it than ``approaching_time``
(``CARROT`` by default) times the ground speed, or past it seen from the segment's start. The GPS,
about twice a second, tells when that became true: the moment is interpolated between the two
fixes on either side and kept within the window (the firmware tests on its own estimate, a fix and
a navigation cycle later, so the interpolated moment may fall just before the window's start).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

COURSE_CLOSE = math.radians(10.0)
"""``NavCourseCloseTo``'s tolerance: a course this close to a leg's is flying along it."""


@dataclass(frozen=True)
class StageEnd:
    """When a stage ended: ``t`` (s of the log), within the telemetry's window (lo, hi]; ``timed``
    when ``t`` is the GPS track's crossing of the approaching condition, else the window's middle."""

    t: float
    lo: float
    hi: float
    timed: bool


def window(old_seen: Sequence[float], new_seen: Sequence[float], last_old: float,
           first_new: float) -> tuple[float, float]:
    """The window (lo, hi] of a stage change first seen (NAVIGATION) at ``first_new`` and last seen
    not yet at ``last_old``, narrowed by the other messages that name the stage (SEGMENT): the
    latest of ``old_seen`` before ``first_new`` and the earliest of ``new_seen`` after ``last_old``."""
    lo = max([last_old, *(t for t in old_seen if t < first_new)])
    hi = min([first_new, *(t for t in new_seen if t > lo)])
    return lo, hi


def approach_margin(x: np.ndarray, y: np.ndarray, speed: np.ndarray, wp: tuple[float, float],
                    start: tuple[float, float], approaching_time: float) -> np.ndarray:
    """``nav_approaching_xy`` as a margin, negative where it holds: the distance to ``wp`` less
    ``approaching_time`` x ground speed, or the progress still to go along the leg from ``start``."""
    px, py = wp[0] - x, wp[1] - y
    lx, ly = wp[0] - start[0], wp[1] - start[1]
    leg = max(math.hypot(lx, ly), 1.0)
    return np.minimum(np.hypot(px, py) - approaching_time * speed, (lx * px + ly * py) / leg)


def stage_end(t: np.ndarray, x: np.ndarray, y: np.ndarray, speed: np.ndarray, wp: tuple[float, float],
              start: tuple[float, float], approaching_time: float, lo: float, hi: float) -> StageEnd:
    """When the stage going to ``wp`` from ``start`` ended, within the window (lo, hi]: where the
    GPS track (fix times ``t``, positions, ground speeds) first crossed into the approaching
    condition between the second fix before ``lo`` and the first after ``hi``."""
    i0 = max(int(np.searchsorted(t, lo, side="right")) - 2, 0)  # the firmware acts a fix late
    i1 = min(int(np.searchsorted(t, hi, side="left")) + 1, len(t))
    if i1 - i0 >= 2:
        m = approach_margin(x[i0:i1], y[i0:i1], speed[i0:i1], wp, start, approaching_time)
        for k in range(len(m) - 1):
            if m[k] >= 0 > m[k + 1]:
                a, b = t[i0 + k], t[i0 + k + 1]
                when = float(a + (b - a) * m[k] / (m[k] - m[k + 1]))
                return StageEnd(min(max(when, lo), hi), lo, hi, True)
    return StageEnd((lo + hi) / 2, lo, hi, False)


def course_off(course: float, start: tuple[float, float], end: tuple[float, float]) -> float:
    """|course - the leg's course| (rad, both clockwise from north), in [0, pi]."""
    leg = math.atan2(end[0] - start[0], end[1] - start[1])
    return abs(math.remainder(course - leg, 2 * math.pi))

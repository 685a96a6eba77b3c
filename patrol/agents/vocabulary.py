"""The mission's words, one definition each: events, orders, task verdicts, what a drone is doing.

Every agent, the simulator and the benches name these through the enums below, never through string
literals; a ``StrEnum`` member *is* its wire word (``str(Event.READY) == "READY"``), so formatting a
bus line needs no conversion and parsing one is ``Event(text)`` (a ``ValueError`` for any other word).
The link (Paparazzi's Ivy ground messages, MAVLink) is an adapter around these words, not part of them.
"""

from __future__ import annotations

from enum import StrEnum

from .mission import Kind


class Event(StrEnum):
    """What happened to a drone (environment -> reactive)."""

    READY = "READY"
    """On the ground, in the holding block, in automatic mode, not killed: it may take off."""
    FLYING = "FLYING"
    """Take-off done: it waits for a task."""
    SUCCESS = "SUCCESS"
    """Its current task was done (the payload's verdict)."""
    FAIL = "FAIL"
    """Its current task was flown but failed (the payload's verdict), or never came to an end."""
    LOST_AC = "LOST_AC"
    """No telemetry any more, killed, or dropped by the ground station."""
    LANDED = "LANDED"
    """The landing is over: it is on the ground."""
    FOUND_AC = "FOUND_AC"
    """A lost aircraft's telemetry came back (plausible again): it is told to come home."""


class Order(StrEnum):
    """What a drone is told to do next (reactive -> environment)."""

    TOFF = "TOFF"
    EIGHT = "EIGHT"
    """Identify: a figure-eight centred on the target."""
    DROP = "DROP"
    """Drop: an approach into the wind through the release point."""
    SCAN = "SCAN"
    """Scan: a lawnmower survey of the target's rectangle."""
    LAND = "LAND"

    @property
    def is_task(self) -> bool:
        """Whether the order is a target's task (rather than a take-off or a landing)."""
        return self in KIND_OF_ORDER


class Verdict(StrEnum):
    """The payload's verdict on a task (``PATROL_TASK_RESULT``)."""

    SUCCESS = "SUCCESS"
    FAIL = "FAIL"


ORDER_OF_KIND: dict[Kind, Order] = {Kind.IDENTIFY: Order.EIGHT, Kind.DROP: Order.DROP, Kind.SCAN: Order.SCAN}
"""The order that does a target of each kind: the one map from kinds to orders."""
KIND_OF_ORDER: dict[Order, Kind] = {order: kind for kind, order in ORDER_OF_KIND.items()}


class DroneStatus(StrEnum):
    """A drone as the reactive agent sees it (its transition table is ``reactive.rules``)."""

    WAITING = "waiting"
    """For READY."""
    TAKING_OFF = "taking_off"
    FLYING = "flying"
    """Flying a task, or between two."""
    HOLDING = "holding"
    """Online: the plan has nothing for it yet, but targets it could do are pending."""
    LANDING = "landing"
    LANDED = "landed"
    LOST = "lost"

    @property
    def in_patrol(self) -> bool:
        """Whether it can still be given a target."""
        return self in (DroneStatus.WAITING, DroneStatus.TAKING_OFF, DroneStatus.FLYING, DroneStatus.HOLDING)

    @property
    def final(self) -> bool:
        return self in (DroneStatus.LANDED, DroneStatus.LOST)


class Phase(StrEnum):
    """An aircraft as the environment agent sees it from its telemetry and the orders it carries out."""

    UNKNOWN = "unknown"
    """Not yet seen ready (configuring, or on the ground in another block)."""
    READY = "ready"
    TAKING_OFF = "taking_off"
    FLYING = "flying"
    """Airborne, between tasks (standby)."""
    TASK = "task"
    LANDING = "landing"
    LANDED = "landed"
    LOST = "lost"

    @property
    def final(self) -> bool:
        return self in (Phase.LANDED, Phase.LOST)

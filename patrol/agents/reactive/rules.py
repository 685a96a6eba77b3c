"""The reactive agent's rules, all in one table: for a drone in a status, what an event makes it, and
what the agent does about it (mission-model.md section 4).

In the manner of h11's ``_state.py``: the table is data, read by :class:`~.core.Reactive`, which
performs the named actions in order. A pair not in the table (a LANDED for a drone in flight, a
second READY...) changes nothing: the agent logs it and goes on.

Every transition taken is a change of state (the plan version moves on), and then holding drones
are reconsidered (released to a target, or landed). ``NEXT_*`` may move the drone on again, to
``holding`` or ``landing``: that is a decision (the plan's or the rule's), not an event.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import Enum

from ..vocabulary import DroneStatus, Event


class Action(Enum):
    """What the agent does on a transition, in the order a row lists them."""

    TAKE_OFF = "take off"
    """Order TOFF; the take-off's end is the drone's expected end of task."""
    COMPLETE = "complete"
    """Its target is done (a drop uses up a ball)."""
    GIVE_BACK = "give back"
    """Its target, if any, goes back to pendings."""
    NEXT_FROM_PLAN = "next from the plan"
    """The deliberation's next target for it if a plan fits, else the decision rule's; or hold, or land."""
    NEXT_FROM_RULE = "next from the rule"
    """The decision rule's target at once (a failure makes the plan stale); or land."""
    AWAIT_PLAN = "await the plan"
    """Online, with a deliberation under way: hold (flying on) until the plan asked for after this
    change comes, and take the next target from it (the rule's if it does not fit, or does not come
    within ``PLAN_WAIT``); otherwise as ``NEXT_FROM_RULE``."""
    COME_HOME = "come home"
    """Order LAND for a drone found again after it was lost: its target went back to pendings when it
    was lost, and what it flew since is unknown, so it takes no more; its mission time runs again."""
    LEAVE = "leave"
    """It has left the patrol (landed or lost): its mission time ends."""
    REPLAN = "replan"
    """Online, the deliberation restarts once the events that came together are all in."""


@dataclass(frozen=True)
class Rule:
    """A row of the table: the drone's new status and the actions, in order."""

    status: DroneStatus
    actions: tuple[Action, ...]
    of_task: bool = False
    """The event is about the drone's current task: it must name that target, else it is ignored."""


WAITING, TAKING_OFF, FLYING, HOLDING, LANDING = (DroneStatus.WAITING, DroneStatus.TAKING_OFF, DroneStatus.FLYING,
                                                  DroneStatus.HOLDING, DroneStatus.LANDING)
RULES: dict[tuple[DroneStatus, Event], Rule] = {
    (WAITING, Event.READY): Rule(TAKING_OFF, (Action.TAKE_OFF, Action.REPLAN)),
    (TAKING_OFF, Event.FLYING): Rule(FLYING, (Action.NEXT_FROM_PLAN, Action.REPLAN)),
    (FLYING, Event.SUCCESS): Rule(FLYING, (Action.COMPLETE, Action.NEXT_FROM_PLAN, Action.REPLAN), of_task=True),
    (FLYING, Event.FAIL): Rule(FLYING, (Action.GIVE_BACK, Action.AWAIT_PLAN, Action.REPLAN), of_task=True),
    **{(status, Event.LOST_AC): Rule(DroneStatus.LOST, (Action.GIVE_BACK, Action.LEAVE, Action.REPLAN))
       for status in (WAITING, TAKING_OFF, FLYING, HOLDING, LANDING)},
    (LANDING, Event.LANDED): Rule(DroneStatus.LANDED, (Action.LEAVE,)),
    (DroneStatus.LOST, Event.FOUND_AC): Rule(LANDING, (Action.COME_HOME,)),
}
"""(status, event) -> rule. A holding drone's only event is LOST_AC: a plan or a state releases it."""

"""What every agent's core is to the shells that run it: bus lines in, bus lines out, and a few hooks.

The real-bus shell (:mod:`.shell`), the in-process runner and the journal call these hooks on every
core, without asking whether it has them: a core overrides the ones it needs, the others do nothing.
No I/O and no clock of its own: ``now`` is mission time, given by the shell.
"""

from __future__ import annotations

import logging
from collections import Counter
from collections.abc import Mapping
from types import MappingProxyType


class AgentCore:
    """An agent's logic, as its shells see it."""

    subscriptions: tuple[str, ...] = ()
    """The anchored Ivy patterns of the lines it wants."""
    ticks = False
    """Whether ``tick`` does anything: a shell with nothing to tick waits for lines alone."""

    rejected: Mapping[str, int] = MappingProxyType({})
    """Lines rejected so far, per reason (each counted, logged at a bounded rate: :func:`count_rejection`);
    the shells log the counts when the agent stops."""
    clock: float | None = None
    """The latest mission time read in a message (the shell's clock follows it); None for a core that
    reads no time from its messages."""

    def warm(self) -> None:
        """Before the mission: do once what the first decisions would otherwise pay for."""

    def start(self, now: float) -> list[str]:
        """The first lines, once the peers it waits for are on the bus."""
        return []

    def handle(self, line: str, now: float) -> list[str]:
        """One line in; the lines to send. A malformed line is logged and changes nothing."""
        raise NotImplementedError

    def tick(self, now: float) -> list[str]:
        """Time passes (a few times a second, when ``ticks``)."""
        return []

    def settle(self, now: float) -> list[str]:
        """No line is waiting: the lines that came together have all been handled."""
        return []

    def joined(self, agent: str, now: float) -> list[str]:
        """An agent joined the bus after this one started."""
        return []


LOGGED = 100
"""Rejections of one reason logged each, before only one in this many is (a flood costs a counter)."""


def count_rejection(counts: Counter[str], reason: str, log: logging.Logger, message: str, *args: object) -> None:
    """Count a rejected line under ``reason`` and log it: each of the first :data:`LOGGED` of that
    reason, then one in :data:`LOGGED` (with the count), so junk on the bus cannot fill the log."""
    counts[reason] += 1
    n = counts[reason]
    if n <= LOGGED or n % LOGGED == 0:
        log.warning(f"rejected ({reason}, {n} so far): {message}", *args)

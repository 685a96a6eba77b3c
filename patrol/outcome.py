"""How a mission went, whichever way it was flown (in-process, over the bus, read back from a journal)."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, NamedTuple

from .agents.reactive.core import Reactive
from .agents.vocabulary import DroneStatus


@dataclass
class Outcome:
    """Per-drone mission times (take-off to landing; None for a lost drone), what was done and left."""

    mode: str
    scenario: str
    drone_times: dict[int, float | None]
    done: list[str]
    left: list[str]
    finished: bool
    decisions: dict[str, int] = field(default_factory=dict)
    """How many targets were given from a plan and how many by the decision rule."""
    events: list[tuple[float, int, str, str]] = field(default_factory=list)
    wall: float = 0.0
    run_dir: Path | None = None
    lost: dict[int, float] = field(default_factory=dict)
    """Mission time at which each lost drone was counted out of the patrol."""

    @classmethod
    def of(cls, core: Reactive, scenario: str = "", **more: Any) -> Outcome:
        left = sorted(core.pending | {d.target for d in core.drones.values() if d.target})
        lost = {d.id: d.finished for d in core.drones.values()
                if d.status == DroneStatus.LOST and d.finished is not None}
        return cls(core.mode, scenario, core.mission_times(), list(core.done), left, core.finished,
                   dict(core.decisions), lost=lost, **more)

    @property
    def makespan(self) -> float | None:
        times = [t for t in self.drone_times.values() if t is not None]
        return max(times) if times else None

    def table(self) -> str:
        from .tables import table

        rows = [(d, f"{t:.1f}" if t is not None else f"lost at {self.lost[d]:.0f} s" if d in self.lost else "—")
                for d, t in sorted(self.drone_times.items())]
        text = table(("drone", "mission time (s)"), rows, "rr")
        text += f"\n\nmakespan {self.makespan:.1f} s" if self.makespan is not None else "\n\nno drone landed"
        text += f"   targets done {len(self.done)}, left {len(self.left)}"
        return text + (f" ({' '.join(self.left)})" if self.left else "")

    def to_json(self) -> dict:
        return {"mode": self.mode, "scenario": self.scenario, "makespan": self.makespan,
                "drone_times": {str(k): v for k, v in self.drone_times.items()}, "done": self.done,
                "left": self.left, "finished": self.finished, "decisions": self.decisions,
                "lost": {str(k): v for k, v in self.lost.items()}}


class Bar(NamedTuple):
    """One task of a drone on the Gantt chart: from its order to the event that ended it."""

    start: float
    end: float
    target: str
    """The target, or "" for take-off and landing."""
    order: str
    outcome: str
    """The event that ended it: SUCCESS, FAIL, LOST_AC (the task was cut), FLYING, LANDED."""

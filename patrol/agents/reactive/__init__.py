"""The reactive agent: pendings, the event rules, the fallback decision rule, the mission journal."""

from .core import MODES, Reactive

__all__ = ["MODES", "Reactive"]

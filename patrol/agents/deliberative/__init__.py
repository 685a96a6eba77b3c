"""The deliberative agent and its anytime solvers (greedy, exact, LNS)."""

from .result import Result
from .solve import METHODS, solve

__all__ = ["METHODS", "Result", "solve"]

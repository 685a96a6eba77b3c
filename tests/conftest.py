"""Shared fixtures: the team's real data beside the checkout, and the default mission built once."""

from __future__ import annotations

from pathlib import Path

import pytest

from patrol.agents.mission import Mission
from patrol.agents.missionfile import default_mission
from patrol.agents.problem import Problem
from patrol.agents.timing import TimeTable, time_table

SHARED = Path(__file__).resolve().parents[2] / "shared"


@pytest.fixture(scope="session")
def shared() -> Path:
    """../shared of the checkout (real Paparazzi data and benchmarks); the tests need it."""
    if not SHARED.is_dir():
        pytest.fail(f"the shared data folder is missing: {SHARED}")
    return SHARED


@pytest.fixture(scope="session")
def mission() -> Mission:
    """The default mission (Table 2's, on the MAV07 field); frozen, so one for the whole session."""
    return default_mission()


@pytest.fixture(scope="session")
def problem(mission: Mission) -> Problem:
    """The default mission before take-off: every drone at home, every target pending."""
    return Problem.initial(mission)


@pytest.fixture(scope="session")
def table(problem: Problem) -> TimeTable:
    """The default mission's time table (tests must not write into its arrays)."""
    return time_table(problem)

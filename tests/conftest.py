"""Shared fixtures: the team's real data beside the checkout, and the default mission built once."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from patrol.agents.mission import Mission
from patrol.agents.missionfile import default_mission
from patrol.agents.problem import Problem
from patrol.agents.timing import TimeTable, time_table

SHARED = Path(__file__).resolve().parents[2] / "shared"
FAST_LOOP = "not bus"
"""The fast loop's marker expression: its tests run on every core (pytest-xdist)."""


@pytest.hookimpl(tryfirst=True)
def pytest_configure(config: pytest.Config) -> None:
    """``pytest -m "not bus"`` runs on every core: those tests are CPU-bound and independent of one
    another. The whole suite stays on one process: the bus tests start real processes and time them,
    and sharing the cores with other tests would make them slower and less certain. ``-n`` given on
    the command line (``-n 0`` for one process) wins."""
    if config.option.markexpr.strip() != FAST_LOOP or config.pluginmanager.getplugin("xdist") is None:
        return
    if getattr(config.option, "numprocesses", None) is None and not os.environ.get("PYTEST_XDIST_WORKER"):
        workers = os.cpu_count() or 1
        config.option.numprocesses, config.option.dist, config.option.tx = workers, "load", ["popen"] * workers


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

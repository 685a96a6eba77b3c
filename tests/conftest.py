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
BUS_WORKERS = 4
"""At most this many workers when bus tests are in the run: each real-process mission takes about
40 % of a core (its clocks wait), so two run side by side on 2 cores as fast as one alone."""


@pytest.hookimpl(tryfirst=True)
def pytest_configure(config: pytest.Config) -> None:
    """Tests run on the machine's cores (pytest-xdist), one worker each, up to ``BUS_WORKERS`` for a
    run with bus tests (its missions are timed on wall clocks, and a starved one is slower and less
    certain); ``-m "not bus"`` (CPU-bound, independent tests) takes every core. On one core, one
    process. ``-n`` given on the command line (``-n 0`` for one process) wins."""
    if config.pluginmanager.getplugin("xdist") is None or os.environ.get("PYTEST_XDIST_WORKER"):
        return
    if getattr(config.option, "numprocesses", None) is not None:
        return
    cores = os.cpu_count() or 1
    workers = cores if config.option.markexpr.strip() == "not bus" else min(cores, BUS_WORKERS)
    if workers > 1:
        config.option.numprocesses, config.option.dist, config.option.tx = workers, "worksteal", ["popen"] * workers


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

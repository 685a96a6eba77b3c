"""Regenerate the recorded runs tests/test_recordings.py checks: ``python -m patrol.recordings.make_fixtures``.

The default mission under scenarios 0 and 3 (online mode), in-process, only the lines some part
subscribes to, gzip: tests/data/scenario{0,3}.rec.gz. Run it after any change to the agents, the
simulator or the flight plan that changes a run on purpose (docs/recordings.md).
"""

from __future__ import annotations

import sys
from pathlib import Path

from ..agents.missionfile import default_mission
from .record import record_run

SCENARIOS = ("scenario0", "scenario3")
FOLDER = Path(__file__).resolve().parents[2] / "tests" / "data"
START = 1_797_000_000.0
"""The Unix time (2026-12-11) the fixtures say their runs began: the same every time they are made,
so a fixture changes only when the run does."""


def fixture(scenario: str, folder: Path = FOLDER) -> Path:
    """Where the recording of ``scenario`` lives."""
    return folder / f"{scenario}.rec.gz"


def main(folder: Path = FOLDER) -> int:
    folder.mkdir(parents=True, exist_ok=True)
    for scenario in SCENARIOS:
        path = fixture(scenario, folder)
        n = record_run(default_mission(), scenario, path, heard_only=True, start=START)
        print(f"{path}: {n} lines, {path.stat().st_size // 1024} kB", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())

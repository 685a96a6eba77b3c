"""Nothing is left behind: no temporary folder, no process, after a run in-process or over the bus."""

import os
import signal
import subprocess
import sys
import tempfile
from pathlib import Path

import pytest

from patrol.agents.missionfile import default_mission
from patrol.runner import run_mission


@pytest.fixture
def tmpdir_env(tmp_path, monkeypatch):
    """An empty folder as TMPDIR, for this process (tempfile reads it once) and the ones it starts."""
    folder = tmp_path / "tmp"
    folder.mkdir()
    monkeypatch.setenv("TMPDIR", str(folder))
    monkeypatch.setattr(tempfile, "tempdir", None)
    return folder


def _processes_of(run_dir: Path, launcher: int | None = None) -> list[str]:
    """The command lines of running processes but ``launcher`` that name ``run_dir`` (its agents do)."""
    found = []
    for proc in Path("/proc").iterdir():
        if not proc.name.isdigit() or int(proc.name) in (os.getpid(), launcher):
            continue
        try:
            cmdline = (proc / "cmdline").read_bytes().replace(b"\0", b" ").decode()
            state = next(l for l in (proc / "status").read_text().splitlines() if l.startswith("State:"))
        except (OSError, StopIteration):
            continue  # gone meanwhile
        if str(run_dir) in cmdline and "zombie" not in state:
            found.append(cmdline)
    return found


def test_an_in_process_run_leaves_no_temporary_folder(tmpdir_env):
    outcome = run_mission(default_mission())
    assert outcome.finished
    assert list(tmpdir_env.iterdir()) == []


@pytest.mark.bus
def test_patrol_run_leaves_no_temporary_folder_and_no_process(tmpdir_env, tmp_path):
    run_dir = tmp_path / "run"
    done = subprocess.run([sys.executable, "-m", "patrol", "run", "--speed", "40", "--out", str(run_dir)],
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stdout + done.stderr
    assert (run_dir / "journal.sqlite").is_file() and (run_dir / "gantt.png").is_file()
    assert _processes_of(run_dir) == []
    assert list(tmpdir_env.iterdir()) == []


@pytest.mark.bus
def test_patrol_run_stopped_by_sigterm_stops_every_process_it_started(tmpdir_env, tmp_path):
    run_dir = tmp_path / "run"
    launcher = subprocess.Popen([sys.executable, "-m", "patrol", "run", "--speed", "40", "--out", str(run_dir)],
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                                env=dict(os.environ, PYTHONUNBUFFERED="1"))
    try:
        shown = []
        for line in launcher.stdout:  # mid-mission: every agent joined, a drone took off
            shown.append(line)
            if "FLYING" in line:
                break
        assert any("FLYING" in line for line in shown), "".join(shown) + launcher.stderr.read()
        assert len(_processes_of(run_dir, launcher.pid)) == 4  # the simulator and the three agents
        launcher.send_signal(signal.SIGTERM)
        launcher.communicate(timeout=60)
    finally:
        if launcher.poll() is None:
            launcher.kill()
            launcher.wait()
    assert launcher.returncode == 128 + signal.SIGTERM  # "patrol: interrupted (SIGTERM)"; Ctrl-C gives 130
    assert _processes_of(run_dir) == []
    assert list(tmpdir_env.iterdir()) == []

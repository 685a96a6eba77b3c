"""Across hosts: a ground segment spread over two machines, as two network namespaces joined by a veth
pair (addresses of the benchmarking range 198.18.0.0/15, an Ivy bus on their broadcast address). The
simulator and the environment agent fly on one, the reactive and deliberative agents plan on the
other; they share only the mission file and the key. Skipped where namespaces cannot be made."""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import time
from collections import Counter
from pathlib import Path

import pytest

from patrol.agents.auth import new_key
from patrol.agents.bus import free_bus
from patrol.agents.environment.core import read_journal
from patrol.agents.flightplan import write_flight_plan
from patrol.agents.missionfile import default_mission, dumps_mission
from patrol.agents.reactive.journal import Journal, JournaledReactive
from patrol.agents.vocabulary import Event
from tests.test_faults import successes

pytestmark = pytest.mark.bus

MISSION = default_mission()
SPEED = 20.0
FLYING, PLANNING = ("198.18.0.1/24", "198.18.0.2/24")
BROADCAST = "198.18.0.255"


def _ip(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(["ip", *args], capture_output=True, text=True, timeout=30)


@pytest.fixture
def hosts():
    """Two namespaces ("flying", "planning") joined by a veth pair; removed, with every process started
    in them, whatever the test does. Yields a function that starts ``python -m patrol ...`` in one."""
    if shutil.which("ip") is None:
        pytest.skip("no `ip` command (iproute2) to make network namespaces")
    if os.geteuid() != 0:
        pytest.skip("network namespaces need root")
    tag = f"pf{os.getpid() % 100000}"
    names = {"flying": f"{tag}fly", "planning": f"{tag}plan"}
    procs: list[subprocess.Popen] = []
    made: list[str] = []
    try:
        for ns in names.values():
            done = _ip("netns", "add", ns)
            if done.returncode != 0:
                pytest.skip(f"`ip netns add` failed: {done.stderr.strip()}")
            made.append(ns)
        steps = [("link", "add", f"{tag}a", "type", "veth", "peer", "name", f"{tag}b"),
                 ("link", "set", f"{tag}a", "netns", names["flying"]),
                 ("link", "set", f"{tag}b", "netns", names["planning"])]
        for ns, dev, addr in ((names["flying"], f"{tag}a", FLYING), (names["planning"], f"{tag}b", PLANNING)):
            steps += [("-n", ns, "addr", "add", addr, "broadcast", BROADCAST, "dev", dev),
                      ("-n", ns, "link", "set", "lo", "up"), ("-n", ns, "link", "set", dev, "up")]
        for step in steps:
            done = _ip(*step)
            if done.returncode != 0:
                pytest.skip(f"`ip {' '.join(step)}` failed: {done.stderr.strip()}")

        def start(host: str, log: Path, *args: str) -> subprocess.Popen:
            with open(log, "w") as out:
                procs.append(subprocess.Popen(["ip", "netns", "exec", names[host], sys.executable, "-m", "patrol",
                                               *args], stdout=out, stderr=subprocess.STDOUT, start_new_session=True,
                                              env=dict(os.environ, PYTHONUNBUFFERED="1")))
            return procs[-1]

        yield start
    finally:
        for p in procs:
            if p.poll() is None:
                os.killpg(p.pid, signal.SIGTERM)
        for p in procs:
            try:
                p.wait(timeout=10)
            except subprocess.TimeoutExpired:
                os.killpg(p.pid, signal.SIGKILL)
                p.wait()
        for ns in made:
            _ip("netns", "del", ns)  # its end of the veth pair goes with it


def _down(journal: Path) -> bool:
    """Whether the journal says every drone has landed or is lost."""
    if not journal.exists():
        return False
    try:
        view = read_journal(journal)
    except ValueError:
        return False  # not written yet
    final = {Event.LANDED, Event.LOST_AC}
    return all(view.drones.get(d.id) is not None and view.drones[d.id].event in final for d in MISSION.drones)


def test_a_ground_segment_over_two_hosts_completes_the_mission(hosts, tmp_path):
    bus = f"{BROADCAST}:{free_bus().rsplit(':', 1)[1]}"
    mission, key = tmp_path / "mission.toml", new_key(tmp_path / "patrol.key")
    mission.write_text(dumps_mission(MISSION))
    plans = tmp_path / "plans"
    plans.mkdir()
    plan = write_flight_plan(MISSION, plans / "flight_plan.xml")
    journal = tmp_path / "journal.sqlite"
    common = ("--mission", str(mission), "-b", bus, "--key", str(key), "--speed", str(SPEED))
    hosts("planning", tmp_path / "deliberative.log", "deliberative", *common)
    hosts("planning", tmp_path / "reactive.log", "reactive", *common, "--mode", "online", "--journal", str(journal))
    hosts("flying", tmp_path / "environment.log", "environment", *common, "--flight-plans", str(plans))
    sim = hosts("flying", tmp_path / "sim.log", "sim", *common, "--scenario", "scenario0", "--flight-plan", str(plan),
                "--status", "0")
    deadline = time.monotonic() + 150
    while not _down(journal) and time.monotonic() < deadline and sim.poll() is None:
        time.sleep(0.5)  # polling the journal the planning host writes: no bus reaches the test's namespace
    logs = "\n".join(f"--- {p.name}\n{p.read_text()[-1500:]}" for p in sorted(tmp_path.glob("*.log")))
    assert _down(journal), logs
    assert successes(tmp_path) == Counter({t.id: 1 for t in MISSION.targets}), logs
    log = Journal(journal)
    try:
        replayed = JournaledReactive(MISSION, "online", log)
        assert replayed.finished and sorted(replayed.done) == sorted(t.id for t in MISSION.targets)
        assert all(t is not None for t in replayed.mission_times().values())
    finally:
        log.close()

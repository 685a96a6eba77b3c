"""The command line, as a user runs it (real processes, exit codes, output formats)."""

import json
import subprocess
import sys

import pytest

from patrol.agents.missionfile import loads_mission

pytestmark = pytest.mark.bus  # real `python -m patrol` processes


def patrol(*args, timeout=300):
    return subprocess.run([sys.executable, "-m", "patrol", *args], capture_output=True, text=True,
                          timeout=timeout)


def test_generate_is_deterministic_per_seed_and_feasible():
    a, b, c = patrol("generate", "MAV3-14", "--seed", "4"), patrol("generate", "MAV3-14", "--seed", "4"), \
        patrol("generate", "MAV3-14", "--seed", "5")
    assert a.returncode == b.returncode == c.returncode == 0
    assert a.stdout == b.stdout and a.stdout != c.stdout
    mission = loads_mission(a.stdout)
    assert len(mission.drones) == 3 and len(mission.targets) == 14
    kinds = {t.kind.value for t in mission.targets}
    assert kinds == {"identify", "drop", "scan"}
    assert len({d.airspeed for d in mission.drones}) > 1 or len({d.balls for d in mission.drones}) > 1


def test_generate_writes_a_file(tmp_path):
    out = tmp_path / "m.toml"
    run = patrol("generate", "MAV2-08", "-o", str(out))
    assert run.returncode == 0 and loads_mission(out.read_text()).targets


@pytest.mark.parametrize("bad", ["MAV-3", "MAV3-x", "FOO"])
def test_generate_rejects_bad_names(bad):
    run = patrol("generate", bad)
    assert run.returncode == 2 and "MAV3-14" in run.stderr and "Traceback" not in run.stderr


def test_solve_json_has_the_promised_keys(tmp_path):
    mission = tmp_path / "m.toml"
    patrol("generate", "MAV2-08", "--seed", "1", "-o", str(mission))
    run = patrol("solve", str(mission), "--method", "exact", "--json", "-q")
    assert run.returncode == 0, run.stderr
    out = json.loads(run.stdout)
    for key in ("makespan", "lower_bound", "optimal", "routes", "drone_times", "trace"):
        assert key in out
    assert out["optimal"] is True and out["lower_bound"] == pytest.approx(out["makespan"])
    targets = loads_mission(mission.read_text()).targets
    assert sorted(t for r in out["routes"].values() for t in r) == sorted(t.id for t in targets)
    assert max(out["drone_times"].values()) == pytest.approx(out["makespan"])
    assert all(len(p) == 2 for p in out["trace"]) and out["trace"][-1][1] == pytest.approx(out["makespan"])


def test_solve_prints_a_plan_table():
    run = patrol("solve", "--method", "greedy", "-q")
    assert run.returncode == 0
    assert "makespan" in run.stdout and "route" in run.stdout


def test_bench_mtsplib_json_format(shared):
    run = patrol("bench", "mtsplib", "--only", "eil51-m7", "--time-limit", "1", "--jobs", "1", "--json",
                 "--dir", str(shared / "benchmarks" / "mtsplib"))
    assert run.returncode == 0, run.stderr
    out = json.loads(run.stdout)
    assert set(out) == {"eil51-m7"} and set(out["eil51-m7"]) == {"patrol", "ortools"}
    assert 100 < out["eil51-m7"]["patrol"] < 200


def test_bad_arguments_are_usage_errors():
    for args in (("solve", "--time-limit", "-1"), ("run", "--speed", "0"), ("bench", "table1", "--instances", "X")):
        run = patrol(*args)
        assert run.returncode == 2 and "Traceback" not in run.stderr, args


def test_bench_latency_counts_one_order_per_event_that_calls_for_one():
    """A small patrol over the real bus: each drone's READY, FLYING and SUCCESS events get their order."""
    run = patrol("bench", "latency", "--drones", "3", "--targets", "4", "--speed", "20", "--seeds", "0", "--json")
    assert run.returncode == 0, run.stderr
    figures = json.loads(run.stdout)
    # 3 READY and 3 FLYING, then a SUCCESS per target (the last of each drone answered by LAND); an
    # event answered by a hold, or followed by another before the launcher heard an order, apart.
    assert figures["events"] + figures["holds"] + figures["unseen"] == 3 + 3 + 4 and figures["events"] >= 6
    assert 0 <= figures["p50_ms"] <= figures["p99_ms"] <= figures["max_ms"] and figures["max_ms"] > 0
    assert "after SUCCESS" in run.stderr


def test_bench_fidelity_flies_a_generated_mission_or_a_file_and_refuses_a_bad_one(tmp_path):
    run = patrol("bench", "fidelity", "--mission", "MAV2-08", "--json")
    assert run.returncode == 0, run.stderr
    tasks = [words for words in map(str.split, run.stderr.splitlines())
             if len(words) > 2 and words[2] in ("identify", "drop", "scan")]
    assert len(tasks) == 8 and "MAV2-08" in run.stderr, run.stderr  # every target flown and compared
    assert json.loads(run.stdout)["task"]["n"] >= 7  # (a drop whose gos all end at once has no proportion)
    mission = tmp_path / "m.toml"
    patrol("generate", "MAV2-06", "-o", str(mission))
    run = patrol("bench", "fidelity", "--mission", str(mission), "--json")
    assert run.returncode == 0 and json.loads(run.stdout)["task"]["n"] >= 5, run.stderr
    for bad in ("MAV0-3", str(tmp_path / "none.toml")):
        run = patrol("bench", "fidelity", "--mission", bad)
        assert run.returncode == 2 and "Traceback" not in run.stderr, run.stderr

"""Our lines authenticated: the Signer and Verifier, the key files, the bus shell's gate, and a
stranger on a real patrol's bus."""

import io
import logging
import os
import re
import stat
import subprocess
import sys
import threading

import pytest

from patrol.agents.auth import (KeyFileError, Reason, Rejected, Signer, Verifier, WINDOW, load_key, new_key,
                                ours)
from patrol.agents.bus import IvyBus, free_bus
from patrol.agents.missionfile import default_mission
from patrol.agents.protocol import DELIBERATIVE, ENVIRONMENT, EVENT, ORDER, PLAN, PLAN_REQUEST, REACTIVE
from patrol.agents.reactive.core import Reactive
from patrol.agents.vocabulary import Event, Order
from patrol.launch import Patrol, watch
from tests.test_environment import env, events, names, telemetry  # noqa: F401 (env: a fixture)

KEY = bytes(range(32))
OTHER_KEY = bytes(32)
MISSION = default_mission()
LINE = "patrol_env PATROL_EVENT 3 1 READY - 12.500"


class Clock:
    """Wall time the test moves by hand."""

    def __init__(self, t: float = 1_700_000_000.0) -> None:
        self.t = t

    def __call__(self) -> float:
        return self.t


@pytest.fixture
def clock():
    return Clock()


def reason(verifier: Verifier, line: str) -> Reason:
    with pytest.raises(Rejected) as e:
        verifier.check(line)
    return e.value.reason


def test_a_signed_line_is_verified_and_stripped_back_to_what_was_formatted(clock):
    signer, verifier = Signer(KEY, clock), Verifier(KEY, clock=clock)
    signed = signer.sign(LINE)
    assert signed.startswith(LINE + " ~") and len(signed.split()) == len(LINE.split()) + 1
    assert re.match(EVENT.pattern(), signed)  # the anchored subscriptions still match
    assert verifier.verify(signed) == LINE
    assert verifier.rejected == {}


def test_paparazzi_lines_pass_unchanged_and_unsigned(clock):
    ground = "ground NAV_STATUS 1 4 1 35 12 43.5634567 1.4815678 0.0 185.0 90.0 120.5"
    assert not ours(ground) and ours(LINE)
    assert Signer(KEY, clock).sign(ground) == ground
    assert Verifier(KEY, clock=clock).verify(ground) == ground


def test_an_altered_field_a_wrong_key_and_a_missing_trailer_are_rejected(clock):
    signer, verifier = Signer(KEY, clock), Verifier(KEY, clock=clock)
    signed = signer.sign(LINE)
    assert reason(verifier, signed.replace(" READY ", " LANDED ")) is Reason.BAD_MAC
    assert reason(verifier, signed.replace("patrol_env", "patrol_envy", 1)) is Reason.BAD_MAC
    assert reason(verifier, Signer(OTHER_KEY, clock).sign(LINE)) is Reason.BAD_MAC
    assert reason(verifier, LINE) is Reason.UNSIGNED
    for trailer in ("~nonsense", "~a.1.2.", "~a.¹.2.x", "~a.1.2.é", "~a.-1.2.x", "~a..2.x", "~.1.2.x"):
        assert reason(verifier, f"{LINE} {trailer}") is Reason.BAD_MAC, trailer
    assert verifier.verify(signed) == LINE  # none of those moved the sender's sequence on


def test_a_replay_is_rejected_and_so_is_an_older_line_of_the_same_boot(clock):
    signer, verifier = Signer(KEY, clock), Verifier(KEY, clock=clock)
    first, second = signer.sign(LINE), signer.sign(LINE)
    assert first != second
    assert verifier.verify(second) == LINE
    clock.t += 1.0
    assert reason(verifier, second) is Reason.REPLAY
    assert reason(verifier, first) is Reason.REPLAY  # never seen, but behind one that was


def test_sequence_numbers_are_per_sender(clock):
    signer, verifier = Signer(KEY, clock), Verifier(KEY, clock=clock)
    order = "patrol_reactive PATROL_ORDER 1 1 TOFF - 0.0 0.0 0.0 0.0 0.0 0.000"
    lines = [signer.sign(LINE), signer.sign(order), signer.sign(LINE)]
    assert [line.split()[-1].split(".")[1] for line in lines] == ["1", "1", "2"]
    assert [verifier.verify(line) for line in lines] == [LINE, order, LINE]


def test_a_stale_line_is_rejected_and_so_is_one_from_the_future(clock):
    signer, verifier = Signer(KEY, clock), Verifier(KEY, clock=clock)
    old = signer.sign(LINE)
    clock.t += WINDOW + 1
    assert reason(verifier, old) is Reason.STALE
    early = Signer(KEY, Clock(clock.t + WINDOW + 1)).sign(LINE)
    assert reason(verifier, early) is Reason.STALE
    assert verifier.verify(signer.sign(LINE)) == LINE  # the sender's next line, fresh


def test_a_restarted_sender_is_accepted_but_a_replay_of_its_former_life_is_not(clock):
    verifier = Verifier(KEY, clock=clock)
    before = Signer(KEY, clock)
    old_lines = [before.sign(LINE) for _ in range(3)]
    assert all(verifier.verify(line) == LINE for line in old_lines)
    clock.t += 2.0
    after = Signer(KEY, clock)  # a new process: a new boot id, its sequence starts again at 1
    assert after.boot != before.boot
    assert verifier.verify(after.sign(LINE)) == LINE
    assert reason(verifier, old_lines[-1]) is Reason.REPLAY  # within the window: its boot is remembered
    clock.t += WINDOW + 1
    assert reason(verifier, old_lines[-1]) is Reason.STALE  # after it: too old
    assert verifier.verify(after.sign(LINE)) == LINE


def test_rejections_are_counted_per_reason_and_a_flood_logs_a_few_lines(clock, caplog):
    signer, verifier = Signer(KEY, clock), Verifier(KEY, clock=clock, log_every=10.0, burst=3)
    replayed = signer.sign(LINE)
    verifier.verify(replayed)
    with caplog.at_level(logging.WARNING, logger="patrol.auth"):
        for _ in range(1000):
            assert verifier.verify(LINE) is None
        verifier.verify(replayed)
        assert len(caplog.records) == 3
        clock.t += 10.0
        verifier.verify(replayed)
    assert verifier.rejected == {Reason.UNSIGNED: 1000, Reason.REPLAY: 2}
    assert verifier.summary() == "unsigned 1000, replay 2"
    assert len(caplog.records) == 5  # the summary of the quiet ones, then the next one
    assert "998 more line(s) of ours rejected (unsigned 997, replay 1)" in caplog.records[3].getMessage()


# -- key files -------------------------------------------------------------------------------------

def test_a_new_key_is_readable_by_its_owner_only_and_is_not_overwritten(tmp_path):
    path = new_key(tmp_path / "patrol.key")
    assert stat.S_IMODE(path.stat().st_mode) == 0o600
    key = load_key(path)
    assert len(key) == 32
    with pytest.raises(KeyFileError, match="exists already"):
        new_key(path)
    assert load_key(path) == key
    new_key(path, force=True)
    assert load_key(path) != key and stat.S_IMODE(path.stat().st_mode) == 0o600
    with pytest.raises(KeyFileError, match="does not exist"):
        new_key(tmp_path / "nowhere" / "patrol.key")


def test_a_key_readable_by_others_or_not_a_key_is_refused(tmp_path):
    path = new_key(tmp_path / "patrol.key")
    os.chmod(path, 0o640)
    with pytest.raises(KeyFileError, match=r"open to others \(mode 0640\).*chmod 600"):
        load_key(path)
    bad = tmp_path / "bad.key"
    bad.write_text("not hex\n")
    os.chmod(bad, 0o600)
    with pytest.raises(KeyFileError, match="not a patrol key"):
        load_key(bad)
    with pytest.raises(KeyFileError, match="cannot read"):
        load_key(tmp_path / "missing.key")


def _patrol(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "patrol", *args], capture_output=True, text=True, timeout=60)


def test_the_command_line_makes_keys_and_refuses_open_ones(tmp_path):
    path = tmp_path / "patrol.key"
    made = _patrol("key", "new", "-o", str(path))
    assert made.returncode == 0, made.stderr
    assert stat.S_IMODE(path.stat().st_mode) == 0o600
    again = _patrol("key", "new", "-o", str(path))
    assert again.returncode == 2 and "--force" in again.stderr and "Traceback" not in again.stderr
    os.chmod(path, 0o644)
    refused = _patrol("environment", "--key", str(path))
    assert refused.returncode == 2 and "chmod 600" in refused.stderr and "Traceback" not in refused.stderr


# -- the shell's gate in front of the cores ---------------------------------------------------------

def through(bus: IvyBus, core, line: str, now: float = 0.0) -> list[str]:
    """What the shell does with a line from the bus: the bus's gate, then the core, if it passed."""
    bus.receive(line)
    out = []
    while (passed := bus.get(timeout=0)) is not None:
        out += core.handle(passed, now)
    return out


@pytest.fixture
def gate():
    """Buses of the environment and the reactive agent, never started: lines are handed to them."""
    buses = {name: IvyBus(name, free_bus(), key=KEY) for name in (ENVIRONMENT, REACTIVE)}
    yield buses
    for bus in buses.values():
        bus.stop()


def test_a_forged_high_seq_order_stops_at_the_shell_and_the_genuine_orders_are_obeyed(env, gate):  # noqa: F811
    """Before authentication, a stranger's ``PATROL_ORDER 1000000`` made the environment drop every
    genuine order for the drone (their sequence numbers were below it)."""
    bus, stranger = gate[ENVIRONMENT], Signer(OTHER_KEY)
    assert events(telemetry(env, 1, 0.0, 0)) == [(1, Event.READY, "-")]
    forged = ORDER.format(1_000_000, 1, Order.LAND, "-", 0, 0, 0, 0, 0, 0.0)
    for line in (forged, stranger.sign(forged), forged + " ~0.1.2.3"):
        assert through(bus, env, line) == []
    assert bus.rejected == {Reason.UNSIGNED: 1, Reason.BAD_MAC: 2}
    genuine = Signer(KEY).sign(ORDER.format(1, 1, Order.TOFF, "-", 0, 0, 0, 0, 0, 0.0))
    assert "JUMP_TO_BLOCK" in names(through(bus, env, genuine))


def test_a_forged_high_version_plan_stops_at_the_shell_and_later_plans_are_taken(gate):
    """Before authentication, a stranger's ``PATROL_PLAN 1000000000`` locked out every genuine plan
    (older versions than the one held are ignored)."""
    bus, reactive = gate[REACTIVE], Reactive(MISSION, "online")
    (request,) = [line for line in reactive.start(0.0) if line.split()[1] == PLAN_REQUEST.name]
    asked = PLAN_REQUEST.parse(request).version  # a plan is taken only for a version asked for
    forged = PLAN.format(1_000_000_000, 1.0, 1.0, 1, "1:;2:;3:")
    for line in (forged, Signer(OTHER_KEY).sign(forged)):
        assert through(bus, reactive, line) == []
    assert reactive.plan is None
    assert bus.rejected == {Reason.UNSIGNED: 1, Reason.BAD_MAC: 1}
    through(bus, reactive, Signer(KEY).sign(PLAN.format(asked, 500.0, 400.0, 0, "1:;2:;3:")))
    assert reactive.plan is not None and reactive.plan.version == asked


# -- a stranger on a real patrol's bus --------------------------------------------------------------

@pytest.mark.bus
def test_a_stranger_on_the_bus_cannot_land_a_drone_nor_lock_out_plans(tmp_path):
    patrol = Patrol(MISSION, "scenario0", "online", 25.0, free_bus(), tmp_path / "run")
    intruder = IvyBus("intruder", patrol.bus)  # ivy-python, no key: it may send anything it likes
    captured: list[str] = []
    intruder.subscribe(ORDER.pattern())
    try:
        intruder.start()
        patrol.start()
        assert intruder.wait_for(ENVIRONMENT, REACTIVE, DELIBERATIVE, "patrol_run", timeout=60)
        attacked = threading.Event()

        def attack(line: str) -> bool:
            """At the first take-off event: replay a genuine order, alter one, forge an order and a plan."""
            if attacked.is_set() or line.split()[1] != EVENT.name or EVENT.parse(line).event != "FLYING":
                return False
            while (raw := intruder.get(timeout=0)) is not None:
                captured.append(raw)
            assert captured and " ~" in captured[0]  # genuine orders go out signed
            altered = captured[0].split()
            altered[3] = "LAND" if altered[3] != "LAND" else "TOFF"
            sent = [intruder.send(captured[0]),  # replay
                    intruder.send(" ".join(altered)),
                    intruder.send(ORDER.format(1_000_000, 1, "LAND", "-", 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)),
                    intruder.send(PLAN.format(1_000_000_000, 1.0, 1.0, 1, "1:;2:;3:"))]
            assert all(n > 0 for n in sent), sent  # each reached an agent of ours
            attacked.set()
            return False

        assert watch(patrol, io.StringIO(), timeout=180, observer=lambda line, _: attack(line))
        assert attacked.is_set()
    finally:
        intruder.stop()
        patrol.stop()
    outcome = patrol.outcome()
    assert outcome.finished and sorted(outcome.done) == sorted(t.id for t in MISSION.targets)
    # The launcher hears orders too: it rejected the replayed, the altered and the forged one.
    assert patrol.monitor.rejected == {Reason.REPLAY: 1, Reason.BAD_MAC: 1, Reason.UNSIGNED: 1}
    env_log = (tmp_path / "run" / "environment.log").read_text()
    reactive_log = (tmp_path / "run" / "reactive.log").read_text()
    assert "lines of ours rejected: unsigned 1, bad_mac 1, replay 1" in env_log
    assert "lines of ours rejected: unsigned 1" in reactive_log

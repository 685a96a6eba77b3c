"""A patrol that mixes the links (docs/mavlink.md, "A mixed patrol"): drone 2 on MAVLink, the others on
Paparazzi. The environment core driven with lines, each simulator flying its own drones, the
launcher's processes, and ``patrol run`` end to end."""

from dataclasses import replace

import pytest

from patrol.agents import mavmission as mm
from patrol.agents.bus import free_bus
from patrol.agents.environment.core import Environment
from patrol.agents.environment.mavlink import LINE, MavlinkLink
from patrol.agents.environment.paparazzi import PaparazziLink
from patrol.agents.flightplan import write_flight_plan
from patrol.agents.mavmission import mavlink
from patrol.agents.missionfile import default_mission
from patrol.agents.reactive.journal import Journal
from patrol.agents.protocol import AP_STATUS, CONFIG, EVENT, FLIGHT_PARAM, NAV_STATUS, ORDER, format_answer
from patrol.agents.vocabulary import Event, Order
from patrol.launch import DONE, MIXED_SIM, Patrol, exit_code, launch
from patrol.runner import run_mission
from patrol.sim.scenario import Crash, Scenario, load_scenario
from patrol.sim.simulator import Simulator
from tests.test_mavlink_run import TIMED_SPEED, TOLERANCE

DEFAULT = default_mission()
MIXED = replace(DEFAULT, drones=tuple(replace(d, link="mavlink") if d.id == 2 else d for d in DEFAULT.drones))
"""The default mission with drone 2 on MAVLink; 1 and 3 left to the run (Paparazzi by default)."""
EPOCH = 1_700_000_000.0
"""Per-drone mission times of the mixed run within 5 % of the in-process (Ivy) run's."""


class Clock:
    def __init__(self) -> None:
        self.wall = 0.0

    def __call__(self) -> float:
        return self.wall


def events(lines: list[str]) -> list[tuple[int, str]]:
    return [(e.ac_id, e.event) for e in (EVENT.parse(line) for line in lines if line.split()[1] == EVENT.name)]


def datagrams(lines: list[str]) -> list:
    """The MAVLink messages in the core's datagram lines."""
    return [m for line in lines if line.startswith(LINE)
            for m in mm.datagram(mm.parser(0, 0), bytes.fromhex(line.split()[2]))[0]]


def ground(env: Environment, ac: int, t: float, block: int = 0) -> list[str]:
    """Paparazzi's ground messages of aircraft ``ac`` at home, in ``block`` (0: the holding point)."""
    lat, lon = DEFAULT.frame.to_latlon(DEFAULT.home.x, DEFAULT.home.y)
    out = env.handle(FLIGHT_PARAM.format(str(ac), 0, 0, 90, lat, lon, 0, 90, 175, 0, 0, EPOCH + t, 0, 0), t)
    out += env.handle(AP_STATUS.format(str(ac), "AUTO2", "COURSE", "WAYPOINT", "ALT", "3D", "OFF", int(t), "OK"), t)
    return out + env.handle(NAV_STATUS.format(str(ac), block, 0, t, t, lat, lon, 0, 225, 0, 0), t)


def vehicle(env: Environment, ac: int, t: float) -> list[str]:
    """A MAVLink vehicle ``ac`` on the ground at home, in AUTO with no mission: heartbeat, time, fix."""
    codec = mm.parser(ac, 1)
    lat, lon = DEFAULT.frame.to_latlon(DEFAULT.home.x, DEFAULT.home.y)
    boot = int(t * 1000) + 1000
    out: list[str] = []
    for msg in (mavlink.MAVLink_heartbeat_message(mavlink.MAV_TYPE_FIXED_WING, mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA,
                                                  0, 10, mavlink.MAV_STATE_STANDBY, 3),
                mavlink.MAVLink_system_time_message(int((EPOCH + t) * 1e6), boot),
                mavlink.MAVLink_extended_sys_state_message(0, mavlink.MAV_LANDED_STATE_ON_GROUND),
                mavlink.MAVLink_global_position_int_message(boot, int(lat * 1e7), int(lon * 1e7),
                                                            int(DEFAULT.ground_alt * 1000), 0, 0, 0, 0, 0)):
        out += env.handle(f"{LINE} 10.0.0.1:5000 {msg.pack(codec).hex()}", t)
    return out


@pytest.fixture
def env(tmp_path) -> Environment:
    """The environment of the mixed patrol, Paparazzi's server having listed 1, 2, 3 and served 1 and 3."""
    plan = write_flight_plan(DEFAULT, tmp_path / "flight_plan.xml")
    e = Environment(MIXED, request_prefix="42", flight_plans=(tmp_path,))
    e.links["mavlink"].clock = Clock()  # type: ignore[union-attr]
    first = e.start(0.0)
    assert [line.split()[2] for line in first if not line.startswith(LINE)] == ["AIRCRAFTS_REQ"]
    assert [m.get_type() for m in datagrams(first)] == ["HEARTBEAT"]  # both links start
    out = e.handle("42_1 ground AIRCRAFTS 1,2,3,", 0.0)
    assert [line.split()[-1] for line in out] == ["1", "3"]  # CONFIG_REQ: drone 2 is not Paparazzi's
    for i, line in enumerate(out, 2):
        ac = line.split()[-1]
        e.handle(format_answer(f"42_{i}", "ground", CONFIG, ac, f"file://{plan}", "file:///dev/null",
                               "file:///dev/null", "file:///dev/null", "#ff0000", f"ac{ac}"), 0.0)
    return e


def test_each_link_knows_only_its_own_drones(env):
    paparazzi, mav = env.links["paparazzi"], env.links["mavlink"]
    assert isinstance(paparazzi, PaparazziLink) and isinstance(mav, MavlinkLink)
    assert paparazzi.known == {1, 3} and mav.known == {2}
    assert [env.carries_out(n) for n in (1, 2, 3)] == [True, False, True]  # 2: not heard on MAVLink yet
    # Drone 2's ground messages (a stranger's, or a misplaced simulator's) change nothing; nor does
    # drone 1 as a MAVLink vehicle: an unknown system there.
    assert ground(env, 2, 0.0) == [] and 2 not in paparazzi.aircraft
    assert vehicle(env, 1, 0.0) == [] and mav.rejected["unknown system"] >= 1 and 1 not in mav.vehicles
    assert events(ground(env, 1, 0.0)) == [(1, Event.READY)]
    assert events(vehicle(env, 2, 0.0)) == [(2, Event.READY)]
    assert events(ground(env, 3, 0.0)) == [(3, Event.READY)]
    assert all(env.carries_out(n) for n in (1, 2, 3))


def test_orders_are_carried_out_by_the_drones_link(env):
    for n in (1, 3):
        ground(env, n, 0.0)
    vehicle(env, 2, 0.0)
    to_1 = env.handle(ORDER.format(1, 1, Order.TOFF, "-", 0, 0, 0, 0, 0, 0.0), 0.0)
    assert "JUMP_TO_BLOCK" in [line.split()[1] for line in to_1] and not any(line.startswith(LINE) for line in to_1)
    to_2 = env.handle(ORDER.format(2, 2, Order.TOFF, "-", 0, 0, 0, 0, 0, 0.0), 0.0)
    assert [m.get_type() for m in datagrams(to_2)] == ["MISSION_COUNT"] and datagrams(to_2)[0].target_system == 2
    assert not any(line.split()[1] in ("JUMP_TO_BLOCK", "MOVE_WAYPOINT") for line in to_2)
    # The Paparazzi server rejoining the bus: only its drones' commands are sent again.
    again = env.joined("Paparazzi server", 0.0)
    assert again and {line.split()[2] for line in again if line.split()[1] == "JUMP_TO_BLOCK"} == {"1"}
    assert not any(line.startswith(LINE) for line in again)


def test_a_silent_vehicle_is_lost_on_mavlink_and_the_paparazzi_drones_are_not(env):
    mav = env.links["mavlink"]
    for n in (1, 3):
        ground(env, n, 0.0)
    vehicle(env, 2, 0.0)
    mav.clock.wall = 6.0  # type: ignore[union-attr]  # drone 2's heartbeat unheard for 6 wall s
    for n in (1, 3):
        ground(env, n, 1.0)
    assert events(env.tick(1.0)) == [(2, Event.LOST_AC)]
    mav.clock.wall = 20.0  # type: ignore[union-attr]
    assert events(env.tick(2.0)) == []  # said once; 1 and 3 are not MAVLink's to lose


def test_one_link_for_all_is_todays_environment():
    for link in ("paparazzi", "mavlink"):
        env = Environment(DEFAULT, link=link)
        assert list(env.links) == [link] and env.links[link].known == {1, 2, 3}
    assert list(Environment(MIXED, link="mavlink").links) == ["mavlink"]  # --link places 1 and 3 there too
    with pytest.raises(ValueError, match="unknown link"):
        Environment(MIXED, link="carrier pigeon")


def test_a_simulator_flies_its_own_drones_and_their_troubles_only(tmp_path):
    plan = write_flight_plan(DEFAULT, tmp_path / "fp.xml")
    scenario = Scenario(crashes=(Crash(drone=1, at=50.0), Crash(drone=2, at=60.0)))
    sim = Simulator(MIXED, scenario, plan, flies=[2])
    assert set(sim.aircraft) == {"2"}
    lines = [line for _, line in sim.advance(70.0)]  # past drone 1's crash at 50 s: not this simulator's
    assert lines and {line.split()[2] for line in lines if line.split()[1] == "FLIGHT_PARAM"} == {"2"}
    assert sim.aircraft["2"].crashed
    assert set(Simulator(MIXED, scenario, plan).aircraft) == {"1", "2", "3"}  # None: every drone


def test_the_launcher_starts_a_simulator_per_link_and_an_environment_that_reaches_both(tmp_path):
    patrol = Patrol(MIXED, "scenario0", "reactive", 50.0, free_bus(), tmp_path / "run")
    assert patrol.sims == {"sim": "paparazzi", MIXED_SIM: "mavlink"} and patrol.mixed
    assert [d.link for d in patrol.mission.drones] == ["paparazzi", "mavlink", "paparazzi"]  # every process agrees
    sim, vehicles, env = (patrol.commands[n] for n in ("sim", MIXED_SIM, "environment"))
    assert sim[sim.index("--link") + 1] == "paparazzi" and "--flight-plan" in sim and "--endpoint" not in sim
    assert vehicles[vehicles.index("--link") + 1] == "mavlink" and vehicles[vehicles.index("--endpoint") + 1] \
        == patrol.endpoints[0]
    assert env[env.index("--endpoint") + 1] == patrol.endpoints[1] and "--mavlink-key" in env
    assert patrol.states == {"sim": tmp_path / "run" / "sim-state.pickle",
                             MIXED_SIM: tmp_path / "run" / f"{MIXED_SIM}-state.pickle"}
    one = Patrol(DEFAULT, "scenario0", "reactive", 50.0, free_bus(), tmp_path / "one", link="mavlink")
    assert one.sims == {"sim": "mavlink"} and not one.mixed  # today's MAVLink run


def routes(events) -> dict[int, tuple[str, ...]]:
    """Each drone's targets done, in order, from (time, drone, event, target) rows."""
    out: dict[int, tuple[str, ...]] = {}
    for _, ac, event, target in sorted(events, key=lambda e: e[0]):
        out[ac] = out.get(ac, ()) + ((target,) if event == Event.SUCCESS else ())
    return out


def journal_events(run_dir) -> list[tuple[float, int, str, str]]:
    """The events the reactive agent heard, each once."""
    journal = Journal(run_dir / "journal.sqlite")
    try:
        said = [EVENT.parse(row["line"]) for row in journal.rows(direction="in", name=EVENT.name)]
    finally:
        journal.close()
    once = {(e.ac_id, e.seq): e for e in said}  # a repeated event keeps its seq
    return [(e.time, e.ac_id, e.event, e.target) for e in once.values()]


@pytest.mark.bus
def test_a_mixed_patrol_does_every_target_in_the_in_process_runs_times(tmp_path):
    # Reactive mode, as tests/test_mavlink_run.py: no planner racing the clock. Drones 2 and 3 take off
    # together and say FLYING at the same mission time, on two links: which of the two events reaches
    # the reactive agent first is a race, and the first takes the first target. The default
    # mission's drones are identical, so each route done in the mixed run is compared with the same
    # route in the in-process run, whichever drone flew it.
    assert len({replace(d, id=1, name="", link=None) for d in DEFAULT.drones}) == 1  # identical drones
    ivy = run_mission(DEFAULT, load_scenario("scenario0", DEFAULT), "reactive")
    out = tmp_path / "out.txt"
    with open(out, "w") as shown:
        outcome = launch(MIXED, "scenario0", "reactive", TIMED_SPEED, free_bus(), tmp_path / "run", out=shown)
    run = tmp_path / "run"
    assert outcome.finished and outcome.left == [] and exit_code(outcome) == DONE, out.read_text()
    expected = {route: ivy.drone_times[ac] for ac, route in routes(ivy.events).items()}
    flown = routes(journal_events(run))
    assert sorted(flown.values()) == sorted(expected), (flown, expected)
    for ac, route in flown.items():
        t = expected[route]
        assert t is not None and outcome.drone_times[ac] == pytest.approx(t, rel=TOLERANCE), (ac, route, t)
    assert "drone(s) 2 over MAVLink" in (run / "launcher.log").read_text()
    assert "2 aircraft (1, 3)" in (run / "sim.log").read_text()
    assert "1 MAVLink vehicle(s) (system ids 2)" in (run / f"{MIXED_SIM}.log").read_text()
    log = (run / "environment.log").read_text()
    assert "1 on paparazzi, 2 on mavlink, 3 on paparazzi" in log
    assert "unknown system" not in log and "LOST" not in out.read_text()

"""Every real Paparazzi flight plan in shared/ loads and flies in the simulator, its exceptions firing.

The mission is placed on each plan's field (lat0/lon0, ground_alt, HOME), the plan flown as it is;
its own blocks are selected by JUMP_TO_BLOCK, as an operator would, or it runs from its first block.
"""

import math
from dataclasses import replace

import pytest

from patrol.agents.flightplan import read_flight_plan
from patrol.agents.mission import Point
from patrol.agents.missionfile import default_mission
from patrol.sim.simulator import Simulator

PLANS = "data/paparazzi/flight_plans"


def _sim(path):
    fp = read_flight_plan(path)
    home = fp.waypoint("HOME")
    mission = replace(default_mission(), lat0=fp.lat0, lon0=fp.lon0, ground_alt=fp.ground_alt,
                      home=Point(home.x, home.y))
    return Simulator(mission, None, path), fp


def _blocks(sim, ac=1):
    """The names of the blocks drone ``ac`` went through (from block 0), with the time it entered each."""
    return [(0.0, sim.plan.blocks[0].name)] + [(t, sim.plan.blocks[d[0]].name) for t, k, what, d in sim.journal
                                               if what == "block" and k == ac]


def _jump(sim, fp, block, ac=1):
    assert sim.handle(f"gcs JUMP_TO_BLOCK {ac} {fp.block_id(block)}") == []


def _takeoff_then_standby(sim, fp, takeoff, standby, height):
    """The take-off block's exception derouts to Standby once above ``height`` m."""
    _jump(sim, fp, takeoff)
    t0 = sim.now
    sim.advance(t0 + 150.0)
    entered = [t for t, name in _blocks(sim) if name == standby and t > t0]
    assert entered, f"{takeoff} never left for {standby}"
    assert any(what == "takeoff" for _, _, what, _ in sim.journal)
    a = sim.aircraft["1"].aircraft
    assert a.air.alt - fp.ground_alt > height and sim.plan.blocks[a.block].name == standby


@pytest.mark.parametrize("name, first, takeoff, standby, height", [
    ("EMAV2008.xml", "Holding point", "Takeoff", "Standby", 40),
    ("recent/basic.xml", "Holding point", "Takeoff", "Standby", 25),
    ("recent/versatile.xml", "Holding point", "Takeoff", "Standby", 25),
    ("recent/competitions/EMAV2009.xml", "Holding point", "Takeoff", "Standby", 25),
])
def test_plan_waits_on_the_ground_then_takes_off_to_standby(shared, name, first, takeoff, standby, height):
    sim, fp = _sim(shared / PLANS / name)
    sim.advance(30.0)
    assert _blocks(sim)[-1][1] == first  # Wait GPS / Geo init done, holding on the ground
    assert not any(what == "takeoff" for _, _, what, _ in sim.journal)
    _takeoff_then_standby(sim, fp, takeoff, standby, height)


def test_mav07_stays_on_the_ground_in_its_while_loops(shared):
    sim, fp = _sim(shared / PLANS / "mav07.xml")
    sim.advance(60.0)
    # init waits 10 s in its while, then kill loops on `go STDBY` with the throttle killed.
    assert [(t, n) for t, n in _blocks(sim) if n in ("init", "kill")][-1] == (pytest.approx(10.0, abs=0.11), "kill")
    assert not any(what == "takeoff" for _, _, what, _ in sim.journal)
    assert sim.aircraft["1"].aircraft.on_ground
    _takeoff_then_standby(sim, fp, "takeoff", "standby", 25)


def test_emav2009_procedures_fly_under_their_prefixed_names(shared):
    sim, fp = _sim(shared / PLANS / "recent/competitions/EMAV2009.xml")
    sim.advance(1.0)
    _takeoff_then_standby(sim, fp, "Takeoff", "Standby", 25)
    _jump(sim, fp, "L.Land Right AF-TD")
    sim.advance(sim.now + 20.0)
    names = [n for _, n in _blocks(sim)]
    assert names[-2:] == ["L.Land Right AF-TD", "L.land"]  # its deroute block="land" is the procedure's own
    # The Safety procedure's exception: out of the Green sector -> Safety.Center.
    sim.aircraft["1"].aircraft.air.x += 5000.0
    sim.advance(sim.now + 1.0)
    assert _blocks(sim)[-1][1] == "Safety.Center"


def test_versatile_for_loop_and_oval(shared):
    sim, fp = _sim(shared / PLANS / "recent/versatile.xml")
    sim.advance(11.0)
    _takeoff_then_standby(sim, fp, "Takeoff", "Standby", 25)
    _jump(sim, fp, "Oval 1-2")
    sim.advance(sim.now + 60.0)
    a = sim.aircraft["1"].aircraft
    assert a.motion is not None and a.motion.follower is not None and not a.on_ground
    _jump(sim, fp, "For loop (circles wp 1)")
    sim.advance(sim.now + 900.0)
    assert a.variables["_var_i"] == 4  # i ran 0..3, then the loop ended
    assert _blocks(sim)[-1][1] == "Test datalink (go to wp 2)" or _blocks(sim)[-1][1] == "Standby"


def test_basic_path_block_flies_its_routes(shared):
    sim, fp = _sim(shared / PLANS / "recent/basic.xml")
    sim.advance(11.0)
    _takeoff_then_standby(sim, fp, "Takeoff", "Standby", 25)
    _jump(sim, fp, "Path 1,2,S1,S2,STDBY")
    block = fp.block_id("Path 1,2,S1,S2,STDBY")
    sim.advance(sim.now + 600.0)
    stages = [d[1] for _, k, what, d in sim.journal if what == "stage" and d[0] == block]
    assert stages[:3] == [1, 2, 3]  # the four go stages of the two paths, one after the other



@pytest.mark.parametrize("name, baseleg, takeoff, standby, land", [
    ("recent/basic.xml", "_BASELEG", "Takeoff", "Standby", "Land Right AF-TD"),
    ("recent/versatile.xml", "BASELEG", "Takeoff", "Standby", "Land Right AF-TD"),
    ("EMAV2008.xml", "BASELEG", "Takeoff", "Standby", "Land Right AF-TD"),  # exceptions commented out
    ("mav07.xml", "BASELEG", "takeoff", "standby", "Land Right"),  # compute_TOD, upwind, engine off
])
def test_a_landing_by_nav_compute_baseleg_circles_the_base_leg_glides_flares_and_lands(shared, name, baseleg, takeoff,
                                                                                     standby, land):
    """nav.c's ``nav_compute_baseleg`` places the base leg's circle beside AF, ``NavQdrCloseTo`` leaves
    it for the final on ``baseleg_out_qdr``, the final glides until the exception 10 m above the
    ground (or the final's end, a carrot before TD) sends it to the flare, which lands it, engine
    off. Before, the circle never
    ended (the helper and the macro were unknown), and a glide ended a carrot early dropped the
    aircraft to the ground at once."""
    sim, fp = _sim(shared / PLANS / name)
    sim.advance(20.0)  # mav07's init holds 10 s
    _takeoff_then_standby(sim, fp, takeoff, standby, 25)
    a = sim.aircraft["1"].aircraft
    af, td = fp.waypoint("AF"), fp.waypoint("TD")
    _jump(sim, fp, land)
    t0, flare_alt, lowest_step = sim.now, None, 0.0
    while sim.now < t0 + 600.0 and not a.on_ground:
        alt = a.air.alt
        sim.advance(sim.now + 0.1)
        lowest_step = max(lowest_step, alt - a.air.alt)
        if flare_alt is None and sim.plan.blocks[a.block].name == "flare":
            flare_alt = a.air.alt - fp.ground_alt
    assert a.on_ground, _blocks(sim)[-5:]
    assert [what for _, _, what, _ in sim.journal if what in ("landed", "crash")] == ["landed"]
    names = [n for t, n in _blocks(sim) if t >= t0]
    assert names.index("land") < names.index("final") < names.index("flare"), names
    base, d = a.waypoints[fp.waypoint_id(baseleg)], math.hypot(td.x - af.x, td.y - af.y)
    radius = a.variables["nav_radius"]
    beside = (af.x + (td.y - af.y) / d * radius, af.y - (td.x - af.x) / d * radius)
    assert math.hypot(base[0] - beside[0], base[1] - beside[1]) < 1e-6 and base[2] == pytest.approx(af.alt)
    assert lowest_step < 1.0  # m per 0.1 s: it glides down, it never drops
    assert 0.0 < flare_alt < af.alt - fp.ground_alt  # flared in the air, on the way down

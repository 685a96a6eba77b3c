"""Hypothesis strategies: small random missions and problems of every kind."""

from __future__ import annotations

import math

from hypothesis import strategies as st

from patrol.agents.mission import Drone, Kind, Mission, Point, Target, Wind
from patrol.agents.problem import DroneState, Problem

coord = st.floats(-800, 800, allow_nan=False).map(lambda v: round(v, 1))


@st.composite
def targets(draw, n):
    out = []
    for i in range(n):
        kind = draw(st.sampled_from([Kind.IDENTIFY, Kind.IDENTIFY, Kind.DROP, Kind.SCAN]))
        duration = draw(st.one_of(st.none(), st.none(), st.floats(0, 120).map(lambda v: round(v, 1))))
        if kind is Kind.SCAN:
            x, y = draw(coord), draw(coord)
            w, h = draw(st.floats(40, 200)), draw(st.floats(40, 150))
            out.append(Target(f"S{i}", kind, sw=Point(x, y), ne=Point(x + w, y + h), duration=duration,
                              grid=draw(st.sampled_from([None, 70.0]))))
        else:
            out.append(Target(f"{kind.value[0].upper()}{i}", kind, position=Point(draw(coord), draw(coord)),
                              duration=duration,
                              radius=draw(st.sampled_from([None, 50.0])) if kind is Kind.IDENTIFY else None))
    return out


@st.composite
def problems(draw, max_targets=6, max_drones=3, online=True):
    n = draw(st.integers(0, max_targets))
    m = draw(st.integers(1, max_drones))
    ts = draw(targets(n))
    drops = sum(t.kind is Kind.DROP for t in ts)
    drones = []
    for k in range(m):
        drones.append(Drone(k + 1, float(draw(st.integers(11, 16))), float(draw(st.sampled_from([400, 900, 1800]))),
                            camera=draw(st.booleans()) or k == 0, balls=draw(st.integers(0, 2))))
    if drones and sum(d.balls for d in drones) < drops:
        d = drones[0]
        drones[0] = Drone(d.id, d.airspeed, d.endurance, d.camera, drops)
    speed = draw(st.floats(0, 6))
    angle = draw(st.floats(0, 2 * math.pi))
    mission = Mission(lat0=43.5, lon0=1.2, home=Point(draw(coord), draw(coord)), drones=tuple(drones),
                      targets=tuple(ts), wind=Wind(speed * math.cos(angle), speed * math.sin(angle)))
    problem = Problem.initial(mission)
    if online and draw(st.booleans()):
        # In flight: some drones are somewhere with less left, some are gone, some targets done.
        states = []
        for d in problem.drones:
            if draw(st.integers(0, 3)) == 0 and len(states) + 1 < len(problem.drones):
                continue
            if draw(st.booleans()):
                states.append(DroneState(d.id, Point(draw(coord), draw(coord)), balls=draw(st.integers(0, d.balls)),
                                         endurance=draw(st.floats(200, d.endurance)),
                                         ready_in=draw(st.floats(0, 60)), airborne=True))
            else:
                states.append(d)
        pending = tuple(t for t in problem.pending if draw(st.integers(0, 4)) > 0)
        problem = Problem(mission, tuple(states), pending)
    return problem

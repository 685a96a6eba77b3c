"""Generated missions of the paper's kind (MAV{M}-{N}) and mTSPLib instances as missions.

``MAV{M}-{N}``: M drones and N targets at random positions on a competition field (the MAV07
field's frame), about one in eight a scan and one in five a drop, the rest identifications; drones
of mixed airspeeds and payloads, a random moderate wind. The same name and seed always give the
same mission, and it is feasible (a greedy plan fits every drone's endurance).
"""

from __future__ import annotations

import math
import random
import re
from pathlib import Path

from ..agents.mission import Drone, Kind, Mission, Point, Target, Wind
from ..agents.problem import Problem
from ..agents.timing import time_table

NAME = re.compile(r"^MAV(\d{1,2})-(\d{1,3})$")
FIELD = 600.0
"""Targets lie within this many metres of HOME, east and north (a field of about 1.2 km)."""


def parse_name(name: str) -> tuple[int, int]:
    """(drones, targets) of a name like ``MAV3-14``."""
    match = NAME.match(name)
    if not match:
        raise ValueError(f"instance names look like MAV3-14 (3 drones, 14 targets), got {name!r}")
    m, n = int(match.group(1)), int(match.group(2))
    if not 1 <= m <= 50 or not 0 <= n <= 500:
        raise ValueError(f"{name}: between 1 and 50 drones and at most 500 targets, please")
    return m, n


def generate(name: str, seed: int = 0) -> Mission:
    """The mission ``name`` (e.g. ``MAV4-16``) for ``seed``; feasible, the same every time."""
    m, n = parse_name(name)
    for attempt in range(1000):
        rng = random.Random(f"{name}/{seed}/{attempt}")
        mission = _draw(rng, m, n, f"{name} seed {seed}")
        from ..agents.deliberative.greedy import greedy

        if greedy(time_table(Problem.initial(mission))) is not None:
            return mission
    raise RuntimeError(f"no feasible {name} found for seed {seed}")


def _draw(rng: random.Random, m: int, n: int, title: str) -> Mission:
    field = FIELD * max(1.0, math.sqrt(n / 16.0))
    n_scan = round(n / 8) if n >= 4 else 0
    n_drop = round(n / 5)
    kinds = [Kind.SCAN] * n_scan + [Kind.DROP] * n_drop + [Kind.IDENTIFY] * (n - n_scan - n_drop)
    rng.shuffle(kinds)
    wind_speed = rng.uniform(0.0, 5.0)
    heading = rng.uniform(0.0, 2 * math.pi)
    wind = Wind(round(wind_speed * math.cos(heading), 2), round(wind_speed * math.sin(heading), 2))
    drones = []
    for k in range(m):
        camera = k == 0 or rng.random() < 0.75
        drones.append(Drone(id=k + 1, airspeed=float(rng.choice([12, 13, 14, 15, 16])), endurance=1800.0,
                            camera=camera, balls=rng.choice([0, 1, 1, 2])))
    missing = n_drop - sum(d.balls for d in drones)
    for _ in range(max(0, missing)):
        k = rng.randrange(m)
        d = drones[k]
        drones[k] = Drone(d.id, d.airspeed, d.endurance, d.camera, d.balls + 1)
    targets = []
    for i, kind in enumerate(kinds, 1):
        x, y = round(rng.uniform(-field, field), 1), round(rng.uniform(-field, field), 1)
        if kind is Kind.SCAN:
            w, h = round(rng.uniform(100, 250), 1), round(rng.uniform(80, 200), 1)
            targets.append(Target(f"S{i}", kind, sw=Point(x, y), ne=Point(x + w, y + h)))
        else:
            prefix = "D" if kind is Kind.DROP else "T"
            targets.append(Target(f"{prefix}{i}", kind, position=Point(x, y)))
    return Mission(lat0=43.539, lon0=1.245, home=Point(0.0, 0.0), drones=tuple(drones),
                   targets=tuple(targets), wind=wind, ground_alt=175.0, height=50.0, name=title)


def read_tsplib(path: str | Path) -> tuple[str, list[tuple[float, float]]]:
    """Name and node coordinates of a TSPLIB ``NODE_COORD_SECTION`` file (EUC_2D)."""
    path = Path(path)
    name, coords, in_coords = path.stem, [], False
    for line in path.read_text().splitlines():
        line = line.strip()
        if not line or line == "EOF":
            continue
        if line.startswith("NAME"):
            name = line.split(":", 1)[1].strip()
        elif line.startswith("NODE_COORD_SECTION"):
            in_coords = True
        elif in_coords:
            parts = line.split()
            if len(parts) != 3:
                raise ValueError(f"{path}: bad coordinate line {line!r}")
            coords.append((float(parts[1]), float(parts[2])))
    if not coords:
        raise ValueError(f"{path}: no NODE_COORD_SECTION")
    return name, coords


def mtsp_mission(coords: list[tuple[float, float]], salesmen: int, name: str = "") -> Mission:
    """The min-max mTSP as a mission (the mtsplib README's mapping): depot = node 1 = HOME; identical
    drones of airspeed 1 m/s, no wind, instant take-off and landing, no endurance limit; every other
    node a point target of duration 0 that any drone can do. Makespan = longest tour length."""
    (hx, hy), rest = coords[0], coords[1:]
    drones = tuple(Drone(id=k + 1, airspeed=1.0, endurance=1e9, camera=True, takeoff=0.0, landing=0.0)
                   for k in range(salesmen))
    targets = tuple(Target(f"n{i}", Kind.IDENTIFY, position=Point(x - hx, y - hy), duration=0.0)
                    for i, (x, y) in enumerate(rest, 2))
    return Mission(lat0=0.0, lon0=3.0, home=Point(0.0, 0.0), drones=drones, targets=targets,
                   name=name or f"mTSP m={salesmen}")

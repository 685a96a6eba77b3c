"""MAVSDK (the native binding, mavsdk 4.x) as an independent other end of our MAVLink link
(docs/mavlink.md, "Checked against MAVSDK"):

- as a vehicle: its MissionRawServer takes the environment adapter's upload and answers the read-back;
- as a ground station: it imports a ``.plan`` of ``patrol export``, uploads it to the simulator's
  vehicles (``patrol sim --link mavlink``) and downloads it again.

MAVSDK 4 runs in this process (libcmavsdk, no mavsdk_server to spawn); the simulator is a process of
its own, stopped by its fixture whatever happens.
"""

import asyncio
import contextlib
import socket
import threading
import time

import pytest

from patrol.agents.deliberative import solve
from patrol.agents.environment.mavlink import LINE, START_TIMEOUT, MavlinkLink, mission_items
from patrol.agents.environment.tracker import Command
from patrol.agents.mavmission import mavlink
from patrol.agents.missionfile import default_mission
from patrol.agents.problem import Problem
from patrol.agents.vocabulary import Order
from patrol.export import PLAIN_FRAMES, drone_missions, export
from tests.processes import free_udp_port, patrol_process

mavsdk = pytest.importorskip("mavsdk", minversion="4")
from mavsdk import ComponentType, Configuration, Mavsdk  # noqa: E402
from mavsdk.asyncio import Mavsdk as AsyncMavsdk  # noqa: E402
from mavsdk.asyncio.plugins.mission_raw import MissionRawAsync  # noqa: E402
from mavsdk.plugins.mission_raw_server import MissionRawServer  # noqa: E402

pytestmark = pytest.mark.bus



def fields(item) -> tuple:
    """What a read-back must give again (the vehicle's current flag aside), ours or MAVSDK's."""
    return (item.seq, item.frame, item.command, item.autocontinue, item.x, item.y,
            *(round(float(getattr(item, f)), 4) for f in ("param1", "param2", "param3", "param4", "z")))


# -- MAVSDK as the vehicle ---------------------------------------------------------------------------

@pytest.fixture
def mavsdk_vehicle():
    """MAVSDK as an autopilot (system 1, component 1) on a udpin port, its incoming missions recorded."""
    port = free_udp_port()
    sdk = Mavsdk(Configuration.create_with_component_type(ComponentType.AUTOPILOT))
    try:
        sdk.add_any_connection(f"udpin://127.0.0.1:{port}")
        server = MissionRawServer(sdk.server_component())
        incoming: list = []
        came = threading.Event()

        def on_mission(result, plan, _user_data):
            incoming.append((result, plan.mission_items))
            came.set()
        server.subscribe_incoming_mission(on_mission)
        yield port, incoming, came
    finally:
        sdk.destroy()


class Ground:
    """The environment's MAVLink adapter on a UDP socket that speaks first (our heartbeat)."""

    def __init__(self, port: int) -> None:
        self.mission = default_mission()
        self.link = MavlinkLink(self.mission)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.settimeout(0.05)
        self.vehicle = ("127.0.0.1", port)
        self.send(self.link.start(0.0))

    def send(self, lines: list[str]) -> None:
        for line in lines:
            assert line.startswith(LINE)
            self.sock.sendto(bytes.fromhex(line.split()[2]), self.vehicle)

    def until(self, done, timeout: float) -> bool:
        deadline = time.monotonic() + timeout
        while not done() and time.monotonic() < deadline:
            try:
                data, (host, port) = self.sock.recvfrom(65535)
                self.send(self.link.handle(f"{LINE} {host}:{port} {data.hex()}")[0])
            except TimeoutError:
                pass  # nothing heard: time passes for the link's timers all the same
            self.send(self.link.tick(0.0))
        return done()


def test_mavsdk_as_the_vehicle_takes_our_upload_and_answers_the_read_back_but_not_mission_start(mavsdk_vehicle):
    port, incoming, came = mavsdk_vehicle
    ground = Ground(port)
    try:
        assert ground.until(lambda: 1 in ground.link.vehicles, 10.0)  # MAVSDK's heartbeat, system 1
        m = ground.mission
        command = Command(1, Order.EIGHT, m.wind, m.target("T1"))
        ours = mission_items(command, m, m.drone(1), None).items
        ground.send(ground.link.commands(command))
        steps: list[str] = []

        def started() -> bool:
            upload = ground.link.vehicles[1].upload
            if upload is not None and (not steps or steps[-1] != upload.step):
                steps.append(upload.step)
            return upload is not None and upload.step == "start"
        assert ground.until(started, 10.0), steps
        # Uploaded (every MISSION_ACK accepted), then read back and found equal item by item: only then "start".
        assert steps == ["upload", "read back", "start"] and ground.link.failed == {}
        assert came.wait(5.0)
        result, items = incoming[0]
        assert result.name == "SUCCESS"
        assert [fields(i) for i in items] == [fields(i) for i in ours]  # all of it, home too (MAVSDK keeps seq 0)
        # MAVSDK 4.1's MissionRawServer answers no MAV_CMD_MISSION_START (no COMMAND_ACK at all): the link's
        # start step times out, and it uploads again.
        assert ground.until(lambda: ground.link.failed["start"] == 1, START_TIMEOUT + 5.0)
        assert ground.link.vehicles[1].flying is None
    finally:
        ground.sock.close()


# -- MAVSDK as the ground station --------------------------------------------------------------------

@pytest.fixture
def sim_vehicles(tmp_path):
    """``patrol sim --link mavlink`` sending to a free port of ours; stopped whatever happens."""
    port = free_udp_port()
    log = tmp_path / "sim.err"
    # --insecure: MAVSDK's ground station here signs nothing (signing is tested with MAVProxy)
    with patrol_process(["sim", "--link", "mavlink", "--insecure", "--endpoint", f"udpout:127.0.0.1:{port}",
                         "--speed", "5", "--status", "0"], log):
        yield port, log


async def connected(sdk: AsyncMavsdk, url: str, sysid: int):
    """The system ``sysid`` once MAVSDK has heard its autopilot on ``url``: new-system signals are
    subscribed to before the connection is added, so no discovery is missed."""
    news = sdk.on_new_system()
    signal = asyncio.ensure_future(anext(news))  # runs (and subscribes) before the connection's first datagram
    try:
        await sdk.add_any_connection(url)
        while True:
            await signal
            for system in await sdk.get_systems():
                if await system.get_system_id() == sysid and await system.has_autopilot():
                    return system
            signal = asyncio.ensure_future(anext(news))
    finally:
        signal.cancel()
        with contextlib.suppress(asyncio.CancelledError):
            await signal
        await news.aclose()


def test_mavsdk_as_the_ground_station_imports_our_plan_uploads_it_to_the_simulator_and_reads_it_back(
        sim_vehicles, tmp_path):
    port, log = sim_vehicles
    mission = default_mission()
    plan = solve(Problem.initial(mission), method="exact", time_limit=10.0).plan
    [path] = [p for p in export(plan, mission, "plan", tmp_path) if p.name == "drone2.plan"]
    ours = next(m for m in drone_missions(plan, mission) if m.drone == 2).items

    async def ground_station():
        async with AsyncMavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION)) as sdk:
            system = await connected(sdk, f"udpin://127.0.0.1:{port}", 2)
            missions = MissionRawAsync(system)
            imported = (await missions.import_qgroundcontrol_mission(str(path))).mission_items
            await missions.upload_mission(imported)
            return imported, await missions.download_mission()

    imported, downloaded = asyncio.run(asyncio.wait_for(ground_station(), 30.0))
    # MAVSDK's import for ArduPilot puts plannedHomePosition first, as item 0, then our items in the plan's frames.
    plain = [(PLAIN_FRAMES.get(i.frame, i.frame), i) for i in ours]
    assert (imported[0].x, imported[0].y, imported[0].z) == (ours[0].x, ours[0].y, ours[0].z)
    assert [fields(i) for i in imported[1:]] == [(*fields(i)[:1], frame, *fields(i)[2:]) for frame, i in plain[1:]]
    # The vehicle keeps its own home at seq 0 (ArduPilot's convention) and gives back every other item.
    assert len(downloaded) == len(imported)
    assert downloaded[0].command == mavlink.MAV_CMD_NAV_WAYPOINT and downloaded[0].frame == mavlink.MAV_FRAME_GLOBAL
    assert [fields(i) for i in downloaded[1:]] == [fields(i) for i in imported[1:]]
    assert f"aircraft 2: mission of {len(imported)} items" in log.read_text()

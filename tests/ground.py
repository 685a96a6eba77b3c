"""The environment core on a real udpin socket, as its MAVLink shell runs it: for the tests that talk
to real MAVLink peers (our simulator's vehicles, MAVProxy)."""

from __future__ import annotations

import socket
import time

from patrol.agents.environment.core import Environment
from patrol.agents.environment.mavlink import LINE, MavlinkLink
from patrol.agents.missionfile import default_mission
from patrol.agents.protocol import EVENT
from patrol.agents.shell import MissionClock


class Ground:
    """Datagrams in, the core's lines out as its shell passes them: frames to the last peer heard,
    events kept in ``events``; the clock is the shell's (telemetry's time, moved on by wall time)."""

    def __init__(self, port: int, mavlink_key: bytes | None = None) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", port))
        self.sock.settimeout(0.1)
        self.env = Environment(default_mission(), link="mavlink", mavlink_key=mavlink_key)
        self.clock = MissionClock()
        self.peer: tuple[str, int] | None = None
        self.events: list = []

    @property
    def link(self) -> MavlinkLink:
        link = self.env.links["mavlink"]
        assert isinstance(link, MavlinkLink)
        return link

    def send(self, lines: list[str]) -> None:
        for line in lines:
            if line.startswith(LINE) and self.peer is not None:
                self.sock.sendto(bytes.fromhex(line.split()[2]), self.peer)
            elif not line.startswith(LINE) and line.split()[1] == EVENT.name:
                self.events.append(EVENT.parse(line))

    def until(self, done, timeout: float) -> bool:
        """Run the core on what arrives until ``done()`` holds or ``timeout`` s have passed."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline and not done():
            try:
                data, self.peer = self.sock.recvfrom(65535)
                self.send(self.env.handle(f"{LINE} {self.peer[0]}:{self.peer[1]} {data.hex()}", self.clock.now()))
            except TimeoutError:
                pass
            if self.env.clock:
                self.clock.observe(self.env.clock)
            self.send(self.env.tick(self.clock.now()))
        return done()

    def close(self) -> None:
        self.sock.close()

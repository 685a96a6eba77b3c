"""IvyBus over ivy-python itself: a peer connected twice is heard once."""

from __future__ import annotations

import socket
import time

import pytest
from ivy.ivy import PROTOCOL_VERSION

from patrol.agents.bus import IvyBus, free_bus

pytestmark = pytest.mark.bus

KEY = bytes(range(32))


def _connect_twice(a: IvyBus, b: IvyBus) -> None:
    """Make ``b`` open a second connection to ``a``, as when both start at the same moment: ``a``'s
    broadcast (which ``b`` missed, being later) is sent again, and ``b`` answers it."""
    addr, port = a.bus.rsplit(":", 1)
    server = a.server
    hello = f"{PROTOCOL_VERSION} {server.port} {server.agent_id} {a.name}\n".encode()
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_BROADCAST, 1)
        s.sendto(hello, (addr, int(port)))
    _until(lambda: len(b.server.get_client_with_name(a.name)) == 2, "b connected to a a second time")


def _until(condition, what, timeout: float = 10.0) -> None:
    """Poll ``condition()`` until it holds (what it waits for happens in ivy-python's threads);
    ``what`` says what was awaited, or is called to say what was seen instead."""
    deadline = time.monotonic() + timeout
    while not condition():
        assert time.monotonic() < deadline, f"never: {what() if callable(what) else what}"
        time.sleep(0.02)


@pytest.mark.parametrize("key", [None, KEY], ids=["unsigned", "signed"])
def test_a_line_over_two_connections_to_one_peer_is_taken_once(key):
    bus = free_bus()
    with IvyBus("sender", bus, key=key) as a, IvyBus("listener", bus, key=key) as b:
        b.subscribe(r"^sender +HELLO( .*|$)")
        assert a.wait_for("listener") and b.wait_for("sender")
        _connect_twice(a, b)
        # ``a`` now sends each line over both connections once b's subscriptions came over the second.
        sent = [a.send("sender HELLO 0")]
        _until(lambda: sent.append(a.send(f"sender HELLO {len(sent)}")) or sent[-1] == 2, "two subscriptions")
        copies = sum(sent) - len(sent)
        assert copies >= 1
        _until(lambda: b.duplicates == copies and b.waiting() == len(sent), "every line heard, once")
        lines = [b.get(timeout=0) for _ in range(len(sent))]
        assert lines == [f"sender HELLO {i}" for i in range(len(sent))]
        assert b.rejected == {}  # the copies were not taken for replays
        assert b.peers == {"sender"}
        a.stop()
        _until(lambda: b.peers == set(), "both connections gone with the sender")


def test_an_agent_named_with_a_space_knows_its_own_broadcast():
    """ivy-python's broadcast is "<id> <name>" and the id began with the name: "Paparazzi server"
    (our simulator, named as Paparazzi's server is) took "Paparazzi" for the id of another agent,
    connected to itself and heard its own lines."""
    bus = free_bus()
    with IvyBus("Paparazzi server", bus) as a, IvyBus("listener", bus) as b:
        assert " " not in a.server.agent_id
        assert a.wait_for("listener") and b.wait_for("Paparazzi server")
        _connect_twice(a, b)  # a's broadcast again: b answers it, a must not
        deadline = time.monotonic() + 1.0
        while time.monotonic() < deadline:  # nothing to wait on: a connection to itself would come now
            assert a.server.get_client_with_name("Paparazzi server") == []
            time.sleep(0.02)
        assert a.peers == {"listener"}


def test_two_agents_of_one_name_are_both_heard():
    """Two Paparazzi links on one machine are both "link": not one peer connected twice."""
    bus = free_bus()
    with IvyBus("listener", bus) as b:
        b.subscribe(r"^link +HELLO( .*|$)")
        links = lambda: [(c.agent_name, c.port) for c in b.server.get_client_with_name("link")]  # noqa: E731
        # One after the other: two agents that start at the same moment connect to each other twice.
        with IvyBus("link", bus) as one:
            _until(lambda: len(links()) == 1, lambda: f"the first link connected, but {links()}")
            with IvyBus("link", bus) as two:
                _until(lambda: len(links()) == 2, lambda: f"both links connected, but {links()}")
                assert one.wait_for("listener") and two.wait_for("listener")  # with its subscription
                assert one.send("link HELLO 1") == 1 and two.send("link HELLO 2") == 1, links()
                lines = [b.get(timeout=5.0), b.get(timeout=5.0)]
        assert sorted(lines) == ["link HELLO 1", "link HELLO 2"] and b.duplicates == 0


def test_start_returns_once_the_broadcast_is_out():
    """An agent started after another's ``start()`` must not hear that one's broadcast (it would
    answer it and the two be connected twice): ``start()`` waits for it to be sent."""
    bus = free_bus()
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as ear:
        ear.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        ear.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEPORT, 1)
        ear.bind(("", int(bus.rsplit(":", 1)[1])))
        with IvyBus("early", bus) as a:
            ear.setblocking(False)
            assert f" {a.server.agent_id} early".encode() in ear.recv(1024)
            with IvyBus("late", bus) as b:
                assert a.wait_for("late") and b.wait_for("early")
                assert len(a.server.get_client_with_name("late")) == 1
                assert len(b.server.get_client_with_name("early")) == 1

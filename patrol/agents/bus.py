"""The Ivy shell: the one place that talks to ivy-python.

Ivy calls back in one thread per peer; an :class:`IvyBus` only puts the received lines in a queue,
and the agent's own loop takes them out (``get()``), so the agent's logic runs in one thread.
Paparazzi's conventions: the bus is ``-b addr:port`` or ``IVY_BUS``, default
``127.255.255.255:2010``; subscriptions are anchored regexes with the sender token written out.
Given the patrol's key, it signs every line of ours it sends and drops every line of ours that fails
verification before it reaches the inbox (:mod:`.auth`); Paparazzi's messages pass unchanged.
"""

from __future__ import annotations

import logging
import os
import queue
from collections import deque
import re
import socket
import threading
import time

from ivy.ivy import IvyApplicationConnected, IvyApplicationDisconnected, IvyServer, is_multicast

from .auth import Reason, Signer, Verifier

DEFAULT_BUS = "127.255.255.255:2010"
log = logging.getLogger("patrol.bus")
logging.getLogger("Ivy").setLevel(logging.WARNING)


def default_bus() -> str:
    """The bus Paparazzi's own tools would use: ``IVY_BUS`` or 127.255.255.255:2010."""
    return os.environ.get("IVY_BUS") or DEFAULT_BUS


def free_bus() -> str:
    """A loopback bus on a free UDP port, for a patrol of its own that disturbs no ground station."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("", 0))
        port = s.getsockname()[1]
    return f"127.255.255.255:{port}"


def _no_delay(agent) -> None:
    """Send each line at once: ivy-python leaves Nagle's algorithm on its peer sockets, which holds a
    small message back until the previous one is acknowledged (up to 40 ms with delayed ACKs)."""
    sock = getattr(agent, "socket", None)
    try:
        if sock is None:
            raise AttributeError("the agent has no socket")
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
    except (AttributeError, OSError) as e:
        log.debug("no TCP_NODELAY for %s: %s", getattr(agent, "agent_name", agent), e)


_BUS = re.compile(r"^(\d{1,3}(\.\d{1,3}){0,3}):(\d{1,5})$")


def check_bus(bus: str) -> str:
    """``addr:port`` as Ivy takes it, or a ValueError that says what is wrong."""
    m = _BUS.match(bus or "")
    if not m or not 0 < int(m.group(3)) < 65536 or any(int(p) > 255 for p in m.group(1).split(".")):
        raise ValueError(f"bad Ivy bus {bus!r}: expected addr:port, e.g. 127.255.255.255:2010")
    return bus


COPY_WINDOW = 2.0
"""s: a line over a name's other connection this soon after is its copy (both come at once)."""


class IvyBus:
    """An agent on an Ivy bus: subscribe to anchored patterns, send lines, read what arrived."""

    def __init__(self, name: str, bus: str | None = None, ready: str | None = None, key: bytes | None = None):
        self.name = name
        self.signer = Signer(key) if key is not None else None
        self.verifier = Verifier(key, name=name) if key is not None else None
        # Several threads send and receive: lines are signed and sent one at a time, and verified one at
        # a time, under two locks (a receiving thread never waits for a send).
        self._signing, self._checking = threading.Lock(), threading.Lock()
        self.bus = check_bus(bus or default_bus())
        self.inbox: queue.Queue[tuple[float, str]] = queue.Queue()  # (monotonic time received, line)
        self._links: dict[tuple[str, str], list] = {}
        """Each peer's connections by (name, host): two peers that start at the same moment each
        answer the other's broadcast, and ivy-python keeps both connections, so every line comes
        twice. Where a name has two, a line that came over the other within ``COPY_WINDOW`` s is a
        copy, and dropped (:meth:`_copy`); two agents of one name (two Paparazzi links on one
        machine) say different things, and are both heard."""
        self._recent: dict[tuple[str, str], tuple[deque, dict[str, list[tuple[float, str, object]]]]] = {}
        """For a name connected twice, the lines heard in the last ``COPY_WINDOW`` s whose copy has not
        come yet, (time, line, connection): in the order they came (to forget them) and by line (to
        match a copy)."""
        self.duplicates = 0
        """Copies dropped: lines that came over a peer's second connection."""
        self.peer_changes = 0
        """How many times an agent joined or left: a cheap way for a loop to notice."""
        self._peers_changed = threading.Condition()
        self._server = IvyServer(name, ready or "", app_callback=self._on_peer, usesDaemons=True)
        # ivy-python makes the agent's id of its name, and its broadcast says "<id> <name>": a name with
        # a space ("Paparazzi server") cut the id short, so the agent did not know its own broadcast
        # and connected to itself (hearing its own lines).
        self._server.agent_id = self._server.agent_id.replace(" ", "_")
        self._started = False

    def _on_peer(self, agent, event) -> None:
        if event == IvyApplicationConnected:
            _no_delay(agent)
        key = (agent.agent_name, agent.ip)
        with self._peers_changed:
            links = self._links.setdefault(key, [])
            if event == IvyApplicationConnected:
                links.append(agent)
                if len(links) > 1:
                    log.info("%s: %s is connected twice (we both started at once, or two agents have its "
                             "name): the copy of each line is dropped", self.name, agent.agent_name)
            elif event == IvyApplicationDisconnected:
                links[:] = [a for a in links if a is not agent]
            if len(links) < 2:
                self._recent.pop(key, None)
            if not links:
                del self._links[key]
            self.peer_changes += 1
            self._peers_changed.notify_all()

    def _copy(self, line: str, agent, now: float) -> bool:
        """Whether ``line`` from ``agent`` is the copy of one its name's other connection brought
        within ``COPY_WINDOW`` s (see ``_links``); counts it if so."""
        key = (agent.agent_name, agent.ip)
        with self._peers_changed:
            if len(self._links.get(key, ())) < 2:
                return False
            order, by_line = self._recent.setdefault(key, (deque(), {}))
            while order and now - order[0][0] > COPY_WINDOW:
                heard = order.popleft()  # (one whose copy came has left its line's list already)
                left = [h for h in by_line.get(heard[1], ()) if h is not heard]
                if left:
                    by_line[heard[1]] = left
                else:
                    by_line.pop(heard[1], None)
            waiting = by_line.setdefault(line, [])
            for i, (_, _, other) in enumerate(waiting):
                if other is not agent:  # the copy of a line the other connection brought: each has one
                    del waiting[i]
                    if not waiting:
                        del by_line[line]
                    self.duplicates += 1
                    return True
            heard = (now, line, agent)
            waiting.append(heard)
            order.append(heard)
            return False

    def subscribe(self, pattern: str) -> None:
        """Receive every line matching ``pattern`` (anchored with ``^``; it should name the sender)."""
        if not pattern.startswith("^"):
            raise ValueError(f"Ivy patterns must be anchored with ^: {pattern!r}")
        self._server.bind_msg(lambda agent, line, *groups: self.receive(line, agent), "^(" + pattern[1:] + ")")

    def receive(self, line: str, agent=None) -> None:
        """What the bus does with a line that matched a subscription (from ``agent``, ivy-python's
        client): dropped if it is the copy a peer's second connection brought (``duplicates``);
        verified if it is ours (and a key is given), without its trailer, into the inbox; a rejected
        line is counted and dropped."""
        received = time.monotonic()
        if agent is not None and self._copy(line, agent, received):
            return
        accepted: str | None = line
        if self.verifier is not None:
            with self._checking:
                accepted = self.verifier.verify(line)
        if accepted is not None:
            self.inbox.put((received, accepted))

    @property
    def rejected(self) -> dict[Reason, int]:
        """How many lines of ours were rejected, per reason (empty without a key)."""
        if self.verifier is None:
            return {}
        with self._checking:
            return dict(self.verifier.rejected)

    def start(self) -> IvyBus:
        """Join the bus; returns once our broadcast is out. ivy-python sends it from a thread of its
        own, late on a loaded machine: an agent started after this returns would otherwise hear it
        too, answer it, and be connected to us twice (as two agents started at once are)."""
        addr, port = self.bus.rsplit(":", 1)
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as ear:
            ear.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            if hasattr(socket, "SO_REUSEPORT"):
                ear.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEPORT, 1)
            ear.bind(("", int(port)))
            if is_multicast(addr):  # as ivy-python tells one, which then joins the group
                group = socket.inet_aton(addr) + socket.inet_aton("0.0.0.0")
                ear.setsockopt(socket.IPPROTO_IP, socket.IP_ADD_MEMBERSHIP, group)
            self._server.start(self.bus)
            self._started = True
            self._hear_own_broadcast(ear)
        return self

    def _hear_own_broadcast(self, ear: socket.socket, timeout: float = 5.0) -> None:
        ours = f" {self._server.agent_id} ".encode()
        deadline = time.monotonic() + timeout
        while (left := deadline - time.monotonic()) > 0:
            ear.settimeout(left)
            try:
                if ours in ear.recv(1024):
                    return
            except TimeoutError:
                break
            except OSError as e:
                log.debug("%s: listening for our broadcast: %s", self.name, e)
                break
        log.debug("%s: our broadcast was not heard within %.0f s", self.name, timeout)

    def send(self, line: str) -> int:
        """Send one line; returns how many subscriptions received it (0: nobody listening)."""
        if "\n" in line or "\x02" in line or "\x03" in line:
            raise ValueError("an Ivy message is one line without \\x02 or \\x03")
        if self.signer is None:
            return self._server.send_msg(line)
        with self._signing:  # signed and sent in one go: readers see the sequence numbers in order
            return self._server.send_msg(self.signer.sign(line))

    @property
    def server(self) -> IvyServer:
        """ivy-python's server under this shell (for diagnostics and tests, not for agents)."""
        return self._server

    def _names(self) -> set[str]:
        return {name for name, _ in self._links}

    @property
    def peers(self) -> set[str]:
        with self._peers_changed:
            return self._names()

    def wait_for(self, *names: str, timeout: float = 10.0) -> bool:
        """Block until every named agent is connected (Ivy drops what is sent before the handshake)."""
        deadline = time.monotonic() + timeout
        with self._peers_changed:
            while not set(names) <= self._names():
                left = deadline - time.monotonic()
                if left <= 0:
                    return False
                self._peers_changed.wait(left)
        return True

    def waiting(self) -> int:
        """How many received lines are not read yet."""
        return self.inbox.qsize()

    def get(self, timeout: float | None = None) -> str | None:
        stamped = self.get_stamped(timeout)
        return stamped[1] if stamped else None

    def get_stamped(self, timeout: float | None = None) -> tuple[float, str] | None:
        """The next line with the ``time.monotonic()`` at which it arrived (for latency figures)."""
        try:
            return self.inbox.get(timeout=timeout)
        except queue.Empty:
            return None

    def stop(self) -> None:
        """Leave the bus, and say how many lines of ours were rejected, if any."""
        if self._started:
            self._started = False
            if self.verifier is not None and self.rejected:
                with self._checking:
                    log.warning("%s: lines of ours rejected: %s", self.name, self.verifier.summary())
            if self.duplicates:
                log.info("%s: %d line(s) heard twice over a second connection, dropped", self.name, self.duplicates)
            try:
                self._server.stop()
            except Exception as e:  # already gone: nothing left to release
                log.debug("stopping the Ivy server: %s", e)

    def __enter__(self) -> IvyBus:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()

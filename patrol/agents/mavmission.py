"""The MAVLink mission protocol as a sans-IO state machine, for both ends of a transfer.

A mission transfer has a *sender* (the ground station uploading, or the vehicle answering a
download) and a *receiver* (the vehicle taking an upload, or the ground station reading the
mission back). The receiver drives: it asks for each item in turn (``MISSION_REQUEST_INT``, or
the older ``MISSION_REQUEST``) and ends the transfer with a ``MISSION_ACK``
(mavlink-devguide ``services/mission.md``). Both the simulator's vehicles (:mod:`patrol.sim.mavlink`)
and the environment's MAVLink link (:mod:`patrol.agents.environment.mavlink`) use these machines,
so they live in the shared kernel; the machines know no socket and no pymavlink: plain values in
(:class:`Count`, :class:`Request`, :class:`ItemMessage`, :class:`Ack`, time passing), plain values out.
At the end, the mapping of those values to pymavlink's MAVLink 2 messages (dialect ardupilotmega)
and the parsing of one datagram, which both sides share too.

The states are named values and every transition is one row of :data:`TRANSITIONS` (in the manner
of h11's ``_state.py``); an input that has no row is a protocol error, logged and answered by
nothing. Every input names the peer it came from (system id, component id): a transfer answers its
own peer only, anything else is ignored and counted (:attr:`Transfer.ignored`).

Timers (the devguide's advice): an item is asked for again after ``item_timeout`` s (a lost
request or a lost item), a count or the last item is sent again after ``timeout`` s, at most
``retries`` times; then the transfer gives up (the receiver says ``OPERATION_CANCELLED``).

MAVLink 2 signing (:class:`Codec`, docs/mavlink.md "Signing"): with a key, every frame sent is
signed, and a frame received unsigned, wrongly signed, replayed or timed outside :data:`WINDOW` of
our clock is refused and named. pymavlink's own check stores a stream's timestamp before it
verifies the signature, so one forged frame with a far-future timestamp locks the genuine sender
out (shared/docs/mavlink-link.md 4.4); ours verifies first and moves nothing for a refused frame.
"""

from __future__ import annotations

import hashlib
import hmac
import logging
import math
import os
import struct
import time
from collections.abc import Callable
from dataclasses import dataclass
from enum import IntEnum, StrEnum
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink
from pymavlink.dialects.v20.ardupilotmega import MAVLink_message as MAVLinkMessage

log = logging.getLogger("patrol.mavlink")

Peer = tuple[int, int]
"""A MAVLink component: (system id, component id)."""

TIMEOUT = 1.5
"""s without an answer before the count (sender) is sent again."""
ITEM_TIMEOUT = 0.25
"""s without the item asked for before the receiver asks again."""
RETRIES = 5
"""Sends of one message again before the transfer gives up."""


class Result(IntEnum):
    """``MAV_MISSION_RESULT``: the result a ``MISSION_ACK`` carries."""

    ACCEPTED = 0
    ERROR = 1
    UNSUPPORTED_FRAME = 2
    UNSUPPORTED = 3
    NO_SPACE = 4
    INVALID = 5
    INVALID_PARAM1 = 6
    INVALID_PARAM5_X = 10
    INVALID_PARAM6_Y = 11
    INVALID_SEQUENCE = 13
    DENIED = 14
    OPERATION_CANCELLED = 15


FLOATS = ("param1", "param2", "param3", "param4", "z")
"""An item's fields that travel as float32."""


@dataclass(frozen=True, slots=True)
class Item:
    """One mission item as ``MISSION_ITEM_INT`` carries it (lat/lon in degE7, alt in m)."""

    seq: int
    frame: int
    command: int
    current: int = 0
    autocontinue: int = 1
    param1: float = 0.0
    param2: float = 0.0
    param3: float = 0.0
    param4: float = 0.0
    x: int = 0
    y: int = 0
    z: float = 0.0

    def same(self, other: Item) -> bool:
        """The same item, up to float32 rounding of the params (what the wire keeps)."""
        def close(a: float, b: float) -> bool:
            return math.isclose(a, b, rel_tol=1e-6, abs_tol=1e-4)
        return ((self.seq, self.frame, self.command, self.autocontinue, self.x, self.y)
                == (other.seq, other.frame, other.command, other.autocontinue, other.x, other.y)
                and all(close(getattr(self, f), getattr(other, f)) for f in FLOATS))


@dataclass(frozen=True, slots=True)
class Count:
    count: int


@dataclass(frozen=True, slots=True)
class Request:
    seq: int
    old: bool = False
    """Asked with the older ``MISSION_REQUEST`` (answered with ``MISSION_ITEM_INT`` all the same)."""


@dataclass(frozen=True, slots=True)
class ItemMessage:
    item: Item


@dataclass(frozen=True, slots=True)
class Ack:
    result: Result


Message = Count | Request | ItemMessage | Ack


class Role(StrEnum):
    SENDER = "sender"
    RECEIVER = "receiver"


class State(StrEnum):
    IDLE = "idle"
    SENDING = "sending"
    """Sender: the count is out, items are sent as they are asked for."""
    RECEIVING = "receiving"
    """Receiver: asking for the items one by one."""
    DONE = "done"
    FAILED = "failed"


class Input(StrEnum):
    START = "start"
    """Sender: send the count. Receiver: a count came."""
    REQUEST = "request"
    ITEM = "item"
    """Receiver: the item it asked for."""
    STRAY = "stray"
    """Receiver: an item out of order (asked for again)."""
    LAST = "last"
    """Receiver: the last item came; it acknowledges."""
    ACCEPTED = "accepted"
    REFUSED = "refused"
    """An ACK with an error, or an item the receiver refuses."""
    TIMEOUT = "timeout"
    GIVE_UP = "give up"


TRANSITIONS: dict[tuple[Role, State, Input], State] = {
    (Role.SENDER, State.IDLE, Input.START): State.SENDING,
    (Role.SENDER, State.SENDING, Input.REQUEST): State.SENDING,
    (Role.SENDER, State.SENDING, Input.TIMEOUT): State.SENDING,
    (Role.SENDER, State.SENDING, Input.ACCEPTED): State.DONE,
    (Role.SENDER, State.SENDING, Input.REFUSED): State.FAILED,
    (Role.SENDER, State.SENDING, Input.GIVE_UP): State.FAILED,
    (Role.RECEIVER, State.IDLE, Input.START): State.RECEIVING,
    (Role.RECEIVER, State.IDLE, Input.LAST): State.DONE,  # a count of 0: nothing to ask for
    (Role.RECEIVER, State.RECEIVING, Input.ITEM): State.RECEIVING,
    (Role.RECEIVER, State.RECEIVING, Input.STRAY): State.RECEIVING,
    (Role.RECEIVER, State.RECEIVING, Input.TIMEOUT): State.RECEIVING,
    (Role.RECEIVER, State.RECEIVING, Input.LAST): State.DONE,
    (Role.RECEIVER, State.RECEIVING, Input.REFUSED): State.FAILED,
    (Role.RECEIVER, State.RECEIVING, Input.GIVE_UP): State.FAILED,
}
"""(role, state, input) -> the next state; any other triple is a protocol error."""


class ProtocolError(ValueError):
    """An input the transfer's state has no transition for."""


class Transfer:
    """One transfer's state, timers and peer; :class:`Sender` and :class:`Receiver` say what is sent."""

    role: Role

    def __init__(self, peer: Peer, now: float, *, timeout: float = TIMEOUT, item_timeout: float = ITEM_TIMEOUT,
                 retries: int = RETRIES) -> None:
        self.peer = peer
        self.state = State.IDLE
        self.timeout, self.item_timeout, self.retries = timeout, item_timeout, retries
        self.sent_at = now
        self.tries = 0
        self.last: Message | None = None
        self.result: Result | None = None
        """The result the transfer ended with (DONE: ACCEPTED)."""
        self.ignored = 0
        """Inputs from another component than the peer, or with no transition (logged)."""

    @property
    def over(self) -> bool:
        return self.state in (State.DONE, State.FAILED)

    def _go(self, what: Input) -> None:
        try:
            self.state = TRANSITIONS[self.role, self.state, what]
        except KeyError:
            raise ProtocolError(f"mission {self.role}: {what} while {self.state}") from None

    def _send(self, message: Message, now: float, again: bool = False) -> list[Message]:
        self.last, self.sent_at = message, now
        self.tries = self.tries + 1 if again else 0
        return [message]

    def receive(self, source: Peer, message: Message, now: float) -> list[Message]:
        """One message from ``source``: the answers (none for another component's, or a protocol error)."""
        if source != self.peer:
            self.ignored += 1
            log.warning("mission %s for %s: %s from %s ignored", self.role, self.peer, type(message).__name__, source)
            return []
        try:
            return self._receive(message, now)
        except ProtocolError as e:
            self.ignored += 1
            log.warning("%s", e)
            return []

    def _receive(self, message: Message, now: float) -> list[Message]:
        raise NotImplementedError

    def _waited(self) -> float:
        raise NotImplementedError

    def tick(self, now: float) -> list[Message]:
        """Time passes: the last message again after its time-out, or giving up after ``retries``."""
        if self.over or self.last is None or now - self.sent_at < self._waited():
            return []
        if self.tries >= self.retries:
            self._go(Input.GIVE_UP)
            self.result = Result.OPERATION_CANCELLED
            log.warning("mission %s for %s: no answer, given up", self.role, self.peer)
            return [Ack(Result.OPERATION_CANCELLED)] if self.role is Role.RECEIVER else []
        self._go(Input.TIMEOUT)
        return self._send(self.last, now, again=True)


class Sender(Transfer):
    """Sends ``items`` (seq 0..n-1) to the peer that asks for them."""

    role = Role.SENDER

    def __init__(self, peer: Peer, items: list[Item], now: float, **timers: Any) -> None:
        super().__init__(peer, now, **timers)
        if [i.seq for i in items] != list(range(len(items))):
            raise ValueError(f"mission items must be numbered 0..{len(items) - 1}")
        self.items = items

    def start(self, now: float) -> list[Message]:
        self._go(Input.START)
        return self._send(Count(len(self.items)), now)

    def _waited(self) -> float:
        return self.timeout

    def _receive(self, message: Message, now: float) -> list[Message]:
        if isinstance(message, Request):
            if not 0 <= message.seq < len(self.items):
                self._go(Input.REFUSED)
                self.result = Result.INVALID_SEQUENCE
                log.warning("mission sender for %s: item %s asked for, there are %s", self.peer, message.seq,
                            len(self.items))
                return [Ack(Result.INVALID_SEQUENCE)]
            self._go(Input.REQUEST)
            return self._send(ItemMessage(self.items[message.seq]), now)
        if isinstance(message, Ack):
            self.result = message.result
            self._go(Input.ACCEPTED if message.result is Result.ACCEPTED else Input.REFUSED)
            if message.result is not Result.ACCEPTED:
                log.warning("mission sender for %s: refused (%s)", self.peer, message.result.name)
            return []
        raise ProtocolError(f"mission sender: {type(message).__name__} while {self.state}")


class Receiver(Transfer):
    """Asks the peer for ``count`` items in order; ``check`` refuses an item with a result."""

    role = Role.RECEIVER

    def __init__(self, peer: Peer, now: float, check: Callable[[Item], Result | None] | None = None,
                 **timers: Any) -> None:
        super().__init__(peer, now, **timers)
        self.check = check
        self.count = 0
        self.items: list[Item] = []

    def begin(self, count: int, now: float) -> list[Message]:
        """The peer's count: ask for item 0 (or accept an empty mission at once)."""
        if count < 0:
            raise ValueError(f"a mission of {count} items")
        self.count = count
        if count == 0:
            self._go(Input.LAST)
            self.result = Result.ACCEPTED
            return [Ack(Result.ACCEPTED)]
        self._go(Input.START)
        return self._send(Request(0), now)

    def _waited(self) -> float:
        return self.item_timeout

    def _receive(self, message: Message, now: float) -> list[Message]:
        if isinstance(message, ItemMessage):
            item, expected = message.item, len(self.items)
            if item.seq != expected:
                self._go(Input.STRAY)
                log.info("mission receiver for %s: item %s while expecting %s, asked again", self.peer, item.seq,
                         expected)
                return self._send(Request(expected), now, again=True)
            refused = self.check(item) if self.check is not None else None
            if refused is not None:
                self._go(Input.REFUSED)
                self.result = refused
                return [Ack(refused)]
            self.items.append(item)
            if len(self.items) == self.count:
                self._go(Input.LAST)
                self.result = Result.ACCEPTED
                return [Ack(Result.ACCEPTED)]
            self._go(Input.ITEM)
            return self._send(Request(len(self.items)), now)
        if isinstance(message, Ack):  # the sender cancels
            self._go(Input.REFUSED)
            self.result = message.result
            return []
        raise ProtocolError(f"mission receiver: {type(message).__name__} while {self.state}")


# -- on the wire (pymavlink, MAVLink 2, dialect ardupilotmega) ----------------------------------------

def to_wire(message: Message, target: Peer) -> MAVLinkMessage:
    """The pymavlink message of a transfer's message, addressed to ``target`` (mission type: mission)."""
    s, c = target
    if isinstance(message, Count):
        return mavlink.MAVLink_mission_count_message(s, c, message.count, mavlink.MAV_MISSION_TYPE_MISSION)
    if isinstance(message, Request):
        return mavlink.MAVLink_mission_request_int_message(s, c, message.seq, mavlink.MAV_MISSION_TYPE_MISSION)
    if isinstance(message, Ack):
        return mavlink.MAVLink_mission_ack_message(s, c, int(message.result), mavlink.MAV_MISSION_TYPE_MISSION)
    i = message.item
    return mavlink.MAVLink_mission_item_int_message(s, c, i.seq, i.frame, i.command, i.current, i.autocontinue,
                                                    i.param1, i.param2, i.param3, i.param4, i.x, i.y, i.z,
                                                    mavlink.MAV_MISSION_TYPE_MISSION)


def from_wire(msg: MAVLinkMessage) -> Message | None:
    """The transfer's message a pymavlink message is (None: not one, or not of the mission type)."""
    kind = msg.get_type()
    if getattr(msg, "mission_type", 0) != mavlink.MAV_MISSION_TYPE_MISSION:
        return None  # fences and rally points are not ours
    if kind == "MISSION_COUNT":
        return Count(msg.count)
    if kind in ("MISSION_REQUEST_INT", "MISSION_REQUEST"):
        return Request(msg.seq, old=kind == "MISSION_REQUEST")
    if kind == "MISSION_ACK":
        try:
            return Ack(Result(msg.type))
        except ValueError:
            return Ack(Result.ERROR)
    if kind == "MISSION_ITEM_INT":
        return ItemMessage(Item(msg.seq, msg.frame, msg.command, msg.current, msg.autocontinue, msg.param1,
                                msg.param2, msg.param3, msg.param4, msg.x, msg.y, msg.z))
    return None


SIGNING_EPOCH = 1420070400
"""Unix time of 2015-01-01, from which signing timestamps count in 10 µs units."""
WINDOW = 60.0
"""s: a signed frame stamped further than this from our clock is refused (the devguide's limit on a new stream)."""
KEY_BYTES = 32


class Refusal(StrEnum):
    """Why signing refused a frame."""

    UNSIGNED = "unsigned"
    BAD_SIGNATURE = "bad signature"
    """Signed with another key, or altered."""
    REPLAY = "replay"
    """Not later than the last frame accepted on its stream (link id, system, component)."""
    OUT_OF_WINDOW = "out of window"
    """Rightly signed, but stamped more than :data:`WINDOW` away from our clock."""


def stamp(unix: float) -> int:
    """The signing timestamp of a Unix time (10 µs units since 2015-01-01)."""
    return int((unix - SIGNING_EPOCH) * 1e5)


class _Stamps(mavlink.MAVLinkSigning):
    """pymavlink's signing state, whose outgoing timestamp never falls behind our clock (a quiet
    link's frames are not taken for old ones by a peer that restarts: mavlink-link.md 4.4)."""

    def __init__(self, clock: Callable[[], float]) -> None:
        self._clock, self._timestamp = clock, 0
        super().__init__()

    @property  # type: ignore[override]  # an attribute in pymavlink
    def timestamp(self) -> int:
        return max(self._timestamp, stamp(self._clock()))

    @timestamp.setter
    def timestamp(self, value: int) -> None:
        self._timestamp = value


class Codec(mavlink.MAVLink):
    """A MAVLink 2 codec that packs as (``system``, ``component``) and parses any byte stream, a bad
    frame coming out as a ``BAD_DATA`` message (counted, never an exception); with ``key``, it signs
    what it packs and refuses what is not rightly signed, each refusal's reason in :attr:`refused`."""

    def __init__(self, system: int, component: int, key: bytes | None = None,
                 clock: Callable[[], float] = time.time, link_id: int = 0) -> None:
        super().__init__(None, srcSystem=system, srcComponent=component)
        self.robust_parsing = True
        self.refused: list[Refusal] = []
        """Reasons of the frames refused by signing and not yet taken by :func:`datagram`."""
        self._why: Refusal | None = None
        self.clock = clock
        if key is not None:
            if len(key) != KEY_BYTES:
                raise ValueError(f"a MAVLink signing key is {KEY_BYTES} bytes, not {len(key)}")
            self.signing = _Stamps(clock)
            self.signing.secret_key, self.signing.link_id, self.signing.sign_outgoing = key, link_id, True
            self.signing.allow_unsigned_callback = self._refuse

    def check_signature(self, msgbuf: bytearray, srcSystem: int, srcComponent: int) -> bool:  # noqa: N803
        """A signed frame's signature, then its time, then its stream's order; only a frame that
        passes all three moves its stream's timestamp."""
        key = self.signing.secret_key
        assert key is not None  # pymavlink asks only when signing is on
        signature = hashlib.sha256(key + bytes(msgbuf[:-6])).digest()[:6]
        if not hmac.compare_digest(signature, bytes(msgbuf[-6:])):
            self._why = Refusal.BAD_SIGNATURE
            return False
        low, high = struct.unpack("<IH", msgbuf[-12:-6])
        timestamp = low + (high << 32)
        if abs(timestamp - stamp(self.clock())) > WINDOW * 1e5:
            self._why = Refusal.OUT_OF_WINDOW
            return False
        stream = (msgbuf[-13], srcSystem, srcComponent)
        if timestamp <= self.signing.stream_timestamps.get(stream, -1):
            self._why = Refusal.REPLAY
            return False
        self.signing.stream_timestamps[stream] = timestamp
        return True

    def _refuse(self, mav: mavlink.MAVLink, msg_id: int) -> bool:
        """pymavlink's last word on a frame not rightly signed: refused, whatever its kind."""
        self.refused.append(self._why or Refusal.UNSIGNED)
        self._why = None
        return False


def parser(system: int, component: int, key: bytes | None = None,
           clock: Callable[[], float] = time.time) -> Codec:
    """A :class:`Codec` for (``system``, ``component``), signing with ``key`` if one is given."""
    return Codec(system, component, key, clock)


def datagram(codec: Codec, data: bytes) -> tuple[list[MAVLinkMessage], list[str]]:
    """The messages of one UDP datagram, and why each bad frame in it was refused ("bad frame",
    "truncated", "unknown message", or a :class:`Refusal` of signing); a datagram holds whole
    frames, so nothing is kept for the next."""
    good: list[MAVLinkMessage] = []
    bad: list[str] = []
    for msg in codec.parse_buffer(data) or []:
        kind = msg.get_type()
        if kind == "BAD_DATA":
            refused = msg.reason == "Invalid signature" and codec.refused
            bad.append(codec.refused.pop(0) if refused else "bad frame")
        elif kind.startswith("UNKNOWN_"):
            bad.append("unknown message")
        else:
            good.append(msg)
    if codec.buf_len():
        bad.append("truncated")
        codec.buf, codec.buf_index, codec.expected_length = bytearray(), 0, mavlink.HEADER_LEN_V1 + 2
    return good, bad


TRANSFER_IDS = frozenset({mavlink.MAVLINK_MSG_ID_MISSION_COUNT, mavlink.MAVLINK_MSG_ID_MISSION_REQUEST,
                          mavlink.MAVLINK_MSG_ID_MISSION_REQUEST_INT, mavlink.MAVLINK_MSG_ID_MISSION_ITEM_INT,
                          mavlink.MAVLINK_MSG_ID_MISSION_ACK, mavlink.MAVLINK_MSG_ID_MISSION_REQUEST_LIST})
"""The messages of a mission transfer (one end's count, requests, items, ack; a download's request)."""
SIGNED = 0x01
"""MAVLINK_IFLAG_SIGNED: the frame ends with a 13-byte signature."""


def is_transfer(data: bytes) -> bool:
    """Whether a datagram is one MAVLink 2 frame of a mission transfer, read off its header (nothing
    parsed, nothing checked: the codec does that when the frame is handled). Lets both ends serve
    a transfer before the telemetry that came with it."""
    if len(data) < mavlink.HEADER_LEN_V2 or data[0] != mavlink.PROTOCOL_MARKER_V2:
        return False
    size = mavlink.HEADER_LEN_V2 + data[1] + 2 + (mavlink.MAVLINK_SIGNATURE_BLOCK_LEN if data[2] & SIGNED else 0)
    return len(data) == size and int.from_bytes(data[7:10], "little") in TRANSFER_IDS


def connect(endpoint: str, me: Peer) -> Any:
    """A pymavlink UDP connection (``udpin:HOST:PORT`` listens, ``udpout:HOST:PORT`` speaks first);
    ValueError for anything else."""
    kind, _, rest = endpoint.partition(":")
    host, _, port = rest.rpartition(":")
    if kind not in ("udpin", "udpout") or not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise ValueError(f"MAVLink endpoint {endpoint!r}: expected udpin:HOST:PORT or udpout:HOST:PORT")
    os.environ.setdefault("MAVLINK20", "1")  # read when mavutil is imported (its own codec: unused here)
    from pymavlink import mavutil

    return mavutil.mavlink_connection(endpoint, source_system=me[0], source_component=me[1])

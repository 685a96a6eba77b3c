"""Our lines on a bus shared with strangers: signed by their sender, checked by their readers.

Anyone on an Ivy bus can send any line, with any sender token. A patrol that shares a key (a file
made by ``patrol key new``) appends a trailer to each of its lines (``PATROL_*`` messages)::

    patrol_env PATROL_EVENT 3 1 READY - 12.500 ~<boot>.<seq>.<ms>.<mac>

``boot``: 12 hex digits drawn at random when the sending process starts; ``seq``: a counter of
that sender token's lines since then (1, 2, ...); ``ms``: the sender's wall clock, Unix
milliseconds; ``mac``: HMAC-SHA256 under the key of everything before it (prefixed by
``patrol-auth-1``), truncated to 16 bytes, base64url without padding. The trailer is one word at
the end of the line, so anchored subscriptions such as ``^patrol_env +PATROL_EVENT( .*|$)`` still
match. A reader accepts a line of ours only if its MAC is right, its time is within ``window``
seconds of the reader's clock, and its ``seq`` is above the highest it accepted from the same
sender and boot; it then strips the trailer, so the core sees the line as it was formatted.

Replays: a reader remembers, per sender, each boot it heard within the window and its highest
``seq``. A replayed line is either older than the window (stale) or of a boot still remembered,
with a ``seq`` at or below its highest (replay). A restarted sender has a new boot: its lines are
accepted from ``seq`` 1 on, with fresh times. Paparazzi's own messages carry no trailer and pass
unchanged: they cannot be authenticated.

Sans-IO: no sockets, the clock is injected; the Ivy shell (:mod:`.bus`) signs and verifies.
"""

from __future__ import annotations

import base64
import hashlib
import hmac
import logging
import os
import secrets
import stat
import tempfile
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass
from enum import StrEnum
from pathlib import Path

KEY_BYTES = 32
MAC_BYTES = 16
WINDOW = 30.0
"""Seconds a line stays fresh: the clock difference between two machines plus the bus's delay."""
TRAILER = "~"
_CONTEXT = b"patrol-auth-1 "
log = logging.getLogger("patrol.auth")


class KeyFileError(ValueError):
    """A key file that is missing, unreadable, readable by others, or not a patrol key."""


def ours(line: str) -> bool:
    """Whether a line is one of patrol's messages (``<sender> PATROL_...``), which must be signed."""
    parts = line.split(None, 2)
    return len(parts) >= 2 and parts[1].startswith("PATROL_")


def new_key(path: Path, force: bool = False, key: bytes | None = None) -> Path:
    """Write a random key (or ``key``) to ``path``, readable by its owner only (mode 0600)."""
    path = Path(path)
    if not path.parent.is_dir():
        raise KeyFileError(f"cannot write the key {path}: folder {path.parent} does not exist")
    if path.exists() and not force:
        raise KeyFileError(f"{path} exists already: give --force to replace it")
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=".patrol-key-")  # mkstemp makes it 0600
    try:
        with os.fdopen(fd, "w") as f:
            f.write((key.hex() if key is not None else secrets.token_hex(KEY_BYTES)) + "\n")
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


def mavlink_key(passphrase: str) -> bytes:
    """The MAVLink 2 signing key of a passphrase: its SHA-256, as MAVProxy's ``signing setup`` and
    QGroundControl derive it, so the same passphrase typed there gives the same key. MAVProxy takes
    one ASCII word: anything else is refused."""
    if not passphrase:
        raise KeyFileError("the passphrase is empty")
    if not passphrase.isascii() or any(c.isspace() or not c.isprintable() for c in passphrase):
        raise KeyFileError("the passphrase must be one word of printable ASCII (MAVProxy's signing setup takes "
                           "no other)")
    return hashlib.sha256(passphrase.encode("ascii")).digest()


def load_key(path: Path) -> bytes:
    """The key in ``path``; refused if others may read it (as ssh refuses such a private key)."""
    path = Path(path)
    try:
        mode = path.stat().st_mode
        text = path.read_text().strip()
    except OSError as e:
        raise KeyFileError(f"cannot read the key {path}: {e.strerror}") from None
    if mode & (stat.S_IRWXG | stat.S_IRWXO):
        raise KeyFileError(f"the key {path} is open to others (mode {stat.S_IMODE(mode):04o}): "
                           f"it must be readable by its owner only (chmod 600 {path})")
    try:
        key = bytes.fromhex(text)
    except ValueError:
        key = b""
    if len(key) != KEY_BYTES:
        raise KeyFileError(f"{path} is not a patrol key ({2 * KEY_BYTES} hex digits; make one with "
                           f"`patrol key new -o {path}`)")
    return key


def _mac(key: bytes, signed: str) -> str:
    digest = hmac.new(key, _CONTEXT + signed.encode(), hashlib.sha256).digest()[:MAC_BYTES]
    return base64.urlsafe_b64encode(digest).rstrip(b"=").decode()


class Signer:
    """Appends the trailer to each line of ours; other lines go out unchanged."""

    def __init__(self, key: bytes, clock: Callable[[], float] = time.time, boot: str | None = None) -> None:
        self.key, self.clock = key, clock
        self.boot = boot or secrets.token_hex(6)
        self.seq: Counter[str] = Counter()
        """The last sequence number given to each sender token."""

    def sign(self, line: str) -> str:
        """``line`` with its trailer (one more word), if it is ours."""
        if not ours(line):
            return line
        sender = line.split(None, 1)[0]
        self.seq[sender] += 1
        signed = f"{line} {TRAILER}{self.boot}.{self.seq[sender]}.{round(self.clock() * 1000)}."
        return signed + _mac(self.key, signed)


class Reason(StrEnum):
    """Why a line of ours was rejected."""

    UNSIGNED = "unsigned"
    BAD_MAC = "bad_mac"
    """Altered, signed with another key, or a trailer that is not one."""
    REPLAY = "replay"
    STALE = "stale"
    """Its time is more than the window away from the reader's clock."""


class Rejected(Exception):
    """A line of ours that did not pass, and why."""

    def __init__(self, reason: Reason, detail: str) -> None:
        super().__init__(f"{reason}: {detail}")
        self.reason = reason


@dataclass
class _Boot:
    seq: int
    stamp: float
    """The latest time (s) among its lines accepted: it is forgotten once that is out of the window."""


class Verifier:
    """Checks and strips the trailer of each line of ours; counts and logs the lines it rejects.

    Logging is rate-limited: at most ``burst`` rejections are logged one by one per ``log_every``
    seconds; the others are counted and summed up in one line when the next period begins.
    """

    def __init__(self, key: bytes, window: float = WINDOW, clock: Callable[[], float] = time.time,
                 name: str = "patrol", log_every: float = 10.0, burst: int = 5) -> None:
        self.key, self.window, self.clock, self.name = key, window, clock, name
        self.log_every, self.burst = log_every, burst
        self.rejected: Counter[Reason] = Counter()
        self._boots: dict[str, dict[str, _Boot]] = {}
        self._period = -float("inf")
        self._logged = 0
        self._quiet: Counter[Reason] = Counter()

    def check(self, line: str) -> str:
        """The line without its trailer, or :class:`Rejected`. Lines not ours are returned as they are."""
        if not ours(line):
            return line
        now = self.clock()
        body, _, trailer = line.rpartition(" ")
        if not body or not trailer.startswith(TRAILER):
            raise Rejected(Reason.UNSIGNED, "no trailer")
        parts = trailer[len(TRAILER):].split(".")
        if len(parts) != 4 or not all(p and p.isascii() for p in parts) or not (parts[1] + parts[2]).isdigit():
            raise Rejected(Reason.BAD_MAC, "malformed trailer")
        boot, seq_text, ms_text, mac = parts
        if not hmac.compare_digest(mac, _mac(self.key, line[: len(line) - len(mac)])):
            raise Rejected(Reason.BAD_MAC, "wrong MAC")
        seq, stamp = int(seq_text), int(ms_text) / 1000
        if abs(now - stamp) > self.window:
            raise Rejected(Reason.STALE, f"sent {now - stamp:+.1f} s ago, window {self.window:g} s")
        sender = body.split(None, 1)[0]
        boots = self._boots.setdefault(sender, {})
        for old in [b for b, seen in boots.items() if seen.stamp < now - self.window]:
            del boots[old]
        seen = boots.get(boot)
        if seen is not None and seq <= seen.seq:
            raise Rejected(Reason.REPLAY, f"seq {seq} of boot {boot}, {seen.seq} seen already")
        boots[boot] = _Boot(seq, max(stamp, seen.stamp) if seen else stamp)
        return body

    def verify(self, line: str) -> str | None:
        """The line without its trailer, or None if it is rejected (counted and logged)."""
        try:
            return self.check(line)
        except Rejected as e:
            self._reject(e.reason, line, str(e))
            return None

    def _reject(self, reason: Reason, line: str, why: str) -> None:
        self.rejected[reason] += 1
        wall = self.clock()
        if wall >= self._period + self.log_every:
            if self._quiet:
                log.warning("%s: %d more line(s) of ours rejected (%s)", self.name, sum(self._quiet.values()),
                            _counts(self._quiet))
            self._period, self._logged, self._quiet = wall, 0, Counter()
        if self._logged < self.burst:
            self._logged += 1
            log.warning("%s: rejected %s: %r", self.name, why, line[:160])
        else:
            self._quiet[reason] += 1

    def summary(self) -> str:
        """The rejections so far, e.g. ``unsigned 2, replay 1`` (``none`` if none)."""
        return _counts(self.rejected) or "none"


def _counts(counts: Counter[Reason]) -> str:
    return ", ".join(f"{reason} {counts[reason]}" for reason in Reason if counts[reason])

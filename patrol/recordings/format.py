"""The recording format: a text file (gzip-compressed if asked), one line heard per line.

::

    # patrol-recording 1 bus=127.255.255.255:2010 start=1721500000.123456
    # run scenario=scenario0 mode=online step=0.5 heard-only=1      (recordings of an in-process run)
    # mission name = "default"                                      (that run's mission, TOML, line by line)
    1721500001.500000 1.5 ground FLIGHT_PARAM 1 ...
    1721500001.512000 - patrol_env PATROL_STATE 1 ...

Each entry is ``<wall time> <mission time or -> <line as heard>``: the wall time is Unix seconds
(``%.6f``), the mission time is written exactly (Python's shortest round-trip ``repr``) so that a
check replays a run at the very times it ran. The line keeps its sender token (``ground``,
``patrol_env``, an answer's request id then its answerer), so ``grep`` finds what a sender said.
"""

from __future__ import annotations

import gzip
import io
import math
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO

from ..agents.auth import TRAILER, ours

MAGIC = "patrol-recording"
VERSION = 1
_GZIP = b"\x1f\x8b"


@dataclass(frozen=True)
class Entry:
    """One line heard: when (Unix s), at which mission time if known, and the line itself."""

    wall: float
    mission: float | None
    line: str

    def format(self) -> str:
        mission = "-" if self.mission is None else repr(float(self.mission))
        return f"{self.wall:.6f} {mission} {self.line}"


@dataclass
class Header:
    """What a recording says about itself: the bus, when it began and, for a run, how to replay it."""

    bus: str
    start: float
    version: int = VERSION
    run: dict[str, str] = field(default_factory=dict)
    """``scenario``, ``mode``, ``step``, ``heard-only`` of an in-process run; empty for a bus recording."""
    mission: str | None = None
    """The run's mission as TOML."""

    def lines(self) -> list[str]:
        out = [f"# {MAGIC} {self.version} bus={self.bus} start={self.start:.6f}"]
        if self.run:
            out.append("# run " + " ".join(f"{k}={v}" for k, v in self.run.items()))
        if self.mission is not None:
            out += [f"# mission {line}".rstrip() for line in self.mission.splitlines()]
        return out


def unsigned(line: str) -> str:
    """The line without its authentication trailer (patrol.agents.auth), if it is one of ours and has
    one; not verified: a recording keeps lines as heard, and a key is not needed to read them."""
    if not ours(line):
        return line
    body, _, last = line.rpartition(" ")
    return body if body and last.startswith(TRAILER) else line


def _check_line(line: str) -> str:
    if not line or "\n" in line or "\r" in line:
        raise ValueError(f"a recorded line is one non-empty line: {line[:60]!r}")
    return line


class Writer:
    """Appends entries to a recording; gzip when ``compress`` (by default: the name ends in ``.gz``).

    A gzip file is complete only once closed: use it as a context manager, or call ``close``."""

    def __init__(self, path: str | Path, header: Header, compress: bool | None = None) -> None:
        self.path = Path(path)
        compress = self.path.suffix == ".gz" if compress is None else compress
        raw = self.path.open("wb")
        binary = gzip.GzipFile(fileobj=raw, mode="wb", mtime=0) if compress else raw
        self._raw, self._out = raw, io.TextIOWrapper(binary, encoding="utf-8", newline="\n")
        self.count = 0
        for line in header.lines():
            self._out.write(line + "\n")

    def write(self, entry: Entry) -> None:
        _check_line(entry.line)
        self._out.write(entry.format() + "\n")
        self.count += 1

    def flush(self) -> None:
        """Push what is written to the file (a gzip stream: to a point a reader can decompress to)."""
        self._out.flush()
        binary = self._out.buffer
        if isinstance(binary, gzip.GzipFile):
            binary.flush()
        self._raw.flush()

    def close(self) -> None:
        if not self._out.closed:
            self._out.close()  # closes the gzip stream (its trailer) and then ...
            self._raw.close()  # ... the file, which GzipFile leaves open when given a fileobj

    def __enter__(self) -> Writer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _open_text(path: Path) -> IO[str]:
    with path.open("rb") as f:
        compressed = f.read(2) == _GZIP
    binary = gzip.open(path, "rb") if compressed else path.open("rb")
    return io.TextIOWrapper(binary, encoding="utf-8", newline="\n")


def _fields(words: list[str], where: str) -> dict[str, str]:
    out = {}
    for word in words:
        key, sep, value = word.partition("=")
        if not sep:
            raise ValueError(f"{where}: expected key=value, got {word!r}")
        out[key] = value
    return out


def _number(text: str, what: str, where: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise ValueError(f"{where}: {what} {text!r} is no number") from None
    if not math.isfinite(value):
        raise ValueError(f"{where}: {what} {text!r} is not finite")
    return value


class Recording:
    """A recording read back: its header at once, its entries lazily (a long recording is big)."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        if not self.path.is_file():
            raise ValueError(f"no recording {self.path}")
        self.header = self._read_header()

    def _read_header(self) -> Header:
        with _open_text(self.path) as f:
            try:
                first = f.readline()
            except (OSError, UnicodeDecodeError, EOFError) as e:
                raise ValueError(f"{self.path} is not a recording: {e}") from None
            words = first.split()
            if len(words) < 3 or words[:2] != ["#", MAGIC]:
                raise ValueError(f"{self.path} is not a recording (its first line is not '# {MAGIC} ...')")
            if words[2] != str(VERSION):
                raise ValueError(f"{self.path}: recording format version {words[2]}, this patrol reads {VERSION}")
            values = _fields(words[3:], f"{self.path}:1")
            if "bus" not in values or "start" not in values:
                raise ValueError(f"{self.path}:1: the header names no bus= or start=")
            header = Header(values["bus"], _number(values["start"], "start", f"{self.path}:1"))
            mission: list[str] = []
            n = 1
            for line in f:
                if not line.startswith("#"):
                    break
                n += 1
                if line.startswith("# run "):
                    header.run = _fields(line.split()[2:], f"{self.path}:{n}")
                elif line.startswith("# mission"):
                    mission.append(line[len("# mission "):].rstrip("\n"))
            header.mission = "\n".join(mission) + "\n" if mission else None
            return header

    def entries(self) -> Iterator[Entry]:
        """Every entry in order; ValueError naming the line for one that is not ``wall mission line``."""
        with _open_text(self.path) as f:
            try:
                for n, text in enumerate(f, 1):
                    text = text.rstrip("\n")
                    if not text or text.startswith("#"):  # the header, or a note
                        continue
                    yield parse_entry(text, f"{self.path}:{n}")
            except (EOFError, gzip.BadGzipFile) as e:
                raise ValueError(f"{self.path}: the recording is cut short or corrupt ({e})") from None


def parse_entry(text: str, where: str = "entry") -> Entry:
    """``<wall> <mission or -> <line>`` back to an :class:`Entry`."""
    parts = text.split(" ", 2)
    if len(parts) < 3 or not parts[2]:
        raise ValueError(f"{where}: expected '<wall time> <mission time or -> <line>', got {text[:60]!r}")
    mission = None if parts[1] == "-" else _number(parts[1], "mission time", where)
    return Entry(_number(parts[0], "wall time", where), mission, parts[2])

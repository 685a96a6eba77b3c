"""A Paparazzi server log read lazily: one ``.data`` line ``time ac_id NAME values...`` at a time.

A line is split and its name looked up; its fields are converted only when asked for
(:meth:`Record.get`), so reading a whole log costs little more than splitting it. Lines the
definitions do not know (unknown) or do not fit (malformed: too few words, a time that is no
number, a field count other than the definition's, a value that does not convert) are counted and
skipped, never fatal.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from .definitions import AircraftConf, DefinitionError, MessageDef, load_definitions, read_configuration, \
    read_definitions

MISSING: Any = object()


class Record:
    """One line of a ``.data``: time (s since the server started), aircraft, message, its fields' texts."""

    __slots__ = ("time", "ac_id", "name", "definition", "texts")

    def __init__(self, time: float, ac_id: str, name: str, definition: MessageDef, texts: list[str]) -> None:
        self.time, self.ac_id, self.name, self.definition, self.texts = time, ac_id, name, definition, texts

    def has(self, name: str) -> bool:
        return name in self.definition.index

    def get(self, name: str, unit: str | None = None, default: Any = MISSING) -> Any:
        """A field's value, in ``unit`` if given (converted from the definition's unit); ``default`` if the
        message has no such field (KeyError without one); ValueError if its text is no such value."""
        i = self.definition.index.get(name)
        if i is None:
            if default is MISSING:
                raise KeyError(f"{self.name} has no field {name!r}")
            return default
        f = self.definition.fields[i]
        if i == len(self.definition.fields) - 1 and f.is_text:
            return " ".join(self.texts[i:])
        try:
            value = f.decode(self.texts[i])
        except ValueError:
            raise ValueError(f"{self.name}.{name}: {self.texts[i]!r} is not a {f.type}") from None
        return value if unit is None else value * f.coef(unit)

    def __repr__(self) -> str:
        return f"Record({self.time}, {self.ac_id!r}, {self.name}, {' '.join(self.texts)!r})"


@dataclass
class Counts:
    """What a pass over a log found."""

    lines: int = 0
    messages: Counter = field(default_factory=Counter)
    """Good lines by (ac_id, message name)."""
    unknown: Counter = field(default_factory=Counter)
    """Lines of messages the definitions do not have, by name."""
    malformed: Counter = field(default_factory=Counter)
    """Lines that do not fit, by reason."""
    first: float | None = None
    last: float | None = None

    @property
    def good(self) -> int:
        return sum(self.messages.values())


class Log:
    """A ``.data`` with its definitions (from the paired ``.log``, or messages.xml when there is none)."""

    def __init__(self, data: Path, definitions: dict[str, MessageDef], start: float | None = None,
                 aircraft: dict[str, AircraftConf] | None = None) -> None:
        self.data, self.definitions, self.start = Path(data), definitions, start
        self.aircraft = aircraft or {}
        self.counts = Counts()
        """Of the latest pass (:meth:`records`)."""

    @classmethod
    def open(cls, path: str | Path, messages: str | Path | None = None) -> Log:
        """The log at ``path`` (its ``.data`` or its ``.log``); ``messages`` (a messages.xml) when it has no ``.log``.

        ValueError with a readable reason when a file is missing or holds no definitions."""
        path = Path(path)
        data, log = path.with_suffix(".data"), path.with_suffix(".log")
        if not data.is_file():
            raise ValueError(f"{data}: no such log data file")
        if log.is_file():
            text = log.read_text(encoding="utf-8", errors="replace")
            try:
                definitions = read_definitions(text)
            except DefinitionError:
                raise ValueError(f"{log}: no <protocol> with message definitions") from None
            start, aircraft = read_configuration(text)
            return cls(data, definitions, start, aircraft)
        if messages is None:
            raise ValueError(f"{data} has no {log.name} beside it: "
                             "give the message definitions with --messages messages.xml")
        if not Path(messages).is_file():
            raise ValueError(f"{messages}: no such messages file")
        try:
            return cls(data, load_definitions(Path(messages)))
        except DefinitionError as e:
            raise ValueError(str(e)) from None

    def records(self, names: Iterable[str] | None = None) -> Iterator[Record]:
        """The good lines in file order (only those of ``names`` if given); counts every line into :attr:`counts`."""
        wanted = None if names is None else frozenset(names)
        definitions = self.definitions
        counts = self.counts = Counts()
        messages, unknown, malformed = counts.messages, counts.unknown, counts.malformed
        lines = 0
        time = None
        with open(self.data, encoding="utf-8", errors="replace", buffering=1 << 20) as f:
            for line in f:
                lines += 1
                parts = line.split()
                if len(parts) < 3:
                    if parts:
                        malformed["fewer than 3 words"] += 1
                    else:
                        lines -= 1  # a blank line is no message
                    continue
                name = parts[2]
                definition = definitions.get(name)
                if definition is None:
                    unknown[name] += 1
                    continue
                n, expected = len(parts) - 3, len(definition.fields)
                if n != expected and not (definition.text_tail and n > expected):
                    malformed[f"{name} with {n} fields (its definition has {expected})"] += 1
                    continue
                try:
                    time = float(parts[0])
                except ValueError:
                    malformed["time not a number"] += 1
                    continue
                if counts.first is None:
                    counts.first = time
                key = (parts[1], name)
                messages[key] = messages.get(key, 0) + 1
                if wanted is None or name in wanted:
                    yield Record(time, parts[1], name, definition, parts[3:])
        counts.lines, counts.last = lines, time

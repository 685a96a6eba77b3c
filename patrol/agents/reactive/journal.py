"""The mission journal: every line the reactive agent takes in or sends out, in SQLite, first.

Each event, plan or state is written together with what the agent decided on it (one transaction),
before any of that is sent: an agent stopped in between has acted on nothing, and the line comes
again (the environment repeats events until an order answers them, states come every second).
The agent's logic is deterministic, so a reactive agent restarted mid-mission replays what it took
in and is exactly where it was: the same pendings, the same targets under way, no target lost and
none done twice. Lines it had decided but not yet sent when it stopped are sent on resume. The
moments the agent settled (took in a burst of lines and asked for a plan) are inputs too: each is
written as a ``SETTLE`` line.

Only the lines taken in are journaled: a rejected line (junk, a stranger's, one the rules ignore,
one the agent failed on) changed nothing, so replaying needs it not. It is counted instead, one row
per reason in the ``rejected`` table (how many, the first such line and the latest one's time): a
flood of junk costs a counter, never an unbounded journal, and replay never meets a line that fails.
"""

from __future__ import annotations

import sqlite3
import time
from collections.abc import Sequence
from pathlib import Path

from ..mission import Mission
from .core import Reactive, Rejected

SCHEMA = """
CREATE TABLE IF NOT EXISTS meta (key TEXT PRIMARY KEY, value TEXT NOT NULL);
CREATE TABLE IF NOT EXISTS journal (
    id INTEGER PRIMARY KEY AUTOINCREMENT,
    wall REAL NOT NULL,         -- unix time when written
    time REAL NOT NULL,         -- mission time
    direction TEXT NOT NULL CHECK (direction IN ('in', 'out')),
    name TEXT NOT NULL,         -- message name
    line TEXT NOT NULL
);
CREATE INDEX IF NOT EXISTS journal_name ON journal (name);
CREATE TABLE IF NOT EXISTS rejected (
    reason TEXT PRIMARY KEY,
    count INTEGER NOT NULL,
    first_line TEXT NOT NULL,   -- the first line rejected for this reason
    last_time REAL NOT NULL     -- mission time of the latest one
);
"""


SETTLE = "patrol_reactive SETTLE"
"""The journal's mark of a call to ``Reactive.settle``."""


class JournalError(Exception):
    """A journal that does not belong to this mission or cannot be read."""


class Journal:
    """A SQLite file of the lines in and out of one reactive agent."""

    def __init__(self, path: str | Path):
        self.path = Path(path)
        if str(path) != ":memory:" and not self.path.parent.is_dir():
            raise JournalError(f"cannot open the journal {self.path}: no folder {self.path.parent}")
        try:
            self.db = sqlite3.connect(str(self.path), isolation_level=None, check_same_thread=False)
        except sqlite3.Error as e:
            raise JournalError(f"cannot open the journal {self.path}: {e}") from None
        try:
            self.db.row_factory = sqlite3.Row  # rows are read by column name
            self.db.execute("PRAGMA journal_mode=WAL")
            self.db.execute("PRAGMA synchronous=NORMAL")
            self.db.executescript(SCHEMA)
        except sqlite3.Error as e:
            self.db.close()
            raise JournalError(f"{self.path} is not a mission journal ({e})") from None

    def meta(self, key: str) -> str | None:
        row = self.db.execute("SELECT value FROM meta WHERE key = ?", (key,)).fetchone()
        return row["value"] if row else None

    def set_meta(self, **values: object) -> None:
        with self.db:
            self.db.executemany("INSERT OR REPLACE INTO meta VALUES (?, ?)", [(k, str(v)) for k, v in values.items()])

    def write(self, direction: str, now: float, lines: list[str], then: Sequence[str] = ()) -> None:
        """One transaction: ``lines`` in ``direction``, then ``then`` out (a line taken in and what it
        made the agent decide)."""
        wall = time.time()
        rows = [(wall, now, d, (line.split()[1:2] or ["?"])[0], line)
                for d, batch in ((direction, lines), ("out", then)) for line in batch]
        if not rows:
            return
        self.db.execute("BEGIN")
        self.db.executemany("INSERT INTO journal (wall, time, direction, name, line) VALUES (?, ?, ?, ?, ?)", rows)
        self.db.execute("COMMIT")

    def reject(self, now: float, line: str, rejected: Rejected) -> None:
        """Count a line not taken in under its reason (the first one kept as an example)."""
        self.db.execute("INSERT INTO rejected VALUES (?, 1, ?, ?) ON CONFLICT (reason) DO UPDATE SET "
                        "count = count + 1, last_time = excluded.last_time", (rejected.reason, line, now))

    def rejections(self) -> dict[str, int]:
        """How many lines were rejected, by reason."""
        return {r["reason"]: r["count"] for r in self.db.execute("SELECT reason, count FROM rejected")}

    def rows(self, direction: str | None = None, name: str | None = None) -> list[sqlite3.Row]:
        """The journal's rows (id, wall, time, direction, name, line), in the order written."""
        sql, args = "SELECT id, wall, time, direction, name, line FROM journal", []
        where = []
        if direction:
            where.append("direction = ?")
            args.append(direction)
        if name:
            where.append("name = ?")
            args.append(name)
        if where:
            sql += " WHERE " + " AND ".join(where)
        return self.db.execute(sql + " ORDER BY id", args).fetchall()

    def close(self) -> None:
        self.db.close()


class JournaledReactive(Reactive):
    """A reactive agent whose every input and output goes through a journal first.

    The same core (every hook it does not journal is the core's own); ``start``, ``settle`` and
    ``handle`` write what they take in and decide before it is sent."""

    def __init__(self, mission: Mission, mode: str, journal: Journal):
        known = journal.meta("mode")
        if known is not None and known != mode:
            raise JournalError(f"{journal.path} is a journal of a mission run in {known} mode, not {mode}")
        super().__init__(mission, mode)
        self.journal = journal
        try:
            self.resumed = bool(journal.rows())
            self.unsent: list[str] = []
            if self.resumed:
                self.unsent = self._replay()
            self.rejected.update(journal.rejections())
            if not self.resumed:
                journal.set_meta(mode=mode, mission=mission.name, started=time.time())
        except sqlite3.Error as e:
            raise JournalError(f"{journal.path} cannot be read as a mission journal ({e})") from None

    def _replay(self) -> list[str]:
        """Rebuild the state from the journal; returns what had been decided but not sent."""
        rows = self.journal.rows()
        if not all(isinstance(r["time"], float | int) and isinstance(r["line"], str) for r in rows):
            raise JournalError(f"{self.journal.path}: a row has no mission time or no line; the journal is damaged")
        sent = [r["line"] for r in rows if r["direction"] == "out"]
        decided = super().start(rows[0]["time"])
        for r in rows:
            if r["direction"] == "in":
                now, line = r["time"], r["line"]
                decided += super().settle(now) if line == SETTLE else super().handle(line, now)
        if decided[: len(sent)] != sent:
            raise JournalError(f"{self.journal.path}: replaying it does not give the orders it holds; "
                               "was it written by another version or for another mission?")
        return decided[len(sent):]

    def start(self, now: float) -> list[str]:
        if self.resumed:
            out, self.unsent = self.unsent, []
        else:
            out = super().start(now)
        self.journal.write("out", now, out)
        return out

    def settle(self, now: float) -> list[str]:
        out = super().settle(now)
        if out:
            self.journal.write("in", now, [SETTLE], then=out)
        return out

    def handle(self, line: str, now: float) -> list[str]:
        # Nothing leaves the agent before the line and its answers are written, together: an agent
        # stopped in between has sent nothing, and the environment says the line again. (``joined``
        # is the core's: the line it says again is in the journal already.)
        out = self.take(line, now)
        if isinstance(out, Rejected):
            self.journal.reject(now, line, out)
            return list(out.answer)
        self.journal.write("in", now, [line], then=out)
        return out

"""``patrol bench log-read``: how fast a Paparazzi ``.data`` reads (target: 200,000 lines/s on one core).

The shared logs are concatenated to the size asked (their times shifted so that they rise
throughout, as one long log), in a temporary folder removed afterwards; each era's lines keep their
own definitions (the 2014 flight's and the 2005 log's from their ``.log``, the 2020 ones from
messages.xml). Reading is what the agents pay for: every line split and looked up, GPS positions
converted.
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

from ..logs.reader import Log

SOURCES = ("paparazzi/logs/14_07_20__18_46_01.data", "paparazzi/logs/2005/test.data")
"""Logs with their .log: one definition set covers a file, so eras are not mixed within one."""


def concatenate(source: Path, target: Path, megabytes: float) -> int:
    """Write ``source``'s lines again and again to ``target`` until it holds ``megabytes``, times rising;
    the number of lines written."""
    lines = source.read_text(encoding="utf-8").splitlines()
    stamped = [(float(line.split(" ", 1)[0]), line.split(" ", 1)[1]) for line in lines]
    span = stamped[-1][0] - stamped[0][0] + 1.0
    size, n, offset = 0, 0, 0.0
    with open(target, "w", encoding="utf-8") as f:
        while size < megabytes * 1e6:
            chunk = "".join(f"{t + offset:.3f} {rest}\n" for t, rest in stamped)
            f.write(chunk)
            size += len(chunk)
            n += len(stamped)
            offset += span
    return n


def measure(data_root: Path, megabytes: float = 100.0) -> list[dict]:
    """Lines/s and MB/s of reading each source grown to ``megabytes``, with the counts found."""
    out = []
    with tempfile.TemporaryDirectory(prefix="patrol-logread-") as tmp:
        for rel in SOURCES:
            source = data_root / rel
            big = Path(tmp) / source.name
            concatenate(source, big, megabytes)
            big.with_suffix(".log").symlink_to(source.with_suffix(".log").resolve())
            log = Log.open(big)
            start = time.perf_counter()
            fixes = 0
            for r in log.records():
                if r.name == "GPS" and r.get("mode") >= 3:
                    r.get("utm_east", "m"), r.get("utm_north", "m"), r.get("alt", "m")
                    fixes += 1
            seconds = time.perf_counter() - start
            c = log.counts
            size = big.stat().st_size
            out.append({"log": rel, "megabytes": round(size / 1e6, 1), "lines": c.lines, "seconds": round(seconds, 3),
                        "lines_per_s": round(c.lines / seconds), "mb_per_s": round(size / 1e6 / seconds, 1),
                        "messages": c.good, "gps_fixes": fixes, "unknown": sum(c.unknown.values()),
                        "malformed": sum(c.malformed.values())})
            big.unlink()
    return out

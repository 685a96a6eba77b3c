"""Processes the bus tests start: ``python -m patrol ...`` from the checkout, stopped whatever happens."""

from __future__ import annotations

import socket
import subprocess
import sys
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def stop(proc: subprocess.Popen) -> None:
    """Terminate, then kill if it has not gone within 10 s (no orphans)."""
    if proc.poll() is None:
        proc.terminate()
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(timeout=10)


@contextmanager
def patrol_process(args: Sequence[str], log: Path) -> Iterator[subprocess.Popen]:
    """``python -m patrol *args``, its standard error in ``log``; stopped on leaving, whatever happens."""
    with open(log, "w") as err:
        proc = subprocess.Popen([sys.executable, "-m", "patrol", *args], cwd=ROOT, stdout=subprocess.DEVNULL,
                                stderr=err)
    try:
        yield proc
    finally:
        stop(proc)

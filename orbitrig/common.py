"""Small helpers every orbitrig package shares: the installed version, a file's SHA-256, the
capture clock's ticks as seconds, and the progress bar of long computations.

This module imports nothing else of orbitrig (every layer may import it) and only the standard
library at import time (the command line reads the version before anything numerical loads).
"""

from __future__ import annotations

import hashlib
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import TYPE_CHECKING, Any, Protocol

if TYPE_CHECKING:
    import numpy as np
    from numpy.typing import ArrayLike, NDArray

__all__ = ["ProgressTask", "file_sha256", "progress", "ticks_to_seconds", "version"]


def version() -> str:
    """The installed orbitrig's version (``"unknown"`` in a tree without installed metadata)."""
    try:
        from importlib.metadata import PackageNotFoundError
        from importlib.metadata import version as _dist_version
    except ImportError:  # pragma: no cover - the standard library always has it
        return "unknown"
    try:
        return _dist_version("orbitrig")
    except PackageNotFoundError:
        return "unknown"


def file_sha256(path: str | Path, chunk: int = 1 << 20) -> str:
    """SHA-256 (hex) of a file's bytes, read ``chunk`` bytes at a time (bounded memory)."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(chunk), b""):
            h.update(block)
    return h.hexdigest()


def ticks_to_seconds(tick: ArrayLike, start_tick: int, clock_hz: float) -> NDArray[np.float64]:
    """Seconds since arm of capture-clock ticks: (tick − start_tick) / clock_hz (float64).

    The subtraction is done in int64 first, so a 40-bit timestamp keeps every tick (a float64
    of the raw tick would lose the last bits after about 1.3 days at 80 MHz)."""
    import numpy as np

    if not clock_hz > 0:
        raise ValueError(f"clock_hz must be > 0 Hz, got {clock_hz}")
    return (np.asarray(tick, dtype=np.int64) - np.int64(start_tick)) / float(clock_hz)


class ProgressTask(Protocol):
    """What :func:`progress` yields: call ``update(done)`` with the amount done so far."""

    def update(self, done: float) -> None: ...


class _Quiet:
    def update(self, done: float) -> None:
        pass


class _RichTask:
    def __init__(self, prog: Any, task: Any) -> None:
        self._prog, self._task = prog, task

    def update(self, done: float) -> None:
        self._prog.update(self._task, completed=done)


@contextmanager
def progress(label: str, total: float, unit: str = "s", enabled: bool = True
             ) -> Iterator[ProgressTask]:
    """A transient progress bar on the terminal (rich) for ``total`` units of work; yields a
    task whose ``update(done)`` moves it. Disabled, it draws nothing and costs nothing."""
    if not enabled:
        yield _Quiet()
        return
    from rich.progress import BarColumn, Progress, TextColumn, TimeRemainingColumn

    prog = Progress(TextColumn(label), BarColumn(),
                    TextColumn(f"{{task.completed:.2f}}/{{task.total:.2f}} {unit}"),
                    TimeRemainingColumn(), transient=True)
    with prog:
        yield _RichTask(prog, prog.add_task(label, total=total))

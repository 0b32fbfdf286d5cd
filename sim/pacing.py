"""How an emulated board's run advances: on the wall clock, or as far as the host's reads need.

A real board runs on its own clock whether the host reads or not; the emulator can do the
same (``pace`` "realtime" or a speed-up factor: the board catches up with the wall clock on
every access, and the host-side buffer's free room is the core's credit, so a slow host
overflows the core exactly as on hardware) or run only when the host wants words ("fast":
no back-pressure, the stream is the scenario's whatever the host's read sizes).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable

from orbitrig.fpga.board import WordArray
from orbitrig.fpga.memory_board import MemoryWordFifo
from orbitrig.sim.emulation import MAX_STEP_S, Emulation
from orbitrig.sim.errors import EmulatorError

_MIN_FILL_STEP_S = 1e-3   # the shortest step of a fast run (before its word rate is known)


def parse_pace(pace: str | float) -> float | None:
    """None for fast pacing, else the factor over real time ("realtime": 1)."""
    if isinstance(pace, str):
        p = pace.strip().lower()
        if p == "fast":
            return None
        if p in ("realtime", "real-time", "real_time"):
            return 1.0
        try:
            pace = float(p)
        except ValueError:
            raise EmulatorError(f"pace '{pace}': use \"realtime\", \"fast\" or a speed-up "
                                "factor (e.g. 10)") from None
    f = float(pace)
    if not f > 0 or not math.isfinite(f):
        raise EmulatorError(f"pace {pace}: a speed-up factor must be a positive number")
    return f


class PacedRun:
    """The runs of one emulated board: arm, advance at its pace, end by itself.

    ``pace``: the factor over real time, None for fast pacing. ``end_cycle``: the run disarms
    and drains when the core reaches this cycle (None: only when disarmed). ``fifo``: the
    host-side buffer (its free room is the credit of a paced run; its fill is what a fast run
    tops up). ``deliver``: takes every word the core delivers, in order."""

    def __init__(self, emulation: Emulation, pace: float | None, end_cycle: int | None,
                 fifo: MemoryWordFifo, deliver: Callable[[WordArray], None]) -> None:
        self.emulation = emulation
        self.pace = pace
        self.end_cycle = end_cycle
        self._fifo = fifo
        self._deliver = deliver
        self.armed = False
        self._wall0 = 0.0
        self._rate = 0.0            # recent words per cycle, for sizing fast steps

    @property
    def fast(self) -> bool:
        """True for fast pacing (the board runs only when the host reads)."""
        return self.pace is None

    def arm(self, registers: dict[str, int]) -> None:
        """Start a run at cycle 0 now (the wall clock of a paced run starts here)."""
        self.emulation.arm(registers)
        self.armed = True
        self._wall0 = time.monotonic()

    def finish(self) -> None:
        """Disarm: the core drains (its last words are delivered) and the run ends."""
        self._deliver(self.emulation.finish())
        self.armed = False

    def halt(self) -> None:
        """Stop at once: nothing more is delivered (the VI aborted, reset or closed)."""
        self.armed = False

    def step(self, until: int, credit: int | None) -> None:
        """Advance the core to cycle ``until`` (at most the end cycle) with ``credit`` words of
        room on the host side (None: unlimited); deliver its words; end the run at its end."""
        em = self.emulation
        end = self.end_cycle
        if end is not None and until >= end:
            until = end
        before = em.now
        words = em.advance(until, credit)
        if em.now > before:
            r = words.size / (em.now - before)
            self._rate = r if self._rate == 0 else 0.5 * (self._rate + r)
        self._deliver(words)
        if end is not None and em.now >= end:
            self.finish()

    def catch_up(self) -> None:
        """A paced run: advance up to the wall clock (credit: the host buffer's free room, none
        while the transfer is stopped). Nothing in fast pacing or when not armed."""
        if self.pace is None or not self.armed:
            return
        em = self.emulation
        target = int((time.monotonic() - self._wall0) * self.pace * em.clock)
        max_step = int(MAX_STEP_S * em.clock)
        while self.armed and em.now < target:
            room = self._fifo.room if self._fifo.started else 0
            self.step(min(target, em.now + max_step), room)

    def fill(self, want: int, wait_s: float) -> None:
        """A fast run: advance until ``want`` words are buffered on the host side, at most
        ``wait_s`` emulated seconds (steps sized from the recent word rate)."""
        em = self.emulation
        limit = em.now + int(max(wait_s, 0.0) * em.clock)
        max_step = int(MAX_STEP_S * em.clock)
        min_step = int(_MIN_FILL_STEP_S * em.clock)
        while self.armed and self._fifo.buffered < want and em.now < limit:
            room = max(self._fifo.room, 1)
            step = int(0.5 * room / self._rate) if self._rate > 0 else min_step
            step = min(max(step, min_step), max_step, limit - em.now)
            self.step(em.now + max(step, 1), None)

"""A small test-only board with the nifpga Session shape, fed by the reference model
(``orbitrig.fpga.model.CaptureModel``).

It is an ``orbitrig.fpga.memory_board.MemoryBoard`` (registers and the ``Words`` FIFO with
nifpga's semantics: ``read(0, 0)`` peeks, a read that cannot be satisfied in time raises
``nifpga.status.FifoTimeoutError``) that drives the model with the edges of an ideal encoder
ring at constant speed and sine analog inputs, and ends by itself (disarms and drains) after
``duration_s`` like an emulated scenario. Knobs inject the conditions the host must record:
blocked output (overflow), corrupted words, silent channels, read stalls, a wrong firmware
identity or signature.
"""

from __future__ import annotations

import math
import time

import numpy as np

from orbitrig.fpga import words as W
from orbitrig.fpga.memory_board import MemoryBoard, MemoryWordFifo
from orbitrig.fpga.model import CaptureModel, CoreConfig
from orbitrig.fpga.registers import FIRMWARE_ID, firmware_version_word
from orbitrig.fpga.rig import Rig


class FakeTruth:
    """The ``session.truth`` extra: ideal constant-speed motion at 1 kHz."""

    def __init__(self, board: FakeBoard) -> None:
        self.board = board
        self.sent = 0

    def drain(self) -> dict:
        b = self.board
        upto = int(b.model_now() / b.clock * 1000) if b.model is not None else 0
        t = np.arange(self.sent, upto) / 1000.0
        self.sent = max(self.sent, upto)
        return {"t": t, "theta0": 2 * math.pi * b.rev_s * t, "x": 1e-6 * np.cos(t),
                "y": 1e-6 * np.sin(t)}

    def signature(self) -> dict:
        return {s.name: np.zeros(self.board.rig.edges_per_rev(s)) for s in self.board.rig.sensors}

    def attrs(self) -> dict:
        return {"fault_order": 6.654, "seed": 7, "defect": {"ring": "inner", "width_m": 0.0028}}


class FakeBoard(MemoryBoard):
    """The nifpga Session shape over the reference model (see module docstring)."""

    def __init__(self, rig: Rig, duration_s: float = 0.2, *, speed_rpm: float = 500.0,
                 pace: str = "fast", chunk_s: float = 0.005, numpy_data: bool = True,
                 core_fifo_depth: int = 1024, blocked: list | None = None,
                 corrupt_at: tuple = (), silent: dict | None = None,
                 stall: tuple[float, float] | None = None, firmware_id: int = FIRMWARE_ID,
                 version: tuple = (1, 0, 0), signature: str = "ABC123",
                 truth: bool = True, auto_end: bool = True) -> None:
        self.rig = rig
        self.duration_s = duration_s
        self.clock = int(rig.capture.clock_hz)
        self.rev_s = speed_rpm / 60.0
        self.pace = pace
        self.chunk = max(1, int(chunk_s * self.clock))
        self.cfg = CoreConfig(n_digital=rig.n_digital, n_analog=max(rig.n_analog, 1),
                              clock_hz=self.clock, fifo_depth=core_fifo_depth)
        self.blocked = np.asarray(blocked or [], np.int64).reshape(-1, 2)
        self.corrupt_at = set(corrupt_at)     # delivered-word indices replaced by garbage
        self.silent = silent or {}            # channel -> (from_s, to_s) with no pin changes
        self.stall = stall                    # (at_s, for_s) wall seconds: reads get nothing
        self.bitfile_signature = signature
        self.truth = FakeTruth(self) if truth else None
        self.auto_end = auto_end
        self.values = {n: r.reset for n, r in self.cfg.registers().items()}
        self.values["FirmwareId"] = firmware_id
        self.values["FirmwareVersion"] = firmware_version_word(version)
        self.writes: list[tuple[str, int]] = []
        # depth 0 until configured: no host-side limit
        super().__init__(self.values, fifo_depth=0, list_data=not numpy_data)
        self.fifo = self.words_fifo
        self.model: CaptureModel | None = None
        self.delivered = 0
        self.t_arm = 0.0
        self.all_words: list[np.ndarray] = []

    def model_now(self) -> int:
        return self.model.now if self.model is not None else 0

    def read_register(self, name: str) -> int:
        with self.lock:
            if self.model is not None and name in ("Armed", "DroppedEvents", "OverflowSticky",
                                                   "FifoLevel", "Timestamp"):
                return self.model.read(name)
            return self.values[name]

    def write_register(self, name: str, value: int) -> None:
        value = int(value)
        with self.lock:
            self.writes.append((name, value))
            if name == "Arm":
                if value and (self.model is None or not self.model.armed):
                    cfg_regs = {k: self.values[k] for k in
                                ("ChannelEnable", "EdgeMode", "GlitchFilterTicks", "AnalogEnable",
                                 "AnalogPeriodTicks", "HeartbeatPeriodTicks", "TimestampPreload")}
                    self.model = CaptureModel(self.cfg)
                    self.model.arm(cfg_regs)
                    self.t_arm = time.monotonic()
                elif not value and self.model is not None and self.model.armed:
                    self._emit(self.model.drain(self._blocked()))
                return
            self.values[name] = value

    def produce(self, fifo: MemoryWordFifo, n: int, timeout_ms: int) -> None:
        self._pump(n)

    # -- stimulus ----------------------------------------------------------------------------
    def _edges(self, ch_sensor, t0: int, t1: int) -> np.ndarray:
        epr = self.rig.edges_per_rev(ch_sensor)
        rate = epr * self.rev_s                     # edges per second
        phase = ch_sensor.angle_deg / 360.0 * epr
        k0 = math.floor(t0 / self.clock * rate - phase) - 1
        k1 = math.ceil(t1 / self.clock * rate - phase) + 1
        k = np.arange(max(k0, -math.floor(phase)), k1 + 1)
        c = np.ceil((k + phase) / rate * self.clock).astype(np.int64)
        c = c[(c >= max(t0, 1)) & (c < t1)]
        win = self.silent.get(ch_sensor.channel)
        if win is not None:
            a, b = int(win[0] * self.clock), int(win[1] * self.clock)
            c = c[(c < a) | (c >= b)]
        return c

    def _analog(self, m: int):
        def f(ticks: np.ndarray) -> np.ndarray:
            return (8000 * np.sin(2 * np.pi * 37.0 * ticks / self.clock + m)).astype(np.int16)
        return f

    def _blocked(self) -> np.ndarray:
        return self.blocked

    def _emit(self, words: np.ndarray) -> None:
        if not words.size:
            return
        words = words.copy()
        idx = np.arange(self.delivered, self.delivered + words.size)
        for i in self.corrupt_at:
            if idx[0] <= i <= idx[-1]:
                words[i - idx[0]] = np.uint64(0xF0000000DEADBEEF)
        self.delivered += words.size
        self.all_words.append(words)
        self.fifo.push(words)

    def _advance_to(self, until: int) -> None:
        m = self.model
        end = int(self.duration_s * self.clock)
        until = min(until, end) if self.auto_end else until
        while m.armed and m.now < until:
            stop = min(until, m.now + self.chunk)
            digital = [self._edges(self.rig.sensors[self._sensor_index(ch)], m.now, stop)
                       if self._sensor_index(ch) is not None else np.empty(0, np.int64)
                       for ch in range(self.cfg.n_digital)]
            analog = [self._analog(k) for k in range(self.cfg.n_analog)]
            credit = self.fifo.room if self.fifo.depth else None
            self._emit(m.advance(stop, digital, analog, self._blocked(), credit))
            if credit == 0:
                break
        if self.auto_end and m.armed and m.now >= end:
            self._emit(m.drain(self._blocked()))

    def _sensor_index(self, ch: int) -> int | None:
        for i, s in enumerate(self.rig.sensors):
            if s.channel == ch:
                return i
        return None

    def _stalled(self) -> bool:
        if self.stall is None or self.model is None:
            return False
        el = time.monotonic() - self.t_arm
        return self.stall[0] <= el < self.stall[0] + self.stall[1]

    def _pump(self, n: int) -> None:
        m = self.model
        if m is None or not m.armed or self._stalled():
            return
        if self.pace == "realtime":
            self._advance_to(int((time.monotonic() - self.t_arm) * self.clock))
        else:
            # fast: produce at least one chunk per read, more if the host asked for more
            target = m.now + self.chunk
            self._advance_to(target)
            while m.armed and self.fifo.buffered < n:
                self._advance_to(m.now + self.chunk)

    def reference_words(self) -> np.ndarray:
        """Everything this board delivered so far (what /raw/words must equal)."""
        return np.concatenate(self.all_words) if self.all_words else np.empty(0, np.uint64)


def expected_words(rig: Rig, duration_s: float, **kw) -> np.ndarray:
    """The whole stream a FakeBoard with these settings delivers, without a host (fast pace)."""
    b = FakeBoard(rig, duration_s, **kw)
    b.fifos["Words"].configure(1 << 30)
    b.registers["Arm"].write(1)
    b._advance_to(int(duration_s * b.clock) + 1)
    return b.reference_words()


def decode_all(words: np.ndarray) -> W.Decoded:
    """Whole-stream decode (the expectations of the tests)."""
    return W.decode(words)

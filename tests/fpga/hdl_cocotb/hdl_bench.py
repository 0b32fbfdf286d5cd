"""Drive the VHDL capture core with an ``orbitrig.fpga.model.Stimulus`` and collect the words it
delivers.

The mapping of stimulus cycles onto the simulated core is fpga/SPEC.md sections 2 and 4:
cycle 0 is the first rising edge that samples ``arm = 1``; every port value for cycle t
(the pin level p(t) captured by the first synchroniser flop, ``ai_data``, ``out_ready``, the
register ports) is set half a period before rising edge t; pins hold their initial level for
several cycles before arming. A word counts as delivered at edge t when ``out_valid`` and
``out_ready`` are both 1 there. After the armed cycles, ``arm`` returns to 0 and the core is
clocked until it has drained, with ``out_ready`` still following the stimulus.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

import numpy as np
from cocotb.clock import Clock
from cocotb.triggers import FallingEdge, ReadOnly, RisingEdge

from orbitrig.fpga import words as W
from orbitrig.fpga.model import AnalogInput, CaptureModel, CoreConfig, Stimulus, blocked_intervals
from orbitrig.fpga.registers import LIVE_REGISTERS, register_map

CLOCK_PERIOD_PS = 12_500          # 80 MHz; the period does not change what the core computes
IDLE_CYCLES_BEFORE_ARM = 4        # pins constant for at least 3 cycles before cycle 0 (SPEC 4.2)


def port_name(register: str) -> str:
    """The HDL port of a register: its name in snake_case (SPEC section 8)."""
    return re.sub(r"(?<!^)([A-Z])", r"_\1", register).lower()


@dataclass
class RunResult:
    """What one armed run delivered, and the indicators read after it drained."""

    words: np.ndarray
    dropped_events: int
    overflow_sticky: int
    timestamp_ok: bool
    armed_during: int
    armed_after: int
    cycles: int
    left_in_fifo: int = 0          # words still in the FIFO when a run stops without draining


def configured_registers(cfg: CoreConfig, stim: Stimulus) -> dict[str, int]:
    """Register values at arm: the register map's defaults overridden by the stimulus."""
    regs = {n: r.reset for n, r in register_map(cfg.n_digital, cfg.n_analog, cfg.clock_hz,
                                                cfg.fifo_depth).items() if r.access == "RW"}
    regs.update({k: int(v) for k, v in stim.registers.items()})
    return regs


def _per_cycle(cfg: CoreConfig, stim: Stimulus, regs: dict[str, int]):
    """Port values for every armed cycle, packed as the ports take them."""
    n = stim.n_cycles
    cycles = np.arange(n, dtype=np.int64)
    levels = list(stim.initial_levels) or [0] * cfg.n_digital
    din = np.zeros(n, np.int64)
    for k in range(cfg.n_digital):
        chg = np.asarray(stim.digital[k] if k < len(stim.digital) else (), np.int64)
        toggles = np.zeros(n, np.int64)
        np.add.at(toggles, chg, 1)
        level = (int(bool(levels[k])) + np.cumsum(toggles)) & 1    # p(t)
        din |= level << k
    ai = np.zeros(n, np.uint64)
    for m in range(cfg.n_analog):
        src = stim.analog[m] if m < len(stim.analog) else None
        if src is None:
            continue
        codes = src.at(cycles) if isinstance(src, AnalogInput) else np.asarray(src(cycles))
        ai |= (codes.astype(np.int64) & 0xFFFF).astype(np.uint64) << np.uint64(16 * m)
    live = {name: np.full(n, regs[name], np.int64) for name in LIVE_REGISTERS}
    clear = np.zeros(n, bool)
    for c, name, v in sorted(stim.writes, key=lambda w: w[0]):
        if name == "ClearOverflow":
            clear[c] = bool(v)
        else:
            live[name][c:] = int(v)
    return [int(x) for x in din], [int(x) for x in ai], live, clear


class CoreBench:
    """One simulated core: clock, reset, and runs of stimuli against the reference model."""

    def __init__(self, dut) -> None:
        self.dut = dut
        self._driven: dict[str, int] = {}
        self.clock = Clock(dut.clk, CLOCK_PERIOD_PS, unit="ps")

    def config(self) -> CoreConfig:
        """The generics the core was built with, read from its indicators."""
        d = self.dut
        return CoreConfig(d.num_digital.value.to_unsigned(), d.num_analog.value.to_unsigned(),
                          d.clock_hz.value.to_unsigned(), d.fifo_depth.value.to_unsigned())

    def _drive(self, port: str, value: int) -> None:
        if self._driven.get(port) != value:
            getattr(self.dut, port).value = value
            self._driven[port] = value

    async def start(self) -> None:
        """Start the clock and reset the core with every input at rest."""
        self.clock.start(start_high=False)
        self.dut.reset.value = 1
        for port in ("arm", "clear_overflow", "out_ready", "din", "ai_data", "timestamp_preload"):
            self._drive(port, 0)
        for name in LIVE_REGISTERS:
            self._drive(port_name(name), 0)
        for _ in range(3):
            await RisingEdge(self.dut.clk)
        await FallingEdge(self.dut.clk)
        self.dut.reset.value = 0
        for _ in range(2):
            await FallingEdge(self.dut.clk)

    def stop(self) -> None:
        self.clock.stop()

    async def run(self, cfg: CoreConfig, stim: Stimulus, drain: bool = True) -> RunResult:
        """Arm, run the stimulus, disarm and drain; returns the delivered words.

        With ``drain=False`` the run stops right after disarming, words still inside the core
        (the next run then arms over them)."""
        dut = self.dut
        regs = configured_registers(cfg, stim)
        din, ai, live, clear = _per_cycle(cfg, stim, regs)
        blocked = blocked_intervals(stim.ready)
        ready_until = int(blocked[:, 1].max()) if blocked.size else 0
        ready = np.ones(max(stim.n_cycles, ready_until) + 1, bool)
        for a, b in blocked:
            ready[a:b] = False

        # disarmed: pins at their initial level, registers at their values at arm, and no
        # transfer (a word left by a previous run must not leave unobserved)
        self._drive("arm", 0)
        self._drive("out_ready", 0)
        self._drive("clear_overflow", 0)
        self._drive("timestamp_preload", regs["TimestampPreload"])
        for name in LIVE_REGISTERS:
            self._drive(port_name(name), regs[name])
        levels = list(stim.initial_levels) or [0] * cfg.n_digital
        self._drive("din", sum(int(bool(v)) << k for k, v in enumerate(levels)))
        for _ in range(IDLE_CYCLES_BEFORE_ARM):
            await FallingEdge(dut.clk)

        out: list[int] = []
        live_ports = [(port_name(n), live[n]) for n in LIVE_REGISTERS]
        armed_during = -1
        for t in range(stim.n_cycles):
            # we are half a period before rising edge t: set what edge t samples
            self._drive("arm", 1)
            self._drive("din", din[t])
            self._drive("ai_data", ai[t])
            for port, values in live_ports:
                self._drive(port, int(values[t]))
            self._drive("clear_overflow", int(clear[t]))
            r = int(ready[t])
            self._drive("out_ready", r)
            if t == 0:
                # out_valid depends on arm in the arming cycle: read it once the writes settled
                await ReadOnly()
            if r and int(dut.out_valid.value):
                out.append(int(dut.out_data.value.to_unsigned()))
            if t == stim.n_cycles // 2:
                armed_during = int(dut.armed.value)
            await FallingEdge(dut.clk)

        if not drain:
            self._drive("arm", 0)
            self._drive("out_ready", 0)
            await FallingEdge(dut.clk)
            return RunResult(np.asarray(out, np.uint64), dut.dropped_events.value.to_unsigned(),
                             int(dut.overflow_sticky.value), True, armed_during,
                             int(dut.armed.value), stim.n_cycles + 1,
                             dut.fifo_level.value.to_unsigned())

        # drained once the FIFO is empty at the start of two consecutive cycles: with nothing
        # armed, a pending word, an unreported drop or a due heartbeat is written in the first
        self._drive("arm", 0)
        self._drive("clear_overflow", 0)
        t = stim.n_cycles
        limit = t + ready_until + 8 * (cfg.fifo_depth + cfg.n_sources) + 4 * len(out) + 200
        empty_run = 0
        while empty_run < 2 and t < limit:
            r = int(ready[t]) if t < ready.size else 1
            self._drive("out_ready", r)
            level = int(dut.fifo_level.value)
            empty_run = empty_run + 1 if level == 0 else 0
            if r and int(dut.out_valid.value):
                out.append(int(dut.out_data.value.to_unsigned()))
            await FallingEdge(dut.clk)
            t += 1
        # a few more ready cycles: a conforming core delivers nothing more
        for _ in range(4):
            self._drive("out_ready", 1)
            if int(dut.out_valid.value):
                out.append(int(dut.out_data.value.to_unsigned()))
            await FallingEdge(dut.clk)
            t += 1
        expected_t = (regs["TimestampPreload"] + t) & W.TIMESTAMP_MASK
        return RunResult(
            words=np.asarray(out, np.uint64),
            dropped_events=int(dut.dropped_events.value.to_unsigned()),
            overflow_sticky=int(dut.overflow_sticky.value),
            timestamp_ok=int(dut.timestamp.value.to_unsigned()) == expected_t,
            armed_during=armed_during, armed_after=int(dut.armed.value), cycles=t)


def describe(word: int) -> str:
    """One word in words: tag name and fields, for mismatch reports."""
    tag = word >> 60
    name = W.TAG_NAMES.get(tag, "invalid")
    if tag in (W.TAG_EDGE, W.TAG_ANALOG):
        return f"{name} ch{(word >> 56) & 0xF} {word:016X}"
    return f"{name} {word:016X}"


def compare(label: str, cfg: CoreConfig, stim: Stimulus, got: RunResult) -> list[str]:
    """Differences between the core's run and ``CaptureModel(cfg).run(stim)`` (empty: equal)."""
    model = CaptureModel(cfg)
    want = model.run(stim)
    problems = []
    if not np.array_equal(got.words, want):
        n = min(got.words.size, want.size)
        diff = np.flatnonzero(got.words[:n] != want[:n])
        i = int(diff[0]) if diff.size else n
        g = describe(int(got.words[i])) if i < got.words.size else "(end)"
        w = describe(int(want[i])) if i < want.size else "(end)"
        problems.append(f"{label}: {got.words.size} words from the HDL, {want.size} from the "
                        f"model; first difference at word {i}: HDL {g}, model {w}")
    for name, hdl in (("DroppedEvents", got.dropped_events),
                      ("OverflowSticky", got.overflow_sticky)):
        if hdl != model.read(name):
            problems.append(f"{label}: {name} reads {hdl}, the model says {model.read(name)}")
    if not got.timestamp_ok:
        problems.append(f"{label}: Timestamp is not TimestampPreload + cycles since arm")
    if stim.n_cycles > 1 and got.armed_during != 1:
        problems.append(f"{label}: Armed read {got.armed_during} while armed")
    if got.armed_after != 0:
        problems.append(f"{label}: Armed read {got.armed_after} after disarming")
    return problems

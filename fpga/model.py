"""The bit-exact reference model of the capture core: the executable form of ``fpga/SPEC.md``.

Two implementations of the same specification live here:

* :func:`simulate_cycles` follows the spec's per-cycle pseudo-code (§9) literally, one Python
  iteration per clock cycle. It is slow and exists to be obviously right.
* :class:`CaptureModel` is event-driven (compiled with numba): it generates events from the
  input changes and only visits cycles where something happens, jumping over idle stretches and
  stalls. It is incremental (``advance`` chunk by chunk with bounded memory), which is what the
  emulator streams from, and :meth:`CaptureModel.run` gives the one-shot form.

The tests prove both produce the same words on random stimuli; the HDL and the emulator must
produce the same words as :meth:`CaptureModel.run`.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from orbitrig.fpga import words as W
from orbitrig.fpga.errors import StimulusError
from orbitrig.fpga.model_kernels import (ST_CREDIT, ST_DROPS, ST_LAST_DROP, ST_NPEND, ST_OCC,
                                         ST_PRELOAD, ST_SIZE, ST_T, ST_TOTAL, T_MASK, analog_words,
                                         arbiter, digital_events, edge_words, periodic_fires)
from orbitrig.fpga.registers import LIVE_REGISTERS, Register, register_map

IntArray = npt.NDArray[np.int64]
WordArray = npt.NDArray[np.uint64]
# a chunk's events: source s owns [offsets[s], offsets[s+1]) of the cycle-sorted (cycle, word)
Events = tuple[IntArray, IntArray, WordArray]



@dataclass(frozen=True)
class CoreConfig:
    """Build-time generics of the core (cannot change while running)."""

    n_digital: int = 3
    n_analog: int = 2
    clock_hz: int = 80_000_000
    fifo_depth: int = 1024

    def __post_init__(self) -> None:
        if not 1 <= self.n_digital <= 16:
            raise StimulusError(f"n_digital={self.n_digital}: the core has 1..16 edge channels")
        if not 0 <= self.n_analog <= 4:
            raise StimulusError(f"n_analog={self.n_analog}: the core has 0..4 analog channels")
        if not 0 < self.clock_hz < 1 << 32:
            raise StimulusError(f"clock_hz={self.clock_hz} must be a positive 32-bit integer")
        if self.fifo_depth < 2:
            raise StimulusError(f"fifo_depth={self.fifo_depth}: the FIFO needs at least 2 words")

    @property
    def n_sources(self) -> int:
        """Arbiter sources: header, heartbeat, digital channels, analog channels."""
        return 2 + self.n_digital + self.n_analog

    def registers(self) -> dict[str, Register]:
        """The register map for these generics."""
        return register_map(self.n_digital, self.n_analog, self.clock_hz, self.fifo_depth)


@dataclass
class AnalogInput:
    """Value on one analog input port over time: ``codes[i]`` from cycle ``ticks[i]`` until the
    next entry (0 before the first). Codes are int16 (the ADC's two's-complement code)."""

    ticks: np.ndarray
    codes: np.ndarray

    def at(self, t: np.ndarray) -> np.ndarray:
        """Port values at cycles ``t`` (int16)."""
        i = np.searchsorted(self.ticks, t, side="right") - 1
        out = np.zeros(np.shape(t), dtype=np.int16)
        ok = i >= 0
        out[ok] = self.codes[i[ok]]
        return out


AnalogSource = AnalogInput | Callable[[np.ndarray], np.ndarray] | None


@dataclass
class Stimulus:
    """Everything that drives one run of the core, in cycles since arm (cycle 0 = first armed).

    digital:  per channel, the sorted cycles at which the pin level sampled by the first
              synchroniser flop changes (>= 0); the pin holds ``initial_levels`` before.
    analog:   per channel an :class:`AnalogInput` (or a callable ticks -> codes), or None (0).
    ready:    output back-pressure: None (always ready), a per-cycle bool array (cycles past
              its end are ready), or an (k, 2) array of blocked [start, end) cycle intervals.
    registers: configuration values at arm (names of the register map).
    writes:   (cycle, name, value) changes of live registers, effective from that cycle.
    """

    n_cycles: int
    digital: Sequence[np.ndarray] = ()
    initial_levels: Sequence[int] = ()
    analog: Sequence[AnalogSource] = ()
    ready: np.ndarray | None = None
    registers: dict[str, int] = field(default_factory=dict)
    writes: Sequence[tuple[int, str, int]] = ()


def blocked_intervals(ready: np.ndarray | None) -> np.ndarray:
    """Normalise a ready description to sorted, merged, blocked [start, end) intervals."""
    if ready is None:
        return np.empty((0, 2), np.int64)
    r = np.asarray(ready)
    if r.ndim == 1:  # a per-cycle ready flag
        r = r.astype(bool)
        d = np.diff(np.concatenate(([1], r.astype(np.int8), [1])))
        starts = np.flatnonzero(d == -1)
        ends = np.flatnonzero(d == 1)
        return np.stack([starts, ends], axis=1).astype(np.int64)
    r = np.asarray(r, dtype=np.int64).reshape(-1, 2)
    if r.size == 0:
        return np.empty((0, 2), np.int64)
    if np.any(r[:, 1] < r[:, 0]):
        raise StimulusError("ready: each blocked interval needs start <= end")
    r = r[np.argsort(r[:, 0], kind="stable")]
    merged = [list(r[0])]
    for a, b in r[1:]:
        if a <= merged[-1][1]:
            merged[-1][1] = max(merged[-1][1], b)
        else:
            merged.append([a, b])
    return np.asarray([m for m in merged if m[1] > m[0]], dtype=np.int64).reshape(-1, 2)


# --- register schedules ------------------------------------------------------------------------
class _Schedule:
    """Piecewise-constant value of each live register over cycles."""

    def __init__(self, initial: dict[str, int]) -> None:
        self.ticks = {n: [0] for n in LIVE_REGISTERS}
        self.vals = {n: [int(initial[n])] for n in LIVE_REGISTERS}

    def add(self, cycle: int, name: str, value: int) -> None:
        if cycle < self.ticks[name][-1]:
            raise StimulusError(f"writes: {name} at cycle {cycle} is earlier than a previous write")
        if cycle == self.ticks[name][-1]:
            self.vals[name][-1] = int(value)
        else:
            self.ticks[name].append(int(cycle))
            self.vals[name].append(int(value))

    def arrays(self, name: str) -> tuple[np.ndarray, np.ndarray]:
        return (np.asarray(self.ticks[name], np.int64), np.asarray(self.vals[name], np.int64))

    def value_at(self, name: str, cycle: int) -> int:
        t = self.ticks[name]
        i = int(np.searchsorted(t, cycle, side="right")) - 1
        return self.vals[name][max(i, 0)]


# --- the event-driven model --------------------------------------------------------------------
class CaptureModel:
    """Event-driven, bit-exact model of the capture core.

    Typical use::

        words = CaptureModel(CoreConfig()).run(stimulus)       # one shot, drained

    or incrementally (the emulator)::

        m = CaptureModel(cfg); m.arm(registers, initial_levels)
        chunk = m.advance(until, digital_changes, analog, blocked, credit)
    """

    def __init__(self, config: CoreConfig | None = None) -> None:
        self.config = config or CoreConfig()
        self._regs = self.config.registers()
        self.armed = False

    # -- configuration ---------------------------------------------------------------------
    def _check_registers(self, values: Mapping[str, int]) -> dict[str, int]:
        out = {n: r.reset for n, r in self._regs.items() if r.access != "R"}
        for name, v in values.items():
            if name not in self._regs or self._regs[name].access == "R":
                raise StimulusError(f"registers: '{name}' is not a writable register of the core")
            out[name] = self._regs[name].check(v)
        return out

    def arm(self, registers: Mapping[str, int] | None = None,
            initial_levels: Sequence[int] = ()) -> None:
        """Arm the core: reset counters and FIFO, load the preload, queue header and heartbeat."""
        cfg = self.config
        vals = self._check_registers(registers or {})
        self.values = vals
        self.schedule = _Schedule(vals)
        lv = list(initial_levels) or [0] * cfg.n_digital
        if len(lv) != cfg.n_digital:
            raise StimulusError(f"initial_levels: {len(lv)} levels for {cfg.n_digital} channels")
        self.preload: int = vals["TimestampPreload"] & W.TIMESTAMP_MASK
        self.filt = [np.array([int(bool(v)), int(bool(v)), -1, 0, -1, 0], np.int64) for v in lv]
        self.hb_last = -(1 << 62)
        self.an_last = -(1 << 62)
        self.now = 0
        st = np.zeros(ST_SIZE, np.int64)
        st[ST_PRELOAD] = self.preload
        st[ST_LAST_DROP] = -1
        st[ST_CREDIT] = -1
        self.st = st
        self.fifo = np.zeros(cfg.fifo_depth, np.uint64)
        self.pend_w = np.zeros(cfg.n_sources, np.uint64)
        self.pend_v = np.zeros(cfg.n_sources, np.bool_)
        self.last_clear = -1
        self.armed = True
        self._header_due = True

    def write(self, cycle: int, name: str, value: int) -> None:
        """Schedule a register write effective from ``cycle`` (>= the model's current cycle)."""
        if name == "ClearOverflow":
            if value:
                self.last_clear = int(cycle)
            return
        if name not in LIVE_REGISTERS:
            raise StimulusError(f"writes: '{name}' cannot change while armed "
                                f"(live registers: {', '.join(LIVE_REGISTERS)})")
        if cycle < self.now:
            raise StimulusError(f"writes: {name} at cycle {cycle} is in the past (now {self.now})")
        self.schedule.add(int(cycle), name, self._regs[name].check(value))

    def read(self, name: str) -> int:
        """Value of an indicator or control register now."""
        if name == "Armed":
            return int(self.armed)
        if name == "DroppedEvents":
            return int(self.st[ST_TOTAL])
        if name == "OverflowSticky":
            return int(self.st[ST_LAST_DROP] >= 0 and self.st[ST_LAST_DROP] >= self.last_clear)
        if name == "FifoLevel":
            return int(self.st[ST_OCC])
        if name == "Timestamp":
            return (self.preload + self.now) & W.TIMESTAMP_MASK
        if name in LIVE_REGISTERS:
            return self.schedule.value_at(name, self.now)
        if name in self.values:
            return self.values[name]
        return self._regs[name].reset

    # -- event generation --------------------------------------------------------------------
    def fire_ticks(self, until: int) -> IntArray:
        """Cycles in [now, until) at which analog samples will be taken (no state change)."""
        f: IntArray
        f, _ = periodic_fires(self.an_last, self.now, until,
                              *self.schedule.arrays("AnalogPeriodTicks"))
        return f

    def _events(self, until: int, digital: Sequence[np.ndarray],
                analog: Sequence[AnalogSource]) -> Events:
        """Events of cycles [now, until) as one cycle-sorted run per source.

        Returns (src_off, cycle, word): source s owns [src_off[s], src_off[s+1])."""
        cfg = self.config
        t0 = self.now
        pre = self.preload
        runs: list[tuple[np.ndarray, np.ndarray]] = [None] * cfg.n_sources  # type: ignore
        e64 = np.empty(0, np.int64)
        if self._header_due:
            runs[0] = (np.zeros(1, np.int64), np.asarray(
                [W.encode_header(cfg.n_digital, cfg.n_analog, cfg.clock_hz)], np.uint64))
            self._header_due = False
        # heartbeats: unconditional at cycle 0, then by the period register
        if t0 == 0 and until > 0:
            self.hb_last = 0
            f, self.hb_last = periodic_fires(0, 1, until,
                                             *self.schedule.arrays("HeartbeatPeriodTicks"))
            hbt = np.concatenate((np.zeros(1, np.int64), f))
        else:
            hbt, self.hb_last = periodic_fires(self.hb_last, t0, until,
                                                *self.schedule.arrays("HeartbeatPeriodTicks"))
        runs[1] = (hbt, W.encode_heartbeat((pre + hbt) & T_MASK))
        g = self.schedule.arrays("GlitchFilterTicks")
        en = self.schedule.arrays("ChannelEnable")
        md = self.schedule.arrays("EdgeMode")
        for ch in range(cfg.n_digital):
            chg = np.asarray(digital[ch] if ch < len(digital) else e64, dtype=np.int64)
            if chg.size and (chg[0] < t0 or chg[-1] >= until or np.any(np.diff(chg) <= 0)):
                raise StimulusError(f"digital[{ch}]: change cycles must be strictly increasing "
                                    f"and within [{t0}, {until})")
            acc, lev, tsc, sq = digital_events(chg, self.filt[ch], until, t0, ch, *g, *en, *md)
            runs[2 + ch] = (acc, edge_words(ch, lev, sq, (pre + tsc) & T_MASK))
        if cfg.n_analog:
            fires, self.an_last = periodic_fires(self.an_last, t0, until,
                                                  *self.schedule.arrays("AnalogPeriodTicks"))
            full = (pre + fires) & T_MASK
            ae_t, ae_v = self.schedule.arrays("AnalogEnable")
            one_mask = ae_t.size == 1
            ae = ae_v[:0] if one_mask else ae_v[np.searchsorted(ae_t, fires, side="right") - 1]
            for m in range(cfg.n_analog):
                if one_mask:
                    sel = slice(None) if (ae_v[0] >> m) & 1 else slice(0, 0)
                else:
                    sel = ((ae >> m) & 1).astype(bool)
                fm, tm = fires[sel], full[sel]
                srcf = analog[m] if m < len(analog) else None
                if srcf is None or fm.size == 0:
                    codes = np.zeros(fm.size, np.int16)
                elif isinstance(srcf, AnalogInput):
                    codes = srcf.at(fm)
                else:
                    codes = np.asarray(srcf(fm))
                    if codes.dtype != np.int16:   # the 16-bit two's-complement code
                        codes = codes.astype(np.int64).astype(np.int16)
                    if codes.shape != fm.shape:
                        raise StimulusError(f"analog[{m}]: the callable returned {codes.shape[0]} "
                                            f"codes for {fm.size} sample cycles")
                runs[2 + cfg.n_digital + m] = (fm, analog_words(m, codes, tm))
        empty = (e64, np.empty(0, np.uint64))
        runs = [r if r is not None else empty for r in runs]
        off = np.zeros(cfg.n_sources + 1, np.int64)
        off[1:] = np.cumsum([r[0].size for r in runs])
        return (off, np.concatenate([r[0] for r in runs]), np.concatenate([r[1] for r in runs]))

    # -- stepping ----------------------------------------------------------------------------
    def advance(self, until: int, digital: Sequence[np.ndarray] = (),
                analog: Sequence[AnalogSource] = (), blocked: np.ndarray | None = None,
                credit: int | None = None) -> np.ndarray:
        """Run cycles [now, until) and return the words the output delivered (DMA accepted).

        ``digital``: per channel the pin-change cycles within [now, until); ``analog``: port
        values; ``blocked``: blocked-output intervals (absolute cycles); ``credit``: at most this
        many words are accepted in this call (the host buffer's free room), None = unlimited.
        """
        if not self.armed:
            raise StimulusError("advance: the core is not armed; call arm() first")
        until = int(until)
        if until < self.now:
            raise StimulusError(f"advance: until={until} is before now={self.now}")
        ev = self._events(until, digital, analog)
        return self._run_arbiter(until, ev, blocked, credit, stop_when_empty=False)

    def _run_arbiter(self, until: int, ev: Events, blocked: np.ndarray | None,
                     credit: int | None, stop_when_empty: bool) -> WordArray:
        b = blocked_intervals(blocked)
        self.st[ST_T] = self.now
        self.st[ST_CREDIT] = -1 if credit is None else max(int(credit), 0)
        # delivered <= FIFO content + pending + every event, plus one overflow record each
        cap = int(self.st[ST_OCC]) + self.config.n_sources + 3 * ev[1].size + 4
        out = np.empty(cap, np.uint64)
        n = arbiter(until, ev[0], ev[1], ev[2], np.ascontiguousarray(b[:, 0]),
                     np.ascontiguousarray(b[:, 1]), self.st, self.fifo, self.pend_w, self.pend_v,
                     out, 1, stop_when_empty)
        self.now = int(self.st[ST_T]) if not stop_when_empty else self.now
        return out[:n]

    def drain(self, blocked: np.ndarray | None = None, max_cycles: int = 1 << 40) -> np.ndarray:
        """Disarm and let the output drain: pending events, any overflow record and the FIFO
        are delivered (no new events). Returns the delivered words."""
        e = np.empty(0, np.int64)
        self.st[ST_T] = self.now
        off = np.zeros(self.config.n_sources + 1, np.int64)
        out = self._run_arbiter(self.now + max_cycles, (off, e, np.empty(0, np.uint64)),
                                blocked, None, stop_when_empty=True)
        self.now = int(self.st[ST_T])
        self.armed = False
        return out

    @property
    def state_summary(self) -> dict[str, int]:
        """Counters for status displays and tests."""
        return {"cycle": self.now, "fifo_level": int(self.st[ST_OCC]),
                "pending": int(self.st[ST_NPEND]), "dropped_total": int(self.st[ST_TOTAL]),
                "drops_unreported": int(self.st[ST_DROPS])}

    def run(self, stimulus: Stimulus, drain: bool = True) -> np.ndarray:
        """Arm, run ``stimulus.n_cycles`` cycles, then (by default) disarm and drain.

        Returns every word the core produced, in output order (uint64)."""
        self.arm(stimulus.registers, stimulus.initial_levels)
        for cyc, name, val in sorted(stimulus.writes, key=lambda w: w[0]):
            self.write(cyc, name, val)
        blocked = blocked_intervals(stimulus.ready)
        parts = [self.advance(stimulus.n_cycles, stimulus.digital, stimulus.analog, blocked)]
        if drain:
            parts.append(self.drain(blocked))
        return np.concatenate(parts)


# --- the literal per-cycle form (spec §9), for verification -------------------------------------
def simulate_cycles(config: CoreConfig, stimulus: Stimulus, drain: bool = True) -> np.ndarray:
    """Simulate the core one clock cycle at a time, exactly as the spec's pseudo-code reads.

    Slow (a Python loop per cycle): use it for short stimuli to check :class:`CaptureModel`."""
    cfg = config
    regs = CaptureModel(cfg)._check_registers(stimulus.registers)
    sched = _Schedule(regs)
    clear = []
    for cyc, name, val in sorted(stimulus.writes, key=lambda w: w[0]):
        if name == "ClearOverflow":
            clear.append(cyc)
        else:
            sched.add(cyc, name, val)
    N, M, D = cfg.n_digital, cfg.n_analog, cfg.fifo_depth
    pre = regs["TimestampPreload"] & W.TIMESTAMP_MASK
    lv = [int(bool(v)) for v in (list(stimulus.initial_levels) or [0] * N)]
    pins = []
    for ch in range(N):
        chg = np.asarray(stimulus.digital[ch] if ch < len(stimulus.digital) else (), np.int64)
        pins.append(set(int(c) for c in chg))
    level_now = list(lv)                  # p(t): pin value captured by the first flop at edge t
    p_prev = list(lv)                     # p(t-1): the first flop's output in cycle t
    p_prev2 = list(lv)                    # p(t-2): the second flop's output = y(t)
    y_prev = list(lv)                     # y(t-1)
    F = list(lv)
    cnt = [0xFFFF] * N
    tc = [0] * N
    seq = [0] * N
    blocked = blocked_intervals(stimulus.ready)
    horizon = max([stimulus.n_cycles] + [int(b) for _, b in blocked]) + 1
    ready_flag = np.ones(horizon, bool)
    for a, b in blocked:
        ready_flag[a:b] = False
    live = {n: [sched.value_at(n, c) for c in range(stimulus.n_cycles)] for n in LIVE_REGISTERS}

    def ready(t: int) -> bool:
        return t >= horizon or bool(ready_flag[t])

    fifo: list[int] = []
    pend: list[int | None] = [None] * cfg.n_sources
    drops = first = 0
    need_hb = False
    hb_age = an_age = 0
    out: list[int] = []
    t = 0
    n_total = stimulus.n_cycles
    while True:
        armed = t < n_total
        if not armed and (not drain or (not fifo and all(p is None for p in pend)
                                        and drops == 0 and not need_hb)):
            break
        T = (pre + t) & W.TIMESTAMP_MASK
        occ = len(fifo)
        # 1. output
        if occ > 0 and ready(t):
            out.append(fifo.pop(0))
        # 2. one write into the FIFO, decided on the occupancy at the start of the cycle
        w = None
        if need_hb:
            w = int(W.encode_heartbeat(T))
            need_hb = False
        elif drops > 0:
            if occ <= D - 2:
                w = int(W.encode_overflow(drops, first))
                drops = 0
                need_hb = True
        elif occ < D:
            for s in range(cfg.n_sources):
                if pend[s] is not None:
                    w = pend[s]
                    pend[s] = None
                    break
        if w is not None:
            fifo.append(w)
        if armed:
            # 3. inputs: synchroniser, glitch filter, edge selection
            new: list[tuple[int, int, int]] = []   # (source, word, timestamp)
            if t == 0:
                new.append((0, int(W.encode_header(N, M, cfg.clock_hz)), T))
            hb_p = live["HeartbeatPeriodTicks"][t]
            if t == 0:
                hb_age = 0
                new.append((1, int(W.encode_heartbeat(T)), T))
            else:
                hb_age = min(hb_age + 1, 0xFFFFFFFF)
                if hb_p != 0 and hb_age >= hb_p:
                    hb_age = 0
                    new.append((1, int(W.encode_heartbeat(T)), T))
            G = max(1, live["GlitchFilterTicks"][t])
            en = live["ChannelEnable"][t]
            mode = live["EdgeMode"][t]
            for ch in range(N):
                if t in pins[ch]:
                    level_now[ch] ^= 1
                y = p_prev2[ch]                 # after two synchroniser flops: p(t-2)
                if y != y_prev[ch]:
                    cnt[ch] = 1
                    tc[ch] = (pre + t - 2) & W.TIMESTAMP_MASK
                else:
                    cnt[ch] = min(cnt[ch] + 1, 0xFFFF)
                if y != F[ch] and cnt[ch] >= G:
                    F[ch] = y
                    bit = 2 * ch + (0 if y == 1 else 1)
                    if (en >> ch) & 1 and (mode >> bit) & 1:
                        new.append((2 + ch, int(W.encode_edges(ch, y, seq[ch], tc[ch])), tc[ch]))
                        seq[ch] = (seq[ch] + 1) & W.SEQ_MASK
                y_prev[ch] = y
                p_prev2[ch] = p_prev[ch]
                p_prev[ch] = level_now[ch]
            an_p = live["AnalogPeriodTicks"][t]
            an_age = 0xFFFFFFFF if t == 0 else min(an_age + 1, 0xFFFFFFFF)
            if M and an_p != 0 and an_age >= an_p:
                an_age = 0
                ae = live["AnalogEnable"][t]
                for m in range(M):
                    if (ae >> m) & 1:
                        srcf = stimulus.analog[m] if m < len(stimulus.analog) else None
                        if srcf is None:
                            code = 0
                        elif isinstance(srcf, AnalogInput):
                            code = int(srcf.at(np.asarray([t]))[0])
                        else:
                            code = int(np.asarray(srcf(np.asarray([t], np.int64)))[0])
                        new.append((2 + N + m, int(W.encode_analog(m, code, T)), T))
            for s, word, ts in new:
                if pend[s] is not None:
                    if s != 1:
                        if drops == 0:
                            first = ts
                        drops += 1
                else:
                    pend[s] = word
        t += 1
    return np.asarray(out, dtype=np.uint64)

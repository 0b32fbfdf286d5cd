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

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numba
import numpy as np

from orbitrig.fpga import words as W
from orbitrig.fpga.errors import StimulusError
from orbitrig.fpga.registers import LIVE_REGISTERS, register_map

_T_MASK = np.int64(W.TIMESTAMP_MASK)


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

    def registers(self) -> dict:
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
    registers: dict = field(default_factory=dict)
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


# --- compiled kernels --------------------------------------------------------------------------
@numba.njit(cache=True, nogil=True)
def _seg_at(st, t, k):
    """Advance segment index k so that st[k] <= t < st[k+1]."""
    while k + 1 < st.size and st[k + 1] <= t:
        k += 1
    return k


@numba.njit(cache=True, nogil=True)
def _first_accept(c, lo, hi, g_t, g_v):
    """First cycle t in [lo, hi] with t - c >= max(1, G(t)); -1 if none."""
    k = _seg_at(g_t, lo, 0)
    t = lo
    while t <= hi:
        g = g_v[k]
        if g < 1:
            g = 1
        seg_end = g_t[k + 1] - 1 if k + 1 < g_t.size else hi
        if seg_end > hi:
            seg_end = hi
        cand = c + g
        if cand < t:
            cand = t
        if cand <= seg_end:
            return cand
        t = seg_end + 1
        k += 1
    return -1


@numba.njit(cache=True, nogil=True)
def _digital_events(changes, st, until, t0, ch, g_t, g_v, en_t, en_v, md_t, md_v):
    """Run one channel's synchroniser and glitch filter over cycles [t0, until).

    A pin change at cycle c reaches the filter (after the two synchroniser flops) at c + 2;
    the level is accepted at the first cycle t with t - (c + 1) >= G(t) while it lasts, i.e. up
    to the cycle after the next change. st (int64[6]): accepted level F, current run level y,
    run start c (-1: stable since arm), sequence counter, and a run that closed at the chunk's
    end but may still be accepted in the next chunk's first cycle (start, level; -1: none).
    Returns (accept_cycle, level, timestamp cycle, seq) of generated events."""
    n = changes.size
    cap = n + 2
    acc = np.empty(cap, np.int64)
    lev = np.empty(cap, np.int64)
    tsc = np.empty(cap, np.int64)
    sqs = np.empty(cap, np.int64)
    m = 0
    F, y, c, seq, pc, py = st[0], st[1], st[2], st[3], st[4], st[5]
    ke = 0
    km = 0
    last = until - 1
    for j in range(-1, n + 1):
        if j == -1:
            # the run carried over from the previous chunk: only cycle t0 is left to it
            if pc < 0 or t0 > last:
                continue
            rc, ry, lo, hi = pc, py, t0, t0
            pc = -1
        else:
            rc, ry = c, y
            lo = c + 2
            hi = changes[j] + 1 if j < n else last
            if lo < t0:
                lo = t0
        if rc >= 0 and ry != F:
            top = hi if hi < last else last
            t = _first_accept(rc + 1, lo, top, g_t, g_v) if lo <= top else -1
            if t >= 0:
                F = ry
                ke = _seg_at(en_t, t, ke)
                km = _seg_at(md_t, t, km)
                if (en_v[ke] >> ch) & 1:
                    bit = 2 * ch + (0 if ry == 1 else 1)
                    if (md_v[km] >> bit) & 1:
                        acc[m] = t
                        lev[m] = ry
                        tsc[m] = rc
                        sqs[m] = seq & 0x7FFF
                        seq += 1
                        m += 1
            elif j >= 0 and j < n and hi > last:
                pc, py = rc, ry          # its last chance is cycle `until`, in the next chunk
        if 0 <= j < n:
            c = changes[j]
            y = 1 - y
    st[0], st[1], st[2], st[3], st[4], st[5] = F, y, c, seq, pc, py
    return acc[:m], lev[:m], tsc[:m], sqs[:m]


@numba.njit(cache=True, nogil=True)
def _periodic_fires(last, t0, until, p_t, p_v):
    """Cycles in [t0, until) where a source with period register P fires: P(t) != 0 and
    t - last >= P(t). `last` is the previous fire (very negative: never). Returns fires, last."""
    k = _seg_at(p_t, t0, 0)
    if k + 1 >= p_t.size and p_v[k] != 0:
        # one period for the whole window (the common case): an arithmetic sequence
        p = p_v[k]
        first = last + p
        if first < t0:
            first = t0
        if first >= until:
            return np.empty(0, np.int64), last
        out = np.arange(first, until, p)
        return out, out[-1]
    out = np.empty(16, np.int64)
    m = 0
    t = t0
    while t < until:
        k = _seg_at(p_t, t, k)
        p = p_v[k]
        seg_end = p_t[k + 1] if k + 1 < p_t.size else until
        if seg_end > until:
            seg_end = until
        if p == 0:
            t = seg_end
            continue
        cand = last + p
        if cand < t:
            cand = t
        if cand < seg_end:
            if m >= out.size:
                o2 = np.empty(2 * out.size, np.int64)
                o2[:m] = out[:m]
                out = o2
            out[m] = cand
            m += 1
            last = cand
            t = cand + 1
        else:
            t = seg_end
    return out[:m], last


# arbiter state vector indices
_OCC, _HEAD, _DROPS, _FIRST, _NEED_HB, _TOTAL, _NPEND, _T, _PRELOAD, _LAST_DROP, _CREDIT = range(11)
_ST_SIZE = 11


@numba.njit(cache=True, nogil=True)
def _is_blocked(t, ba, bb, bi):
    while bi < ba.size and bb[bi] <= t:
        bi += 1
    return (bi < ba.size and ba[bi] <= t), bi


@numba.njit(cache=True, nogil=True)
def _ready_count(t, tn, ba, bb, bi):
    """Non-blocked cycles in [t, tn)."""
    n = tn - t
    k = bi
    while k < ba.size and ba[k] < tn:
        a = ba[k] if ba[k] > t else t
        b = bb[k] if bb[k] < tn else tn
        if b > a:
            n -= b - a
        k += 1
    return n


@numba.njit(cache=True, nogil=True)
def _edge_words(ch, lev, seq, ts):
    out = np.empty(ts.size, np.uint64)
    base = (np.uint64(2) << np.uint64(60)) | (np.uint64(ch) << np.uint64(56))
    for i in range(ts.size):
        out[i] = base | (np.uint64(lev[i]) << np.uint64(55)) | \
            (np.uint64(seq[i] & 0x7FFF) << np.uint64(40)) | np.uint64(ts[i] & 0xFFFFFFFFFF)
    return out


@numba.njit(cache=True, nogil=True)
def _analog_words(m, codes, ts):
    out = np.empty(ts.size, np.uint64)
    base = (np.uint64(3) << np.uint64(60)) | (np.uint64(m) << np.uint64(56))
    for i in range(ts.size):
        out[i] = base | (np.uint64(np.int64(codes[i]) & 0xFFFF) << np.uint64(40)) | \
            np.uint64(ts[i] & 0xFFFFFFFFFF)
    return out


@numba.njit(cache=True, nogil=True, inline="always")
def _pop(fifo, head, out, n_out, occ, credit):
    """Deliver the FIFO's head word; returns the updated (head, n_out, occ, credit)."""
    out[n_out] = fifo[head]
    head += 1
    if head == fifo.size:
        head = 0
    return head, n_out + 1, occ - 1, credit - 1 if credit > 0 else credit


@numba.njit(cache=True, nogil=True)
def _arbiter(until, src_off, ev_cycle, ev_word, ba, bb, st, fifo, pend_w, pend_v,
             out, hb_src, stop_when_empty):
    """Advance the arbiter, FIFO and output over cycles [st[_T], until).

    Events come as one sorted run per source: source s owns ev_*[src_off[s]:src_off[s+1]].
    Returns the number of words popped into `out` (the words the DMA accepted)."""
    D = fifo.size
    occ, head = st[_OCC], st[_HEAD]
    drops, first, need_hb = st[_DROPS], st[_FIRST], st[_NEED_HB]
    total, npend, t = st[_TOTAL], st[_NPEND], st[_T]
    preload, last_drop, credit = st[_PRELOAD], st[_LAST_DROP], st[_CREDIT]
    nsrc = pend_v.size
    big = np.int64(1) << 62
    heads = src_off[:-1].copy()
    ends = src_off[1:]
    hc = np.empty(nsrc, np.int64)   # cycle of each source's next event (big: none left)
    nxt = big                       # cycle of the next event of any source
    for s in range(nsrc):
        hc[s] = ev_cycle[heads[s]] if heads[s] < ends[s] else big
        if hc[s] < nxt:
            nxt = hc[s]
    n_out = 0
    bi = 0
    while t < until:
        idle = occ == 0 and npend == 0 and drops == 0 and need_hb == 0
        if idle:
            if stop_when_empty:
                break
            if nxt >= until:
                t = until
                break
            t = nxt
            # fast path: the events of cycle t pass one per cycle with nothing else happening:
            # pending at t, written at t+1..t+k, delivered at t+2..t+k+1, idle again at t+k+2
            k = 0
            nxt2 = big
            for s in range(nsrc):
                c = hc[s]
                if c == t:
                    k += 1
                    h = heads[s] + 1
                    if h < ends[s] and ev_cycle[h] < nxt2:
                        nxt2 = ev_cycle[h]
                elif c < nxt2:
                    nxt2 = c
            if nxt2 >= t + k + 2 and t + k + 2 <= until and (credit < 0 or credit >= k):
                # no blocked cycle in [t+2, t+k+2): the next blocked interval starts later
                while bi < ba.size and bb[bi] <= t + 2:
                    bi += 1
                if bi >= ba.size or ba[bi] >= t + k + 2:
                    for s in range(nsrc):
                        if hc[s] == t:
                            h = heads[s]
                            out[n_out] = ev_word[h]
                            n_out += 1
                            h += 1
                            heads[s] = h
                            hc[s] = ev_cycle[h] if h < ends[s] else big
                    if credit > 0:
                        credit -= k
                    nxt = nxt2
                    t = t + k + 2
                    continue
        has_ev = nxt == t
        can_write = need_hb != 0 or (drops > 0 and occ <= D - 2) or \
            (drops == 0 and npend > 0 and occ < D)
        if not has_ev and not can_write:
            tn = nxt if nxt < until else until
            if npend == 0 and drops == 0 and need_hb == 0:
                # nothing to write before tn: only pops happen
                if occ > 0:
                    k = _ready_count(t, tn, ba, bb, bi)
                    if credit >= 0 and k > credit:
                        k = credit
                    if k > occ:
                        k = occ
                    for _ in range(k):
                        head, n_out, occ, credit = _pop(fifo, head, out, n_out, occ, credit)
                t = tn
                continue
            # a write waits for room: jump to the next cycle that pops
            blk, bi = _is_blocked(t, ba, bb, bi)
            r = bb[bi] if blk else t
            if credit == 0:
                r = until
            if r >= tn:
                t = tn
                continue
            head, n_out, occ, credit = _pop(fifo, head, out, n_out, occ, credit)
            t = r + 1
            continue
        # a full cycle at t: pop, write, new events
        blk, bi = _is_blocked(t, ba, bb, bi)
        pop = occ > 0 and not blk and credit != 0
        occ_start = occ
        if pop:
            head, n_out, occ, credit = _pop(fifo, head, out, n_out, occ, credit)
        wrote = False
        w = np.uint64(0)
        if need_hb != 0:
            w = (np.uint64(5) << np.uint64(60)) | np.uint64((preload + t) & _T_MASK)
            need_hb = 0
            wrote = True
        elif drops > 0:
            if occ_start <= D - 2:
                cnt = drops if drops < 0xFFFFFF else 0xFFFFFF
                w = (np.uint64(4) << np.uint64(60)) | (np.uint64(cnt) << np.uint64(36)) | \
                    np.uint64(first & 0xFFFFFFFFF)
                drops = 0
                need_hb = 1
                wrote = True
        elif npend > 0 and occ_start < D:
            for s in range(nsrc):
                if pend_v[s]:
                    w = pend_w[s]
                    pend_v[s] = False
                    npend -= 1
                    wrote = True
                    break
        if wrote:
            tail = head + occ
            if tail >= D:
                tail -= D
            fifo[tail] = w
            occ += 1
        if has_ev:
            nxt = big
            for s in range(nsrc):
                if hc[s] == t:
                    h = heads[s]
                    if pend_v[s]:
                        if s != hb_src:
                            if drops == 0:
                                # the record keeps 36 bits of the event's timestamp, and every
                                # dropped word holds at least those in its low bits
                                first = np.int64(ev_word[h] & np.uint64(0xFFFFFFFFF))
                            drops += 1
                            if total < 0xFFFFFFFF:
                                total += 1
                            last_drop = t
                    else:
                        pend_w[s] = ev_word[h]
                        pend_v[s] = True
                        npend += 1
                    h += 1
                    heads[s] = h
                    hc[s] = ev_cycle[h] if h < ends[s] else big
                if hc[s] < nxt:
                    nxt = hc[s]
        t += 1
    st[_OCC], st[_HEAD], st[_DROPS], st[_FIRST], st[_NEED_HB] = occ, head, drops, first, need_hb
    st[_TOTAL], st[_NPEND], st[_T], st[_LAST_DROP], st[_CREDIT] = total, npend, t, last_drop, credit
    return n_out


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
    def _check_registers(self, values: dict) -> dict[str, int]:
        out = {n: r.reset for n, r in self._regs.items() if r.access != "R"}
        for name, v in values.items():
            if name not in self._regs or self._regs[name].access == "R":
                raise StimulusError(f"registers: '{name}' is not a writable register of the core")
            out[name] = self._regs[name].check(v)
        return out

    def arm(self, registers: dict | None = None, initial_levels: Sequence[int] = ()) -> None:
        """Arm the core: reset counters and FIFO, load the preload, queue header and heartbeat."""
        cfg = self.config
        vals = self._check_registers(registers or {})
        self.values = vals
        self.schedule = _Schedule(vals)
        lv = list(initial_levels) or [0] * cfg.n_digital
        if len(lv) != cfg.n_digital:
            raise StimulusError(f"initial_levels: {len(lv)} levels for {cfg.n_digital} channels")
        self.preload = vals["TimestampPreload"] & W.TIMESTAMP_MASK
        self.filt = [np.array([int(bool(v)), int(bool(v)), -1, 0, -1, 0], np.int64) for v in lv]
        self.hb_last = -(1 << 62)
        self.an_last = -(1 << 62)
        self.now = 0
        st = np.zeros(_ST_SIZE, np.int64)
        st[_PRELOAD] = self.preload
        st[_LAST_DROP] = -1
        st[_CREDIT] = -1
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
            return int(self.st[_TOTAL])
        if name == "OverflowSticky":
            return int(self.st[_LAST_DROP] >= 0 and self.st[_LAST_DROP] >= self.last_clear)
        if name == "FifoLevel":
            return int(self.st[_OCC])
        if name == "Timestamp":
            return (self.preload + self.now) & W.TIMESTAMP_MASK
        if name in LIVE_REGISTERS:
            return self.schedule.value_at(name, self.now)
        if name in self.values:
            return self.values[name]
        return self._regs[name].reset

    # -- event generation --------------------------------------------------------------------
    def fire_ticks(self, until: int) -> np.ndarray:
        """Cycles in [now, until) at which analog samples will be taken (no state change)."""
        f, _ = _periodic_fires(self.an_last, self.now, until, *self.schedule.arrays("AnalogPeriodTicks"))
        return f

    def _events(self, until: int, digital: Sequence[np.ndarray], analog: Sequence[AnalogSource]):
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
            f, self.hb_last = _periodic_fires(0, 1, until, *self.schedule.arrays("HeartbeatPeriodTicks"))
            hbt = np.concatenate((np.zeros(1, np.int64), f))
        else:
            hbt, self.hb_last = _periodic_fires(self.hb_last, t0, until,
                                                *self.schedule.arrays("HeartbeatPeriodTicks"))
        runs[1] = (hbt, W.encode_heartbeat((pre + hbt) & _T_MASK))
        g = self.schedule.arrays("GlitchFilterTicks")
        en = self.schedule.arrays("ChannelEnable")
        md = self.schedule.arrays("EdgeMode")
        for ch in range(cfg.n_digital):
            chg = np.asarray(digital[ch] if ch < len(digital) else e64, dtype=np.int64)
            if chg.size and (chg[0] < t0 or chg[-1] >= until or np.any(np.diff(chg) <= 0)):
                raise StimulusError(f"digital[{ch}]: change cycles must be strictly increasing "
                                    f"and within [{t0}, {until})")
            acc, lev, tsc, sq = _digital_events(chg, self.filt[ch], until, t0, ch, *g, *en, *md)
            runs[2 + ch] = (acc, _edge_words(ch, lev, sq, (pre + tsc) & _T_MASK))
        if cfg.n_analog:
            fires, self.an_last = _periodic_fires(self.an_last, t0, until,
                                                  *self.schedule.arrays("AnalogPeriodTicks"))
            full = (pre + fires) & _T_MASK
            ae_t, ae_v = self.schedule.arrays("AnalogEnable")
            one_mask = ae_t.size == 1
            ae = None if one_mask else ae_v[np.searchsorted(ae_t, fires, side="right") - 1]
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
                runs[2 + cfg.n_digital + m] = (fm, _analog_words(m, codes, tm))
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

    def _run_arbiter(self, until, ev, blocked, credit, stop_when_empty):
        b = blocked_intervals(blocked)
        self.st[_T] = self.now
        self.st[_CREDIT] = -1 if credit is None else max(int(credit), 0)
        # delivered <= FIFO content + pending + every event, plus one overflow record each
        cap = int(self.st[_OCC]) + self.config.n_sources + 3 * ev[1].size + 4
        out = np.empty(cap, np.uint64)
        n = _arbiter(until, ev[0], ev[1], ev[2], np.ascontiguousarray(b[:, 0]),
                     np.ascontiguousarray(b[:, 1]), self.st, self.fifo, self.pend_w, self.pend_v,
                     out, 1, stop_when_empty)
        self.now = int(self.st[_T]) if not stop_when_empty else self.now
        return out[:n]

    def drain(self, blocked: np.ndarray | None = None, max_cycles: int = 1 << 40) -> np.ndarray:
        """Disarm and let the output drain: pending events, any overflow record and the FIFO
        are delivered (no new events). Returns the delivered words."""
        e = np.empty(0, np.int64)
        self.st[_T] = self.now
        off = np.zeros(self.config.n_sources + 1, np.int64)
        out = self._run_arbiter(self.now + max_cycles, (off, e, np.empty(0, np.uint64)),
                                blocked, None, stop_when_empty=True)
        self.now = int(self.st[_T])
        self.armed = False
        return out

    @property
    def state_summary(self) -> dict:
        """Counters for status displays and tests."""
        return {"cycle": self.now, "fifo_level": int(self.st[_OCC]),
                "pending": int(self.st[_NPEND]), "dropped_total": int(self.st[_TOTAL]),
                "drops_unreported": int(self.st[_DROPS])}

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
            w = int(W.encode_heartbeat(T)); need_hb = False
        elif drops > 0:
            if occ <= D - 2:
                w = int(W.encode_overflow(drops, first)); drops = 0; need_hb = True
        elif occ < D:
            for s in range(cfg.n_sources):
                if pend[s] is not None:
                    w = pend[s]; pend[s] = None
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

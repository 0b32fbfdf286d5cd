"""Edge numbering: which edge of the ring each captured edge is, counting the missing ones.

Captured edges are numbered 0, 1, 2, … in time order, plus the edges that never arrived:
dropped in an overflow (the core reports the tick range), or lost otherwise. Three independent
clues give the number of missing edges before an edge:

* the 15-bit sequence number of each EDGE word (``fpga/SPEC.md`` §4.3: it counts every edge
  event, written or dropped), exact modulo 2¹⁵;
* the time since the previous edge, divided by the local edge period (speed from both sides of
  the gap), exact for short gaps;
* the level after each edge, which must alternate when both edges are captured (parity).

The count here is the best combination of these;
:func:`orbitrig.calibration.angle.resynchronise` then
fixes each contiguous run's position within the revolution on the signature pattern, so an
error here can never shift every later edge silently.
"""

from __future__ import annotations

import importlib
from bisect import bisect_left
from dataclasses import dataclass
from typing import Any

import numpy as np

from orbitrig.calibration.errors import EdgeDataError

SEQ_MOD = 1 << 15
#: an interval longer than this many local edge periods holds missing edges
JUMP_FACTOR = 1.8
#: an interval shorter than this share of the local edge period is a glitch pulse (the host's
#: live check, host/edge_checks.py, uses the same share)
GLITCH_FRACTION = 1 / 16
#: edges each side of a gap used to measure the edge rate there
RATE_EDGES = 256


@dataclass(frozen=True)
class EdgeCount:
    """Edge numbers of the captured edges and the contiguous runs between gaps.

    ``count[i]``: number of edge ``i`` (missing edges counted): the edge event number since arm
    when sequence numbers are given (the first captured edge is its seq number), else since the
    first captured edge.
    ``run_start``: index of the first edge of each contiguous run (the first is 0).
    ``missing``: edges missing before each run (0 for the first run).
    ``exact``: whether that number is certain (sequence numbers and timing agree)."""

    count: np.ndarray
    run_start: np.ndarray
    missing: np.ndarray
    exact: np.ndarray

    @property
    def n_missing(self) -> int:
        """Total missing edges."""
        return int(self.missing.sum())

    def runs(self) -> list[slice]:
        """The contiguous runs as slices of the edge arrays."""
        ends = np.append(self.run_start[1:], self.count.size)
        return [slice(int(a), int(b)) for a, b in zip(self.run_start, ends)]


def check_edges(tick: np.ndarray, level: np.ndarray | None = None, name: str = "edges") -> None:
    """Raise :class:`EdgeDataError` unless ``tick`` is a 1-D increasing integer array (and
    ``level``, when given, matches it)."""
    tick = np.asarray(tick)
    if tick.ndim != 1 or tick.dtype.kind not in "iu":
        raise EdgeDataError(f"{name}: tick must be a 1-D integer array, got {tick.dtype} "
                            f"with shape {tick.shape}")
    if level is not None and np.shape(level) != tick.shape:
        raise EdgeDataError(f"{name}: level has shape {np.shape(level)}, tick {tick.shape}")
    if tick.size > 1:
        bad = np.flatnonzero(np.diff(tick.astype(np.int64)) <= 0)
        if bad.size:
            raise EdgeDataError(f"{name}: ticks must increase; edge {bad[0] + 1} (tick "
                                f"{int(tick[bad[0] + 1])}) is not after the one before; "
                                "decode the recording again (orbitrig.fpga.words.decode) and drop "
                                "edges the decoder flagged as edge_backwards")


@dataclass(frozen=True)
class CleanEdges:
    """A channel's edges without the ones that cannot be ring edges: ``tick``, ``level``,
    ``seq`` (renumbered across the removed glitch edges), ``keep`` (mask over the input),
    ``glitch_pulses`` (pulses that passed the core's glitch filter, both edges removed),
    ``out_of_order`` (edges whose timestamp breaks the time order: damaged words) and
    ``repaired`` (isolated sequence numbers and levels that disagreed with both neighbours),
    ``after_dropout`` (the first edge after each gap the core never saw, removed) and
    ``period``: the local period of the kept edges' intervals (:class:`LocalPeriod`), or None
    when edges were removed after it was measured (:func:`count_edges` takes it instead of
    measuring it again)."""

    tick: np.ndarray
    level: np.ndarray | None
    seq: np.ndarray | None
    keep: np.ndarray
    glitch_pulses: int
    out_of_order: int
    repaired: int = 0
    after_dropout: int = 0
    period: LocalPeriod | None = None


def time_order(tick: np.ndarray) -> np.ndarray:
    """Mask of the timestamps that fit the time order (True: keep): the longest strictly
    increasing subsequence. What it drops are damaged words: a single timestamp out of order,
    or a block displaced by a damaged heartbeat (the decoder extends the timestamps after it
    by a multiple of 2^40 ticks until the next heartbeat), as long as the damage is shorter than
    the good stretches around it."""
    t = np.ascontiguousarray(tick, dtype=np.int64)
    keep = np.ones(t.size, dtype=bool)
    if t.size < 2 or bool(np.all(t[1:] > t[:-1])):
        return keep
    mask: np.ndarray = _longest_increasing(t)
    return mask


try:
    numba: Any = importlib.import_module("numba")
except ImportError:             # no numba here (e.g. the sbRIO): the search runs as Python
    numba = None


def _longest_increasing_py(t: np.ndarray) -> np.ndarray:
    """Mask of one longest strictly increasing subsequence of t (patience sorting, n log n)."""
    n = t.size
    tail_val = np.empty(n, np.int64)
    tail_idx = np.empty(n, np.int64)
    parent = np.full(n, -1, np.int64)
    length = 0
    for i in range(n):
        lo, hi = 0, length
        while lo < hi:
            mid = (lo + hi) >> 1
            if tail_val[mid] < t[i]:
                lo = mid + 1
            else:
                hi = mid
        if lo > 0:
            parent[i] = tail_idx[lo - 1]
        tail_val[lo] = t[i]
        tail_idx[lo] = i
        if lo == length:
            length += 1
    keep = np.zeros(n, np.bool_)
    k = tail_idx[length - 1]
    while k >= 0:
        keep[k] = True
        k = parent[k]
    return keep


def _longest_increasing_bisect(t: np.ndarray) -> np.ndarray:
    """:func:`_longest_increasing_py` over Python ints with :func:`bisect.bisect_left` (the
    same mask), where numba is missing; only out-of-order chunks (damaged words) need it."""
    vals = t.tolist()
    tail_val: list[int] = []
    tail_idx: list[int] = []
    parent = [-1] * len(vals)
    for i, v in enumerate(vals):
        lo = bisect_left(tail_val, v)
        if lo > 0:
            parent[i] = tail_idx[lo - 1]
        if lo == len(tail_val):
            tail_val.append(v)
            tail_idx.append(i)
        else:
            tail_val[lo] = v
            tail_idx[lo] = i
    keep = np.zeros(len(vals), np.bool_)
    k = tail_idx[-1] if tail_idx else -1
    while k >= 0:
        keep[k] = True
        k = parent[k]
    return keep


_longest_increasing = (numba.njit(cache=True, nogil=True)(_longest_increasing_py)
                       if numba is not None else _longest_increasing_bisect)


def clean_edges(tick: np.ndarray, level: np.ndarray | None = None,
                seq: np.ndarray | None = None) -> CleanEdges:
    """Drop what the ring cannot have made and repair single damaged fields.

    Removed: edges out of time order (:func:`time_order`), glitch pulses (runs of intervals
    shorter than ``GLITCH_FRACTION`` of the local period: a run of k short intervals joins
    k + 1 edges; all go when k + 1 is even, all but the first when it is odd, so the levels
    still alternate) and edges of another channel (a sequence number that fits neither
    neighbour while the neighbours are consecutive; counted with ``out_of_order``), and the
    first edge after a sensor dropout (a timing gap over consecutive sequence numbers: the
    line's return, not a ring edge). Repaired: a sequence number that jumps away and straight
    back (the step across it is 2), and a level that breaks the alternation on both sides.
    Sequence numbers after a removed glitch or dropout edge are lowered by the edges removed
    before them, so they count ring edges again."""
    t = np.asarray(tick, dtype=np.int64)
    keep = time_order(t)
    n_order = int(t.size - np.count_nonzero(keep))
    idx = np.flatnonzero(keep)
    tk = t[idx]
    glitch = np.zeros(t.size, dtype=bool)
    n_pulses = 0
    # the intervals of the edges idx and their local period, measured once: edges are only
    # ever removed after it, so a set of kept edges of the same size is the same edges
    dt0 = np.diff(tk)
    period = LocalPeriod(dt0) if tk.size > 2 else None

    def intervals(k: np.ndarray) -> tuple[np.ndarray, LocalPeriod | None]:
        """The intervals of edges t[k] and their local period when it is the one measured."""
        if k.size == idx.size:
            return dt0, period
        return np.diff(t[k]), None

    if period is not None:
        short = np.flatnonzero(period.below(dt0, GLITCH_FRACTION))
        if short.size:
            cut = np.flatnonzero(np.diff(short) != 1)
            first = short[np.concatenate(([0], cut + 1))]
            length = np.diff(np.concatenate(([0], cut + 1, [short.size])))
            # a lone short interval whose removal would leave more than one period between
            # its neighbours is a real edge with a damaged timestamp next to another real
            # edge, not a pulse: only the edge off the edge grid goes (as a damaged edge)
            j = first[length == 1]
            j = j[(j >= 1) & (j + 2 < tk.size)]
            span = (tk[np.minimum(j + 2, tk.size - 1)] - tk[np.maximum(j - 1, 0)]) / period.at(j)
            moved = j[span >= 1.5]
            if moved.size:
                p_moved = period.at(moved)

                def off_grid(e: np.ndarray) -> np.ndarray:
                    u = (tk[e] - tk[moved - 1]) / p_moved
                    off: np.ndarray = np.abs(u - np.round(u))
                    return off
                worse = np.where(off_grid(moved) >= off_grid(moved + 1), moved, moved + 1)
                keep[idx[worse]] = False
                n_order += int(worse.size)
                lone = np.isin(first, moved)
                first, length = first[~lone], length[~lone]
            n_pulses = int(np.sum((length + 1) // 2))
            # edges first .. first + length of each run; keep the first when their number is odd
            lo = first + (length + 1) % 2
            hi = first + length + 1
            marks = np.zeros(tk.size + 1, np.int64)
            np.add.at(marks, lo, 1)
            np.add.at(marks, hi, -1)
            glitch[idx[np.cumsum(marks[:-1]) > 0]] = True
    n_glitch = int(np.count_nonzero(glitch))
    if n_order == 0 and n_glitch == 0 and period is not None:
        whole = _undamaged(t, dt0, period, level, seq)
        if whole is not None:
            return whole
    if n_glitch:
        keep &= ~glitch
    repaired = 0
    renumbered = None
    if seq is not None:
        renumbered = np.asarray(seq, dtype=np.int64)
        if n_glitch:
            renumbered = renumbered - (np.cumsum(glitch) - glitch)
        renumbered = renumbered & (SEQ_MOD - 1)
    if renumbered is not None and np.count_nonzero(keep) >= 3:
        k = np.flatnonzero(keep)
        sq = renumbered[k]
        d, lp = intervals(k)
        step = _step(sq[:-1], sq[1:])               # from each kept edge to the next
        # a lone damaged sequence number: it jumps away and straight back (the step across
        # it is 2) between normal intervals
        one = _regular_intervals(d, lp)
        one[1:-1] &= (step[:-1] != 1) & (step[1:] != 1) & (((step[:-1] + step[1:])
                                                             & (SEQ_MOD - 1)) == 2)
        if one.any():
            renumbered[k[one]] = (sq[np.flatnonzero(one) - 1] + 1) & (SEQ_MOD - 1)
            repaired += int(np.count_nonzero(one))
            sq = renumbered[k]
            step = _step(sq[:-1], sq[1:])
        # an edge of another channel (a damaged channel field): its sequence number fits
        # neither neighbour while they are consecutive
        foreign = np.zeros(k.size, bool)
        foreign[1:-1] = (step[:-1] != 1) & (((step[:-1] + step[1:]) & (SEQ_MOD - 1)) == 1)
        if foreign.any():
            keep[k[foreign]] = False
            n_order += int(np.count_nonzero(foreign))
    n_after = 0
    if renumbered is not None and np.count_nonzero(keep) >= 3:
        # edges the core never saw (a sensor dropout: a timing gap with consecutive sequence
        # numbers): the first edge after it is where the line came back, not a ring edge
        k = np.flatnonzero(keep)
        d, lp = intervals(k)
        steps = _step(renumbered[k[:-1]], renumbered[k[1:]])
        long = lp.exceeds(d, JUMP_FACTOR) if lp is not None else d > JUMP_FACTOR * local_period(d)
        back = np.flatnonzero(long & (steps == 1)) + 1
        if back.size:
            keep[k[back]] = False
            n_after = int(back.size)
            # it took a sequence number of its own: the edges after it count one fewer
            gone = np.zeros(t.size, np.int64)
            gone[k[back]] = 1
            renumbered = (renumbered - (np.cumsum(gone) - gone)) & (SEQ_MOD - 1)
    kept = np.flatnonzero(keep)
    tk = t[kept]
    d_out, out_period = intervals(kept)
    out_seq = None if renumbered is None else renumbered[kept]
    out_level = None
    if level is not None:
        out_level = np.asarray(level)[kept]
        if out_level.size >= 3 and np.mean(out_level[1:] != out_level[:-1]) > 0.9:
            # a lone damaged level: it breaks the alternation on both sides
            lv = out_level.astype(np.int8)
            one = _regular_intervals(d_out, out_period)
            one[1:-1] &= (lv[1:-1] == lv[:-2]) & (lv[1:-1] == lv[2:])
            out_level[one] ^= 1
            repaired += int(np.count_nonzero(one))
    return CleanEdges(tk, out_level, out_seq, keep, n_pulses, n_order, repaired, n_after,
                      out_period)


def _undamaged(t: np.ndarray, dt: np.ndarray, period: LocalPeriod, level: np.ndarray | None,
               seq: np.ndarray | None) -> CleanEdges | None:
    """The cleaning of a channel in time order without glitch pulses when nothing else is to
    do either (the usual recording), else None: every sequence step is 1 (no lone damaged
    number, no foreign edge) with no interval long enough for a dropout, and the levels
    alternate throughout (no lone damaged level)."""
    out_seq = None
    if seq is not None:
        sq = np.asarray(seq, dtype=np.int64) & (SEQ_MOD - 1)
        if not bool(np.all(_step(sq[:-1], sq[1:]) == 1)) or \
                bool(np.any(period.exceeds(dt, JUMP_FACTOR))):
            return None
        out_seq = sq
    out_level = None
    if level is not None:
        out_level = np.array(level)
        if not bool(np.all(out_level[1:] != out_level[:-1])):
            return None
    return CleanEdges(t.copy(), out_level, out_seq, np.ones(t.size, bool), 0, 0, 0, 0, period)


def _regular_intervals(dt: np.ndarray, period: LocalPeriod | None) -> np.ndarray:
    """Edges (of the intervals ``dt``) whose intervals to both neighbours are normal (< 1.5
    local periods; ``period``: their local period when measured already)."""
    out = np.zeros(dt.size + 1, bool)
    if dt.size >= 2:
        ok = period.below(dt, 1.5) if period is not None else dt < 1.5 * local_period(dt)
        out[1:-1] = ok[:-1] & ok[1:]
    return out


def _step(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Sequence-number steps from a to b, modulo 2¹⁵ (a power of two: the low bits)."""
    step: np.ndarray = (b - a) & (SEQ_MOD - 1)
    return step


def local_period(dt: np.ndarray, window: int = 63) -> np.ndarray:
    """Typical edge interval around each interval (ticks): running median of the mean of two
    neighbouring intervals, so an unequal duty cycle of channel A does not bias it. Near the
    ends the window is mirrored into the channel (not padded with the end value: damaged
    intervals at the very end would otherwise fill the window and make the intervals before
    them look like glitches)."""
    if dt.size < 2:
        return dt.astype(np.float64)
    pair = 0.5 * (dt[1:] + dt[:-1]).astype(np.float64)
    pair = np.append(pair, pair[-1])
    from scipy.ndimage import median_filter   # here: the acquisition's edge checks need no scipy

    med: np.ndarray = median_filter(pair, size=min(window, pair.size), mode="mirror")
    return med


class LocalPeriod:
    """:func:`local_period` of a channel's intervals, measured where it is needed.

    A threshold test against it (``dt > 1.8 × period``) is decided exactly by the running
    minimum and maximum of the same window wherever the interval is clear of the threshold
    at both (every interval of a normal recording); the median itself, a running rank filter
    that cost as much as the rest of the edge numbering, is computed only for the intervals
    left (near a gap or a glitch) and where its value is asked for (:meth:`at`)."""

    #: a shorter channel (or an even window) gets its medians all at once (scipy's filter)
    FULL_BELOW = 512

    def __init__(self, dt: np.ndarray, window: int = 63) -> None:
        """``dt``: the intervals (ticks); ``window``: as :func:`local_period`."""
        dt = np.asarray(dt)
        self.size = dt.size
        self.window = window
        self.full: np.ndarray | None = None
        if dt.size < max(self.FULL_BELOW, 2 * window) or window % 2 == 0:
            self.full = local_period(dt, window)
            self.lo = self.hi = self.full
            return
        pair = 0.5 * (dt[1:] + dt[:-1]).astype(np.float64)
        self.pair = np.append(pair, pair[-1])
        self.lo, self.hi = _window_bounds(self.pair, window)

    def at(self, i: np.ndarray) -> np.ndarray:
        """The exact local period (ticks) at intervals ``i``: what :func:`local_period`
        gives there."""
        i = np.asarray(i, dtype=np.int64)
        if self.full is not None:
            exact: np.ndarray = self.full[i]
            return exact
        h = self.window // 2
        rows = _mirrored(i[:, None] + np.arange(-h, h + 1)[None, :], self.size)
        return np.partition(self.pair[rows], h, axis=1)[:, h] if i.size else np.zeros(0)

    def exceeds(self, x: np.ndarray, factor: float) -> np.ndarray:
        """x > factor × period, elementwise over all intervals (x of their length)."""
        out: np.ndarray = x > factor * self.hi      # above the largest value: above the median
        unsure = np.flatnonzero(~out & (x > factor * self.lo))
        if unsure.size:
            out[unsure] = x[unsure] > factor * self.at(unsure)
        return out

    def below(self, x: np.ndarray, factor: float) -> np.ndarray:
        """x < factor × period, elementwise over all intervals (x of their length)."""
        out: np.ndarray = x < factor * self.lo
        unsure = np.flatnonzero(~out & (x < factor * self.hi))
        if unsure.size:
            out[unsure] = x[unsure] < factor * self.at(unsure)
        return out


def _mirrored(j: np.ndarray, n: int) -> np.ndarray:
    """Indices j of a sequence of n (≥ 2) mirrored into 0 … n−1 as scipy's "mirror" mode
    does (d c b | a b c d | c b a), for |overshoot| < n."""
    j = np.abs(j)
    mirrored: np.ndarray = np.where(j > n - 1, 2 * (n - 1) - j, j)
    return mirrored


def _window_bounds(x: np.ndarray, window: int) -> tuple[np.ndarray, np.ndarray]:
    """Lower and upper bounds of x over a window centred on each sample (mirrored beyond the
    ends, as :func:`local_period`): the extremes of the blocks of ``window // 2 + 1`` samples
    that cover it (the window's own extremes or wider ones)."""
    h = window // 2
    b = h + 1
    n = x.size
    # padded like the median filter's "mirror" mode, then cut in blocks of b samples
    tail = h + (-(n + 2 * h)) % b
    padded = x[_mirrored(np.arange(-h, n + tail), n)]
    blocks = padded.reshape(-1, b)
    bmin = np.append(blocks.min(axis=1), [np.inf, np.inf])
    bmax = np.append(blocks.max(axis=1), [-np.inf, -np.inf])
    # sample i's window is padded[i : i + 2h + 1]: blocks i // b to (i + 2h) // b, at most 3
    lo3 = np.minimum(np.minimum(bmin[:-2], bmin[1:-1]), bmin[2:])
    hi3 = np.maximum(np.maximum(bmax[:-2], bmax[1:-1]), bmax[2:])
    return np.repeat(lo3, b)[:n], np.repeat(hi3, b)[:n]


def _rate(tick: np.ndarray, lo: int, hi: int) -> float:
    """Edges per tick from the edges tick[lo:hi] (a contiguous run), by a linear fit."""
    seg = tick[lo:hi].astype(np.float64)
    if seg.size < 2:
        return np.nan
    n = np.arange(seg.size, dtype=np.float64)
    x = seg - seg.mean()
    return float(np.dot(x, n - n.mean()) / np.dot(x, x))


def count_edges(tick: np.ndarray, level: np.ndarray | None = None,
                seq: np.ndarray | None = None, gaps: np.ndarray | None = None,
                name: str = "edges", *, period: LocalPeriod | None = None) -> EdgeCount:
    """Number the captured edges of one channel, counting missing ones (see module docstring).

    ``tick``: int64 capture ticks, increasing; ``level``: level after each edge (uint8) or
    None; ``seq``: 15-bit sequence numbers or None; ``gaps``: (n, 2) tick ranges where the
    recording reports missing data (overflow records, sequence jumps) or None; ``period``:
    the local period of ``np.diff(tick)`` when the caller has it (:attr:`CleanEdges.period`),
    else measured here."""
    check_edges(tick, level, name)
    tick = np.asarray(tick, dtype=np.int64)
    n = tick.size
    if n < 2:
        raise EdgeDataError(f"{name}: {n} edges; a calibration needs a recording with edges")
    dt = np.diff(tick)
    if period is None or period.size != dt.size:
        period = LocalPeriod(dt)
    suspect = period.exceeds(dt, JUMP_FACTOR)
    seq_step = None
    if seq is not None:
        seq = np.asarray(seq, dtype=np.int64)
        if seq.shape != tick.shape:
            raise EdgeDataError(f"{name}: seq has shape {seq.shape}, tick {tick.shape}")
        seq_step = np.diff(seq) & (SEQ_MOD - 1)
        suspect |= seq_step != 1
    alternating = False
    if level is not None:
        lv = np.asarray(level).astype(np.int8)
        # both edges captured: levels alternate (a few breaks are lost edges)
        flips = lv[1:] != lv[:-1]
        alternating = flips.mean() > 0.9
        if alternating:
            suspect |= ~flips
    if gaps is not None and np.size(gaps):
        g = np.asarray(gaps, dtype=np.int64).reshape(-1, 2)
        # an interval (tick[i], tick[i+1]) that overlaps a reported gap
        for a, b in g:
            lo = np.searchsorted(tick, a, side="right") - 1
            hi = np.searchsorted(tick, b, side="left")
            suspect[max(lo, 0):max(min(hi, n - 1), 0)] = True
    jumps = np.flatnonzero(suspect)
    missing = np.zeros(n - 1, dtype=np.int64)
    exact = np.ones(n - 1, dtype=bool)
    bounds = np.concatenate(([0], jumps + 1, [n]))
    for j_pos, j in enumerate(jumps):
        before_lo = max(int(bounds[j_pos]), int(j) + 1 - RATE_EDGES)
        after_hi = min(int(bounds[j_pos + 2]), int(j) + 1 + RATE_EDGES)
        r1 = _rate(tick, before_lo, int(j) + 1)
        r2 = _rate(tick, int(j) + 1, after_hi)
        rates = [r for r in (r1, r2) if np.isfinite(r) and r > 0]
        rate = float(np.mean(rates)) if rates else 1.0 / float(period.at(np.array([j]))[0])
        expected = dt[j] * rate - 1.0            # missing edges the timing suggests
        m = int(round(expected))
        if alternating:
            # the level after edge j+1 tells the parity of the number of missing edges
            odd = int(lv[j + 1] == lv[j])
            if (m & 1) != odd:
                m += 1 if expected >= m else -1
        if seq_step is not None:
            m_seq = int(seq_step[j]) - 1
            if m_seq < 0:
                m_seq += SEQ_MOD
            m_fit = m_seq + SEQ_MOD * int(round((expected - m_seq) / SEQ_MOD))
            # the sequence number is exact; the timing only picks the wrap count
            exact[j] = abs(m_fit - expected) <= max(2.0, 0.02 * expected)
            if exact[j] or m_seq > 0:
                m = m_fit
            # else the core numbered these edges consecutively although time says edges are
            # missing: they never reached it (a sensor dropout): the timing decides, and the
            # run after it is re-synchronised on the pattern
        else:
            exact[j] = abs(expected - round(expected)) < 0.25 and expected < 50
        missing[j] = max(m, 0)
    first = int(seq[0]) if seq is not None else 0   # edges lost before the first one received
    count = np.concatenate(([first], first + np.cumsum(1 + missing)))
    cut = np.flatnonzero(missing > 0)
    run_start = np.concatenate(([0], cut + 1)).astype(np.int64)
    return EdgeCount(count=count.astype(np.int64), run_start=run_start,
                     missing=np.concatenate(([0], missing[cut])).astype(np.int64),
                     exact=np.concatenate(([True], exact[cut])))

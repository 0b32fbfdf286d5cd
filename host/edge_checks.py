"""Live checks of each sensor's edge timing that the capture words alone cannot make.

The decoder sees every hole the core knows about (overflow records, sequence-number jumps). Two
faults leave no trace in the sequence numbers because the core never saw anything wrong:

* a **sensor dropout** — the sensor's line stops changing (lost supply, loose connector) while
  the shaft turns on: the core sees no edges, so none is numbered. Seen here as an interval on
  one channel longer than ``gap_factor`` typical intervals while the other sensors kept
  producing edges; the number of edges that channel missed is estimated from the edges the
  others saw meanwhile (exact for the overflow's count, an estimate here: ±1 or 2).
* **glitches that pass the filter** — pulses on the line at least ``GlitchFilterTicks`` long
  (interference) are accepted as pairs of edges and numbered like real ones. Seen here as
  intervals shorter than ``glitch_fraction`` of the typical interval (and than ``glitch_max_s``:
  a turning shaft cannot make its sensor's line toggle faster than that).

Both are reported as events (``edge_gap``, ``glitch``) with their tick ranges; calibration and
analysis then skip the gaps and drop the glitch pairs (docs/how-to/recover-from-faults.md).
Everything here is vectorised per chunk and channel; the state carried between chunks is one tick,
one typical interval and a short history of edge counts per channel.
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass
from typing import Any

import numpy as np

from orbitrig.calibration.sequence import GLITCH_FRACTION, time_order
from orbitrig.common import ticks_to_seconds
from orbitrig.fpga import words as W
from orbitrig.fpga.rig import Rig

#: points (tick, edges so far) kept per channel for counting the others' edges: one every
#: _STRIDE edges, so the history covers 2^22 edges (11 min of the paper's bench)
_HISTORY = 1 << 16
_STRIDE = 64
#: an edge this far from the heartbeats' time was displaced by a damaged heartbeat
_DISPLACED = 1 << 38
#: intervals needed in a chunk to update a channel's typical interval
_MIN_INTERVALS = 16


try:
    numba: Any = importlib.import_module("numba")
except ImportError:             # no numba here (e.g. the sbRIO): _scan is the numpy pass
    numba = None


def _scan_numpy(ticks: np.ndarray, seq: np.ndarray, short_below: float, long_above: float,
                min_normal: int) -> tuple[np.ndarray, np.ndarray, float]:
    """:func:`_scan` with array operations (the same results), where numba is missing."""
    d = np.diff(ticks)
    is_short = d < short_below
    is_long = ~is_short & (d > long_above)
    consecutive = ((seq[1:] - seq[:-1]) & 0x7FFF) == 1
    normal = d[~is_short & ~is_long].astype(np.float64)
    med = float(np.median(normal)) if normal.size >= min_normal else 0.0
    return np.flatnonzero(is_short), np.flatnonzero(is_long & consecutive), med


def _scan_loop(ticks, seq, short_below, long_above, min_normal):
    """One pass over a channel's intervals: indices of the short ones (< ``short_below``
    ticks), of the long ones (> ``long_above`` with consecutive sequence numbers: edges the
    core never saw) and the median of the others (0 when fewer than ``min_normal``)."""
    n = ticks.size - 1
    short = np.empty(n, np.int64)
    long_ = np.empty(n, np.int64)
    normal = np.empty(n, np.float64)
    ns = nl = nn = 0
    for i in range(n):
        d = ticks[i + 1] - ticks[i]
        if d < short_below:
            short[ns] = i
            ns += 1
        elif d > long_above:
            if (seq[i + 1] - seq[i]) & 0x7FFF == 1:
                long_[nl] = i
                nl += 1
        else:
            normal[nn] = d
            nn += 1
    med = np.median(normal[:nn]) if nn >= min_normal else 0.0
    return short[:ns], long_[:nl], med


_scan = numba.njit(cache=True, nogil=True)(_scan_loop) if numba is not None else _scan_numpy


def glitch_pulses(short: np.ndarray) -> int:
    """Pulses in the runs of consecutive short intervals (indices ``short``, increasing): a run
    of k short intervals joins k + 1 edges, i.e. (k + 1) // 2 pulses (two pulses close together
    make three short intervals; a pulse next to a real edge makes two)."""
    if short.size == 0:
        return 0
    cut = np.flatnonzero(np.diff(short) != 1)
    lengths = np.diff(np.concatenate(([0], cut + 1, [short.size])))
    return int(np.sum((lengths + 1) // 2))


class _History:
    """A ring buffer of (tick, edges so far) points of one channel, oldest first."""

    def __init__(self, size: int) -> None:
        self.tick = np.zeros(size, np.int64)
        self.count = np.zeros(size, np.int64)
        self.n = 0          # points held
        self.head = 0       # next slot

    def add(self, tick: np.ndarray, count: np.ndarray) -> None:
        size = self.tick.size
        tick, count = tick[-size:], count[-size:]
        idx = (self.head + np.arange(tick.size)) % size
        self.tick[idx], self.count[idx] = tick, count
        self.head = int((self.head + tick.size) % size)
        self.n = min(self.n + tick.size, size)

    def points(self) -> tuple[np.ndarray, np.ndarray]:
        order = (self.head - self.n + np.arange(self.n)) % self.tick.size
        return self.tick[order], self.count[order]


@dataclass(frozen=True)
class Finding:
    """One event to record: ``kind`` ("edge_gap" or "glitch"), the sensor's channel and name,
    the tick range, a count (missing edges, or glitch pulses) and a one-line message."""

    kind: str
    channel: int
    sensor: str
    tick_start: int
    tick_end: int
    count: int
    message: str


class EdgeTiming:
    """Dropout and glitch detection over successive decoded chunks (see the module docstring).

    ``gap_factor``: an interval longer than this many typical intervals is a gap;
    ``glitch_fraction``, ``glitch_max_s``: an interval shorter than both is a glitch pulse;
    ``min_turning_edges``: the other sensors must have seen at least this many edges during a
    gap for it to be a dropout (else the shaft itself stopped)."""

    def __init__(self, rig: Rig, clock_hz: float, start_tick: int, *, gap_factor: float = 8.0,
                 glitch_fraction: float = GLITCH_FRACTION, glitch_max_s: float = 2e-6,
                 min_turning_edges: int = 4) -> None:
        self.clock = float(clock_hz)
        self.start_tick = int(start_tick)
        self.sensor_of = {s.channel: s.name for s in rig.sensors}
        self.epr = {s.name: rig.edges_per_rev(s) for s in rig.sensors}
        self.gap_factor = float(gap_factor)
        self.glitch_fraction = float(glitch_fraction)
        self.glitch_max = glitch_max_s * self.clock
        self.glitch_filter = int(rig.capture.glitch_filter_ticks)
        self.min_turning = int(min_turning_edges)
        self.last: dict[str, int | None] = {n: None for n in self.sensor_of.values()}
        self.last_seq: dict[str, int] = {n: -1 for n in self.sensor_of.values()}
        self.typ: dict[str, float] = {}
        self.total = {n: 0 for n in self.sensor_of.values()}
        self.hist = {n: _History(_HISTORY) for n in self.sensor_of.values()}
        self.kept: dict[int, np.ndarray] = {}

    def secs(self, tick: int) -> float:
        """Seconds since arm."""
        return float(ticks_to_seconds(int(tick), self.start_tick, self.clock))

    def feed(self, edges: dict[int, W.Edges], now_tick: int | None = None) -> list[Finding]:
        """Check one decoded chunk's edges (channel → Edges); returns what was found.
        ``now_tick``: the capture time from the heartbeats; edges more than 2^38 ticks (57 min)
        from it were displaced by a damaged heartbeat and are left out. ``kept[channel]`` then
        holds the chunk's edge ticks that fit the time order (damaged words left out), for the
        other live checks."""
        chunk = {}
        self.kept = {}
        for ch, name in self.sensor_of.items():
            e = edges.get(ch)
            if e is None or not len(e):
                continue
            prev = self.last[name]
            assert e.seq is not None      # decoded edges carry their sequence numbers
            tick, seq = e.tick, e.seq.astype(np.int64)
            if now_tick is not None:
                near = np.abs(tick - now_tick) < _DISPLACED
                if not near.all():
                    tick, seq = tick[near], seq[near]
            ticks = tick if prev is None else np.concatenate(([prev], tick))
            if prev is not None:
                seq = np.concatenate(([self.last_seq[name]], seq))
            if ticks.size == 0:
                continue
            ok = time_order(ticks)
            ticks, seq = ticks[ok], seq[ok]
            new = ticks[1:] if prev is not None and ok[0] else ticks
            self.kept[ch] = new
            if not new.size:
                continue
            chunk[name] = (ticks, seq)
            self.last[name], self.last_seq[name] = int(ticks[-1]), int(seq[-1])
            # every _STRIDE-th edge (and the last) with its running count: the edges of
            # this channel in any tick range, interpolated over at most _STRIDE edges
            k = np.arange(0, new.size + _STRIDE - 1, _STRIDE)
            k[-1] = new.size - 1
            self.hist[name].add(new[k], self.total[name] + 1 + k)
            self.total[name] += new.size
        out: list[Finding] = []
        for name, (ticks, seq) in chunk.items():
            out.extend(self._channel(name, ticks, seq))
        return out

    def _channel(self, name: str, ticks: np.ndarray, seq: np.ndarray) -> list[Finding]:
        ch = next(c for c, n in self.sensor_of.items() if n == name)
        if ticks.size < 2:
            return []
        typ = self.typ.get(name)
        if typ is None:
            if ticks.size <= _MIN_INTERVALS:
                return []
            typ = float(np.median(np.diff(ticks)))
        glitch_thr = min(self.glitch_fraction * typ, self.glitch_max)
        short, long_, new_typ = _scan(ticks, seq, glitch_thr, self.gap_factor * typ,
                                      _MIN_INTERVALS)
        self.typ[name] = new_typ if new_typ > 0 else typ
        out = []
        if short.size:
            k = short
            a, b = int(ticks[k[0]]), int(ticks[k[-1] + 1])
            n = glitch_pulses(k)
            out.append(Finding(
                "glitch", ch, name, a, b, n,
                f"{name}: {n} pulse{'s' if n > 1 else ''} < "
                f"{glitch_thr / self.clock * 1e6:.2f} us passed the glitch filter "
                f"({self.glitch_filter} ticks), t = {self.secs(a):.6f}..{self.secs(b):.6f} s: "
                "interference on the line (calibration and analysis drop them)"))
        for i in long_[:16]:
            a, b = int(ticks[i]), int(ticks[i + 1])
            missing = self._missing(name, a, b, typ)
            if missing is None:
                continue
            out.append(Finding(
                "edge_gap", ch, name, a, b, missing,
                f"{name}: no edges for {ticks_to_seconds(b, a, self.clock) * 1e3:.1f} ms from "
                f"t = {self.secs(a):.6f} s while the others turned (~{missing} edges "
                "missing): sensor dropout? check its supply and connector"))
        return out

    def _missing(self, name: str, a: int, b: int, typ: float) -> int | None:
        """Edges ``name`` missed in (a, b): what the other sensors saw meanwhile (scaled to
        this sensor's edges per revolution), or the timing alone on a one-sensor rig. None
        when the others saw (almost) nothing either: the shaft stopped, not the sensor."""
        counts = []
        others = 0
        for other, h in self.hist.items():
            if other == name or h.n < 2:
                continue
            others += 1
            tick, count = h.points()
            if tick[0] > a:
                continue      # the gap began before the history: use the timing below
            c = np.interp([a, b], tick.astype(np.float64), count.astype(np.float64))
            counts.append((c[1] - c[0]) * self.epr[name] / self.epr[other])
        if not counts:
            if others and any((t := self.last[o]) is not None and t <= a
                              for o in self.hist if o != name):
                return None   # the others have had nothing since: the shaft stopped
            return max(int(round((b - a) / typ)) - 1, 1)
        n = float(np.mean(counts))
        return int(round(n)) if n >= self.min_turning else None

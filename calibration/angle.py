"""Edges → angle samples: time (s) and angle (rad, unwrapped) at each edge of a sensor.

Two mappings of edge number n (missing edges counted, :mod:`orbitrig.calibration.sequence`):

* **nominal**: angle = d · 2π n / N (d = ±1 the direction of rotation, N edges per revolution,
  n = 0 the first captured edge);
* **calibrated**: with a table (:mod:`orbitrig.calibration.table`), the edge is table edge
  j = d·(n − o) mod N and its angle is 2π k/N + c[j] with k = d·(n − o) the signed edge
  number from the table's origin o; the angle is then referred to the ring's revolution origin.

The origin o and the direction d are found on the data, by matching the recording's own
periodic pattern (its residual against a smooth angle–time fit, averaged per edge of the
revolution) with the table, forwards and backwards. The match also tells whether the table
belongs to this encoder at all: the pole-pitch errors are a fingerprint of the ring, so a table
of another ring (or another sensor) correlates poorly and is refused (:class:`TableMismatchError`).
After a gap, each contiguous run of edges is matched again ("re-synchronised"), so a miscounted
gap cannot shift every later edge.

Time: seconds since arm = (tick − start_tick) / clock_hz (docs/explanation/architecture.md "Time").
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from orbitrig.calibration.defaults import KNOTS_PER_REV
from orbitrig.calibration.errors import EdgeDataError, EstimationError, TableMismatchError
from orbitrig.calibration.sensor_track import nominal_fit
from orbitrig.calibration.sequence import EdgeCount, LocalPeriod, count_edges
from orbitrig.calibration.spectral import pole_orders, remove_low_orders
from orbitrig.common import ticks_to_seconds

TWO_PI = 2.0 * math.pi
#: least normalised correlation of the ring fingerprint for a table to be accepted
MIN_MATCH = 0.5
#: a run shorter than this many edges per revolution is not re-synchronised on its own
MIN_RUN_FRACTION = 0.5


def edge_times(tick: np.ndarray, start_tick: int, clock_hz: float) -> NDArray[np.float64]:
    """Seconds since arm of capture ticks (:func:`orbitrig.common.ticks_to_seconds`); a clock
    that is not > 0 Hz is bad edge data (:class:`EdgeDataError`), as every other input fault
    of the calibration."""
    if not clock_hz > 0:
        raise EdgeDataError(f"clock_hz must be > 0, got {clock_hz}")
    return ticks_to_seconds(tick, start_tick, clock_hz)


def nominal_angles(count: np.ndarray, edges_per_rev: int, direction: int = 1) -> np.ndarray:
    """Nominal angle of each edge (rad): direction · 2π · count / edges_per_rev."""
    return direction * TWO_PI * np.asarray(count, dtype=np.float64) / int(edges_per_rev)


def residual_pattern(t: np.ndarray, count: np.ndarray, edges_per_rev: int,
                     knots_per_rev: float = KNOTS_PER_REV) -> np.ndarray:
    """Per-edge residual of the nominal angle (count increasing) against a smooth fit in time
    with its once-per-revolution term: the periodic pattern of the sensor plus noise (rad;
    :func:`orbitrig.calibration.sensor_track.nominal_fit`)."""
    return nominal_fit(t, count, edges_per_rev, knots_per_rev).resid


def binned_pattern(resid: np.ndarray, count: np.ndarray, N: int) -> np.ndarray:
    """Mean residual per edge of the revolution (count mod N; 0 where no edge), without its
    mean and order 1: the pattern that :func:`align_to_table` matches."""
    pos = np.mod(count, N)
    s = np.bincount(pos, resid, minlength=N)
    m = np.bincount(pos, minlength=N)
    q = np.where(m > 0, s / np.maximum(m, 1), 0.0)
    return remove_low_orders(q)


@dataclass(frozen=True)
class Alignment:
    """Where a recording's edges fall in a table: count n is table edge d·(n − origin) mod N.

    ``score``: normalised correlation of the best match (1 = identical pattern);
    ``fingerprint``: the same on the ring's orders only (pole-pair multiples left out), or None
    when the table has no usable ring content; ``margin``: best over second-best score."""

    origin: int
    direction: int
    score: float
    fingerprint: float | None
    margin: float


def _band(x: np.ndarray, pole_pairs: int, ring_only: bool) -> np.ndarray:
    f = np.fft.rfft(x)
    f[:2] = 0.0
    if ring_only:
        f[pole_orders(f.size, pole_pairs)] = 0.0
    return f


def _scores(q: np.ndarray, c: np.ndarray, direction: int, pole_pairs: int,
            ring_only: bool) -> np.ndarray:
    """Normalised correlation of pattern q (count order) with table c, for every origin o:
    score[o] = Σ_i q[i]·d·c[d·(i − o) mod N] / (|q| |c|)."""
    N = c.size
    Q = _band(q, pole_pairs, ring_only)
    Cf = _band(c, pole_pairs, ring_only)
    norm = math.sqrt(float(np.sum(np.abs(Q[1:]) ** 2)) * float(np.sum(np.abs(Cf[1:]) ** 2)))
    if norm == 0:
        return np.zeros(N)
    if direction > 0:
        # Σ_i q[i] c[i − o]  (cross-correlation)
        xc = np.fft.irfft(Q * np.conj(Cf), N)
    else:
        # Σ_i q[i] (−c[o − i])  (convolution)
        xc = -np.fft.irfft(Q * Cf, N)
    # Parseval for the one-sided spectrum: the sum over orders 1..N/2 counts twice
    return xc * N / (2.0 * norm)


def align_to_table(pattern: np.ndarray, corrections: np.ndarray, pole_pairs: int,
                   direction: int | None = None, level: int | None = None,
                   level0: int | None = None) -> Alignment:
    """Origin and direction of a recording's per-edge pattern against a table.

    ``pattern``: mean residual per count residue (count mod N, from :func:`residual_pattern`);
    ``corrections``: the table (rad, table order); ``direction``: force +1/−1 (None: try both);
    ``level``: level after the recording's count-0 edge and ``level0`` the table's level after
    its edge 0 in forward rotation: when both are given, origins of the wrong parity are out."""
    c = np.asarray(corrections, dtype=np.float64)
    N = c.size
    if pattern.size != N:
        raise TableMismatchError(f"pattern has {pattern.size} edges per revolution, the table "
                                 f"{N}")
    cands: list[tuple[float, int, int, float]] = []   # (score, origin, direction, runner-up)
    for d in ((1, -1) if direction is None else (direction,)):
        sc = _scores(pattern, c, d, pole_pairs, ring_only=False)
        if level is not None and level0 is not None and N % 2 == 0:
            o = np.arange(N)
            # count 0 is table edge j = d·(0 − o); forward level after j: level0 ^ (j & 1);
            # crossing it backwards gives the other level
            j = np.mod(-d * o, N)
            expect = (level0 ^ (j & 1)) ^ (1 if d < 0 else 0)
            sc = np.where(expect == level, sc, -np.inf)
        o_best = int(np.argmax(sc))
        near = np.abs(((np.arange(N) - o_best + N // 2) % N) - N // 2) <= 2
        runner = float(np.max(np.where(near, -np.inf, sc)))
        cands.append((float(sc[o_best]), o_best, d, runner))
    cands.sort(reverse=True)
    score, origin, d, runner = cands[0]
    second = max([runner] + [x[0] for x in cands[1:]])
    ring = _scores(pattern, c, d, pole_pairs, ring_only=True)
    cf = _band(c, pole_pairs, ring_only=True)
    has_ring = float(np.sum(np.abs(cf[1:]) ** 2)) > 1e-3 * float(
        np.sum(np.abs(_band(c, pole_pairs, False)[1:]) ** 2))
    fp = float(ring[origin]) if has_ring else None
    margin = score / second if second > 0 else math.inf
    return Alignment(origin=origin, direction=d, score=score, fingerprint=fp, margin=margin)


def calibrated_angles(count: np.ndarray, corrections: np.ndarray,
                      alignment: Alignment) -> np.ndarray:
    """Angle (rad, unwrapped) of each edge with a table: 2π k/N + c[k mod N], k = d·(n − o)."""
    c = np.asarray(corrections, dtype=np.float64)
    N = c.size
    k = alignment.direction * (np.asarray(count, dtype=np.int64) - alignment.origin)
    return TWO_PI * k / N + c[np.mod(k, N)]


def resynchronise(t: np.ndarray, edge_count: EdgeCount, edges_per_rev: int,
                  reference: np.ndarray, pole_pairs: int, skip: int | None = None,
                  knots_per_rev: float = KNOTS_PER_REV) -> tuple[np.ndarray, list[int]]:
    """Edge numbers with every run of edges re-aligned on the signature pattern.

    ``reference``: the expected pattern per count residue (count mod N), from a run already
    aligned or from a table; run number ``skip`` (the one that defined it) is left alone.
    Each other run long enough (half a revolution) is matched on its own; when the match is
    decisive its counts move to where the pattern puts them, else the count from the sequence
    numbers and timing stays. Returns the counts and the correction (edges) of each run."""
    N = int(edges_per_rev)
    count = edge_count.count.copy()
    shifts = []
    for i, r in enumerate(edge_count.runs()):
        n = r.stop - r.start
        if i == skip:
            shifts.append(0)
            continue
        if n < max(MIN_RUN_FRACTION * N, 16):
            shifts.append(0)
            continue
        q = binned_pattern(residual_pattern(t[r], count[r], N, knots_per_rev), count[r], N)
        a = align_to_table(q, reference, pole_pairs, direction=1)
        # reference is in count order (table edge j = count j): origin 0 means no correction
        s = int(a.origin)
        if s > N // 2:
            s -= N
        if a.margin < 1.05 or a.score < MIN_MATCH:
            s = 0                      # not decisive: keep the sequence-number count
        count[r] -= s
        shifts.append(-s)
    return count, shifts


@dataclass
class SensorAngles:
    """One sensor's angle samples: at each captured edge, time (s) and angle (rad)."""

    name: str
    t: np.ndarray
    angle: np.ndarray
    count: np.ndarray
    direction: int
    calibrated: bool
    alignment: Alignment | None = None
    n_missing: int = 0
    run_shifts: list[int] = field(default_factory=list)
    glitch_pulses: int = 0      # glitch pulses removed before numbering (both edges each)
    out_of_order: int = 0       # damaged edges removed (timestamps out of time order)


def sensor_angles(name: str, tick: np.ndarray, level: np.ndarray | None, start_tick: int,
                  clock_hz: float, edges_per_rev: int, *, seq: np.ndarray | None = None,
                  gaps: np.ndarray | None = None, corrections: np.ndarray | None = None,
                  level0: int | None = None, pole_pairs: int = 1,
                  direction: int | None = None, allow_mismatch: bool = False,
                  knots_per_rev: float = KNOTS_PER_REV,
                  period: LocalPeriod | None = None) -> SensorAngles:
    """Angle samples of one sensor (arrays in, arrays out).

    ``tick``/``level``/``seq``: the decoded edges of the sensor's channel; ``gaps``: (n, 2)
    tick ranges with missing data; ``start_tick``/``clock_hz``: the recording's time base;
    ``edges_per_rev``: N from the rig (:meth:`orbitrig.fpga.rig.Rig.edges_per_rev`). Without
    ``corrections`` the angle is nominal (direction +1 unless given). With a table
    (``corrections`` in table order, ``level0`` its level after edge 0, ``pole_pairs`` of the
    ring) the origin and direction are found on the data, every run after a gap is
    re-synchronised, and a table whose ring fingerprint does not match is refused unless
    ``allow_mismatch``. ``period``: the local edge period of the edges' intervals when known
    (:attr:`orbitrig.calibration.sequence.CleanEdges.period`), else measured."""
    N = int(edges_per_rev)
    t = edge_times(tick, start_tick, clock_hz)
    ec = count_edges(tick, level, seq, gaps, name=name, period=period)
    if corrections is None:
        d = 1 if direction is None else int(direction)
        return SensorAngles(name, t, nominal_angles(ec.count, N, d), ec.count, d, False,
                            n_missing=ec.n_missing, run_shifts=[0] * len(ec.run_start))
    c = np.asarray(corrections, dtype=np.float64)
    if c.size != N:
        raise TableMismatchError(f"sensor '{name}': the table has {c.size} edges per revolution, "
                                 f"the rig {N}; recalibrate for this rig")
    runs = ec.runs()
    first = max(runs, key=lambda r: r.stop - r.start)
    if first.stop - first.start < N:
        raise EstimationError(f"sensor '{name}': no run of one revolution without a gap; the "
                              "table cannot be aligned on this recording")
    q = binned_pattern(residual_pattern(t[first], ec.count[first], N, knots_per_rev),
                ec.count[first], N)
    # level after the count-0 edge, from the run's first edge (levels alternate)
    lv = None if level is None else int(np.asarray(level)[first.start]) ^ int(
        ec.count[first.start] & 1)
    a = align_to_table(q, c, pole_pairs, direction, lv, level0)
    check = a.fingerprint if a.fingerprint is not None else a.score
    if check < MIN_MATCH and not allow_mismatch:
        raise TableMismatchError(
            f"sensor '{name}': the calibration table does not match this encoder (pattern "
            f"correlation {check:.2f} < {MIN_MATCH}); it belongs to another ring or sensor: "
            "recalibrate, or override the check (allow_mismatch) if you are sure")
    # re-synchronise every other run on the table, in count order of the aligned frame
    ref = a.direction * c[np.mod(a.direction * (np.arange(N) - a.origin), N)]
    count, shifts = resynchronise(t, ec, N, ref, pole_pairs, runs.index(first), knots_per_rev)
    angle = calibrated_angles(count, c, a)
    return SensorAngles(name, t, angle, count, a.direction, True, a,
                        n_missing=ec.n_missing, run_shifts=shifts)

"""The synchronous average over revolutions: which revolutions of each sensor are complete (all
N edges, none missing), their common frame across sensors (whole-edge shift and fractional
timing offset against the first sensor), their weights (equal or a Hann taper) and the
weighted mean and standard error over them."""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from orbitrig.calibration.errors import EstimationError
from orbitrig.calibration.sensor_track import MIN_REVOLUTIONS, Track

TWO_PI = 2.0 * math.pi

def window_weights(x: np.ndarray, kind: str) -> np.ndarray:
    """Weights of the revolutions at relative positions ``x`` in [0, 1] of the recording:
    ``rect`` (equal) or ``hann`` (a taper: far lower leakage of lines away from integer orders,
    at the price of √1.5 more broadband noise; docs/explanation/calibration-method.md "Choices")."""
    if kind == "rect":
        return np.ones_like(x)
    if kind == "hann":
        w: np.ndarray = np.sin(np.pi * np.clip(x, 0.0, 1.0)) ** 2
        return w
    raise EstimationError(f"window '{kind}': use rect or hann")


def complete_revolutions(count: np.ndarray, N: int, shift: int = 0
                         ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Complete revolutions of a sensor: (rev ids, index of each rev's first edge, ok mask).

    Revolution m holds the edges with floor((count + shift)/N) == m; it is complete when it has
    all N edges (then they are consecutive in the arrays)."""
    ic = count + shift
    rev = np.floor_divide(ic, N)
    if rev.size and bool(np.all(rev[1:] >= rev[:-1])):
        # counts in order (the usual case): the revolutions are runs of equal ids
        first = np.flatnonzero(np.concatenate(([True], rev[1:] != rev[:-1])))
        ids, cnt = rev[first], np.diff(np.append(first, rev.size))
    else:
        ids, first, cnt = np.unique(rev, return_index=True, return_counts=True)
    ok = cnt == N
    # complete and starting at position 0 of the revolution
    ok &= np.mod(ic[first], N) == 0
    return ids[ok], first[ok], ok


def per_revolution(values: np.ndarray, first: np.ndarray, N: int) -> np.ndarray:
    """Rows of N consecutive values starting at each index of ``first``."""
    if first.size and bool(np.all(np.diff(first) == N)):
        # back-to-back revolutions (no edge missing between them): a view, no copy
        view: np.ndarray = values[first[0]:first[0] + first.size * N].reshape(first.size, N)
        return view
    rows: np.ndarray = values[first[:, None] + np.arange(N)[None, :]]
    return rows


@dataclass
class Revolutions:
    """Complete revolutions shared by the tracks, in a common frame."""

    shifts: list[int]
    frac: np.ndarray            # fractional timing offset of each track (edges)
    rows: list[np.ndarray]      # per track: index of the first edge of each common revolution
    weights: list[np.ndarray]   # per track: weight of each of its revolutions


def common_revolutions(tracks: Sequence[Track], window: str, joint: bool) -> Revolutions:
    """The complete revolutions of the tracks and their weights (``window``: rect or hann).

    ``joint``: in a frame common to all tracks (each track's whole-edge shift and fractional
    timing offset against the first, from their speed fits; only the revolutions every track
    has complete), else each track's own."""
    N = tracks[0].src.edges_per_rev
    shifts, frac = [0], [0.0]
    if joint:
        ref = tracks[0]
        for tr in tracks[1:]:
            # timing offset: sensor 0's smooth count at sensor k's edges minus sensor k's count
            sel = (tr.t >= ref.t[0]) & (tr.t <= ref.t[-1])
            if sel.sum() < N:
                raise EstimationError(f"sensors '{ref.src.name}' and '{tr.src.name}' do not "
                                      "overlap in time by one revolution")
            # (a track's own fit at its edges is its residual plus the nominal angle)
            o = float(np.mean(ref.fit(tr.t[sel]) - (tr.resid[sel] + tr.nominal[sel]))) \
                * N / TWO_PI
            s = int(round(o))
            shifts.append(s)
            frac.append(o - s)
    else:
        shifts = [0] * len(tracks)
        frac = [0.0] * len(tracks)
    per = [complete_revolutions(tr.count, N, s) for tr, s in zip(tracks, shifts)]
    if joint:
        common = per[0][0]
        for ids, _, _ in per[1:]:
            common = np.intersect1d(common, ids)
        rows = [first[np.isin(ids, common)] for ids, first, _ in per]
    else:
        rows = [first for _, first, _ in per]
    if min(r.size for r in rows) < MIN_REVOLUTIONS:
        raise EstimationError(f"only {min(r.size for r in rows)} complete revolutions (without a "
                              f"missing edge) in the recording; a signature needs "
                              f"{MIN_REVOLUTIONS}: record longer or with fewer gaps")
    if joint:
        # weights over the time span of the revolutions (the same for all sensors)
        tr0 = tracks[0]
        tmid = tr0.t[rows[0] + N // 2]
        x = (tmid - tr0.t[0]) / max(tr0.t[-1] - tr0.t[0], 1e-12)
        w = window_weights(_stretch(x), window)
        return Revolutions(shifts, np.asarray(frac), rows, [w] * len(tracks))
    ws = []
    for tr, r in zip(tracks, rows):
        tmid = tr.t[r + N // 2]
        x = (tmid - tr.t[0]) / max(tr.t[-1] - tr.t[0], 1e-12)
        ws.append(window_weights(_stretch(x), window))
    return Revolutions(shifts, np.asarray(frac), rows, ws)


def _stretch(x: np.ndarray) -> np.ndarray:
    """Map the revolutions' relative centres so the taper spans exactly the first to the last
    revolution used (its end weights then fall on half a revolution outside them)."""
    if x.size < 2:
        return np.full_like(x, 0.5)
    lo, hi = float(x.min()), float(x.max())
    m = x.size
    out: np.ndarray = (x - lo) / (hi - lo) * (m - 1) / (m + 1) + 1.0 / (m + 1)
    return out


def weighted_mean(rows: np.ndarray, w: np.ndarray) -> np.ndarray:
    """Mean over revolutions (the leading axis of ``rows``) with the weights ``w``."""
    mean: np.ndarray = np.tensordot(w, rows, axes=(0, 0)) / w.sum()
    return mean


def weighted_se(per_rev: np.ndarray, mean: np.ndarray, w: np.ndarray) -> np.ndarray:
    """Standard error of a weighted mean over revolutions, from their scatter."""
    m = w.size
    dev = per_rev - mean[None, :]
    var = np.tensordot(w ** 2, dev ** 2, axes=(0, 0)) / w.sum() ** 2
    se: np.ndarray = np.sqrt(var * m / max(m - 1, 1))
    return se


#: what a combination step returns: each track's correction (count space, rad per edge) and
#: a function that gives their uncertainties (only the last backfit iteration's are needed)
Combined = tuple[list[np.ndarray], Callable[[], list[np.ndarray]]]

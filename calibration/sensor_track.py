"""One sensor as the signature estimator works on it: its edges (:class:`SensorEdges`), the
smooth speed fit of their nominal angle (:func:`nominal_fit`, :mod:`orbitrig.calibration.speed`)
and the backfitting's working state (:class:`Track`: the fit, its residual at every edge and
the current signature)."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from orbitrig.calibration.defaults import KNOTS_PER_REV
from orbitrig.calibration.errors import EstimationError
from orbitrig.calibration.speed import SmoothFit, SmoothFitter

TWO_PI = 2.0 * math.pi

#: least complete revolutions an estimate needs
MIN_REVOLUTIONS = 4


@dataclass(frozen=True)
class SensorEdges:
    """One sensor's edges as the estimator takes them.

    ``t``: edge times (s since arm); ``count``: edge numbers (int64, missing edges counted,
    :func:`orbitrig.calibration.sequence.count_edges`); ``level``: level after each edge (or None);
    ``angle_rad``: the sensor's angle θ_k from the rig file."""

    name: str
    t: np.ndarray
    count: np.ndarray
    edges_per_rev: int
    angle_rad: float = 0.0
    level: np.ndarray | None = None


@dataclass
class Track:
    """Working state of one sensor."""

    src: SensorEdges
    t: np.ndarray
    count: np.ndarray
    nominal: np.ndarray
    knot_s: float
    pos: np.ndarray                      # count mod N of every edge
    extra: np.ndarray                    # cos, sin of the nominal angle: the once-per-rev pair
    fitter: SmoothFitter                 # the speed fit at these edges, factorised once
    fit: SmoothFit                       # the current speed fit
    resid: np.ndarray                    # its residual θ̂(t_n) − α_n at every edge (rad)
    c: np.ndarray | None = None          # count space (index n mod N), per iteration


def _revolution_period_s(t: np.ndarray, count: np.ndarray, n_per_rev: int) -> float:
    span_t = float(t[-1] - t[0])
    span_n = float(count[-1] - count[0])
    if span_t <= 0 or span_n <= 0:
        raise EstimationError("edges span no time: the recording has no rotation")
    return span_t / span_n * n_per_rev


@dataclass(frozen=True)
class NominalFit:
    """The speed fit of edges' nominal angle (:func:`nominal_fit`): ``fitter`` (the
    :class:`orbitrig.calibration.speed.SmoothFitter` at the edge times, with the once-per-revolution
    pair), its ``fit`` and ``resid`` = fit(t) − nominal angle (rad per edge)."""

    fitter: SmoothFitter
    fit: SmoothFit
    resid: np.ndarray


def nominal_fit(t: np.ndarray, count: np.ndarray, edges_per_rev: int,
                knots_per_rev: float = KNOTS_PER_REV) -> NominalFit:
    """Smooth fit in time (s) of the nominal angle 2π(count − count[0])/N of edges (count
    increasing), with its once-per-revolution term, and what it leaves at each edge: the
    periodic pattern of the sensor plus noise (rad)."""
    t = np.asarray(t, dtype=np.float64)
    count = np.asarray(count, dtype=np.int64)
    N = int(edges_per_rev)
    rel = count - count[0]
    nominal = TWO_PI * rel / N
    period = (t[-1] - t[0]) / max(count[-1] - count[0], 1) * N
    fitter = SmoothFitter(t, period / knots_per_rev, extra=once_per_rev(np.mod(rel, N), N))
    fit = fitter.fit(nominal)
    return NominalFit(fitter, fit, fitter.residual(fit, nominal))


def make_track(src: SensorEdges, knots_per_rev: float, prefit: NominalFit | None = None) -> Track:
    """A sensor's working state after its first speed fit (``prefit``: that fit when the
    caller made it on these very edges, :func:`nominal_fit`)."""
    t = np.asarray(src.t, dtype=np.float64)
    count = np.asarray(src.count, dtype=np.int64)
    if t.shape != count.shape or t.ndim != 1:
        raise EstimationError(f"sensor '{src.name}': t and count must be 1-D arrays of one length")
    N = int(src.edges_per_rev)
    if N < 8:
        raise EstimationError(f"sensor '{src.name}': {N} edges per revolution is too few")
    revs = (count[-1] - count[0]) / N
    if revs < MIN_REVOLUTIONS + 1:
        raise EstimationError(f"sensor '{src.name}': {revs:.1f} revolutions recorded; a signature "
                              f"needs at least {MIN_REVOLUTIONS + 1} (record longer)")
    period = _revolution_period_s(t, count, N)
    c0 = count - count[0]
    nf = prefit if prefit is not None else nominal_fit(t, count, N, knots_per_rev)
    pos = np.mod(c0, N)
    extra = nf.fitter.X if nf.fitter.order is None else once_per_rev(pos, N)
    return Track(src=src, t=t, count=c0, nominal=TWO_PI * c0 / N,
                  knot_s=period / knots_per_rev, pos=pos, extra=extra, fitter=nf.fitter,
                  fit=nf.fit, resid=nf.resid)


def once_per_rev(pos: np.ndarray, N: int) -> np.ndarray:
    """cos α, sin α of the nominal angle α = 2π·pos/N of edges at positions ``pos`` (count mod
    N) of the revolution, (2, n): looked up in a table of the N angles (exact to the last bit,
    where the cosine of a large unwrapped angle carries its rounding)."""
    a = TWO_PI * np.arange(N) / N
    out = np.empty((2, np.size(pos)))
    np.take(np.cos(a), pos, out=out[0])
    np.take(np.sin(a), pos, out=out[1])
    return out


def spline_pass(tr: Track) -> None:
    """Fit θ(t) to nominal + current signature (with the once-per-revolution component as its
    own regressor pair), and refresh the residual θ̂(t_n) − α_n."""
    y = tr.nominal if tr.c is None else tr.nominal + tr.c[tr.pos]
    tr.fit = tr.fitter.fit(y)
    tr.resid = tr.fitter.residual(tr.fit, tr.nominal)


def speed_range(tracks: Sequence[Track]) -> tuple[float, float]:
    """Least and greatest speed (rpm) of the tracks' current speed fits over their spans."""
    lo, hi = math.inf, 0.0
    for tr in tracks:
        g = np.linspace(tr.t[0], tr.t[-1], 512)
        rpm = np.abs(tr.fit.derivative(g)) * 60.0 / TWO_PI
        lo, hi = min(lo, float(rpm.min())), max(hi, float(rpm.max()))
    return lo, hi

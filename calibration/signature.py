"""Encoder pole-signature estimation from a recording at roughly constant speed, no index.

Convention: the correction ``c[j]`` of table edge ``j`` is such that the true angle of that edge
is its nominal angle 2π j/N plus ``c[j]`` (rad). Its mean over a revolution is zero and so is
its once-per-revolution (order 1) component: neither is observable without an external
reference (order 1 is indistinguishable from shaft runout, the mean from the sensor's mounting
angle), so both are left to the orbit (docs/explanation/calibration-method.md).

Model. Sensor k's edge n (numbered with the missing ones, :mod:`orbitrig.calibration.sequence`)
sits at the nominal angle α_n = 2π n/N; the shaft reaches its true angle at time t_n, so

    α_n + c_k[n mod N] = θ_k(t_n) + orbit_k(t_n) + noise,

with θ_k(t) smooth (speed fluctuation, :mod:`orbitrig.calibration.speed`, with its own once-per-rev
regressors) and the orbit term (X sin θ_k − Y cos θ_k)/R (Eq. 11–14). Both estimators alternate
a spline fit of θ_k(t) to α + c and a synchronous average of the residual θ̂_k(t_n) − α_n over
complete revolutions (equal weights by default, a Hann taper on request); this converges to the
joint least-squares fit of spline and periodic signature.

* ``single``: each sensor alone, its correction = its synchronous average (orders ≥ 2).
* ``joint``: all sensors together, order by order, on each sensor's average resampled onto a
  uniform grid of true angle in a common shaft-angle frame, the ring common to all sensors
  (:mod:`orbitrig.calibration.joint_estimate`).

The steps live beside this module: the per-sensor speed fit and working state
(:mod:`orbitrig.calibration.sensor_track`), the synchronous average over complete revolutions
(:mod:`orbitrig.calibration.revolution_average`), the two combination steps
(:mod:`orbitrig.calibration.single_estimate`, :mod:`orbitrig.calibration.joint_estimate`); the
revolution-period check of the rig's edge count is :mod:`orbitrig.calibration.period_check`.

Revolution origin (no index pulse): table edge 0 of every sensor is the edge at which that
sensor sits over the maximum of the ring's low-order profile (orders 2 … P/2 without the
pole-pair multiples, P pole pairs: pole-pitch errors, fixed to the ring). It is a property of
the ring, so two calibrations of one encoder agree, and all sensors' edge 0 refer to the same
ring point. Applying a table finds it again by pattern matching (:mod:`orbitrig.calibration.angle`).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from orbitrig.calibration.bound import signature_bound
from orbitrig.calibration.defaults import KNOTS_PER_REV
from orbitrig.calibration.errors import EstimationError
from orbitrig.calibration.joint_estimate import combine_joint, layout_direction, ring_shifts
from orbitrig.calibration.revolution_average import common_revolutions, window_weights
from orbitrig.calibration.sensor_track import (
    NominalFit,
    SensorEdges,
    make_track,
    speed_range,
    spline_pass,
)
from orbitrig.calibration.single_estimate import combine_single
from orbitrig.calibration.spectral import pole_orders


@dataclass(frozen=True)
class SensorSignature:
    """The estimated signature of one sensor, in table order (edge 0 = the revolution origin).

    ``corrections``/``uncertainty``: rad per edge; ``origin_count``: edge number (mod N) of the
    recording's edge that is table edge 0; ``level0``: level after table edge 0 in forward
    rotation (None if levels were not given); ``direction``: +1 when the angle increased."""

    name: str
    edges_per_rev: int
    corrections: np.ndarray
    uncertainty: np.ndarray
    origin_count: int
    level0: int | None
    direction: int
    revolutions: int
    raw_rms_rad: float          # per-edge residual of the nominal angle (what was removed)
    residual_rms_rad: float     # per-edge residual after calibration (orbit + noise)
    ring_shift_edges: float = 0.0   # joint: ring shift δ_k against the first sensor (edges)
    measured_angle_deg: float | None = None   # sensor angle from the ring shift (≥ 2 sensors)
    crlb_rms_rad: float | None = None   # Cramér–Rao bound of the per-edge error (RMS, rad)


@dataclass(frozen=True)
class SignatureEstimate:
    """Result of one estimation: every sensor's signature and the run's statistics.

    ``stats``: the checks of the run by name (``converged``, ``layout_direction``, the joint
    model's ``ring_model_misfit``, ``joint_variance_ratio``, …; the procedure adds the edge
    bookkeeping under ``edges``)."""

    method: str
    sensors: dict[str, SensorSignature]
    speed_rpm: tuple[float, float]
    duration_s: float
    revolutions: int
    iterations: int
    stats: dict[str, Any] = field(default_factory=dict)


def origin_feature(c: np.ndarray, pole_pairs: int) -> np.ndarray:
    """The ring's low-order profile used to fix the revolution origin: orders 2 … P/2 of ``c``
    without the pole-pair multiples (P = pole pairs; at least order 2 and 3)."""
    N = c.size
    f = np.fft.rfft(c)
    keep = np.zeros(f.size, dtype=bool)
    top = max(3, pole_pairs // 2)
    keep[2:min(top, f.size - 1) + 1] = True
    keep &= ~pole_orders(f.size, pole_pairs) | (np.arange(f.size) < 2)
    keep[:2] = False
    return np.fft.irfft(np.where(keep, f, 0.0), N)


def _to_table(c_count: np.ndarray, u_count: np.ndarray, direction: int,
              pole_pairs: int) -> tuple[np.ndarray, np.ndarray, int]:
    """Count-space estimate (nominal increasing with the count) -> table order.

    Returns (corrections, uncertainty, origin_count): table edge j is the edge with
    count ≡ origin_count + direction·j (mod N)."""
    N = c_count.size
    j = np.arange(N)
    src = np.mod(direction * j, N)
    ring = direction * c_count[src]        # physical correction, ring order from the count-0 edge
    ring_u = u_count[src]
    j0 = int(np.argmax(origin_feature(ring, pole_pairs)))
    order = np.mod(j + j0, N)
    origin_count = int(np.mod(direction * j0, N))
    return ring[order], ring_u[order], origin_count


def _level0(src: SensorEdges, origin_count: int, direction: int) -> int | None:
    if src.level is None:
        return None
    lv = np.asarray(src.level).astype(np.int64)
    if lv.size < 2 or np.mean(lv[1:] != lv[:-1]) < 0.9:
        return None
    # level after the edge with count n: lv[0] xor (n mod 2) (levels alternate)
    lvl = int(lv[0] ^ (origin_count & 1))
    # in reverse rotation the same ring edge is crossed the other way
    return lvl if direction > 0 else 1 - lvl


#: the backfitting's convergence (rad): what the passes still to come would move a correction;
#: five thousandths of a µrad, against bounds of 0.09 µrad and more on the calibration sweep
#: (1e-9 costs a pass in most runs and moves no figure of the sweep by more than 0.001 µrad)
TOL_RAD = 5e-9


def _converged(change: float, previous: float, tol_rad: float) -> bool:
    """Whether the backfitting has converged: the last pass moved no correction by ``tol_rad``,
    or what the passes still to come would move it, at the rate of the last two (the
    alternation converges geometrically, each pass by a few per cent of the one before), is
    below it."""
    if change < tol_rad:
        return True
    if not (math.isfinite(previous) and previous > 0):
        return False
    rate = change / previous
    return rate < 0.5 and change * rate / (1.0 - rate) < tol_rad


def check_options(method: str, knots_per_rev: float, window: str) -> None:
    """Refuse an unknown method or window and a speed fit with too many knots (one line)."""
    if method not in ("single", "joint"):
        raise EstimationError(f"method '{method}': use single or joint")
    if not 1.5 <= knots_per_rev <= 4.5:
        raise EstimationError(f"knots_per_rev {knots_per_rev}: use 1.5 to 4.5 (more knots follow "
                              "the signature's low orders and the estimate stops converging)")
    window_weights(np.zeros(1), window)


def estimate(sensors: Sequence[SensorEdges], method: str = "joint", pole_pairs: int = 1,
             direction: int | None = None, knots_per_rev: float = KNOTS_PER_REV,
             window: str = "rect", max_iter: int = 40, tol_rad: float = TOL_RAD
             ) -> SignatureEstimate:
    """Estimate every sensor's signature (rad per edge, table order) from one recording.

    ``sensors``: each sensor's edge times and numbers (:class:`SensorEdges`); ``method``:
    ``single`` (each sensor alone) or ``joint`` (all sensors together; needs ≥ 2 sensors with
    one edge count); ``pole_pairs``: of the ring (orders that are its multiples are each
    sensor's own in the joint method); ``direction``: +1 if the angle increased during the
    recording, −1 if it decreased (:func:`orbitrig.calibration.angle.detect_direction`);
    ``knots_per_rev``: spline knots per revolution of the speed fit; ``window``: taper of the
    synchronous average over revolutions (``rect``: equal weights, or ``hann``); the
    backfitting stops after ``max_iter`` passes or when the corrections have converged to
    ``tol_rad`` (rad)."""
    return estimate_prefitted(sensors, None, method, pole_pairs, direction, knots_per_rev,
                              window, max_iter, tol_rad)


def estimate_prefitted(sensors: Sequence[SensorEdges], prefits: Sequence[NominalFit | None] | None,
                       method: str = "joint", pole_pairs: int = 1, direction: int | None = None,
                       knots_per_rev: float = KNOTS_PER_REV, window: str = "rect",
                       max_iter: int = 40, tol_rad: float = TOL_RAD) -> SignatureEstimate:
    """Estimate every sensor's signature (rad per edge, table order) from one recording, as
    :func:`estimate` (the same arguments), with the first speed fit of some sensors already
    made: ``prefits[k]`` is :func:`nominal_fit` of sensor k's very ``t`` and ``count`` with
    these ``knots_per_rev`` (what the period check of the procedure computes), or None."""
    check_options(method, knots_per_rev, window)
    if not sensors:
        raise EstimationError("no sensors to calibrate")
    if direction not in (1, -1, None):
        raise EstimationError(f"direction must be +1 or -1, got {direction}")
    if method == "joint":
        if len(sensors) < 2:
            raise EstimationError("the joint method needs at least 2 sensors; use --method single")
        ns = {s.edges_per_rev for s in sensors}
        if len(ns) != 1:
            raise EstimationError(f"the joint method needs one edge count for all sensors, got "
                                  f"{sorted(ns)}; use --method single")
    names = [s.name for s in sensors]
    if len(set(names)) != len(names):
        raise EstimationError(f"sensor names must be unique, got {names}")
    pre = list(prefits) if prefits is not None else [None] * len(sensors)
    tracks = [make_track(s, knots_per_rev, p) for s, p in zip(sensors, pre)]
    stats: dict[str, Any] = {}
    measured: list[float] | None = None
    revs_joint = None
    delta = None
    density = None
    same_n = len({s.edges_per_rev for s in sensors}) == 1
    if len(tracks) >= 2 and same_n:
        delta, revs_joint, density = ring_shifts(tracks, window, pole_pairs)
        found, measured = layout_direction(delta, [s.angle_rad for s in sensors],
                                           sensors[0].edges_per_rev)
        stats["layout_direction"] = found
        if direction is None:
            direction = found if found is not None else 1
        elif found is not None and found != direction:
            stats["direction_conflict"] = True
    if direction is None:
        direction = 1
    # the joint revolutions of the ring-shift step are these (same fits, same window)
    revs = revs_joint if method == "joint" and revs_joint is not None else \
        common_revolutions(tracks, window, joint=(method == "joint"))
    it = 0
    cs: list[np.ndarray] = []
    uncertainties: Callable[[], list[np.ndarray]] = list
    joint_state: dict[str, Any] = {}
    if method == "joint" and density is not None:
        joint_state["density_raw"] = density
    previous = math.inf
    while it < max_iter:
        it += 1
        cs, uncertainties = (combine_joint(tracks, revs, pole_pairs, stats, joint_state)
                             if method == "joint" else combine_single(tracks, revs))
        change = 0.0
        for tr, c in zip(tracks, cs):
            if tr.c is not None:
                change = max(change, float(np.max(np.abs(c - tr.c))))
            else:
                change = math.inf
            tr.c = c
        for tr in tracks:
            spline_pass(tr)
        if _converged(change, previous, tol_rad):
            break
        previous = change
    uncs = uncertainties()      # (the joint one measures the final covariance for the bound)
    # the bound of the joint model (ring common to the sensors) whenever it applies
    if revs_joint is not None and delta is not None:
        bound = signature_bound(tracks, revs_joint, pole_pairs,
                                np.asarray(stats.get("ring_shift_edges", delta)),
                                density=joint_state.get("density") if method == "joint" else None)
        crlb = [float(x) for x in bound.rms_rad]
    else:
        crlb = [float(signature_bound([tr], common_revolutions([tr], window, joint=False),
                                      pole_pairs, None).rms_rad[0]) for tr in tracks]
    stats["crlb_model"] = ("joint" if revs_joint is not None else "single")
    out = {}
    for tr, c, u in zip(tracks, cs, uncs):
        N = tr.src.edges_per_rev
        raw = tr.resid - float(np.mean(tr.resid))
        # what the model leaves: noise, non-synchronous orbit (runout is in `once`, the fitted
        # once-per-revolution term at each edge)
        e = tr.fit.extra_coef
        assert e is not None, "a track's speed fit always has the once-per-revolution pair"
        once = e[0] * tr.extra[0] + e[1] * tr.extra[1]
        after = tr.resid - c[tr.pos] + once
        after -= float(np.mean(after))
        corr, unc, origin_rel = _to_table(c, u, direction, pole_pairs)
        k = names.index(tr.src.name)
        level0 = _level0(tr.src, origin_rel, direction)
        origin = int(np.mod(origin_rel + int(tr.src.count[0]), N))   # in the caller's counts
        shift = stats.get("ring_shift_edges", [0.0] * len(tracks))[k]
        out[tr.src.name] = SensorSignature(
            name=tr.src.name, edges_per_rev=N, corrections=corr, uncertainty=unc,
            origin_count=origin, level0=level0, direction=direction,
            revolutions=int(revs.rows[k].size), raw_rms_rad=float(np.sqrt(np.mean(raw ** 2))),
            residual_rms_rad=float(np.sqrt(np.mean(after ** 2))), ring_shift_edges=float(shift),
            measured_angle_deg=None if measured is None else measured[k],
            crlb_rms_rad=crlb[k])
    lo, hi = speed_range(tracks)
    t_all = np.concatenate([tr.t for tr in tracks])
    stats["converged"] = bool(it < max_iter)
    return SignatureEstimate(method=method, sensors=out, speed_rpm=(lo, hi),
                             duration_s=float(t_all.max() - t_all.min()),
                             revolutions=int(min(r.size for r in revs.rows)), iterations=it,
                             stats=stats)

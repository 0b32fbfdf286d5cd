"""Angular resampling (paper §4.6): the uniform grid of a reference angle (θ0, or one sensor)
with the instant of each step, and signals resampled at those instants.

Order = events per revolution of the reference. An order-domain signal (:class:`OrderSignal`)
has a whole number of samples per revolution and a whole number of revolutions, so the
synchronous average over revolutions is a reshape (:mod:`orbitrig.analysis.synchronous_average`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.interpolate import CubicSpline

from orbitrig.analysis import kernels
from orbitrig.analysis.errors import SignalError
from orbitrig.analysis.orbit import resample_signal
from orbitrig.analysis.splines import UniformSpline


@dataclass
class OrderSignal:
    """A signal on a uniform angle grid: ``theta`` (rad, increasing), ``values`` (real or
    complex, same length), ``samples_per_rev``; ``t`` (s) is the time of each grid point;
    ``direction`` is +1 or −1 (sign of the reference's rotation)."""

    theta: np.ndarray
    values: np.ndarray
    samples_per_rev: int
    t: np.ndarray
    direction: int = 1

    @property
    def n_revs(self) -> int:
        """Whole revolutions held."""
        return int(self.values.shape[0]) // self.samples_per_rev

    def with_values(self, values: np.ndarray) -> OrderSignal:
        """Same grid, other values."""
        return OrderSignal(self.theta, values, self.samples_per_rev, self.t, self.direction)


@dataclass
class AngleGrid:
    """Uniform steps of a reference angle: ``theta`` (rad, signed as the reference turns),
    ``t`` (s) the instant of each step, ``samples_per_rev``, ``direction`` (+1/−1)."""

    theta: np.ndarray
    t: np.ndarray
    samples_per_rev: int
    direction: int

    @property
    def n_revs(self) -> int:
        """Whole revolutions held."""
        return self.theta.size // self.samples_per_rev


def angle_grid(t_ref: np.ndarray, theta_ref: np.ndarray, samples_per_rev: int,
               span_s: tuple[float, float] | None = None, theta_start: float | None = None,
               name: str = "reference") -> AngleGrid:
    """Uniform angle grid of a monotone reference θ(t) (either direction) and the instant of
    each step (cubic spline of time against angle).

    ``span_s``: restrict to this time span (s) (e.g. where a signal exists too); the grid starts
    at ``theta_start`` or a whole number of turns after it (default: at the span's start) and
    holds whole revolutions of ``samples_per_rev`` samples."""
    t_ref = np.ascontiguousarray(t_ref, dtype=float)
    th = np.ascontiguousarray(theta_ref, dtype=float)
    if samples_per_rev < 4:
        raise SignalError(f"samples_per_rev must be >= 4, got {samples_per_rev}")
    d = np.diff(th)
    direction = 1 if d.sum() >= 0 else -1
    if direction < 0:
        th = -th
    if not np.all(d * direction > 0):
        i = int(np.flatnonzero(d * direction <= 0)[0])
        raise SignalError(f"{name}: the reference angle is not monotone (it turns back at "
                          f"t = {t_ref[i + 1]:.6f} s); the shaft must keep turning one way")
    lo, hi = float(t_ref[0]), float(t_ref[-1])
    if span_s is not None:
        lo, hi = max(lo, span_s[0]), min(hi, span_s[1])
    if not hi > lo:
        raise SignalError(f"{name}: does not overlap the reference angle in time")
    th_lo = float(np.interp(lo, t_ref, th))
    th_hi = float(np.interp(hi, t_ref, th))
    if theta_start is None:
        start = th_lo
    else:
        # keep the given origin's revolution phase: start a whole number of turns after it
        start = float(theta_start) * direction
        if start < th_lo:
            start += math.ceil((th_lo - start) / (2 * np.pi) - 1e-12) * 2 * np.pi
    n_revs = int(math.floor((th_hi - start) / (2 * np.pi) * (1 - 1e-12)))
    if n_revs < 1:
        raise SignalError(f"{name}: less than one whole revolution "
                          f"({(th_hi - start) / 2 / np.pi:.2f}); record longer")
    grid = start + np.arange(n_revs * samples_per_rev) * (2 * np.pi / samples_per_rev)
    t_grid = np.clip(_invert(t_ref, th, grid), lo, hi)
    return AngleGrid(theta=grid * direction, t=t_grid, samples_per_rev=samples_per_rev,
                     direction=direction)


def _invert(t_ref: np.ndarray, th: np.ndarray, targets: np.ndarray) -> np.ndarray:
    """Instants where the increasing θ(t) (samples ``th`` at ``t_ref``) reaches ``targets``.

    On a uniform time base: linear inversion, then two Newton steps on the interpolating cubic
    spline of θ(t) (the spline's own accuracy, a fraction of the cost of building a spline of
    t(θ)); otherwise a cubic spline of t against θ."""
    dt = (t_ref[-1] - t_ref[0]) / (t_ref.size - 1)
    if t_ref.size < 8 or not kernels.step_check(t_ref)[1] <= 1e-6 * dt:
        times: np.ndarray = CubicSpline(th, t_ref)(targets)
        return times
    return UniformSpline(th).invert(t_ref[0], dt, targets, np.interp(targets, th, t_ref), 2)


def resample_on(grid: AngleGrid, t: np.ndarray, values: np.ndarray, method: str = "cubic",
                name: str = "signal") -> OrderSignal:
    """``values`` (sampled at ``t``, s) at the instants of an angle grid."""
    t = np.asarray(t, dtype=float)
    if grid.t[0] < t[0] - 1e-9 or grid.t[-1] > t[-1] + 1e-9:
        raise SignalError(f"{name}: spans {t[0]:.3f}-{t[-1]:.3f} s, the angle grid "
                          f"{grid.t[0]:.3f}-{grid.t[-1]:.3f} s; build the grid over its span")
    v = np.asarray(values)
    out = resample_signal(t, v if np.iscomplexobj(v) else v.astype(float), grid.t, method, name)
    return OrderSignal(theta=grid.theta, values=out, samples_per_rev=grid.samples_per_rev,
                       t=grid.t, direction=grid.direction)


def angular_resample(t: np.ndarray, values: np.ndarray, t_ref: np.ndarray,
                     theta_ref: np.ndarray, samples_per_rev: int, method: str = "cubic",
                     theta_start: float | None = None, name: str = "signal") -> OrderSignal:
    """Resample ``values`` (sampled at ``t``, s) at uniform steps of the reference angle
    ``theta_ref`` (rad, monotone either way) sampled at ``t_ref`` (s): :func:`angle_grid` over
    the span both cover, then :func:`resample_on`. ``values`` may be real, complex, (N,) or
    (N, C); ``method``: cubic, pchip or linear."""
    t = np.asarray(t, dtype=float)
    g = angle_grid(t_ref, theta_ref, samples_per_rev, (float(t[0]), float(t[-1])), theta_start,
                   name)
    return resample_on(g, t, values, method, name)

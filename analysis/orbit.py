"""Shaft orbit from three or more angle sensors reading one encoder ring (paper §3.1).

Geometry (Eq. 10–11): sensor k sits at angle θ_k, radius R, around the shaft's rest centre O.
When the shaft centre moves to O* = O + (X, Y), the sensor's angle seen from O* is
θ_k* = θ_k − arctan(ỹ / (R − x̃)), with x̃ = X cos θ_k + Y sin θ_k (towards the sensor) and
ỹ = Y cos θ_k − X sin θ_k (across it). Each sensor reads m_k = θ0 + θ_k* (Eq. 14). For Z ≪ R
(Eq. 12, restated in DESIGN.md): m_k − θ_k ≈ θ0 + (X sin θ_k − Y cos θ_k)/R, i.e.
M − Θ = P·V with rows [1, sin θ_k, −cos θ_k] and V = (θ0, X/R, Y/R) (Eq. 15–16), solved as
V = P⁻¹(M − Θ) (Eq. 17) for three sensors, by least squares for more. :func:`solve_exact`
drops the small-displacement approximation and solves Eq. 11 itself by Gauss–Newton.

Common time base: each sensor gives its angle only at its own edge times. Every sensor's
angle θ_k(t) is interpolated at common, uniformly spaced instants (default rate: the fastest
sensor's mean edge rate, so no information is thrown away) with a not-a-knot cubic spline of
the edge samples. θ_k(t) is a steep ramp plus micro-radian wiggles; the spline reproduces the
ramp exactly and, at ~11 samples per period of the 10th fault harmonic, keeps the wiggles to
~0.1 % (a monotone PCHIP, ``method="pchip"``, is available but loses ~1 % there). Common
instants that fall in a gap of a sensor's edges (missing edges, overflow) are flagged invalid.

Offsets: a calibrated angle carries an unknown constant (no index pulse fixes the revolution
origin of each sensor to micro-radians), so the static shaft position is not observable: the
orbit is returned relative to its mean position (mean X = mean Y = 0 unless ``centre`` is
given, which only matters for the exact solution). θ0 keeps the least-squares combination of the
sensors' own origins.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from scipy.interpolate import CubicSpline, PchipInterpolator

from orbitrig.analysis import kernels
from orbitrig.analysis.errors import IllConditionedLayoutWarning, LayoutError, SignalError
from orbitrig.analysis.splines import UniformSpline, not_a_knot

#: sensor angles θ_k (rad): a sequence or an array
AnglesRad = Sequence[float] | np.ndarray
#: condition number of P above which the layout is reported as ill-conditioned (the 120° layout
#: has √2; three sensors within ~70° of each other exceed 10, i.e. ≥ 7× the ideal noise gain)
CONDITION_WARN = 10.0
#: a spacing of a sensor's edges larger than this many median spacings is a gap
GAP_FACTOR = 4.0


def position_matrix(sensor_angles_rad: AnglesRad) -> np.ndarray:
    """P of Eq. 15: one row [1, sin θ_k, −cos θ_k] per sensor (θ_k in rad), shape (K, 3)."""
    th = np.asarray(sensor_angles_rad, dtype=float)
    return np.column_stack([np.ones_like(th), np.sin(th), -np.cos(th)])


def layout_condition(sensor_angles_rad: AnglesRad) -> float:
    """2-norm condition number of P (dimensionless; √2 for three sensors 120° apart)."""
    return float(np.linalg.cond(position_matrix(sensor_angles_rad)))


def check_layout(sensor_angles_rad: AnglesRad, names: Sequence[str] | None = None,
                 warn: bool = True) -> float:
    """Validate a sensor layout and return its condition number.

    Raises :class:`LayoutError` for fewer than three sensors or two at the same angle (mod 2π);
    warns (:class:`IllConditionedLayoutWarning`) when cond(P) > :data:`CONDITION_WARN`."""
    th = np.asarray(sensor_angles_rad, dtype=float)
    names = list(names) if names is not None else [f"#{i}" for i in range(th.size)]
    if th.size < 3:
        raise LayoutError(f"orbit needs at least 3 angle sensors, got {th.size} "
                          f"({', '.join(names) or 'none'}); add [[sensor]] entries to the rig")
    wrapped = np.mod(th, 2 * np.pi)
    for i in range(th.size):
        for j in range(i + 1, th.size):
            d = abs(wrapped[i] - wrapped[j])
            if min(d, 2 * np.pi - d) < 1e-6:
                raise LayoutError(f"sensors '{names[i]}' and '{names[j]}' are at the same angle "
                                  f"({math.degrees(wrapped[i]):.3f} deg): P is singular; "
                                  "fix their angle_deg in the rig file")
    cond = layout_condition(th)
    if warn and cond > CONDITION_WARN:
        warnings.warn(f"sensor layout is ill-conditioned (cond(P) = {cond:.1f} > "
                      f"{CONDITION_WARN:g}): orbit noise is amplified; spread the sensors around "
                      "the ring", IllConditionedLayoutWarning, stacklevel=2)
    return cond


# -- forward model (Eq. 11 / Eq. 14) -----------------------------------------------------------
def exact_readings(theta0: np.ndarray, x: np.ndarray, y: np.ndarray,
                   sensor_angles_rad: AnglesRad, radius_m: float) -> np.ndarray:
    """m_k(t) = θ0 + θ_k − arctan(ỹ/(R − x̃)) (Eq. 11, 14) for every sensor: shape (K, N), rad.

    ``theta0`` (rad), ``x``, ``y`` (m) are the shaft rotation and centre; R in m."""
    th = np.asarray(sensor_angles_rad, dtype=float)[:, None]
    c, s = np.cos(th), np.sin(th)
    x = np.asarray(x, dtype=float)[None, :]
    y = np.asarray(y, dtype=float)[None, :]
    along = x * c + y * s
    across = y * c - x * s
    readings: np.ndarray = np.asarray(theta0, dtype=float)[None, :] + th - np.arctan2(
        across, radius_m - along)
    return readings


def linear_readings(theta0: np.ndarray, x: np.ndarray, y: np.ndarray,
                    sensor_angles_rad: AnglesRad, radius_m: float) -> np.ndarray:
    """m_k − θ_k under the small-displacement model (Eq. 12, 15): P·V, shape (K, N), rad."""
    v = np.vstack([np.asarray(theta0, float), np.asarray(x, float) / radius_m,
                   np.asarray(y, float) / radius_m])
    return _small_matmul(position_matrix(sensor_angles_rad), v)


def _small_matmul(m: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(r × K) @ (K × N) for a handful of rows: einsum, not BLAS (a threaded BLAS call on a
    3 × N product costs milliseconds on a busy machine for microseconds of work)."""
    product: np.ndarray = np.einsum("ik,kn->in", m, b)
    return product


# -- inversions ----------------------------------------------------------------------------------
def solve_linear(readings: np.ndarray, sensor_angles_rad: AnglesRad,
                 radius_m: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """V = P⁻¹(M − Θ) (Eq. 17), least squares when K > 3.

    ``readings``: (K, N) of m_k − θ_k (rad; any constant per sensor only shifts the result).
    Returns θ0 (rad), X (m), Y (m), each (N,)."""
    b = np.asarray(readings, dtype=float)
    p = position_matrix(sensor_angles_rad)
    if b.ndim != 2 or b.shape[0] != p.shape[0]:
        raise SignalError(f"readings must have shape ({p.shape[0]}, N) for {p.shape[0]} sensors, "
                          f"got {b.shape}")
    v = _small_matmul(np.linalg.pinv(p), b)
    return v[0], v[1] * radius_m, v[2] * radius_m


def solve_exact(readings: np.ndarray, sensor_angles_rad: AnglesRad, radius_m: float,
                tol_rad: float = 1e-14, max_iter: int = 20) -> tuple[np.ndarray, np.ndarray,
                                                                       np.ndarray, int]:
    """Solve Eq. 11/14 exactly for (θ0, X, Y) per sample: Gauss–Newton from the linear solution.

    ``readings``: (K, N) absolute m_k (rad, θ_k included). Least squares in the readings when
    K > 3. Stops when the largest update is below ``tol_rad`` (in θ0 and X/R). Returns θ0 (rad),
    X (m), Y (m) and the number of iterations used."""
    m = np.asarray(readings, dtype=float)
    th = np.asarray(sensor_angles_rad, dtype=float)
    theta0, x, y = solve_linear(m - th[:, None], th, radius_m)
    c, s = np.cos(th)[None, :], np.sin(th)[None, :]
    r = radius_m
    it = 0
    while it < max_iter:
        it += 1
        along = x[:, None] * c + y[:, None] * s          # (N, K)
        across = y[:, None] * c - x[:, None] * s
        gap = r - along
        resid = m.T - (theta0[:, None] + th[None, :] - np.arctan2(across, gap))
        den = gap * gap + across * across
        # d/dX and d/dY of −arctan(ỹ/(R − x̃)), scaled by R so the unknowns are (θ0, X/R, Y/R)
        jx = -(-gap * s + across * c) / den * r
        jy = -(gap * c + across * s) / den * r
        jac = np.stack([np.ones_like(jx), jx, jy], axis=-1)    # (N, K, 3)
        if th.size == 3:
            step = np.linalg.solve(jac, resid[..., None])[..., 0]
        else:
            jt = np.swapaxes(jac, 1, 2)
            step = np.linalg.solve(jt @ jac, (jt @ resid[..., None]))[..., 0]
        theta0 = theta0 + step[:, 0]
        x = x + step[:, 1] * r
        y = y + step[:, 2] * r
        if not np.all(np.isfinite(step)):
            raise SignalError("exact orbit inversion diverged (non-finite update): the readings "
                              "are not consistent with Eq. 11; use the linear solution")
        if np.max(np.abs(step)) < tol_rad:
            break
    return theta0, x, y, it


# -- common time base ------------------------------------------------------------------------------
def common_time_base(times: Sequence[np.ndarray], rate_hz: float | None = None) -> np.ndarray:
    """Uniform instants (s) covering the span where every sensor has edges.

    Default rate: the highest mean edge rate among the sensors."""
    spans = [(float(t[0]), float(t[-1]), t.size) for t in times]
    start = max(a for a, _, _ in spans)
    stop = min(b for _, b, _ in spans)
    if not stop > start:
        raise SignalError("the sensors' edge times do not overlap in time; they must come from "
                          "the same recording")
    if rate_hz is None:
        rate_hz = max((n - 1) / (b - a) for a, b, n in spans)
    if not rate_hz > 0:
        raise SignalError(f"common time-base rate must be > 0 Hz, got {rate_hz}")
    n = int(math.floor((stop - start) * rate_hz + 1e-9)) + 1
    return start + np.arange(n) / rate_hz


def edge_gaps(t: np.ndarray, factor: float = GAP_FACTOR) -> np.ndarray:
    """Spans (s) where consecutive edges are further apart than ``factor`` × the median
    spacing: shape (G, 2) of [start, stop]."""
    dt = np.diff(t)
    if dt.size == 0:
        return np.empty((0, 2))
    big = np.flatnonzero(dt > factor * np.median(dt))
    return np.column_stack([t[big], t[big + 1]])


def resample_signal(t: np.ndarray, values: np.ndarray, t_new: np.ndarray,
                    method: str = "cubic", name: str = "signal") -> np.ndarray:
    """Interpolate samples (t strictly increasing, s) at ``t_new``: ``cubic`` (interpolating
    cubic spline: not-a-knot, or for uniformly spaced samples the B-spline form), ``pchip``
    (monotone) or ``linear``. ``values`` may be real or complex, (N,) or (N, C)."""
    t = np.ascontiguousarray(t, dtype=float)
    if t.ndim != 1 or t.size < 4:
        raise SignalError(f"{name}: needs at least 4 samples, got {t.size}")
    bad, worst = kernels.step_check(t)
    if bad >= 0:
        raise SignalError(f"{name}: sample times are not strictly increasing (at index {bad}, "
                          f"t = {t[bad]:.9f} s); check the recording's edges")
    if method == "cubic":
        dt = (t[-1] - t[0]) / (t.size - 1)
        if worst < 1e-6 * dt:
            return uniform_cubic(values, (np.asarray(t_new, dtype=float) - t[0]) / dt)
        v = np.asarray(values)
        if v.ndim == 1 and np.iscomplexobj(v):
            both: np.ndarray = not_a_knot(t, v.real, t_new) + 1j * not_a_knot(t, v.imag, t_new)
            return both
        if v.ndim == 1:
            return not_a_knot(t, v, t_new)
        cubic: np.ndarray = CubicSpline(t, values, axis=0)(t_new)
        return cubic
    if method == "pchip":
        pchip: np.ndarray = PchipInterpolator(t, values, axis=0)(t_new)
        return pchip
    if method == "linear":
        v = np.asarray(values)
        if v.ndim == 1:
            linear: np.ndarray = np.interp(t_new, t, v)
            return linear
        return np.column_stack([np.interp(t_new, t, v[:, j]) for j in range(v.shape[1])])
    raise SignalError(f"unknown interpolation method '{method}' (cubic, pchip or linear)")


def uniform_cubic(values: np.ndarray, pos: np.ndarray) -> np.ndarray:
    """Interpolating cubic spline of uniformly spaced samples at fractional indices ``pos``
    (the B-spline form, :class:`orbitrig.analysis.splines.UniformSpline`: the same interpolant as a
    cubic spline away from the ends, a fraction of the cost of building one). ``values``: real
    or complex, (N,) or (N, C)."""
    return UniformSpline(values)(pos)


# -- the whole step ------------------------------------------------------------------------------
@dataclass
class Orbit:
    """Reconstructed shaft motion on a common uniform time base.

    ``t`` (s), ``theta0`` (rad), ``x``, ``y`` (m, relative to the mean position unless a centre
    was given); ``valid`` flags instants outside any sensor's edge gaps."""

    t: np.ndarray
    theta0: np.ndarray
    x: np.ndarray
    y: np.ndarray
    valid: np.ndarray
    sensors: tuple[str, ...]
    sensor_angles_rad: np.ndarray
    radius_m: float
    condition_number: float
    exact: bool = False
    residual_rms_rad: float = 0.0
    warnings: list[str] = field(default_factory=list)

    @property
    def rate_hz(self) -> float:
        """Sample rate of the common time base (Hz)."""
        return 1.0 / float(self.t[1] - self.t[0])

    @property
    def duration_s(self) -> float:
        """Span of the common time base (s)."""
        return float(self.t[-1] - self.t[0])

    def rms(self) -> tuple[float, float]:
        """RMS of X and Y about their mean over the valid samples (m)."""
        v = self.valid
        return (float(np.std(self.x[v])), float(np.std(self.y[v])))

    def longest_valid(self) -> slice:
        """The longest run of valid samples (a slice into the arrays)."""
        return longest_run(self.valid)


def longest_run(mask: np.ndarray) -> slice:
    """Slice of the longest run of True in a boolean array (empty slice when none)."""
    m = np.concatenate([[False], np.asarray(mask, bool), [False]])
    d = np.diff(m.astype(np.int8))
    starts, stops = np.flatnonzero(d == 1), np.flatnonzero(d == -1)
    if starts.size == 0:
        return slice(0, 0)
    k = int(np.argmax(stops - starts))
    return slice(int(starts[k]), int(stops[k]))


def reconstruct(times: Sequence[np.ndarray], angles: Sequence[np.ndarray],
                sensor_angles_rad: AnglesRad, radius_m: float,
                names: Sequence[str] | None = None, rate_hz: float | None = None,
                exact: bool = False, centre_m: tuple[float, float] = (0.0, 0.0),
                method: str = "cubic") -> Orbit:
    """Orbit (θ0, X, Y) from each sensor's calibrated angle at its own edge times.

    ``times[k]`` (s) and ``angles[k]`` (rad, unwrapped) are sensor k's samples; sensor k sits at
    ``sensor_angles_rad[k]`` on radius ``radius_m`` (m). ``rate_hz``: rate of the common time
    base (default: the fastest edge rate). ``exact``: solve Eq. 11 instead of Eq. 17;
    ``centre_m`` is then the mean shaft position relative to the sensors' circle (m), which the
    angles alone cannot tell. Returns an :class:`Orbit`."""
    th = np.asarray(sensor_angles_rad, dtype=float)
    names = tuple(names) if names is not None else tuple(f"s{i}" for i in range(th.size))
    if not (len(times) == len(angles) == th.size == len(names)):
        raise SignalError(f"got {len(times)} time arrays, {len(angles)} angle arrays, "
                          f"{th.size} sensor angles and {len(names)} names; they must match")
    if not radius_m > 0:
        raise LayoutError(f"encoder radius must be > 0 m, got {radius_m}")
    notes: list[str] = []
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", IllConditionedLayoutWarning)
        cond = check_layout(th, names)
    for w in caught:
        notes.append(str(w.message))
        warnings.warn(w.message, IllConditionedLayoutWarning, stacklevel=2)
    ts = [np.asarray(t, dtype=float) for t in times]
    for t, a, n in zip(ts, angles, names):
        if np.shape(a) != t.shape:
            raise SignalError(f"sensor '{n}': {t.size} times but {np.size(a)} angles")
        if t.size < 4:
            raise SignalError(f"sensor '{n}': only {t.size} edges; record longer")
    tc = common_time_base(ts, rate_hz)
    valid = np.ones(tc.size, dtype=bool)
    b = np.empty((th.size, tc.size))
    for k, (t, a, n) in enumerate(zip(ts, angles, names)):
        a = np.asarray(a, dtype=float)
        # Subtract the mean slope before interpolating: the spline then works on micro-radian
        # wiggles instead of hundreds of radians (same result, better rounding).
        slope = (a[-1] - a[0]) / (t[-1] - t[0])
        b[k] = resample_signal(t, a - slope * (t - t[0]), tc, method, f"sensor '{n}'")
        b[k] += slope * (tc - t[0])
        for g0, g1 in edge_gaps(t):
            valid &= ~((tc > g0) & (tc < g1))
    if not valid.all():
        notes.append(f"{int((~valid).sum())} of {tc.size} samples fall in edge gaps and are "
                     "flagged invalid")
    if not valid.any():
        raise SignalError("every common sample falls in an edge gap; the recording has no "
                          "usable stretch")
    # Each sensor's constant (revolution origin, θ_k) is removed; the mean position is set below.
    means = b[:, valid].mean(axis=1)
    b -= means[:, None]
    theta0, x, y = solve_linear(b, th, radius_m)
    resid = 0.0
    if th.size > 3:
        resid = float(np.sqrt(np.mean((b - linear_readings(theta0, x, y, th, radius_m))[:, valid]
                                      ** 2)))
    if exact:
        theta0, x, y = _exact_about_centre(b, valid, th, radius_m, centre_m)
    else:
        x = x - x[valid].mean() + centre_m[0]
        y = y - y[valid].mean() + centre_m[1]
    # θ0's origin: the least-squares combination of the sensors' own origins.
    theta0 = theta0 + (np.linalg.pinv(position_matrix(th)) @ means)[0]
    return Orbit(t=tc, theta0=theta0, x=x, y=y, valid=valid, sensors=names,
                 sensor_angles_rad=th, radius_m=float(radius_m), condition_number=cond,
                 exact=exact, residual_rms_rad=resid, warnings=notes)


def _exact_about_centre(b: np.ndarray, valid: np.ndarray, th: np.ndarray, radius_m: float,
                        centre_m: tuple[float, float]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Exact inversion of zero-mean readings ``b`` with the mean position pinned at ``centre_m``.

    The unknown per-sensor constants are chosen so that the exact solution has mean θ0 = 0 and
    mean (X, Y) = centre; the linear map P fixes them to first order, a few passes finish."""
    p = position_matrix(th)
    target = np.array([0.0, centre_m[0] / radius_m, centre_m[1] / radius_m])
    offsets = exact_readings(np.zeros(1), np.array([centre_m[0]]), np.array([centre_m[1]]),
                             th, radius_m)[:, 0]
    for _ in range(6):
        theta0, x, y, _ = solve_exact(b + offsets[:, None], th, radius_m)
        got = np.array([theta0[valid].mean(), x[valid].mean() / radius_m,
                        y[valid].mean() / radius_m])
        miss = got - target
        if np.max(np.abs(miss)) < 1e-15:
            break
        offsets = offsets - p @ miss
    return theta0, x, y

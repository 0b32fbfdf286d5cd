"""A fast, prescribed ("kinematic") shaft motion: speed profile with fluctuation, and an orbit made
of a static offset, runout, an ellipse, random vibration and a defect-like pulse train.

Everything is in the sensors' frame at the encoder plane (``orbitrig.sim.motion``). A feature fixed
to the shaft at ring angle β points along ``β − θ0`` (the convention of Eq. 14, see
``orbitrig.sim.sensor``).

* **speed**: piecewise-linear profile ω_p(t) (rad/s) plus a fluctuation
  ``ω_ref·Σ_i a sin(2π f_i t + φ_i)`` of four seeded sinusoids in ``fluctuation_band_hz`` whose
  RMS is ``speed_fluctuation·ω_ref`` (ω_ref = the profile's highest speed). θ0 is the exact
  integral (closed form), so θ0 and ω are exact at every sample.
* **orbit**: ``offset`` (static, m) + runout (a circle once per revolution, radius ``runout_m``,
  turning with the shaft) + an ellipse (semi-axes ``ellipse_major_m``/``ellipse_minor_m``, major
  axis at ``ellipse_deg``, at ``ellipse_order`` per revolution) + random vibration (a damped
  oscillator at ``vibration_hz`` with quality factor ``vibration_q`` driven by white noise, RMS
  ``vibration_rms_m`` per axis, sampled exactly) + the defect pulse train.
* **defect pulse train**: a localised defect on a bearing ring displaces the shaft towards the
  defect each time a rolling element passes it (paper section 2.5, Fig. 21: a rectangular
  shape): ``order`` pulses per revolution (``orbitrig.fpga.rig.Bearing.fault_order(ring)`` ×
  (1 − slip)), each lasting the ``duty`` fraction of the element spacing with smooth (C¹) entry
  and exit ramps, in the defect direction (fixed, or turning with the shaft for a defect on the
  rotating ring). Amplitude and duty come from the defect size by :func:`defect_pulse`; a
  growing defect (:class:`DefectGrowth`) changes them sample by sample as its size grows
  linearly from the run's start, its ramps in proportion to the duty.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field

import numba
import numpy as np
import scipy.linalg

from orbitrig.fpga.rig import Bearing
from orbitrig.sim.errors import ModelError
from orbitrig.sim.hashed_noise import hashed_normal, normal_table
from orbitrig.sim.motion import Motion

#: defaults of the kinematic orbit (assumptions sized on the paper: a healthy orbit of about
#: 1 µm, Fig. 20; see docs/reference/scenario-file.md)
DEFAULT_DT_S = 1e-4
DEFAULT_LOAD_SHARE = 0.05
DEFAULT_EDGE = 0.15
PROFILES = ("rectangular", "smooth_entry", "smooth_exit")


def defect_pulse(bearing: Bearing, ring: str, width_m: float, depth_m: float,
                 load_share: float = DEFAULT_LOAD_SHARE) -> tuple[float, float]:
    """(amplitude m, duty) of the shaft pulse for a defect of ``width_m`` × ``depth_m``.

    The element drops into the defect by the sagitta of its circle over the defect width,
    ``r − sqrt(r² − (w/2)²)``, at most ``depth_m``; the shaft follows by ``load_share`` of that
    (the other loaded elements carry the rest). ``load_share`` = 0.05 makes the paper's largest
    defect (6 mm, 200 µm deep) give a 10 µm pulse, ten times the 1 µm healthy orbit of section
    4.8 (Fig. 20). The duty is the defect's share of the element spacing on that raceway:
    ``N·w / (2π·r_race)``."""
    if width_m <= 0 or depth_m <= 0:
        raise ModelError("defect: width_m and depth_m must be > 0")
    r, per_width = pulse_geometry(bearing, ring)
    amp, duty = _pulse_of_size(width_m, depth_m, r, per_width, load_share)
    return float(amp), float(duty)


def pulse_geometry(bearing: Bearing, ring: str) -> tuple[float, float]:
    """(element radius m, duty per metre of defect width) of a defect on ``ring``: what
    :func:`defect_pulse` needs of the bearing."""
    r = 0.5 * bearing.element_diameter_m
    cos_a = math.cos(math.radians(bearing.contact_angle_deg))
    sign = -1.0 if ring == "inner" else 1.0
    r_race = 0.5 * (bearing.pitch_diameter_m + sign * bearing.element_diameter_m * cos_a)
    return r, bearing.n_elements / (2 * math.pi * r_race)


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _pulse_of_size(width_m, depth_m, r, per_width, load_share):
    """(amplitude m, duty) of a defect's pulse from its size (:func:`defect_pulse`)."""
    half = min(0.5 * width_m, r)
    drop = min(depth_m, r - math.sqrt(r * r - half * half))
    return load_share * drop, min(max(per_width * width_m, 0.01), 0.9)


@dataclass(frozen=True)
class DefectGrowth:
    """A defect growing linearly from the run's start: width ``width_m + width_rate·t`` and
    depth ``depth_m + depth_rate·t`` (m, rates in m/s); the pulse follows its size through
    :func:`defect_pulse` (``element_radius_m``, ``duty_per_width``, ``load_share``), scaled by
    ``amplitude_scale`` and ``duty_scale`` (1 unless ``[motion] defect_amplitude_m`` or
    ``defect_duty`` set the pulse at the start)."""

    width_m: float
    depth_m: float
    width_rate: float
    depth_rate: float
    element_radius_m: float
    duty_per_width: float
    load_share: float
    amplitude_scale: float = 1.0
    duty_scale: float = 1.0

    def __post_init__(self) -> None:
        if self.width_rate < 0 or self.depth_rate < 0:
            raise ModelError("defect growth: the rates must be >= 0 (a defect does not heal)")

    def size(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Width and depth (m) at times ``t`` (s since the run's start)."""
        t = np.asarray(t, dtype=np.float64)
        return self.width_m + self.width_rate * t, self.depth_m + self.depth_rate * t

    def pulse(self, t: float) -> tuple[float, float]:
        """(amplitude m, duty) of the pulse at time ``t`` (s)."""
        w, d = self.width_m + self.width_rate * t, self.depth_m + self.depth_rate * t
        amp, duty = _pulse_of_size(w, d, self.element_radius_m, self.duty_per_width,
                                   self.load_share)
        return float(amp * self.amplitude_scale), float(min(duty * self.duty_scale, 0.9))


@dataclass(frozen=True)
class DefectTrain:
    """The defect's pulse train: ``order`` pulses per revolution of amplitude ``amplitude_m``
    towards ``angle_rad`` (turning with the shaft when ``rotating``)."""

    order: float
    amplitude_m: float
    duty: float
    entry: float           # entry ramp, fraction of the element spacing
    exit: float            # exit ramp
    angle_rad: float
    rotating: bool = False
    phase: float = 0.0     # fraction of a period at θ0 = 0
    growth: DefectGrowth | None = None   # amplitude, duty and ramps follow the defect's size

    def __post_init__(self) -> None:
        if not self.order > 0 or self.amplitude_m < 0:
            raise ModelError("defect: order must be > 0 and the amplitude >= 0")
        if not 0 < self.duty < 1 or self.entry < 0 or self.exit < 0 or \
                self.entry + self.exit > self.duty + 1e-12:
            raise ModelError("defect: need 0 < duty < 1 and entry + exit ramps <= duty")

    def shape(self, theta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Pulse level p (0..1) and dp/dθ0 at shaft angles θ0."""
        s = self.order * theta / (2 * np.pi) + self.phase
        s = s - np.floor(s)
        p = np.zeros_like(s)
        dp = np.zeros_like(s)
        e1, e2, d = self.entry, self.exit, self.duty
        if e1 > 0:
            sel = s < e1
            x = s[sel] / e1
            p[sel] = x * x * (3 - 2 * x)
            dp[sel] = 6 * x * (1 - x) / e1
        flat = (s >= e1) & (s < d - e2)
        p[flat] = 1.0
        if e2 > 0:
            sel = (s >= d - e2) & (s < d)
            x = (d - s[sel]) / e2
            p[sel] = x * x * (3 - 2 * x)
            dp[sel] = -6 * x * (1 - x) / e2
        return p, dp * self.order / (2 * np.pi)


@dataclass(frozen=True)
class KinematicParams:
    """Everything the kinematic motion needs (SI units, angles in rad)."""

    speed_t_s: tuple[float, ...] = (0.0,)
    speed_rad_s: tuple[float, ...] = (500 * math.pi / 30,)
    speed_fluctuation: float = 0.0
    fluctuation_band_hz: tuple[float, float] = (0.2, 3.0)
    dt_s: float = DEFAULT_DT_S
    offset_x_m: float = 0.0
    offset_y_m: float = 0.0
    runout_m: float = 0.0
    runout_rad: float = 0.0
    ellipse_major_m: float = 0.0
    ellipse_minor_m: float = 0.0
    ellipse_rad: float = 0.0
    ellipse_order: float = 1.0
    ellipse_phase_rad: float = 0.0
    vibration_rms_m: float = 0.0
    vibration_hz: float = 120.0
    vibration_q: float = 5.0
    defect: DefectTrain | None = None
    cage_order: float | None = None
    seed: int = 0

    def __post_init__(self) -> None:
        if len(self.speed_t_s) != len(self.speed_rad_s) or not self.speed_t_s:
            raise ModelError("speed profile: as many times as speeds, at least one point")
        if any(b <= a for a, b in zip(self.speed_t_s, self.speed_t_s[1:])) or \
                self.speed_t_s[0] < 0:
            raise ModelError("speed profile: times must start at >= 0 and increase")
        if any(w < 0 for w in self.speed_rad_s):
            raise ModelError("speed profile: speeds must be >= 0 (the shaft turns forwards)")
        if not 0 <= self.speed_fluctuation < 0.2:
            raise ModelError("speed_fluctuation must be 0..0.2 (a fraction of the speed)")
        lo, hi = self.fluctuation_band_hz
        if not 0 < lo <= hi:
            raise ModelError("fluctuation_band_hz: need 0 < low <= high")
        if not 0 < self.dt_s <= 1e-3:
            raise ModelError(f"motion dt_s {self.dt_s} must be in (0, 1e-3] s")
        if self.vibration_rms_m < 0 or not self.vibration_hz > 0 or not self.vibration_q > 0.5:
            raise ModelError("vibration: rms >= 0, vibration_hz > 0 and vibration_q > 0.5 needed")
        if self.vibration_hz * self.dt_s > 0.1:
            raise ModelError(f"vibration_hz {self.vibration_hz} needs dt_s <= "
                             f"{0.1 / self.vibration_hz:.3g} s (10 samples per period)")

    @property
    def max_speed_rad_s(self) -> float:
        """An upper bound of ω (rad/s)."""
        w = max(self.speed_rad_s)
        return w * (1 + 4 * math.sqrt(2) * self.speed_fluctuation)


class ResonantNoise:
    """A damped oscillator driven by white noise, sampled exactly on the grid k·dt: position
    (RMS ``rms``) and velocity. Generated in order (state carried), identical whatever the
    requests; ``window(k0, k1)`` returns samples k0..k1−1.

    Samples live in one buffer with room to grow: new samples are written after the kept ones
    and ``release`` only moves the start, so a step costs no concatenation; a full buffer is
    replaced by a new one (a view returned earlier is never written to)."""

    def __init__(self, freq_hz: float, q: float, rms: float, dt: float, seed: int) -> None:
        self.A, self.L, L0 = _discretise(float(freq_hz), float(q), float(rms), float(dt))
        self.dt = dt
        self.seed = int(seed) & 0x7FFFFFFFFFFFFFFF
        self._normals = normal_table()
        z = np.array([hashed_normal(self.seed, (1 << 62) + k, self._normals) for k in range(2)])
        self._state = L0 @ z if rms > 0 else np.zeros(2)   # stationary from the start
        self._next = 0
        self._buf = np.empty((2, 0))     # rows: position, velocity
        self._off = 0                    # buffer column of sample _k0
        self._end = 0                    # buffer column of sample _next
        self._k0 = 0
        self.rms = rms

    def window(self, k0: int, k1: int) -> tuple[np.ndarray, np.ndarray]:
        """Position and velocity at grid indices [k0, k1) (k0 >= the oldest kept index)."""
        if k0 < self._k0:
            raise ModelError(f"resonant noise: samples before {self._k0} were released")
        if k1 > self._next:
            need = k1 - self._next
            if self._end + need > self._buf.shape[1]:
                kept = self._end - self._off
                buf = np.empty((2, max(2 * (kept + need), 1024)))
                buf[:, :kept] = self._buf[:, self._off:self._end]
                self._buf, self._off, self._end = buf, 0, kept
            _oscillate(self._next, need, self._state, self.A, self.L, self.seed, self._normals,
                       self._buf, self._end)
            self._end += need
            self._next = k1
        a, b = self._off + k0 - self._k0, self._off + k1 - self._k0
        return self._buf[0, a:b], self._buf[1, a:b]

    def release(self, k: int) -> None:
        """Forget samples before index k."""
        if k > self._k0:
            cut = min(k, self._next) - self._k0
            self._off += cut
            self._k0 += cut


@functools.lru_cache(maxsize=64)
def _discretise(freq_hz: float, q: float, rms: float, dt: float
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Exact one-step transition A, noise factor L and stationary factor L0 of a damped
    oscillator (quality factor q) driven by white noise, position RMS ``rms`` (Van Loan)."""
    w = 2 * math.pi * freq_hz
    zeta = 1.0 / (2 * q)
    F = np.array([[0.0, 1.0], [-w * w, -2 * zeta * w]])
    sig2 = 4 * zeta * w ** 3 * rms * rms          # stationary var(position) = rms²
    M = np.zeros((4, 4))
    M[:2, :2] = -F
    M[:2, 2:] = np.array([[0.0, 0.0], [0.0, sig2]])
    M[2:, 2:] = F.T
    E = scipy.linalg.expm(M * dt)
    A = np.ascontiguousarray(E[2:, 2:].T)
    Q = A @ E[:2, 2:]
    Q = 0.5 * (Q + Q.T)
    P = scipy.linalg.solve_discrete_lyapunov(A, Q)
    L = np.ascontiguousarray(np.linalg.cholesky(Q + 1e-30 * np.eye(2)))
    L0 = np.linalg.cholesky(P + 1e-30 * np.eye(2))
    for arr in (A, L, L0):
        arr.flags.writeable = False
    return A, L, L0


@numba.njit(cache=True, nogil=True)
def _oscillate(k0, n, state, A, L, seed, normals, buf, at):
    """Samples k0 .. k0+n−1 of the oscillator into buf[:, at:at+n] (position, velocity), from
    ``state`` (updated in place)."""
    p, v = state[0], state[1]
    a00, a01, a10, a11 = A[0, 0], A[0, 1], A[1, 0], A[1, 1]
    l00, l10, l11 = L[0, 0], L[1, 0], L[1, 1]
    for k in range(n):
        buf[0, at + k] = p
        buf[1, at + k] = v
        z0 = hashed_normal(seed, 2 * (k0 + k), normals)
        z1 = hashed_normal(seed, 2 * (k0 + k) + 1, normals)
        p, v = (a00 * p + a01 * v + l00 * z0,
                a10 * p + a11 * v + l10 * z0 + l11 * z1)
    state[0] = p
    state[1] = v


@dataclass
class KinematicMotion:
    """The kinematic :class:`orbitrig.sim.motion.MotionSource`: samples at k·dt_s, chunk by
    chunk."""

    params: KinematicParams
    fault_order: float | None = None
    _next: int = 0
    _fluct: tuple = field(default=(), repr=False)

    def __post_init__(self) -> None:
        p = self.params
        self.fault_order = p.defect.order if p.defect is not None else None
        self.cage_order = p.cage_order
        rng = np.random.default_rng([int(p.seed) & 0xFFFFFFFF, 0x464C5543])   # "FLUC"
        lo, hi = p.fluctuation_band_hz
        f = np.exp(rng.uniform(math.log(lo), math.log(hi), 4))
        ph = rng.uniform(0, 2 * np.pi, 4)
        a = p.speed_fluctuation * math.sqrt(2 / 4)
        self._fluct = (f, ph, a, max(p.speed_rad_s))
        # sin/cos of 2π·f·dt·j for j < _BLOCK: sinusoids of the absolute sample index by angle
        # addition (the value depends on the index only, not on the chunking)
        j = np.arange(_BLOCK, dtype=np.float64)
        arg = 2 * np.pi * f[:, None] * p.dt_s * j[None, :]
        self._ftab_c = np.ascontiguousarray(np.cos(arg))
        self._ftab_s = np.ascontiguousarray(np.sin(arg))
        t = np.asarray(p.speed_t_s, dtype=np.float64)
        w = np.asarray(p.speed_rad_s, dtype=np.float64)
        if t[0] > 0:
            t = np.concatenate(([0.0], t))
            w = np.concatenate(([w[0]], w))
        self._kt, self._kw = t, w
        self._kcum = np.concatenate(([0.0], np.cumsum(0.5 * (w[1:] + w[:-1]) * np.diff(t))))
        seed = int(p.seed) & 0xFFFFFFFF
        self._vib = [ResonantNoise(p.vibration_hz, p.vibration_q, p.vibration_rms_m, p.dt_s,
                                   (seed << 8) + axis) for axis in (1, 2)] \
            if p.vibration_rms_m > 0 else None

    @property
    def dt(self) -> float:
        """Sample step (s)."""
        return self.params.dt_s

    def angle(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """θ0 (rad) and ω (rad/s) at times t (s), exact."""
        t = np.asarray(t, dtype=np.float64)
        kt, kw, kc = self._kt, self._kw, self._kcum
        k = np.clip(np.searchsorted(kt, t, side="right") - 1, 0, kt.size - 1)
        tau = t - kt[k]
        slope = np.zeros_like(tau)
        inside = k < kt.size - 1
        ki = k[inside]
        slope[inside] = (kw[ki + 1] - kw[ki]) / (kt[ki + 1] - kt[ki])
        theta = kc[k] + kw[k] * tau + 0.5 * slope * tau * tau
        omega = kw[k] + slope * tau
        f, ph, a, wref = self._fluct
        if a > 0:
            for fi, pi in zip(f, ph):
                arg = 2 * np.pi * fi * t + pi
                theta = theta + wref * a * (math.cos(pi) - np.cos(arg)) / (2 * np.pi * fi)
                omega = omega + wref * a * np.sin(arg)
        return theta, omega

    def samples(self, k0: int, k1: int) -> Motion:
        """The motion at grid indices [k0, k1)."""
        p = self.params
        n = k1 - k0
        if self._vib is not None:
            px, pvx = self._vib[0].window(k0, k1)
            py, pvy = self._vib[1].window(k0, k1)
            for v in self._vib:
                v.release(k0)
        else:
            px = pvx = py = pvy = np.zeros(n)
        d = p.defect
        dpar = np.zeros(18)
        if d is not None and (d.amplitude_m > 0 or d.growth is not None):
            dpar[:9] = (1.0, d.order, d.amplitude_m, d.duty, d.entry, d.exit, d.angle_rad,
                        1.0 if d.rotating else 0.0, d.phase)
            g = d.growth
            if g is not None:
                dpar[9:] = (1.0, g.width_m, g.width_rate, g.depth_m, g.depth_rate,
                            g.element_radius_m, g.duty_per_width, g.load_share * g.amplitude_scale,
                            g.duty_scale)
        f, ph, a, wref = self._fluct
        geo = np.array([p.offset_x_m, p.offset_y_m, p.runout_m, p.runout_rad,
                        p.ellipse_major_m, p.ellipse_minor_m, p.ellipse_rad, p.ellipse_order,
                        p.ellipse_phase_rad])
        th, om, x, vx, y, vy = _kinematic(k0, n, p.dt_s, self._kt, self._kw, self._kcum,
                                          f, ph, a * wref, self._ftab_c, self._ftab_s, geo,
                                          dpar, px, pvx, py, pvy)
        t = np.arange(k0, k1, dtype=np.float64) * p.dt_s
        return Motion(t, th, x, y, om, {"vx": vx, "vy": vy, "k0": k0})

    def advance(self, t_end: float) -> Motion:
        """Samples from the end of the previous chunk (shared) up to at least ``t_end`` (s)."""
        k1 = max(int(math.ceil(t_end / self.params.dt_s)) + 1, self._next + 1)
        k0 = max(self._next - 1, 0)
        self._next = k1
        return self.samples(k0, k1)


_BLOCK = 1024


_TWO_PI_HI = 6.28318530717958623200      # 2π split in two doubles (Cody–Waite reduction)
_TWO_PI_LO = 2.44929359829470635445e-16


@numba.njit(cache=True, nogil=True, error_model="numpy", inline="always")
def _reduce(a):
    """a − 2πk in [−π, π], accurate for the large angles of long runs."""
    k = math.floor(a * (1.0 / _TWO_PI_HI) + 0.5)
    return (a - k * _TWO_PI_HI) - k * _TWO_PI_LO


@numba.njit(cache=True, nogil=True, error_model="numpy", inline="always")
def _smooth(x):
    return x * x * (3.0 - 2.0 * x), 6.0 * x * (1.0 - x)


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _kinematic(k0, n, dt, kt, kw, kc, ff, fph, famp, ftc, fts, geo, dp, px, pvx, py, pvy):
    """Fused evaluation of the kinematic motion at samples k0 .. k0+n−1 (see the module
    docstring): θ0, ω, X, vX, Y, vY."""
    th = np.empty(n)
    om = np.empty(n)
    x = np.empty(n)
    vx = np.empty(n)
    y = np.empty(n)
    vy = np.empty(n)
    ox, oy, rr, rb, ea, eb, eg, eo, eph = (geo[0], geo[1], geo[2], geo[3], geo[4], geo[5],
                                           geo[6], geo[7], geo[8])
    crb, srb = math.cos(rb), math.sin(rb)
    ceg, seg = math.cos(eg), math.sin(eg)
    nf = ff.size
    cph = np.cos(fph)
    inv_w = 1.0 / (2 * math.pi * ff)
    cdang, sdang = math.cos(dp[6]), math.sin(dp[6])
    cp, sp = math.cos(eph), math.sin(eph)
    seg_k = 0
    nk = kt.size
    blk = -1
    cA = np.empty(nf)
    sA = np.empty(nf)
    for j in range(n):
        k = k0 + j
        t = k * dt
        while seg_k + 1 < nk and kt[seg_k + 1] <= t:
            seg_k += 1
        tau = t - kt[seg_k]
        slope = (kw[seg_k + 1] - kw[seg_k]) / (kt[seg_k + 1] - kt[seg_k]) if seg_k + 1 < nk else 0.0
        a = kc[seg_k] + kw[seg_k] * tau + 0.5 * slope * tau * tau
        w = kw[seg_k] + slope * tau
        if famp != 0.0:
            b = k // _BLOCK
            if b != blk:
                blk = b
                for i in range(nf):
                    base = 2 * math.pi * ff[i] * dt * (b * _BLOCK) + fph[i]
                    cA[i] = math.cos(base)
                    sA[i] = math.sin(base)
            jl = k - b * _BLOCK
            for i in range(nf):
                c = cA[i] * ftc[i, jl] - sA[i] * fts[i, jl]
                s = sA[i] * ftc[i, jl] + cA[i] * fts[i, jl]
                a += famp * (cph[i] - c) * inv_w[i]
                w += famp * s
        th[j] = a
        om[j] = w
        ar = _reduce(a)
        ct, st = math.cos(ar), math.sin(ar)
        X, Y, dX, dY = ox + px[j], oy + py[j], pvx[j], pvy[j]
        if rr != 0.0:
            ca = crb * ct + srb * st          # cos(β − θ0)
            sa = srb * ct - crb * st          # sin(β − θ0)
            X += rr * ca
            Y += rr * sa
            dX += rr * sa * w
            dY -= rr * ca * w
        if ea != 0.0 or eb != 0.0:
            if eo == 1.0:
                cps = ct * cp - st * sp
                sps = st * cp + ct * sp
            else:
                cps = math.cos(eo * a + eph)
                sps = math.sin(eo * a + eph)
            u, v = ea * cps, -eb * sps
            du, dv = -ea * sps * eo * w, -eb * cps * eo * w
            X += u * ceg - v * seg
            Y += u * seg + v * ceg
            dX += du * ceg - dv * seg
            dY += du * seg + dv * ceg
        if dp[0] != 0.0:
            order, amp, duty, e1, e2, dang = dp[1], dp[2], dp[3], dp[4], dp[5], dp[6]
            if dp[9] != 0.0:
                # a growing defect: the pulse of its size now, the ramps in proportion
                amp, duty = _pulse_of_size(dp[10] + dp[11] * t, dp[12] + dp[13] * t, dp[14],
                                           dp[15], dp[16])
                duty = min(duty * dp[17], 0.9)
                e1 = e1 * duty / dp[3]
                e2 = e2 * duty / dp[3]
            sph = order * a / (2 * math.pi) + dp[8]
            sph -= math.floor(sph)
            lev = 0.0
            dlev = 0.0
            if sph < duty:
                if e1 > 0.0 and sph < e1:
                    lev, dl = _smooth(sph / e1)
                    dlev = dl / e1
                elif e2 > 0.0 and sph >= duty - e2:
                    lev, dl = _smooth((duty - sph) / e2)
                    dlev = -dl / e2
                else:
                    lev = 1.0
            dlev *= order / (2 * math.pi)
            if dp[7] != 0.0:
                ang = dang - a
                ca, sa = math.cos(ang), math.sin(ang)
                X += amp * lev * ca
                Y += amp * lev * sa
                dX += amp * (dlev * ca + lev * sa) * w
                dY += amp * (dlev * sa - lev * ca) * w
            else:
                ca, sa = cdang, sdang
                X += amp * lev * ca
                Y += amp * lev * sa
                dX += amp * dlev * w * ca
                dY += amp * dlev * w * sa
        x[j] = X
        y[j] = Y
        vx[j] = dX
        vy[j] = dY
    return th, om, x, vx, y, vy

"""Angle sensor k at θ_k reading the encoder ring: exact geometry, signature, interpolation
error and noise; the exact times its quadrature output changes are found by the kernels of
:mod:`orbitrig.sim.crossing_kernels`, as described here.

**Geometry (Eq. 10–11, exact).** The shaft centre is at (X, Y) in the sensors' frame; the ring's
magnetic centre adds the ring eccentricity, which turns with the shaft. With
``x̃ = X cos θ_k + Y sin θ_k`` and ``ỹ = Y cos θ_k − X sin θ_k`` the sensor sits at
``θ_k* = θ_k − atan2(ỹ, R − x̃)`` seen from the ring centre (Eq. 11, no small-angle step), and it
faces the ring's material angle ``α_k = θ0 + θ_k*`` — the sign convention of Eq. 14, which gives
``m_k − θ_k ≈ θ0 + (X sin θ_k − Y cos θ_k)/R`` (rows ``[1, sin θ_k, −cos θ_k]`` of P in Eq. 15).
With that convention a point fixed to the ring is at the frame angle ``α − θ0``: a once-per-
revolution feature at ring angle β (eccentricity, runout) points along ``β − θ0``.

**Reading.** ``m_k = α_k + S_k(α_k) + n_k(t)`` (rad), where ``S_k(α) = σ(α) + ε_k(α + σ(α))``
holds the ring's field-angle error σ (``orbitrig.sim.encoder``) and the sensor's own interpolation
error ε_k: the sensing element gives ``sin = (1+g)·sin(ψ+φ) + o_s`` and ``cos = cos ψ + o_c`` of the
electrical angle ``ψ = n_s·P·(α + σ)`` (``n_s`` sensing periods per pole pair, 2 for AMR), and
``ε = (atan2(sin, cos) − ψ)/(n_s·P)`` is periodic in the pole pitch. ``S_k`` is tabulated over
one revolution (512 nodes per pole, values and exact derivatives) and evaluated by cubic Hermite
interpolation (error < 1e-12 rad, checked by the tests). ``n_k`` is the reading noise: Gaussian
knots every ``1/(2·noise_bandwidth_hz)`` (at most), linear in between, drawn from
:mod:`orbitrig.sim.hashed_noise`.

**Crossing times.** The motion is the cubic Hermite interpolant of its samples (θ0 with ω, X and
Y with their velocities), so the reading is a continuous function of time. The tracker walks a
time grid (the motion grid, subdivided when the speed or the noise bandwidth needs it), and for
every switching level of the interpolator (``orbitrig.sim.icmq_model``) between two grid points it
finds the crossing time by safeguarded Newton iterations on that continuous reading (start: the
cubic through the grid values and slopes; stop below 1e-12 s). The grid only brackets: crossings are
exact as long as the reading does not rise past a switching level *and* fall back past the
hysteresis level within one grid step.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from orbitrig.sim.encoder import Ring
from orbitrig.sim.errors import ModelError
from orbitrig.sim.hermite_kernels import table_at_many
from orbitrig.sim.icmq_model import Interpolator

TABLE_NODES_PER_POLE = 512


@dataclass(frozen=True)
class SensorErrors:
    """Imperfections of one sensor's sin/cos (fractions of the amplitude, degrees) and noise."""

    offset_sin: float = 0.0
    offset_cos: float = 0.0
    gain_mismatch: float = 0.0
    phase_mismatch_deg: float = 0.0
    noise_rad: float = 0.0                 # RMS of the reading noise (rad of shaft angle)
    noise_bandwidth_hz: float = 5000.0     # noise knots at least every 1/(2·bandwidth)

    def __post_init__(self) -> None:
        for name in ("offset_sin", "offset_cos", "gain_mismatch"):
            if abs(getattr(self, name)) >= 0.2:
                raise ModelError(f"sensor: |{name}| must be < 0.2 of the signal amplitude")
        if abs(self.phase_mismatch_deg) >= 10:
            raise ModelError("sensor: |phase_mismatch_deg| must be < 10")
        if self.noise_rad < 0 or not self.noise_bandwidth_hz > 0:
            raise ModelError("sensor: noise_rad >= 0 and noise_bandwidth_hz > 0 required")


@dataclass
class AngleSensor:
    """One angle sensor (AMR + iC-MQ) at ``angle_rad`` around the ring.

    ``channel``/``b_channel``/``z_channel``: FPGA inputs wired to A, B and the index (−1: not
    wired). ``noise_seed`` seeds the reading noise (and the sampling phase)."""

    name: str
    angle_rad: float
    ring: Ring
    interpolator: Interpolator
    errors: SensorErrors = field(default_factory=SensorErrors)
    channel: int = 0
    b_channel: int = -1
    z_channel: int = -1
    noise_seed: int = 0

    def __post_init__(self) -> None:
        p = self.ring.pole_pairs
        self.K = self.interpolator.counts_per_rad(p)
        self.states_per_rev = self.interpolator.states_per_rev(p)
        self.h = self.interpolator.hysteresis_states
        self._build_table()
        rng = np.random.default_rng([self.noise_seed & 0xFFFFFFFF, 0x53414D50])   # "SAMP"
        self.sample_phase_s = float(rng.uniform(0, 1.0 / self.interpolator.sample_rate_hz))

    # -- the static reading ------------------------------------------------------------------
    def interpolation_error(self, beta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """ε_k and dε_k/dβ at field angles β (rad of shaft): the sin/cos imperfections."""
        e = self.errors
        k = self.interpolator.sensing_periods * self.ring.pole_pairs
        psi = k * np.asarray(beta, dtype=np.float64)
        ph = math.radians(e.phase_mismatch_deg)
        s = (1 + e.gain_mismatch) * np.sin(psi + ph) + e.offset_sin
        c = np.cos(psi) + e.offset_cos
        ds = (1 + e.gain_mismatch) * np.cos(psi + ph)
        dc = -np.sin(psi)
        err = np.angle(np.exp(1j * (np.arctan2(s, c) - psi)))   # wrapped to (−π, π]
        dpsi_m = (c * ds - s * dc) / (s * s + c * c)
        return err / k, dpsi_m - 1.0

    def static_error(self, alpha: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """S_k(α) = σ(α) + ε_k(α + σ(α)) and its derivative, computed directly (no table)."""
        sig, dsig = self.ring.field_error(alpha)
        eps, deps = self.interpolation_error(np.asarray(alpha) + sig)
        return sig + eps, dsig + deps * (1 + dsig)

    def _build_table(self) -> None:
        n = TABLE_NODES_PER_POLE * self.ring.n_poles
        a = np.arange(n + 1) * (2 * np.pi / n)
        v, d = self.static_error(a)
        v[-1], d[-1] = v[0], d[0]
        if np.min(1 + d) < 0.2:
            raise ModelError(f"sensor '{self.name}': the ring signature and interpolation errors "
                             "are so large that the reading is not monotonic in the shaft angle; "
                             "reduce signature_rms_rad / distortion_rad / the sin-cos errors")
        self.table_v = np.ascontiguousarray(v)
        self.table_d = np.ascontiguousarray(d)
        self.table_inv_h = n / (2 * np.pi)
        # |S''| bound (with margin) for the tracker's Newton stopping rule
        self.s2max = 2.0 * float(np.max(np.abs(np.diff(d)))) * self.table_inv_h

    def table_error(self, alpha: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """S_k(α) and S_k'(α) as the tracker evaluates them (from the table)."""
        a = np.ascontiguousarray(np.asarray(alpha, dtype=np.float64).reshape(-1))
        v = np.empty_like(a)
        d = np.empty_like(a)
        table_at_many(a, self.table_v, self.table_d, self.table_inv_h, v, d)
        return v, d

    def geometry(self) -> np.ndarray:
        """Constants of :func:`orbitrig.sim.crossing_kernels.material_angles` for this sensor
        (float64[10]; all sensors on one ring share the eccentricity entries 4 and 5)."""
        r = self.ring
        return np.array([math.cos(self.angle_rad), math.sin(self.angle_rad), self.angle_rad,
                         r.radius_m, r.eccentricity_m, r.eccentricity_rad, self.K, 0.5 * self.h,
                         self.errors.noise_rad, 0.0], dtype=np.float64)

    def reading_static(self, theta0: np.ndarray, x: float = 0.0, y: float = 0.0
                       ) -> np.ndarray:
        """Noise-free reading m_k (rad) for shaft angles θ0 with the centre held at (x, y)."""
        th = np.asarray(theta0, dtype=np.float64)
        alpha = self.material_angle(th, x, y)
        return alpha + self.table_error(alpha)[0].reshape(alpha.shape)

    def material_angle(self, theta0: np.ndarray, x: np.ndarray | float, y: np.ndarray | float
                       ) -> np.ndarray:
        """α_k = θ0 + θ_k* (Eq. 11 exactly, ring eccentricity included) (rad)."""
        r = self.ring
        th = np.asarray(theta0, dtype=np.float64)
        X = x + r.eccentricity_m * np.cos(r.eccentricity_rad - th)
        Y = y + r.eccentricity_m * np.sin(r.eccentricity_rad - th)
        ck, sk = math.cos(self.angle_rad), math.sin(self.angle_rad)
        xt = X * ck + Y * sk
        yt = Y * ck - X * sk
        return th + self.angle_rad - np.arctan2(yt, r.radius_m - xt)

    # -- truth -------------------------------------------------------------------------------
    def first_state(self, c0: float) -> int:
        """Output state at arm for a count ``c0`` at t = 0."""
        return int(math.floor(c0))

    def signature(self, q0: int, edge_mode: str = "both") -> np.ndarray:
        """Truth signature of the captured channel A (rad per edge of one revolution).

        Entry i belongs to the recorded edges n ≡ i (mod edges per revolution), n = 0 being the
        first edge captured after arm (from state ``q0``): the true angle θ0 + θ_k at which that
        edge happens with the shaft centred and at rest, minus its nominal angle b/K (b: the
        interpolator boundary it crosses). Everything periodic is included: pitch errors,
        distortion, eccentricity, interpolation error and the constant hysteresis lag."""
        step = {"both": 2, "rising": 4, "falling": 4}[edge_mode]
        want = {"both": None, "rising": 0, "falling": 2}[edge_mode]
        b = q0 + 1
        while (b & 1) or (want is not None and (b & 3) != want):
            b += 1
        n_e = self.states_per_rev // step
        levels = b + step * np.arange(n_e, dtype=np.float64)
        target = levels + 0.5 * self.h
        return self._solve_signature(levels, target)

    def _solve_signature(self, levels: np.ndarray, target: np.ndarray) -> np.ndarray:
        # Newton on u = θ0 + θ_k for the centred shaft, from the nominal angle
        u = target / self.K
        r = self.ring
        ck, sk = math.cos(self.angle_rad), math.sin(self.angle_rad)
        for _ in range(60):
            th = u - self.angle_rad
            ang = r.eccentricity_rad - th
            X = r.eccentricity_m * np.cos(ang)
            Y = r.eccentricity_m * np.sin(ang)
            dX = r.eccentricity_m * np.sin(ang)          # d/dθ0
            dY = -r.eccentricity_m * np.cos(ang)
            xt, yt = X * ck + Y * sk, Y * ck - X * sk
            dxt, dyt = dX * ck + dY * sk, dY * ck - dX * sk
            den = r.radius_m - xt
            alpha = th + self.angle_rad - np.arctan2(yt, den)
            dalpha = 1.0 - (den * dyt + yt * dxt) / (den * den + yt * yt)
            s, ds = self.table_error(alpha)
            g = self.K * (alpha + s) - target
            step = g / (self.K * dalpha * (1 + ds))
            u = u - step
            if np.max(np.abs(step)) < 1e-15 * max(1.0, float(np.max(np.abs(u)))):
                break
        return u - levels / self.K

"""Accelerometers on the bearing housing, emulated from the shaft's motion and the defect.

An accelerometer with its sensing axis at frame angle θ_a reads, in g,

    a(t) = G·(Ẍ cos θ_a + Ÿ sin θ_a) / g₀               the shaft centre's acceleration, passed
                                                          to the housing with the gain G
         + Σ_k A_k · m_k · e^(−ζω_n τ_k) sin(ω_d τ_k)    the defect's shocks ringing the housing
                                                          resonance (τ_k: time since shock k)
         + n(t)                                          white noise, one draw per sample

and the ADC gives ``round(a / g_per_code)`` as a 16-bit code (clipped), sampled with the probes.

The housing term: Ẍ, Ÿ are the derivatives of the motion's velocities on its own grid (central
differences), interpolated linearly at the sample times, so nothing above the grid's Nyquist
frequency is made up; G = ``housing_gain`` (assumption 0.05: the housing, far heavier than the
shaft and bolted to the frame, moves by a few percent of the shaft centre's motion).

Shocks: a localised defect is struck ``fault_order`` times per shaft revolution (the scenario's
true order, slip included); shock k is at the k-th whole turn of the phase θ0·fault_order/2π.
Its ringing is that of one housing mode (``resonance_hz``, quality factor ``resonance_q``:
ζ = 1/(2Q), ω_d = ω_n√(1 − ζ²)); its size is ``shock_g`` times a per-shock factor (1 + 0.1·z_k,
z_k a hashed normal: no two impacts are alike). A defect on the rotating ring passes through the
load zone once a turn: its shocks are weighted by m_k = ½(1 + cos(θ0(t_k) + θ_d − θ_load)), the
load towards the accelerometer's axis; a defect on the stationary ring stays where it is
(m_k = 1). Shocks older than eight decay time constants are left out (their ringing is below
e⁻⁸ = 3·10⁻⁴ of its start). The values are assumptions (docs/explanation/physics.md): a
3.5 kHz housing mode, Q = 20, 0.5 g shocks, 0.02 g RMS noise, a housing gain of 0.05.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from orbitrig.sim.errors import ModelError
from orbitrig.sim.hashed_noise import normal_table

STANDARD_GRAVITY = 9.80665
DEFAULT_RESONANCE_HZ = 3500.0
DEFAULT_RESONANCE_Q = 20.0
DEFAULT_SHOCK_G = 0.5
DEFAULT_NOISE_G = 0.02
DEFAULT_HOUSING_GAIN = 0.05

_GOLDEN = np.uint64(0x9E3779B97F4A7C15)


def _mix(z: np.ndarray) -> np.ndarray:
    """splitmix64's finaliser on a uint64 array (numpy wraps the products, as intended)."""
    with np.errstate(over="ignore"):
        z = (z ^ (z >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
        z = (z ^ (z >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
        out: np.ndarray = z ^ (z >> np.uint64(31))
    return out


def hashed_normals_at(seed: int, index: np.ndarray) -> np.ndarray:
    """Standard normal values for (seed, index) from the shared table: the same whatever the
    chunking (the stream of :mod:`orbitrig.sim.hashed_noise`)."""
    table = normal_table()
    with np.errstate(over="ignore"):
        z = _mix(np.uint64(seed & 0x7FFFFFFFFFFFFFFF) * _GOLDEN
                 + np.asarray(index).astype(np.uint64))
    out: np.ndarray = table[(z & np.uint64(table.size - 1)).astype(np.int64)]
    return out


@dataclass
class AccelerometerModel:
    """One accelerometer: axis angle (rad), analog channel, scale (g per code) and its signal
    parts; ``fault_order`` None: healthy (no shocks); ``rotating_defect``: the defect turns with
    the shaft (load-zone modulation) at ``defect_rad`` from the shaft's angle origin."""

    name: str
    axis_rad: float
    channel: int
    g_per_code: float
    fault_order: float | None = None
    rotating_defect: bool = False
    defect_rad: float = 0.0
    resonance_hz: float = DEFAULT_RESONANCE_HZ
    resonance_q: float = DEFAULT_RESONANCE_Q
    shock_g: float = DEFAULT_SHOCK_G
    noise_g: float = DEFAULT_NOISE_G
    seed: int = 0
    housing_gain: float = DEFAULT_HOUSING_GAIN

    def __post_init__(self) -> None:
        if not self.g_per_code > 0:
            raise ModelError(f"accelerometer '{self.name}': g_per_code must be > 0")
        if not self.resonance_hz > 0 or not self.resonance_q > 0.5:
            raise ModelError(f"accelerometer '{self.name}': resonance_hz > 0 and resonance_q > "
                             "0.5 needed")
        if self.shock_g < 0 or self.noise_g < 0 or self.housing_gain < 0:
            raise ModelError(f"accelerometer '{self.name}': shock_g, noise_g and housing_gain "
                             "must be >= 0")
        if self.fault_order is not None and not self.fault_order > 0:
            raise ModelError(f"accelerometer '{self.name}': fault order must be > 0")
        zeta = 1.0 / (2.0 * self.resonance_q)
        wn = 2 * math.pi * self.resonance_hz
        self._decay = zeta * wn
        self._wd = wn * math.sqrt(1 - zeta * zeta)
        self._memory_s = 8.0 / self._decay

    def acceleration_g(self, t: np.ndarray, g0: int, dt: float, th: np.ndarray, om: np.ndarray,
                       x: np.ndarray, vx: np.ndarray, y: np.ndarray, vy: np.ndarray,
                       index: np.ndarray) -> np.ndarray:
        """a(t) in g at times ``t`` (s) from the motion window (samples g0.. on the grid dt s:
        θ0 rad, ω rad/s, X m, vX m/s, Y m, vY m/s), which must cover them; ``index``: the
        samples' noise indices (their capture cycles)."""
        u = t / dt - g0
        i = np.clip(np.floor(u).astype(np.int64), 0, th.size - 2)
        f = u - i
        j = i + 1
        # the Hermite interpolant's value (angle) and second derivative (acceleration)
        f2, f3 = f * f, f * f * f
        theta = ((2 * f3 - 3 * f2 + 1) * th[i] + (f3 - 2 * f2 + f) * dt * om[i]
                 + (-2 * f3 + 3 * f2) * th[j] + (f3 - f2) * dt * om[j])
        omega = om[i] + (om[j] - om[i]) * f
        a = np.zeros_like(t)
        if self.housing_gain > 0:
            v = vx * math.cos(self.axis_rad) + vy * math.sin(self.axis_rad)
            # central differences at the interval's two nodes (the emulator's windows hold a
            # node each side of a step's samples, so a sample's value does not depend on the cut)
            last = th.size - 1
            ai = (v[j] - v[np.maximum(i - 1, 0)]) / (dt * (j - np.maximum(i - 1, 0)))
            aj = (v[np.minimum(j + 1, last)] - v[i]) / (dt * (np.minimum(j + 1, last) - i))
            a = (ai + (aj - ai) * f) * (self.housing_gain / STANDARD_GRAVITY)
        if self.fault_order is not None and self.shock_g > 0:
            a = a + self._shocks(theta, omega)
        if self.noise_g > 0:
            a = a + self.noise_g * hashed_normals_at(self.seed, index)
        out: np.ndarray = a
        return out

    def _shocks(self, theta: np.ndarray, omega: np.ndarray) -> np.ndarray:
        fo = float(self.fault_order or 0.0)
        phase = theta * (fo / (2 * math.pi))
        k0 = np.floor(phase)
        rate = np.maximum(omega * (fo / (2 * math.pi)), 1e-9)      # shocks per second
        n_back = int(math.ceil(self._memory_s * float(rate.max()))) + 1
        out = np.zeros_like(theta)
        for back in range(n_back):
            tau = (phase - k0 + back) / rate
            k = (k0 - back).astype(np.int64)
            amp = self.shock_g * (1.0 + 0.1 * hashed_normals_at(self.seed + 1, k))
            if self.rotating_defect:
                at = theta - omega * tau + self.defect_rad - self.axis_rad
                amp = amp * 0.5 * (1.0 + np.cos(at))
            live = tau < self._memory_s
            out += np.where(live, amp * np.exp(-self._decay * tau) * np.sin(self._wd * tau), 0.0)
        return out

    def codes(self, cycles: np.ndarray, clock_hz: float, g0: int, dt: float, th: np.ndarray,
              om: np.ndarray, x: np.ndarray, vx: np.ndarray, y: np.ndarray, vy: np.ndarray
              ) -> np.ndarray:
        """ADC codes (int16) at capture cycles ``cycles`` from the motion window (as
        :meth:`acceleration_g`)."""
        c = np.asarray(cycles, dtype=np.int64)
        if c.size == 0:
            return np.zeros(0, np.int16)
        a = self.acceleration_g(c / clock_hz, g0, dt, th, om, x, vx, y, vy, c)
        out: np.ndarray = np.clip(np.floor(a / self.g_per_code + 0.5), -32768,
                                  32767).astype(np.int16)
        return out

"""Synthetic shaft motion and exact sensor edges for the analysis tests (no emulator needed).

The motion is analytic so edge times can be found to machine precision: θ0(t) = ω t plus a
slow speed fluctuation; (X, Y) = a once-per-revolution runout plus a train of smooth pulses at a
fault order in a defect direction (one pulse per rolling element passing the defect). Each
sensor's reading follows Eq. 11 exactly; an edge fires whenever the reading crosses one of the
ring's E equally spaced edge angles (plus an optional ring signature, the same ring read by
every sensor at its own offset).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from orbitrig.analysis.orbit import exact_readings


@dataclass
class SynthMotion:
    """Analytic shaft motion: speed (rev/s), fluctuation, runout, defect pulses."""

    rev_hz: float = 500 / 60
    fluct: float = 0.01              # relative speed fluctuation amplitude
    fluct_hz: float = 0.7            # its frequency (Hz)
    runout_m: float = 2e-6           # once-per-revolution radius (m)
    runout_phase: float = 0.3
    ellipse_m: float = 0.5e-6        # twice-per-revolution component (m)
    fault_order: float = 6.654       # pulses per revolution
    pulse_m: float = 3e-6            # pulse height (m)
    pulse_kappa: float = 30.0        # pulse sharpness (von Mises concentration)
    defect_deg: float = 90.0         # pulse direction
    noise_m: float = 0.0             # white orbit noise added by tests themselves

    @property
    def omega(self) -> float:
        return 2 * np.pi * self.rev_hz

    def theta0(self, t: np.ndarray) -> np.ndarray:
        a = self.fluct * self.omega / (2 * np.pi * self.fluct_hz)
        return self.omega * t + a * np.sin(2 * np.pi * self.fluct_hz * t)

    def pulses(self, theta: np.ndarray) -> np.ndarray:
        """Unit-height pulse train (0 between pulses) at the fault order in the angle domain."""
        return np.exp(self.pulse_kappa * (np.cos(self.fault_order * theta) - 1.0))

    def sync_xy(self, theta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Revolution-periodic part of the orbit (runout + ellipse)."""
        x = self.runout_m * np.cos(theta + self.runout_phase) + self.ellipse_m * np.cos(2 * theta)
        y = self.runout_m * np.sin(theta + self.runout_phase) + 0.3 * self.ellipse_m * np.sin(
            2 * theta + 0.5)
        return x, y

    def defect_xy(self, theta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Non-synchronous (defect) part of the orbit."""
        g = self.pulse_m * self.pulses(theta)
        d = np.radians(self.defect_deg)
        return g * np.cos(d), g * np.sin(d)

    def xy(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        th = self.theta0(t)
        xs, ys = self.sync_xy(th)
        xd, yd = self.defect_xy(th)
        return xs + xd, ys + yd


@dataclass
class SynthRig:
    """Sensors on an encoder ring."""

    angles_deg: tuple[float, ...] = (0.0, 120.0, 240.0)
    radius_m: float = 0.040
    edges_per_rev: int = 768
    clock_hz: float | None = 80e6        # None: exact (unquantised) edge times
    signature_rad: np.ndarray | None = None   # ring signature per edge (common to all sensors)
    offsets_rad: tuple[float, ...] = field(default=())

    @property
    def angles_rad(self) -> np.ndarray:
        return np.radians(np.asarray(self.angles_deg, float))


def readings(motion: SynthMotion, rig: SynthRig, t: np.ndarray) -> np.ndarray:
    """m_k(t) − θ_k for every sensor, Eq. 11 exactly (K, N)."""
    x, y = motion.xy(t)
    return exact_readings(motion.theta0(t), x, y, rig.angles_rad, rig.radius_m) - \
        rig.angles_rad[:, None]


def edges(motion: SynthMotion, rig: SynthRig, duration_s: float,
          start_s: float = 0.02) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """Per sensor: edge times (s, quantised up to the clock when ``clock_hz``) and the
    calibrated angle of each edge (rad), i.e. exactly the ring angle that fired it."""
    times, angles = [], []
    pitch = 2 * np.pi / rig.edges_per_rev
    rng = np.random.default_rng(5)
    for k in range(rig.angles_rad.size):
        off = rig.offsets_rad[k] if rig.offsets_rad else rng.uniform(0, pitch)
        r0 = _reading(motion, rig, k, np.array([start_s]))[0]
        r1 = _reading(motion, rig, k, np.array([start_s + duration_s]))[0]
        i = np.arange(np.ceil((r0 - off) / pitch), np.floor((r1 - off) / pitch))
        target = off + i * pitch
        if rig.signature_rad is not None:
            target = target + rig.signature_rad[(i.astype(np.int64)) % rig.edges_per_rev]
        t = (target - target[0]) / motion.omega + start_s
        t = t + (target[0] - _reading(motion, rig, k, t[:1])[0]) / motion.omega
        for _ in range(30):        # Newton on the reading, derivative by central difference
            h = 1e-7
            f = _reading(motion, rig, k, t) - target
            d = (_reading(motion, rig, k, t + h) - _reading(motion, rig, k, t - h)) / (2 * h)
            step = f / d
            t = t - step
            if np.max(np.abs(step)) < 1e-15:
                break
        if rig.clock_hz:
            t = np.ceil(t * rig.clock_hz) / rig.clock_hz
        times.append(t)
        angles.append(target - off)      # the calibrated angle starts at the sensor's own origin
    return times, angles


def _reading(motion: SynthMotion, rig: SynthRig, k: int, t: np.ndarray) -> np.ndarray:
    x, y = motion.xy(t)
    th = rig.angles_rad[k:k + 1]
    return (exact_readings(motion.theta0(t), x, y, th, rig.radius_m) - th[:, None])[0]


def probe_codes(motion: SynthMotion, angles_deg: tuple[float, ...], duration_s: float,
                rate_hz: float = 50e3, start_s: float = 0.0,
                metres_per_code: float = 10 / 32768 * 2.5e-4,
                pattern_m: float = 3e-6, resonance_hz: float | None = None,
                resonance_m: float = 0.0, noise_m: float = 0.0,
                seed: int = 9) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """Probe samples: displacement along each axis + a revolution-periodic conductivity/runout
    pattern + an optional fixed-frequency resonance + noise, as 16-bit codes."""
    t = start_s + np.arange(int(duration_s * rate_hz)) / rate_hz
    x, y = motion.xy(t)
    th = motion.theta0(t)
    rng = np.random.default_rng(seed)
    times, codes = [], []
    for j, a in enumerate(np.radians(angles_deg)):
        d = x * np.cos(a) + y * np.sin(a)
        d = d + pattern_m * (np.cos(3 * th + j) + 0.5 * np.sin(17 * th))
        if resonance_hz:
            d = d + resonance_m * np.sin(2 * np.pi * resonance_hz * t + 0.4 * j) * (
                1 + 0.3 * np.sin(2 * np.pi * 1.3 * t))
        d = d + rng.normal(0, noise_m, t.size) if noise_m else d
        times.append(t)
        codes.append(np.clip(np.round(d / metres_per_code), -32768, 32767).astype(np.int16))
    return times, codes

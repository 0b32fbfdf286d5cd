"""Synthetic edge recordings with known truth, for the calibration unit tests (test-only).

Physics (DESIGN.md, Eq. 11-14): sensor k at θ_k reads the true angle a_k(t) = θ0(t) + θ_k +
(X sin θ_k − Y cos θ_k)/R plus the reading error e_k(a_k) = ring signature at the ring point
under the sensor (the same ring for every sensor, seen shifted by θ_k) + the sensor's own
interpolation error (periodic in the pole pitch). Channel A toggles when the reading crosses
2π i/N + φ_k, so edge i sits at the true angle a_i solving a_i + e_k(a_i) = 2π i/N + φ_k: its
correction c_i = a_i − (nominal) is exactly periodic in i, and the orbit only moves its time.
Edge times are solved exactly (fixed point in a, Newton in t) and quantised to capture ticks
with ceil(t·clock) as the capture core does (docs/explanation/architecture.md "Time").
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

TWO_PI = 2.0 * math.pi


@dataclass
class SynthConfig:
    """Everything that defines one synthetic recording (SI units)."""

    pole_pairs: int = 48
    interpolation: int = 8
    sensor_deg: tuple[float, ...] = (0.0, 120.0, 240.0)
    radius_m: float = 0.040
    clock_hz: float = 80e6
    duration_s: float = 4.0
    speed_rpm: float = 500.0
    direction: int = 1                      # +1: θ0 increases
    speed_fluct: float = 0.01               # peak relative speed fluctuation
    fluct_hz: tuple[float, ...] = (0.31, 0.87, 1.9)
    ring_rms_rad: float = 400e-6            # broadband part (pole pitch errors)
    pole_rms_rad: float = 300e-6            # ring part at multiples of the pole-pair order
    ring_ecc_rad: float = 100e-6            # ring part at order 1 (eccentric ring)
    interp_rms_rad: float = 150e-6          # each sensor's own error (pole-pitch periodic)
    ring_sign: int = -1                     # sensor k sees ring point sign·a_k (physical: −1)
    runout_m: float = 10e-6                 # once-per-rev forward whirl
    ellipse_m: float = 3e-6                 # once-per-rev backward whirl (elliptic orbit)
    defect_m: float = 0.0                   # defect pulse amplitude
    defect_order: float = 6.654
    defect_deg: float = 30.0                # direction of the defect pulses
    whirl_m: float = 0.0                    # non-synchronous whirl (cage order)
    whirl_order: float = 0.605
    noise_rad: float = 0.3e-6               # reading noise per edge (white)
    start_tick: int = 1000
    seed: int = 1                           # motion, noise
    ring_seed: int = 7                      # the encoder: ring signature, sensor errors, phases
    gap_s: tuple[float, float] | None = None   # edges dropped in [a, b) (all sensors)

    @property
    def edges_per_rev(self) -> int:
        return self.pole_pairs * self.interpolation * 2


@dataclass
class SynthSensor:
    name: str
    angle_rad: float
    tick: np.ndarray
    level: np.ndarray
    seq: np.ndarray
    truth: np.ndarray          # correction of level index i (rad), one revolution
    first_index: int           # level index (mod N) of the first captured edge
    true_angle: np.ndarray     # true angle θ0 + θ_k + orbit term of each captured edge (rad)
    direction: int = 1

    def truth_count_order(self) -> np.ndarray:
        """Truth in count order: entry n for the captured edges n, n + N, … (n = 0 the first)."""
        N = self.truth.size
        return self.truth[np.mod(self.first_index + self.direction * np.arange(N), N)]


def _ring_series(cfg: SynthConfig, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Fourier coefficients (orders 1..N/2-1) of the ring signature (rad)."""
    n_max = cfg.edges_per_rev // 2 - 1
    n = np.arange(1, n_max + 1)
    amp = np.zeros(n_max)
    broad = 1.0 / (1.0 + n / 8.0)
    broad *= cfg.ring_rms_rad / math.sqrt(0.5 * np.sum(broad ** 2))
    amp += broad * rng.rayleigh(1.0 / math.sqrt(2.0), n_max)   # E[rayleigh²] = 1
    amp[0] = cfg.ring_ecc_rad
    pole = (n % cfg.pole_pairs) == 0
    if pole.any():
        amp[pole] += cfg.pole_rms_rad * math.sqrt(2.0 / pole.sum()) / np.arange(1, pole.sum() + 1)
    return amp, rng.uniform(0, TWO_PI, n_max)


def _series(a: np.ndarray, amp: np.ndarray, ph: np.ndarray, orders: np.ndarray) -> np.ndarray:
    out = np.zeros_like(a)
    for A, p, n in zip(amp, ph, orders):
        if A:
            out += A * np.cos(n * a + p)
    return out


def _dseries(a: np.ndarray, amp: np.ndarray, ph: np.ndarray, orders: np.ndarray) -> np.ndarray:
    out = np.zeros_like(a)
    for A, p, n in zip(amp, ph, orders):
        if A:
            out -= A * n * np.sin(n * a + p)
    return out


class _Motion:
    def __init__(self, cfg: SynthConfig, rng: np.random.Generator) -> None:
        self.cfg = cfg
        self.w = cfg.direction * cfg.speed_rpm / 60.0 * TWO_PI
        k = len(cfg.fluct_hz)
        self.fw = rng.uniform(0.5, 1.0, k)
        self.fw *= cfg.speed_fluct / self.fw.sum()
        self.fp = rng.uniform(0, TWO_PI, k)
        self.f = np.asarray(cfg.fluct_hz, float)
        self.ph = rng.uniform(0, TWO_PI, 4)

    def theta(self, t: np.ndarray) -> np.ndarray:
        out = self.w * t
        for a, p, f in zip(self.fw, self.fp, self.f):
            out += self.w * a * np.sin(TWO_PI * f * t + p) / (TWO_PI * f)
        return out

    def omega(self, t: np.ndarray) -> np.ndarray:
        out = np.full_like(t, self.w)
        for a, p, f in zip(self.fw, self.fp, self.f):
            out += self.w * a * np.cos(TWO_PI * f * t + p)
        return out

    def xy(self, t: np.ndarray) -> np.ndarray:
        """Complex X + iY (m)."""
        c = self.cfg
        th = self.theta(t)
        z = (c.runout_m * np.exp(1j * (th + self.ph[0]))
             + c.ellipse_m * np.exp(-1j * (th + self.ph[1])))
        if c.whirl_m:
            z = z + c.whirl_m * np.exp(1j * (c.whirl_order * th + self.ph[2]))
        if c.defect_m:
            x = np.mod(c.defect_order * th / TWO_PI + self.ph[3], 1.0)
            pulse = 0.5 * (np.tanh((x - 0.05) / 0.02) - np.tanh((x - 0.30) / 0.02))
            z = z + c.defect_m * pulse * np.exp(1j * math.radians(c.defect_deg))
        return z

    def d(self, t: np.ndarray, th_k: float) -> np.ndarray:
        z = self.xy(t)
        return (z.real * math.sin(th_k) - z.imag * math.cos(th_k)) / self.cfg.radius_m


def generate(cfg: SynthConfig) -> list[SynthSensor]:
    """The edges of every sensor (ticks, levels, sequence numbers) and their true corrections."""
    ring_rng = np.random.default_rng(cfg.ring_seed)
    rng = np.random.default_rng(cfg.seed)
    N = cfg.edges_per_rev
    ring_amp, ring_ph = _ring_series(cfg, ring_rng)
    ring_orders = np.arange(1, ring_amp.size + 1)
    motion = _Motion(cfg, rng)
    out = []
    period = TWO_PI / N
    for deg in cfg.sensor_deg:
        th_k = math.radians(deg)
        # sensor's own error: harmonics of the sine period (2 sine periods per pole pair: AMR)
        s_orders = np.array([2 * cfg.pole_pairs, 4 * cfg.pole_pairs, 6 * cfg.pole_pairs])
        s_amp = cfg.interp_rms_rad * np.array([1.0, 0.4, 0.3]) * ring_rng.uniform(0.5, 1.5, 3)
        s_ph = ring_rng.uniform(0, TWO_PI, 3)
        # the ring seen by this sensor: ring point sign·a  ->  phases shift by n·sign·θ_k
        def err(a: np.ndarray, s_amp: np.ndarray = s_amp, s_ph: np.ndarray = s_ph,
                s_orders: np.ndarray = s_orders) -> np.ndarray:
            return (_series(cfg.ring_sign * a, ring_amp, ring_ph, ring_orders)
                    + _series(a, s_amp, s_ph, s_orders))

        def derr(a: np.ndarray, s_amp: np.ndarray = s_amp, s_ph: np.ndarray = s_ph,
                 s_orders: np.ndarray = s_orders) -> np.ndarray:
            return (cfg.ring_sign * _dseries(cfg.ring_sign * a, ring_amp, ring_ph, ring_orders)
                    + _dseries(a, s_amp, s_ph, s_orders))

        phi = ring_rng.uniform(0, period)
        a_start = motion.theta(np.array([0.0]))[0] + th_k
        a_end = motion.theta(np.array([cfg.duration_s]))[0] + th_k
        lo, hi = sorted((a_start, a_end))
        i = np.arange(math.ceil((lo - phi) / period) + 2, math.floor((hi - phi) / period) - 1)
        if cfg.direction < 0:
            i = i[::-1]
        # a + err(a) = level (Newton), solved for one revolution: err is 2π-periodic
        one_rev = np.arange(N) * period + phi
        a_rev = one_rev.copy()
        for _ in range(30):
            a_rev -= (a_rev + err(a_rev) - one_rev) / (1.0 + derr(a_rev))
        corr = a_rev - one_rev
        a = a_rev[i % N] + TWO_PI * (i // N)
        truth = corr - corr.mean()
        # time of each edge: θ0(t) + θ_k + d_k(t) = a  (Newton from the mean speed)
        t = (a - th_k) / motion.w
        for _ in range(8):
            f = motion.theta(t) + th_k + motion.d(t, th_k) - a
            t -= f / motion.omega(t)
        t += rng.normal(0.0, cfg.noise_rad, t.size) / abs(motion.w)
        keep = (t > 0) & (t < cfg.duration_s)
        if cfg.gap_s is not None:
            keep &= ~((t >= cfg.gap_s[0]) & (t < cfg.gap_s[1]))
        # level after the edge: A rises at even i (forward); reverse passes it the other way
        lev_all = ((i % 2 == 0) == (cfg.direction > 0)).astype(np.uint8)
        tick = np.ceil(t * cfg.clock_hz).astype(np.int64) + cfg.start_tick
        sel = np.flatnonzero(keep)
        seq_all = (np.arange(i.size) - sel[0]) % (1 << 15)   # seq 0 = first captured edge
        out.append(SynthSensor(f"s{int(deg)}", th_k, tick[sel], lev_all[sel],
                               seq_all[sel].astype(np.uint16), truth,
                               int(i[sel[0]] % N), a[sel], cfg.direction))
    return out

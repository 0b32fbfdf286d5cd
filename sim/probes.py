"""Eddy-current displacement probes (paper section 4.2: two Kaman KD-2306 at 90°).

A probe at frame angle θ_p measures, in metres,

    d_p = X cos θ_p + Y sin θ_p                     shaft displacement along its axis
        + Σ_h a_h cos(h·(θ0 + θ_p) + φ_h)            once-per-revolution runout / conductivity
        + r_p(t)                                      structural resonance of the probe mount
        + n_p                                         white noise, one draw per sample

and the ADC gives ``round(d_p / metres_per_code)`` as a 16-bit two's-complement code (clipped),
sampled by the capture core every ``AnalogPeriodTicks`` (50 kHz on the paper's test rig).

The surface pattern is fixed to the shaft (the point under the probe has ring angle θ0 + θ_p),
so two probes in one plane see the same pattern a quarter turn apart (Fig. 17b's 90° shift).
The resonance is a damped oscillator driven by white noise at a frequency that does not depend
on the speed (Fig. 19: it moves to lower orders as the speed rises); it is in the probe signals
only, not in the angle sensors (section 4.8, item 1). Its values (assumptions, the paper gives
no number): 420 Hz, Q = 15, 0.5 µm RMS.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numba
import numpy as np

from orbitrig.sim.cpu_prefetch import prefetch
from orbitrig.sim.errors import ModelError
from orbitrig.sim.hashed_noise import mix64, normal_table
from orbitrig.sim.hermite_kernels import U1, motion_value
from orbitrig.sim.kinematic import ResonantNoise

DEFAULT_RUNOUT_M = (2e-6, 0.8e-6, 0.4e-6)
DEFAULT_NOISE_M = 0.05e-6
DEFAULT_RESONANCE_HZ = 420.0
DEFAULT_RESONANCE_Q = 15.0
DEFAULT_RESONANCE_RMS_M = 0.5e-6
_PATTERN_NODES = 4096


@dataclass
class ProbeModel:
    """One probe: axis angle (rad), analog channel, scale (m per code) and its signal parts."""

    name: str
    angle_rad: float
    channel: int
    metres_per_code: float
    runout_m: tuple[float, ...] = DEFAULT_RUNOUT_M
    runout_phase: tuple[float, ...] = ()
    noise_m: float = DEFAULT_NOISE_M
    resonance_hz: float = DEFAULT_RESONANCE_HZ
    resonance_q: float = DEFAULT_RESONANCE_Q
    resonance_rms_m: float = DEFAULT_RESONANCE_RMS_M
    seed: int = 0
    _table: np.ndarray = field(default_factory=lambda: np.zeros(0), repr=False)  # __post_init__
    _bank: ProbeBank | None = field(default=None, repr=False)

    def __post_init__(self) -> None:
        if not self.metres_per_code > 0:
            raise ModelError(f"probe '{self.name}': metres_per_code must be > 0")
        if self.noise_m < 0 or self.resonance_rms_m < 0 or any(a < 0 for a in self.runout_m):
            raise ModelError(f"probe '{self.name}': noise_m, resonance_rms_m and runout_m "
                             "must be >= 0")
        if not self.resonance_hz > 0 or not self.resonance_q > 0.5:
            raise ModelError(f"probe '{self.name}': resonance_hz > 0 and resonance_q > 0.5 needed")
        ph = list(self.runout_phase) + [0.0] * (len(self.runout_m) - len(self.runout_phase))
        self.runout_phase = tuple(ph[:len(self.runout_m)])
        a = np.arange(_PATTERN_NODES + 1) * (2 * np.pi / _PATTERN_NODES)
        self._table = np.ascontiguousarray(self.pattern(a))
        # the resonance grid: 40 samples per period (exact samples with their velocity, so the
        # Hermite interpolant between them is accurate to ~1e-6 of the amplitude), at most 100 µs
        self.res_dt = min(1e-4, 1.0 / (40 * self.resonance_hz))
        self.resonance = ResonantNoise(self.resonance_hz, self.resonance_q, self.resonance_rms_m,
                                       self.res_dt, (int(self.seed) << 8) + 7)

    def pattern(self, alpha: np.ndarray) -> np.ndarray:
        """The once-per-revolution surface pattern (m) at ring angles α."""
        a = np.asarray(alpha, dtype=np.float64)
        out = np.zeros_like(a)
        for h, (amp, ph) in enumerate(zip(self.runout_m, self.runout_phase), start=1):
            out += amp * np.cos(h * a + ph)
        return out

    def codes(self, cycles: np.ndarray, clock_hz: float, g0: int, dt: float, th: np.ndarray,
              om: np.ndarray, x: np.ndarray, vx: np.ndarray, y: np.ndarray, vy: np.ndarray
              ) -> np.ndarray:
        """ADC codes (int16) at capture cycles ``cycles`` from the motion window (samples
        g0.. on the grid dt s: θ0 rad, ω rad/s, X m, vX m/s, Y m, vY m/s), which must cover
        their times."""
        if self._bank is None:
            self._bank = ProbeBank([self])
        return self._bank.codes(0, cycles, clock_hz, g0, dt, (th, om, x, vx, y, vy))

    def displacement(self, t: np.ndarray, theta: np.ndarray, x: np.ndarray, y: np.ndarray
                     ) -> np.ndarray:
        """Noise-free, resonance-free d_p (m) for given motion samples (for tests and plots)."""
        return x * math.cos(self.angle_rad) + y * math.sin(self.angle_rad) + \
            self.pattern(np.asarray(theta) + self.angle_rad)


class ProbeBank:
    """The probes of one rig, evaluated together: one pass over the sample times serves every
    probe (the core samples all analog channels at the same cycles). Probes whose resonance
    grids differ are evaluated in separate passes of the same kernel."""

    def __init__(self, probes: list[ProbeModel]) -> None:
        self.probes = list(probes)
        groups: dict[float, list[int]] = {}
        for k, p in enumerate(self.probes):
            groups.setdefault(p.res_dt, []).append(k)
        self._groups = list(groups.values())
        self._group_of = {k: g for g, ks in enumerate(self._groups) for k in ks}
        self._pars = []
        for ks in self._groups:
            ps = [self.probes[k] for k in ks]
            self._pars.append((
                np.array([[math.cos(p.angle_rad), math.sin(p.angle_rad), p.angle_rad, p.noise_m,
                           0.0, 1.0 / p.metres_per_code] for p in ps]),
                np.array([int(p.seed) & 0x7FFFFFFFFFFFFFFF for p in ps], dtype=np.int64),
                np.ascontiguousarray(np.stack([p._table for p in ps]))))
        self._cache: dict[int, tuple] = {}

    def codes(self, index: int, cycles: np.ndarray, clock_hz: float, g0: int, dt: float,
              cols: tuple) -> np.ndarray:
        """Codes of probe ``index`` at ``cycles`` (every probe of its group computed on the
        first call for a set of cycles, the others served from that)."""
        c = np.ascontiguousarray(np.asarray(cycles, dtype=np.int64))
        g = self._group_of[index]
        key = (c.size, int(c[0]) if c.size else 0, int(c[-1]) if c.size else 0, g0)
        hit = self._cache.get(g)
        if hit is None or hit[0] != key or not np.array_equal(hit[1], c):
            hit = (key, c, self._compute(g, c, clock_hz, g0, dt, cols))
            self._cache[g] = hit
        return hit[2][self._groups[g].index(index)]

    def prefetch(self, cycles: np.ndarray, clock_hz: float, g0: int, dt: float,
                 cols: tuple) -> None:
        """Compute every probe's codes at ``cycles`` now (served by :meth:`codes` later)."""
        if len(cycles):
            for ks in self._groups:
                self.codes(ks[0], cycles, clock_hz, g0, dt, cols)

    def _compute(self, g: int, c: np.ndarray, clock_hz: float, g0: int, dt: float,
                 cols: tuple) -> np.ndarray:
        ks = self._groups[g]
        if c.size == 0:
            return np.zeros((len(ks), 0), np.int16)
        rdt = self.probes[ks[0]].res_dt
        inv_c, inv_r = 1.0 / clock_hz, 1.0 / rdt
        r0 = int(math.floor(c[0] * inv_c * inv_r))
        r1 = int(math.floor(c[-1] * inv_c * inv_r)) + 2
        pos, vel = [], []
        for k in ks:
            a, b = self.probes[k].resonance.window(r0, r1)
            self.probes[k].resonance.release(r0)
            pos.append(a)
            vel.append(b)
        par, seeds, tables = self._pars[g]
        th, om, x, vx, y, vy = cols
        return _codes_bank(c, float(clock_hz), g0, dt, th, om, x, vx, y, vy, par, seeds, tables,
                           r0, rdt,
                           np.ascontiguousarray(np.stack(pos)),
                           np.ascontiguousarray(np.stack(vel)), normal_table())


_BLOCK = 256        # samples per block: the shared per-sample values stay in L1


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _codes_bank(cycles, clock, g0, dt, th, om, x, vx, y, vy, par, seeds, tables, r0, rdt,
                rpos, rvel, normals):
    """ADC codes (int16, probes × samples) at capture cycles ``cycles``. Per block of samples,
    one pass evaluates what every probe shares (the motion, the shaft angle in pattern-table
    units, the resonance grid's Hermite weights), then one pass per probe adds its own parts."""
    n = cycles.size
    npr = par.shape[0]
    out = np.empty((npr, n), np.int16)
    nt = tables.shape[1] - 1
    tab_scale = nt / (2 * math.pi)
    inv_nt = 1.0 / nt
    inv_clock = 1.0 / clock
    inv_dt = 1.0 / dt
    inv_rdt = 1.0 / rdt
    last_i = th.size - 2
    last_r = rpos.shape[1] - 2
    offs = np.empty(npr)
    for p in range(npr):                       # the probe's angle in table units, in [0, nt)
        o = par[p, 2] * tab_scale
        offs[p] = o - nt * math.floor(o * inv_nt)
    bx = np.empty(_BLOCK)
    by = np.empty(_BLOCK)
    ba = np.empty(_BLOCK)
    br = np.empty(_BLOCK, np.uint64)
    b00 = np.empty(_BLOCK)
    b10 = np.empty(_BLOCK)
    b01 = np.empty(_BLOCK)
    b11 = np.empty(_BLOCK)
    bz = np.empty((npr, _BLOCK), np.uint64)
    hseeds = np.empty(npr, np.uint64)
    for p in range(npr):                       # hashed_normal(seed, cycle), the seed's part
        hseeds[p] = np.uint64(seeds[p]) * np.uint64(0x9E3779B97F4A7C15)
    mask = np.uint64(normals.size - 1)
    for k0 in range(0, n, _BLOCK):
        nb = min(_BLOCK, n - k0)
        for kk in range(nb):
            cyc = cycles[np.uint64(k0 + kk)]
            for p in range(npr):
                # the noise draw's table row: fetched now, read by the probe's pass below
                z = mix64(hseeds[p] + np.uint64(cyc)) & mask
                bz[p, kk] = z
                prefetch(normals, z)
            t = cyc * inv_clock
            u = t * inv_dt - g0
            i = int(u)
            if i > last_i:
                i = last_i
            elif i < 0:                        # (the window covers the samples: never)
                i = 0
            f = u - i
            t0, bx[kk], by[kk] = motion_value(i, f, th, om, x, vx, y, vy, dt)
            # the shaft angle in table units, reduced once for every probe
            a0 = t0 * tab_scale
            ba[kk] = a0 - nt * math.floor(a0 * inv_nt)
            ur = t * inv_rdt - r0
            ir = int(ur)
            if ir > last_r:
                ir = last_r
            elif ir < 0:
                ir = 0
            fr = ur - ir
            f2 = fr * fr
            f3 = f2 * fr
            br[kk] = ir
            b00[kk] = 2 * f3 - 3 * f2 + 1
            b10[kk] = (f3 - 2 * f2 + fr) * rdt
            b01[kk] = -2 * f3 + 3 * f2
            b11[kk] = (f3 - f2) * rdt
        for p in range(npr):
            cx, cy, off, noise, scale = par[p, 0], par[p, 1], offs[p], par[p, 3], par[p, 5]
            tb = tables[p]
            rp = rpos[p]
            rv = rvel[p]
            op = out[p]
            zp = bz[p]
            for kk in range(nb):
                d = bx[kk] * cx + by[kk] * cy
                a = ba[kk] + off
                if a >= nt:
                    a -= nt
                j = int(a)
                if j >= nt:
                    j = nt - 1
                w = a - j
                ja = np.uint64(j)
                v0 = tb[ja]
                d += v0 + (tb[ja + U1] - v0) * w
                ra = br[kk]
                rb = ra + U1
                d += b00[kk] * rp[ra] + b10[kk] * rv[ra] + b01[kk] * rp[rb] + b11[kk] * rv[rb]
                if noise > 0:
                    d += noise * normals[zp[kk]]
                v = math.floor(d * scale + 0.5)
                if v > 32767:
                    v = 32767
                elif v < -32768:
                    v = -32768
                op[np.uint64(k0 + kk)] = np.int16(v)
    return out

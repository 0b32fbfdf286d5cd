"""The iC-MQ interpolator: from the sensor's angle reading to A/B quadrature (and index) pins.

The interpolator turns the sin/cos of the sensing element into a quadrature count. Here the
count is a real number ``c = K·m`` with ``m`` the sensor's angle reading (rad of shaft) and
``K = 4·pole_pairs·interpolation / 2π`` quadrature states per rad (``interpolation`` = A/B
cycles per pole pair at the output, the rig file's key). The output state ``q`` (an integer)
follows ``c`` with a **hysteresis** of ``h`` states: ``q`` stays while ``q − h/2 <= c < q + 1 +
h/2``, so in steady forward motion every transition is late by ``h/2`` states (a constant angle)
and a reading that dithers around a switching point by less than ``h`` does not chatter.

Pins follow the iC-MQ pattern (datasheet: A = 1100, B = 1001 over the four states of a cycle):
``A = 1`` in states 0, 1 (mod 4), ``B = 1`` in states 0, 3; the optional index ``Z`` is high in
the one state ``q ≡ 0`` (mod the states of a revolution), i.e. once per revolution at the ring's
material angle 0. The transition between states ``b − 1`` and ``b`` toggles A when ``b`` is even
and B when ``b`` is odd.

**Minimum transition distance** ("preselectable minimum phase distance for spike-proof counter
stimulus"): consecutive output transitions (A and B together) are at least ``t_min`` apart; when
the input runs faster the output lags and catches up at that rate:
``t_out[j] = max(t_in[j], t_out[j−1] + t_min)``. Every input transition is kept (a direction
reversal inside the lag is emitted as the two transitions, not cancelled: exact for motion that
does not reverse within ``t_min``).

Two conversion modes: ``tracking`` (default, latency-free tracking conversion: transitions at the
exact times the reading crosses the switching points) and ``sampling`` (the reading is sampled at
``sample_rate_hz`` — the paper quotes 100 kHz — and the output moves at the sample instants, plus
``latency_s``). Not found in the datasheet facts (hence configurable, defaults are assumptions):
the hysteresis and minimum-distance values and their register encodings.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np

from orbitrig.sim.errors import ModelError

DEFAULT_SENSING_PERIODS = 2        # an AMR bridge sees two field periods per pole pair
DEFAULT_HYSTERESIS_DEG = 0.7       # electrical degrees of the sensing period (assumption)
DEFAULT_MIN_TRANSITION_S = 0.2e-6  # assumption: 16 ticks at 80 MHz, twice the glitch filter
DEFAULT_SAMPLE_RATE_HZ = 100e3     # paper section 4.2
MODES = ("tracking", "sampling")


@dataclass(frozen=True)
class Interpolator:
    """iC-MQ settings of one sensor (``interpolation`` = A/B cycles per pole pair)."""

    interpolation: int
    sensing_periods: int = DEFAULT_SENSING_PERIODS
    hysteresis_deg: float = DEFAULT_HYSTERESIS_DEG
    min_transition_s: float = DEFAULT_MIN_TRANSITION_S
    mode: str = "tracking"
    sample_rate_hz: float = DEFAULT_SAMPLE_RATE_HZ
    latency_s: float = 0.0

    def __post_init__(self) -> None:
        if self.interpolation < 1 or self.sensing_periods < 1:
            raise ModelError("interpolator: interpolation and sensing_periods must be >= 1")
        if self.interpolation % self.sensing_periods:
            raise ModelError(f"interpolator: interpolation {self.interpolation} is not a multiple "
                             f"of sensing_periods {self.sensing_periods} (the iC-MQ factor "
                             "is a whole number of cycles per sine period)")
        if not 0 <= self.hysteresis_deg < 90:
            raise ModelError(f"interpolator: hysteresis_deg must be 0..90, got "
                             f"{self.hysteresis_deg}")
        if self.min_transition_s < 0 or self.latency_s < 0:
            raise ModelError("interpolator: min_transition_s and latency_s must be >= 0")
        if self.mode not in MODES:
            raise ModelError(f"interpolator: mode must be one of {', '.join(MODES)}, got "
                             f"'{self.mode}'")
        if not self.sample_rate_hz > 0:
            raise ModelError("interpolator: sample_rate_hz must be > 0")

    @property
    def factor(self) -> int:
        """The iC-MQ interpolation factor: A/B cycles per sine period of the sensing element."""
        return self.interpolation // self.sensing_periods

    def states_per_rev(self, pole_pairs: int) -> int:
        """Quadrature states per revolution (4 per A/B cycle)."""
        return 4 * pole_pairs * self.interpolation

    def counts_per_rad(self, pole_pairs: int) -> float:
        """K: quadrature states per rad of reading."""
        return self.states_per_rev(pole_pairs) / (2 * math.pi)

    @property
    def hysteresis_states(self) -> float:
        """h in quadrature states (4·factor states per sine period of 360 electrical degrees)."""
        return self.hysteresis_deg / 360.0 * 4 * self.factor


# --- output logic ------------------------------------------------------------------------
@numba.njit(cache=True, nogil=True)
def min_distance(t_in: np.ndarray, last: float, t_min: float) -> tuple[np.ndarray, float]:
    """Output transition times under the minimum transition distance (s); ``last`` is the
    previous output transition (−inf for none). Returns (times, new last)."""
    out = np.empty(t_in.size, np.float64)
    for j in range(t_in.size):
        t = t_in[j]
        lo = last + t_min
        if t < lo:
            t = lo
        out[j] = t
        last = t
    return out, last


def pin_levels(q: np.ndarray | int, states_per_rev: int
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Levels of A, B and Z (uint8) in quadrature states ``q``."""
    qq = np.asarray(q, dtype=np.int64)
    r = qq & 3
    a = (r <= 1).astype(np.uint8)
    b = ((r == 0) | (r == 3)).astype(np.uint8)
    z = (np.mod(qq, states_per_rev) == 0).astype(np.uint8)
    return a, b, z


def pin_toggles(q_new: np.ndarray, q_prev: int, states_per_rev: int
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Which output transitions toggle A, B and Z (bool masks), for the sequence of states
    ``q_new`` entered one after the other starting from state ``q_prev``."""
    q = np.asarray(q_new, dtype=np.int64)
    old = np.empty_like(q)
    if q.size:
        old[0] = q_prev
        old[1:] = q[:-1]
    b = np.maximum(q, old)                  # the boundary crossed (between b−1 and b)
    a_t = (b & 1) == 0
    b_t = ~a_t
    zb = np.mod(b, states_per_rev)
    z_t = (zb == 0) | (zb == 1)
    return a_t, b_t, z_t


def edge_cycles(times_s: np.ndarray, clock_hz: float) -> np.ndarray:
    """Capture cycle at which a pin change at continuous time τ is seen by the first
    synchroniser flop: ``ceil(τ·clock_hz)`` (docs/explanation/architecture.md "Time")."""
    return np.ceil(np.asarray(times_s, dtype=np.float64) * float(clock_hz)).astype(np.int64)


def cancel_same_cycle(cycles: np.ndarray) -> np.ndarray:
    """Pin-change cycles of one pin with changes that fall in the same cycle removed pairwise
    (a pin that toggles twice within one clock period is never seen to change). ``cycles`` must
    be non-decreasing."""
    c = np.ascontiguousarray(np.asarray(cycles, dtype=np.int64))
    return c if c.size < 2 else _cancel(c)


@numba.njit(cache=True, nogil=True)
def _cancel(c):
    n = c.size
    dup = False
    for k in range(1, n):
        if c[k] == c[k - 1]:
            dup = True
            break
    if not dup:
        return c
    out = np.empty(n, np.int64)
    m = 0
    k = 0
    while k < n:
        j = k
        while j + 1 < n and c[j + 1] == c[k]:
            j += 1
        if (j - k + 1) % 2 == 1:
            out[m] = c[k]
            m += 1
        k = j + 1
    return out[:m]


@numba.njit(cache=True, nogil=True, error_model="numpy")
def emit(t_in, q_new, q_prev, last, t_min, states_per_rev, clock_hz, wired):
    """The output side of the interpolator for one batch of transitions (states ``q_new``
    entered at times ``t_in``, from state ``q_prev``): minimum transition distance, then the
    A, B and Z pin changes (``wired``: bit 0 A, bit 1 B, bit 2 Z) as continuous times and as
    capture cycles ``ceil(τ·clock_hz)``. Returns (tau[3], cycles[3], new last)."""
    n = t_in.size
    taus = [np.empty(n, np.float64) for _ in range(3)]
    cycs = [np.empty(n, np.int64) for _ in range(3)]
    cnt = np.zeros(3, np.int64)
    old = q_prev
    for j in range(n):
        t = t_in[j]
        lo = last + t_min
        if t < lo:
            t = lo
        last = t
        q = q_new[j]
        b = q if q > old else old                  # the boundary crossed
        old = q
        if (b & 1) == 0:
            pin = 0
        else:
            pin = 1
        if (wired >> pin) & 1:
            k = cnt[pin]
            taus[pin][k] = t
            cycs[pin][k] = np.int64(math.ceil(t * clock_hz))
            cnt[pin] = k + 1
        if (wired >> 2) & 1:
            zb = b % states_per_rev
            if zb == 0 or zb == 1:
                k = cnt[2]
                taus[2][k] = t
                cycs[2][k] = np.int64(math.ceil(t * clock_hz))
                cnt[2] = k + 1
    return ([taus[i][:cnt[i]] for i in range(3)], [cycs[i][:cnt[i]] for i in range(3)], last)

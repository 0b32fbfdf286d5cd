"""The revolution-period check: where the per-edge pattern of a contiguous run of edges
repeats, against the edges per revolution the rig file says (a wrong pole-pair count or
interpolation factor is refused before any estimate)."""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np
import scipy.fft

from orbitrig.calibration.errors import EstimationError
from orbitrig.calibration.spectral import irfft_rows, rfft_rows

#: a lag counts as a repeat of the per-edge pattern when its agreement is within this fraction
#: of the best lag's (docs/explanation/calibration-method.md "Edges" gives the measured spread)
PERIOD_TOLERANCE = 0.02
#: orders of the expected revolution below which the period check never looks: the mean,
#: order 1 and the speed fit's leftovers, none of which belong to the signature
PERIOD_LOW_ORDER = 1.5
#: revolutions the check looks at (the start of the run): motion that does not repeat every
#: revolution averages out over the pairs of revolutions as 1/revolutions, already small at
#: this many, and a longer stretch only costs time (its transforms grow with it)
PERIOD_MAX_REVOLUTIONS = 32


@dataclass(frozen=True)
class PeriodCheck:
    """Where the per-edge pattern repeats (edges).

    ``period``: the data's period, the greatest common divisor of the lags in
    [expected/2, 2·expected] at which the pattern repeats (agreement within
    :data:`PERIOD_TOLERANCE` of the best); ``best``: the lag of best agreement (often 2·period:
    a pattern that repeats every N edges also repeats every 2N); ``rho_best``/``rho_expected``:
    the agreement there and at the expected edges per revolution (see
    :func:`revolution_period`); ``pole_period``: edges per pole pair (0: unknown)."""

    expected: int
    period: int
    best: int
    rho_best: float
    rho_expected: float
    pole_period: int = 0

    @property
    def ok(self) -> bool:
        """True when the data agree with the expected edges per revolution, or cannot tell: a
        ring without pole-pitch errors repeats every pole pair, which verifies no edge count."""
        if self.period == self.expected:
            return True
        return self.pole_period > 0 and self.pole_period % self.period == 0


@functools.lru_cache(maxsize=4)
def _lag_table(n: int, lo: int, hi: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The candidate periods lo..hi, and for each of their multiples j·P (j = 1 .. with a whole
    stretch of overlap in n samples) its period's index and the lag (read-only; the sensors
    of one recording share it)."""
    periods = np.arange(lo, hi + 1)
    multiples = n // periods - 1
    which = np.repeat(np.arange(periods.size), multiples)
    j = np.arange(which.size) - np.repeat(np.cumsum(multiples) - multiples, multiples) + 1
    lags = j * periods[which]
    for a in (periods, which, lags):
        a.setflags(write=False)
    return periods, which, lags


def revolution_period(resid: np.ndarray, expected: int, pole_pairs: int = 0) -> PeriodCheck:
    """The revolution period in edges of one contiguous run's per-edge residual (rad).

    The residual holds the signature and the shaft's motion; the motion can be as large as the
    signature (a defect's orbit on the physics model) and is itself periodic in edges (a
    defect's pulse train repeats every N/f edges at the fault order f: a lag of 7 pulses,
    808 edges at f = 6.654, then looks like a revolution). Two things keep it out:

    * only orders above P/2 (P = ``pole_pairs``; at least :data:`PERIOD_LOW_ORDER`) are
      compared: the ring's pattern is broadband there (the pole-pitch errors' upper
      harmonics, each pole pair's interpolation error), while a bearing's motion lives mostly
      at its fault orders' first harmonics;
    * a lag P's agreement is the mean correlation between all pairs of P-edge stretches (every
      lag jP with a whole stretch of overlap: their products over their energies), not the
      correlation at P alone, in which a line at the fault order weighs cos(2π·0.654) = −0.56
      one revolution apart and −0.36 two apart; over all pairs, motion that does not repeat
      every P edges averages out as 1/revolutions.

    The period is the greatest common divisor of the lags in [expected/2, 2·expected] whose
    agreement is within :data:`PERIOD_TOLERANCE` of the best (a pattern that repeats every N
    edges repeats every 2N too); with ``pole_pairs``, a pattern that repeats every pole pair (a
    ring without pole-pitch errors) verifies nothing and passes."""
    # in single precision throughout (its rounding, ~1e-7 of the energy, is far below the
    # tolerance on agreement)
    r = np.asarray(resid, dtype=np.float32)
    n = r.size
    hi = min(2 * expected, n // 2)
    lo = max(expected // 2, 2)
    if hi <= lo or hi < expected:
        raise EstimationError(f"{n} edges without a gap are too few to find the revolution "
                              f"period (need {2 * expected})")
    f = rfft_rows(r)
    low = max(PERIOD_LOW_ORDER, pole_pairs / 2.0)
    f[:min(int(math.ceil(low * n / expected)), f.size - 1)] = 0.0
    r = irfft_rows(f, n)
    # linear (not circular) autocorrelation: any transform length ≥ 2n − 1
    m = scipy.fft.next_fast_len(2 * n - 1, real=True)
    f = scipy.fft.rfft(r, m, workers=1)
    ac = irfft_rows(f * np.conj(f), m)[:n].astype(np.float64)
    r64 = r.astype(np.float64)
    e = np.concatenate(([0.0], np.cumsum(r64 * r64)))
    lag = np.arange(n)
    norm = np.sqrt(np.maximum(e[n - lag] * (e[n] - e[lag]), 0.0))   # energies of the overlaps
    periods, which, lags = _lag_table(n, lo, hi)
    rho = np.bincount(which, ac[lags], periods.size) / np.maximum(
        np.bincount(which, norm[lags], periods.size), 1e-300)
    i = int(np.argmax(rho))
    repeats = periods[rho >= rho[i] - PERIOD_TOLERANCE * abs(rho[i])]
    period = int(np.gcd.reduce(repeats))
    pole = expected // pole_pairs if pole_pairs > 0 and expected % pole_pairs == 0 else 0
    return PeriodCheck(expected, period, int(periods[i]), float(rho[i]),
                       float(rho[expected - lo]), pole)


def fft_friendly_length(n: int) -> int:
    """The largest length ≤ n whose prime factors are 2, 3, 5, 7 and 11, looked for down to
    n/50 + 64 below n (n itself when there is none): the FFT of a length with a large prime
    factor is slow, and the longest run of a recording has any length."""
    for m in range(n, max(n - n // 50 - 64, 1), -1):
        k = m
        for p in (2, 3, 5, 7, 11):
            while k % p == 0:
                k //= p
        if k == 1:
            return m
    return n

"""Synchronous averages of order-domain signals: over revolutions (a reshape: whole revolutions
of a whole number of samples) and at a period that is not a whole number of samples (the
cage period, by cubic-spline resampling of each period).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy.interpolate import CubicSpline

from orbitrig.analysis.errors import SignalError
from orbitrig.analysis.splines import UniformSpline


def synchronous_average(values: np.ndarray, samples_per_rev: int) -> tuple[np.ndarray, np.ndarray]:
    """Average over revolutions (the revolution-periodic part) and the residual.

    ``values``: whole revolutions of ``samples_per_rev`` samples. Returns the pattern of one
    revolution (samples_per_rev,) and ``values`` minus the pattern repeated."""
    v = np.asarray(values)
    n = v.shape[0] // samples_per_rev
    if n < 1 or n * samples_per_rev != v.shape[0]:
        raise SignalError(f"synchronous average needs whole revolutions of {samples_per_rev} "
                          f"samples, got {v.shape[0]} samples")
    whole = v.reshape(n, samples_per_rev, *v.shape[1:])
    pattern = whole.mean(axis=0)
    return pattern, (whole - pattern).reshape(v.shape)


@dataclass
class PeriodicAverage:
    """Synchronous average at a period that is not a whole number of samples.

    ``pattern``: one period resampled on ``samples_per_period`` points (phase 0 to 1, end
    excluded); ``n_periods`` averaged; ``period_samples``: the period in original samples
    (float); ``on_grid``: the pattern repeated on the original samples (computed when first
    asked for)."""

    pattern: np.ndarray
    n_periods: int
    period_samples: float
    samples_per_period: int
    n_samples: int
    _on_grid: np.ndarray | None = field(default=None, repr=False)

    @property
    def on_grid(self) -> np.ndarray:
        """The average repeated over the original samples (periodic cubic spline of the
        pattern at each sample's phase)."""
        if self._on_grid is None:
            m = self.samples_per_period
            closed = np.concatenate([self.pattern, self.pattern[:1]], axis=0)
            periodic = CubicSpline(np.arange(m + 1, dtype=float), closed, axis=0,
                                   bc_type="periodic")
            idx = np.arange(self.n_samples, dtype=float)
            self._on_grid = periodic(np.mod(idx / self.period_samples, 1.0) * m)
        return self._on_grid


def periodic_average(values: np.ndarray, period_samples: float,
                     samples_per_period: int | None = None) -> PeriodicAverage:
    """Synchronous average of a uniformly sampled signal at a period of ``period_samples``
    samples (any positive real): the signal is resampled (cubic spline) on an integer number of
    points per period and averaged over the whole periods."""
    v = np.asarray(values)
    if not period_samples >= 4:
        raise SignalError(f"period must span at least 4 samples, got {period_samples:.3f}")
    n_per = int(math.floor(v.shape[0] / period_samples * (1 - 1e-12)))
    if n_per < 1:
        raise SignalError(f"signal ({v.shape[0]} samples) is shorter than one period "
                          f"({period_samples:.1f} samples); record longer")
    m = samples_per_period or int(math.ceil(period_samples))
    if v.shape[0] < 4:
        raise SignalError(f"periodic average: needs at least 4 samples, got {v.shape[0]}")
    pattern = UniformSpline(v).period_mean(period_samples / m, n_per, m)
    return PeriodicAverage(pattern=pattern, n_periods=n_per, period_samples=float(period_samples),
                           samples_per_period=m, n_samples=int(v.shape[0]))

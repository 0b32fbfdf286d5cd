"""The smooth angle–time fit."""

from __future__ import annotations

import numpy as np
import pytest

from orbitrig.calibration.errors import EdgeDataError
from orbitrig.calibration.speed import PENALTY, SmoothFitter, fit_smooth


def _data(n=20000, span=4.0, seed=0):
    rng = np.random.default_rng(seed)
    t = np.sort(rng.uniform(0, span, n))
    y = 52.36 * t + 0.08 * np.sin(2 * np.pi * 0.9 * t + 0.3) + 0.03 * np.sin(2 * np.pi * 1.7 * t)
    dy = 52.36 + 0.08 * 2 * np.pi * 0.9 * np.cos(2 * np.pi * 0.9 * t + 0.3) \
        + 0.03 * 2 * np.pi * 1.7 * np.cos(2 * np.pi * 1.7 * t)
    return t, y, dy


def test_follows_a_slow_fluctuation_to_the_cubic_spline_bound():
    t, y, dy = _data()
    f = fit_smooth(t, y, 0.036)
    # (2π f h)^4/384 · amplitude for the 1.7 Hz term is 2.2e-6 rad; the fit is a bit better
    assert np.max(np.abs(f(t) - y)) < 3e-6
    assert np.max(np.abs(f.derivative(t) - dy)) < 1e-3


def test_a_gap_without_samples_stays_well_posed():
    t, y, _ = _data()
    keep = (t < 1.5) | (t > 2.1)
    f = fit_smooth(t[keep], y[keep], 0.036)
    assert np.all(np.isfinite(f(t)))
    assert np.max(np.abs(f(t[keep]) - y[keep])) < 3e-6


def test_extra_regressors_are_fitted_jointly_and_left_out_of_the_smooth_part():
    t, y, _ = _data()
    a = 52.36 * t
    extra = np.stack([np.cos(a), np.sin(a)])
    f = fit_smooth(t, y + 1e-4 * np.cos(a) - 2e-4 * np.sin(a), 0.036 * 1.1, extra=extra)
    assert np.allclose(f.extra_coef, [1e-4, -2e-4], atol=2e-7)
    assert np.max(np.abs(f(t) - y)) < 1e-5


@pytest.mark.parametrize("bad", [{"t": np.arange(5.0)}, {"h": 0.0}])
def test_bad_input_is_refused_with_a_named_error(bad):
    t = bad.get("t", np.linspace(0, 1, 100))
    with pytest.raises(EdgeDataError, match="fit_smooth"):
        fit_smooth(t, t.copy(), bad.get("h", 0.1))


def test_a_fitter_refits_new_values_as_a_fresh_fit_does():
    """The backfitting reuses one factorised fitter for many values at the same samples."""
    t, y, _ = _data()
    a = 52.36 * t
    extra = np.stack([np.cos(a), np.sin(a)])
    fitter = SmoothFitter(t, 0.036, extra=extra)
    for k in range(3):
        yk = y + 1e-4 * k * np.sin(3.1 * a)
        fresh = fit_smooth(t, yk, 0.036, extra=extra)
        again = fitter.fit(yk)
        assert np.allclose(again(t), fresh(t), rtol=0, atol=1e-12)
        assert np.allclose(again.extra_coef, fresh.extra_coef, rtol=0, atol=1e-15)
        assert np.allclose(fitter.residual(again, yk), fresh(t) - yk, rtol=0, atol=1e-12)


def test_samples_out_of_time_order_give_the_same_fit():
    t, y, _ = _data(n=5000)
    w = 1.0 + 0.5 * np.cos(7.0 * t)
    order = np.random.default_rng(4).permutation(t.size)
    f = fit_smooth(t, y, 0.036, weights=w)
    g = fit_smooth(t[order], y[order], 0.036, weights=w[order])
    assert np.allclose(g(t), f(t), rtol=0, atol=1e-11)
    fitter = SmoothFitter(t[order], 0.036, weights=w[order])
    r = fitter.residual(fitter.fit(y[order]), y[order])
    assert np.allclose(r, f(t[order]) - y[order], rtol=0, atol=1e-11)


def test_the_compiled_normal_equations_equal_the_dense_least_squares():
    """The banded assembly (interval sums, vectorised) against the dense design matrix."""
    rng = np.random.default_rng(2)
    t = np.sort(rng.uniform(0.0, 1.0, 3000))
    y = np.sin(5.0 * t) + 0.01 * rng.normal(size=t.size)
    w = rng.uniform(0.5, 1.5, t.size)
    x = np.stack([np.cos(40.0 * t)])
    f = fit_smooth(t, y, 0.1, weights=w, extra=x)
    # dense: the trend first (as the fit does), then B-splines and the regressor, penalised
    tc = t - t[0]
    sl, ic = np.polyfit(tc, y, 1, w=np.sqrt(w))
    r = y - (sl * tc + ic)
    n_int = f.coef.size - 3
    u = tc / f.h
    j = np.clip(np.floor(u).astype(int), 0, n_int - 1)
    s = u - j
    B = np.zeros((t.size, n_int + 3))
    for p, b in enumerate([(1 - s) ** 3 / 6, (3 * s ** 3 - 6 * s ** 2 + 4) / 6,
                           (-3 * s ** 3 + 3 * s ** 2 + 3 * s + 1) / 6, s ** 3 / 6]):
        B[np.arange(t.size), j + p] = b
    A = np.column_stack([B, x.T])
    D = np.diff(np.eye(n_int + 3), 2, axis=0)
    P = np.zeros((A.shape[1], A.shape[1]))
    P[:n_int + 3, :n_int + 3] = PENALTY * np.mean(np.sum(w[:, None] * B ** 2, axis=0)) * D.T @ D
    sol = np.linalg.solve(A.T @ (w[:, None] * A) + P, A.T @ (w * r))
    assert np.allclose(f.coef, sol[:-1], rtol=0, atol=1e-9)
    assert np.allclose(f.extra_coef, sol[-1:], rtol=0, atol=1e-9)

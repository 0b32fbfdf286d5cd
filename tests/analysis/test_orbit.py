"""Orbit reconstruction numerics (Eq. 11–17) on synthetic arrays with exact geometry."""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest

from orbitrig.analysis.errors import IllConditionedLayoutWarning, LayoutError, SignalError
from orbitrig.analysis.orbit import (check_layout, edge_gaps, exact_readings, layout_condition,
                            linear_readings, position_matrix, reconstruct, solve_exact,
                            solve_linear)
from tests.analysis.analysis_synthetic import SynthMotion, SynthRig, edges

R = 0.040
DEG120 = np.radians([0.0, 120.0, 240.0])


def test_position_matrix_of_120_deg_layout_is_the_papers():
    s = math.sqrt(3) / 2
    expected = np.array([[1, 0, -1], [1, s, 0.5], [1, -s, 0.5]])
    np.testing.assert_allclose(position_matrix(DEG120), expected, atol=1e-15)
    assert layout_condition(DEG120) == pytest.approx(math.sqrt(2), rel=1e-12)


def test_layout_errors_and_ill_conditioning_warning():
    with pytest.raises(LayoutError, match="at least 3"):
        check_layout(np.radians([0.0, 90.0]))
    with pytest.raises(LayoutError, match="'b' and 'c' are at the same angle"):
        check_layout(np.radians([0.0, 90.0, 450.0]), names=["a", "b", "c"])
    with pytest.warns(IllConditionedLayoutWarning, match="ill-conditioned"):
        cond = check_layout(np.radians([0.0, 20.0, 40.0]))
    assert cond > 10
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert check_layout(np.radians([0.0, 100.0, 215.0])) < 3


@pytest.mark.parametrize("angles_deg", [(0, 120, 240), (10, 100, 215), (0, 45, 160, 270)])
def test_linear_inversion_inverts_the_linear_model(angles_deg):
    th = np.radians(angles_deg)
    rng = np.random.default_rng(1)
    theta0 = rng.uniform(0, 100, 50)
    x, y = rng.normal(0, 1e-5, (2, 50))
    t0, xs, ys = solve_linear(linear_readings(theta0, x, y, th, R), th, R)
    np.testing.assert_allclose(t0, theta0, atol=1e-12)
    np.testing.assert_allclose(xs, x, atol=1e-17)
    np.testing.assert_allclose(ys, y, atol=1e-17)


def test_linear_inversion_error_is_second_order_and_exact_inversion_removes_it():
    th = np.radians([10.0, 100.0, 215.0])
    phi = np.linspace(0, 2 * np.pi, 60)
    for z in (10e-6, 1e-3):
        x, y = z * np.cos(phi), z * np.sin(phi)
        theta0 = np.linspace(0, 30, phi.size)
        m = exact_readings(theta0, x, y, th, R)
        _, xl, yl = solve_linear(m - th[:, None], th, R)
        err_lin = np.max(np.hypot(xl - x, yl - y))
        assert err_lin < 3 * z * z / R          # Eq. 12 drops terms of order Z²/R
        assert err_lin > 0.05 * z * z / R
        t0, xe, ye, it = solve_exact(m, th, R)
        assert np.max(np.hypot(xe - x, ye - y)) < 1e-13
        np.testing.assert_allclose(t0, theta0, atol=1e-12)
        assert it <= 8


def test_least_squares_with_more_sensors_averages_noise():
    rng = np.random.default_rng(7)
    n = 4000
    theta0 = np.linspace(0, 50, n)
    x, y = rng.normal(0, 3e-6, (2, n))
    errs = {}
    for k in (3, 6):
        th = np.arange(k) * 2 * np.pi / k
        m = exact_readings(theta0, x, y, th, R) - th[:, None] + rng.normal(0, 1e-6, (k, n))
        _, xs, ys = solve_linear(m, th, R)
        errs[k] = np.std(xs - x)
    # noise gain of the x estimate: √(2/K)·R·σ for K evenly spaced sensors
    assert errs[3] == pytest.approx(math.sqrt(2 / 3) * R * 1e-6, rel=0.1)
    assert errs[6] == pytest.approx(math.sqrt(2 / 6) * R * 1e-6, rel=0.1)


def _truth_about_mean(motion, o):
    x, y = motion.xy(o.t)
    return x - x[o.valid].mean(), y - y[o.valid].mean()


@pytest.mark.parametrize("angles_deg,epr", [((0, 120, 240), 768), ((10, 100, 215), 512),
                                            ((0, 70, 180, 290), 768)])
def test_reconstruct_from_quantised_edges(angles_deg, epr):
    motion = SynthMotion(defect_deg=200)
    rig = SynthRig(angles_deg=angles_deg, edges_per_rev=epr)
    times, angles = edges(motion, rig, 1.5)
    o = reconstruct(times, angles, rig.angles_rad, rig.radius_m, names=["a", "b", "c", "d"][
        :len(angles_deg)])
    x, y = _truth_about_mean(motion, o)
    # 80 MHz quantisation: ≈ ω·12.5 ns/√12 per edge ≈ 0.2 µrad, i.e. nanometres of orbit
    assert np.std(o.x - x) < 0.01 * np.std(x)
    assert np.std(o.y - y) < 0.01 * np.std(y)
    assert np.std(o.x - x) < 20e-9
    assert o.valid.all()
    assert o.rate_hz == pytest.approx(epr * motion.rev_hz, rel=0.02)
    assert o.condition_number == pytest.approx(layout_condition(rig.angles_rad))
    # θ0 follows the shaft up to a constant (each sensor's origin is arbitrary)
    d = o.theta0 - motion.theta0(o.t)
    assert np.std(d) < 1e-6


def test_reconstruct_without_quantisation_is_limited_by_interpolation_only():
    motion = SynthMotion()
    rig = SynthRig(clock_hz=None)
    times, angles = edges(motion, rig, 1.0)
    o = reconstruct(times, angles, rig.angles_rad, rig.radius_m)
    x, y = _truth_about_mean(motion, o)
    assert np.std(o.x - x) < 2e-4 * np.std(x)
    pchip = reconstruct(times, angles, rig.angles_rad, rig.radius_m, method="pchip")
    assert np.std(pchip.x - x) > np.std(o.x - x)   # why cubic is the default


def test_exact_option_removes_linearisation_error_of_large_orbits():
    # 0.4 mm runout on a 10 mm reading radius: Eq. 12 is off by ~Z²/R = 16 µm
    motion = SynthMotion(runout_m=0.4e-3, ellipse_m=0.0, pulse_m=0.0, fluct=0.0)
    rig = SynthRig(radius_m=0.010, clock_hz=None)
    times, angles = edges(motion, rig, 1.2)
    lin = reconstruct(times, angles, rig.angles_rad, rig.radius_m)
    xt, yt = motion.xy(lin.t)
    centre = (float(xt.mean()), float(yt.mean()))
    ex = reconstruct(times, angles, rig.angles_rad, rig.radius_m, exact=True, centre_m=centre)
    err_lin = np.max(np.hypot(lin.x + centre[0] - xt, lin.y + centre[1] - yt))
    err_ex = np.max(np.hypot(ex.x - xt, ex.y - yt))
    assert err_lin > 5e-6
    assert err_ex < 1e-8
    assert ex.exact and not lin.exact


def test_edge_gap_flags_common_samples_invalid():
    motion = SynthMotion()
    rig = SynthRig()
    times, angles = edges(motion, rig, 1.0)
    keep = np.ones(times[1].size, bool)
    keep[3000:3050] = False             # 50 edges lost on sensor 1
    gap = (times[1][2999], times[1][3050])
    times[1], angles[1] = times[1][keep], angles[1][keep]
    np.testing.assert_allclose(edge_gaps(times[1]), [gap])
    o = reconstruct(times, angles, rig.angles_rad, rig.radius_m)
    inside = (o.t > gap[0]) & (o.t < gap[1])
    assert inside.any() and not o.valid[inside].any() and o.valid[~inside].all()
    s = o.longest_valid()
    assert not inside[s].any()
    assert any("edge gaps" in w for w in o.warnings)


def test_bad_inputs_raise_signal_errors():
    motion = SynthMotion()
    rig = SynthRig()
    times, angles = edges(motion, rig, 0.3)
    bad = [t.copy() for t in times]
    bad[2][10] = bad[2][9]
    with pytest.raises(SignalError, match="sensor 'c'.*not strictly increasing"):
        reconstruct(bad, angles, rig.angles_rad, rig.radius_m, names=["a", "b", "c"])
    with pytest.raises(SignalError, match="must match"):
        reconstruct(times[:2], angles, rig.angles_rad, rig.radius_m)
    with pytest.raises(SignalError, match="do not overlap"):
        reconstruct([times[0], times[1] + 10, times[2]], angles, rig.angles_rad, rig.radius_m)
    with pytest.raises(LayoutError, match="radius"):
        reconstruct(times, angles, rig.angles_rad, 0.0)

"""Angle sensors and the iC-MQ interpolator: exact geometry (Eq. 10-11), the tabulated static
error, exact crossing times, hysteresis, minimum transition distance, sampling mode, and the
truth signature (orbitrig.sim.sensor, orbitrig.sim.crossing_kernels,
orbitrig.sim.icmq_model)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from orbitrig.sim.crossing_kernels import material_angles, track, track_sampled
from orbitrig.sim.emulation import Emulation
from orbitrig.sim.encoder import Ring
from orbitrig.sim.hashed_noise import normal_table
from orbitrig.sim.hermite_kernels import hermite
from orbitrig.sim.icmq_model import (Interpolator, cancel_same_cycle, min_distance, pin_levels,
                                     pin_toggles)
from orbitrig.sim.sensor import AngleSensor, SensorErrors
from tests.sim.test_scenario import QUIET, quiet_scenario

W500 = 500 * math.pi / 30          # rad/s


def _sensor(angle_deg: float = 0.0, ring: Ring | None = None, errors: SensorErrors | None = None,
            **interp) -> AngleSensor:
    ring = ring or Ring.build(48, 0.04, signature_rms_rad=3e-4, distortion_rad=(1.5e-4, 5e-5),
                              eccentricity_m=5e-6, seed=2)
    errors = errors or SensorErrors(0.004, -0.003, 0.005, 0.3)
    return AngleSensor("s", math.radians(angle_deg), ring, Interpolator(8, **interp), errors)


def _run(sc, duration_s: float, step_s: float = 0.05) -> Emulation:
    em = Emulation(sc, record_edges=True, truth=False)
    em.arm(sc.rig.core_registers())
    end = int(duration_s * em.clock)
    while em.now < end:
        em.advance(min(em.now + int(step_s * em.clock), end))
    return em


# --- the static reading --------------------------------------------------------------------
def test_the_tabulated_static_error_matches_the_direct_model() -> None:
    s = _sensor()
    a = np.random.default_rng(1).uniform(-50, 50, 20000)
    v0, d0 = s.static_error(a)
    v1, d1 = s.table_error(a)
    assert np.max(np.abs(v0 - v1)) < 1e-12           # rad
    assert np.max(np.abs(d0 - d1)) < 1e-6 * np.max(np.abs(d0))


def test_interpolation_error_is_periodic_in_the_pole_pitch() -> None:
    s = _sensor(ring=Ring.build(48, 0.04, signature_rms_rad=0.0, distortion_rad=(),
                                eccentricity_m=0.0))
    b = np.linspace(0, 0.2, 777)
    pitch = 2 * np.pi / (2 * 48)                     # AMR: one sine period per pole
    e0, _ = s.interpolation_error(b)
    e1, _ = s.interpolation_error(b + pitch)
    assert np.allclose(e0, e1, atol=1e-15) and np.ptp(e0) > 0
    # an offset gives the first harmonic of the sine period, gain/phase the second
    n = 4096
    beta = np.arange(n) * pitch / n
    spec = np.abs(np.fft.rfft(s.interpolation_error(beta)[0])) / n
    assert spec[1] > 10 * spec[5] and spec[2] > 10 * spec[5]


# --- geometry: Eq. 10-11 --------------------------------------------------------------------
@pytest.mark.parametrize("angle_deg", [0.0, 120.0, 240.0, 33.0])
def test_material_angle_follows_eq_11_exactly(angle_deg: float) -> None:
    ring = Ring.build(48, 0.04, signature_rms_rad=0.0, distortion_rad=(), eccentricity_m=0.0)
    s = _sensor(angle_deg, ring)
    thk, R = math.radians(angle_deg), 0.04
    rng = np.random.default_rng(4)
    Z = rng.uniform(0, 400e-6, 50)
    phi = rng.uniform(0, 2 * np.pi, 50)
    th0 = rng.uniform(0, 100, 50)
    X, Y = Z * np.cos(phi), Z * np.sin(phi)
    got = s.material_angle(th0, X, Y)
    xt, yt = Z * np.cos(phi - thk), Z * np.sin(phi - thk)          # the paper's x̃, ỹ
    theta_star = thk - np.arctan(yt / (R - xt))                    # Eq. 11
    assert np.allclose(got, th0 + theta_star, rtol=0, atol=1e-13)  # m_k = θ0 + θ_k* (Eq. 14)
    first = thk + (X * math.sin(thk) - Y * math.cos(thk)) / R      # rows [1, sin, −cos] of P
    assert np.max(np.abs(theta_star - first)) < 2 * (Z.max() / R) ** 2
    # the compiled kernel gives the same angle and its exact rate
    geo = s.geometry()[None, :].copy()
    v = np.zeros_like(Z)
    al, dal = material_angles(th0, np.full_like(Z, W500), X, v, Y, v, geo)
    assert np.allclose(al[0], got, rtol=0, atol=1e-13) and np.allclose(dal[0], W500)


def test_a_static_offset_shifts_each_sensors_edges_as_eq_11_predicts() -> None:
    """Through the whole chain: the same quiet scenario with and without a static offset Z at
    φ; at constant speed every edge of sensor k moves by −(θ_k*(Z, φ) − θ_k)/ω."""
    Z, phi = 150e-6, math.radians(40.0)
    base = quiet_scenario()
    moved = quiet_scenario(motion=f"offset_x_m = {Z * math.cos(phi)!r}\n"
                                  f"offset_y_m = {Z * math.sin(phi)!r}\n")
    a, b = _run(base, 0.06), _run(moved, 0.06)
    R = base.rig.encoder.radius_m
    for sen in base.rig.sensors:
        t0, _ = a.edges_seen(sen.channel)
        t1, c1 = b.edges_seen(sen.channel)
        thk = sen.angle_rad
        shift = math.atan(Z * math.sin(phi - thk) / (R - Z * math.cos(phi - thk))) / W500
        n = min(t0.size, t1.size) - 2
        # the offset can move the first edge across t = 0: align on the same ring edge
        m = int(round((t1[0] - t0[0] - shift) * W500 * 768 / (2 * np.pi)))
        d = t1[max(-m, 0):][:n] - t0[max(m, 0):][:n]
        assert np.allclose(d, shift, atol=2e-12), sen.name
        assert np.array_equal(c1, np.ceil(t1 * 80e6).astype(np.int64))


# --- exact crossings ------------------------------------------------------------------------
def _residual(s: AngleSensor, al, dal, dt, nz, t, q, q0, h2):
    u = t / dt
    i = np.floor(u).astype(int)
    f = u - i
    a = hermite(al[i], al[i + 1], dal[i] * dt, dal[i + 1] * dt, f)[0]
    c = s.K * (a + s.static_error(a)[0] + nz[i] + (nz[i + 1] - nz[i]) * f)
    prev = np.concatenate(([q0], q[:-1]))
    level = np.where(q > prev, q + h2, q + 1 - h2)
    return c - level


def test_crossing_times_are_exact_on_the_continuous_reading() -> None:
    s = _sensor(errors=SensorErrors(0.004, -0.003, 0.005, 0.3, noise_rad=2e-6))
    dt, n = 1e-4, 3000
    t = np.arange(n + 1) * dt
    wob = 0.02 * np.sin(2 * np.pi * 7 * t)
    th = W500 * t + wob
    om = W500 + 0.02 * 2 * np.pi * 7 * np.cos(2 * np.pi * 7 * t)
    x = 30e-6 * np.cos(3 * th)
    vx = -90e-6 * np.sin(3 * th) * om
    y = np.zeros_like(t)
    al, dal = material_angles(th, om, x, vx, y, y, s.geometry()[None, :].copy())
    nz = 2e-6 * np.random.default_rng(0).standard_normal(n + 1)
    q0 = int(math.floor(s.K * (al[0, 0] + s.static_error(al[0, :1])[0][0] + nz[0])))
    st = np.array([q0, 0])
    tt, qq, xx = track(0, n, 1, dt, al[0], dal[0], s.K, s.h / 2, s.table_v, s.table_d,
                       s.table_inv_h, s.s2max, nz, 3, st)
    assert tt.size > 3000 and xx.all() and np.all(np.diff(tt) > 0)
    res = _residual(s, al[0], dal[0], dt, nz, tt, qq, q0, s.h / 2)
    slope = s.K * W500
    assert np.max(np.abs(res)) / slope < 1e-12          # seconds
    # placement without solving (B transitions when only A is captured) is within 10 ns
    tt1, qq1, xx1 = track(0, n, 1, dt, al[0], dal[0], s.K, s.h / 2, s.table_v, s.table_d,
                          s.table_inv_h, s.s2max, nz, 1, np.array([q0, 0]))
    assert np.array_equal(qq1, qq) and np.all(
        xx1 == ((np.maximum(qq, np.r_[q0, qq[:-1]]) & 1) == 0))
    assert np.max(np.abs(tt1 - tt)) < 1e-8


# --- hysteresis -----------------------------------------------------------------------------
def _dither(s: AngleSensor, amp_states: float):
    """Reading dithering around the switching point between states q and q+1."""
    dt, n = 1e-4, 2000
    t = np.arange(n + 1) * dt
    f = 50.0
    q = 1000
    al = (q + 1) / s.K + amp_states / s.K * np.sin(2 * np.pi * f * t)
    dal = amp_states / s.K * 2 * np.pi * f * np.cos(2 * np.pi * f * t)
    st = np.array([q + 1, 0])                           # c(0) = q + 1 exactly
    nz = np.zeros(n + 1)
    tt, qq, _ = track(0, n, 1, dt, al, dal, s.K, s.h / 2, s.table_v, s.table_d, s.table_inv_h,
                      s.s2max, nz, 3, st)
    return tt, qq, q, al, dal, dt, nz


def test_hysteresis_suppresses_a_dither_smaller_than_it() -> None:
    s = _sensor(ring=Ring.build(48, 0.04, signature_rms_rad=0.0, distortion_rad=(),
                                eccentricity_m=0.0), errors=SensorErrors(), hysteresis_deg=2.0)
    h = s.h
    assert h == pytest.approx(2.0 / 360 * 16)          # 4·IPF states per sine period
    tt, qq, *_ = _dither(s, 0.49 * h)
    assert tt.size == 0
    tt, qq, q, al, dal, dt, nz = _dither(s, 0.51 * h)
    assert tt.size == 19                                # down at 3/4 period, then every half
    assert set(qq.tolist()) == {q, q + 1}
    res = _residual(s, al, dal, dt, nz, tt, qq, q + 1, h / 2)
    assert np.max(np.abs(res)) < 1e-9                   # at q+1−h/2 going down, q+1+h/2 up


def test_forward_transitions_lag_by_half_the_hysteresis() -> None:
    ring = Ring.build(48, 0.04, signature_rms_rad=0.0, distortion_rad=(), eccentricity_m=0.0)
    s = _sensor(ring=ring, errors=SensorErrors(), hysteresis_deg=3.0)
    dt, n = 1e-4, 500
    t = np.arange(n + 1) * dt
    al, dal = 0.3 + W500 * t, np.full(n + 1, W500)
    st = np.array([int(math.floor(s.K * 0.3)), 0])
    tt, qq, _ = track(0, n, 1, dt, al, dal, s.K, s.h / 2, s.table_v, s.table_d, s.table_inv_h,
                      s.s2max, np.zeros(n + 1), 3, st)
    assert np.allclose(0.3 + W500 * tt, (qq + s.h / 2) / s.K, atol=1e-13)


# --- minimum transition distance -----------------------------------------------------------
def test_min_distance_spaces_a_burst_and_keeps_slow_transitions() -> None:
    t_in = np.array([0.0, 1e-7, 2e-7, 3e-7, 1e-5, 1.05e-5])
    out, last = min_distance(t_in, -math.inf, 1e-6)
    assert np.allclose(out, [0.0, 1e-6, 2e-6, 3e-6, 1e-5, 1.1e-5])
    assert last == out[-1]
    out2, _ = min_distance(np.array([2e-5]), last, 1e-6)        # carried across calls
    assert out2[0] == 2e-5
    out3, _ = min_distance(np.array([1.15e-5]), last, 1e-6)
    assert out3[0] == pytest.approx(1.2e-5)


def test_min_transition_distance_limits_the_output_rate_through_the_chain() -> None:
    t_min = 100e-6        # longer than the 78 µs between transitions at 500 rpm: it binds
    sc = quiet_scenario(sensor_extra=f"min_transition_s = {t_min}\n")
    em = _run(sc, 0.05)
    tau, cyc = em.edges_seen(0)
    gaps = np.diff(tau)
    assert np.all(gaps >= 2 * t_min - 1e-12)             # A edges: a B transition between
    assert np.allclose(gaps[5:], 2 * t_min, atol=1e-12)  # saturated: the output lags
    assert tau.size < 0.05 * W500 * 768 / (2 * np.pi)


# --- pins -----------------------------------------------------------------------------------
def test_quadrature_pattern_and_toggles() -> None:
    a, b, z = pin_levels(np.arange(8), 16)
    assert a.tolist() == [1, 1, 0, 0, 1, 1, 0, 0]        # A = 1100
    assert b.tolist() == [1, 0, 0, 1, 1, 0, 0, 1]        # B = 1001
    assert z.tolist() == [1, 0, 0, 0, 0, 0, 0, 0]
    # up to 3, back down to −1, up to 0: the boundaries crossed are 1 2 3 3 2 1 0 0
    at, bt, zt = pin_toggles(np.array([1, 2, 3, 2, 1, 0, -1, 0]), 0, 16)
    assert at.tolist() == [False, True, False, False, True, False, True, True]
    assert bt.tolist() == [not v for v in at.tolist()]
    assert zt.tolist() == [True, False, False, False, False, True, True, True]
    assert cancel_same_cycle(np.array([1, 2, 2, 3, 3, 3, 7])).tolist() == [1, 3, 7]


# --- sampling mode --------------------------------------------------------------------------
def test_sampling_mode_moves_at_the_sample_instants() -> None:
    s = _sensor(mode="sampling", sample_rate_hz=100e3, latency_s=2e-6)
    dt, n = 1e-4, 1000
    t = np.arange(n + 1) * dt
    al, dal = 0.1 + W500 * t, np.full(n + 1, W500)
    st = np.array([int(math.floor(s.K * (0.1 + s.static_error(np.array([0.1]))[0][0]))), 0])
    tt, qq = track_sampled(0, n, dt, al, dal, s.K, s.h / 2, s.table_v, s.table_d,
                           s.table_inv_h, 0.0, 1, normal_table(), st, 100e3, 3e-6, 2e-6)
    k = (tt - 3e-6 - 2e-6) * 100e3
    assert np.allclose(k, np.round(k), atol=1e-6) and tt.size > 1000
    assert st[1] == 10000                               # next sample: the window's end


# --- the truth signature --------------------------------------------------------------------
def test_truth_signature_matches_the_edges_of_a_centred_shaft() -> None:
    """Ring signature, eccentricity and sin/cos errors on, shaft centred at constant speed, no
    noise: edge n of sensor k happens at θ0 + θ_k = nominal_n + signature[n mod N]."""
    sc = quiet_scenario(encoder_extra="signature_rms_rad = 3e-4\ndistortion_rad = [1e-4]\n"
                                      "eccentricity_m = 8e-6\n",
                        sensor_extra="offset_sin = 0.004\ngain_mismatch = 0.003\n")
    em = _run(sc, 0.16)                                  # more than one revolution
    sig = em.signature()
    b0 = em.first_edge_boundary()
    for s in em.sensors:
        tau, _ = em.edges_seen(s.channel)
        n = np.arange(tau.size)
        assert sig[s.name].size == sc.rig.edges_per_rev(s.name) == 768
        true = W500 * tau + s.angle_rad
        nominal = (b0[s.name] + 2 * n) / s.K
        assert np.allclose(true - nominal, sig[s.name][n % 768], rtol=0, atol=1e-10), s.name
    assert np.std(sig["s0"]) > 1e-4


def test_sampling_mode_through_the_chain() -> None:
    sc = quiet_scenario(sensor_extra="mode = \"sampling\"\nlatency_s = 1e-6\n")
    em = _run(sc, 0.05)
    for s in em.sensors:
        tau, _ = em.edges_seen(s.channel)
        k = (tau - 1e-6 - s.sample_phase_s) * 100e3
        assert tau.size > 300 and np.allclose(k, np.round(k), atol=1e-5), s.name


def test_a_ramp_from_standstill_counts_every_edge_without_chatter() -> None:
    """0 → 500 rpm in 0.2 s with reading noise: the edge count follows the angle turned, and
    hysteresis keeps the noise at standstill from toggling the output."""
    sc = quiet_scenario(base={**QUIET, "run": "duration_s = 0.3\nseed = 4\n"},
                        run="speed_profile = [[0.0, 0.0], [0.2, 500.0]]\n",
                        sensor_extra="noise_rad = 4e-6\n")
    em = _run(sc, 0.3)
    turned = 0.5 * W500 * 0.2 + W500 * 0.1                    # rad
    for s in em.sensors:
        tau, _ = em.edges_seen(s.channel)
        assert abs(tau.size - turned * 768 / (2 * np.pi)) <= 2, s.name
        assert np.all(np.diff(tau) > 0)

"""The encoder ring: pitch errors, field distortion, eccentricity (orbitrig.sim.encoder)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from orbitrig.sim.encoder import Ring
from orbitrig.sim.errors import ModelError
from orbitrig.sim.icmq_model import Interpolator
from orbitrig.sim.sensor import AngleSensor, SensorErrors


def _ring(**kw) -> Ring:
    args = dict(signature_rms_rad=4e-4, distortion_rad=(1e-4, 3e-5), eccentricity_m=0.0, seed=3)
    args.update(kw)
    return Ring.build(48, 0.04, **args)


def test_pitch_errors_have_the_configured_rms_and_zero_mean() -> None:
    r = _ring()
    assert r.pitch_errors.size == 96                      # one per pole
    assert np.sqrt(np.mean(r.pitch_errors ** 2)) == pytest.approx(4e-4, rel=1e-12)
    assert abs(r.pitch_errors.mean()) < 1e-18


def test_the_ring_is_fixed_by_its_seed() -> None:
    a, b, c = _ring(seed=7), _ring(seed=7), _ring(seed=8)
    assert np.array_equal(a.pitch_errors, b.pitch_errors)
    assert np.array_equal(a.distortion_phase, b.distortion_phase)
    assert not np.array_equal(a.pitch_errors, c.pitch_errors)


def test_field_error_passes_through_minus_the_pitch_errors_at_the_boundaries() -> None:
    r = _ring(distortion_rad=())
    boundaries = np.arange(96) * (2 * np.pi / 96)
    s, _ = r.field_error(boundaries)
    assert np.allclose(s, -r.pitch_errors, atol=1e-16)


def test_field_error_is_periodic_and_its_derivative_is_exact() -> None:
    r = _ring()
    a = np.random.default_rng(0).uniform(0, 2 * np.pi, 500)
    s0, d0 = r.field_error(a)
    s1, _ = r.field_error(a + 2 * np.pi * 3)
    assert np.allclose(s0, s1, atol=1e-15)
    h = 1e-7
    fd = (r.field_error(a + h)[0] - r.field_error(a - h)[0]) / (2 * h)
    assert np.allclose(fd, d0, atol=1e-6 * np.abs(d0).max())


def test_distortion_harmonics_sit_at_multiples_of_the_pole_frequency() -> None:
    r = _ring(signature_rms_rad=0.0, distortion_rad=(1e-4, 3e-5))
    n = 96 * 64
    a = np.arange(n) * (2 * np.pi / n)
    spec = np.abs(np.fft.rfft(r.field_error(a)[0])) * 2 / n
    assert spec[96] == pytest.approx(1e-4, rel=1e-9)       # harmonic 1 of the 96 poles
    assert spec[192] == pytest.approx(3e-5, rel=1e-9)
    others = np.delete(spec, [96, 192])
    assert others.max() < 1e-15


def test_eccentricity_is_a_once_per_revolution_error_shifted_by_each_sensor_angle() -> None:
    """A centred shaft turning a ring whose magnetic centre is off by e (towards ring angle β):
    sensor k sees ≈ (e/R)·sin(θ0 + θ_k − β), a once-per-revolution term, the same for every
    sensor up to a phase of θ_k (exact geometry, compared to the first-order form)."""
    e, R = 20e-6, 0.04
    r = Ring.build(48, R, signature_rms_rad=0.0, distortion_rad=(), eccentricity_m=e,
                   eccentricity_deg=30.0, seed=1)
    th = np.arange(3000) * (2 * np.pi / 3000)
    out = []
    for ang in (0.0, 120.0, 240.0):
        s = AngleSensor("s", math.radians(ang), r, Interpolator(8), SensorErrors())
        err = s.material_angle(th, 0.0, 0.0) - (th + math.radians(ang))
        # first order: X sin θk − Y cos θk over R with (X, Y) = e·(cos(β−θ0), sin(β−θ0))
        b = math.radians(30.0) - th
        first = e * (np.cos(b) * math.sin(math.radians(ang))
                     - np.sin(b) * math.cos(math.radians(ang))) / R
        assert np.max(np.abs(err - first)) < 2 * (e / R) ** 2
        out.append(err)
    assert np.ptp(out[0]) == pytest.approx(2 * e / R, rel=1e-3)
    # the 120° sensor sees at θ0 what the 0° sensor sees at θ0 + 120°
    assert np.allclose(out[1], np.roll(out[0], -1000), atol=1e-3 * e / R)


def test_bad_ring_parameters_are_refused() -> None:
    with pytest.raises(ModelError, match="pole_pairs"):
        Ring.build(0, 0.04)
    with pytest.raises(ModelError, match="eccentricity"):
        Ring.build(48, 0.04, eccentricity_m=0.01)

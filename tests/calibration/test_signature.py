"""Signature estimation on synthetic recordings with known truth (tests/calibration/synth.py).

The bounds hold with a wide margin on 4 s recordings (33 revolutions); bench/calibrate.py
measures the estimates on the emulator at 10 s."""

from __future__ import annotations

import numpy as np
import pytest

from orbitrig.calibration.errors import EstimationError
from orbitrig.calibration.period_check import revolution_period
from orbitrig.calibration.procedure import compare_with_truth, estimate_from_edges
from orbitrig.calibration.sensor_track import SensorEdges
from orbitrig.calibration.signature import estimate
from tests.calibration.conftest import edges_of, rig_for, truth_of
from tests.calibration.synth import SynthConfig, generate

#: bound on the RMS error (mean and order 1 removed) on 4 s of synthetic data; measured ≈ 0.1 µrad
#: healthy (both methods), and with the defect ≈ 0.1 µrad joint, 0.6–1.2 µrad single
BOUND_RAD = 0.5e-6


def _errors(rig, cfg, sensors, method, **kw):
    est = estimate_from_edges(rig, edges_of(sensors), cfg.start_tick, cfg.clock_hz, method, **kw)
    return est, compare_with_truth(est, truth_of(sensors))


@pytest.mark.parametrize("method", ["single", "joint"])
def test_healthy_recording_gives_the_true_signature(rig, healthy_4s, method):
    cfg, sensors = healthy_4s
    est, err = _errors(rig, cfg, sensors, method)
    for name, e in err.items():
        assert e["rms_rad"] < BOUND_RAD, (name, e)
        assert e["best_shift"] == 0           # the edge bookkeeping lines up with the truth
        assert e["truth_rms_rad"] > 300e-6     # the signature is three orders above the error
    assert est.stats["converged"]


def test_joint_beats_single_and_rejects_the_defect_orbit(rig, defect_4s):
    cfg, sensors = defect_4s
    _, single = _errors(rig, cfg, sensors, "single")
    est, joint = _errors(rig, cfg, sensors, "joint")
    rms_single = np.mean([e["rms_rad"] for e in single.values()])
    rms_joint = np.mean([e["rms_rad"] for e in joint.values()])
    assert max(e["rms_rad"] for e in joint.values()) < BOUND_RAD
    assert rms_single > 2.5 * rms_joint        # measured ≈ 7×
    # the defect's orbit is one direction across the sensors: the GLS weights suppress it
    assert est.stats["joint_variance_ratio"] < 0.1


def test_joint_beats_single_when_healthy(rig, healthy_4s):
    cfg, sensors = healthy_4s
    _, single = _errors(rig, cfg, sensors, "single")
    _, joint = _errors(rig, cfg, sensors, "joint")
    assert np.mean([e["rms_rad"] for e in joint.values()]) < np.mean(
        [e["rms_rad"] for e in single.values()])


def test_exact_without_noise_or_quantisation(rig):
    # nor speed fluctuation (the spline follows it to ~1e-6 rad, of which a few per cent leak)
    # nor runout: a once-per-revolution orbit r adds a genuinely periodic order-2 term of
    # (r/R)²/2 to the angle (≈ 0.05 µrad for 10 µm on R = 40 mm), which no method can remove
    cfg = SynthConfig(duration_s=3.0, noise_rad=0.0, clock_hz=8e12, runout_m=0.0, ellipse_m=0.0,
                      speed_fluct=0.0)
    sensors = generate(cfg)
    for method in ("single", "joint"):
        _, err = _errors(rig, cfg, sensors, method)
        # joint: the resampling onto the uniform angle grid is good to ~1e-9 rad
        assert max(e["rms_rad"] for e in err.values()) < 1e-8, method


def test_uncertainty_describes_the_error(rig, healthy_4s):
    cfg, sensors = healthy_4s
    est, err = _errors(rig, cfg, sensors, "single")
    for name, s in est.sensors.items():
        u = float(np.sqrt(np.mean(s.uncertainty ** 2)))
        assert 0.3 < err[name]["rms_rad"] / u < 3.0, (name, err[name]["rms_rad"], u)


def test_reverse_rotation_is_detected_from_the_sensor_layout(rig):
    cfg = SynthConfig(duration_s=3.0, direction=-1)
    sensors = generate(cfg)
    est, err = _errors(rig, cfg, sensors, "joint")
    assert all(s.direction == -1 for s in est.sensors.values())
    assert max(e["rms_rad"] for e in err.values()) < BOUND_RAD
    meas = [s.measured_angle_deg for s in est.sensors.values()]
    assert np.allclose(meas, [0.0, 120.0, 240.0], atol=0.01)


def test_a_gap_in_the_recording(rig):
    cfg = SynthConfig(duration_s=4.0, gap_s=(1.5, 1.9))
    sensors = generate(cfg)
    est, err = _errors(rig, cfg, sensors, "joint")
    assert est.stats["edges"]["s0"]["runs"] == 2
    assert est.stats["edges"]["s0"]["missing_edges"] > 2500
    assert max(e["rms_rad"] for e in err.values()) < BOUND_RAD
    assert all(e["best_shift"] == 0 for e in err.values())


def test_another_pole_count(rig):
    cfg = SynthConfig(duration_s=3.0, pole_pairs=32)
    rig32 = rig_for(rig, pole_pairs=32)
    sensors = generate(cfg)
    _, err = _errors(rig32, cfg, sensors, "joint")
    assert max(e["rms_rad"] for e in err.values()) < BOUND_RAD


def test_a_rig_file_with_the_wrong_pole_count_is_caught(rig):
    cfg = SynthConfig(duration_s=3.0, pole_pairs=40)
    with pytest.raises(EstimationError, match=r"repeats every 640 edges .*not every 768"):
        _errors(rig, cfg, generate(cfg), "joint")


def test_a_rig_file_with_half_or_twice_the_ring_edges_is_caught(rig):
    for pole_pairs, match in ((24, r"repeats every 384 edges, 1/2 of the 768"),
                              (96, r"repeats every 1536 edges .*not every 768.*2x the edges")):
        cfg = SynthConfig(duration_s=3.0, pole_pairs=pole_pairs)
        with pytest.raises(EstimationError, match=match):
            _errors(rig, cfg, generate(cfg), "joint")


def _pattern_and_pulses(period: int, revs: int, pulse_rms: float, N: int = 768) -> np.ndarray:
    """A per-edge residual: a ring-like pattern repeating every ``period`` edges (unit RMS,
    amplitude ∝ 1/√order) plus a defect's rectangular pulse train at order 6.654 (duty 0.24)
    of RMS ``pulse_rms``, itself periodic every N/6.654 edges, and a little noise."""
    rng = np.random.default_rng(5)
    k = np.arange(1, period // 2)
    spec = (rng.normal(size=k.size) + 1j * rng.normal(size=k.size)) / np.sqrt(k)
    pattern = np.fft.irfft(np.concatenate([[0], spec, [0]]), period)
    n = np.arange(period * revs)
    pulse = (np.mod(6.654 * n / N + 0.3, 1.0) < 0.24).astype(float)
    return (pattern[n % period] / pattern.std() + (pulse - pulse.mean()) / pulse.std() * pulse_rms
            + 0.05 * rng.normal(size=n.size))


@pytest.mark.parametrize("pulse_rms", [1.0, 1.5])
def test_the_period_check_is_not_fooled_by_a_defect_pulse_train(pulse_rms):
    """A defect's orbit as large as the signature: the correlation one lag apart prefers 10
    pulse periods (1154 edges) to the revolution; the agreement over all pairs of revolutions,
    above order P/2, finds the revolution, and still finds a ring of another edge count."""
    r = _pattern_and_pulses(768, 19, pulse_rms)
    x = r - r.mean()
    single = [float(x[:-lag] @ x[lag:]) / float(np.linalg.norm(x[:-lag]) * np.linalg.norm(x[lag:]))
              for lag in range(384, 1537)]
    assert 384 + int(np.argmax(single)) == 1154
    pc = revolution_period(r, 768, pole_pairs=48)
    assert pc.ok and pc.period == 768
    wrong = revolution_period(_pattern_and_pulses(640, 23, pulse_rms), 768, pole_pairs=48)
    assert not wrong.ok and wrong.period == 640 and wrong.rho_expected < 0.5 * wrong.rho_best


def test_revolution_origin_is_a_property_of_the_ring(rig):
    """Two recordings of one ring (other speed profile, noise and start) give the same table
    edge 0, so their tables agree edge by edge."""
    a_cfg = SynthConfig(duration_s=3.0, seed=1)
    b_cfg = SynthConfig(duration_s=3.0, seed=2, speed_rpm=430.0)
    a = estimate_from_edges(rig, edges_of(generate(a_cfg)), 1000, 80e6, "joint")
    b = estimate_from_edges(rig, edges_of(generate(b_cfg)), 1000, 80e6, "joint")
    for name in a.sensors:
        d = a.sensors[name].corrections - b.sensors[name].corrections
        assert np.sqrt(np.mean(d ** 2)) < 1e-6


def test_too_short_a_recording_is_refused():
    t = np.linspace(0, 0.2, 768 * 3)
    with pytest.raises(EstimationError, match="revolutions recorded"):
        estimate([SensorEdges("s0", t, np.arange(t.size), 768)], method="single")


@pytest.mark.parametrize("kw, match", [({"method": "best"}, "use single or joint"),
                                       ({"knots_per_rev": 8.0}, "knots_per_rev"),
                                       ({"window": "kaiser"}, "rect or hann")])
def test_bad_options_are_refused(kw, match):
    t = np.linspace(0, 1, 768 * 10)
    with pytest.raises(EstimationError, match=match):
        estimate([SensorEdges("s0", t, np.arange(t.size), 768)], **{"method": "single", **kw})

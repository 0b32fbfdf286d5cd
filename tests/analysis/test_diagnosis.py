"""The diagnosis chain on synthetic recordings: fault order, cage order, L and I ordering,
defect direction, agreement with the true non-synchronous orbit, probes alongside."""

from __future__ import annotations

import numpy as np
import pytest

from orbitrig.analysis.diagnosis import Settings, compare_with_truth, diagnose
from orbitrig.analysis.orbit import reconstruct
from orbitrig.analysis.probes import probe_orbit
from tests.analysis.analysis_synthetic import SynthMotion, SynthRig, edges, probe_codes

MPC = 10 / 32768 * 2.5e-4
DURATION = 6.0


def _run(motion, rig=None, probes=False, **settings):
    rig = SynthRig() if rig is None else rig
    times, angles = edges(motion, rig, DURATION)
    orbit = reconstruct(times, angles, rig.angles_rad, rig.radius_m)
    po = None
    if probes:
        pt, pc = probe_codes(motion, (0.0, 90.0), DURATION + 0.1, resonance_hz=1900.0,
                             resonance_m=4e-6, noise_m=50e-9)
        po = probe_orbit(pt, pc, np.radians([0.0, 90.0]), [MPC, MPC], ["px", "py"])
    s = Settings(fault_order=6.654, n_elements=11, **settings)
    return orbit, diagnose(orbit, s, po)


@pytest.fixture(scope="module")
def defect():
    return _run(SynthMotion(fault_order=6.62, defect_deg=200.0), probes=True,
                probe_notch_hz=((1800.0, 2000.0),))


@pytest.fixture(scope="module")
def healthy():
    return _run(SynthMotion(pulse_m=0.0), probes=True, probe_notch_hz=((1800.0, 2000.0),))


def test_fault_and_cage_orders(defect):
    _, d = defect
    assert d.fault.estimated == pytest.approx(6.62, abs=0.002)
    assert d.fault.detected
    assert d.cage_order == pytest.approx(6.62 / 11, abs=2e-4)
    s = d.summary()
    assert s["fault_order_theoretical"] == 6.654 and s["fault_detected"]
    assert [row[0] for row in s["harmonic_energy"]] == list(range(2, 11))


def test_healthy_and_defect_are_ordered_by_both_indicators(defect, healthy):
    _, dd = defect
    _, dh = healthy
    assert not dh.fault.detected and any("theoretical order" in n for n in dh.notes)
    assert dd.angle.ellipse.semi_major_axis_m > 20 * dh.angle.ellipse.semi_major_axis_m
    assert dd.angle.indicator.value > 100 * dh.angle.indicator.value
    assert dd.probes.ellipse.semi_major_axis_m > 5 * dh.probes.ellipse.semi_major_axis_m
    assert dd.probes.indicator.value > 10 * dh.probes.indicator.value


def test_defect_direction_from_angle_sensors_and_probes(defect):
    _, d = defect
    assert d.angle.ellipse.direction_deg == pytest.approx(200.0, abs=3.0)
    assert d.probes.ellipse.direction_deg == pytest.approx(200.0, abs=3.0)


def test_non_synchronous_orbit_matches_the_truth(defect):
    orbit, d = defect
    motion = SynthMotion(fault_order=6.62, defect_deg=200.0)
    t = np.linspace(orbit.t[0], orbit.t[-1], 200_000)
    x, y = motion.xy(t)
    cmp = compare_with_truth(d.angle, t, x, y, max_order=10.5 * 6.62)
    assert cmp["correlation"] >= 0.999
    assert cmp["rms_error_rel"] <= 0.02
    # the probes see the same defect motion once the resonance is notched out
    cmp_p = compare_with_truth(d.probes, t, x, y, max_order=10.5 * 6.62)
    assert cmp_p["correlation"] >= 0.98


def test_probe_resonance_without_notch_distorts_the_probe_ellipse(defect):
    _, notched = defect
    motion = SynthMotion(fault_order=6.62, defect_deg=200.0)
    _, raw = _run(motion, probes=True, probe_notch_hz=())
    la = notched.angle.ellipse.semi_major_axis_m
    assert notched.probes.ellipse.semi_major_axis_m == pytest.approx(la, rel=0.05)
    # the fixed 1.9 kHz resonance survives the cage average partly and inflates the ellipse
    assert raw.probes.ellipse.semi_major_axis_m > 1.2 * la
    assert raw.angle.ellipse.semi_major_axis_m == pytest.approx(la, rel=1e-9)


def test_probe_resonance_is_found_automatically(defect):
    _, explicit = defect
    motion = SynthMotion(fault_order=6.62, defect_deg=200.0)
    _, auto = _run(motion, probes=True)          # probe_notch_hz="auto" is the default
    # the 1.9 kHz resonance, and the probe-only ADC distortion products it makes near 1.2 kHz
    bands = auto.probe_notch_hz
    assert any(lo < 1900 < hi for lo, hi in bands)
    assert all(hi - lo < 400 for lo, hi in bands) and len(bands) <= 3
    assert any("probe resonance removed" in n for n in auto.notes)
    assert auto.probes.ellipse.semi_major_axis_m == pytest.approx(
        explicit.probes.ellipse.semi_major_axis_m, rel=0.03)
    assert auto.summary()["probes"]["notch_hz"] == [list(b) for b in bands]


def test_no_resonance_no_notch(healthy):
    _, d = _run(SynthMotion(pulse_m=0.0))
    assert d.probes is None
    motion = SynthMotion(fault_order=6.62)
    times, angles = edges(motion, SynthRig(), 3.0)
    orbit = reconstruct(times, angles, SynthRig().angles_rad, 0.04)
    pt, pc = probe_codes(motion, (0.0, 90.0), 3.1, noise_m=50e-9)
    po = probe_orbit(pt, pc, np.radians([0.0, 90.0]), [MPC, MPC])
    d = diagnose(orbit, Settings(6.654, 11, segment_revs=8), po)
    assert d.probe_notch_hz == ()


def test_other_layout_and_pole_count():
    rig = SynthRig(angles_deg=(15.0, 100.0, 230.0), edges_per_rev=512)
    motion = SynthMotion(fault_order=6.70, defect_deg=45.0)
    orbit, d = _run(motion, rig)
    assert d.angle.order.samples_per_rev == 512
    assert d.fault.estimated == pytest.approx(6.70, abs=0.002)
    assert d.angle.ellipse.direction_deg == pytest.approx(45.0, abs=3.0)
    t = np.linspace(orbit.t[0], orbit.t[-1], 200_000)
    cmp = compare_with_truth(d.angle, t, *motion.xy(t), max_order=10.5 * 6.70)
    assert cmp["correlation"] >= 0.999 and cmp["rms_error_rel"] <= 0.02

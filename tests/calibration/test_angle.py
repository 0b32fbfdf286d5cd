"""Edges → angles with a calibration table: origin and direction found on the data, gaps
re-synchronised on the signature, a table of another encoder refused."""

from __future__ import annotations

import numpy as np
import pytest

from orbitrig.calibration.angle import edge_times, sensor_angles
from orbitrig.calibration.errors import TableMismatchError
from orbitrig.calibration.procedure import estimate_from_edges, make_table
from tests.calibration.conftest import edges_of
from tests.calibration.synth import SynthConfig, generate


@pytest.fixture(scope="module")
def table(rig, healthy_4s):
    cfg, sensors = healthy_4s
    est = estimate_from_edges(rig, edges_of(sensors), cfg.start_tick, cfg.clock_hz, "joint")
    return make_table(est, rig)


def _angle_error(sa, truth_angle):
    """Calibrated angle minus the true edge angle, without its mean and once-per-rev part."""
    d = sa.angle - truth_angle
    a = truth_angle
    X = np.stack([np.ones_like(a), np.cos(a), np.sin(a)], axis=1)
    coef, *_ = np.linalg.lstsq(X, d, rcond=None)
    return d - X @ coef


def _apply(table, rig, cfg, s, **kw):
    st = table.sensor(s.name)
    return sensor_angles(s.name, s.tick, s.level, cfg.start_tick, cfg.clock_hz,
                         rig.edges_per_rev(s.name), seq=kw.pop("seq", s.seq),
                         corrections=st.corrections, level0=st.level0,
                         pole_pairs=rig.encoder.pole_pairs, **kw)


def test_edge_times_follow_the_time_origin():
    t = edge_times(np.array([100, 180, 1100]), 100, 80e6)
    assert np.allclose(t, [0.0, 1e-6, 12.5e-6])


def test_a_table_calibrates_another_recording_of_the_same_encoder(rig, table):
    cfg = SynthConfig(duration_s=2.0, seed=11, speed_rpm=470.0)
    for s in generate(cfg):
        sa = _apply(table, rig, cfg, s)
        assert sa.calibrated and sa.direction == 1
        assert sa.alignment.fingerprint > 0.99
        err = _angle_error(sa, s.true_angle)
        nominal = sensor_angles(s.name, s.tick, s.level, cfg.start_tick, cfg.clock_hz, 768,
                                seq=s.seq)
        raw = _angle_error(nominal, s.true_angle)
        # per-edge error: noise (0.3 µrad) + quantisation (0.19 µrad) + table error
        assert np.sqrt(np.mean(err ** 2)) < 0.6e-6
        assert np.sqrt(np.mean(raw ** 2)) > 300e-6


def test_reverse_rotation_is_found_with_a_forward_table(rig, table):
    cfg = SynthConfig(duration_s=2.0, seed=12, direction=-1)
    for s in generate(cfg):
        sa = _apply(table, rig, cfg, s)
        assert sa.direction == -1
        assert np.all(np.diff(sa.angle) < 0)
        assert np.sqrt(np.mean(_angle_error(sa, s.true_angle) ** 2)) < 0.6e-6


def test_a_gap_miscounted_by_timing_is_resynchronised(rig, table):
    # no sequence numbers and a 1.2 s gap with a 5 % speed fluctuation at 1 Hz: the timing
    # prediction of the missing edges is off by several edges; the signature puts it right
    cfg = SynthConfig(duration_s=3.0, seed=13, gap_s=(0.9, 2.1), speed_fluct=0.05,
                      fluct_hz=(1.0,))
    for s in generate(cfg):
        sa = _apply(table, rig, cfg, s, seq=None)
        assert any(x != 0 for x in sa.run_shifts)
        assert np.sqrt(np.mean(_angle_error(sa, s.true_angle) ** 2)) < 1e-6


def test_a_table_of_another_encoder_is_refused(rig, table):
    cfg = SynthConfig(duration_s=2.0, seed=14, ring_seed=99)
    s = generate(cfg)[0]
    with pytest.raises(TableMismatchError, match="does not match this encoder"):
        _apply(table, rig, cfg, s)
    sa = _apply(table, rig, cfg, s, allow_mismatch=True)
    assert sa.calibrated


def test_a_table_with_another_edge_count_is_refused(rig, table):
    cfg = SynthConfig(duration_s=2.0, seed=15)
    s = generate(cfg)[0]
    st = table.sensor(s.name)
    with pytest.raises(TableMismatchError, match="768 edges per revolution, the rig 512"):
        sensor_angles(s.name, s.tick, s.level, cfg.start_tick, cfg.clock_hz, 512,
                      corrections=st.corrections)

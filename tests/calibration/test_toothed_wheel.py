"""Toothed wheels with reference gaps: the pattern, the edge numbering (through strong
acceleration, glitches, missed and extra edges), a wrong rig file, and the tooth angles."""

from __future__ import annotations

import numpy as np
import pytest

from orbitrig.calibration.errors import EdgeDataError
from orbitrig.calibration.toothed_wheel import (LOW_ORDERS, estimate_wheel, number_edges,
                                                wheel_pattern)
from orbitrig.fpga.errors import RigFileError
from orbitrig.fpga.rig import Encoder, Rig


def _edge_times(encoder: Encoder, theta_of_t, t_end: float, errors_deg: np.ndarray | None = None,
                n_grid: int = 400_001) -> tuple[np.ndarray, np.ndarray]:
    """Falling-edge times of a wheel turning by theta_of_t (rad) and the true count of each."""
    pat = wheel_pattern(encoder, "falling")
    tg = np.linspace(0.0, t_end, n_grid)
    th = np.degrees(theta_of_t(tg))
    n_rev = int(th[-1] // 360.0) + 1
    ang = pat.nominal_deg + (0.0 if errors_deg is None else errors_deg)
    k = np.arange(n_rev * pat.K)
    edge_deg = (k // pat.K) * 360.0 + ang[k % pat.K] + 3.0
    inside = (edge_deg > th[0]) & (edge_deg < th[-1])
    return np.interp(edge_deg[inside], th, tg), k[inside]


WHEEL = Encoder(teeth=60, missing_teeth=(58, 59))


def _starting(t: np.ndarray) -> np.ndarray:
    # an engine starting: 150 rpm to about 2500 rpm in 1.5 s, with a combustion ripple
    w0, w1 = 2 * np.pi * 150 / 60, 2 * np.pi * 2500 / 60
    th = w0 * t + 0.5 * (w1 - w0) / 1.5 * t ** 2
    return th + 0.01 * np.sin(2 * th)


def test_pattern_of_36_2_1_falling():
    p = wheel_pattern(Encoder(teeth=36, missing_teeth=(16, 17, 35)), "falling")
    assert p.K == 33
    assert sorted(p.gap_deg.tolist()) == [20.0, 30.0]
    assert p.segments.sum() == 33
    both = wheel_pattern(Encoder(teeth=36, missing_teeth=(34, 35)), "both")
    assert both.K == 68 and both.gap_deg.tolist() == [25.0]


def test_every_edge_numbered_through_strong_acceleration():
    t, truth = _edge_times(WHEEL, _starting, 1.5)
    num = number_edges(t, wheel_pattern(WHEEL, "falling"))
    # every edge after the first gap is numbered, with the true number (up to the origin)
    c = num.count
    assert num.unnumbered == 0 and num.missed == num.extra == num.glitches == 0
    kept = truth[num.keep]
    assert np.array_equal(c - c[0], kept - kept[0])
    assert np.all(np.mod(c, 58) == np.mod(kept, 58))


def test_glitches_missed_and_extra_edges_are_repaired_and_counted():
    t, truth = _edge_times(WHEEL, lambda s: 2 * np.pi * 10 * s, 2.0)
    dt = np.median(np.diff(t))
    rng = np.random.default_rng(3)
    glitch_at = rng.choice(np.arange(100, t.size - 100), 5, replace=False)
    glitch = t[glitch_at] + 0.05 * dt                     # short pulses right after an edge
    split = t[700] + 0.5 * dt                              # a spurious edge mid-interval
    missed = 900                                           # an edge that never came
    tt = np.sort(np.concatenate((np.delete(t, missed), glitch, [split])))
    num = number_edges(tt, wheel_pattern(WHEEL, "falling"))
    assert num.glitches == 5 and num.extra == 1 and num.missed == 1
    # the real edges keep their true numbers
    real = np.isin(tt, t)
    true_count = np.full(tt.size, -1)
    true_count[real] = np.delete(truth, missed)[np.searchsorted(np.delete(t, missed), tt[real])]
    ok = num.keep & real
    got = np.full(tt.size, -1)
    got[num.keep] = num.count
    assert np.all(np.mod(got[ok] - true_count[ok], 58) == 0)
    assert len(np.unique(got[ok] - true_count[ok])) == 1
    assert not num.keep[np.isin(tt, glitch)].any()


def test_a_wheel_that_is_not_the_rig_files_is_refused():
    t, _ = _edge_times(Encoder(teeth=36, missing_teeth=(35,)), lambda s: 2 * np.pi * 10 * s, 1.0)
    with pytest.raises(EdgeDataError, match=r"fix \[encoder\] teeth and missing_teeth"):
        number_edges(t, wheel_pattern(WHEEL, "falling"))


def test_tooth_angles_gaps_and_pitch_are_measured():
    rng = np.random.default_rng(7)
    err = rng.normal(0, 0.02, 58)
    t, _ = _edge_times(WHEEL, lambda s: 2 * np.pi * 20 * s + 0.002 * np.sin(2 * np.pi * 20 * s * 2),
                       3.0, err)
    t = t + rng.normal(0, 2e-8, t.size)                    # timing noise, 20 ns RMS
    w = estimate_wheel("crank", t, WHEEL, "falling")
    assert w.revolutions >= 55
    assert w.gap_deg.tolist() == pytest.approx([18.0], abs=0.05)
    assert w.pitch_deg == pytest.approx(6.0, abs=0.01)
    # the injected tooth errors, orders above LOW_ORDERS, are recovered within their error bar
    pat = wheel_pattern(WHEEL, "falling")
    a = np.radians(pat.nominal_deg)
    B = np.column_stack([np.ones_like(a)] + [f(k * a) for k in range(1, LOW_ORDERS + 1)
                                             for f in (np.cos, np.sin)])
    e = err - err[0]
    high = e - B @ np.linalg.lstsq(B, e, rcond=None)[0]
    diff = w.pattern_deg - high
    assert np.sqrt(np.mean(diff ** 2)) < 4 * w.uncertainty_rms_deg + 1e-4
    assert "cannot be told from the wheel's geometry" in " ".join(w.notes)


def test_rig_file_toothed_wheel_keys():
    base = '[[sensor]]\nname = "c"\nangle_deg = 0\nchannel = 0\ninterpolation = 1\n'
    rig = Rig.from_text('[encoder]\nteeth = 36\nmissing_teeth = [35]\n' + base)
    assert rig.encoder.toothed and rig.edges_per_rev("c") == 70
    with pytest.raises(RigFileError, match="either pole_pairs .* or teeth"):
        Rig.from_text('[encoder]\nteeth = 36\npole_pairs = 4\n' + base)
    with pytest.raises(RigFileError, match="missing_teeth must be distinct positions 0..35"):
        Rig.from_text('[encoder]\nteeth = 36\nmissing_teeth = [36]\n' + base)
    with pytest.raises(RigFileError, match="missing_teeth: needs teeth"):
        Rig.from_text('[encoder]\nmissing_teeth = [3]\n' + base)
    with pytest.raises(RigFileError, match="interpolation must be 1"):
        Rig.from_text('[encoder]\nteeth = 36\n' + base.replace("interpolation = 1",
                                                               "interpolation = 8"))


def test_a_wheel_turning_the_other_way_is_named():
    enc = Encoder(teeth=36, missing_teeth=(16, 17, 35))
    t, _ = _edge_times(enc, lambda s: 2 * np.pi * 10 * s, 1.0)
    backwards = t[-1] - t[::-1]
    with pytest.raises(EdgeDataError, match="turns towards increasing tooth positions"):
        number_edges(backwards, wheel_pattern(enc, "falling"))

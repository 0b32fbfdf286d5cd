"""The diagnosis chain on emulated recordings acquired through the host path, against the
emulator's truth: the paper's bench healthy and with the 2.8 mm defect, and a bench with another
sensor layout and pole count (kinematic model); the paper study's bench on the physics model
(probe notch, defect axis and side, the healthy bearing's line at the fault order). Also the
``orbit`` and ``diagnose`` commands themselves."""

from __future__ import annotations

import json
import math
from pathlib import Path

import h5py
import numpy as np
import pytest

from orbitrig.calibration.procedure import estimate_from_edges, make_table
from orbitrig.host.acquire import acquire
from orbitrig.host.cli import main
from orbitrig.host.pipeline import diagnose, read_recording
from orbitrig.host.rio import open_session
from tests.e2e.physics_scenario import beam_scenario

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"


def _record(scenario: Path, out: Path, duration: float) -> Path:
    with open_session(f"sim:{scenario}", pace="fast") as board:
        acquire(board, out, duration_s=duration, quiet=True, overwrite=True,
                handle_signals=False)
    return out


def _other_bench(tmp: Path) -> Path:
    """The defect bench with 32 pole pairs, sensors at 0°, 100°, 215°, the defect at 200°,
    400 rpm."""
    text = (EXAMPLES / "paper-bench.toml").read_text(encoding="utf-8")
    swaps = [("pole_pairs = 48", "pole_pairs = 32"), ('serial = "PAPER-BENCH-48"',
                                                      'serial = "OTHER-32"'),
             ('angle_deg = 120.0', 'angle_deg = 100.0'), ('angle_deg = 240.0', 'angle_deg = 215.0'),
             ("angle_deg = 90.0\nwidth_m", "angle_deg = 200.0\nwidth_m"),
             ("speed_rpm = 500.0", "speed_rpm = 400.0")]
    for a, b in swaps:
        assert a in text, a
        text = text.replace(a, b, 1)
    p = tmp / "other-bench.toml"
    p.write_text(text, encoding="utf-8")
    return p


@pytest.fixture(scope="module")
def recordings(tmp_path_factory) -> dict[str, Path]:
    tmp = tmp_path_factory.mktemp("diag")
    return {"defect": _record(EXAMPLES / "paper-bench.toml", tmp / "defect.h5", 8.0),
            "healthy": _record(EXAMPLES / "paper-bench-healthy.toml", tmp / "healthy.h5", 8.0),
            "other": _record(_other_bench(tmp), tmp / "other.h5", 8.0)}


@pytest.fixture(scope="module")
def results(recordings) -> dict[str, dict]:
    out = {}
    for name, rec in recordings.items():
        fig = diagnose(read_recording(rec)).summary
        out[name] = fig
    return out


@pytest.mark.parametrize("name", ["defect", "other"])
def test_non_synchronous_orbit_matches_the_truth(results, name):
    # both band-limited to 10.5 × the fault order (the emulator's edge rate resolves far more)
    a = results[name]["truth"]["angle_sensors"]
    assert a["max_order"] == pytest.approx(10.5 * results[name]["truth"]["fault_order"])
    assert a["correlation"] >= 0.99
    assert a["rms_error_rel"] <= 0.05


@pytest.mark.parametrize("name", ["defect", "other"])
def test_fault_order_and_cage_order(results, name):
    r = results[name]
    assert r["fault_detected"]
    assert abs(r["fault_order_estimated"] - r["truth"]["fault_order"]) < 0.01
    assert r["cage_order"] == pytest.approx(r["fault_order_estimated"] / 11)
    assert r["fault_order_theoretical"] == pytest.approx(6.654, abs=1e-3)


@pytest.mark.parametrize("name", ["defect", "other"])
def test_defect_direction_points_to_the_defect(results, name):
    r = results[name]
    assert abs(r["truth"]["direction_error_deg"]) < 5.0
    assert abs(r["probes"]["direction_deg"] - r["truth"]["defect_angle_deg"]) < 5.0


def test_healthy_and_defect_are_ordered_by_L_and_I(results):
    h, d = results["healthy"], results["defect"]
    assert not h["fault_detected"]
    assert d["semi_major_axis_m"] > 5 * h["semi_major_axis_m"]
    assert d["spectral_indicator"] > 5 * h["spectral_indicator"]
    for src in ("angle_sensors", "probes"):
        assert d[src]["semi_major_axis_m"] > 5 * h[src]["semi_major_axis_m"]
        assert d[src]["spectral_indicator"] > 5 * h[src]["spectral_indicator"]


def test_other_layout_is_reported(results):
    r = results["other"]
    assert r["sensors"] == ["s0", "s120", "s240"]
    th = np.radians([0.0, 100.0, 215.0])
    p = np.column_stack([np.ones(3), np.sin(th), -np.cos(th)])
    assert r["condition_number"] == pytest.approx(np.linalg.cond(p))
    assert r["samples_per_rev"] == 32 * 8 * 2


def test_probe_resonance_is_notched(results):
    # the emulator's probe mount resonates at 420 Hz (sim/probes.py)
    bands = results["defect"]["probes"]["notch_hz"]
    assert any(lo < 420 < hi for lo, hi in bands)


def test_diagnose_cli_json_and_report(recordings, tmp_path, capsys):
    rep = tmp_path / "r.html"
    assert main(["diagnose", str(recordings["defect"]), "--json", "--report", str(rep)]) == 0
    doc = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    for key in ("fault_order_theoretical", "fault_order_estimated", "cage_order",
                "semi_major_axis_m", "direction_deg", "spectral_indicator", "harmonic_energy"):
        assert key in doc
    assert [row[0] for row in doc["harmonic_energy"]] == list(range(2, 11))
    assert all(len(row) == 3 and row[1] >= 0 and row[2] >= 0 for row in doc["harmonic_energy"])
    assert "self-calibrated" in doc["calibration"]
    html = rep.read_text(encoding="utf-8")
    assert html.count("data:image/png;base64,") == 5 and doc["written"] == [str(rep)]


def test_orbit_cli_export_plot_and_json(recordings, tmp_path, capsys):
    out, png = tmp_path / "o.h5", tmp_path / "o.png"
    assert main(["orbit", str(recordings["defect"]), "--export", str(out), "--plot", str(png),
                 "--json"]) == 0
    doc = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert [s["name"] for s in doc["sensors"]] == ["s0", "s120", "s240"]
    assert doc["condition_number"] == pytest.approx(math.sqrt(2))
    with h5py.File(out, "r") as f:
        t, th, x, y = (f[f"orbit/{k}"][()] for k in ("t", "theta0", "x", "y"))
        assert f["orbit/x"].attrs["unit"] == "m" and f["orbit/theta0"].attrs["unit"] == "rad"
    assert t.size == th.size == x.size == y.size > 1000
    assert np.std(x) == pytest.approx(doc["x_rms_m"], rel=1e-6)
    assert np.std(y) == pytest.approx(doc["y_rms_m"], rel=1e-6)
    # the orbit is about its mean; runout, the ring's eccentricity and the defect: micrometres
    assert 1e-6 < doc["x_rms_m"] < 20e-6
    assert abs(np.mean(np.diff(th)) * 6400 / (2 * np.pi) - 500 / 60 * 6400 / doc["rate_hz"]) < 0.1
    assert png.read_bytes().startswith(b"\x89PNG")


def test_table_from_another_encoder_is_refused(recordings, tmp_path, capsys):
    other = read_recording(recordings["other"])
    est = estimate_from_edges(other.rig, other.edges, other.start_tick, other.clock_hz,
                              gaps=other.gaps)
    cal = make_table(est, other.rig).save(tmp_path / "other.json")
    assert main(["diagnose", str(recordings["defect"]), "--calibration", str(cal)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "other.json" in err[0] and "orbitrig diagnose: error" in err[0]


def test_bad_inputs_give_one_line_errors(recordings, tmp_path, capsys):
    cases = [["diagnose", str(tmp_path / "missing.h5")],
             ["diagnose", str(recordings["defect"]), "--probe-notch", "400-450"],
             ["diagnose", str(recordings["defect"]), "--bearing", "nope"],
             ["orbit", str(recordings["defect"]), "--export", str(tmp_path / "no" / "x.h5")]]
    for argv in cases:
        assert main(argv) == 2, argv
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and err[0].startswith(f"orbitrig {argv[0]}: error:"), err



# --- the physics model (examples/paper-study/bench.toml, docs/explanation/physics.md) -------------
@pytest.fixture(scope="module")
def beam_results(tmp_path_factory) -> dict[str, dict]:
    """4 s at 500 rpm, as the paper study's quick check: the 6 mm × 13 µm and 2.8 mm × 7.1 µm
    defects (whose probe notch once spread over 165–450 and 217–557 Hz) and the healthy
    bearing."""
    tmp = tmp_path_factory.mktemp("beam")
    cases = {"6mm": (6e-3, 13e-6), "2.8mm": (2.8e-3, 7.1e-6), "healthy": None}
    out = {}
    for name, defect in cases.items():
        rec = _record(beam_scenario(tmp, name, defect), tmp / f"{name}.h5", 4.0)
        out[name] = diagnose(read_recording(rec)).summary
    return out


@pytest.mark.parametrize("name", ["6mm", "2.8mm", "healthy"])
def test_probe_notch_is_the_mount_resonance_on_physics(beam_results, name):
    # the emulator's probe mount: 420 Hz, Q 15 (±3 half-widths: 378–462 Hz, then ±3 %)
    bands = beam_results[name]["probes"]["notch_hz"]
    assert len(bands) == 1
    lo, hi = bands[0]
    assert 350 < lo < 420 < hi < 500


@pytest.mark.parametrize("name", ["6mm", "2.8mm"])
def test_probes_keep_the_fault_harmonics_on_physics(beam_results, name):
    a, p = beam_results[name]["angle_sensors"], beam_results[name]["probes"]
    # only the harmonics inside the notch (H7–H8 at 500 rpm) are lost to the probes
    assert p["spectral_indicator"] > 0.8 * a["spectral_indicator"]
    assert p["semi_major_axis_m"] == pytest.approx(a["semi_major_axis_m"], rel=0.05)


def test_defect_axis_and_side_on_physics(beam_results):
    for name in ("6mm", "2.8mm"):
        r = beam_results[name]
        assert abs(r["truth"]["axis_error_deg"]) < 5.0
        assert abs(r["probes"]["axis_deg"] - r["axis_deg"]) < 2.0
    # the shaft carries the outer ring: losing support at the stationary inner ring's defect
    # (+y) it moves away from it (docs/explanation/physics.md); the 6 mm defect's pulses (duty 0.51)
    # are as long as its gaps, so its excursions have no side
    assert beam_results["2.8mm"]["truth"]["excursions"] == "away from"
    assert beam_results["2.8mm"]["excursions_sided"]
    assert beam_results["6mm"]["truth"]["excursions"] == "either way"
    assert any("defect axis" in n for n in beam_results["2.8mm"]["notes"])


def test_a_healthy_physics_bearing_has_a_line_at_the_fault_order(beam_results):
    h, d = beam_results["healthy"], beam_results["2.8mm"]
    # varying compliance: the balls pass the stationary load zone at the inner-ring order
    assert h["fault_detected"]
    assert h["fault_order_estimated"] == pytest.approx(6.654, abs=0.005)
    assert min(h["axis_deg"], 180.0 - h["axis_deg"]) < 10.0       # horizontal
    assert d["semi_major_axis_m"] > 5 * h["semi_major_axis_m"]
    assert d["spectral_indicator"] > 50 * h["spectral_indicator"]

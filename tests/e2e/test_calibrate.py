"""Calibration on the emulator, through the operator's commands: ``orbitrig acquire`` (emulated
board, fast pacing) then ``orbitrig calibrate``, checked against the emulator's true signature.

Recordings are 4 s (33 revolutions at 500 rpm) to keep the suite short; the noise floor of the
estimate falls as 1/√revolutions, so the bounds here are looser than the 10 s figure that
``bench/calibrate.py`` measures (≈ 0.45 µrad healthy, ≈ 0.5 µrad with the defect, joint).
Measured at 4 s: joint ≈ 0.7 µrad healthy and ≈ 1.0 µrad with the 2.8 mm defect. The physics
model (``[motion] model = "beam"``, examples/paper-study/bench.toml) is checked on 3 s
recordings, healthy and with defects whose orbits are as large as the signature."""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pytest

from orbitrig.calibration.errors import EstimationError, TableMismatchError
from orbitrig.fpga.words import Edges
from orbitrig.calibration.procedure import angles_from_edges, estimate_from_edges
from orbitrig.calibration.speed import fit_smooth
from orbitrig.calibration.table import load
from orbitrig.fpga.rig import Rig
from orbitrig.host.cli import main
from orbitrig.host.recording import Recording
from tests.e2e.physics_scenario import beam_scenario

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"
DURATION = "4"
BOUND_HEALTHY = 1.5e-6
BOUND_DEFECT = 2.0e-6


def _scenario(tmp: Path, name: str, base: str = "paper-bench-healthy.toml", **subs: str) -> Path:
    """An example scenario with 1 % speed fluctuation and the given text substitutions."""
    text = (EXAMPLES / base).read_text()
    text = re.sub(r"speed_fluctuation = [0-9.e-]+", "speed_fluctuation = 0.01", text)
    for old, new in subs.items():
        assert old in text, old
        text = text.replace(old, new)
    p = tmp / f"{name}.toml"
    p.write_text(text)
    return p


def _wiggle(t: np.ndarray, angle: np.ndarray) -> np.ndarray:
    """An angle signal minus its smooth part and once-per-revolution term (rad)."""
    period = (t[-1] - t[0]) * 2 * np.pi / (angle[-1] - angle[0])
    extra = np.stack([np.cos(angle), np.sin(angle)])
    f = fit_smooth(t, angle, period / 3.3, extra=extra)
    return angle - f(t) - extra.T @ f.extra_coef


def _acquire(scenario: Path, out: Path) -> Path:
    assert main(["acquire", "--scenario", str(scenario), "-o", str(out), "--duration", DURATION,
                 "--pace", "fast", "-q", "-f"]) == 0
    return out


def _calibrate(rec: Path, out: Path, capsys, *extra: str) -> dict:
    capsys.readouterr()
    assert main(["calibrate", str(rec), "-o", str(out), "--json", *extra]) == 0
    return json.loads(capsys.readouterr().out.strip().splitlines()[-1])


@pytest.fixture(scope="module")
def tmp(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("calib")


@pytest.fixture(scope="module")
def healthy(tmp) -> Path:
    return _acquire(_scenario(tmp, "healthy"), tmp / "healthy.h5")


def test_joint_calibration_matches_the_true_signature(tmp, healthy, capsys):
    joint = _calibrate(healthy, tmp / "joint.json", capsys)
    single = _calibrate(healthy, tmp / "single.json", capsys, "--method", "single")
    assert joint["residual_rms_rad"] < BOUND_HEALTHY
    assert joint["residual_rms_rad"] < single["residual_rms_rad"]
    for s in joint["sensors"].values():
        # the signature removed is ~300 µrad; what is left is the orbit's vibration and noise
        assert s["signature_rms_rad"] > 200e-6
        assert s["residual_rms_rad"] < 20e-6
    assert [round(s["measured_angle_deg"], 1) for s in joint["sensors"].values()] == \
        [0.0, 120.0, 240.0]


def test_a_defect_orbit_does_not_leak_into_the_joint_signature(tmp, capsys):
    rec = _acquire(_scenario(tmp, "defect", "paper-bench.toml"), tmp / "defect.h5")
    doc = _calibrate(rec, tmp / "defect.json", capsys)
    assert doc["residual_rms_rad"] < BOUND_DEFECT


def test_the_table_calibrates_another_run_of_the_same_encoder(tmp, healthy, capsys):
    _calibrate(healthy, tmp / "cal.json", capsys)
    other = _acquire(_scenario(tmp, "other", **{"seed = 1\n": "seed = 7\n"}), tmp / "other.h5")
    with Recording.open(other) as rec:
        edges = {n: Edges(*(getattr(rec.edges(n), f) for f in ("tick", "level", "seq")))
                 for n in rec.sensors}
        table = load(tmp / "cal.json", rec.rig)
        cal = angles_from_edges(rec.rig, edges, rec.start_tick, rec.clock_hz, table)
        nom = angles_from_edges(rec.rig, edges, rec.start_tick, rec.clock_hz)
    for name in cal:
        a, n = cal[name], nom[name]
        assert a.calibrated and a.direction == 1 and a.alignment.fingerprint > 0.99
        # against a smooth fit the signature is gone and the orbit's vibration remains
        assert np.std(_wiggle(a.t, a.angle)) < 20e-6 < 200e-6 < np.std(_wiggle(n.t, n.angle))


def test_a_table_of_another_ring_is_refused(tmp, healthy, capsys):
    # same serial, another ring (another signature seed): the fingerprint tells
    other = _acquire(_scenario(tmp, "ring2", **{"seed = 48 ": "seed = 49 "}), tmp / "ring2.h5")
    _calibrate(other, tmp / "ring2.json", capsys)
    with Recording.open(healthy) as rec:
        edges = {n: Edges(rec.edges(n).tick, rec.edges(n).level, rec.edges(n).seq)
                 for n in rec.sensors}
        table = load(tmp / "ring2.json", rec.rig)
        with pytest.raises(TableMismatchError, match="does not match this encoder"):
            angles_from_edges(rec.rig, edges, rec.start_tick, rec.clock_hz, table)
    # another serial: refused before looking at the data
    spare = _scenario(tmp, "spare", **{'serial = "PAPER-BENCH-48"': 'serial = "SPARE-7"'})
    spare_rec = _acquire(spare, tmp / "spare.h5")
    with Recording.open(spare_rec) as rec:
        with pytest.raises(TableMismatchError, match="encoder serial 'PAPER-BENCH-48'"):
            load(tmp / "ring2.json", rec.rig)


def test_a_gap_from_an_overflow_is_bridged(tmp, capsys):
    sc = _scenario(tmp, "stall", **{"# No [defect] section": "[faults.host_stall]\nat_s = 1.6\n"
                                    "duration_s = 0.25\n\n# No [defect] section"})
    rec = _acquire(sc, tmp / "stall.h5")
    doc = _calibrate(rec, tmp / "stall.json", capsys)
    assert all(e["missing_edges"] > 500 for e in doc["edges"].values())
    assert doc["residual_rms_rad"] < BOUND_HEALTHY


def test_another_pole_count(tmp, capsys):
    sc = _scenario(tmp, "pp32", **{"pole_pairs = 48 ": "pole_pairs = 32 "})
    doc = _calibrate(_acquire(sc, tmp / "pp32.h5"), tmp / "pp32.json", capsys)
    assert doc["residual_rms_rad"] < BOUND_HEALTHY
    assert len(json.loads((tmp / "pp32.json").read_text())["sensors"]["s0"]["corrections_rad"]) \
        == 512


# --- the physics model (Timoshenko shaft on Hertz bearings, docs/explanation/physics.md) ----------
PHYSICS_DURATION = "3"


@pytest.fixture(scope="module")
def physics(tmp) -> dict[str, Path]:
    """3 s beam-model recordings: healthy at 200 rpm (10 revolutions), the two defects whose
    orbits (as large as the signature) once failed the period check: 2.8 mm × 20 µm at 300 rpm
    and 6 mm × 30 µm at 500 rpm."""
    cases = {"healthy-200": (200.0, None), "2.8mm-300": (300.0, (2.8e-3, 20e-6)),
             "6mm-500": (500.0, (6e-3, 30e-6))}
    out = {}
    for name, (rpm, defect) in cases.items():
        sc = beam_scenario(tmp, name, defect, rpm)
        out[name] = tmp / f"{name}.h5"
        assert main(["acquire", "--scenario", str(sc), "-o", str(out[name]), "--duration",
                     PHYSICS_DURATION, "--pace", "fast", "-q", "-f"]) == 0
    return out


#: bounds on the truth error of 3 s (10–25 revolutions) physics recordings; measured: healthy
#: 3.3 µrad, 2.8 mm 10.5 µrad, 6 mm 3.9 µrad (the signature is ≈ 290 µrad). Defect harmonics
#: that fall near whole orders (3 × 6.654 = 19.96) cannot be told from the signature over so
#: few revolutions; at 60 revolutions the 2.8 mm error is 1.1 µrad
#: (docs/explanation/calibration-method.md)
PHYSICS_BOUND = {"healthy-200": 6e-6, "2.8mm-300": 20e-6, "6mm-500": 8e-6}


@pytest.mark.parametrize("name", list(PHYSICS_BOUND))
def test_self_calibration_on_physics_recordings(tmp, physics, capsys, name):
    doc = _calibrate(physics[name], tmp / f"{name}.json", capsys)
    assert doc["residual_rms_rad"] < PHYSICS_BOUND[name]
    for s in doc["sensors"].values():
        assert 250e-6 < s["signature_rms_rad"] < 330e-6
    assert [round(s["measured_angle_deg"], 1) for s in doc["sensors"].values()] == \
        [0.0, 120.0, 240.0]


def test_the_period_check_still_catches_a_wrong_pole_count_on_physics(physics):
    with Recording.open(physics["2.8mm-300"]) as rec:
        edges = {n: Edges(rec.edges(n).tick, rec.edges(n).level, rec.edges(n).seq)
                 for n in rec.sensors}
        wrong = Rig.from_text(rec.rig.text.replace("pole_pairs = 48 ", "pole_pairs = 40 "),
                              "<rig with 40 pole pairs>", lenient=True)
        start, clock = rec.start_tick, rec.clock_hz
    with pytest.raises(EstimationError, match=r"repeats every 768 edges .*not every 640"):
        estimate_from_edges(wrong, edges, start, clock)

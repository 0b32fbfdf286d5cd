"""``orbitrig simulate`` and the scenario's ``[motion] model = "beam"`` path."""

from __future__ import annotations

import json
from pathlib import Path

import h5py
import numpy as np
import pytest

from orbitrig.host.cli import main

EXTRA = """
[run]
duration_s = 0.04
speed_rpm = 500.0

[motion]
model = "beam"

[defect]
bearing = "test"
ring = "inner"
angle_deg = 90.0
width_m = 2.8e-3
depth_m = 50e-6
profile = "rectangular"

[physics]
output_rate_hz = 25000.0
{physics}
"""


def _scenario(tmp_path: Path, examples_dir: Path, physics: str = "") -> Path:
    text = (examples_dir / "paper-bench-rig.toml").read_text() + EXTRA.format(physics=physics)
    p = tmp_path / "bench.toml"
    p.write_text(text)
    return p


def test_simulate_writes_motion_plot_and_json(tmp_path, examples_dir, capsys):
    sc = _scenario(tmp_path, examples_dir)
    out, png = tmp_path / "m.h5", tmp_path / "m.png"
    rc = main(["simulate", str(sc), "-o", str(out), "--plot", str(png), "--json"])
    assert rc == 0
    res = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert res["samples"] == 1001 and res["model"]["fault_order"] == pytest.approx(6.654, abs=1e-3)
    assert 5e-6 < res["y_ptp_m"] < 1e-4
    with h5py.File(out, "r") as f:
        assert f.attrs["format"] == "orbitrig-motion" and f.attrs["version"] == 1
        assert f.attrs["fault_order"] == pytest.approx(6.654, abs=1e-3)
        assert "[physics]" in f.attrs["scenario"]
        t, y = f["t"][:], f["y"][:]
        assert t.size == 1001 and t[-1] == pytest.approx(0.04)
        assert np.all(np.diff(f["theta"][:]) > 0)
        assert np.ptp(y) == pytest.approx(res["y_ptp_m"])
    assert png.stat().st_size > 10_000


def test_simulate_nodes_and_streamed_runs_agree(tmp_path, examples_dir, capsys):
    sc = _scenario(tmp_path, examples_dir)
    a, b = tmp_path / "a.h5", tmp_path / "b.h5"
    assert main(["simulate", str(sc), "-o", str(a), "--duration", "0.3", "--json"]) == 0
    assert main(["simulate", str(sc), "-o", str(b), "--duration", "0.3", "--nodes",
                 "--json"]) == 0
    capsys.readouterr()
    with h5py.File(a, "r") as fa, h5py.File(b, "r") as fb:
        assert fa["x"].shape == fb["x"].shape == (7501,)      # two streamed chunks joined
        assert np.abs(fa["x"][:] - fb["x"][:]).max() < 1e-12 * np.ptp(fa["x"][:])
        assert fb["nodes"].shape == (7501, 61)
        assert fb["contacts/test"].shape == (7501, 2, 11)


def test_simulate_bad_physics_key_is_one_line(tmp_path, examples_dir, capsys):
    sc = _scenario(tmp_path, examples_dir, physics="dampnig = 0.1")
    rc = main(["simulate", str(sc), "-o", str(tmp_path / "x.h5")])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1
    assert "[physics]: unknown key 'dampnig'" in err[0] and "bench.toml" in err[0]


def test_scenario_beam_model_streams_the_physics(tmp_path, examples_dir):
    scenario = pytest.importorskip("orbitrig.sim.scenario")
    sc = scenario.Scenario.load(_scenario(tmp_path, examples_dir))
    src = sc.motion_source()
    m1, m2 = src.advance(0.01), src.advance(0.02)
    assert src.fault_order == pytest.approx(6.654, abs=1e-3)
    assert m1.t[-1] == m2.t[0] and m2.t[-1] == pytest.approx(0.02)
    assert m1.dt == pytest.approx(1 / 25000.0)

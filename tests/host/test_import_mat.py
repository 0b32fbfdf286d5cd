"""``orbitrig import`` of MATLAB files: v5 (scipy.io) and v7.3 (HDF5), variables and struct
fields, the rate given, held in a variable or a time vector, units, tach and level signals, and
one clear error for each bad input."""

from __future__ import annotations

import json
from pathlib import Path

import h5py
import numpy as np
import pytest
import scipy.io as sio

from orbitrig.host.cli import main
from orbitrig.host.errors import ImportFormatError
from orbitrig.host.importing.base import ImportOptions
from orbitrig.host.importing.mat import read_source
from orbitrig.host.recording import Recording

RIG_TEXT = """
[[sensor]]
name = "s0"
angle_deg = 0.0
channel = 0

[[accelerometer]]
name = "acc"
channel = 0
volts_per_g = 1.0

[[bearing]]
name = "b"
n_elements = 9
pitch_diameter_m = 0.039
element_diameter_m = 0.0079
rotating_ring = "inner"
"""
FS = 10_000.0


@pytest.fixture
def rig(tmp_path: Path) -> Path:
    p = tmp_path / "rig.toml"
    p.write_text(RIG_TEXT)
    return p


def _signal(n: int = 5000) -> np.ndarray:
    return 0.5 * np.sin(2 * np.pi * 120 * np.arange(n) / FS)


def _rig(path: Path):
    from orbitrig.fpga.rig import Rig
    return Rig.from_toml(path)


def test_v5_struct_field_rate_variable_and_units(tmp_path, rig, capsys):
    x = _signal()
    src = tmp_path / "v5.mat"
    sio.savemat(src, {"data": {"acc": x.reshape(-1, 1), "fs": FS}, "RPM": 1797})
    out = tmp_path / "v5.h5"
    assert main(["import", str(src), "--rig", str(rig), "-o", str(out), "--map",
                 "acc=data.acc", "--fs", "data.fs", "--unit", "g", "--speed-rpm", "1797",
                 "--json"]) == 0
    doc = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert doc["analog"] == {"acc": x.size}
    with Recording.open(out) as rec:
        s = rec.analog("acc")
        g = s.code * (10 / 32768)                      # 1 V/g
        assert np.max(np.abs(g - x)) < 10 / 32768
        assert np.allclose(np.diff(s.tick), 80e6 / FS, atol=1)
        assert rec.nominal_speed_rpm == 1797.0
        props = json.loads(rec.attrs["source_properties"])
        assert props["RPM"] == 1797 and props["mat_version"] == "5"


def test_time_vector_and_tach(tmp_path, rig):
    x = _signal()
    t = 0.25 + np.arange(x.size) / FS
    tach = (np.sin(2 * np.pi * 30 * (t - 0.25)) > 0.95).astype(float)
    src = tmp_path / "tv.mat"
    sio.savemat(src, {"acc": x, "t": t, "tach": tach})
    data = read_source(src, _rig(rig), ImportOptions(fs="t", unit="g", tach="tach",
                                                     tach_ppr=1))
    a = data.analog["acc"]
    assert a.rate_hz == pytest.approx(FS, rel=1e-9) and a.t0_s == pytest.approx(0.25)
    assert data.tach_t is not None and data.tach_t.size == pytest.approx(15, abs=1)
    assert np.allclose(np.diff(data.tach_t), 1 / 30, rtol=2e-3)


def test_level_signal_gives_edges(tmp_path, rig):
    lv = (np.arange(4000) // 50) % 2
    src = tmp_path / "lv.mat"
    sio.savemat(src, {"s0": lv.astype(np.uint8)})
    data = read_source(src, _rig(rig), ImportOptions(fs=FS, edges="both"))
    e = data.edges["s0"]
    assert e.tick.size == 79 and np.all(np.diff(e.tick) == 50 * 8000)
    assert list(e.level[:2]) == [1, 0]


def test_v73_hdf5(tmp_path, rig):
    x = _signal()
    src = tmp_path / "v73.mat"
    with h5py.File(src, "w", userblock_size=512) as f:
        ds = f.create_dataset("acc", data=x.reshape(1, -1))      # MATLAB's N×1, transposed
        ds.attrs["MATLAB_class"] = np.bytes_("double")
        g = f.create_group("meta")
        g.create_dataset("fs", data=np.array([[FS]]))
    with open(src, "r+b") as f:
        f.write(b"MATLAB 7.3 MAT-file".ljust(116, b" "))
    data = read_source(src, _rig(rig), ImportOptions(fs="meta.fs", unit="g"))
    assert data.attrs["mat_version"] == "7.3"
    assert np.allclose(data.analog["acc"].values, x)


def test_errors_name_the_file_and_the_item(tmp_path, rig):
    src = tmp_path / "e.mat"
    sio.savemat(src, {"acc": _signal(), "matrix": np.ones((3, 3)), "name": "text"})
    r = _rig(rig)
    with pytest.raises(ImportFormatError, match=r"e\.mat: the sampling rate .* --fs"):
        read_source(src, r, ImportOptions())
    with pytest.raises(ImportFormatError, match="no variable 'nope'"):
        read_source(src, r, ImportOptions(fs=FS, mapping={"acc": "nope"}))
    with pytest.raises(ImportFormatError, match="shape"):
        read_source(src, r, ImportOptions(fs=FS, mapping={"acc": "matrix"}))
    with pytest.raises(ImportFormatError, match="not numeric"):
        read_source(src, r, ImportOptions(fs=FS, mapping={"acc": "name"}))
    with pytest.raises(ImportFormatError, match="no sensor, probe or accelerometer 'zz'"):
        read_source(src, r, ImportOptions(fs=FS, mapping={"zz": "acc"}))
    with pytest.raises(ImportFormatError, match="--fs acc"):
        read_source(src, r, ImportOptions(fs="acc"))               # not a uniform time vector
    bad = tmp_path / "bad.mat"
    bad.write_bytes(b"not a mat file at all" * 10)
    with pytest.raises(ImportFormatError, match="not a readable MAT file"):
        read_source(bad, r, ImportOptions(fs=FS))


def test_tach_import_then_order_tracked_diagnosis(tmp_path, rig, capsys):
    """Shocks at the outer-race order under a 10 % speed ramp, with a once-per-revolution
    tachometer: the envelope is order-tracked on the tach and the outer-race fault called."""
    fs, seconds = 20_000.0, 8.0
    t = np.arange(int(fs * seconds)) / fs
    f = 25.0 * (1 + 0.1 * t / seconds)
    theta = 2 * np.pi * np.cumsum(f) / fs
    tach = (np.mod(theta, 2 * np.pi) < 0.3).astype(float)
    bpfo = 0.5 * 9 * (1 - 0.0079 / 0.039)
    rng = np.random.default_rng(4)
    x = 0.3 * rng.standard_normal(t.size)
    hits = np.interp(np.arange(1, int(theta[-1] / (2 * np.pi) * bpfo)) * 2 * np.pi / bpfo,
                     theta, t)
    tau = np.arange(160) / fs
    ring = np.exp(-np.pi * 4000 / 20 * tau) * np.sin(2 * np.pi * 4000 * tau)
    for h in hits:
        i0 = int(np.ceil(h * fs))
        x[i0:i0 + tau.size] += ring[: max(0, min(tau.size, t.size - i0))]
    src = tmp_path / "tach.mat"
    sio.savemat(src, {"acc": x, "tach": tach})
    out = tmp_path / "tach.h5"
    assert main(["import", str(src), "--rig", str(rig), "-o", str(out), "--fs", str(fs),
                 "--unit", "g", "--tach", "tach", "--tach-ppr", "1", "--json"]) == 0
    capsys.readouterr()
    assert main(["diagnose", str(out), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    env = doc["envelope"][0]
    assert env["speed_source"] == "tach"
    assert [x["fault"] for x in doc["bearing_faults"]] == ["outer"]
    assert abs(doc["bearing_faults"][0]["order"] / bpfo - 1) < 0.005

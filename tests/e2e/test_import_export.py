"""Export then import: the TDMS written by ``orbitrig export`` comes back through ``orbitrig
import`` (no --map) with the same edges, analog codes and diagnosis; the MAT file opens in
scipy.io with the documented layout."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from orbitrig.host.cli import main
from orbitrig.host.recording import Recording

ROOT = Path(__file__).resolve().parents[2]
RIG = ROOT / "examples" / "paper-bench-rig.toml"


def _json(capsys: pytest.CaptureFixture[str]) -> dict:
    return json.loads(capsys.readouterr().out.strip().splitlines()[-1])


def test_tdms_round_trip_same_edges_and_diagnosis(small_recording, tmp_path, capsys):
    tdms = tmp_path / "rec.tdms"
    assert main(["export", str(small_recording), "--to", "tdms", "-o", str(tdms), "--json"]) == 0
    doc = _json(capsys)
    assert doc["format"] == "tdms" and set(doc["edges"]) == {"s0", "s120", "s240"}
    from nptdms import TdmsFile

    f = TdmsFile.read(str(tdms))
    assert f.properties["orbitrig_format"] == "orbitrig-export"
    assert {g.name for g in f.groups()} >= {"edges", "analog", "events", "drive"}
    assert f["analog"]["px"].properties["unit_string"] == "m"
    back = tmp_path / "back.h5"
    assert main(["import", str(tdms), "-o", str(back), "--json"]) == 0     # its own rig text
    capsys.readouterr()
    with Recording.open(small_recording) as a, Recording.open(back) as b:
        assert b.imported and b.clock_hz == a.clock_hz and b.start_tick == a.start_tick
        for s in a.sensors:
            assert np.array_equal(a.edges(s).tick, b.edges(s).tick)
            assert np.array_equal(a.edges(s).level, b.edges(s).level)
        for p in a.analog_names:
            assert np.array_equal(a.analog(p).tick, b.analog(p).tick)
            assert np.array_equal(a.analog(p).code, b.analog(p).code)
    assert main(["diagnose", str(small_recording), "--json"]) == 0
    d1 = _json(capsys)
    assert main(["diagnose", str(back), "--json"]) == 0
    d2 = _json(capsys)
    for key in ("spectral_indicator", "harmonic_energy", "fault_detected", "fault_order_used",
                "semi_major_axis_m", "speed_rpm", "bearing_faults"):
        assert d1[key] == d2[key], key


def test_mat_export_layout(small_recording, tmp_path, capsys):
    from scipy.io import loadmat

    cal = tmp_path / "cal.json"
    assert main(["calibrate", str(small_recording), "-o", str(cal), "--json"]) == 0
    capsys.readouterr()
    out = tmp_path / "rec.mat"
    assert main(["export", str(small_recording), "--to", "mat", "-o", str(out),
                 "--calibration", str(cal)]) == 0
    capsys.readouterr()
    m = loadmat(str(out), simplify_cells=True)
    assert m["orbitrig_format"] == "orbitrig-export"
    with Recording.open(small_recording) as rec:
        e = rec.edges("s0")
        assert np.array_equal(m["edges"]["s0"]["tick"], e.tick)
        assert np.allclose(m["edges"]["s0"]["seconds"], rec.seconds(e.tick))
        px = rec.analog("px")
        assert m["analog"]["px"]["unit"] == "m"
        assert np.allclose(m["analog"]["px"]["values"], px.code * rec.rig.probes[0].metres_per_code)
        assert m["analog"]["px"]["fs"] == pytest.approx(rec.rig.capture.analog_rate_hz)
        assert "[encoder]" in m["rig"]
    assert json.loads(m["calibration"])["sensors"]
    assert set(m["events"]) >= {"kind", "tick_start", "message"}


def _transitions_csv(rec: Recording, path: Path) -> None:
    """The recording's sensor edges as a logic analyser writes them: the lines' levels at the
    start, then one row per transition with the level of every channel after it."""
    names = rec.sensors
    tick = np.concatenate([rec.edges(n).tick for n in names])
    who = np.concatenate([np.full(rec.n_edges(n), i) for i, n in enumerate(names)])
    lvl = np.concatenate([rec.edges(n).level for n in names])
    order = np.argsort(tick, kind="stable")
    tick, who, lvl = tick[order], who[order], lvl[order]
    state = np.zeros((tick.size, len(names)), np.int64)
    for i in range(len(names)):
        mine = who == i
        idx = np.maximum.accumulate(np.where(mine, np.arange(tick.size), -1))
        first = int(lvl[mine][0]) ^ 1
        state[:, i] = np.where(idx >= 0, lvl[np.maximum(idx, 0)], first)
    t = rec.seconds(tick)
    head = "Time[s], " + ", ".join(f"Channel {rec.rig.sensor(n).channel}" for n in names)
    start = [int(rec.edges(n).level[0]) ^ 1 for n in names]
    rows = [f"{0.0:.10f}, " + ", ".join(str(v) for v in start)]
    rows += [f"{x:.10f}, " + ", ".join(str(v) for v in r) for x, r in zip(t, state)]
    path.write_text(head + "\n" + "\n".join(rows) + "\n")


def test_a_logic_analyser_capture_of_the_bench_calibrates_and_diagnoses(small_recording,
                                                                       tmp_path, capsys):
    """The emulated bench's three sensor lines as a logic analyser's CSV export: the same edges,
    the same calibration and, without the probes, the same angle-sensor diagnosis."""
    csv = tmp_path / "bench.csv"
    with Recording.open(small_recording) as rec:
        _transitions_csv(rec, csv)
    back = tmp_path / "csv.h5"
    assert main(["import", str(csv), "-o", str(back), "--rig", str(RIG), "--clock-hz", "80e6"]) \
        == 0
    capsys.readouterr()
    with Recording.open(small_recording) as a, Recording.open(back) as b:
        for s in a.sensors:     # the CSV's time is the original's time since arm
            assert np.array_equal(a.edges(s).tick - a.start_tick, b.edges(s).tick)
            assert np.array_equal(a.edges(s).level, b.edges(s).level)
    cals, diags = [], []
    for rec in (small_recording, back):
        assert main(["calibrate", str(rec), "-o", str(tmp_path / "c.json"), "--json"]) == 0
        cals.append(_json(capsys))
        assert main(["diagnose", str(rec), "--json"]) == 0
        diags.append(_json(capsys))
    assert cals[0]["sensors"] == cals[1]["sensors"]
    for key in ("spectral_indicator", "harmonic_energy", "fault_detected", "fault_order_used",
                "semi_major_axis_m", "speed_rpm", "angle_sensors"):
        assert diags[0][key] == diags[1][key], key
    assert diags[0]["probes"] and diags[1].get("probes") is None     # the CSV has no probes


def test_a_tdms_file_of_another_program_calibrates_and_diagnoses(small_recording, tmp_path,
                                                                 capsys):
    """The emulated bench as another program would log it in TDMS (edge times in seconds,
    the probes as waveforms in metres), mapped with --map: the same calibration and diagnosis."""
    from nptdms import ChannelObject, GroupObject, RootObject, TdmsWriter

    src = tmp_path / "lab.tdms"
    objs = [RootObject(properties={"program": "a LabVIEW VI"}), GroupObject("Encoder"),
            GroupObject("Probes")]
    with Recording.open(small_recording) as rec:
        for s in rec.sensors:
            objs.append(ChannelObject("Encoder", s.upper(), rec.seconds(rec.edges(s).tick)))
        for p in rec.rig.probes:
            a = rec.analog(p.name)
            props = {"unit_string": "m", "wf_increment": 1 / rec.rig.capture.analog_rate_hz,
                     "wf_start_offset": float(rec.seconds(a.tick[:1])[0])}
            objs.append(ChannelObject("Probes", p.name.upper(), a.code * p.metres_per_code,
                                      properties=props))
    with TdmsWriter(str(src)) as w:
        w.write_segment(objs)
    maps = [f"{s}=Encoder/{s.upper()}" for s in ("s0", "s120", "s240")] + \
        [f"{p}=Probes/{p.upper()}" for p in ("px", "py")]
    back = tmp_path / "lab.h5"
    assert main(["import", str(src), "-o", str(back), "--rig", str(RIG)]
                + [x for m in maps for x in ("--map", m)]) == 0
    capsys.readouterr()
    out = []
    for rec in (small_recording, back):
        assert main(["calibrate", str(rec), "-o", str(tmp_path / "c.json"), "--json"]) == 0
        cal = _json(capsys)
        assert main(["diagnose", str(rec), "--json"]) == 0
        out.append((cal, _json(capsys)))
    assert out[0][0]["sensors"] == out[1][0]["sensors"]
    for key in ("spectral_indicator", "harmonic_energy", "fault_detected", "fault_order_used",
                "semi_major_axis_m", "speed_rpm", "angle_sensors", "probes"):
        assert out[0][1][key] == out[1][1][key], key

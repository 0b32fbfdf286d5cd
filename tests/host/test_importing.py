"""orbitrig import: the format registry, the logic-analyser CSV and TDMS readers, their
errors (one line naming the file and the item, nothing written) and the imported recording."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from orbitrig.host import importing
from orbitrig.host.cli import main
from orbitrig.host.errors import ImportFormatError, UsageError
from orbitrig.host.importing.base import ImportOptions, import_recording
from orbitrig.host.recording import Recording

RIG = """
[encoder]
pole_pairs = 4
[[sensor]]
name = "a"
angle_deg = 0
channel = 0
interpolation = 1
[[sensor]]
name = "b"
angle_deg = 120
channel = 1
interpolation = 1
[[probe]]
name = "px"
angle_deg = 0
channel = 0
[capture]
edge_mode = "both"
"""


@pytest.fixture
def rig(tmp_path: Path) -> Path:
    p = tmp_path / "rig.toml"
    p.write_text(RIG)
    return p


def _csv(path: Path, header: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """Two square waves as transition rows at 0.5 µs steps; returns each channel's edge times."""
    step = 0.5e-6
    ta = np.arange(1, 200) * 2000 * step                    # channel 0 toggles every 1 ms
    tb = np.arange(1, 150) * 2600 * step + 3 * step          # channel 1 every 1.3 ms
    t = np.unique(np.concatenate(([0.25], ta + 0.25, tb + 0.25)))
    la = (np.searchsorted(ta + 0.25, t, side="right") % 2)
    lb = (np.searchsorted(tb + 0.25, t, side="right") % 2)
    rows = [f"{x:.7f}, {p}, {q}" for x, p, q in zip(t, la, lb)]
    path.write_text(("Time[s], Channel 0, Channel 1\n" if header else "") + "\n".join(rows) + "\n")
    return ta + 0.25, tb + 0.25


def test_formats_are_guessed_from_the_suffix_and_a_missing_reader_is_one_line(monkeypatch):
    assert importing.guess_format("x.CSV") == "csv" and importing.guess_format("x.tdms") == "tdms"
    assert importing.guess_format("x.bin", "mat") == "mat"
    with pytest.raises(UsageError, match="cannot tell the format"):
        importing.guess_format("x.bin")
    monkeypatch.setitem(importing.FORMATS, "mat", "orbitrig.host.importing.no_such_reader")
    with pytest.raises(ImportFormatError, match="its reader .*no_such_reader is not part"):
        importing.reader("mat")


def test_csv_edges_clock_and_levels(tmp_path, rig):
    src = tmp_path / "capture.csv"
    ta, tb = _csv(src)
    res = import_recording(src, tmp_path / "rec.h5", rig)
    assert res.clock_hz == 2e6
    assert any("finest time step" in n for n in res.notes)
    with Recording.open(res.path) as rec:
        assert rec.imported and rec.n_words == 0 and rec.verify() == []
        a, b = rec.edges("a"), rec.edges("b")
        assert a.tick.size == ta.size and b.tick.size == tb.size
        assert np.array_equal(a.tick, np.rint(ta * 2e6).astype(np.int64))
        assert np.array_equal(a.level, (np.arange(ta.size) + 1) % 2)
        attrs = rec.attrs
        assert attrs["source"] == "capture.csv" and len(attrs["source_sha256"]) == 64
        assert json.loads(attrs["import_options"])["edges"] is None
        assert rec.summary()["imported"] is True


def test_csv_without_header_map_edges_and_clock(tmp_path, rig):
    src = tmp_path / "noheader.csv"
    ta, tb = _csv(src, header=False)
    opts = ImportOptions(mapping={"a": "Channel 1", "b": "Channel 0"}, edges="rising",
                         clock_hz=1e7)
    res = import_recording(src, tmp_path / "rec.h5", rig, options=opts)
    with Recording.open(res.path) as rec:
        a = rec.edges("a")
        assert rec.clock_hz == 1e7
        assert np.array_equal(a.tick, np.rint(tb[0::2] * 1e7).astype(np.int64))
        assert np.all(a.level == 1)


@pytest.mark.parametrize("edit, match", [
    (lambda rows: rows.replace("Channel 1", "Chan 1"), "no column 'Channel 1' for sensor 'b'"),
    (lambda rows: rows.replace("0.2520000", "0.2620000", 1), "time goes backwards at data row"),
])
def test_csv_errors_name_file_and_item_and_write_nothing(tmp_path, rig, edit, match):
    src = tmp_path / "bad.csv"
    _csv(src)
    src.write_text(edit(src.read_text()))
    out = tmp_path / "rec.h5"
    with pytest.raises(ImportFormatError, match=match) as exc:
        import_recording(src, out, rig)
    assert str(src) in str(exc.value)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bad.csv", "rig.toml"]


def _foreign_tdms(path: Path, rate_y: float = 1e4) -> tuple[np.ndarray, np.ndarray]:
    from nptdms import ChannelObject, GroupObject, RootObject, TdmsWriter

    ta = np.cumsum(np.full(800, 1e-3)) + 0.01
    tb = (np.arange(1, 700) * 1.3e-3 * 80e6).astype(np.int64)
    x = 1e-5 * np.sin(np.arange(5000) / 50.0)
    with TdmsWriter(str(path)) as w:
        w.write_segment([
            RootObject(properties={"operator": "lab", "rig_id": 7}),
            GroupObject("Encoder", properties={"clock_hz": 80e6}),
            ChannelObject("Encoder", "A", ta),
            ChannelObject("Encoder", "B", tb),
            ChannelObject("Vib", "X", x, properties={"wf_increment": 1e-4, "unit_string": "m",
                                                     "wf_start_offset": 0.0}),
            ChannelObject("Vib", "Y", x, properties={"wf_increment": 1.0 / rate_y,
                                                     "unit_string": "m"}),
        ])
    return ta, tb


def test_tdms_from_another_program(tmp_path, rig):
    src = tmp_path / "lab.tdms"
    ta, tb = _foreign_tdms(src)
    opts = ImportOptions(mapping={"a": "Encoder/A", "b": "Encoder/B", "px": "Vib/X"})
    res = import_recording(src, tmp_path / "rec.h5", rig, options=opts)
    with Recording.open(res.path) as rec:
        assert rec.clock_hz == 80e6
        assert np.array_equal(rec.edges("a").tick, np.rint(ta * 80e6).astype(np.int64))
        assert np.array_equal(rec.edges("b").tick, tb)
        px = rec.analog("px")
        per = rec.rig.probes[0].metres_per_code
        assert px.code.size == 5000 and np.allclose(px.code * per, 1e-5 * np.sin(
            np.arange(5000) / 50.0), atol=per)
        assert np.all(np.diff(px.tick) == 8000)
        props = json.loads(rec.attrs["source_properties"])
        assert props["file"] == {"operator": "lab", "rig_id": 7}


def test_tdms_errors(tmp_path, rig):
    src = tmp_path / "lab.tdms"
    _foreign_tdms(src, rate_y=2e4)
    out = tmp_path / "rec.h5"
    with pytest.raises(ImportFormatError, match="group 'Encoder' has no channel 'C'"):
        import_recording(src, out, rig, options=ImportOptions(mapping={"a": "Encoder/C"}))
    with pytest.raises(ImportFormatError, match="not an orbitrig export; map its channels"):
        import_recording(src, out, rig)
    with pytest.raises(UsageError, match="the file carries no rig file: give --rig"):
        import_recording(src, out, None)
    rig2 = tmp_path / "rig2.toml"
    rig2.write_text(RIG + '[[probe]]\nname = "py"\nangle_deg = 90\nchannel = 1\n')
    with pytest.raises(ImportFormatError, match="mixed sampling rates"):
        import_recording(src, out, rig2, options=ImportOptions(
            mapping={"px": "Vib/X", "py": "Vib/Y"}))
    assert not out.exists() and not list(tmp_path.glob(".*importing"))


def test_tdms_time_going_backwards_is_refused(tmp_path, rig):
    from nptdms import ChannelObject, TdmsWriter

    src = tmp_path / "back.tdms"
    with TdmsWriter(str(src)) as w:
        w.write_segment([ChannelObject("Encoder", "A", np.array([0.1, 0.2, 0.15, 0.3]))])
    with pytest.raises(ImportFormatError, match="Encoder/A: time goes backwards after edge 1"):
        import_recording(src, tmp_path / "rec.h5", rig,
                         options=ImportOptions(mapping={"a": "Encoder/A"}))
    assert not (tmp_path / "rec.h5").exists()


def test_cli_import_and_info_say_it_is_imported(tmp_path, rig, capsys):
    src = tmp_path / "capture.csv"
    _csv(src)
    out = tmp_path / "rec.h5"
    assert main(["import", str(src), "-o", str(out), "--rig", str(rig)]) == 0
    assert "finest time step" in capsys.readouterr().out
    assert main(["info", str(out)]) == 0
    assert "imported  from capture.csv (csv" in capsys.readouterr().out
    assert main(["import", str(src), "-o", str(out), "--rig", str(rig)]) == 2
    assert "file exists" in capsys.readouterr().err


def test_tdms_waveform_start_times_and_a_sampled_line(tmp_path, rig):
    from nptdms import ChannelObject, GroupObject, RootObject, TdmsWriter

    src = tmp_path / "daq.tdms"
    line = (np.arange(20000) // 50 % 2).astype(np.float64) * 5.0      # a 5 V square wave
    t0 = np.datetime64("2024-03-01T10:00:00.000000")
    with TdmsWriter(str(src)) as w:
        w.write_segment([RootObject(), GroupObject("daq"),
                         ChannelObject("daq", "enc", line, properties={
                             "wf_increment": 1e-5, "wf_start_time": t0}),
                         ChannelObject("daq", "x", np.zeros(1000), properties={
                             "wf_increment": 1e-5, "unit_string": "V",
                             "wf_start_time": t0 + np.timedelta64(50, "ms")})])
    opts = ImportOptions(mapping={"a": "daq/enc", "px": "daq/x"}, clock_hz=1e6)
    res = import_recording(src, tmp_path / "rec.h5", rig, options=opts)
    with Recording.open(res.path) as rec:
        a = rec.edges("a")
        assert a.tick.size == 399 and np.array_equal(np.diff(a.tick), np.full(398, 500))
        assert int(rec.analog("px").tick[0]) == 50_000      # 50 ms after the line starts


@pytest.mark.parametrize("kwargs, match", [
    ({"mapping": ["a"]}, "--map a: use NAME=COLUMN"),
    ({"mapping": ["a=x", "a=y"]}, "'a' is mapped twice"),
    ({"edges": "up"}, "--edges up: use rising, falling or both"),
    ({"clock_hz": 0.0}, "--clock-hz 0.0: must be a positive number"),
    ({"tach_ppr": 0}, "--tach-ppr 0: must be >= 1"),
])
def test_bad_options_are_one_line_each(kwargs, match):
    with pytest.raises(UsageError, match=match):
        ImportOptions(**kwargs)

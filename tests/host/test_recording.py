"""Recordings: writer/reader round trip, crash safety, and clear errors for bad files."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import h5py
import numpy as np
import pytest

from orbitrig.fpga import words as W
from orbitrig.host.errors import RecordingError
from orbitrig.host.recording import Recording
from orbitrig.host.recording_format import EVENT_DTYPE, event_row
from orbitrig.host.recording_writer import RecordingWriter
from tests.host.conftest import ROOT


class _Truth:
    def attrs(self) -> dict:
        return {"fault_order": 6.654, "seed": 3, "defect": {"ring": "inner", "width_m": 0.0028}}

    def signature(self) -> dict:
        return {"s0": np.linspace(0, 1e-4, 768), "s120": np.zeros(768), "s240": np.ones(768)}


def _stream(n_rev: float = 0.05) -> np.ndarray:
    """A small valid word stream: header, heartbeats, edges on 3 channels, analog on 2."""
    hdr = W.encode_header(3, 2, 80_000_000)
    hb = W.encode_heartbeat(np.arange(0, 4_000_000, 800_000))
    ticks = np.arange(100, 4_000_000, 12_500)
    e = [W.encode_edges(ch, np.arange(ticks.size) % 2, np.arange(ticks.size), ticks + ch)
         for ch in range(3)]
    a = [W.encode_analog(m, (np.arange(ticks.size) * 7) % 1000, ticks + 5) for m in range(2)]
    allw = np.concatenate([hb, *e, *a])
    order = np.argsort(np.concatenate([np.arange(0, 4_000_000, 800_000), *[ticks + c for c in
                                       range(3)], ticks + 5, ticks + 5]), kind="stable")
    return np.concatenate([[hdr], allw[order]]).astype(np.uint64)


def _write(path: Path, rig, words: np.ndarray, truth=None, close: bool = True) -> RecordingWriter:
    w = RecordingWriter(path, rig, source="test:unit", start_tick=0, clock_hz=80e6,
                        firmware={"firmware_id": 0x4F524247, "version": "1.0.0"}, truth=truth,
                        attrs={"note": "unit"})
    dec = W.decode(words)
    w.append_words(words[: words.size // 2])
    w.append_words(words[words.size // 2:])
    for s in rig.sensors:
        e = dec.edges[s.channel]
        w.append_edges(s.name, e.tick, e.level, e.seq)
    for p in rig.probes:
        a = dec.analog[p.channel]
        w.append_analog(p.name, a.tick, a.code)
    w.append_event("overflow", tick_start=1000, tick_end=2000, count=5, message="dropped 5")
    w.append_event("missing_edges", channel=1, tick_start=3000, tick_end=4000, count=2)
    if close:
        w.close("duration", {"duration_s": 0.05})
    return w


def test_round_trip(tmp_path, rig):
    words = _stream()
    path = tmp_path / "r.h5"
    w = RecordingWriter(path, rig, source="test:unit", start_tick=0, clock_hz=80e6,
                        truth=_Truth())
    dec = W.decode(words)
    w.append_words(words)
    for s in rig.sensors:
        e = dec.edges[s.channel]
        w.append_edges(s.name, e.tick, e.level, e.seq)
    for p in rig.probes:
        a = dec.analog[p.channel]
        w.append_analog(p.name, a.tick, a.code)
    w.append_truth({"t": np.arange(5) / 1e3, "theta0": np.arange(5.0), "x": np.zeros(5),
                    "y": np.ones(5)})
    th = threading.Thread(target=lambda: [w.append_drive(None, 52.3, 52.0 + i, 1.5, 0x11)
                                          for i in range(10)])
    th.start()
    th.join()
    w.set_sensor_config("s0", bytes(range(47)), {"release": "0x09"})
    w.set_sensor_config("s0", bytes(range(1, 48)), {"release": "0x09", "port": "loop://"})
    w.mark("bearing warm")
    w.close("duration")
    with Recording.open(path) as rec:
        assert rec.complete and rec.stop_reason == "duration"
        assert np.array_equal(rec.words(), words) and rec.words().dtype == np.uint64
        for s in rig.sensors:
            e = rec.edges(s.name)
            assert np.array_equal(e.tick, dec.edges[s.channel].tick)
            assert np.array_equal(e.seq, dec.edges[s.channel].seq)
            assert e.tick.dtype == np.int64 and e.level.dtype == np.uint8
        assert np.array_equal(rec.analog("py").code, dec.analog[1].code)
        assert rec.rig.sensors == rig.sensors and rec.clock_hz == 80e6 and rec.start_tick == 0
        assert rec.source == "test:unit"
        tr = rec.truth
        assert tr.fault_order == pytest.approx(6.654) and tr.attrs["defect"]["ring"] == "inner"
        assert np.array_equal(tr.y, np.ones(5)) and tr.signature["s0"].size == 768
        d = rec.drive
        assert d.size == 10 and np.allclose(d["speed"], 52.0 + np.arange(10))
        assert np.all(d["status"] == 0x11)
        cfg = rec.sensor_config("s0")
        assert cfg.registers == bytes(range(1, 48)) and cfg.info["port"] == "loop://"
        assert rec.sensor_config("s120") is None
        assert rec.events_of("mark")["message"][0] == b"bearing warm"
        assert rec.verify() == []
        assert rec.duration_s == (100 + 12_500 * 319 + 5) / 80e6   # the last analog sample


def test_gaps_per_sensor(tmp_path, rig):
    _write(tmp_path / "g.h5", rig, _stream())
    with Recording.open(tmp_path / "g.h5") as rec:
        assert rec.gaps().tolist() == [[1000, 2000], [3000, 4000]]
        assert rec.gaps("s120").tolist() == [[1000, 2000], [3000, 4000]]
        assert rec.gaps("s0").tolist() == [[1000, 2000]]
        s = rec.summary()
        assert s["overflow_events"] == 1 and s["dropped_events"] == 5 and not s["has_truth"]
        assert s["edges"] == {"s0": 320, "s120": 320, "s240": 320}


def test_refuses_to_overwrite(tmp_path, rig):
    _write(tmp_path / "x.h5", rig, _stream())
    with pytest.raises(RecordingError, match="x.h5: file exists"):
        RecordingWriter(tmp_path / "x.h5", rig, source="s", start_tick=0, clock_hz=80e6)


def test_unknown_event_kind():
    with pytest.raises(RecordingError, match="event kind 'oops' is unknown"):
        event_row("oops")


_CRASH = r"""
import sys, time, numpy as np
sys.path.insert(0, {root!r})
from orbitrig.fpga.rig import Rig
from orbitrig.fpga import words as W
from orbitrig.host.recording_writer import RecordingWriter
rig = Rig.from_toml({rig!r})
w = RecordingWriter({path!r}, rig, source="crash", start_tick=0, clock_hz=80e6)
n = 0
while True:
    w.append_words(W.encode_heartbeat(np.arange(n, n + 1000) * 800_000))
    w.append_edges("s0", np.arange(n, n + 1000), np.zeros(1000), np.arange(n, n + 1000))
    n += 1000
    w.flush()
    print(n, flush=True)
    time.sleep(0.005)
"""


def test_kill_9_leaves_a_readable_file(tmp_path):
    path = tmp_path / "crash.h5"
    code = _CRASH.format(root=str(ROOT), rig=str(ROOT / "examples/paper-bench-rig.toml"),
                         path=str(path))
    p = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
    flushed = 0
    t0 = time.monotonic()
    while flushed < 20_000 and time.monotonic() - t0 < 60:
        flushed = int(p.stdout.readline() or 0)
    os.kill(p.pid, signal.SIGKILL)
    p.wait()
    with Recording.open(path) as rec:
        assert not rec.complete and rec.stop_reason is None
        assert rec.n_words >= flushed and rec.n_edges("s0") >= flushed
        w = rec.words()
        assert np.array_equal(w, W.encode_heartbeat(np.arange(w.size) * 800_000))
        assert rec.duration_s == pytest.approx((w.size - 1) * 0.01)


def test_unequal_group_lengths_are_cut_to_the_shortest(tmp_path, rig):
    path = tmp_path / "u.h5"
    _write(path, rig, _stream())
    with h5py.File(path, "r+") as f:
        f["edges/s0/level"].resize((100,))
    with Recording.open(path) as rec:
        assert len(rec.edges("s0")) == 100 and rec.n_edges("s0") == 100


# --- bad files ------------------------------------------------------------------------------
def test_missing_file(tmp_path):
    with pytest.raises(RecordingError, match="nope.h5: no such file"):
        Recording.open(tmp_path / "nope.h5")


def test_not_hdf5(tmp_path):
    p = tmp_path / "text.h5"
    p.write_text("hello\n" * 100)
    with pytest.raises(RecordingError, match="text.h5: not an HDF5 file"):
        Recording.open(p)


def test_foreign_hdf5(tmp_path):
    p = tmp_path / "foreign.h5"
    with h5py.File(p, "w") as f:
        f["data"] = np.arange(3)
    with pytest.raises(RecordingError, match="foreign.h5: not an orbitrig recording"):
        Recording.open(p)


def test_truncated_file(tmp_path, rig):
    p = tmp_path / "t.h5"
    _write(p, rig, _stream())
    data = p.read_bytes()
    p.write_bytes(data[: len(data) // 3])
    with pytest.raises(RecordingError, match="t.h5: "):
        with Recording.open(p) as rec:
            rec.words()
            [rec.edges(s) for s in rec.sensors]


@pytest.mark.parametrize("edit, words", [
    (lambda f: f.__delitem__("edges/s120/tick"), "dataset edges/s120/tick missing"),
    (lambda f: f.__delitem__("raw/words"), "dataset raw/words missing"),
    (lambda f: (f.__delitem__("analog/px/code"), f.create_dataset("analog/px/code", data=[1.0])),
     "dataset analog/px/code has dtype float64, expected int16"),
    (lambda f: f.attrs.__setitem__("format_version", "2.0"), "format 2.0 is not readable"),
    (lambda f: f.attrs.__setitem__("rig", "[encoder]\npole_pairs = -3\n"),
     "root attribute 'rig' is not a valid rig file"),
    (lambda f: f.attrs.__delitem__("clock_hz"), "root attribute 'clock_hz' missing"),
    (lambda f: (f.__delitem__("events"), f.create_dataset("events", data=np.zeros(3))),
     "dataset events lacks the fields kind"),
])
def test_tampered_files_name_what_is_wrong(tmp_path, rig, edit, words):
    p = tmp_path / "bad.h5"
    _write(p, rig, _stream())
    with h5py.File(p, "r+") as f:
        edit(f)
    with pytest.raises(RecordingError, match=words) as exc:
        Recording.open(p)
    assert "bad.h5" in str(exc.value) and "\n" not in str(exc.value)


def test_verify_finds_tampered_data(tmp_path, rig):
    p = tmp_path / "v.h5"
    _write(p, rig, _stream())
    with h5py.File(p, "r+") as f:
        f["edges/s240/tick"][10] += 1
        f["raw/words"][-1] = 0
    with Recording.open(p) as rec:
        problems = rec.verify(chunk_words=256)
    assert any("/edges/s240: ticks differ" in x for x in problems)
    assert any("SHA-256" in x for x in problems)


def test_event_dtype_is_fixed_size():
    # SWMR cannot append variable-length data: every field must be fixed-size
    assert all(EVENT_DTYPE[n].itemsize > 0 and EVENT_DTYPE[n].kind != "O"
               for n in EVENT_DTYPE.names)

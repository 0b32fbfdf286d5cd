"""Every injected fault through the operator's commands, checked against the emulator's truth.

Each test writes a scenario with one ``[faults.*]`` table (docs/how-to/inject-faults.md), records it
with ``orbitrig acquire`` (emulated board, fast pacing unless pacing matters), and checks what the
operator sees: the events in ``/events`` (kind, tick range, counts equal to what the emulator
really did: the faulty stream compared with the same scenario without the fault), the message,
the exit status, and what ``orbitrig calibrate`` / ``orbit`` / ``diagnose`` do with the result.
The disk that fills up and ``kill -9`` need a process of their own (subprocesses).
"""

from __future__ import annotations

import json
import os
import resource
import signal
import subprocess
import time
from pathlib import Path

import h5py
import numpy as np
import pytest

from orbitrig.fpga import words as W
from orbitrig.host.acquire import Tuning, acquire
from orbitrig.host.cli import main
from orbitrig.host.errors import AcquisitionError
from orbitrig.host.recording import Recording
from orbitrig.host.rio import open_session
from orbitrig.sim.emulated_session import open_session as open_emulator
from orbitrig.sim.emulation import Emulation, generate_words
from orbitrig.sim.scenario import Scenario
from tests.orbitrig_command import ORBITRIG

ROOT = Path(__file__).resolve().parents[2]
EXAMPLES = ROOT / "examples"
HEALTHY = EXAMPLES / "paper-bench-healthy.toml"
DEFECT = EXAMPLES / "paper-bench.toml"
CLOCK = 80e6
BOUND = 1.5e-6           # calibration truth error on 4 s (tests/e2e/test_calibrate.py)


# --- helpers -------------------------------------------------------------------------------
def _scenario(tmp: Path, name: str, faults: str, base: Path = HEALTHY) -> Path:
    p = tmp / f"{name}.toml"
    p.write_text(base.read_text(encoding="utf-8") + "\n" + faults, encoding="utf-8")
    return p


def _cli(capsys, *args: str) -> tuple[int, dict | None, str]:
    """Run ``orbitrig ARGS`` in this process: (exit status, the JSON last line or None, stderr)."""
    capsys.readouterr()
    rc = main(list(args))
    out, err = capsys.readouterr()
    lines = out.strip().splitlines()
    doc = json.loads(lines[-1]) if lines and lines[-1].startswith("{") else None
    return rc, doc, err


def _acquire(capsys, scenario: Path, out: Path, duration: float, *extra: str):
    return _cli(capsys, "acquire", "--scenario", str(scenario), "-o", str(out), "--duration",
                str(duration), "--pace", "fast", "--json", "-f", *extra)


def _events(rec: Recording, kind: str) -> np.ndarray:
    return rec.events_of(kind)


def _edges(words: np.ndarray) -> dict[int, np.ndarray]:
    return {c: e.tick for c, e in W.decode(words).edges.items()}


@pytest.fixture(scope="module")
def tmp(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("faults")


@pytest.fixture(scope="module")
def clean_words() -> np.ndarray:
    """The healthy bench's 4 s stream without any fault (the reference the faults change)."""
    return generate_words(HEALTHY, 4.0)


@pytest.fixture(scope="module")
def clean(tmp, clean_words) -> dict:
    """A recording of the healthy bench without faults, its calibration and its orbit."""
    out = tmp / "clean.h5"
    with open_session(f"sim:{HEALTHY}", pace="fast", duration_s=4.0) as board:
        acquire(board, out, quiet=True, overwrite=True, handle_signals=False)
    assert main(["calibrate", str(out), "-o", str(tmp / "clean.json")]) == 0
    return {"path": out, "table": tmp / "clean.json"}


def _calibrate(capsys, rec: Path, table: Path) -> dict:
    rc, doc, err = _cli(capsys, "calibrate", str(rec), "-o", str(table), "--json")
    assert rc == 0, err
    return doc


def _orbit(capsys, rec: Path, table: Path) -> dict:
    rc, doc, err = _cli(capsys, "orbit", str(rec), "--calibration", str(table), "--json")
    assert rc == 0, err
    return doc


def _truth_error(doc: dict) -> float:
    return max(doc["truth_error_rms_rad"].values())


# --- host stall: the core's FIFO overflows --------------------------------------------------
def _core_dropped(scenario: Path, duration: float) -> int:
    """DroppedEvents of the emulated core after the run (the model's own counter)."""
    sc = Scenario.load(scenario)
    em = Emulation(sc, truth=False, threads=1)
    em.arm(sc.faults.arm_registers(dict(sc.rig.core_registers())))
    end = int(duration * CLOCK)
    while em.now < end:
        em.advance(min(em.now + int(0.5 * CLOCK), end))
    em.finish()
    em.close()
    return em.model.read("DroppedEvents")


def test_host_stall(tmp, capsys):
    at, dur = 1.0, 0.1
    sc = _scenario(tmp, "stall", f"[faults.host_stall]\nat_s = {at}\nduration_s = {dur}\n",
                   DEFECT)
    out = tmp / "stall.h5"
    rc, summary, err = _acquire(capsys, sc, out, 6.0)
    assert rc == 0, err
    words = generate_words(sc, 6.0)
    ref = W.decode(words)
    clean = W.decode(generate_words(DEFECT, 6.0))
    dropped = _core_dropped(sc, 6.0)
    lost = {c: len(clean.edges[c]) - len(ref.edges[c]) for c in ref.edges}
    lost_analog = sum(len(clean.analog[c]) - len(ref.analog[c]) for c in ref.analog)
    assert dropped > 0 and dropped == ref.dropped_events == sum(lost.values()) + lost_analog
    with Recording.open(out) as rec:
        assert rec.words().tobytes() == words.tobytes()
        ov = _events(rec, "overflow")
        assert ov["count"].sum() == dropped and ov.size == len(ref.overflows)
        assert _events(rec, "stall").size == 0      # an overflow, not a stalled capture
        a, b = int(at * CLOCK), int((at + dur) * CLOCK)
        assert (ov["tick_start"] >= a).all() and (ov["tick_start"] < b).all()
        assert (ov["tick_end"] >= b).all() and (ov["tick_end"] < b + int(1e-3 * CLOCK)).all()
        for s in rec.rig.sensors:
            me = _events(rec, "missing_edges")
            assert me["count"][me["channel"] == s.channel].sum() == lost[s.channel]
        n_gaps = len(rec.gaps())
    assert summary["overflow_events"] == ov.size and summary["dropped_events"] == dropped
    assert any(f"overflow: the core dropped {ov['count'][0]} events" in w
               for w in summary["warnings"])
    # downstream: calibration bridges the gap, the orbit flags it, the diagnosis skips it
    cal = _calibrate(capsys, out, tmp / "stall.json")
    assert {n: e["missing_edges"] for n, e in cal["edges"].items()} == \
        {s.name: lost[s.channel] for s in rec.rig.sensors}
    assert cal["gaps"]["count"] == n_gaps and cal["gaps"]["events"]["overflow"] == ov.size
    assert any("gap region" in w for w in cal["warnings"])
    assert _truth_error(cal) < 2.0e-6
    orb = _orbit(capsys, out, tmp / "stall.json")
    assert 0.97 < orb["valid_fraction"] < 1.0 and orb["gaps"]["count"] == n_gaps
    assert any("flagged invalid" in w for w in orb["warnings"])
    rc, diag, err = _cli(capsys, "diagnose", str(out), "--calibration", str(tmp / "stall.json"),
                         "--json")
    assert rc == 0, err
    assert any(n.startswith("edge gaps: using the longest valid stretch") for n in diag["notes"])
    assert diag["gaps"]["count"] == n_gaps
    assert abs(diag["fault_order_estimated"] - diag["truth"]["fault_order"]) < 0.02


# --- sensor dropout -------------------------------------------------------------------------
def test_sensor_dropout(tmp, capsys, clean, clean_words):
    at, dur = 1.5, 0.6          # longer than the 0.5 s silence threshold: both checks fire
    sc = _scenario(tmp, "dropout",
                   f'[faults.sensor_dropout]\nsensor = "s120"\nat_s = {at}\nduration_s = {dur}\n')
    out = tmp / "dropout.h5"
    rc, summary, err = _acquire(capsys, sc, out, 4.0)
    assert rc == 0, err
    words = generate_words(sc, 4.0)
    got, ref = _edges(words)[1], _edges(clean_words)[1]
    removed = np.setdiff1d(ref, got)
    a, b = int(at * CLOCK), int((at + dur) * CLOCK)
    assert removed.size > 0 and removed.min() >= a and removed.max() < b
    last_before = int(got[got < a][-1])
    first_after = int(got[got >= a][0])
    assert first_after >= b
    with Recording.open(out) as rec:
        assert rec.words().tobytes() == words.tobytes()
        gap = _events(rec, "edge_gap")
        assert gap.size == 1 and gap["channel"][0] == 1
        assert (gap["tick_start"][0], gap["tick_end"][0]) == (last_before, first_after)
        # estimated from the edges the other sensors saw meanwhile
        assert abs(int(gap["count"][0]) - removed.size) <= 2
        silent, resumed = _events(rec, "channel_silent"), _events(rec, "channel_resumed")
        assert silent["channel"].tolist() == [1] and silent["tick_start"][0] == last_before
        assert resumed["tick_end"][0] == first_after
        assert _events(rec, "overflow").size == 0 and _events(rec, "missing_edges").size == 0
        assert rec.gaps("s120").tolist() == [[last_before, first_after]]
        assert rec.gaps("s0").size == 0
    assert any("sensor dropout?" in w for w in summary["warnings"])
    assert any("s120: no edges for 0.5 s" in w for w in summary["warnings"])
    cal = _calibrate(capsys, out, tmp / "dropout.json")
    e = cal["edges"]["s120"]
    # the first edge after the dropout is the line coming back (here at the end of the
    # dropout when its level differs) and is dropped; the timing over 0.6 s counts the
    # missing edges within 0.5 % (resync_shifts), the signature pattern then places the runs
    # on each other exactly: the edges numbered are the ring's
    first_real = int(got[got > first_after][0]) if removed.size % 2 else first_after
    assert (first_after == b) == bool(removed.size % 2)
    if first_real == first_after:
        first_real = int(got[got > first_after][0])
    truth_missing = int(np.searchsorted(ref, first_real) - np.searchsorted(ref, last_before)) - 1
    assert e["dropouts"] == 1 and e["runs"] == 2
    assert abs(e["resync_shifts"][1] - e["resync_shifts"][0]) <= 0.005 * truth_missing
    assert e["missing_edges"] == truth_missing
    assert cal["edges"]["s0"]["missing_edges"] == 0
    assert _truth_error(cal) < BOUND
    orb = _orbit(capsys, out, clean["table"])
    assert orb["valid_fraction"] == pytest.approx(1 - dur / 4.0, abs=0.01)
    assert f"s120: {truth_missing} missing edges in 1 gap(s); the runs after them are " \
        "re-synchronised on the signature" in orb["warnings"]
    ref_orbit = _orbit(capsys, clean["path"], clean["table"])
    assert orb["x_rms_m"] == pytest.approx(ref_orbit["x_rms_m"], rel=0.05)


# --- glitch bursts --------------------------------------------------------------------------
def test_glitch_burst(tmp, capsys, clean, clean_words):
    sc = _scenario(tmp, "glitch", '[faults.glitch_burst]\nsensor = "s0"\nat_s = 2.0\n'
                                  'duration_s = 0.3\npulses = 80\nseed = 4\n')
    out = tmp / "glitch.h5"
    rc, summary, err = _acquire(capsys, sc, out, 4.0)
    assert rc == 0, err
    words = generate_words(sc, 4.0)
    got, ref = _edges(words)[0], _edges(clean_words)[0]
    extra = np.setdiff1d(got, ref)
    assert np.setdiff1d(ref, got).size == 0          # no real edge moved or lost
    widths = np.diff(extra)[::2]
    glitch_filter = Scenario.load(sc).rig.capture.glitch_filter_ticks
    # pulses around the filter threshold: the shorter ones never reach the host
    placed = Scenario.load(sc).faults.faults[0].widths
    assert placed.min() < glitch_filter <= placed.max()
    assert extra.size % 2 == 0 and (widths >= glitch_filter).all()
    passed = extra.size // 2
    with Recording.open(out) as rec:
        gl = _events(rec, "glitch")
        assert (gl["channel"] == 0).all() and gl["count"].sum() == passed
        assert gl["tick_start"].min() == extra.min() and gl["tick_end"].max() == extra.max()
        assert _events(rec, "edge_gap").size == 0 and _events(rec, "missing_edges").size == 0
    assert any("passed the glitch filter" in w for w in summary["warnings"])
    cal = _calibrate(capsys, out, tmp / "glitch.json")
    assert cal["edges"]["s0"]["glitch_pulses_removed"] == passed
    assert cal["edges"]["s0"]["missing_edges"] == 0 and cal["edges"]["s0"]["runs"] == 1
    assert _truth_error(cal) < BOUND
    orb = _orbit(capsys, out, clean["table"])
    assert any(f"s0: dropped {passed} glitch pulses" in w for w in orb["warnings"])
    assert orb["valid_fraction"] == 1.0


# --- the timestamp counter near its wraps -----------------------------------------------------
@pytest.mark.parametrize("start", [(1 << 40) - 40_000_000, (1 << 60) - 80_000_000],
                         ids=["2^40", "2^60"])
def test_counter_near_wrap(tmp, capsys, clean, start):
    sc = _scenario(tmp, f"wrap{start}", f"[faults.counter_preload]\nstart_tick = {start}\n")
    out = tmp / f"wrap{start}.h5"
    rc, summary, err = _acquire(capsys, sc, out, 4.0)
    assert rc == 0, err
    assert summary["events"] == {"start": 1, "stop": 1}        # nothing goes wrong at the wrap
    assert summary["duration_s"] == pytest.approx(4.0, abs=1e-3)
    with Recording.open(out) as rec, Recording.open(clean["path"]) as ref:
        assert rec.start_tick == start and rec.words().tobytes() == \
            generate_words(sc, 4.0).tobytes()
        wrap = 1 << 40 if start < 1 << 40 else 1 << 60
        for s in rec.sensors:
            t = rec.edges(s).tick           # full ticks, extended across the wrap
            assert t[0] < wrap < t[-1]
            assert np.array_equal(t - start, ref.edges(s).tick)
        for p in rec.probes:
            assert np.array_equal(rec.analog(p).tick - start, ref.analog(p).tick)
    cal = _calibrate(capsys, out, tmp / f"wrap{start}.json")
    ref_cal = _calibrate(capsys, clean["path"], tmp / "clean-again.json")
    assert cal["truth_error_rms_rad"] == ref_cal["truth_error_rms_rad"]
    assert _orbit(capsys, out, clean["table"])["x_rms_m"] == \
        _orbit(capsys, clean["path"], clean["table"])["x_rms_m"]


# --- read timeouts --------------------------------------------------------------------------
@pytest.mark.parametrize("pace", ["fast", "realtime"])
def test_read_timeouts_lose_nothing(tmp, capsys, pace):
    sc = _scenario(tmp, f"timeout-{pace}", "[faults.read_timeout]\nafter_words = 60000\n"
                                           "reads = 3\n")
    out = tmp / f"timeout-{pace}.h5"
    rc, summary, err = _cli(capsys, "acquire", "--scenario", str(sc), "-o", str(out),
                            "--duration", "1.5", "--pace", pace, "--json", "-f")
    assert rc == 0, err
    assert summary["stop_reason"] == "duration" or summary["stop_reason"] == "source_end"
    with Recording.open(out) as rec:
        to = _events(rec, "read_timeout")
        assert to.size == 1 and to["count"][0] == 3
        assert to["tick_start"][0] <= to["tick_end"][0]
        assert rec.words().tobytes() == generate_words(sc, 1.5).tobytes()
        assert rec.complete and rec.verify() == []
    assert any("DMA read timed out" in w for w in summary["warnings"])


def test_a_board_that_never_delivers_is_a_clear_error(tmp):
    sc = _scenario(tmp, "dead-dma", "[faults.read_timeout]\nafter_words = 20000\n"
                                    "reads = 100000000\n")
    out = tmp / "dead.h5"
    with open_session(f"sim:{sc}", pace="fast", duration_s=3.0) as board:
        with pytest.raises(AcquisitionError, match=r"no words for 0\.5 s while armed") as info:
            acquire(board, out, quiet=True, handle_signals=False,
                    tuning=Tuning(stall_timeout_s=0.5))
    assert "\n" not in str(info.value)
    with Recording.open(out) as rec:
        assert rec.complete and rec.stop_reason == "error"
        assert _events(rec, "error")["message"][0].decode().startswith(f"sim:{sc}: no words")
        assert _events(rec, "read_timeout")["count"].sum() > 10
        assert rec.n_words >= 20000


# --- firmware identity and bitfile signature --------------------------------------------------
def _genuine_signature() -> str:
    with open_emulator(str(HEALTHY), no_run=True) as s:
        return s.bitfile_signature


@pytest.mark.parametrize("fault, message", [
    ("firmware_id = 0x12345678", "firmware id 0x12345678 is not the orbitrig capture core"),
    ('firmware_version = "2.0.0"', "firmware version 2.0.0 is not supported by this host"),
    ('signature = "0123456789ABCDEF0123456789ABCDEF"',
     "bitfile signature 0123456789ABCDEF0123456789ABCDEF does not match [capture] signature"),
    ("clock_hz = 40000000", "the firmware's capture clock is 40000000 Hz"),
])
def test_firmware_mismatch_stops_before_anything_is_written(tmp, capsys, fault, message):
    base = HEALTHY.read_text(encoding="utf-8").replace(
        "[capture]\n", f'[capture]\nsignature = "{_genuine_signature()}"\n', 1)
    sc = tmp / "fw.toml"
    sc.write_text(base + f"\n[faults.firmware]\n{fault}\n", encoding="utf-8")
    out = tmp / "fw.h5"
    rc, doc, err = _acquire(capsys, sc, out, 1.0)
    assert rc == 2 and doc is None
    assert err.strip().count("\n") == 0 and message in err
    assert err.startswith("orbitrig acquire: error: sim:")
    assert not out.exists()


def test_the_genuine_firmware_passes_the_signature_check(tmp, capsys):
    base = HEALTHY.read_text(encoding="utf-8").replace(
        "[capture]\n", f'[capture]\nsignature = "{_genuine_signature()}"\n', 1)
    sc = tmp / "fw-ok.toml"
    sc.write_text(base, encoding="utf-8")
    rc, doc, err = _acquire(capsys, sc, tmp / "fw-ok.h5", 0.2)
    assert rc == 0, err


# --- corrupted words --------------------------------------------------------------------------
def test_zeroed_words_are_counted_located_and_bridged(tmp, capsys, clean_words):
    first, count, spacing = 5000, 12, 20011
    sc = _scenario(tmp, "zero", f"[faults.corrupt_words]\nfirst_word = {first}\n"
                                f"count = {count}\nspacing = {spacing}\n")
    out = tmp / "zero.h5"
    rc, summary, err = _acquire(capsys, sc, out, 4.0)
    assert rc == 0, err
    pos = first + spacing * np.arange(count)
    hit = clean_words[pos]
    edge_ch = (hit[W.tags(hit) == W.TAG_EDGE] >> np.uint64(56)) & np.uint64(0xF)
    assert edge_ch.size > 0
    with Recording.open(out) as rec:
        words = rec.words()
        assert words.tobytes() == generate_words(sc, 4.0).tobytes()
        assert np.array_equal(W.decode(words).invalid, pos)
        assert _events(rec, "invalid_words")["count"].sum() == count
        me = _events(rec, "missing_edges")
        for s in rec.rig.sensors:
            assert me["count"][me["channel"] == s.channel].sum() == \
                np.count_nonzero(edge_ch == s.channel)
    assert summary["invalid_words"] == count
    assert any("invalid words" in w for w in summary["warnings"])
    cal = _calibrate(capsys, out, tmp / "zero.json")
    for s in Scenario.load(sc).rig.sensors:
        assert cal["edges"][s.name]["missing_edges"] == np.count_nonzero(edge_ch == s.channel)
    assert any(f"{count} invalid words" in w for w in cal["warnings"])
    assert _truth_error(cal) < BOUND


def test_flipped_bits_are_flagged_and_do_not_mislead_the_analysis(tmp, capsys, clean):
    sc = _scenario(tmp, "flip", "[faults.corrupt_words]\nfirst_word = 1000\ncount = 40\n"
                                'spacing = 11003\nmode = "flip"\nseed = 3\n')
    out = tmp / "flip.h5"
    rc, summary, err = _acquire(capsys, sc, out, 4.0)
    assert rc == 0, err
    words = generate_words(sc, 4.0)
    dec = W.decode(words)
    with Recording.open(out) as rec:
        assert rec.words().tobytes() == words.tobytes() and rec.verify() == []
        # every anomaly the decoder finds in the stream is an event of the recording
        for code in np.unique(dec.anomalies.kind):
            kind = W.ANOMALY_KINDS[int(code)]
            assert _events(rec, kind).size == int(np.count_nonzero(dec.anomalies.kind == code))
        assert _events(rec, "invalid_words")["count"].sum() == dec.n_invalid
    cal = _calibrate(capsys, out, tmp / "flip.json")
    assert sum(e["out_of_order_removed"] for e in cal["edges"].values()) > 0
    assert _truth_error(cal) < BOUND
    orb = _orbit(capsys, out, clean["table"])
    ref = _orbit(capsys, clean["path"], clean["table"])
    assert orb["x_rms_m"] == pytest.approx(ref["x_rms_m"], rel=0.02)
    assert orb["y_rms_m"] == pytest.approx(ref["y_rms_m"], rel=0.02)


# --- a recording disk that fills up (a child process with a file-size limit) ---------------------
def test_a_full_disk_stops_cleanly_and_keeps_what_was_written(tmp):
    limit = 16_000_000

    def small_disk() -> None:
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)   # EFBIG instead of a kill

    out = tmp / "full.h5"
    r = subprocess.run([*ORBITRIG, "acquire", "--scenario", str(HEALTHY), "-o", str(out),
                        "--duration", "8", "--pace", "4", "-q"], preexec_fn=small_disk,
                       capture_output=True, text=True, timeout=120, cwd=ROOT)
    assert r.returncode == 2
    assert r.stderr.strip().count("\n") == 0 and "the disk is full" in r.stderr
    assert str(out) in r.stderr
    assert out.stat().st_size <= limit
    with Recording.open(out) as rec:
        assert rec.complete and rec.stop_reason == "error"
        assert "the disk is full" in _events(rec, "error")["message"][0].decode()
        assert rec.attrs["unwritten_words"] > 0
        w = rec.words()
        assert w.size > 200_000 and rec.verify() == []
        assert w.tobytes() == generate_words(HEALTHY, 8.0)[: w.size].tobytes()
    info = subprocess.run([*ORBITRIG, "info", str(out), "--json"], capture_output=True,
                          text=True, timeout=60, cwd=ROOT)
    assert info.returncode == 0, info.stderr


# --- kill -9 of the acquisition ------------------------------------------------------------------
def test_kill_9_then_the_analysis_runs_on_what_was_flushed(tmp, clean):
    out = tmp / "killed.h5"
    p = subprocess.Popen([*ORBITRIG, "acquire", "--scenario", str(HEALTHY), "-o", str(out),
                          "--duration", "60", "--pace", "2", "-q"], cwd=ROOT,
                         stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    try:
        t0 = time.monotonic()
        start = None
        while time.monotonic() - t0 < 60 and start is None:
            assert p.poll() is None, p.communicate()
            try:
                with h5py.File(out, "r", swmr=True) as f:
                    start = float(f.attrs["start_time_unix"])
            except (OSError, KeyError):
                time.sleep(0.05)
        time.sleep(max(0.0, start + 3.5 - time.time()))      # about 7 s of capture
        t_kill = time.time()
        os.kill(p.pid, signal.SIGKILL)
        p.wait(timeout=10)
    finally:
        if p.poll() is None:
            p.kill()
    with Recording.open(out) as rec:
        assert not rec.complete and rec.stop_reason is None
        # what was flushed before the kill (the <= 1 s bound itself: tests/e2e/test_acquire.py)
        assert rec.duration_s >= min(4.0, 2 * (t_kill - start) - 3.0)
        assert rec.verify() == []
        w = rec.words()
        assert w.tobytes() == generate_words(HEALTHY, rec.duration_s + 0.1)[: w.size].tobytes()
    r = subprocess.run([*ORBITRIG, "calibrate", str(out), "-o", str(tmp / "killed.json"),
                        "--json"], capture_output=True, text=True, timeout=120, cwd=ROOT)
    assert r.returncode == 0, r.stderr
    doc = json.loads(r.stdout.strip().splitlines()[-1])
    assert any("incomplete" in w for w in doc["warnings"])
    assert max(doc["truth_error_rms_rad"].values()) < BOUND

"""The operator's acquisition on the emulator, through the real command line (subprocesses).

``orbitrig acquire --scenario examples/paper-bench.toml`` runs exactly the code path of the rig:
resource lookup by entry point, firmware checks, configuration, the DMA reader thread, the
decoder, the SWMR recording. The emulator's own ``generate_words`` gives the stream the board
must have delivered.
"""

from __future__ import annotations

import ctypes.util
import json
import os
import signal
import subprocess
import time
from pathlib import Path

import h5py
import pytest

from orbitrig.fpga import words as W
from orbitrig.fpga.bitfile import write_bitfile
from orbitrig.host.recording import Recording
from orbitrig.sim.emulation import generate_words
from tests.orbitrig_command import ORBITRIG

ROOT = Path(__file__).resolve().parents[2]
SCENARIO = ROOT / "examples" / "paper-bench.toml"
RIG = ROOT / "examples" / "paper-bench-rig.toml"


def _run(*args: str, timeout: float = 120) -> subprocess.CompletedProcess:
    return subprocess.run([*ORBITRIG, *args], capture_output=True, text=True, timeout=timeout,
                          cwd=ROOT)


def _json(out: str) -> dict:
    return json.loads(out.strip().splitlines()[-1])


def _spawn(*args: str) -> subprocess.Popen:
    return subprocess.Popen([*ORBITRIG, *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, cwd=ROOT)


def _wait_for_start(path: Path, proc: subprocess.Popen, limit_s: float = 60) -> float:
    """Wall time (s since 1970) at which the recording was created, once it exists."""
    t0 = time.monotonic()
    while time.monotonic() - t0 < limit_s:
        if proc.poll() is not None:
            raise AssertionError(f"acquire ended early: {proc.communicate()}")
        if path.exists():
            try:
                with h5py.File(path, "r", swmr=True) as f:
                    return float(f.attrs["start_time_unix"])
            except (OSError, KeyError):
                pass
        time.sleep(0.02)
    raise AssertionError("the recording did not appear")


def test_two_seconds_are_byte_identical_to_the_emulator(tmp_path):
    out = tmp_path / "rec.h5"
    r = _run("acquire", "--scenario", str(SCENARIO), "-o", str(out), "--duration", "2", "--json")
    assert r.returncode == 0, r.stderr
    acq = _json(r.stdout)
    ref = generate_words(SCENARIO, 2.0)
    with Recording.open(out) as rec:
        assert rec.words().tobytes() == ref.tobytes()
        assert rec.complete and rec.verify() == []
        truth = rec.truth
        assert truth.t.size > 0 and truth.t[-1] <= 2.0 and truth.attrs.get("fault_order")
    info = _run("info", str(out), "--json")
    assert info.returncode == 0, info.stderr
    got = _json(info.stdout)
    dec = W.decode(ref)
    rig = rec.rig
    assert got["words"] == ref.size == acq["words"]
    assert got["invalid_words"] == dec.n_invalid
    assert got["edges"] == {s.name: len(dec.edges[s.channel]) for s in rig.sensors}
    assert got["analog"] == {p.name: len(dec.analog[p.channel]) for p in rig.probes}
    assert got["overflow_events"] == len(dec.overflows)
    assert got["dropped_events"] == dec.dropped_events
    assert got["has_truth"] is True and got["source"] == f"sim:{SCENARIO}"
    assert got["duration_s"] == pytest.approx(2.0, abs=1e-3)


def stall_scenario(tmp_path: Path) -> Path:
    """The paper bench with a 50 ms host stall at 0.3 s (the host FIFO overflows)."""
    scenario = tmp_path / "stall.toml"
    scenario.write_text(SCENARIO.read_text().replace(
        "[run]", "[faults.host_stall]\nat_s = 0.3\nduration_s = 0.05\n\n[run]", 1))
    return scenario


def check_stall_recording(out: Path, scenario: Path, summary: dict) -> None:
    """0.6 s of :func:`stall_scenario` acquired into ``out``: the emulator's words byte for byte,
    its overflow records as events and gaps, and the summary's counts."""
    ref = generate_words(scenario, 0.6)
    dec = W.decode(ref)
    assert len(dec.overflows) > 0
    with Recording.open(out) as rec:
        assert rec.words().tobytes() == ref.tobytes()
        ov = rec.events_of("overflow")
        assert ov["count"].tolist() == dec.overflows.count.tolist()
        assert ov["tick_start"].tolist() == dec.overflows.first_tick.tolist()
        assert len(rec.gaps("s0")) >= len(ov)
    assert summary["overflow_events"] == len(dec.overflows)
    assert summary["dropped_events"] == dec.dropped_events > 0


def test_host_stall_overflow_is_recorded_like_the_emulator_reports_it(tmp_path):
    scenario = stall_scenario(tmp_path)
    out = tmp_path / "stall.h5"
    r = _run("acquire", "--scenario", str(scenario), "-o", str(out), "--duration", "0.6",
             "--pace", "fast", "--json")
    assert r.returncode == 0, r.stderr
    check_stall_recording(out, scenario, _json(r.stdout))


def test_sigkill_leaves_a_readable_file_up_to_the_last_second(tmp_path):
    out = tmp_path / "killed.h5"
    p = _spawn("acquire", "--scenario", str(SCENARIO), "-o", str(out), "--duration", "30", "-q")
    try:
        start = _wait_for_start(out, p)
        time.sleep(max(0.0, start + 1.5 - time.time()))
        t_kill = time.time()
        os.kill(p.pid, signal.SIGKILL)
        p.wait(timeout=10)
    finally:
        if p.poll() is None:
            p.kill()
    info = _run("info", str(out), "--json")
    assert info.returncode == 0, info.stderr
    got = _json(info.stdout)
    assert got["complete"] is False and got["stop_reason"] is None
    # everything up to the last flush is there: at most 1 s of capture lost
    assert got["duration_s"] >= (t_kill - start) - 1.0
    assert got["words"] > 0 and all(n > 0 for n in got["edges"].values())
    with Recording.open(out) as rec:
        prefix = generate_words(SCENARIO, 2.0)
        w = rec.words()
        assert w.tobytes() == prefix[: w.size].tobytes()


def test_sigint_stops_cleanly(tmp_path):
    out = tmp_path / "int.h5"
    p = _spawn("acquire", "--scenario", str(SCENARIO), "-o", str(out), "--duration", "30",
               "--json")
    try:
        start = _wait_for_start(out, p)
        time.sleep(max(0.0, start + 1.0 - time.time()))
        p.send_signal(signal.SIGINT)
        stdout, stderr = p.communicate(timeout=30)
    finally:
        if p.poll() is None:
            p.kill()
    assert p.returncode == 0, stderr
    summary = _json(stdout)
    assert summary["stop_reason"] == "interrupted"
    with Recording.open(out) as rec:
        assert rec.complete and rec.stop_reason == "interrupted"
        assert rec.verify() == []
        w = rec.words()
        assert 0.5 < rec.duration_s < 10
        # up to the drained tail, the words are the emulator's stream
        ref = generate_words(SCENARIO, rec.duration_s + 0.1)
        assert w[:-64].tobytes() == ref[: w.size - 64].tobytes()


def test_wrong_resource_is_one_clear_line(tmp_path):
    r = _run("acquire", "--rig", str(RIG), "--resource", "nosuch:thing", "-o",
             str(tmp_path / "x.h5"), "--duration", "1")
    assert r.returncode == 2
    assert r.stderr.strip().count("\n") == 0 and "no backend 'nosuch'" in r.stderr
    assert not (tmp_path / "x.h5").exists()


@pytest.mark.skipif(ctypes.util.find_library("NiFpga") is not None,
                    reason="this machine has the NI-RIO driver")
def test_missing_driver_is_one_clear_line(tmp_path):
    bitfile = write_bitfile(tmp_path / "core.lvbitx")
    r = _run("acquire", "--rig", str(RIG), "--resource", "RIO0", "--bitfile", str(bitfile),
             "-o", str(tmp_path / "x.h5"), "--duration", "1", "--no-drive")
    assert r.returncode == 2
    assert r.stderr.strip().count("\n") == 0
    assert "NI-RIO driver (libNiFpga) is not installed" in r.stderr and "install" in r.stderr


def test_signature_mismatch_stops_before_recording(tmp_path):
    rig = tmp_path / "rig.toml"
    rig.write_text(RIG.read_text().replace("[capture]\n", '[capture]\nsignature = "0BADF00D"\n', 1))
    r = _run("acquire", "--rig", str(rig), "--resource", f"sim:{SCENARIO}", "-o",
             str(tmp_path / "x.h5"), "--duration", "1", "--no-drive")
    assert r.returncode == 2
    assert r.stderr.strip().count("\n") == 0
    assert "does not match [capture] signature 0BADF00D" in r.stderr
    assert not (tmp_path / "x.h5").exists()

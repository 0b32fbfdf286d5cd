"""``orbitrig acquire --rig R.toml --resource RIO0`` through the real nifpga layer (subprocesses).

The NI-RIO C library is the emulated one (``ORBITRIG_NIFPGA_LIBRARY=sim:SCENARIO``): nifpga's
``Session``, ``Bitfile``, registers, FIFO and status checks run as on a rig, on the generated
bitfile. The recording is the emulator's stream, word for word: the same SHA-256 the emulator's
own stream is pinned to.
"""

from __future__ import annotations

import hashlib
import os
import platform
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from orbitrig.fpga.bitfile import write_bitfile
from orbitrig.host.recording import Recording
from orbitrig.sim.emulation import generate_words
from tests.e2e.test_acquire import _json, _wait_for_start, check_stall_recording, stall_scenario
from tests.orbitrig_command import ORBITRIG
from tests.sim.test_stream_pinned import VARIANTS

ROOT = Path(__file__).resolve().parents[2]
SCENARIO = ROOT / "examples" / "paper-bench.toml"
RIG = ROOT / "examples" / "paper-bench-rig.toml"


def _rig(tmp_path: Path) -> Path:
    """The paper rig with the generated bitfile as its [capture] bitfile (relative path)."""
    write_bitfile(tmp_path / "core.lvbitx")
    rig = tmp_path / "rig.toml"
    rig.write_text(RIG.read_text().replace("[capture]\n", '[capture]\nbitfile = "core.lvbitx"\n',
                                           1))
    return rig


def _run(*args: str, library: str) -> subprocess.CompletedProcess:
    env = dict(os.environ, ORBITRIG_NIFPGA_LIBRARY=library)
    return subprocess.run([*ORBITRIG, *args], capture_output=True, text=True, timeout=120,
                          cwd=ROOT, env=env)


def test_rio0_through_nifpga_records_the_pinned_stream(tmp_path):
    out = tmp_path / "rec.h5"
    r = _run("acquire", "--rig", str(_rig(tmp_path)), "--resource", "RIO0", "-o", str(out),
             "--no-drive", "--json", library=f"sim:{SCENARIO}?duration_s=2")
    assert r.returncode == 0, r.stderr
    summary = _json(r.stdout)
    assert summary["resource"] == "RIO0" and summary["stop_reason"] == "source_end"
    assert summary["overflow_events"] == 0 and summary["error"] is None
    ref = generate_words(SCENARIO, 2.0)
    with Recording.open(out) as rec:
        words = rec.words()
        assert rec.complete and rec.verify() == []
        assert rec.truth is None                  # a real board has no ground truth
    assert words.tobytes() == ref.tobytes()
    if sys.platform.startswith("linux") and platform.machine() == "x86_64":
        digest = hashlib.sha256(np.ascontiguousarray(words, dtype="<u8").tobytes()).hexdigest()
        assert digest == VARIANTS["paper"][3]
    info = subprocess.run([*ORBITRIG, "info", str(out), "--json"], capture_output=True,
                          text=True, timeout=60, cwd=ROOT)
    assert info.returncode == 0, info.stderr
    got = _json(info.stdout)
    assert got["words"] == ref.size and got["source"] == "RIO0"


def test_a_wrongly_typed_bitfile_stops_before_recording(tmp_path):
    rig = _rig(tmp_path)
    bitfile = tmp_path / "core.lvbitx"
    bitfile.write_text(bitfile.read_text().replace("<SubType>U64</SubType>",
                                                   "<SubType>I64</SubType>"))
    out = tmp_path / "x.h5"
    r = _run("acquire", "--rig", str(rig), "--resource", "RIO0", "-o", str(out), "--no-drive",
             library=f"sim:{SCENARIO}?duration_s=2")
    assert r.returncode == 2
    assert r.stderr.strip().count("\n") == 0
    assert "DMA FIFO 'Words' has elements of type I64, the core's are U64" in r.stderr
    assert not out.exists()


def test_pace_is_not_an_option_of_a_real_board(tmp_path):
    r = _run("acquire", "--rig", str(_rig(tmp_path)), "--resource", "RIO0", "-o",
             str(tmp_path / "x.h5"), "--no-drive", "--pace", "fast",
             library=f"sim:{SCENARIO}?duration_s=2")
    assert r.returncode == 2 and r.stderr.strip().count("\n") == 0
    assert "unknown session option 'pace'" in r.stderr


def test_host_stall_overflow_through_nifpga(tmp_path):
    scenario = stall_scenario(tmp_path)
    out = tmp_path / "stall.h5"
    r = _run("acquire", "--rig", str(_rig(tmp_path)), "--resource", "RIO0", "-o", str(out),
             "--no-drive", "--json", library=f"sim:{scenario}?pace=fast&duration_s=0.6")
    assert r.returncode == 0, r.stderr
    check_stall_recording(out, scenario, _json(r.stdout))


def test_sigint_through_nifpga_stops_cleanly(tmp_path):
    out = tmp_path / "int.h5"
    env = dict(os.environ, ORBITRIG_NIFPGA_LIBRARY=f"sim:{SCENARIO}?duration_s=30")
    p = subprocess.Popen([*ORBITRIG, "acquire", "--rig", str(_rig(tmp_path)), "--resource",
                          "RIO0", "-o", str(out), "--no-drive", "--json"],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT,
                         env=env)
    try:
        _wait_for_start(out, p)
        time.sleep(1.5)
        p.send_signal(signal.SIGINT)
        stdout, stderr = p.communicate(timeout=60)
    finally:
        if p.poll() is None:
            p.kill()
    assert p.returncode == 0, stderr
    assert _json(stdout)["stop_reason"] == "interrupted"
    with Recording.open(out) as rec:
        assert rec.complete and rec.verify() == []
        w = rec.words()
        assert 0.3 < rec.duration_s < 10
        ref = generate_words(SCENARIO, rec.duration_s + 0.1)
        assert w[:-64].tobytes() == ref[: w.size - 64].tobytes()

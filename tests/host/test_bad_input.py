"""Malformed input through the operator's commands: every bad rig, scenario, sensor
configuration, calibration table and recording ends the command with exit status 2 and ONE
line on stderr that names the file (and the key or dataset at fault) — never a traceback.

The commands run in this process (``orbitrig.host.cli.main``): any exception that is not one of
orbitrig's documented errors would escape ``main`` and fail the test; two cases also run the
console script to check the process output itself.
"""

from __future__ import annotations

import functools
import json
import subprocess
from pathlib import Path

import h5py
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from orbitrig.fpga import words as W
from orbitrig.host.acquire import Tuning
from orbitrig.host.cli import main
from orbitrig.host.recording import Recording
from orbitrig.host.recording_format import EVENT_KINDS
from orbitrig.host.recording_writer import RecordingWriter
from orbitrig.host.status import QuietStatus
from orbitrig.host.stream_recorder import StreamRecorder
from orbitrig.sim.emulation import generate_words
from tests.orbitrig_command import ORBITRIG

ROOT = Path(__file__).resolve().parents[2]
EXAMPLES = ROOT / "examples"
RIG = EXAMPLES / "paper-bench-rig.toml"
SCENARIO = EXAMPLES / "paper-bench-healthy.toml"


def _fails(capsys, *args: str, names: str | Path, says: str) -> str:
    """Run the command; it must fail with one line naming ``names`` and saying ``says``."""
    capsys.readouterr()
    rc = main([str(a) for a in args])
    out, err = capsys.readouterr()
    assert rc == 2, (out, err)
    line = err.strip()
    assert line.count("\n") == 0, err
    assert line.startswith(f"orbitrig {args[0]}: error: "), line
    assert str(names) in line, line
    assert says in line, line
    return line


@pytest.fixture(scope="module")
def good(tmp_path_factory) -> dict[str, Path]:
    """A valid short recording of the emulated bench and its calibration table."""
    tmp = tmp_path_factory.mktemp("bad-input")
    rec = tmp / "good.h5"
    assert main(["acquire", "--scenario", str(SCENARIO), "-o", str(rec), "--duration", "1.5",
                 "--pace", "fast", "-q"]) == 0
    table = tmp / "good.json"
    assert main(["calibrate", str(rec), "-o", str(table), "--json"]) == 0
    return {"dir": tmp, "rec": rec, "table": table}


# --- rig files ---------------------------------------------------------------------------------
RIG_EDITS = [
    ("bad-toml", lambda t: t + "\nx = [\n", "not valid TOML"),
    ("unknown-section", lambda t: t + "\n[encodr]\nserial = 'x'\n", "[encodr]"),
    ("unknown-key", lambda t: t.replace("[encoder]\n", "[encoder]\npolepairs = 3\n", 1),
     "polepairs"),
    ("wrong-type", lambda t: t.replace("pole_pairs = 48", 'pole_pairs = "many"', 1),
     "pole_pairs"),
    ("bad-channel", lambda t: t.replace("channel = 2\n", "channel = 99\n", 1), "channel"),
    ("binary", None, "not a text file"),
]


@pytest.mark.parametrize("name, edit, says", RIG_EDITS, ids=[c[0] for c in RIG_EDITS])
def test_bad_rig_file(tmp_path, capsys, name, edit, says):
    p = tmp_path / f"{name}.toml"
    if edit is None:
        p.write_bytes(b"\xff\xfe\x00\x01garbage")
    else:
        p.write_text(edit(RIG.read_text(encoding="utf-8")), encoding="utf-8")
    out = tmp_path / "x.h5"
    _fails(capsys, "acquire", "--rig", p, "--resource", f"sim:{SCENARIO}", "-o", out,
           "--duration", "0.1", "--no-drive", names=p, says=says)
    assert not out.exists()


def test_missing_rig_file(tmp_path, capsys):
    p = tmp_path / "nope.toml"
    _fails(capsys, "acquire", "--rig", p, "-o", tmp_path / "x.h5", "--duration", "0.1",
           "--no-drive", names=p, says="cannot read")


# --- scenario files ----------------------------------------------------------------------------
SCENARIO_EDITS = [
    ("fault-sensor", '[faults.sensor_dropout]\nsensor = "s9"\nat_s = 1.0\nduration_s = 0.1\n',
     "[faults.sensor_dropout].sensor = 's9' is not a [[sensor]]"),
    ("fault-kind", "[faults.brownout]\nat_s = 1.0\n", "[faults.brownout] is not a fault kind"),
    ("fault-key", "[faults.read_timeout]\nafter_words = 10\ncount = 3\n",
     "[faults.read_timeout]: unknown key 'count'"),
    ("fault-type", '[faults.glitch_burst]\nsensor = "s0"\nat_s = 1.0\nduration_s = 0.1\n'
                   'pulses = "many"\n', "[faults.glitch_burst].pulses: expected an integer"),
    ("fault-value", '[faults.glitch_burst]\nsensor = "s0"\nat_s = 1.0\nduration_s = 0.1\n'
                    'pulses = 0\n', "[faults.glitch_burst].pulses: need at least 1"),
    ("preload", "[faults.counter_preload]\nstart_tick = 1152921504606846976\n",
     "[faults.counter_preload].start_tick: need 0 <= start_tick < 2**60"),
    ("mode", '[faults.corrupt_words]\nfirst_word = 10\nmode = "shred"\n',
     '[faults.corrupt_words].mode must be "zero" or "flip"'),
    ("firmware", "[faults.firmware]\n", "[faults.firmware]: give at least one of"),
    ("version", '[faults.firmware]\nfirmware_version = "two"\n',
     "[faults.firmware].firmware_version: give \"major.minor.patch\""),
    ("missing", "[faults.host_stall]\nat_s = 1.0\n",
     "[faults.host_stall]: missing required key 'duration_s'"),
    ("negative", "[faults.host_stall]\nat_s = -1.0\nduration_s = 0.1\n",
     "[faults.host_stall]: need at_s >= 0 and duration_s > 0"),
]


@pytest.mark.parametrize("name, tail, says", SCENARIO_EDITS, ids=[c[0] for c in SCENARIO_EDITS])
def test_bad_scenario_faults(tmp_path, capsys, name, tail, says):
    p = tmp_path / f"{name}.toml"
    p.write_text(SCENARIO.read_text(encoding="utf-8") + "\n" + tail, encoding="utf-8")
    out = tmp_path / "x.h5"
    _fails(capsys, "acquire", "--scenario", p, "-o", out, "--duration", "0.1", "--pace",
           "fast", names=p, says=says)
    assert not out.exists()


def test_bad_scenario_run_section_and_toml(tmp_path, capsys):
    p = tmp_path / "run.toml"
    p.write_text(SCENARIO.read_text(encoding="utf-8").replace(
        "[run]\n", '[run]\ntruth_rate_hz = "fast"\n', 1), encoding="utf-8")
    _fails(capsys, "acquire", "--scenario", p, "-o", tmp_path / "x.h5", names=p,
           says="[run].truth_rate_hz: expected a number")
    p.write_text("[run\nduration_s = 1\n", encoding="utf-8")
    _fails(capsys, "acquire", "--scenario", p, "-o", tmp_path / "x.h5", names=p,
           says="not valid TOML")


# --- iC-MQ sensor configuration files -------------------------------------------------------------
@pytest.fixture(scope="module")
def sensor_config(tmp_path_factory) -> str:
    p = tmp_path_factory.mktemp("icmq") / "s0.toml"
    assert main(["sensor", "dump", "--port", "icmqsim://s0", "-o", str(p)]) == 0
    return p.read_text(encoding="utf-8")


@pytest.mark.parametrize("edit, says", [
    (lambda t: t + "\nx = [\n", "not valid TOML"),
    (lambda t: t.replace("0x05 = 0x00", "0x30 = 0x00"), "0x30"),
    (lambda t: t.replace("0x05 = 0x00", "0x05 = 0x1FF"), "0x05"),
    (lambda t: t.replace("version = 1", "version = 9"), "version 9 is not supported"),
    (lambda t: t.replace('chip = "iC-MQX1"', 'chip = "iC-XY"'), "chip: 'iC-XY' is not"),
    (lambda t: t.replace("\n[registers]", "\npaint = 1\n[registers]"), "unknown key 'paint'"),
], ids=["toml", "address", "value", "version", "chip", "key"])
def test_bad_sensor_configuration(tmp_path, capsys, sensor_config, edit, says):
    p = tmp_path / "cfg.toml"
    p.write_text(edit(sensor_config), encoding="utf-8")
    _fails(capsys, "sensor", "program", p, "--port", "icmqsim://s0", names=p, says=says)


# --- calibration tables --------------------------------------------------------------------------
def _table_edits():
    def edit(f):
        def apply(text: str) -> str:
            doc = json.loads(text)
            f(doc)
            return json.dumps(doc)
        return apply
    return [
        ("not-json", lambda t: t[: len(t) // 2], "not a calibration table (JSON error"),
        ("list", lambda t: "[1, 2]", "the top level must be a JSON object"),
        ("format", edit(lambda d: d.update(format="spreadsheet")), "key 'format'"),
        ("version", edit(lambda d: d.update(version=7)), "key 'version' is 7"),
        ("missing", edit(lambda d: d.pop("sensors")), "key 'sensors' is missing"),
        ("length", edit(lambda d: d["sensors"]["s0"]["corrections_rad"].pop()),
         "'sensors.s0.corrections_rad' has 767 values"),
        ("nan", lambda t: t.replace('"residual_rms_rad": ', '"residual_rms_rad": NaN, "x": ', 1),
         "not a calibration table"),
        ("serial", edit(lambda d: d["encoder"].update(serial="SPARE-RING")), "SPARE-RING"),
    ]


@pytest.mark.parametrize("name, edit, says", _table_edits(), ids=[c[0] for c in _table_edits()])
def test_bad_calibration_table(capsys, good, name, edit, says):
    p = good["dir"] / f"table-{name}.json"
    p.write_text(edit(good["table"].read_text(encoding="utf-8")), encoding="utf-8")
    _fails(capsys, "orbit", good["rec"], "--calibration", p, "--json", names=p, says=says)


def test_binary_and_missing_calibration_table(capsys, good):
    p = good["dir"] / "table-binary.json"
    p.write_bytes(b"\x89PNG\r\n\x1a\n\x00\x00")
    _fails(capsys, "diagnose", good["rec"], "--calibration", p, names=p, says="not UTF-8")
    p = good["dir"] / "table-none.json"
    _fails(capsys, "orbit", good["rec"], "--calibration", p, names=p,
           says="no such calibration table")


# --- recordings ----------------------------------------------------------------------------------
def _copy(good: dict, name: str) -> Path:
    p = good["dir"] / f"{name}.h5"
    p.write_bytes(good["rec"].read_bytes())
    return p


def _broken(good: dict, name: str) -> tuple[Path, str]:
    """A damaged copy of the good recording and what the error must say."""
    d = good["dir"]
    if name == "missing":
        return d / "nothing-here.h5", "no such file"
    if name == "directory":
        p = d / "a-folder.h5"
        p.mkdir(exist_ok=True)
        return p, "is a directory"
    if name == "text":
        p = d / "notes.h5"
        p.write_text("these are my notes\n")
        return p, "not an HDF5 file"
    if name == "empty":
        p = d / "empty.h5"
        p.write_bytes(b"")
        return p, "not an HDF5 file"
    if name == "truncated":
        p = d / "truncated.h5"
        data = good["rec"].read_bytes()
        p.write_bytes(data[: len(data) // 3])
        return p, "truncated"
    if name == "foreign":
        p = d / "foreign.h5"
        with h5py.File(p, "w") as f:
            f["temperature"] = np.arange(10.0)
        return p, "not an orbitrig recording"
    p = _copy(good, name)
    with h5py.File(p, "r+") as f:
        if name == "major":
            f.attrs["format_version"] = "2.0"
            says = "recording format 2.0 is not readable"
        elif name == "no-raw":
            del f["raw/words"]
            says = "dataset raw/words missing"
        elif name == "retyped":
            data = f["edges/s0/tick"][:]
            del f["edges/s0/tick"]
            f["edges/s0/tick"] = data.astype(np.float64)
            says = "dataset edges/s0/tick has dtype float64"
        elif name == "rig":
            f.attrs["rig"] = "[encoder\npole_pairs = 48"
            says = "root attribute 'rig' is not a valid rig file"
        elif name == "clock":
            f.attrs["clock_hz"] = "fast"
            says = "root attribute 'clock_hz' or 'start_tick' is not a number"
        else:
            raise AssertionError(name)
    return p, says


RECORDING_CASES = ["missing", "directory", "text", "empty", "truncated", "foreign", "major",
                   "no-raw", "retyped", "rig", "clock"]


@pytest.mark.parametrize("command", ["info", "calibrate", "orbit", "diagnose"])
@pytest.mark.parametrize("case", RECORDING_CASES)
def test_bad_recording(capsys, good, command, case):
    p, says = _broken(good, case)
    extra = ["-o", str(good["dir"] / "never.json")] if command == "calibrate" else []
    _fails(capsys, command, p, *extra, names=p, says=says)
    assert not (good["dir"] / "never.json").exists()


def test_tampered_metadata_is_a_damaged_recording(capsys, good):
    p = _copy(good, "tampered")
    data = bytearray(p.read_bytes())
    with h5py.File(good["rec"], "r") as f:
        # the object header of /edges/s0/tick: checksummed metadata in the latest format
        addr = h5py.h5o.get_info(f["edges/s0/tick"].id).addr
    data[addr + 8: addr + 40] = bytes(32)
    p.write_bytes(bytes(data))
    line = _fails(capsys, "calibrate", p, "-o", good["dir"] / "t.json", names=p, says="dataset")
    assert "edges/s0/tick" in line and "truncated or was modified" in line


def test_tampered_words_fail_verification(capsys, good):
    p = _copy(good, "words-tampered")
    with h5py.File(p, "r+") as f:
        f["raw/words"][1000] ^= np.uint64(1 << 20)
    capsys.readouterr()
    assert main(["info", str(p), "--verify"]) == 1
    out, err = capsys.readouterr()
    assert "SHA-256 differs" in out + err


def test_the_console_script_prints_no_traceback(tmp_path, good):
    bad_rig = tmp_path / "rig.toml"
    bad_rig.write_text("[encoder]\npole_pairs = -4\n", encoding="utf-8")
    text = tmp_path / "notes.h5"
    text.write_text("not a recording")
    for args in (["acquire", "--rig", str(bad_rig), "-o", str(tmp_path / "x.h5"), "--duration",
                  "0.1", "--no-drive"], ["orbit", str(text)]):
        r = subprocess.run([*ORBITRIG, *args], capture_output=True, text=True, timeout=120,
                           cwd=ROOT)
        assert r.returncode == 2
        assert "Traceback" not in r.stderr and r.stderr.strip().count("\n") == 0
        assert str(Path(args[2] if args[0] == "acquire" else args[1])) in r.stderr


# --- garbage from the board ----------------------------------------------------------------------
@functools.lru_cache(maxsize=1)
def _stream() -> np.ndarray:
    return generate_words(SCENARIO, 0.05)


@settings(max_examples=25, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.integers(0, 2**31 - 1), st.sampled_from(["random", "flipped", "tagged"]),
       st.lists(st.integers(1, 5000), min_size=1, max_size=8))
def test_the_recorder_takes_any_words(tmp_path, rig, seed, corpus, chunks):
    """Whatever the board sends, the recorder records it, raises nothing, and every event it
    writes is a documented kind; the file then verifies against its own raw words."""
    rng = np.random.default_rng(seed)
    n = 6000
    if corpus == "random":
        words = rng.integers(0, 2**63, n, dtype=np.int64).view(np.uint64)
    else:
        words = _stream()[:n].copy()
        if corpus == "flipped":
            pos = rng.integers(0, words.size, 60)
            words[pos] ^= np.uint64(1) << rng.integers(0, 64, pos.size).astype(np.uint64)
        else:
            pos = rng.integers(0, words.size, 200)
            words[pos] = (words[pos] & np.uint64((1 << 60) - 1)) | \
                (rng.integers(0, 16, pos.size).astype(np.uint64) << np.uint64(60))
    path = tmp_path / f"garbage-{seed}-{corpus}.h5"
    w = RecordingWriter(path, rig, source="fuzz", start_tick=0, clock_hz=80e6, overwrite=True)
    r = StreamRecorder(rig, w, clock_hz=80e6, start_tick=0, heartbeat_ticks=800_000,
                       tuning=Tuning(), status=QuietStatus(), host_fifo_depth=1 << 20)
    i = 0
    for k in chunks * (words.size // sum(chunks) + 1):
        if i >= words.size:
            break
        r.feed(words[i:i + k], 0.0)
        i += k
    r.finish(0.0)
    w.close("fuzz")
    with Recording.open(path) as rec:
        assert set(rec.events["kind"].astype(str)) <= set(EVENT_KINDS)
        assert rec.n_words == words.size and rec.verify() == []
        assert rec.summary()["invalid_words"] == W.decode(words).n_invalid

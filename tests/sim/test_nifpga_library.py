"""The emulated NI-RIO C library under nifpga's own Session: entry points, status codes, the
resource, the options; and the replay board behind it."""

from __future__ import annotations

import time
from pathlib import Path

import h5py
import nifpga
import numpy as np
import pytest
from nifpga import status

from orbitrig.fpga.bitfile import write_bitfile
from orbitrig.sim import nifpga_library as L
from orbitrig.sim import nifpga_replay as R
from orbitrig.sim.emulation import generate_words
from orbitrig.sim.errors import EmulatorError, SimError

ROOT = Path(__file__).resolve().parents[2]
SCENARIO = ROOT / "examples" / "paper-bench.toml"


@pytest.fixture
def bitfile(tmp_path: Path) -> Path:
    return write_bitfile(tmp_path / "core.lvbitx")


@pytest.fixture
def restore():
    yield
    L.uninstall()


def _drain(session: nifpga.Session) -> np.ndarray:
    f = session.fifos["Words"]
    parts = []
    while True:
        rem = f.read(0, 0).elements_remaining
        if rem:
            parts.append(np.array(f.read(rem, 1000).data, dtype=np.uint64))
        elif not session.registers["Armed"].read():
            if not f.read(0, 0).elements_remaining:
                return np.concatenate(parts) if parts else np.zeros(0, np.uint64)


def test_session_over_the_emulator(bitfile):
    with L.installed(f"{SCENARIO}?pace=fast&duration_s=0.2") as lib:
        with nifpga.Session(str(bitfile), "rio://localhost/RIO0") as s:
            assert s.registers["FirmwareId"].read() == 0x4F524247
            assert s.registers["NumDigital"].read() == 3
            assert s.registers["Arm"].read() is False          # a Bool register
            assert s.fifos["Words"].buffer_size > 0
            s.registers["Arm"].write(True)
            words = _drain(s)
        assert lib.closes == [("rio://localhost/RIO0", False)]
    assert words.size > 0 and words.tobytes() == generate_words(SCENARIO, 0.2).tobytes()


@pytest.mark.parametrize("resource, error", [("RIO1", status.InvalidResourceNameError),
                                             ("PXI1Slot2", status.InvalidResourceNameError)])
def test_only_rio0_is_there(bitfile, resource, error):
    with L.installed(f"{SCENARIO}?pace=fast"):
        with pytest.raises(error):
            nifpga.Session(str(bitfile), resource)


def test_what_the_core_does_not_have_is_a_version_mismatch(bitfile):
    with L.installed(f"{SCENARIO}?pace=fast"):
        with nifpga.Session(str(bitfile), "RIO0") as s:
            with pytest.raises(status.VersionMismatchError):
                s.wait_on_irqs([0], 10)


def test_a_closed_session_is_invalid(bitfile):
    with L.installed(f"{SCENARIO}?pace=fast"):
        s = nifpga.Session(str(bitfile), "RIO0")
        reg = s.registers["FirmwareId"]
        s.close()
        with pytest.raises(status.InvalidSessionError):
            reg.read()


def test_configure_while_started_is_nifpgas_error(bitfile):
    with L.installed(f"{SCENARIO}?pace=fast"):
        with nifpga.Session(str(bitfile), "RIO0") as s:
            f = s.fifos["Words"]
            f.start()
            with pytest.raises(status.OperationNotSupportedWhileStartedError):
                f.configure(4096)
            f.stop()
            assert f.configure(4096) == 4096


def test_an_unknown_register_offset_is_an_invalid_parameter(tmp_path):
    path = write_bitfile(tmp_path / "x.lvbitx")
    path.write_text(path.read_text().replace("<Offset>98304</Offset>", "<Offset>4</Offset>"))
    with L.installed(f"{SCENARIO}?pace=fast"):
        with nifpga.Session(str(path), "RIO0") as s:
            with pytest.raises(status.InvalidParameterError):
                s.registers["FirmwareId"].read()


@pytest.mark.parametrize("spec, words", [
    ("", "needs a scenario"), ("?pace=fast", "needs a scenario"),
    (f"{SCENARIO}?speed=2", "unknown option 'speed'"),
    (f"{SCENARIO}?pace=slow", "option pace='slow' is not valid"),
    (f"{SCENARIO}?duration_s=x", "option duration_s='x'"),
    ("nowhere.toml", "scenario file not found"),
])
def test_bad_specs_are_one_line(spec, words, restore):
    with pytest.raises(SimError, match=words):
        L.install(spec)


# -- the replay board ----------------------------------------------------------------------
@pytest.fixture(scope="module")
def stream() -> np.ndarray:
    return generate_words(SCENARIO, 0.3)


def test_replay_delivers_the_words_at_their_capture_time(tmp_path, bitfile, stream, restore):
    raw = tmp_path / "w.u64"
    np.asarray(stream, "<u8").tofile(raw)
    R.install(f"{raw}")
    with nifpga.Session(str(bitfile), "RIO0") as s:
        s.registers["Arm"].write(True)
        t0 = time.monotonic()
        got = _drain(s)
        wall = time.monotonic() - t0
    assert got.tobytes() == stream.tobytes()
    assert wall >= 0.25                  # 0.3 s of capture, delivered in real time


def test_replay_of_a_recording(tmp_path, bitfile, stream, restore):
    rec = tmp_path / "rec.h5"
    with h5py.File(rec, "w") as f:
        f.create_dataset("raw/words", data=stream)
    R.install(f"{rec}?pace=fast")
    with nifpga.Session(str(bitfile), "RIO0") as s:
        s.registers["Arm"].write(True)
        assert _drain(s).tobytes() == stream.tobytes()
        assert s.registers["DroppedEvents"].read() == 0


@pytest.mark.parametrize("content, words", [
    (b"\x00" * 12, "not a whole number of 64-bit words"),
    (np.zeros(4, "<u8").tobytes(), "no header word"),
])
def test_replay_refuses_what_is_not_a_word_stream(tmp_path, content, words, restore):
    p = tmp_path / "bad.u64"
    p.write_bytes(content)
    with pytest.raises(EmulatorError, match=words):
        R.install(str(p))


def test_replay_options(tmp_path, stream, restore):
    raw = tmp_path / "w.u64"
    np.asarray(stream, "<u8").tofile(raw)
    with pytest.raises(EmulatorError, match="replay pace 'slow'"):
        R.install(f"{raw}?pace=slow")
    with pytest.raises(EmulatorError, match="unknown option 'speed'"):
        R.install(f"{raw}?speed=1")
    with pytest.raises(EmulatorError, match="word file not found"):
        R.install(str(tmp_path / "none.u64"))
    R.install(f"{raw}?pace=10")

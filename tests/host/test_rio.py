"""Opening boards: resource names, backends by entry point, firmware checks before any write."""

from __future__ import annotations

import ctypes.util

import nifpga
import pytest

from orbitrig.fpga.board import EmulatedBoard
from orbitrig.fpga.memory_board import MemoryBoard
from orbitrig.fpga.registers import register_map
from orbitrig.host import rio
from orbitrig.host.errors import FirmwareError, ResourceError
from orbitrig.host.rio import open_session, parse_resource
from tests.host.conftest import FakeEntryPoint, rig_with


@pytest.mark.parametrize("name, expected", [
    ("RIO0", ("rio", "RIO0")),
    ("PXI1Slot2", ("rio", "PXI1Slot2")),
    ("rio://10.0.0.2/RIO0", ("rio", "rio://10.0.0.2/RIO0")),
    ("sim:examples/paper-bench.toml", ("sim", "examples/paper-bench.toml")),
    ("SIM:x.toml", ("sim", "x.toml")),
])
def test_parse_resource(name, expected):
    assert parse_resource(name) == expected


@pytest.mark.parametrize("name, words", [
    ("", "empty"), ("my board", "not a resource name"), ("rio:RIO0", "rio://HOST/RIO0"),
    ("sim:", "nothing after"),
])
def test_parse_resource_errors(name, words):
    with pytest.raises(ResourceError, match=words):
        parse_resource(name)


def test_unknown_backend_lists_the_known_ones(fake_backend):
    with pytest.raises(ResourceError, match=r"no backend 'nope' \(known: .*fake.*rio"):
        open_session("nope:x")


def test_backend_that_cannot_load(fake_backend):
    with pytest.raises(ResourceError, match="backend 'broken' .* cannot be loaded"):
        open_session("broken:x")


def test_backend_options_rejected(fake_backend):
    with pytest.raises(ResourceError, match="rejected the options"):
        open_session("fake:x", colour="blue")


def test_open_fake_backend_reads_firmware(fake_backend, rig):
    with open_session("fake:target.toml", duration_s=0.1) as board:
        fb = fake_backend[0]
        assert fb.target == "target.toml"
        assert board.emulated and board.rig is rig and board.truth is fb.truth
        assert isinstance(fb, EmulatedBoard) and board.session is fb
        assert board.firmware.firmware_id == 0x4F524247
        assert board.firmware.version == "1.0.0"
        assert board.firmware.clock_hz == 80_000_000
        assert (board.firmware.n_digital, board.firmware.n_analog) == (3, 2)
        assert board.firmware.signature == "ABC123"
        assert fb.writes == []                  # checks only read
    assert fb.closed


class _PlainBoard(MemoryBoard):
    """A backend's session with only the Session shape (no rig, signature or truth)."""

    def __init__(self) -> None:
        self.values = {n: r.reset for n, r in register_map().items()}
        super().__init__(self.values)

    def read_register(self, name: str) -> int:
        return self.values[name]

    def write_register(self, name: str, value: int) -> None:
        self.values[name] = int(value)


def test_a_board_without_emulator_extras_opens_without_them(monkeypatch):
    plain = _PlainBoard()
    monkeypatch.setattr(rio, "backends",
                        lambda: {"plain": FakeEntryPoint("plain", lambda target, **kw: plain)})
    with open_session("plain:x") as board:
        assert board.session is plain and not isinstance(plain, EmulatedBoard)
        assert board.rig is None and board.truth is None and board.firmware.signature == ""
        assert board.read("NumDigital") == 3
        assert not hasattr(board, "values")         # nothing forwarded to the session
    assert plain.closed


@pytest.mark.parametrize("opts, words", [
    ({"firmware_id": 0x12345678}, r"firmware id 0x12345678 is not the orbitrig capture core"),
    ({"version": (2, 0, 0)}, r"firmware version 2.0.0 is not supported .*needs 1.x"),
])
def test_wrong_firmware_stops_before_any_write(fake_backend, opts, words):
    with pytest.raises(FirmwareError, match=words):
        open_session("fake:x", **opts)
    assert fake_backend[0].writes == [] and fake_backend[0].closed


def test_newer_minor_version_is_accepted(fake_backend):
    with open_session("fake:x", version=(1, 7, 3)) as board:
        assert board.firmware.version == "1.7.3"


def test_signature_mismatch_stops_before_any_write(fake_backend):
    rig = rig_with(signature="DEADBEEF")
    with pytest.raises(FirmwareError, match="signature ABC123 does not match .*DEADBEEF"):
        open_session("fake:x", rig=rig)
    assert fake_backend[0].writes == []


def test_signature_match_is_case_blind(fake_backend):
    with open_session("fake:x", rig=rig_with(signature="abc123")) as board:
        assert board.firmware.signature == "ABC123"


def test_clock_mismatch(fake_backend):
    with pytest.raises(FirmwareError, match="capture clock is 80000000 Hz .* clock_hz = 4e"):
        open_session("fake:x", rig=rig_with(clock_hz=40e6))


# --- the real-board path (no NI driver on these machines) ----------------------------------
def test_rio_needs_a_bitfile():
    with pytest.raises(ResourceError, match="needs its bitfile"):
        open_session("RIO0")


def test_rio_bitfile_not_found(tmp_path):
    with pytest.raises(ResourceError, match="missing.lvbitx: bitfile not found"):
        open_session("RIO0", bitfile=tmp_path / "missing.lvbitx")


def test_rio_bitfile_not_xml(tmp_path):
    p = tmp_path / "junk.lvbitx"
    p.write_text("not xml at all")
    with pytest.raises(ResourceError, match="junk.lvbitx: not a LabVIEW FPGA bitfile"):
        open_session("RIO0", bitfile=p)


def test_rio_missing_driver_is_one_clear_line(bitfile, monkeypatch):
    # make the driver look absent even on a machine that has it
    monkeypatch.setattr(ctypes.util, "find_library", lambda name: None)
    with pytest.raises(ResourceError) as exc:
        open_session("RIO0", bitfile=bitfile)
    msg = str(exc.value)
    assert "\n" not in msg
    assert "NI-RIO driver (libNiFpga) is not installed" in msg and "sim:" in msg


def test_rio_signature_checked_before_the_session_opens(bitfile, monkeypatch):
    def no_session(*a, **k):
        raise AssertionError("Session must not be created")
    monkeypatch.setattr(nifpga, "Session", no_session)
    with pytest.raises(FirmwareError, match="signature ABC123 does not match"):
        open_session("RIO0", bitfile=bitfile, rig=rig_with(signature="0000"))


def test_rio_bitfile_from_rig_relative_to_rig_file(tmp_path, monkeypatch, bitfile):
    monkeypatch.setattr(ctypes.util, "find_library", lambda name: None)
    rig = rig_with(bitfile="nowhere/orbitrig.lvbitx")
    with pytest.raises(ResourceError, match="examples/nowhere/orbitrig.lvbitx: bitfile not found"):
        open_session("RIO0", rig=rig)


def test_bitfile_signature_without_drivers(bitfile):
    assert rio.bitfile_signature(bitfile) == "ABC123"

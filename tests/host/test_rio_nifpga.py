"""A real board's path through nifpga's own Session, Bitfile, register and FIFO classes, with the
NI-RIO C library replaced by the emulated one (ORBITRIG_NIFPGA_LIBRARY=sim:…): the bitfile
checks before anything is opened or written, the session options, reset on close, and the
numpy reads against nifpga's list reads."""

from __future__ import annotations

from pathlib import Path

import nifpga
import nifpga.session
import numpy as np
import pytest

from orbitrig.fpga.bitfile import write_bitfile
from orbitrig.host import rio
from orbitrig.host.acquire import record
from orbitrig.host.errors import FirmwareError, ResourceError
from orbitrig.host.recording import Recording
from orbitrig.host.rio import LIBRARY_ENV, NumpyWordFifo, open_session
from orbitrig.sim.emulation import generate_words

ROOT = Path(__file__).resolve().parents[2]
SCENARIO = ROOT / "examples" / "paper-bench.toml"


@pytest.fixture
def stand_in(monkeypatch: pytest.MonkeyPatch):
    """Route RIO0 to the emulated library (fast pace, 0.3 s runs); nifpga's loader is restored
    afterwards. Returns a function giving the installed library (None: none installed)."""
    monkeypatch.setattr(nifpga.session, "_NiFpga", nifpga.session._NiFpga)
    monkeypatch.setenv(LIBRARY_ENV, f"sim:{SCENARIO}?pace=fast&duration_s=0.3")
    return lambda: getattr(nifpga.session._NiFpga, "library", None)


@pytest.fixture
def core_bitfile(tmp_path: Path) -> Path:
    return write_bitfile(tmp_path / "core.lvbitx")


def test_rio0_opens_through_nifpga_and_closes_without_reset(stand_in, core_bitfile, rig):
    board = open_session("RIO0", core_bitfile, rig=rig)
    try:
        assert isinstance(board.session, nifpga.Session) and not board.emulated
        assert board.firmware.firmware_id == 0x4F524247 and board.firmware.version == "1.0.0"
        assert board.firmware.clock_hz == 80_000_000 and board.firmware.n_digital == 3
        assert isinstance(board.fifos["Words"], NumpyWordFifo)
        assert board.truth is None
    finally:
        board.close()
    lib = stand_in()
    assert lib.closes == [("RIO0", False)]
    assert lib.calls["Open"] == 1 and lib.calls["ReadU32"] >= 3 and lib.calls["ReadU8"] == 2
    assert not any(k.startswith("Write") for k in lib.calls)


def test_reset_if_last_session_on_exit_is_honoured(stand_in, core_bitfile, rig):
    with open_session("RIO0", core_bitfile, rig=rig, reset_if_last_session_on_exit=True):
        pass
    assert stand_in().closes == [("RIO0", True)]


def test_no_run_opens_a_stopped_vi(stand_in, core_bitfile, rig):
    with open_session("RIO0", core_bitfile, rig=rig, no_run=True) as board:
        assert board.session.fpga_vi_state == nifpga.FpgaViState.NotRunning
        board.session.run()
        assert board.session.fpga_vi_state == nifpga.FpgaViState.Running


def test_unknown_option_for_a_real_board_is_named(stand_in, core_bitfile, rig):
    with pytest.raises(ResourceError) as exc:
        open_session("RIO0", core_bitfile, rig=rig, reset_if_last_sesion_on_exit=True)
    msg = str(exc.value)
    assert "\n" not in msg and "unknown session option 'reset_if_last_sesion_on_exit'" in msg
    assert stand_in() is None


def test_signature_mismatch_reported_by_the_driver(stand_in, tmp_path, rig):
    other = write_bitfile(tmp_path / "other.lvbitx", fifo_depth=2048)
    with pytest.raises(FirmwareError, match="reports a signature mismatch"):
        open_session("RIO0", other, rig=rig)


def test_unknown_stand_in_is_one_line(monkeypatch, core_bitfile, rig):
    monkeypatch.setattr(nifpga.session, "_NiFpga", nifpga.session._NiFpga)
    monkeypatch.setenv(LIBRARY_ENV, "nosuch:thing")
    with pytest.raises(ResourceError, match="no NI-RIO library stand-in 'nosuch'"):
        open_session("RIO0", core_bitfile, rig=rig)


_CH = "<U16><Name>ChannelEnable</Name></U16>"
WRONG = {
    "fifo_type": ("<SubType>U64</SubType>", "<SubType>U32</SubType>",
                  "DMA FIFO 'Words' has elements of type U32, the core's are U64"),
    "fifo_direction": ("<Direction>TargetToHost</Direction>", "<Direction>HostToTarget</Direction>",
                       "DMA FIFO 'Words' is HostToTarget, the core's is TargetToHost"),
    "fifo_missing": ('<Channel name="Words">', '<Channel name="Data">',
                     "no DMA FIFO 'Words'"),
    "register_type": (_CH, "<U32><Name>ChannelEnable</Name></U32>",
                      "register 'ChannelEnable' is U32 in the bitfile, the core's is U16"),
    "register_bool": ("<Boolean><Name>Arm</Name></Boolean>", "<U8><Name>Arm</Name></U8>",
                      "register 'Arm' is U8 in the bitfile, the core's is Bool"),
    "register_direction": ("<Name>Armed</Name>\n<Indicator>true</Indicator>",
                           "<Name>Armed</Name>\n<Indicator>false</Indicator>",
                           "register 'Armed' is a control in the bitfile, the core's is an "
                           "indicator"),
    "register_missing": ("<Name>FifoLevel</Name>\n", "<Name>FifoFill</Name>\n",
                         "no register 'FifoLevel' (U32, an indicator)"),
    "signature": ("<SignatureRegister>", "<SignatureRegister> ", ""),
}


@pytest.mark.parametrize("case", list(WRONG))
def test_a_wrongly_typed_bitfile_is_refused_before_anything_opens(case, stand_in, core_bitfile,
                                                                   rig):
    old, new, words = WRONG[case]
    text = core_bitfile.read_text()
    assert old in text
    if case == "signature":
        text = text.replace(text[text.index("<SignatureRegister>"):
                                 text.index("</SignatureRegister>")], "<SignatureRegister> ")
        words = "the bitfile has no signature"
    else:
        text = text.replace(old, new, 1)
    core_bitfile.write_text(text)
    with pytest.raises(FirmwareError) as exc:
        open_session("RIO0", core_bitfile, rig=rig)
    msg = str(exc.value)
    assert "\n" not in msg and words in msg and str(core_bitfile) in msg
    assert stand_in() is None            # no library loaded: nothing opened, nothing written


def _drain(fifo, read, board) -> np.ndarray:
    """Every word of a run (0.3 s, the board stops by itself), read in chunks by ``read``."""
    parts = []
    while True:
        rem = fifo.read(0, 0).elements_remaining
        if rem:
            parts.append(np.asarray(read(min(rem, 7919)), dtype=np.uint64))
        elif not board.read("Armed"):
            if not fifo.read(0, 0).elements_remaining and not board.read("FifoLevel"):
                return np.concatenate(parts)


def _run(core_bitfile, rig, how: str) -> np.ndarray:
    with open_session("RIO0", core_bitfile, rig=rig) as board:
        fast = board.fifos["Words"]
        nifpga_fifo = board.session.fifos["Words"]
        fast.configure(1 << 20)
        fast.start()
        board.write("Arm", 1)
        if how == "numpy":
            return _drain(fast, lambda n: fast.read(n, 1000).data, board)
        if how == "list":
            return _drain(nifpga_fifo, lambda n: nifpga_fifo.read(n, 1000).data, board)

        def region(n: int) -> list[int]:
            r = nifpga_fifo.acquire_read_region(n, 1000)
            with r.region as acc:
                return list(acc)
        return _drain(nifpga_fifo, region, board)


def test_numpy_reads_are_bit_identical_to_nifpga_reads(stand_in, core_bitfile, rig):
    fast = _run(core_bitfile, rig, "numpy")
    listed = _run(core_bitfile, rig, "list")
    region = _run(core_bitfile, rig, "region")
    assert fast.dtype == np.uint64 and fast.size > 10_000
    assert fast.tobytes() == listed.tobytes() == region.tobytes()


def test_numpy_read_timeout_is_nifpgas(stand_in, core_bitfile, rig):
    with open_session("RIO0", core_bitfile, rig=rig) as board:
        with pytest.raises(nifpga.status.FifoTimeoutError):
            board.fifos["Words"].read(10, 5)     # not armed: nothing comes
        assert board.fifos["Words"].read(0, 0).data.size == 0


def test_bitfile_checks_do_not_need_the_driver(core_bitfile):
    bf = nifpga.Bitfile(str(core_bitfile))
    rio.check_bitfile(bf, core_bitfile)           # passes: the generated file is the core's


def test_a_fifo_without_nifpgas_internals_is_read_through_its_read():
    class Plain:
        def read(self, n, timeout_ms=0):
            return nifpga.session._FIFO.ReadValues(list(range(n)), 7)

    rv = NumpyWordFifo(Plain()).read(5, 0)
    assert rv.data.dtype == np.uint64 and rv.data.tolist() == [0, 1, 2, 3, 4]
    assert rv.elements_remaining == 7


def test_no_run_records_once_configured(stand_in, core_bitfile, rig, tmp_path):
    out = tmp_path / "rec.h5"
    s = record("RIO0", out, rig=rig, bitfile=core_bitfile, resource_options={"no_run": True},
               quiet=True, handle_signals=False)
    assert s.stop_reason == "source_end" and stand_in().calls.get("Run") == 1
    with Recording.open(out) as r:
        assert r.words().tobytes() == generate_words(SCENARIO, 0.3).tobytes()

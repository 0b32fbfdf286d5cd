"""The bridge firmware (``firmware/icmq_bridge/main.py``) run under CPython with the stand-in
``machine`` module, behind a real pseudo-terminal pair that the host opens with pyserial, as it
opens a Pico's USB serial port: ``orbitrig sensor read/dump/program --port /dev/pts/N``."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
import tty
from collections.abc import Iterator
from pathlib import Path

import pytest
import serial

from orbitrig.host import icmq_bridge as B
from orbitrig.host.cli import main
from orbitrig.host.errors import BridgeTimeoutError
from orbitrig.sim import icmq_chip as S

HERE = Path(__file__).resolve().parent
HOST = HERE / "micropython_host.py"

pytestmark = pytest.mark.skipif(not hasattr(os, "openpty"), reason="needs pseudo-terminals")


class Board:
    """The firmware in a child process on the master side of a pty; ``port`` is the slave."""

    def __init__(self, tmp: Path, *args: str) -> None:
        master, self._slave = os.openpty()
        tty.setraw(self._slave)
        self.port = os.ttyname(self._slave)
        self.eeprom_file = tmp / f"eeprom-{master}.hex"
        self.proc = subprocess.Popen(
            [sys.executable, str(HOST), "--eeprom-out", str(self.eeprom_file), *args],
            stdin=master, stdout=master, stderr=subprocess.PIPE)
        os.close(master)
        self._eeprom: bytes | None = None

    def stop(self) -> bytes:
        """Send the Ctrl-C byte (the firmware returns to the REPL); the EEPROM it left."""
        if self._eeprom is not None:
            return self._eeprom
        if self.proc.poll() is None:
            with serial.Serial(self.port, 115200, timeout=0) as s:
                s.write(b"\x03")
            try:
                self.proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        err = self.proc.stderr.read().decode() if self.proc.stderr else ""
        self.proc.stderr and self.proc.stderr.close()
        os.close(self._slave)
        assert self.proc.returncode == 0, err
        self._eeprom = bytes.fromhex(self.eeprom_file.read_text())
        return self._eeprom


@pytest.fixture
def board(tmp_path: Path) -> Iterator[Board]:
    b = Board(tmp_path)
    yield b
    b.stop()


def last_json(out: str) -> dict:
    return json.loads(out.strip().splitlines()[-1])


def test_info_over_pyserial(board: Board) -> None:
    with B.SerialBridge.open(board.port) as br:
        assert br.bridge_info == B.BridgeInfo(1, 64, "orbitrig-pico-bridge")
        # a child process still starting is a board still booting: only timeouts may precede
        assert br.stats.crc_errors == br.stats.naks == 0
        assert br.stats.attempts == br.stats.requests + br.stats.timeouts


def test_sensor_read(board: Board, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["sensor", "read", "--port", board.port, "--json"]) == 0
    out = capsys.readouterr().out
    d = last_json(out)
    assert d["release"] == "iC-MQX1" and d["chprel"] == 0x09
    assert bytes.fromhex(d["registers"]) == S.default_config()[:0x02] + b"\x00" + \
        S.default_config()[0x03:]          # END reads back as 0
    assert d["bridge"]["timeouts"] == d["bridge"]["crc_errors"] == 0


def test_dump_program_read_back(board: Board, tmp_path: Path,
                                capsys: pytest.CaptureFixture[str]) -> None:
    f = tmp_path / "s0.toml"
    assert main(["sensor", "dump", "--port", board.port, "-o", str(f), "--sensor", "s0"]) == 0
    text = f.read_text()
    assert 'chip = "iC-MQX1"' in text and 'sensor = "s0"' in text
    f.write_text(text + "\n[fields]\nSWAPAB = 1\n")
    capsys.readouterr()
    assert main(["sensor", "program", "--port", board.port, str(f)]) == 0
    assert "stored in EEPROM" in capsys.readouterr().out
    assert main(["sensor", "read", "--port", board.port, "--file", str(f)]) == 0
    assert "chip matches" in capsys.readouterr().out
    assert main(["sensor", "read", "--eeprom", "--port", board.port, "--file", str(f)]) == 0
    eeprom = board.stop()
    # what the firmware wrote over I2C is in the chip model's EEPROM, with a valid CRC
    assert S.config_crc(eeprom[:S.CONFIG_SIZE]) == eeprom[S.CRC_ADDRESS]
    assert eeprom[:S.CONFIG_SIZE] != S.default_config()


def test_absent_chip_is_a_nak(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    b = Board(tmp_path, "--absent")
    try:
        assert main(["sensor", "read", "--port", b.port]) != 0
        assert "did not acknowledge the address" in capsys.readouterr().err
    finally:
        b.stop()


def test_corrupt_request_and_noise_are_survived(board: Board) -> None:
    with serial.Serial(board.port, 115200, timeout=1.0) as s:
        good = B.encode_frame(B.SOF_REQUEST, 7, B.CMD_I2C_READ, bytes((0x55, 0x2F, 1)))
        bad = good[:-1] + bytes((good[-1] ^ 0xFF,))
        s.write(b"\x00\x11" + bad)
        nak = s.read(6)
        assert B.decode_frame(nak, B.SOF_RESPONSE) == B.Frame(7, B.ST_NAK_FRAME, b"")
        s.write(good[:3])               # cut short: dropped after the 20 ms frame gap
        time.sleep(0.1)
        s.write(good)
        ack = s.read(7)
        assert B.decode_frame(ack, B.SOF_RESPONSE) == B.Frame(7, B.ST_ACK, b"\x09")
        s.write(B.encode_frame(B.SOF_REQUEST, 8, 0x7E, b""))
        assert B.decode_frame(s.read(6), B.SOF_RESPONSE).code == B.ST_BAD_COMMAND


def test_bridge_that_resets_on_open(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """A board silent for 1 s after the port opens: the default 2 s wait reaches it."""
    b = Board(tmp_path, "--boot-delay", "1.0")
    try:
        t0 = time.monotonic()
        assert main(["sensor", "read", "--port", b.port, "--json"]) == 0
        assert time.monotonic() - t0 >= 0.9
        d = last_json(capsys.readouterr().out)
        assert d["release"] == "iC-MQX1" and d["bridge"]["timeouts"] >= 1
    finally:
        b.stop()


def test_ready_timeout_too_short_says_so(tmp_path: Path) -> None:
    b = Board(tmp_path, "--boot-delay", "1.5")
    try:
        with pytest.raises(BridgeTimeoutError, match="waited 0.3 s .*--ready-timeout"):
            B.SerialBridge.open(b.port, ready_timeout_s=0.3, retries=0, timeout_s=0.1)
    finally:
        time.sleep(1.5)
        b.stop()


def test_the_firmware_compiles_for_micropython(tmp_path: Path) -> None:
    """MicroPython's own compiler (mpy-cross) takes the file: no CPython-only syntax."""
    import shutil
    exe = shutil.which("mpy-cross") or str(Path(sys.executable).with_name("mpy-cross"))
    if not Path(exe).exists():
        pytest.skip("mpy-cross is not installed (pip install mpy-cross)")
    firmware = HERE.parents[1] / "firmware" / "icmq_bridge" / "main.py"
    out = tmp_path / "main.mpy"
    r = subprocess.run([exe, "-o", str(out), str(firmware)], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert out.read_bytes()[:1] == b"M"                   # an .mpy file

"""Run the bridge firmware file (``firmware/icmq_bridge/main.py``) under CPython as the board
would: standard input and output are the serial line (here the master side of a
pseudo-terminal, given as file descriptors 0 and 1), ``machine`` is the stand-in of
``tests/firmware/machine.py`` with a simulated iC-MQ on its I2C bus, ``micropython`` and the
MicroPython additions to ``time`` (``ticks_ms``, ``ticks_diff``) are provided here.

    python tests/firmware/micropython_host.py [--chprel 0x09] [--blank] [--absent]
        [--boot-delay S] [--eeprom-out FILE] < pty-master > pty-master

``--boot-delay`` keeps the board silent for S seconds first and drops what arrived meanwhile
(a board that resets when the port opens); ``--eeprom-out`` writes the EEPROM's 256 bytes (hex)
when the firmware returns (after a Ctrl-C byte between frames).
"""

from __future__ import annotations

import argparse
import fcntl
import io
import os
import runpy
import sys
import time
import types
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
FIRMWARE = ROOT / "firmware" / "icmq_bridge" / "main.py"


class _Stdio:
    """``sys.stdin``/``sys.stdout`` as MicroPython has them: ``.buffer`` reads and writes raw
    bytes at once (no buffering in this process), ``fileno()`` for ``select.poll``."""

    def __init__(self, fd: int, mode: str) -> None:
        self.buffer = io.FileIO(fd, mode, closefd=False)
        self._fd = fd

    def fileno(self) -> int:
        return self._fd

    def flush(self) -> None:
        """Nothing is buffered."""


def _drain(fd: int) -> int:
    """Read and drop what is waiting on ``fd`` (bytes a resetting board never sees)."""
    flags = fcntl.fcntl(fd, fcntl.F_GETFL)
    fcntl.fcntl(fd, fcntl.F_SETFL, flags | os.O_NONBLOCK)
    n = 0
    try:
        while True:
            try:
                chunk = os.read(fd, 4096)
            except BlockingIOError:
                return n
            if not chunk:
                return n
            n += len(chunk)
    finally:
        fcntl.fcntl(fd, fcntl.F_SETFL, flags)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--chprel", type=lambda s: int(s, 0), default=0x09)
    ap.add_argument("--blank", action="store_true", help="an erased EEPROM")
    ap.add_argument("--absent", action="store_true", help="no chip at 0x55")
    ap.add_argument("--boot-delay", type=float, default=0.0, metavar="S")
    ap.add_argument("--eeprom-out", type=Path)
    args = ap.parse_args(argv)

    sys.path.insert(0, str(Path(__file__).resolve().parent))
    import machine  # the stand-in beside this file

    from orbitrig.sim import icmq_chip

    opts: dict[str, object] = {"chprel": args.chprel, "absent": args.absent}
    if args.blank:
        opts["eeprom"] = bytearray(b"\xff" * icmq_chip.EEPROM_SIZE)
    machine.CHIP = icmq_chip.ICMQChip(**opts)  # type: ignore[arg-type]

    micropython = types.ModuleType("micropython")
    micropython.kbd_intr = lambda char: None  # type: ignore[attr-defined]
    sys.modules["micropython"] = micropython
    t0 = time.monotonic_ns()
    time.ticks_ms = lambda: ((time.monotonic_ns() - t0) // 1_000_000) & 0x3FFFFFFF  # type: ignore[attr-defined]
    time.ticks_diff = lambda a, b: ((a - b + 0x20000000) & 0x3FFFFFFF) - 0x20000000  # type: ignore[attr-defined]

    if args.boot_delay > 0:
        time.sleep(args.boot_delay)
        _drain(0)
    sys.stdin = _Stdio(0, "rb")  # type: ignore[assignment]
    sys.stdout = _Stdio(1, "wb")  # type: ignore[assignment]
    try:
        runpy.run_path(str(FIRMWARE), run_name="__main__")
    finally:
        if args.eeprom_out is not None:
            args.eeprom_out.write_text(bytes(machine.CHIP.eeprom).hex())
    return 0


if __name__ == "__main__":
    sys.exit(main())

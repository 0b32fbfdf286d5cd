"""A board that replays a recorded word stream, behind the emulated NI-RIO library.

``ORBITRIG_NIFPGA_LIBRARY=replay:WORDS.u64[?pace=realtime|fast|FACTOR]`` makes ``RIO0`` a
capture core whose ``Words`` FIFO delivers the little-endian uint64 words of ``WORDS.u64``
(e.g. written by ``numpy.asarray(words, "<u8").tofile(path)``), or the ``/raw/words`` of an
orbitrig recording (``REC.h5``), from the moment the host arms it, then disarms by itself at
their end. It answers the identity registers from the stream's
header word (channel counts, clock; FIFO depth 1024, the signature of
:func:`orbitrig.fpga.bitfile.core_signature`), keeps the controls the host writes, counts the
dropped events of the overflow records it delivered, and its FIFO level is always 0 (the
stream already says what the core kept). ``realtime`` (default) delivers each word at the
capture time of the heartbeats around it (a factor speeds that up), ``fast`` as fast as the
host reads.

It is made of numpy and nifpga only — no emulator, no numba — so the acquisition path can be
run end to end, through nifpga's own layer, in a process where numba cannot be imported.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from orbitrig.fpga.bitfile import core_signature
from orbitrig.fpga.board import WordArray
from orbitrig.fpga.memory_board import MemoryWordFifo
from orbitrig.fpga.registers import register_map
from orbitrig.sim.errors import EmulatorError
from orbitrig.sim.fpga_vi import FpgaViBoard
from orbitrig.sim.nifpga_library import EmulatedNiFpga, install_library, split_spec

_FIFO_DEPTH = 1024
_T_MASK = (1 << 60) - 1


def _header(words: WordArray, path: str) -> tuple[int, int, int]:
    """(n_digital, n_analog, clock_hz) of the stream's first header word."""
    tags = words >> np.uint64(60)
    idx = np.flatnonzero(tags == 1)
    if not idx.size:
        raise EmulatorError(f"{path}: no header word: not an orbitrig word stream")
    w = int(words[idx[0]])
    return (w >> 47) & 0x1F, (w >> 43) & 0xF, (w >> 11) & 0xFFFFFFFF


def _release_times(words: WordArray, clock_hz: int) -> np.ndarray:
    """Seconds after arm at which each word is delivered: the capture time of the heartbeats,
    interpolated over the word positions between them."""
    hb = np.flatnonzero((words >> np.uint64(60)) == 5)
    if hb.size < 2:
        return np.zeros(words.size)
    ticks = (words[hb] & np.uint64(_T_MASK)).astype(np.float64)
    return np.interp(np.arange(words.size), hb, (ticks - ticks[0]) / clock_hz)


class ReplayBoard(FpgaViBoard):
    """The capture core replaying ``words`` (see the module docstring); ``pace``: None for
    fast, else the factor over real time."""

    def __init__(self, words: WordArray, source: str, pace: float | None = 1.0,
                 no_run: bool = False) -> None:
        nd, na, clock = _header(words, source)
        self._regmap = register_map(nd, na, clock, _FIFO_DEPTH)
        super().__init__(self._regmap, fifo_depth=max(10_000, 2 * _FIFO_DEPTH))
        self.bitfile_signature = core_signature(nd, na, clock, _FIFO_DEPTH)
        self._words = words
        self._clock = clock
        self._at = _release_times(words, clock)
        self._pace = pace
        self._controls = self.default_controls()
        self._sent = 0
        self._armed = False
        self._t0 = 0.0
        self._running = not no_run

    # -- the FPGA VI ---------------------------------------------------------------------
    def halt_capture(self) -> None:
        """Disarm: nothing more is delivered."""
        self._armed = False

    # -- registers -----------------------------------------------------------------------
    def read_register(self, name: str) -> int:
        """The register's value now."""
        self.check_open("ReadU32")
        with self.lock:
            self._deliver()
            reg = self._regmap[name]
            if name == "Armed" or name == "Arm":
                return int(self._armed)
            if name in ("DroppedEvents", "OverflowSticky"):
                sent = self._words[:self._sent]
                ov = sent[(sent >> np.uint64(60)) == 4]
                dropped = int(((ov >> np.uint64(36)) & np.uint64(0xFFFFFF)).sum())
                return min(dropped, 0xFFFFFFFF) if name == "DroppedEvents" else int(dropped > 0)
            if name == "FifoLevel" or name == "ClearOverflow":
                return 0
            if name == "Timestamp":
                return (self._controls["TimestampPreload"] + int(self._elapsed() * self._clock)) \
                    & _T_MASK
            if reg.access == "R":
                return int(reg.reset)
            return int(self._controls[name])

    def write_register(self, name: str, value: int) -> None:
        """Write a control: ``Arm`` 0→1 starts the replay from its first word, 1→0 ends it."""
        self.check_open("WriteU32")
        reg = self._regmap[name]
        if reg.access == "R":
            raise EmulatorError(f"register {name} is an indicator (read-only)")
        v = reg.check(value)
        with self.lock:
            if name == "Arm":
                if v and not self._armed and self._running:
                    self._armed, self._sent, self._t0 = True, 0, time.monotonic()
                elif not v and self._armed:
                    self._deliver()
                    self._armed = False
                return
            if name != "ClearOverflow":
                self._controls[name] = v

    # -- the DMA FIFO --------------------------------------------------------------------
    def _elapsed(self) -> float:
        if not self._armed:
            return 0.0
        return (time.monotonic() - self._t0) * (self._pace or 1.0)

    def _deliver(self) -> None:
        if not self._armed:
            return
        fifo = self.words_fifo
        if self._pace is None:
            end = self._words.size
        else:
            end = int(np.searchsorted(self._at, self._elapsed(), side="right"))
        end = min(end, self._sent + fifo.room)
        if end > self._sent:
            fifo.push(self._words[self._sent:end].copy())
            self._sent = end
        if self._sent >= self._words.size:
            self._armed = False          # the end of the recorded run: the core disarms

    def produce(self, fifo: MemoryWordFifo, n: int, timeout_ms: int) -> None:
        """Deliver what is due (fast: as much as the buffer takes)."""
        self._deliver()


def _load(path: Path) -> WordArray:
    """The words of a raw ``.u64`` file or of an orbitrig recording's ``/raw/words``."""
    if path.suffix.lower() in (".h5", ".hdf5"):
        import h5py

        try:
            with h5py.File(path, "r") as f:
                ds = f.get("raw/words")
                if not isinstance(ds, h5py.Dataset):
                    raise EmulatorError(f"{path}: no /raw/words: not an orbitrig recording of "
                                        "capture words")
                return np.asarray(ds[:], dtype=np.uint64)
        except OSError as exc:
            raise EmulatorError(f"{path}: not readable as HDF5 ({exc})") from None
    size = path.stat().st_size
    if size % 8:
        raise EmulatorError(f"{path}: {size} bytes is not a whole number of 64-bit words")
    return np.fromfile(path, dtype="<u8").astype(np.uint64)


def install(spec: str) -> EmulatedNiFpga:
    """The ``orbitrig.nifpga_libraries`` entry point ``replay``: ``RIO0`` replays the word file
    ``spec`` (``WORDS.u64`` or ``REC.h5``, ``[?pace=realtime|fast|FACTOR]``); returns the
    installed library."""
    target, options = split_spec(spec, {"pace"}, "a word file")
    path = Path(target).expanduser()
    if not path.is_file():
        raise EmulatorError(f"{path}: word file not found (replay:WORDS.u64 or replay:REC.h5)")
    words = _load(path)
    pace_text = options.get("pace", "realtime").strip().lower()
    pace: float | None
    if pace_text == "fast":
        pace = None
    elif pace_text == "realtime":
        pace = 1.0
    else:
        try:
            pace = float(pace_text)
        except ValueError:
            pace = -1.0
        if not pace > 0:
            raise EmulatorError(f"replay pace '{pace_text}': use realtime, fast or a factor")
    _header(words, str(path))
    lib = EmulatedNiFpga(lambda no_run: ReplayBoard(words, str(path), pace, no_run))
    install_library(lib)
    return lib

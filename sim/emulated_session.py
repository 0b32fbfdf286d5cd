"""The emulated sbRIO: a scenario's emulation served as a ``nifpga.Session``.

:class:`EmulatedSession` is an :class:`orbitrig.fpga.memory_board.MemoryBoard` (registers and
the ``Words`` DMA FIFO with nifpga's semantics and errors) whose registers are the capture
core's (identity, controls, live indicators) and whose words come from
:class:`orbitrig.sim.emulation.Emulation`, advanced by :class:`orbitrig.sim.pacing.PacedRun`.
It is also an :class:`orbitrig.fpga.board.EmulatedBoard`: it brings its rig file, its bitfile
signature and its ground truth. The scenario's faults act where a real board would show them:
the firmware identity, the controls at power-up and arm, the delivered words and the reads.

The host opens it by the resource ``sim:<scenario.toml>`` through the ``orbitrig.resources``
entry point :func:`open_session`.
"""

from __future__ import annotations

import dataclasses

import math
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from orbitrig.fpga import words as W
from orbitrig.fpga.bitfile import core_signature
from orbitrig.fpga.board import WordArray
from orbitrig.fpga.memory_board import MemoryWordFifo
from orbitrig.fpga.model import CoreConfig
from orbitrig.fpga.registers import LIVE_REGISTERS
from orbitrig.fpga.rig import Rig
from orbitrig.sim.emulation import Emulation
from orbitrig.sim.errors import EmulatorError, ScenarioError
from orbitrig.sim.fpga_vi import FpgaViBoard
from orbitrig.sim.pacing import PacedRun, parse_pace
from orbitrig.sim.scenario import Scenario

_IDENTITY = ("FirmwareId", "FirmwareVersion", "ClockHz", "NumDigital", "NumAnalog", "FifoDepth")
_OPTIONS = {"pace", "duration_s", "no_run", "threads", "reset_if_last_session_on_exit",
            "speed_rpm", "seed"}

FloatArray = npt.NDArray[np.float64]


class EmulatedTruth:
    """``session.truth``: ground truth of the emulated run for ``/truth`` in the recording."""

    def __init__(self, session: EmulatedSession) -> None:
        self._session = session

    def drain(self) -> dict[str, FloatArray]:
        """New samples since the last call: ``t`` (s since arm), ``theta0`` (rad), ``x``, ``y``
        (m; the shaft centre at the encoder plane in the sensors' frame), and the
        :meth:`columns` (the defect's size, m)."""
        s = self._session
        with s.lock:
            s.paced_run.catch_up()
            return s.emulation.drain_truth()

    def signature(self) -> dict[str, FloatArray]:
        """Per sensor, rad per edge of one revolution (true angle of edge i minus its nominal)."""
        return self._session.emulation.signature()

    def columns(self) -> dict[str, str]:
        """The columns :meth:`drain` gives beside t, theta0, x, y (name → unit): the defect's
        ``defect_width_m`` and ``defect_depth_m`` against time when the scenario has one."""
        return self._session.emulation.truth_columns()

    def attrs(self) -> dict[str, Any]:
        """Plain attributes for ``/truth``: defect, fault_order, cage_order, seeds, …"""
        return self._session.emulation.truth_attrs()


class EmulatedSession(FpgaViBoard):
    """An emulated sbRIO running the orbitrig capture core, with the ``nifpga.Session``
    surface the host uses (see the module docstring).

    ``pace``: ``"realtime"`` (the board runs on the wall clock, like hardware), ``"fast"`` (the
    board runs as far as the host's reads need) or a number (times real time). ``duration_s``:
    the board stops by itself (disarms and drains) after this much capture time — default the
    scenario's ``[run] duration_s``; 0 runs until disarmed. ``no_run``: the FPGA VI does not
    start on open (``run()`` starts it). ``threads``: see :class:`Emulation`."""

    def __init__(self, scenario: Scenario, *, pace: str | float = "realtime",
                 duration_s: float | None = None, no_run: bool = False,
                 bitfile: str | None = None, threads: int | None = None) -> None:
        self.scenario = scenario
        self.rig: Rig = scenario.rig
        if threads is not None and (not isinstance(threads, int) or threads < 1):
            raise EmulatorError(f"threads {threads!r}: give a whole number >= 1")
        self._em = Emulation(scenario, threads=threads)
        cfg = self._em.config
        pace_factor = parse_pace(pace)
        d = scenario.duration_s if duration_s is None else float(duration_s)
        if d < 0 or not math.isfinite(d):
            raise EmulatorError(f"duration_s {duration_s}: give seconds >= 0 (0: until disarmed)")
        end_cycle = int(round(d * cfg.clock_hz)) if d > 0 else None
        self._regmap = cfg.registers()
        ident: dict[str, Any] = {n: self._regmap[n].reset for n in _IDENTITY}
        ident["signature"] = _bitfile_signature(cfg)
        self._ident = scenario.faults.identity(ident)
        self.bitfile_signature: str = str(self._ident["signature"])
        self.bitfile = bitfile
        self._controls = self._power_up()
        # NI's default host-side depth
        super().__init__(self._regmap, fifo_depth=max(10_000, 2 * cfg.fifo_depth))
        self._delivered = 0
        self._delivered_at_arm = 0
        self._running = not no_run
        self._run = PacedRun(self._em, pace_factor, end_cycle, self.words_fifo, self._deliver)
        self.truth = EmulatedTruth(self)

    @property
    def emulation(self) -> Emulation:
        """The emulation behind the board (its clock, cycle, signature, truth)."""
        return self._em

    @property
    def paced_run(self) -> PacedRun:
        """The board's runs at their pace (armed or not, catching up with the wall clock)."""
        return self._run

    def _power_up(self) -> dict[str, int]:
        """The controls' values when the session opens (a fault may have left one set)."""
        return self.scenario.faults.power_up(self.default_controls())

    # -- the FPGA VI ---------------------------------------------------------------------
    def halt_capture(self) -> None:
        """Stop the paced run at once: capture stops, nothing more is delivered."""
        self._run.halt()

    def close(self, reset_if_last_session: bool = False) -> None:
        """Close the session (further use raises nifpga's InvalidSessionError)."""
        with self.lock:
            super().close()
            self.halt_capture()
            self._em.close()

    # -- registers -----------------------------------------------------------------------
    def read_register(self, name: str) -> int:
        """The register's value now (a paced board first catches up with the wall clock)."""
        self.check_open("ReadU32")
        with self.lock:
            self._run.catch_up()
            if name in self._ident and name != "signature":
                return int(self._ident[name])
            m = self._em.model
            if name == "Armed":
                return int(self._run.armed)
            if name in ("DroppedEvents", "OverflowSticky", "FifoLevel"):
                return m.read(name) if m is not None else 0
            if name == "Timestamp":
                pre = self._controls["TimestampPreload"] & W.TIMESTAMP_MASK
                return (pre + self._em.now) & W.TIMESTAMP_MASK if m is not None else pre
            if name in ("Arm", "ClearOverflow"):
                return int(self._run.armed) if name == "Arm" else 0
            return int(self._controls[name])

    def write_register(self, name: str, value: int) -> None:
        """Write a control: ``Arm`` 0→1 arms, 1→0 disarms (the core drains); a live control
        takes effect in the stream at the current cycle."""
        self.check_open("WriteU32")
        reg = self._regmap.get(name)
        if reg is None:
            raise KeyError(name)
        if reg.access == "R":
            raise EmulatorError(f"register {name} is an indicator (read-only); write a control "
                                "of the register map instead")
        v = reg.check(value)
        with self.lock:
            self._run.catch_up()
            armed = self._run.armed
            if name == "Arm":
                if v and not armed:
                    self._arm()
                elif not v and armed:
                    self._run.finish()
                return
            model = self._em.model
            if name == "ClearOverflow":
                if v and model is not None:
                    model.write(self._em.now, name, 1)
                return
            self._controls[name] = v
            if armed and model is not None and name in LIVE_REGISTERS:
                model.write(self._em.now, name, v)

    def _arm(self) -> None:
        if not self._running:
            return
        regs = {n: v for n, v in self._controls.items() if n not in ("Arm", "ClearOverflow")}
        self._run.arm(self.scenario.faults.arm_registers(regs))
        self._delivered_at_arm = self._delivered

    # -- the DMA FIFO --------------------------------------------------------------------
    def _deliver(self, words: WordArray) -> None:
        if words.size:
            # positions count from the arm: a re-armed board repeats its faults
            words = self.scenario.faults.words(words, self._delivered - self._delivered_at_arm)
            self.words_fifo.push(words)
            self._delivered += int(words.size)

    def produce(self, fifo: MemoryWordFifo, n: int, timeout_ms: int) -> None:
        """Fast pacing runs the board until the read can be served (and some ahead, at most
        half the host buffer); paced, the board catches up with the wall clock."""
        if not self._run.armed:
            return
        if self._run.fast:
            want = max(n, min(fifo.depth // 2, 1 << 18))
            self._run.fill(want, max(timeout_ms / 1000.0, 1.0) if timeout_ms >= 0 else 10.0)
        else:
            self._run.catch_up()

    def read_fails(self, fifo: MemoryWordFifo) -> bool:
        """An injected read timeout (``[faults.read_timeout]``), by the words read so far."""
        read = self._delivered - self._delivered_at_arm - fifo.buffered
        return self.scenario.faults.read_fails(max(read, 0))

    def delivers_while_waiting(self) -> bool:
        """Paced, words arrive while a read waits; fast, only reads make them."""
        return not self._run.fast

    def before_transfer_change(self, fifo: MemoryWordFifo) -> None:
        """The board runs up to now before the DMA transfer starts or stops."""
        self._run.catch_up()


def _bitfile_signature(cfg: CoreConfig) -> str:
    """The emulated bitfile's signature (that of :func:`orbitrig.fpga.bitfile.core_signature`
    for the build generics)."""
    return core_signature(cfg.n_digital, cfg.n_analog, cfg.clock_hz, cfg.fifo_depth)


def open_session(target: str, bitfile: str | None = None, **options: Any) -> EmulatedSession:
    """The ``orbitrig.resources`` factory ``sim``: ``target`` is the scenario file (resource
    ``sim:<scenario.toml>``); options ``pace`` ("realtime" | "fast" | factor), ``duration_s``
    (the board stops by itself after it; default the scenario's, 0: never), ``no_run``,
    ``threads``, ``speed_rpm`` (a constant shaft speed instead of the scenario's: the speed a
    drive was set to) and ``seed`` (instead of the scenario's ``[run].seed``: an independent
    run of the same rig).
    ``bitfile`` is accepted and ignored (the emulator carries its own firmware)."""
    unknown = set(options) - _OPTIONS
    if unknown:
        raise EmulatorError(f"sim:{target}: unknown option(s) {', '.join(sorted(unknown))} "
                            f"(known: {', '.join(sorted(_OPTIONS))})")
    path = _resolve(target)
    sc = Scenario.load(path)
    if options.get("speed_rpm") is not None or options.get("seed") is not None:
        run = dict(sc.run)
        if options.get("speed_rpm") is not None:
            run.update(speed_rpm=float(options["speed_rpm"]), speed_profile=None)
        if options.get("seed") is not None:
            run["seed"] = int(options["seed"])
        sc = dataclasses.replace(sc, run=run)
        sc.validate()
    return EmulatedSession(sc, pace=options.get("pace", "realtime"),
                           duration_s=options.get("duration_s"),
                           no_run=bool(options.get("no_run", False)), bitfile=bitfile,
                           threads=options.get("threads"))


def _resolve(target: str) -> Path:
    p = Path(str(target)).expanduser()
    if p.is_file():
        return p
    # the shipped examples, also when run from another directory
    repo = Path(__file__).resolve().parents[1]
    if not p.is_absolute() and (repo / p).is_file():
        return repo / p
    if not p.is_absolute() and (repo / "examples" / p).is_file():
        return repo / "examples" / p
    raise ScenarioError(f"{target}: scenario file not found (resource sim:<scenario.toml>; "
                        "e.g. sim:examples/paper-bench.toml)")

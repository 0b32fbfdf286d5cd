"""The FPGA VI's life cycle as nifpga shows it (``Run``, ``Abort``, ``Reset`` and
``fpga_vi_state``), shared by the boards behind the emulated NI-RIO library: the emulated sbRIO
and the replay board."""

from __future__ import annotations

from abc import abstractmethod
from typing import Any

from nifpga.nifpga import FpgaViState

from orbitrig.fpga.memory_board import MemoryBoard
from orbitrig.fpga.registers import Register


class FpgaViBoard(MemoryBoard):
    """A :class:`~orbitrig.fpga.memory_board.MemoryBoard` whose FPGA VI runs, aborts and resets.

    A subclass holds the core's register map in ``_regmap``, its controls' values in
    ``_controls`` and whether the VI runs in ``_running``, and says how its capture stops
    (:meth:`halt_capture`)."""

    _regmap: dict[str, Register]
    _controls: dict[str, int]
    _running: bool

    @abstractmethod
    def halt_capture(self) -> None:
        """Stop capturing at once (called under :attr:`lock`): nothing more is delivered."""

    def default_controls(self) -> dict[str, int]:
        """Every control of the register map at its reset value."""
        return {n: r.reset for n, r in self._regmap.items() if r.access != "R"}

    def run(self, wait_until_done: bool = False) -> None:
        """Start the FPGA VI."""
        self.check_open("Run")
        self._running = True

    def abort(self) -> None:
        """Stop the FPGA VI at once: capture stops, nothing more is delivered."""
        self.check_open("Abort")
        with self.lock:
            self.halt_capture()
            self._running = False

    def reset(self) -> None:
        """Reset the VI: controls back to their defaults, capture stopped, buffer emptied."""
        self.check_open("Reset")
        with self.lock:
            self.halt_capture()
            self._running = False
            self._controls = self.default_controls()
            self.words_fifo.clear()

    @property
    def fpga_vi_state(self) -> Any:
        """``nifpga.FpgaViState``: Running while the VI runs."""
        return FpgaViState.Running if self._running else FpgaViState.NotRunning

"""What the host needs from a board: the shape of ``nifpga.Session`` as typing protocols.

A real board is a ``nifpga.Session``; an emulated one (``orbitrig.sim``) and the test fake
have the same shape. The host sees only these protocols:

* :class:`FpgaSession`: ``registers[name].read()/.write(value)``, ``fifos["Words"]``,
  ``close()`` and the context manager;
* :class:`WordFifo`: the target-to-host DMA FIFO: ``configure(depth)``, ``start()``, ``stop()``
  and ``read(n, timeout_ms)`` returning :class:`ReadValues`;
* :class:`EmulatedBoard`: what only an emulated board offers on top (its rig file, its bitfile
  signature, its ground truth); checked at run time with ``isinstance``, since a real board
  has none of it.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, NamedTuple, Protocol, runtime_checkable

import numpy as np
import numpy.typing as npt

from orbitrig.fpga.rig import Rig

WordArray = npt.NDArray[np.uint64]
# nifpga returns a list of ints, the emulator a uint64 array: readers accept both.
WordData = WordArray | list[int]


class ReadValues(NamedTuple):
    """The result of :meth:`WordFifo.read`, shaped like nifpga's ``_FIFO.ReadValues``."""

    data: WordData
    elements_remaining: int      # words still buffered on the host side after this read


class SessionRegister(Protocol):
    """``session.registers[name]``: one control or indicator of the FPGA VI."""

    def read(self) -> int:
        """The register's value (Bool registers read 0/1 or False/True)."""
        ...

    def write(self, value: int) -> None:
        """Write a control."""
        ...


class WordFifo(Protocol):
    """``session.fifos["Words"]``: the target-to-host DMA FIFO of U64 words."""

    def configure(self, requested_depth: int) -> int:
        """Set the host-side buffer depth (elements); returns the depth granted."""
        ...

    def start(self) -> None:
        """Start the DMA transfer."""
        ...

    def stop(self) -> None:
        """Stop the DMA transfer (the board's FIFO then fills)."""
        ...

    def read(self, number_of_elements: int, timeout_ms: int = 0) -> ReadValues:
        """Exactly ``number_of_elements`` words, waiting up to ``timeout_ms`` ms (−1: forever);
        ``read(0, 0)`` only tells how many are buffered. Raises
        ``nifpga.status.FifoTimeoutError`` when they do not arrive in time."""
        ...


class FpgaSession(Protocol):
    """An open session on a board running the capture core (``nifpga.Session``'s shape)."""

    @property
    def registers(self) -> Mapping[str, SessionRegister]:
        """Registers by name (``orbitrig.fpga.registers.register_map``); unknown: KeyError."""
        ...

    @property
    def fifos(self) -> Mapping[str, WordFifo]:
        """DMA FIFOs by name (``orbitrig.fpga.registers.DMA_FIFO_NAME``); unknown: KeyError."""
        ...

    def close(self) -> None:
        """Close the session."""
        ...

    def __enter__(self) -> Any:
        ...

    def __exit__(self, *exc: object) -> None:
        ...


class GroundTruth(Protocol):
    """An emulated board's ground truth, for ``/truth`` in a recording."""

    def drain(self) -> Mapping[str, npt.NDArray[np.float64]]:
        """Samples since the last call: ``t`` (s since arm), ``theta0`` (rad), ``x``, ``y`` (m)."""
        ...

    def signature(self) -> Mapping[str, npt.NDArray[np.float64]]:
        """Per sensor, rad per edge of one revolution (true angle minus nominal)."""
        ...

    def attrs(self) -> Mapping[str, Any]:
        """Plain attributes for ``/truth`` (defect, fault order, seeds, …)."""
        ...


@runtime_checkable
class EmulatedBoard(Protocol):
    """What an emulated board has beyond :class:`FpgaSession`: ``isinstance(session,
    EmulatedBoard)`` tells an emulated board from a real one."""

    @property
    def rig(self) -> Rig:
        """The rig file the board plays (the host checks the firmware against it)."""
        ...

    @property
    def bitfile_signature(self) -> str:
        """The signature of the bitfile the board pretends to run (upper-case hex)."""
        ...

    @property
    def truth(self) -> GroundTruth | None:
        """Its ground truth, or None when it keeps none."""
        ...

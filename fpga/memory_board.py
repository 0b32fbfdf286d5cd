"""A board held in memory, with the ``nifpga.Session`` shape of :mod:`orbitrig.fpga.board`.

The emulated sbRIO (``orbitrig.sim``) and the host tests' fake board are both a
:class:`MemoryBoard`: a subclass says how the board answers a register read or write and how
it produces words; this module gives it ``registers[name]``, ``fifos["Words"]`` (the host-side
buffer with nifpga's read semantics and nifpga's errors), ``close`` and the context manager.

nifpga's read semantics, as the host relies on them: ``read(0, 0)`` only tells how many words
are buffered; ``read(n, timeout_ms)`` returns exactly ``n`` words or raises
``FifoTimeoutError`` (−50400) after ``timeout_ms`` (−1: wait forever); a read starts a stopped
FIFO; ``configure`` is refused while the FIFO is started; a closed session raises
``InvalidSessionError``.
"""

from __future__ import annotations

from abc import ABC, abstractmethod

import math
import threading
import time
from collections import deque
from collections.abc import Iterable
from typing import Self

import numpy as np
from nifpga import status as ni_status

from orbitrig.fpga.board import ReadValues, WordArray
from orbitrig.fpga.registers import DMA_FIFO_NAME

_POLL_S = 0.002           # how often a waiting read looks again


def ni_error(name: str, function: str, argnames: list[str], args: tuple[int, ...]) -> Exception:
    """The ``nifpga.status`` error ``<name>Error`` as the NI-RIO call ``function`` raises it."""
    cls: type[Exception] = getattr(ni_status, name + "Error")
    return cls(function, argnames, args)


class MemoryRegister:
    """``session.registers[name]``: ``read()`` / ``write(value)`` answered by the board."""

    def __init__(self, board: MemoryBoard, name: str) -> None:
        self._board = board
        self.name = name

    def read(self) -> int:
        """The register's value (int; Bool registers read 0/1)."""
        return self._board.read_register(self.name)

    def write(self, value: int) -> None:
        """Write a control."""
        self._board.write_register(self.name, value)

    def __repr__(self) -> str:
        return f"<{type(self._board).__name__} register {self.name}>"


class MemoryWordFifo:
    """``session.fifos["Words"]``: the host-side buffer of the target-to-host DMA FIFO.

    The board puts its delivered words in with :meth:`push`; reads take them out in order.
    ``depth``: the buffer's size in words (``configure`` sets it; 0 for no limit).
    ``list_data``: reads return a list of ints, as nifpga does, instead of a uint64 array."""

    def __init__(self, board: MemoryBoard, name: str = DMA_FIFO_NAME, *, depth: int = 0,
                 list_data: bool = False) -> None:
        self._board = board
        self.name = name
        self.depth = int(depth)
        self.started = False
        self.list_data = list_data
        self._parts: deque[WordArray] = deque()
        self._buffered = 0

    # -- the board's side ----------------------------------------------------------------
    @property
    def buffered(self) -> int:
        """Words delivered and not yet read."""
        return self._buffered

    @property
    def room(self) -> int:
        """Free words in the buffer (0 when full; never negative)."""
        return max(self.depth - self._buffered, 0)

    def push(self, words: WordArray) -> None:
        """Deliver words into the buffer (after those already there)."""
        if words.size:
            self._parts.append(words)
            self._buffered += int(words.size)

    def clear(self) -> None:
        """Drop every buffered word."""
        self._parts.clear()
        self._buffered = 0

    def _pop(self, n: int) -> WordArray:
        out = np.empty(n, np.uint64)
        k = 0
        while k < n:
            head = self._parts[0]
            take = min(n - k, int(head.size))
            out[k:k + take] = head[:take]
            if take == head.size:
                self._parts.popleft()
            else:
                self._parts[0] = head[take:]
            k += take
        self._buffered -= n
        return out

    # -- nifpga's FIFO -------------------------------------------------------------------
    def configure(self, requested_depth: int) -> int:
        """Depth of the host-side buffer (elements); returns the actual depth."""
        depth = int(requested_depth)
        args = ["session", "fifo", "requested depth"]
        self._board.check_open("ConfigureFifo2")
        if depth < 1:
            raise ni_error("InvalidParameter", "NiFpga_ConfigureFifo2", args, (0, 0, depth))
        with self._board.lock:
            if self.started:
                raise ni_error("OperationNotSupportedWhileStarted", "NiFpga_ConfigureFifo2",
                               args, (0, 0, depth))
            self.depth = depth
            return self.depth

    def start(self) -> None:
        """Start the DMA transfer."""
        self._board.check_open("StartFifo")
        with self._board.lock:
            self._board.before_transfer_change(self)
            self.started = True

    def stop(self) -> None:
        """Stop the DMA transfer (the board's FIFO then fills)."""
        self._board.check_open("StopFifo")
        with self._board.lock:
            self._board.before_transfer_change(self)
            self.started = False

    @property
    def buffer_size(self) -> int:
        """The host-side buffer depth (elements)."""
        return self.depth

    def read(self, number_of_elements: int, timeout_ms: int = 0) -> ReadValues:
        """``ReadValues(data, elements_remaining)`` with exactly ``number_of_elements`` words;
        ``nifpga.status.FifoTimeoutError`` (−50400) when they do not arrive within
        ``timeout_ms`` (−1: wait forever)."""
        n, timeout_ms = int(number_of_elements), int(timeout_ms)
        board = self._board
        board.check_open("ReadFifoU64")
        if n < 0:
            raise ni_error("InvalidParameter", "NiFpga_ReadFifoU64",
                           ["session", "fifo", "number of elements"], (0, 0, n))
        deadline = math.inf if timeout_ms < 0 else time.monotonic() + timeout_ms / 1000.0
        failing: bool | None = None     # an injected failure fails the whole read
        while True:
            with board.lock:
                self.started = True
                board.produce(self, n, timeout_ms)
                if failing is None:
                    failing = n > 0 and board.read_fails(self)
                    if failing and timeout_ms < 0:
                        deadline = time.monotonic() + 1.0
                if self._buffered >= n and not failing:
                    data = self._pop(n)
                    return ReadValues(data.tolist() if self.list_data else data,
                                      self._buffered)
                remaining = self._buffered
                waiting_helps = board.delivers_while_waiting()
            if not waiting_helps or time.monotonic() >= deadline:
                raise ni_error("FifoTimeout", "NiFpga_ReadFifoU64",
                               ["session", "fifo", "data", "number of elements", "timeout ms",
                                "elements remaining"], (0, 0, 0, n, timeout_ms, remaining))
            time.sleep(min(_POLL_S, max(deadline - time.monotonic(), 0.0)))

    def __repr__(self) -> str:
        return f"<{type(self._board).__name__} DMA FIFO {self.name}>"


class MemoryBoard(ABC):
    """The Session shape over a board held in memory; subclasses give it its behaviour.

    A subclass implements :meth:`read_register` and :meth:`write_register` (taking
    :attr:`lock`), and may override the FIFO hooks :meth:`produce`, :meth:`read_fails`,
    :meth:`delivers_while_waiting` and :meth:`before_transfer_change`; it delivers its words
    with ``self.words_fifo.push(words)``."""

    def __init__(self, register_names: Iterable[str], *, fifo_depth: int = 0,
                 list_data: bool = False) -> None:
        self.lock = threading.RLock()
        self._closed = False
        self.words_fifo = MemoryWordFifo(self, DMA_FIFO_NAME, depth=fifo_depth,
                                         list_data=list_data)
        self.registers: dict[str, MemoryRegister] = {n: MemoryRegister(self, n)
                                                     for n in register_names}
        self.fifos: dict[str, MemoryWordFifo] = {DMA_FIFO_NAME: self.words_fifo}

    # -- what a subclass says ------------------------------------------------------------
    @abstractmethod
    def read_register(self, name: str) -> int:
        """Answer ``registers[name].read()``."""

    @abstractmethod
    def write_register(self, name: str, value: int) -> None:
        """Carry out ``registers[name].write(value)``."""

    def produce(self, fifo: MemoryWordFifo, n: int, timeout_ms: int) -> None:
        """Before a read of ``n`` words looks at the buffer (under the lock): run the board as
        far as it goes now. Default: nothing."""
        return None

    def read_fails(self, fifo: MemoryWordFifo) -> bool:
        """Whether this read is to time out whatever is buffered (an injected fault)."""
        return False

    def delivers_while_waiting(self) -> bool:
        """Whether words can arrive while a read waits (a board on the wall clock); when not,
        a read that cannot be served times out at once."""
        return True

    def before_transfer_change(self, fifo: MemoryWordFifo) -> None:
        """Before the DMA transfer starts or stops (under the lock). Default: nothing."""
        return None

    # -- the session ---------------------------------------------------------------------
    @property
    def closed(self) -> bool:
        """True once :meth:`close` was called."""
        return self._closed

    def check_open(self, what: str) -> None:
        """nifpga's InvalidSessionError for the call ``NiFpga_<what>`` on a closed session."""
        if self._closed:
            raise ni_error("InvalidSession", f"NiFpga_{what}", ["session"], (0,))

    def close(self) -> None:
        """Close the session (further use raises nifpga's InvalidSessionError)."""
        with self.lock:
            self._closed = True

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

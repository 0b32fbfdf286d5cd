"""The in-memory board (orbitrig.fpga.memory_board): nifpga's register and DMA FIFO semantics,
and the Session protocols of orbitrig.fpga.board."""

from __future__ import annotations

import time

import numpy as np
import pytest
from nifpga import status

from orbitrig.fpga.board import EmulatedBoard, ReadValues
from orbitrig.fpga.memory_board import MemoryBoard, MemoryWordFifo
from orbitrig.fpga.registers import DMA_FIFO_NAME, register_map


class _Board(MemoryBoard):
    """Registers hold their values; ``produce`` delivers what ``pending`` holds, ``per_read``
    words at a time; ``live`` boards deliver while a read waits."""

    def __init__(self, *, live: bool = False, per_read: int = 1 << 30,
                 list_data: bool = False) -> None:
        self.values = {n: r.reset for n, r in register_map().items()}
        super().__init__(self.values, fifo_depth=64, list_data=list_data)
        self.pending = np.empty(0, np.uint64)
        self.live = live
        self.per_read = per_read
        self.produced = 0

    def read_register(self, name: str) -> int:
        return self.values[name]

    def write_register(self, name: str, value: int) -> None:
        self.values[name] = int(value)

    def produce(self, fifo: MemoryWordFifo, n: int, timeout_ms: int) -> None:
        self.produced += 1
        k = min(self.per_read, self.pending.size)
        fifo.push(self.pending[:k])
        self.pending = self.pending[k:]

    def delivers_while_waiting(self) -> bool:
        return self.live


def test_registers_by_name_and_unknown_names() -> None:
    b = _Board()
    assert b.registers["FirmwareId"].read() == 0x4F524247
    b.registers["GlitchFilterTicks"].write(3)
    assert b.registers["GlitchFilterTicks"].read() == 3
    with pytest.raises(KeyError):
        b.registers["NoSuchControl"]
    with pytest.raises(KeyError):
        b.fifos["NoSuchFifo"]


def test_reads_return_exactly_n_words_in_order_and_peek() -> None:
    b = _Board()
    b.pending = np.arange(1, 11, dtype=np.uint64)
    fifo = b.fifos[DMA_FIFO_NAME]
    rv = fifo.read(0, 0)
    assert isinstance(rv, ReadValues) and rv.elements_remaining == 10 and len(rv.data) == 0
    first = fifo.read(4, 0)
    assert isinstance(first.data, np.ndarray) and first.data.dtype == np.uint64
    assert first.data.tolist() == [1, 2, 3, 4] and first.elements_remaining == 6
    assert fifo.read(6, 0).data.tolist() == [5, 6, 7, 8, 9, 10]
    assert fifo.read(0, 0).elements_remaining == 0


def test_list_data_like_nifpga() -> None:
    b = _Board(list_data=True)
    b.pending = np.array([7, 8], np.uint64)
    data = b.fifos[DMA_FIFO_NAME].read(2, 0).data
    assert data == [7, 8] and all(type(x) is int for x in data)


def test_a_read_that_cannot_be_served_times_out_like_nifpga() -> None:
    b = _Board(live=False)
    fifo = b.fifos[DMA_FIFO_NAME]
    t0 = time.monotonic()
    with pytest.raises(status.FifoTimeoutError) as info:
        fifo.read(5, 1000)                      # nothing can come while waiting: at once
    assert info.value.get_code() == -50400 and time.monotonic() - t0 < 0.5
    live = _Board(live=True, per_read=1)
    live.pending = np.arange(3, dtype=np.uint64)
    assert live.fifos[DMA_FIFO_NAME].read(3, 1000).data.tolist() == [0, 1, 2]
    assert live.produced >= 3                   # it waited for the words to arrive
    with pytest.raises(status.FifoTimeoutError):
        live.fifos[DMA_FIFO_NAME].read(1, 20)


def test_configure_start_stop() -> None:
    b = _Board()
    fifo = b.words_fifo
    assert fifo.configure(4096) == 4096 and fifo.buffer_size == 4096
    with pytest.raises(status.InvalidParameterError):
        fifo.configure(0)
    fifo.start()
    with pytest.raises(status.OperationNotSupportedWhileStartedError):
        fifo.configure(10)
    fifo.stop()
    fifo.read(0, 0)                             # a read starts a stopped FIFO
    assert fifo.started
    b.pending = np.arange(10, dtype=np.uint64)
    fifo.read(4, 0)
    assert fifo.buffered == 6 and fifo.room == 4096 - 6
    fifo.clear()
    assert fifo.read(0, 0).elements_remaining == 0


def test_a_closed_session_refuses_every_call() -> None:
    with _Board() as b:
        fifo = b.fifos[DMA_FIFO_NAME]
    assert b.closed
    with pytest.raises(status.InvalidSessionError):
        fifo.read(0, 0)
    with pytest.raises(status.InvalidSessionError):
        fifo.start()


def test_only_a_board_with_rig_signature_and_truth_is_an_emulated_board() -> None:
    b = _Board()
    assert not isinstance(b, EmulatedBoard)
    b.rig = object()
    b.bitfile_signature = "ABC"
    assert not isinstance(b, EmulatedBoard)
    b.truth = None
    assert isinstance(b, EmulatedBoard)

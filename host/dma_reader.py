"""The board thread of an acquisition (:class:`DmaReader`): while streaming it is the board's
one owner. It reads the DMA FIFO and hands the chunks, read timeouts, the emulator's ground truth
and the end of the stream to the acquisition thread through a bounded queue; when the queue is
full it waits, the board's buffer fills, and the core reports what it had to drop in-band
(overflow records), so nothing is ever lost silently on the host side. On request it disarms
the core and drains its FIFO.
"""

from __future__ import annotations

import queue
import threading
import time
from typing import Any

import numpy as np

from orbitrig.host.acquire_tuning import Tuning
from orbitrig.host.errors import AcquisitionError
from orbitrig.host.rio import BoardSession

#: what the queue carries, by its first element: ("words", uint64 words, words left in the
#: host buffer, wall time), ("timeout", wall), ("truth", samples, wall), ("end", reason, wall),
#: ("error", exception, wall)
QueueItem = tuple[Any, ...]


class DmaReader(threading.Thread):
    """Owns the board while streaming: reads the DMA FIFO, disarms on request, drains."""

    def __init__(self, board: BoardSession, fifo: Any, out: queue.Queue[QueueItem], tuning: Tuning,
                 timeout_error: type[BaseException]) -> None:
        super().__init__(name="orbitrig-dma-reader", daemon=True)
        self.board, self.fifo, self.out, self.t = board, fifo, out, tuning
        self.timeout_error = timeout_error
        self.stop_request = threading.Event()
        self.abort = threading.Event()
        # the emulator's ground truth is read here too: the board has one owner while streaming
        self.truth = board.truth
        self._next_truth = 0.0
        self.cpu_s = 0.0

    def _put(self, item: QueueItem) -> bool:
        while not self.abort.is_set():
            try:
                self.out.put(item, timeout=0.1)
                return True
            except queue.Full:
                continue
        return False

    def run(self) -> None:
        try:
            self._loop()
        except BaseException as exc:  # noqa: BLE001 - hand every failure to the recorder
            self._put(("error", exc, time.time()))
        finally:
            self.cpu_s = time.thread_time()

    def _loop(self) -> None:
        t, fifo = self.t, self.fifo
        disarmed = False
        natural = False
        empty_checks = 0
        deadline = 0.0
        last_data = time.monotonic()
        while not self.abort.is_set():
            now = time.monotonic()
            if self.truth is not None and now >= self._next_truth:
                self._next_truth = now + t.flush_interval_s
                if not self._put(("truth", self.truth.drain(), time.time())):
                    return
            if self.stop_request.is_set() and not disarmed:
                self.board.write("Arm", 0)
                disarmed, deadline = True, now + t.drain_timeout_s
            try:
                rem = int(fifo.read(0, 0).elements_remaining)
                rv = fifo.read(min(rem, t.max_chunk_words), 0) if rem else None
            except self.timeout_error:
                # the driver failed a read of data it had announced: a transient DMA fault,
                # recorded as a read timeout (the data stays in the buffer for the next read)
                if not self._timed_out(last_data):
                    return
                time.sleep(t.poll_interval_s)
                continue
            if rv is not None:
                data = _as_words(rv.data)
                if not self._put(("words", data, int(rv.elements_remaining), time.time())):
                    return
                last_data = now
                empty_checks = 0
                if data.size < t.max_chunk_words // 4:
                    time.sleep(t.poll_interval_s)
                continue
            if disarmed:
                # done once the core's FIFO and the DMA buffer are both empty, twice in a row
                empty_checks = empty_checks + 1 if self.board.read("FifoLevel") == 0 else 0
                if empty_checks >= 2:
                    if self.truth is not None:
                        self._put(("truth", self.truth.drain(), time.time()))
                    self._put(("end", "source_end" if natural else "stopped", time.time()))
                    return
                if now > deadline:
                    self._put(("end", "drain_timeout", time.time()))
                    return
                time.sleep(t.poll_interval_s)
                continue
            if not self.board.read("Armed"):
                # the core disarmed by itself (the end of an emulated scenario)
                disarmed, natural, deadline = True, True, now + t.drain_timeout_s
                continue
            try:
                rv = fifo.read(1, t.read_timeout_ms)
            except self.timeout_error:
                if not self._timed_out(last_data):
                    return
                continue
            data = _as_words(rv.data)
            last_data = time.monotonic()
            if not self._put(("words", data, int(rv.elements_remaining), time.time())):
                return

    def _timed_out(self, last_data: float) -> bool:
        """Record a read timeout; False when the loop must end (the queue is closed, or no data
        came for the stall timeout since ``last_data``, monotonic s: then the error is queued)."""
        if not self._put(("timeout", time.time())):
            return False
        if time.monotonic() - last_data > self.t.stall_timeout_s:
            self._put(("error", *self._stalled()))
            return False
        return True

    def _stalled(self) -> QueueItem:
        return (AcquisitionError(
            f"{self.board.resource}: no words for {self.t.stall_timeout_s:g} s while armed: "
            "is the FPGA VI running and the DMA FIFO started?"), time.time())


def _as_words(data: Any) -> np.ndarray:
    """DMA data as uint64 words: a uint64 array from the emulator and from a real board's
    :class:`~orbitrig.host.rio.NumpyWordFifo`; a list of ints from a bare nifpga FIFO."""
    if isinstance(data, np.ndarray):
        return np.ascontiguousarray(data, dtype=np.uint64).reshape(-1)
    return np.array(data, dtype=np.uint64).reshape(-1)


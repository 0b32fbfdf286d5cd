"""Acquisition: configure the capture core from the rig file, stream, decode, record, stop.

Two threads while streaming: the board thread (:class:`~orbitrig.host.dma_reader.DmaReader`)
reads the DMA FIFO and hands the chunks over through a bounded queue; the acquisition thread
(:func:`acquire`'s loop) passes them to a :class:`~orbitrig.host.stream_recorder.StreamRecorder`,
which writes the raw words and the decoded views and turns every anomaly into an event, shows
the live status and flushes the file at least every ``flush_interval_s``
(:class:`~orbitrig.host.acquire_tuning.Tuning` holds the knobs). Memory stays bounded by the
queue and one flush interval of data. This module holds the run itself: configuring the core,
the hooks beside it (:class:`AcquisitionHook`), the loop, the stop and the final
:class:`AcquisitionSummary`.

Stops: on the duration (capture time, from the word stream), on Ctrl-C / SIGINT / SIGTERM or a
``stop_event`` (clean: the core is disarmed, its FIFO drained, the file completed), when the
source ends by itself (an emulated scenario's end), or on a fatal error (the error is recorded in
the file, the file is closed, :class:`AcquisitionError` is raised).
"""
from __future__ import annotations

import json
import queue
import signal
import socket
import threading
import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from orbitrig.fpga import words as W
from orbitrig.fpga.errors import RegisterError
from orbitrig.fpga.registers import DMA_FIFO_NAME, register_map
from orbitrig.fpga.rig import Rig
from orbitrig.host.acquire_tuning import Tuning
from orbitrig.host.dma_reader import DmaReader, QueueItem
from orbitrig.host.errors import AcquisitionError, HostError, RecordingError
from orbitrig.host.recording_format import event_row
from orbitrig.host.recording_writer import RecordingWriter
from orbitrig.host.rio import BoardSession, check_rig_fits, open_session
from orbitrig.host.status import QuietStatus, StatusDisplay
from orbitrig.host.stream_recorder import StreamRecorder

__all__ = ["AcquisitionHook", "AcquisitionSummary", "Tuning", "acquire", "configure",
           "core_settings", "record"]


@dataclass
class AcquisitionSummary:
    """What an acquisition did (also what ``orbitrig acquire --json`` prints)."""

    path: str
    resource: str
    stop_reason: str
    duration_s: float
    wall_s: float
    words: int
    invalid_words: int
    edges: dict[str, int]
    analog: dict[str, int]
    overflow_events: int
    dropped_events: int
    events: dict[str, int]
    words_per_s: float
    host_fifo_depth: int
    max_fifo_fill: float
    cpu_s: dict[str, float] = field(default_factory=dict)   # thread CPU: board reader, recorder
    error: str | None = None
    unwritten_words: int = 0     # words read but not written (the disk was full)
    warnings: list[str] = field(default_factory=list)

    def to_dict(self) -> dict[str, Any]:
        """Plain data (JSON-ready)."""
        return asdict(self)


@dataclass
class AcquisitionHook:
    """Something that runs beside an acquisition (rig drive telemetry, iC-MQ read-back).

    ``on_start(writer, board)`` is called after the recording is created and before the core is
    armed; ``on_stop(writer, board)`` after streaming ended, before the file is closed. Between
    the two, the hook may call ``writer.append_drive(...)`` / ``writer.set_sensor_config(...)``
    from its own thread. Subclass it or pass any object with these methods."""

    def on_start(self, writer: RecordingWriter, board: BoardSession) -> None:
        """Before arm."""

    def on_stop(self, writer: RecordingWriter, board: BoardSession) -> None:
        """After the stream ended."""


# --- configuring the core ----------------------------------------------------------------
def core_settings(rig: Rig) -> dict[str, int]:
    """The register values the rig file asks for, checked against the register map."""
    regs = register_map()
    out = {}
    for name, value in rig.core_registers().items():
        try:
            out[name] = regs[name].check(value)
        except RegisterError as exc:  # a rig value that does not fit its register
            raise AcquisitionError(f"{rig.source}: {exc}") from None
    return out


def configure(board: BoardSession, rig: Rig) -> dict[str, int]:
    """Write the rig's configuration registers (disarming first if a previous run left the core
    armed). Returns what was written."""
    check_rig_fits(board.firmware, rig, board.resource)
    settings = core_settings(rig)
    if board.read("Armed"):
        board.write("Arm", 0)
    for name, value in settings.items():
        board.write(name, value)
    return settings


# --- the acquisition ---------------------------------------------------------------------
class _Signals:
    """SIGINT/SIGTERM → a clean stop; a second one → KeyboardInterrupt (hard stop)."""

    def __init__(self, stop: threading.Event, enabled: bool) -> None:
        self.stop = stop
        self.enabled = enabled and threading.current_thread() is threading.main_thread()
        self.saved: dict[int, Any] = {}
        self.reason = ""

    def _handler(self, signum: int, frame: Any) -> None:
        if self.stop.is_set():
            raise KeyboardInterrupt
        self.reason = "interrupted" if signum == signal.SIGINT else "terminated"
        self.stop.set()

    def __enter__(self) -> _Signals:
        if self.enabled:
            for s in (signal.SIGINT, signal.SIGTERM):
                self.saved[s] = signal.signal(s, self._handler)
        return self

    def __exit__(self, *exc: object) -> None:
        for s, h in self.saved.items():
            signal.signal(s, h)


def acquire(board: BoardSession, output: str | Path, *, rig: Rig | None = None,
            duration_s: float | None = None, quiet: bool = False, overwrite: bool = False,
            note: str = "", compression: str | None = None,
            stop_event: threading.Event | None = None, hooks: Sequence[Any] = (),
            handle_signals: bool = True, tuning: Tuning | None = None,
            status: QuietStatus | None = None) -> AcquisitionSummary:
    """Record from an open board into ``output`` (HDF5) and return what happened.

    ``rig``: the rig file (default: the emulator's ``board.rig``); ``duration_s``: capture
    seconds (None: until the source ends, ``stop_event`` is set or Ctrl-C); ``quiet``: no live
    status; ``hooks``: :class:`AcquisitionHook`-like objects. Raises :class:`AcquisitionError`
    after recording a fatal error in the file (and closing it).
    """
    t = tuning or Tuning()
    rig = rig if rig is not None else board.rig
    if rig is None:
        raise AcquisitionError(f"{board.resource}: no rig file: pass --rig RIG.toml")
    if duration_s is not None and not duration_s > 0:
        raise AcquisitionError(f"duration {duration_s} s: give a positive number of seconds")
    from nifpga.status import FifoTimeoutError  # no NI driver needed for the status classes

    if Path(output).exists() and not overwrite:
        raise RecordingError(f"{output}: file exists; choose another name or overwrite it "
                             "explicitly (--force)")
    settings = configure(board, rig)
    fifo = board.fifos[DMA_FIFO_NAME]
    fifo.stop()
    depth = int(fifo.configure(rig.capture.host_fifo_depth) or rig.capture.host_fifo_depth)
    fifo.start()
    board.ensure_running()          # a real board opened with no_run runs once configured
    try:
        preload = board.read("TimestampPreload")
    except KeyError:
        preload = 0
    start_tick = int(preload) & W.TIMESTAMP_MASK
    fw = board.firmware
    attrs = {"registers": json.dumps(settings, sort_keys=True), "host_fifo_depth": depth,
             "requested_duration_s": -1.0 if duration_s is None else float(duration_s),
             "note": note, "host": socket.gethostname()}
    writer = RecordingWriter(output, rig, source=board.resource, start_tick=start_tick,
                             clock_hz=fw.clock_hz, firmware=fw.as_attrs(), truth=board.truth,
                             attrs=attrs, overwrite=overwrite, compression=compression)
    display = status or (QuietStatus() if quiet else StatusDisplay(board.resource, str(output)))
    rec = StreamRecorder(rig, writer, clock_hz=fw.clock_hz, start_tick=start_tick,
                         heartbeat_ticks=settings["HeartbeatPeriodTicks"], tuning=t,
                         status=display, host_fifo_depth=depth)
    stop = stop_event or threading.Event()
    q: queue.Queue[QueueItem] = queue.Queue(maxsize=t.queue_chunks)
    reader = DmaReader(board, fifo, q, t, FifoTimeoutError)
    started: list[Any] = []
    reason, error = "stopped", None
    wall0 = time.monotonic()
    try:
        with _Signals(stop, handle_signals) as sig, display:
            for h in hooks:
                if hasattr(h, "on_start"):
                    h.on_start(writer, board)
                started.append(h)
            board.write("Arm", 1)
            rec.add_events(event_row("start", tick_start=start_tick, tick_end=start_tick,
                                  message=f"armed {board.resource}"))
            reader.start()
            cpu0 = time.thread_time()
            reason, error = _stream(board, q, reader, rec, writer, display, stop, sig,
                                    duration_s, t)
            rec.cpu_s = time.thread_time() - cpu0
    except KeyboardInterrupt:
        reason = "interrupted"
        reader.abort.set()
        _disarm(board)
    except BaseException as exc:  # noqa: BLE001 - recorded in the file, re-raised below
        reader.abort.set()
        _disarm(board)
        error = exc if isinstance(exc, HostError) else AcquisitionError(
            f"{board.resource}: {type(exc).__name__}: {exc}")
        reason = "error"
    finally:
        reader.abort.set()
        if reader.is_alive():
            reader.join(timeout=5.0)
    summary = _finish(board, fifo, rec, writer, started, reason, error, duration_s, wall0)
    summary.warnings = list(display.warnings)
    summary.cpu_s = {"reader": round(reader.cpu_s, 3), "recorder": round(rec.cpu_s, 3)}
    if summary.error is not None:
        raise AcquisitionError(summary.error) from None
    return summary


def _disarm(board: BoardSession) -> None:
    try:
        board.write("Arm", 0)
    except Exception:  # noqa: BLE001 - best effort on the way out of a failure
        pass


def _stream(board: BoardSession, q: queue.Queue[QueueItem], reader: DmaReader, rec: StreamRecorder,
            writer: RecordingWriter, display: QuietStatus, stop: threading.Event,
            sig: _Signals, duration_s: float | None,
            t: Tuning) -> tuple[str, BaseException | None]:
    """The acquisition thread's loop; returns (stop reason, fatal error or None)."""
    reason = ""
    next_flush = time.monotonic() + t.flush_interval_s
    next_status = 0.0
    while True:
        try:
            item = q.get(timeout=0.05)
        except queue.Empty:
            item = None
        if item is not None:
            kind = item[0]
            if kind == "words":
                rec.feed(item[1], item[3])
                rec.fifo_level(item[2], item[3])
            elif kind == "timeout":
                rec.timeout(item[1])
            elif kind == "truth":
                writer.append_truth(item[1])
            elif kind == "end":
                rec.finish(item[2])
                display.update(rec.live_status(duration_s))
                return (reason or item[1]), None
            elif kind == "error":
                rec.finish(item[2])
                display.update(rec.live_status(duration_s))
                exc = item[1]
                return "error", (exc if isinstance(exc, HostError) else AcquisitionError(
                    f"{board.resource}: reading the DMA FIFO failed "
                    f"({type(exc).__name__}: {exc})"))
        if not reader.stop_request.is_set():
            if stop.is_set():
                reason = sig.reason or "stop_requested"
            elif duration_s is not None and rec.elapsed_s >= duration_s:
                reason = "duration"
            if reason:
                reader.stop_request.set()
        now = time.monotonic()
        if now >= next_flush:
            writer.flush()
            next_flush = now + t.flush_interval_s
        if now >= next_status:
            fig = rec.live_status(duration_s)
            fig.stopping = reason
            display.update(fig)
            next_status = now + t.status_interval_s
        if not reader.is_alive() and q.empty():
            return (reason or "stopped"), AcquisitionError(
                f"{board.resource}: the DMA reader ended without an end-of-stream mark")


def _finish(board: BoardSession, fifo: Any, rec: StreamRecorder, writer: RecordingWriter,
            hooks: list[Any], reason: str, error: BaseException | None,
            duration_s: float | None, wall0: float) -> AcquisitionSummary:
    """Stop the FIFO, cross-check the drop counter, run the hooks' stop, close the file."""
    wall = time.time()
    problems = []
    try:
        fifo.stop()
    except Exception as exc:  # noqa: BLE001
        problems.append(f"stopping the DMA FIFO failed ({exc})")
    try:
        reg = board.read("DroppedEvents")
        if reg != rec.dropped and not (reg == 0xFFFFFFFF and rec.dropped >= reg):
            rec.add_events(event_row("dropped_mismatch", count=reg, tick_end=rec.now_tick,
                                  wall_time=wall,
                                  message=f"DroppedEvents register {reg} but the overflow records "
                                          f"sum to {rec.dropped}"))
            rec.warn("dropped", f"DroppedEvents register says {reg} dropped, the stream "
                                f"reported {rec.dropped}")
    except Exception as exc:  # noqa: BLE001 - the board may be gone after a fatal error
        problems.append(f"reading DroppedEvents failed ({exc})")
    for h in hooks:
        if hasattr(h, "on_stop"):
            try:
                h.on_stop(writer, board)
            except Exception as exc:  # noqa: BLE001 - a hook must not lose the recording
                problems.append(f"hook {type(h).__name__}.on_stop failed ({exc})")
    if board.truth is not None:
        try:
            writer.append_truth(board.truth.drain())
        except Exception as exc:  # noqa: BLE001
            problems.append(f"reading the emulator's truth failed ({exc})")
    for p in problems:
        rec.warn("finish", p)
    try:
        writer.flush()       # the last data: a full disk must be reported, not swallowed
    except RecordingError as exc:
        if error is None:
            error, reason = exc, "error"
    msg = str(error) if error is not None else ""
    if error is not None:
        rec.add_events(event_row("error", tick_start=rec.now_tick, wall_time=wall, message=msg))
    rec.add_events(event_row("stop", tick_start=rec.now_tick, wall_time=wall,
                          message=reason + (f": {msg}" if msg else "")))
    wall_s = time.monotonic() - wall0
    summary = AcquisitionSummary(
        path=str(writer.path), resource=board.resource, stop_reason=reason,
        duration_s=rec.secs(rec.last_tick), wall_s=wall_s, words=rec.words,
        invalid_words=rec.invalid,
        edges=dict(rec.edges), analog=dict(rec.samples), overflow_events=rec.overflows,
        dropped_events=rec.dropped, events=dict(rec.events),
        words_per_s=rec.words / wall_s if wall_s > 0 else 0.0, host_fifo_depth=rec.depth,
        max_fifo_fill=rec.max_fill, error=msg or None)
    final: dict[str, Any] = {"duration_s": rec.secs(rec.last_tick), "invalid_words": rec.invalid,
             "overflow_events": rec.overflows, "dropped_events": rec.dropped}
    if msg:
        final["error"] = msg
    try:
        writer.close(reason, final)
    except RecordingError:
        if error is None:
            raise
    summary.unwritten_words = writer.unwritten_words
    return summary


def record(resource: str, output: str | Path, *, rig: Rig | None = None,
           bitfile: str | Path | None = None, resource_options: dict | None = None,
           **kwargs: Any) -> AcquisitionSummary:
    """Open ``resource``, acquire into ``output`` (keywords of :func:`acquire`), close."""
    with open_session(resource, bitfile, rig=rig, **(resource_options or {})) as board:
        return acquire(board, output, rig=rig, **kwargs)

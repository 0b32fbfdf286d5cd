"""Acquisition: configure the capture core from the rig file, stream, decode, record, stop.

One thread owns the board while streaming (:class:`_Reader`): it reads the DMA FIFO and hands
the chunks to the acquisition thread through a bounded queue; when the queue is full it waits,
the board's buffer fills, and the core reports what it had to drop in-band (overflow records),
so nothing is ever lost silently on the host side. The acquisition thread appends the raw words
to the recording, decodes them incrementally with ``orbitrig.fpga.words.StreamDecoder`` (the one codec),
turns every anomaly into an event, shows the live status and flushes the file at least every
``flush_interval_s``. Memory stays bounded by the queue and one flush interval of data.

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
from collections import deque
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from orbitrig.fpga import words as W
from orbitrig.fpga.errors import RegisterError
from orbitrig.fpga.registers import DMA_FIFO_NAME, register_map
from orbitrig.fpga.rig import Rig
from orbitrig.host.edge_checks import EdgeTiming
from orbitrig.host.errors import AcquisitionError, HostError, RecordingError
from orbitrig.host.recording import RecordingWriter, event_row, make_events
from orbitrig.host.rio import BoardSession, check_rig_fits, open_session
from orbitrig.host.status import LiveFigures, QuietStatus, StatusDisplay


@dataclass(frozen=True)
class Tuning:
    """Knobs of the acquisition loop (defaults suit the paper's rates and an sbRIO)."""

    max_chunk_words: int = 1 << 17       # largest single DMA read
    poll_interval_s: float = 0.005       # wait after a small read, so reads batch up
    read_timeout_ms: int = 200           # a blocking read that gets nothing is a read timeout
    queue_chunks: int = 16               # reader → recorder queue bound (chunks)
    stall_timeout_s: float = 10.0        # no word at all for this long while armed: fatal
    drain_timeout_s: float = 5.0         # after disarm, give up draining after this long
    silence_s: float = 0.5               # a channel without edges this long is "silent"
    gap_factor: float = 8.0              # an edge interval this many typical ones: a dropout
    glitch_fraction: float = 1 / 16      # an edge interval shorter than this share of the
    glitch_max_s: float = 2e-6           # typical one and than this: a glitch pulse
    fifo_warn_fill: float = 0.8          # host buffer fill that raises fifo_near_full
    flush_interval_s: float = 0.25       # the recording is flushed at least this often
    status_interval_s: float = 0.25      # live status refresh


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


# --- the board thread --------------------------------------------------------------------
class _Reader(threading.Thread):
    """Owns the board while streaming: reads the DMA FIFO, disarms on request, drains."""

    def __init__(self, board: BoardSession, fifo: Any, out: queue.Queue, tuning: Tuning,
                 timeout_error: type) -> None:
        super().__init__(name="orbitrig-dma-reader", daemon=True)
        self.board, self.fifo, self.out, self.t = board, fifo, out, tuning
        self.timeout_error = timeout_error
        self.stop_request = threading.Event()
        self.abort = threading.Event()
        # the emulator's ground truth is read here too: the board has one owner while streaming
        self.truth = board.truth
        self._next_truth = 0.0
        self.cpu_s = 0.0

    def _put(self, item: tuple) -> bool:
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
                if not self._put(("timeout", time.time())):
                    return
                if time.monotonic() - last_data > t.stall_timeout_s:
                    self._put(("error", *self._stalled()))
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
                if not self._put(("timeout", time.time())):
                    return
                if time.monotonic() - last_data > t.stall_timeout_s:
                    self._put(("error", *self._stalled()))
                    return
                continue
            data = _as_words(rv.data)
            last_data = time.monotonic()
            if not self._put(("words", data, int(rv.elements_remaining), time.time())):
                return

    def _stalled(self) -> tuple:
        return (AcquisitionError(
            f"{self.board.resource}: no words for {self.t.stall_timeout_s:g} s while armed: "
            "is the FPGA VI running and the DMA FIFO started?"), time.time())


def _as_words(data: Any) -> np.ndarray:
    """DMA data as uint64 words: numpy from the emulator, a list of ints from nifpga."""
    if isinstance(data, np.ndarray):
        return np.ascontiguousarray(data, dtype=np.uint64).reshape(-1)
    return np.array(data, dtype=np.uint64).reshape(-1)


# --- turning the stream into a recording -------------------------------------------------
_EVENT_OF_ANOMALY = np.array([k.encode() for k in W.ANOMALY_KINDS], dtype="S24")
_WARN_EVERY_S = 1.0


class StreamRecorder:
    """Decodes chunks, writes them and their events, and keeps the live figures."""

    def __init__(self, rig: Rig, writer: RecordingWriter, *, clock_hz: float, start_tick: int,
                 heartbeat_ticks: int, tuning: Tuning, status: QuietStatus,
                 host_fifo_depth: int) -> None:
        self.rig, self.writer, self.t, self.status = rig, writer, tuning, status
        self.clock = float(clock_hz)
        self.start_tick = int(start_tick)
        self.decoder = W.StreamDecoder(heartbeat_ticks)
        self.sensor_of = {s.channel: s.name for s in rig.sensors}
        self.probe_of = {p.channel: p.name for p in rig.probes}
        self.epr = {s.name: rig.edges_per_rev(s) for s in rig.sensors}
        self.depth = max(int(host_fifo_depth), 1)
        self.silence = int(round(tuning.silence_s * self.clock))
        self.now_tick = self.start_tick      # capture time now: the last heartbeat's tick
        self.last_tick = self.start_tick     # the latest timestamp of any kind (for the summary)
        self.heartbeats = heartbeat_ticks > 0
        self.words = 0
        self.invalid = 0
        self.overflows = 0
        self.dropped = 0
        self.edges = {s.name: 0 for s in rig.sensors}
        self.samples = {p.name: 0 for p in rig.probes}
        self.events: dict[str, int] = {}
        self.last_edge: dict[str, int | None] = {s.name: None for s in rig.sensors}
        self.silent = {s.name: False for s in rig.sensors}
        self.timing = EdgeTiming(rig, self.clock, self.start_tick, gap_factor=tuning.gap_factor,
                                 glitch_fraction=tuning.glitch_fraction,
                                 glitch_max_s=tuning.glitch_max_s)
        self.headers = 0
        self.fifo_words = 0
        self.max_fill = 0.0
        self.fifo_high = False
        self.timeouts = 0
        self.cpu_s = 0.0
        self._timeout_run = 0
        self._timeout_tick = -1
        self._warned: dict[str, tuple[float, int]] = {}
        self._history: deque = deque(maxlen=64)
        self._t0 = time.monotonic()

    # -- events -----------------------------------------------------------------------------
    def _record(self, ev: np.ndarray) -> None:
        if ev.size:
            self.writer.append_events(ev)
            kinds, counts = np.unique(ev["kind"], return_counts=True)
            for k, c in zip(kinds, counts):
                name = k.decode()
                self.events[name] = self.events.get(name, 0) + int(c)

    def warn(self, kind: str, message: str) -> None:
        """Show a warning, at most one per kind per second (the rest are counted)."""
        now = time.monotonic()
        last, held = self._warned.get(kind, (-1e9, 0))
        if now - last < _WARN_EVERY_S:
            self._warned[kind] = (last, held + 1)
            return
        extra = f" (+{held} more)" if held else ""
        self._warned[kind] = (now, 0)
        self.status.warn(message + extra)

    def secs(self, tick: int) -> float:
        """Seconds since arm."""
        return (int(tick) - self.start_tick) / self.clock

    # -- chunks -----------------------------------------------------------------------------
    def feed(self, words: np.ndarray, wall: float) -> None:
        """Record one chunk of DMA words."""
        self.writer.append_words(words)
        pos0 = self.words
        self.words += int(words.size)
        self._decoded(self.decoder.feed(words), wall, pos0)

    def finish(self, wall: float) -> None:
        """Flush the decoder (an overflow record left pending at the end) and open runs."""
        last = self.decoder.finish()
        if last is not None:
            self._decoded(last, wall, self.words)
        self._close_timeouts(wall)

    def _decoded(self, dec: W.Decoded, wall: float, pos0: int) -> None:
        an = dec.anomalies
        jump_pos = an.pos[an.kind == W.ANOMALY_CODES["time_jump"]] if len(an) else ()
        hb = dec.heartbeats
        # capture time follows the heartbeats (one corrupted edge word must not end a run
        # early); a core configured without periodic heartbeats is followed by its data
        if len(hb):
            ok = ~np.isin(hb.pos, jump_pos) if len(jump_pos) else slice(None)
            ticks = hb.tick[ok]
            if ticks.size:
                self.now_tick = max(self.now_tick, int(ticks[-1]))
        data_last = self.now_tick
        for ch, e in dec.edges.items():
            if not len(e):
                continue
            name = self.sensor_of.get(ch)
            if name is None:
                self._unexpected("edge", ch, len(e), e.tick, wall)
                continue
            self.writer.append_edges(name, e.tick, e.level, e.seq)
            self.edges[name] += len(e)
            data_last = max(data_last, int(e.tick[-1]))
        for ch, a in dec.analog.items():
            if not len(a):
                continue
            name = self.probe_of.get(ch)
            if name is None:
                self._unexpected("analog", ch, len(a), a.tick, wall)
                continue
            self.writer.append_analog(name, a.tick, a.code)
            self.samples[name] += len(a)
            data_last = max(data_last, int(a.tick[-1]))
        self.last_tick = max(self.last_tick, data_last)
        if not self.heartbeats:
            self.now_tick = self.last_tick
        if len(dec.overflows):
            self._overflows(dec.overflows, wall)
        if len(an):
            self._anomalies(an, wall)
        if dec.n_invalid:
            self._invalid(dec, wall, pos0)
        if len(dec.headers):
            self._headers(dec.headers, wall)
        for f in self.timing.feed(dec.edges, self.now_tick if self.heartbeats else None):
            self._record(event_row(f.kind, channel=f.channel, tick_start=f.tick_start,
                                   tick_end=f.tick_end, count=f.count, wall_time=wall,
                                   message=f.message))
            self.warn(f"{f.kind}:{f.channel}", f.message)
        self._silence(dec, wall)
        if self._timeout_run and dec.n_words:
            self._close_timeouts(wall)

    def _overflows(self, ov: W.Table, wall: float) -> None:
        ev = make_events(len(ov))
        ev["kind"] = b"overflow"
        ev["pos"] = ov.pos
        ev["tick_start"] = ov.first_tick
        ev["tick_end"] = ov.end_tick
        ev["count"] = ov.count
        ev["wall_time"] = wall
        ev["message"] = [f"core dropped {c} events from t = {self.secs(a):.6f} s to "
                         f"{self.secs(b):.6f} s".encode()
                         for c, a, b in zip(ov.count[:64], ov.first_tick[:64], ov.end_tick[:64])] \
            + [b"core dropped events"] * max(0, len(ov) - 64)
        self._record(ev)
        n, d = len(ov), int(ov.count.sum())
        self.overflows += n
        self.dropped += d
        self.warn("overflow", f"overflow: the core dropped {d} events "
                              f"({n} record{'s' if n > 1 else ''}) near t = "
                              f"{self.secs(int(ov.first_tick[0])):.3f} s")

    def _anomalies(self, an: W.Table, wall: float) -> None:
        ev = make_events(len(an))
        ev["kind"] = _EVENT_OF_ANOMALY[an.kind.astype(np.int64)]
        ev["channel"] = an.channel
        ev["pos"] = an.pos
        ev["tick_start"] = an.tick_start
        ev["tick_end"] = an.tick_end
        ev["count"] = an.count
        ev["wall_time"] = wall
        self._record(ev)
        for code in np.unique(an.kind):
            sel = an.kind == code
            kind = W.ANOMALY_KINDS[int(code)]
            chans = [int(c) for c in np.unique(an.channel[sel]) if c >= 0]
            names = {"analog_backwards": self.probe_of}.get(kind, self.sensor_of)
            who = (" on " + ", ".join(names.get(c, f"channel {c}") for c in chans)) if chans \
                else ""
            n = int(sel.sum())
            cnt = int(an.count[sel].sum())
            what = {"missing_edges": f"{cnt} missing edges (sequence jumps)",
                    "edge_backwards": "edge timestamps going backwards",
                    "analog_backwards": "analog timestamps going backwards",
                    "stall": "heartbeats late (capture stalled)",
                    "time_jump": "timestamp jump",
                    "no_anchor": "timestamped words before the first heartbeat",
                    "overflow_unanchored": "overflow record without its heartbeat"}.get(kind, kind)
            self.warn(kind, f"{what}{who} ({n}×) near t = "
                            f"{self.secs(int(an.tick_start[sel][0])):.3f} s")

    def _invalid(self, dec: W.Decoded, wall: float, pos0: int) -> None:
        n = dec.n_invalid
        first = int(dec.invalid[0])
        self.invalid += n
        ev = event_row("invalid_words", pos=first, tick_start=self.now_tick,
                       tick_end=self.now_tick, count=n, wall_time=wall,
                       message=f"{n} invalid words, the first at word {first}")
        self._record(ev)
        self.warn("invalid_words", f"{n} invalid words (first at word {first})")

    def _headers(self, hd: W.Table, wall: float) -> None:
        for i in range(len(hd)):
            self.headers += 1
            if self.headers == 1:
                continue
            self._record(event_row("header", pos=int(hd.pos[i]), tick_start=self.now_tick,
                                   wall_time=wall, message="HEADER word in mid-stream: the core "
                                   "was re-armed"))
            self.warn("header", "the core was re-armed mid-stream (second HEADER word)")

    def _unexpected(self, what: str, ch: int, n: int, ticks: np.ndarray, wall: float) -> None:
        self._record(event_row("unexpected_channel", channel=ch, count=n,
                               tick_start=int(ticks[0]), tick_end=int(ticks[-1]), wall_time=wall,
                               message=f"{n} {what} words on channel {ch}, which the rig file "
                                       "does not name (kept in /raw/words only)"))
        self.warn("unexpected_channel", f"{what} words on channel {ch}: not in the rig file")

    def _silence(self, dec: W.Decoded, wall: float) -> None:
        limit = self.silence
        rows = []
        for ch, name in self.sensor_of.items():
            ticks = self.timing.kept.get(ch)     # edges in time order (damaged words left out)
            prev = self.last_edge[name]
            ref = self.start_tick if prev is None else prev
            if ticks is not None and ticks.size:
                d = np.diff(ticks, prepend=ref)
                for i in np.flatnonzero(d > limit)[:16]:
                    a = int(ref if i == 0 else ticks[i - 1])
                    b = int(ticks[i])
                    if not self.silent[name]:
                        rows.append(("channel_silent", ch, a, a + limit,
                                     f"{name}: no edges for {self.t.silence_s:g} s after "
                                     f"t = {self.secs(a):.3f} s"))
                    rows.append(("channel_resumed", ch, a, b,
                                 f"{name}: edges again at t = {self.secs(b):.3f} s after "
                                 f"{(b - a) / self.clock:.3f} s of silence"))
                    self.silent[name] = False
                self.last_edge[name] = int(ticks[-1])
            elif not self.silent[name] and self.now_tick - ref > limit:
                self.silent[name] = True
                rows.append(("channel_silent", ch, ref, self.now_tick,
                             f"{name}: no edges since t = {self.secs(ref):.3f} s"))
        for kind, ch, a, b, msg in rows:
            self._record(event_row(kind, channel=ch, tick_start=a, tick_end=b, wall_time=wall,
                                   message=msg))
            if kind == "channel_silent":
                others = [n for n in self.sensor_of.values() if not self.silent[n]]
                hint = " (shaft stopped?)" if not others else ""
                self.warn(f"silent:{ch}", msg + hint)

    # -- board-side conditions --------------------------------------------------------------
    def fifo_level(self, remaining: int, wall: float) -> None:
        """The host buffer's fill after a read."""
        self.fifo_words = remaining
        fill = remaining / self.depth
        self.max_fill = max(self.max_fill, fill)
        if not self.fifo_high and fill >= self.t.fifo_warn_fill:
            self.fifo_high = True
            self._record(event_row("fifo_near_full", tick_start=self.now_tick, count=remaining,
                                   wall_time=wall,
                                   message=f"host DMA buffer {100 * fill:.0f}% full "
                                           f"({remaining} of {self.depth} words)"))
            self.warn("fifo", f"host DMA buffer {100 * fill:.0f}% full: the host is not keeping up")
        elif self.fifo_high and fill < self.t.fifo_warn_fill / 2:
            self.fifo_high = False

    def timeout(self, wall: float) -> None:
        """One DMA read timed out."""
        self.timeouts += 1
        if self._timeout_run == 0:
            self._timeout_tick = self.now_tick
            self.warn("read_timeout", "DMA read timed out (nifpga FifoTimeoutError); "
                                      "retrying")
        self._timeout_run += 1

    def _close_timeouts(self, wall: float) -> None:
        if self._timeout_run:
            n = self._timeout_run
            self._record(event_row("read_timeout", tick_start=self._timeout_tick,
                                   tick_end=self.now_tick, count=n, wall_time=wall,
                                   message=f"{n} DMA reads timed out in a row "
                                           "(nifpga FifoTimeoutError)"))
            self._timeout_run = 0

    # -- figures ----------------------------------------------------------------------------
    @property
    def elapsed_s(self) -> float:
        """Capture time since arm (s)."""
        return self.secs(self.now_tick)

    def figures(self, duration_s: float | None) -> LiveFigures:
        """Live figures; rates over the last ~1 s."""
        now = time.monotonic()
        snap = (now, self.words, self.last_tick, dict(self.edges))
        self._history.append(snap)
        old = self._history[0]
        for h in self._history:
            if now - h[0] <= 1.0:
                break
            old = h
        dt_wall = now - old[0]
        dt_cap = (self.last_tick - old[2]) / self.clock
        wps = (self.words - old[1]) / dt_wall if dt_wall > 0 else 0.0
        eps = {k: ((v - old[3][k]) / dt_cap if dt_cap > 0 else 0.0) for k, v in self.edges.items()}
        rpm = {k: 60.0 * r / self.epr[k] for k, r in eps.items()}
        return LiveFigures(
            elapsed_s=self.elapsed_s, duration_s=duration_s, words=self.words, words_per_s=wps,
            edges_per_s=eps, rpm=rpm, fifo_fill=self.fifo_words / self.depth,
            fifo_words=self.fifo_words, overflow_events=self.overflows,
            dropped_events=self.dropped, invalid_words=self.invalid,
            read_timeouts=self.timeouts, events=sum(self.events.values()))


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
    q: queue.Queue = queue.Queue(maxsize=t.queue_chunks)
    reader = _Reader(board, fifo, q, t, FifoTimeoutError)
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
            rec._record(event_row("start", tick_start=start_tick, tick_end=start_tick,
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
    except BaseException as exc:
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


def _stream(board: BoardSession, q: queue.Queue, reader: _Reader, rec: StreamRecorder,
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
                display.update(rec.figures(duration_s))
                return (reason or item[1]), None
            elif kind == "error":
                rec.finish(item[2])
                display.update(rec.figures(duration_s))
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
            fig = rec.figures(duration_s)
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
            rec._record(event_row("dropped_mismatch", count=reg, tick_end=rec.now_tick,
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
        rec._record(event_row("error", tick_start=rec.now_tick, wall_time=wall, message=msg))
    rec._record(event_row("stop", tick_start=rec.now_tick, wall_time=wall,
                          message=reason + (f": {msg}" if msg else "")))
    wall_s = time.monotonic() - wall0
    summary = AcquisitionSummary(
        path=str(writer.path), resource=board.resource, stop_reason=reason,
        duration_s=rec.secs(rec.last_tick), wall_s=wall_s, words=rec.words, invalid_words=rec.invalid,
        edges=dict(rec.edges), analog=dict(rec.samples), overflow_events=rec.overflows,
        dropped_events=rec.dropped, events=dict(rec.events),
        words_per_s=rec.words / wall_s if wall_s > 0 else 0.0, host_fifo_depth=rec.depth,
        max_fifo_fill=rec.max_fill, error=msg or None)
    final = {"duration_s": rec.secs(rec.last_tick), "invalid_words": rec.invalid,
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

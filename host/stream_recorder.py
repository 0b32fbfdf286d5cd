"""Turning the stream into a recording (:class:`StreamRecorder`): each chunk of DMA words is
appended to the recording as read, decoded incrementally with ``orbitrig.fpga.words.StreamDecoder``
(the one codec) into the edge and analog views, and every anomaly becomes an event in
``/events`` and a rate-limited warning; the live status values of the display are kept here.
"""

from __future__ import annotations

import time
from collections import deque

import numpy as np

from orbitrig.common import ticks_to_seconds
from orbitrig.fpga import words as W
from orbitrig.fpga.rig import Rig
from orbitrig.host.acquire_tuning import Tuning
from orbitrig.host.edge_checks import EdgeTiming
from orbitrig.host.recording_format import event_row, make_events
from orbitrig.host.recording_writer import RecordingWriter
from orbitrig.host.status import LiveStatus, QuietStatus

_EVENT_OF_ANOMALY = np.array([k.encode() for k in W.ANOMALY_KINDS], dtype="S24")
_WARN_EVERY_S = 1.0


class StreamRecorder:
    """Decodes chunks, writes them and their events, and keeps the live status values."""

    def __init__(self, rig: Rig, writer: RecordingWriter, *, clock_hz: float, start_tick: int,
                 heartbeat_ticks: int, tuning: Tuning, status: QuietStatus,
                 host_fifo_depth: int) -> None:
        self.rig, self.writer, self.t, self.status = rig, writer, tuning, status
        self.clock = float(clock_hz)
        self.start_tick = int(start_tick)
        self.decoder = W.StreamDecoder(heartbeat_ticks)
        self.sensor_of = {s.channel: s.name for s in rig.sensors}
        self.probe_of = {ch: name for name, ch in rig.analog_channels}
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
        self.samples = {name: 0 for name, _ in rig.analog_channels}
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
    def add_events(self, ev: np.ndarray) -> None:
        """Write event rows and count them by kind."""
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
        return float(ticks_to_seconds(int(tick), self.start_tick, self.clock))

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
            assert e.level is not None and e.seq is not None   # the decoder gives both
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
            self.add_events(event_row(f.kind, channel=f.channel, tick_start=f.tick_start,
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
        self.add_events(ev)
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
        self.add_events(ev)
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
        self.add_events(ev)
        self.warn("invalid_words", f"{n} invalid words (first at word {first})")

    def _headers(self, hd: W.Table, wall: float) -> None:
        for i in range(len(hd)):
            self.headers += 1
            if self.headers == 1:
                continue
            self.add_events(event_row("header", pos=int(hd.pos[i]), tick_start=self.now_tick,
                                   wall_time=wall, message="HEADER word in mid-stream: the core "
                                   "was re-armed"))
            self.warn("header", "the core was re-armed mid-stream (second HEADER word)")

    def _unexpected(self, what: str, ch: int, n: int, ticks: np.ndarray, wall: float) -> None:
        self.add_events(event_row("unexpected_channel", channel=ch, count=n,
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
                                 f"{ticks_to_seconds(b, a, self.clock):.3f} s of silence"))
                    self.silent[name] = False
                self.last_edge[name] = int(ticks[-1])
            elif not self.silent[name] and self.now_tick - ref > limit:
                self.silent[name] = True
                rows.append(("channel_silent", ch, ref, self.now_tick,
                             f"{name}: no edges since t = {self.secs(ref):.3f} s"))
        for kind, ch, a, b, msg in rows:
            self.add_events(event_row(kind, channel=ch, tick_start=a, tick_end=b, wall_time=wall,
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
            self.add_events(event_row("fifo_near_full", tick_start=self.now_tick, count=remaining,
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
            self.add_events(event_row("read_timeout", tick_start=self._timeout_tick,
                                   tick_end=self.now_tick, count=n, wall_time=wall,
                                   message=f"{n} DMA reads timed out in a row "
                                           "(nifpga FifoTimeoutError)"))
            self._timeout_run = 0

    # -- live status -------------------------------------------------------------------------
    @property
    def elapsed_s(self) -> float:
        """Capture time since arm (s)."""
        return self.secs(self.now_tick)

    def live_status(self, duration_s: float | None) -> LiveStatus:
        """Live status values; rates over the last ~1 s."""
        now = time.monotonic()
        snap = (now, self.words, self.last_tick, dict(self.edges))
        self._history.append(snap)
        old = self._history[0]
        for h in self._history:
            if now - h[0] <= 1.0:
                break
            old = h
        dt_wall = now - old[0]
        dt_cap = float(ticks_to_seconds(self.last_tick, old[2], self.clock))
        wps = (self.words - old[1]) / dt_wall if dt_wall > 0 else 0.0
        eps = {k: ((v - old[3][k]) / dt_cap if dt_cap > 0 else 0.0) for k, v in self.edges.items()}
        rpm = {k: 60.0 * r / self.epr[k] for k, r in eps.items()}
        return LiveStatus(
            elapsed_s=self.elapsed_s, duration_s=duration_s, words=self.words, words_per_s=wps,
            edges_per_s=eps, rpm=rpm, fifo_fill=self.fifo_words / self.depth,
            fifo_words=self.fifo_words, overflow_events=self.overflows,
            dropped_events=self.dropped, invalid_words=self.invalid,
            read_timeouts=self.timeouts, events=sum(self.events.values()))


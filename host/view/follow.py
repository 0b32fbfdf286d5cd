"""Reading a recording for the live view: :class:`Follower` holds one read-only handle on a
recording that ``orbitrig acquire`` may still be writing (HDF5 SWMR) and answers the page's
questions from slices of its datasets — the tail of each dataset for the live panels, strided or
bounded slices for the history and a chosen time range — so memory stays bounded whatever the
recording's length.

The file is opened with ``h5py.File(path, "r", locking=False)``: read-only, and without the
HDF5 file lock, which would otherwise stop the acquisition from reopening the file at its end to
write the final attributes. Datasets are refreshed (SWMR) before each read; when the writer
closes the file, the follower reopens it to see the final attributes.

The numerics are the pipeline's (:mod:`orbitrig.host.pipeline`): the orbit of the last
revolutions is :func:`~orbitrig.host.pipeline.orbit_with_table` on the tail of the edges, the
cage-synchronous orbit and the finished recording's figures are
:func:`~orbitrig.host.pipeline.diagnose` on a window of at most :data:`MAX_WINDOW_S` seconds.
"""

from __future__ import annotations

import json
import math
import os
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from orbitrig.common import ticks_to_seconds
from orbitrig.fpga import words as W
from orbitrig.fpga.errors import OrbitrigError
from orbitrig.host.errors import RecordingError, ViewError
from orbitrig.host.recording import Recording
from orbitrig.host.recording_format import attr_text

#: longest stretch of capture (s) a diagnosis (cage-synchronous orbit, L, I) is computed on
MAX_WINDOW_S = 60.0
#: revolutions in the live orbit and in the instantaneous-speed panel
ORBIT_REVS = 3
SPEED_REVS = 8
#: points kept in the speed history before it is thinned by two
HISTORY_POINTS = 3000
#: points a curve is decimated to before it is sent to the page
CURVE_POINTS = 1200
#: event rows sent to the page (the latest)
EVENT_ROWS = 300

#: event kinds the page highlights as faults (the others are information)
FAULT_KINDS = frozenset({
    "error", "overflow", "missing_edges", "edge_backwards", "analog_backwards", "time_jump",
    "stall", "no_anchor", "overflow_unanchored", "invalid_words", "header", "unexpected_channel",
    "edge_gap", "glitch", "channel_silent", "fifo_near_full", "read_timeout", "dropped_mismatch",
    "drive_fault"})

#: how long (s) a live-status file may be stale before it is ignored
LIVE_STATUS_FRESH_S = 5.0


def live_status_path(recording: str | Path) -> Path:
    """The live-status file ``orbitrig acquire --view`` keeps beside ``recording`` while it
    records (``REC.h5.live.json``): the values of the terminal panel, JSON."""
    p = Path(recording)
    return p.with_name(p.name + ".live.json")


def _open(path: Path) -> h5py.File:
    """Open read-only without the file lock; as an SWMR reader while the writer has it open."""
    try:
        return h5py.File(path, "r", locking=False)
    except OSError as exc:
        if "already open for write" in str(exc) or "consistency flags" in str(exc):
            return h5py.File(path, "r", swmr=True, locking=False)
        raise


def decimate_stride(n: int, points: int) -> int:
    """Stride that takes at most ``points`` of ``n`` samples (≥ 1)."""
    return max(1, int(math.ceil(n / max(points, 1))))


def block_mean(values: np.ndarray, points: int) -> np.ndarray:
    """``values`` averaged over consecutive blocks so that at most ``points`` remain."""
    b = decimate_stride(values.size, points)
    if b == 1:
        return np.asarray(values, np.float64)
    m = values.size // b
    return np.asarray(values[: m * b], np.float64).reshape(m, b).mean(axis=1)


def _text(v: Any) -> str:
    return v.decode("utf-8", "replace") if isinstance(v, bytes) else str(v)


@dataclass
class _History:
    """Per-sensor speed history: capture time (s) and rpm at every ``step``-th edge."""

    t: list[float]
    rpm: list[float]
    next_index: int
    step: int


class Follower:
    """Read-only access to one recording for the view (see the module docstring).

    ``calibration``: a calibration table file for the orbit (None: the nominal edge angles, and
    the orbit is labelled uncalibrated). Thread-safe: a lock serialises the reads."""

    def __init__(self, path: str | Path, calibration: str | Path | None = None,
                 ignore_serial: bool = False) -> None:
        self.path = Path(path)
        self.lock = threading.RLock()
        self._f: h5py.File | None = None
        self.rec: Recording
        self._opened = 0.0
        self._last_growth = time.monotonic()
        self._n_words_seen = -1
        self._reopen()
        self.rig = self.rec.rig
        self.clock = self.rec.clock_hz
        self.start_tick = self.rec.start_tick
        self.sensors = list(self.rec.sensors)
        self.probes = list(self.rec.probes)
        self.epr = {s: self.rig.edges_per_rev(s) for s in self.sensors}
        self.mpc = {p.name: p.metres_per_code for p in self.rig.probes}
        self.table: Any = None
        self.calibration_text = "none: nominal edge angles (raw orbit, encoder signature included)"
        if calibration is not None:
            from orbitrig.host import pipeline

            try:
                self.table, self.calibration_text = pipeline.table_for(
                    self._arrays({s: self._empty_edges() for s in self.sensors}, {}, {}),
                    calibration, ignore_serial)
            except OrbitrigError as exc:
                raise ViewError(f"--calibration {calibration}: {exc}") from None
        self._history = {s: _History([], [], self.epr[s], max(1, self.epr[s] // 4))
                         for s in self.sensors}
        self._prev: tuple[float, int] | None = None
        self._wps = 0.0
        self._meta = self._make_meta()
        self._live_seen: dict[str, Any] | None = None

    # -- the file ---------------------------------------------------------------------------
    def _reopen(self) -> None:
        """Open the file (again). The old handle is closed first: HDF5 would hand a second
        open of the same file in this process the first one's (stale) view."""
        if self._f is not None:
            try:
                self._f.close()
            except (OSError, RuntimeError):
                pass
            self._f = None
        try:
            f = _open(self.path)
        except FileNotFoundError:
            raise RecordingError(f"{self.path}: no such file") from None
        except OSError as exc:
            raise RecordingError(f"{self.path}: cannot open as HDF5 "
                                 f"({str(exc).splitlines()[0]})") from None
        try:
            self.rec = Recording(self.path, f)
        except BaseException:
            f.close()
            raise
        self._f = f
        self._opened = time.monotonic()

    @property
    def file(self) -> h5py.File:
        """The open HDF5 file (read-only; opened again when a reopen failed)."""
        if self._f is None:
            self._reopen()
        assert self._f is not None
        return self._f

    def close(self) -> None:
        """Close the file."""
        with self.lock:
            if self._f is not None:
                self._f.close()
                self._f = None

    def _ds(self, name: str) -> h5py.Dataset:
        ds = self.file[name]
        if self.file.swmr_mode:
            ds.refresh()
        return ds

    def refresh(self) -> None:
        """See what the writer appended since the last call; reopen the file once the writer
        closed it (to read the final attributes), and reopen an incomplete file opened while
        it was not yet in SWMR mode."""
        with self.lock:
            now = time.monotonic()
            n = self._ds("raw/words").shape[0]
            if n != self._n_words_seen:
                self._n_words_seen = n
                self._last_growth = now
            if self.file.swmr_mode:
                ev = self._ds("events")
                stopped = ev.shape[0] > 0 and ev[ev.shape[0] - 1]["kind"] == b"stop"
                again = stopped or now - self._last_growth > 3.0
            else:
                again = not self.rec.complete and now - self._opened > 1.0
            if again:
                try:
                    self._reopen()
                except (RecordingError, OSError):
                    pass     # the writer is adding the final attributes: next time

    @property
    def growing(self) -> bool:
        """True while the recording is incomplete and grew in the last few seconds."""
        return not self.rec.complete and time.monotonic() - self._last_growth < 5.0

    def _empty_edges(self) -> W.Edges:
        return W.Edges(np.zeros(0, np.int64), np.zeros(0, np.uint8), np.zeros(0, np.uint16))

    def _len(self, base: str, keys: tuple[str, ...]) -> int:
        return int(min(self._ds(f"{base}/{k}").shape[0] for k in keys))

    def n_edges(self, sensor: str) -> int:
        """Edges of one sensor in the file now."""
        return self._len(f"edges/{sensor}", ("tick", "level", "seq"))

    def n_analog(self, probe: str) -> int:
        """Samples of one probe in the file now."""
        return self._len(f"analog/{probe}", ("tick", "code"))

    def edges_slice(self, sensor: str, a: int, b: int) -> W.Edges:
        """Edges ``[a, b)`` of one sensor."""
        base = f"edges/{sensor}"
        return W.Edges(self._ds(f"{base}/tick")[a:b], self._ds(f"{base}/level")[a:b],
                       self._ds(f"{base}/seq")[a:b])

    def index_at(self, name: str, n: int, tick: int) -> int:
        """First index of the tick dataset ``name`` (``n`` long, in time order) at or after
        ``tick``: a bisection on single elements, then one block."""
        ds = self._ds(name)
        lo, hi = 0, n
        while hi - lo > 4096:
            mid = (lo + hi) // 2
            if int(ds[mid]) < tick:
                lo = mid + 1
            else:
                hi = mid
        return lo + int(np.searchsorted(ds[lo:hi], tick))

    def seconds(self, tick: Any) -> Any:
        """Seconds since arm of capture ticks."""
        return ticks_to_seconds(tick, self.start_tick, self.clock)

    def tick_of(self, seconds: float) -> int:
        """Capture tick at ``seconds`` since arm."""
        return self.start_tick + int(round(seconds * self.clock))

    # -- metadata ---------------------------------------------------------------------------
    def meta(self) -> dict[str, Any]:
        """What the page shows about the recording (texts as stored: the page escapes them)."""
        return dict(self._meta)

    def _make_meta(self) -> dict[str, Any]:
        with self.lock:
            a = self.rec.attrs
            return {
                "file": self.path.name, "path": str(self.path), "source": self.rec.source,
                "note": _text(a.get("note", "")), "rig": attr_text(a.get("rig", "")),
                "rig_source": _text(a.get("rig_source", "")),
                "start_time": self.rec.start_time, "emulated": bool(a.get("emulated", False)),
                "clock_hz": self.clock,
                "requested_duration_s": float(a.get("requested_duration_s", -1.0)),
                "host_fifo_depth": int(a.get("host_fifo_depth", 0)),
                "sensors": [{"name": s.name, "angle_deg": s.angle_deg, "channel": s.channel,
                             "edges_per_rev": self.epr[s.name]} for s in self.rig.sensors],
                "probes": [{"name": p.name, "angle_deg": p.angle_deg, "channel": p.channel}
                           for p in self.rig.probes],
                "calibration": self.calibration_text, "calibrated": self.table is not None,
                "max_window_s": MAX_WINDOW_S,
            }

    # -- the live snapshot ------------------------------------------------------------------
    def snapshot(self, curves: bool = True) -> dict[str, Any]:
        """Everything the live panels show, read from the tails of the datasets (JSON-ready;
        lengths in µm, speeds in rpm and rad/s, times in s since arm). ``curves`` False leaves
        out the curves (orbit, speeds, probes, drive): the counters and events alone are
        quicker to read, so they can follow more often."""
        with self.lock:
            t_start = time.perf_counter()
            self.refresh()
            rec = self.rec
            now = time.monotonic()
            n_words = int(self._ds("raw/words").shape[0])
            if self._prev is not None and now > self._prev[0]:
                dt = now - self._prev[0]
                if dt >= 0.5:
                    self._wps = (n_words - self._prev[1]) / dt
                    self._prev = (now, n_words)
            else:
                self._prev = (now, n_words)
            last_tick = rec.last_tick()
            events = rec.events
            out: dict[str, Any] = {
                "wall_time": time.time(), "complete": rec.complete,
                "stop_reason": rec.stop_reason, "live": self.growing,
                "t_s": float(self.seconds(last_tick)), "words": n_words,
                "words_per_s": self._wps if self.growing else 0.0,
            }
            out.update(self._counters(events))
            out["sensors"] = [self._sensor_row(s, events) for s in self.sensors]
            out["probes_samples"] = {p: self.n_analog(p) for p in self.probes}
            drive = self._drive(events)
            if curves:
                out["speed"] = self._speed_history()
                out["omega"] = self._omega_tail()
                out["probes"] = self._probes_tail(out["omega"].get("t_range"))
                out["orbit"] = self._orbit_tail()
                out["drive"] = drive
            out["events"] = self._event_rows(events) + drive.pop("events")
            out["events"].sort(key=lambda e: (e["wall_time"], e["i"]))
            out["events"] = out["events"][-EVENT_ROWS:]
            out["fifo"] = self._fifo(events)
            out["compute_s"] = time.perf_counter() - t_start
            return out

    def _counters(self, ev: np.ndarray) -> dict[str, Any]:
        kinds, counts = np.unique(ev["kind"], return_counts=True)
        ovf = ev[ev["kind"] == b"overflow"]
        inv = ev[ev["kind"] == b"invalid_words"]
        return {"overflow_events": int(ovf.size), "dropped_events": int(ovf["count"].sum()),
                "invalid_words": int(inv["count"].sum()),
                "read_timeouts": int(ev["count"][ev["kind"] == b"read_timeout"].sum()),
                "event_counts": {_text(k): int(c) for k, c in zip(kinds, counts)}}

    def _sensor_row(self, s: str, ev: np.ndarray) -> dict[str, Any]:
        ch = self.rig.sensor(s).channel
        on = ev["channel"] == ch
        n = self.n_edges(s)
        rate = 0.0
        if n >= 2:
            k = min(n, self.epr[s] + 1)
            t = self._ds(f"edges/{s}/tick")[n - k:n]
            span = float(t[-1] - t[0]) / self.clock
            rate = (k - 1) / span if span > 0 else 0.0
        return {
            "name": s, "edges": n, "edge_rate_hz": rate, "rpm": 60.0 * rate / self.epr[s],
            "missing_edges": int(ev["count"][on & (ev["kind"] == b"missing_edges")].sum()),
            "dropout_edges": int(ev["count"][on & (ev["kind"] == b"edge_gap")].sum()),
            "glitches": int(ev["count"][on & (ev["kind"] == b"glitch")].sum()),
            "silent": bool(np.count_nonzero(on & (ev["kind"] == b"channel_silent"))
                           > np.count_nonzero(on & (ev["kind"] == b"channel_resumed"))),
        }

    def _rpm_at(self, s: str, idx: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(time s, rpm over the revolution ending there) at edge indices ``idx`` (≥ epr)."""
        ds = self._ds(f"edges/{s}/tick")
        epr = self.epr[s]
        both = np.unique(np.concatenate([idx - epr, idx]))
        ticks = ds[both]
        pos = {int(i): j for j, i in enumerate(both)}
        end = ticks[[pos[int(i)] for i in idx]]
        start = ticks[[pos[int(i) - epr] for i in idx]]
        dt = (end - start).astype(np.float64) / self.clock
        with np.errstate(divide="ignore"):
            rpm = np.where((dt > 0) & ~self._across_gap(s, start, end), 60.0 / dt, np.nan)
        return self.seconds(end), rpm

    def _across_gap(self, s: str, start: np.ndarray, end: np.ndarray) -> np.ndarray:
        """True where the tick span [start, end] overlaps one of the sensor's gap regions
        (overflow, missing edges, dropout): a speed over it would count edges that never came."""
        g = self.rec.gaps(s)
        if not len(g):
            return np.zeros(np.shape(start), bool)
        a, b = np.asarray(start)[:, None], np.asarray(end)[:, None]
        return np.asarray(np.any((g[None, :, 0] < b) & (g[None, :, 1] > a), axis=1))

    def _speed_history(self) -> dict[str, Any]:
        """Speed (rpm, mean over one revolution) against time, every quarter revolution (the
        history is thinned as it grows); read point by point, so the whole recording's history
        costs a few thousand reads."""
        out: dict[str, Any] = {"t": {}, "rpm": {}}
        for s in self.sensors:
            h = self._history[s]
            n = self.n_edges(s)
            if n > h.next_index:
                count = (n - 1 - h.next_index) // h.step + 1
                if count > HISTORY_POINTS:        # a long recording seen for the first time
                    while (n - 1 - h.next_index) // h.step + 1 > HISTORY_POINTS // 2:
                        h.step *= 2
                    count = (n - 1 - h.next_index) // h.step + 1
                idx = h.next_index + h.step * np.arange(count, dtype=np.int64)
                if idx.size:
                    t, rpm = self._rpm_at(s, idx)
                    h.t.extend(float(x) for x in t)
                    h.rpm.extend(float(x) for x in rpm)
                    h.next_index = int(idx[-1]) + h.step
                if len(h.t) > HISTORY_POINTS:
                    h.t, h.rpm, h.step = h.t[::2], h.rpm[::2], h.step * 2
                    h.next_index = int(h.next_index + h.step // 2)
            out["t"][s] = h.t
            out["rpm"][s] = [None if math.isnan(v) else v for v in h.rpm]
        return out

    def _omega(self, ticks: np.ndarray, s: str, points: int
               ) -> tuple[list[float], list[float | None]]:
        """Instantaneous angular speed (rad/s) from edge times, over blocks of edges so that at
        most ``points`` remain."""
        if ticks.size < 2:
            return [], []
        b = decimate_stride(ticks.size - 1, points)
        tk = ticks[::b]
        dt = np.diff(tk).astype(np.float64) / self.clock
        ok = dt > 0
        w = np.full(dt.shape, np.nan)
        w[ok] = 2 * math.pi * b / self.epr[s] / dt[ok]
        w[self._across_gap(s, tk[:-1], tk[1:])] = np.nan      # a break in the curve
        mid = self.seconds(tk[:-1]) + dt / 2
        return [float(x) for x in mid[ok]], _list(w[ok])

    def _omega_tail(self) -> dict[str, Any]:
        out: dict[str, Any] = {"t": {}, "w": {}}
        lo, hi = math.inf, -math.inf
        t: list[float]
        for s in self.sensors:
            n = self.n_edges(s)
            k = min(n, SPEED_REVS * self.epr[s] + 1)
            ticks = self._ds(f"edges/{s}/tick")[n - k:n]
            t, w = self._omega(ticks, s, CURVE_POINTS // 2)
            out["t"][s], out["w"][s] = t, w
            if t:
                lo, hi = min(lo, t[0]), max(hi, t[-1])
        if hi > lo:
            out["t_range"] = [lo, hi]
        return out

    def _probe_curve(self, p: str, a: int, b: int, points: int) -> tuple[list[float], list[float]]:
        """Displacement (µm) of probe samples ``[a, b)``: block means when the slice is short,
        else a strided read (never more than a few blocks' worth of samples in memory)."""
        if b <= a:
            return [], []
        tick, code = self._ds(f"analog/{p}/tick"), self._ds(f"analog/{p}/code")
        if b - a <= 64 * points:
            tt = self.seconds(tick[a:b])
            c = code[a:b].astype(np.float64)
            return ([float(x) for x in block_mean(tt, points)],
                    [float(x) * self.mpc[p] * 1e6 for x in block_mean(c, points)])
        st = decimate_stride(b - a, points)
        tt = self.seconds(tick[a:b:st])
        c = code[a:b:st].astype(np.float64)
        return [float(x) for x in tt], [float(x) * self.mpc[p] * 1e6 for x in c]

    def _probes_tail(self, t_range: list[float] | None) -> dict[str, Any]:
        out: dict[str, Any] = {"t": {}, "um": {}}
        for p in self.probes:
            n = self.n_analog(p)
            if n == 0:
                out["t"][p], out["um"][p] = [], []
                continue
            a = max(0, n - (1 << 16))
            if t_range is not None:
                a = max(a, self.index_at(f"analog/{p}/tick", n, self.tick_of(t_range[0])))
            out["t"][p], out["um"][p] = self._probe_curve(p, a, n, CURVE_POINTS)
        return out

    def _arrays(self, edges: dict[str, W.Edges], at: dict[str, np.ndarray],
                ac: dict[str, np.ndarray], duration_s: float = 0.0,
                notes: list[str] | None = None) -> Any:
        from orbitrig.host.pipeline import RecordingArrays

        gaps = {s: self.rec.gaps(s) for s in edges} if self._f is not None else {}
        return RecordingArrays(path=self.path, rig=self.rig, start_tick=self.start_tick,
                               clock_hz=self.clock, edges=edges, gaps=gaps, analog_t=at,
                               analog_code=ac, truth=None, duration_s=duration_s,
                               notes=list(notes or []))

    def _orbit_tail(self) -> dict[str, Any]:
        """The orbit of the last :data:`ORBIT_REVS` revolutions (µm about its mean)."""
        from orbitrig.host.pipeline import orbit_with_table

        edges = {}
        for s in self.sensors:
            n = self.n_edges(s)
            k = min(n, ORBIT_REVS * self.epr[s] + 64)
            edges[s] = self.edges_slice(s, n - k, n)
        try:
            o = orbit_with_table(self._arrays(edges, {}, {}), self.table)
        except (OrbitrigError, ValueError, IndexError) as exc:
            return {"error": f"no orbit yet: {str(exc).splitlines()[0] if str(exc) else exc}"}
        st = decimate_stride(o.t.size, CURVE_POINTS)
        v = o.valid[::st]
        x = np.where(v, o.x[::st] * 1e6, np.nan)
        y = np.where(v, o.y[::st] * 1e6, np.nan)
        return {"x": _list(x), "y": _list(y), "t_range": [float(o.t[0]), float(o.t[-1])],
                "x_rms_um": float(np.nanstd(x)), "y_rms_um": float(np.nanstd(y))}

    def _drive(self, ev: np.ndarray) -> dict[str, Any]:
        """The drive's set point and speed (rpm) against capture time, and its fault changes."""
        out: dict[str, Any] = {"present": False, "events": []}
        if "drive" not in self.file:
            return out
        ds = self._ds("drive")
        n = int(ds.shape[0])
        if n == 0:
            return out
        from orbitrig.host.drive_telemetry import decode_status_word

        st = decimate_stride(n, CURVE_POINTS)
        rows = ds[::st] if st > 1 else ds[:n]
        # /drive times are s since the file was created; capture time starts at arm
        start = ev[ev["kind"] == b"start"]
        t0 = float(self.rec.attrs.get("start_time_unix", 0.0))
        offset = float(start["wall_time"][0]) - t0 if start.size and t0 else 0.0
        k = 30.0 / math.pi
        out.update(present=True, t=_list(rows["t"] - offset),
                   setpoint_rpm=_list(rows["setpoint"] * k), speed_rpm=_list(rows["speed"] * k))
        # fault changes: from the status words (strided beyond a million rows)
        sst = decimate_stride(n, 1 << 20)
        status = np.asarray(ds[::sst]["status"] if sst > 1 else ds["status"], np.uint32)
        fault = ((status >> 5) & 1).astype(np.int8)
        change = np.flatnonzero(np.diff(fault, prepend=np.int8(0)) != 0)
        for i in change[-20:]:
            r = ds[int(i) * sst]
            d = decode_status_word(int(r["status"]))
            on = bool(d["fault_active"])
            out["events"].append({
                "i": -1 - int(i), "kind": "drive_fault" if on else "drive_fault_cleared",
                "fault": on, "t_s": float(r["t"]) - offset, "wall_time": float(r["wall_time"]),
                "channel": "drive", "count": int(d["fault_code"]),
                "message": f"drive fault code {d['fault_code']}" if on else "drive fault cleared"})
        return out

    def _event_rows(self, ev: np.ndarray) -> list[dict[str, Any]]:
        names = {s.channel: s.name for s in self.rig.sensors}
        pnames = {p.channel: p.name for p in self.rig.probes}
        first = max(0, ev.size - EVENT_ROWS)
        out = []
        for i in range(first, ev.size):
            r = ev[i]
            kind = _text(r["kind"])
            ch = int(r["channel"])
            who = (pnames if kind == "analog_backwards" else names).get(ch, "" if ch < 0 else
                                                                         f"channel {ch}")
            msg = _text(r["message"]).strip("\x00")
            if not msg:
                msg = f"{kind.replace('_', ' ')}" + (f" on {who}" if who else "") + \
                    (f": {int(r['count'])}" if int(r["count"]) else "")
            ts = int(r["tick_start"])
            out.append({"i": i, "kind": kind, "fault": kind in FAULT_KINDS,
                        "t_s": float(self.seconds(ts)) if ts >= 0 else None,
                        "wall_time": float(r["wall_time"]), "channel": who,
                        "count": int(r["count"]), "message": msg})
        return out

    def _fifo(self, ev: np.ndarray) -> dict[str, Any]:
        """The host DMA buffer: live values from the acquisition's live-status file while it
        is fresh (``orbitrig acquire --view``), else what the events say."""
        near = ev[ev["kind"] == b"fifo_near_full"]
        out: dict[str, Any] = {"depth": int(self.rec.attrs.get("host_fifo_depth", 0)),
                               "near_full_events": int(near.size), "live": False}
        live = read_live_status(self.path)
        if live is not None:
            self._live_seen = live
        if self._live_seen is not None:
            v = self._live_seen
            out.update(live=live is not None, fill=float(v.get("fifo_fill", 0.0)),
                       words=int(v.get("fifo_words", 0)),
                       max_fill=float(v.get("max_fifo_fill", 0.0)),
                       core_overflow=int(v.get("overflow_events", 0)),
                       core_dropped=int(v.get("dropped_events", 0)),
                       words_per_s=float(v.get("words_per_s", 0.0)))
        return out

    # -- a time range (finished recordings: zoom) -------------------------------------------
    def range_curves(self, t0: float, t1: float) -> dict[str, Any]:
        """Instantaneous angular speed and probe displacement over ``[t0, t1]`` s, decimated
        (strided reads over long ranges)."""
        with self.lock:
            self.refresh()
            a_t, b_t = self.tick_of(t0), self.tick_of(t1)
            om: dict[str, Any] = {"t": {}, "w": {}}
            for s in self.sensors:
                n = self.n_edges(s)
                a = self.index_at(f"edges/{s}/tick", n, a_t)
                b = self.index_at(f"edges/{s}/tick", n, b_t)
                ds = self._ds(f"edges/{s}/tick")
                if b - a > 64 * CURVE_POINTS:
                    # a long range: per-revolution speed at evenly spaced edges (strided reads)
                    st = decimate_stride(b - a, CURVE_POINTS)
                    idx = np.arange(max(a, self.epr[s]), b, st, dtype=np.int64)
                    t, rpm = self._rpm_at(s, idx) if idx.size else (np.zeros(0), np.zeros(0))
                    om["t"][s] = [float(x) for x in t]
                    om["w"][s] = _list(rpm * math.pi / 30)
                else:
                    om["t"][s], om["w"][s] = self._omega(ds[a:b], s, CURVE_POINTS)
            pr: dict[str, Any] = {"t": {}, "um": {}}
            for p in self.probes:
                n = self.n_analog(p)
                a = self.index_at(f"analog/{p}/tick", n, a_t)
                b = self.index_at(f"analog/{p}/tick", n, b_t)
                pr["t"][p], pr["um"][p] = self._probe_curve(p, a, b, CURVE_POINTS)
            return {"t0": t0, "t1": t1, "omega": om, "probes": pr}

    def window(self, t0: float, t1: float, probes: bool) -> Any:
        """:class:`~orbitrig.host.pipeline.RecordingArrays` of ``[t0, t1]`` s (at most
        :data:`MAX_WINDOW_S` long: the end is kept), read as slices."""
        from orbitrig.calibration.sequence import time_order
        from orbitrig.host.pipeline import recording_notes

        with self.lock:
            self.refresh()
            t0 = max(t0, t1 - MAX_WINDOW_S)
            a_t, b_t = self.tick_of(t0), self.tick_of(t1)
            edges = {}
            for s in self.sensors:
                n = self.n_edges(s)
                a = self.index_at(f"edges/{s}/tick", n, a_t)
                b = self.index_at(f"edges/{s}/tick", n, b_t)
                edges[s] = self.edges_slice(s, a, b)
            at, ac = {}, {}
            for p in self.probes if probes else ():
                n = self.n_analog(p)
                a = self.index_at(f"analog/{p}/tick", n, a_t)
                b = self.index_at(f"analog/{p}/tick", n, b_t)
                if b - a >= 16:
                    tk = self._ds(f"analog/{p}/tick")[a:b]
                    code = self._ds(f"analog/{p}/code")[a:b]
                    ok = time_order(tk)
                    at[p], ac[p] = self.seconds(tk[ok]), code[ok]
            _, notes = recording_notes(self.rec)
            return self._arrays(edges, at, ac, t1 - t0, notes)

    def duration_s(self) -> float:
        """Capture time in the file now (s)."""
        with self.lock:
            self.refresh()
            return float(self.rec.duration_s)


def _list(a: np.ndarray) -> list[float | None]:
    """A float array as a JSON list (NaN → null: a break in the curve)."""
    return [None if not math.isfinite(v) else float(v) for v in np.asarray(a, np.float64)]


def read_live_status(recording: str | Path) -> dict[str, Any] | None:
    """The acquisition's live-status file beside ``recording`` when it exists and was written
    in the last :data:`LIVE_STATUS_FRESH_S` seconds, else None (JSON only, never executed)."""
    p = live_status_path(recording)
    try:
        if time.time() - os.stat(p).st_mtime > LIVE_STATUS_FRESH_S:
            return None
        v = json.loads(p.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    return v if isinstance(v, dict) else None

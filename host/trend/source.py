"""The recordings of a trend as one run: segments on one time axis, the windows laid on them,
and a window read as the pipeline's :class:`~orbitrig.host.pipeline.RecordingArrays`.

Segments: the recordings given, in order, are consecutive stretches of one run (same rig). A
segment's place on the run's time axis is the tick distance of its start from the first one's
(same capture clock, later start tick), else the distance of their ``start_time``\\ s. Windows
are laid on each segment from its start (``window_s`` long, every ``step_s``), so no window
spans two files; a window is read only once every channel holds data to its end, and the tail
of a segment shorter than a window is left out. Events that overlap a window (gaps, overflow,
stalls, …) are summarised in its row and mark it (``gap``, ``overflow``).
"""

from __future__ import annotations

import datetime as _dt
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from orbitrig.common import ticks_to_seconds
from orbitrig.fpga.rig import Rig
from orbitrig.fpga.words import Edges
from orbitrig.host.errors import RecordingError, TrendError
from orbitrig.host.recording import Recording, Truth
from orbitrig.host.recording_format import GAP_KINDS, attr_text
from orbitrig.host.trend import index as X

#: event kinds that mark a window beside the gap kinds (time-base trouble, lost reads)
MARK_KINDS = (b"time_jump", b"stall", b"read_timeout", b"glitch", b"invalid_words",
              b"edge_backwards", b"error")


def open_h5(path: Path) -> h5py.File:
    """The recording's HDF5 file for reading slices (as an SWMR reader while it is written),
    without HDF5's file lock, which would make the writer's closing reopen wait."""
    try:
        return h5py.File(path, "r", locking=False)
    except OSError:
        try:
            return h5py.File(path, "r", swmr=True, locking=False)
        except OSError as exc:
            raise RecordingError(f"{path}: cannot open as HDF5 ({str(exc).splitlines()[0]})") \
                from None


@dataclass
class Segment:
    """One recording of the run, as read at its last refresh."""

    path: Path
    rig: Rig
    start_tick: int
    clock_hz: float
    start_time: str
    offset_s: float
    complete: bool
    ready_s: float                  # every channel holds data up to here (s since arm)
    events: np.ndarray
    gaps: dict[str, np.ndarray]     # sensor → tick ranges (Recording.gaps)
    index: X.TimeIndex
    truth_attrs: dict[str, Any] = field(default_factory=dict)
    signature: dict[str, np.ndarray] = field(default_factory=dict)
    sensors: list[str] = field(default_factory=list)
    probes: list[str] = field(default_factory=list)      # analog channels with samples
    nominal_speed_rpm: float | None = None

    def tick(self, t_s: float) -> float:
        """The tick at ``t_s`` seconds since this segment's arm."""
        return self.start_tick + t_s * self.clock_hz


def refresh(path: Path, old: Segment | None = None, offset_s: float = 0.0,
            cache: bool = True) -> Segment:
    """Open (or reopen, for a growing recording) one segment and bring its index up to date;
    the index is cached beside the recording (:func:`orbitrig.host.trend.index.cache_path`)."""
    with Recording.open(path) as rec:
        rig, complete = rec.rig, rec.complete
        events = rec.events
        sensors = [s.name for s in rig.sensors if rec.n_edges(s.name) > 0]
        # the probes and the accelerometers (the envelope diagnosis)
        probes = [n for n in rec.analog_names if rec.n_analog(n) > 0]
        nominal = rec.nominal_speed_rpm
        gaps = {s: rec.gaps(s) for s in sensors}
        truth_attrs: dict[str, Any] = {}
        sig: dict[str, np.ndarray] = {}
        start_tick, clock, start_time = rec.start_tick, rec.clock_hz, rec.start_time
        last = rec.last_tick() if complete else None
    with open_h5(path) as f:
        idx = old.index if old is not None else (X.load(X.cache_path(path)) if cache else None)
        before = None if idx is None else {k: c.rows for k, c in idx.columns.items()}
        idx = X.update(idx, f)
        if "truth" in f:
            try:
                truth_attrs = json.loads(attr_text(f["truth"].attrs.get("attrs_json", "{}")))
            except json.JSONDecodeError:
                raise RecordingError(f"{path}: attribute /truth/@attrs_json is not JSON") \
                    from None
        if "truth/signature" in f and old is None:
            sig = {k: np.asarray(v[:]) for k, v in f["truth/signature"].items()}
        elif old is not None:
            sig = old.signature
    if cache and before != {k: c.rows for k, c in idx.columns.items()}:
        X.save(idx, X.cache_path(path))
    lasts = [idx.columns[f"edges/{s}"].last for s in sensors] + \
        [idx.columns[f"analog/{p}"].last for p in probes]
    if complete and last is not None:
        ready = float(ticks_to_seconds(last, start_tick, clock))
    else:
        ready = float(ticks_to_seconds(min(lasts), start_tick, clock)) if lasts else 0.0
    return Segment(path, rig, start_tick, clock, start_time, offset_s, complete, ready, events,
                   gaps, idx, truth_attrs, sig, sensors, probes, nominal)


def _iso(t: str) -> _dt.datetime | None:
    try:
        return _dt.datetime.fromisoformat(t)
    except ValueError:
        return None


def place(seg: Segment, prev: Segment | None) -> float:
    """The run time (s) of ``seg``'s arm, after ``prev`` (``TrendError`` when it is not a
    later stretch of the same run)."""
    if prev is None:
        return 0.0
    def hardware(r: Rig) -> tuple[Any, ...]:
        return (r.encoder, r.sensors, r.probes, r.capture, r.bearings)

    if hardware(seg.rig) != hardware(prev.rig):
        raise TrendError(f"{seg.path}: another rig than {prev.path}; give the segments of one "
                         "run")
    if seg.clock_hz == prev.clock_hz and seg.start_tick > prev.start_tick:
        off = prev.offset_s + (seg.start_tick - prev.start_tick) / seg.clock_hz
    else:
        a, b = _iso(prev.start_time), _iso(seg.start_time)
        if a is None or b is None:
            raise TrendError(f"{seg.path}: cannot place it after {prev.path} (no start tick "
                             "or start time to order them); give the segments of one run")
        off = prev.offset_s + (b - a).total_seconds()
    if off < prev.offset_s + prev.ready_s - 1e-6:
        raise TrendError(f"{seg.path}: starts at {off:.3f} s of the run, before the end of "
                         f"{prev.path} ({prev.offset_s + prev.ready_s:.3f} s); give the "
                         "segments in time order, each once")
    return off


@dataclass(frozen=True)
class Window:
    """One window: ``[t0, t1)`` seconds since its segment's arm; run time adds the offset."""

    segment: int
    number: int
    t0: float
    t1: float


def windows_of(seg: Segment, number: int, window_s: float, step_s: float,
               start: int = 0) -> list[Window]:
    """The windows of a segment ready to read, from its ``start``-th (numbered on the run
    from ``number``)."""
    out = []
    k = start
    # a complete recording ends at its last timestamp, a few edge periods short of the
    # time asked for: 1 % of a window is allowed
    slack = 0.01 * window_s if seg.complete else 1e-9
    while k * step_s + window_s <= seg.ready_s + slack:
        out.append(Window(-1, number + k - start, k * step_s, k * step_s + window_s))
        k += 1
    return out


def window_marks(seg: Segment, w: Window) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
    """What overlaps a window: its gap summary (``count``, ``seconds``, ``ranges_s`` in run
    time, ``events`` by kind), whether it touches a gap/overflow, and each sensor's gap
    ranges inside it."""
    t0, t1 = seg.tick(w.t0), seg.tick(w.t1)
    ev = seg.events
    ts, te = ev["tick_start"].astype(np.float64), ev["tick_end"].astype(np.float64)
    has = ts >= 0
    te = np.where(te >= ts, te, ts)
    over = has & (ts < t1) & (te >= t0)
    sel = ev[over]
    kinds, counts = np.unique(sel["kind"], return_counts=True)
    by_kind = {attr_text(k): int(c) for k, c in zip(kinds, counts)
               if k in GAP_KINDS or k in MARK_KINDS}
    g = sel[np.isin(sel["kind"], GAP_KINDS)]
    lo = np.clip(g["tick_start"].astype(np.float64), t0, t1)
    hi = np.clip(np.maximum(g["tick_end"], g["tick_start"]).astype(np.float64), t0, t1)
    secs = 0.0
    if g.size:
        order = np.argsort(lo)
        a, b = lo[order], np.maximum.accumulate(hi[order])
        new = np.concatenate(([True], a[1:] > b[:-1]))
        ends = np.append(b[np.flatnonzero(new)[1:] - 1], b[-1])
        secs = float(np.sum(ends - a[new])) / seg.clock_hz
    ranges = [[round(seg.offset_s + (float(x) - seg.start_tick) / seg.clock_hz, 6),
               round(seg.offset_s + (float(y) - seg.start_tick) / seg.clock_hz, 6)]
              for x, y in zip(lo[:20], hi[:20])]
    summary = {"count": int(g.size), "seconds": round(secs, 6), "ranges_s": ranges,
               "events": by_kind}
    gaps = {}
    for s, r in seg.gaps.items():
        keep = (r[:, 0] < t1) & (r[:, 1] >= t0) if r.size else np.zeros(0, bool)
        gaps[s] = r[keep]
    return summary, gaps


@dataclass
class WindowJob:
    """Everything a worker needs to read and diagnose one window (plain data)."""

    path: str
    rig: Rig
    start_tick: int
    clock_hz: float
    offset_s: float
    segment: int
    number: int
    t0: float
    t1: float
    spans: dict[str, tuple[int, int]]
    gaps: dict[str, np.ndarray]
    gap_summary: dict[str, Any]
    sensors: list[str]
    probes: list[str]
    truth_attrs: dict[str, Any] | None
    signature: dict[str, np.ndarray]
    compare_truth: bool = False
    nominal_speed_rpm: float | None = None


def job_of(seg: Segment, si: int, w: Window) -> WindowJob:
    """The job of window ``w`` of segment number ``si``: the rows of each column to read."""
    t0, t1 = seg.tick(w.t0), seg.tick(w.t1)
    spans = {name: seg.index.span(name, t0, t1) for name in seg.index.columns}
    summary, gaps = window_marks(seg, w)
    return WindowJob(str(seg.path), seg.rig, seg.start_tick, seg.clock_hz, seg.offset_s, si,
                     w.number, w.t0, w.t1, spans, gaps, summary, list(seg.sensors),
                     list(seg.probes), seg.truth_attrs or None, seg.signature,
                     nominal_speed_rpm=seg.nominal_speed_rpm)


def with_truth_comparison(job: WindowJob, on: bool) -> WindowJob:
    """``job`` set to compare with the truth (``on``), else without the truth's signature
    (only the comparison needs it: a lighter task)."""
    job.compare_truth = on
    if not on:
        job.signature = {}
    return job


def read_window(job: WindowJob) -> tuple[Any, dict[str, float]]:
    """The window as :class:`~orbitrig.host.pipeline.RecordingArrays`: the edges, the probes'
    and accelerometers' samples, an imported tachometer's pulses and, with ``compare_truth``,
    the truth, of ``[t0, t1)`` only; and the truth's defect size over it (window means of
    ``/truth/defect_width_m`` and ``/truth/defect_depth_m`` where the recording has them)."""
    from orbitrig.calibration.sequence import time_order
    from orbitrig.host.pipeline import RecordingArrays

    t0 = job.start_tick + job.t0 * job.clock_hz
    t1 = job.start_tick + job.t1 * job.clock_hz
    edges, at, ac = {}, {}, {}
    defect: dict[str, float] = {}
    truth = None
    path = Path(job.path)
    with open_h5(path) as f:
        try:
            for s in job.sensors:
                a, b = job.spans.get(f"edges/{s}", (0, 0))
                tick = np.asarray(f[f"edges/{s}/tick"][a:b], np.int64)
                level = np.asarray(f[f"edges/{s}/level"][a:b], np.uint8)
                seq = np.asarray(f[f"edges/{s}/seq"][a:b], np.uint16)
                n = min(tick.size, level.size, seq.size)
                keep = X.rows_of(X.trim(tick[:n], t0, t1))
                edges[s] = Edges(tick[:n][keep], level[:n][keep], seq[:n][keep])
            for p in job.probes:
                a, b = job.spans.get(f"analog/{p}", (0, 0))
                tick = np.asarray(f[f"analog/{p}/tick"][a:b], np.int64)
                code = np.asarray(f[f"analog/{p}/code"][a:b], np.int16)
                n = min(tick.size, code.size)
                keep = X.rows_of(X.trim(tick[:n], t0, t1))
                tk, code = tick[:n][keep], code[:n][keep]
                ok = time_order(tk)
                at[p] = ticks_to_seconds(tk[ok], job.start_tick, job.clock_hz)
                ac[p] = code[ok]
            if job.truth_attrs is not None and "truth/t" in f:
                a, b = job.spans.get("truth", (0, 0))
                t = np.asarray(f["truth/t"][a:b], np.float64)
                cut = slice(int(np.searchsorted(t, job.t0)), int(np.searchsorted(t, job.t1)))
                cols = {k: np.asarray(f[f"truth/{k}"][a + cut.start:a + cut.stop], np.float64)
                        for k in (("theta0", "x", "y") if job.compare_truth else ())}
                if job.compare_truth:
                    truth = Truth(t[cut], cols["theta0"], cols["x"], cols["y"], job.signature,
                                  dict(job.truth_attrs))
                for k in ("defect_width_m", "defect_depth_m"):
                    if f"truth/{k}" in f and t[cut].size:
                        v = np.asarray(f[f"truth/{k}"][a + cut.start:a + cut.stop], np.float64)
                        defect[f"truth_{k}"] = float(v.mean()) if v.size else float("nan")
            tach_t, tach_ppr = None, 1
            if "tach/t" in f:       # an imported tachometer's pulses (s since the start)
                tt = np.asarray(f["tach/t"][:], np.float64)
                tach_t = tt[(tt >= job.t0) & (tt < job.t1)]
                tach_ppr = int(f["tach"].attrs.get("ppr", 1))
        except (OSError, KeyError, ValueError) as exc:
            raise RecordingError(f"{path}: damaged recording ({str(exc).splitlines()[0]}) "
                                 f"in the window {job.t0:.3f}-{job.t1:.3f} s") from None
    notes = []
    if job.gap_summary["count"]:
        notes.append(f"{job.gap_summary['count']} gap region(s) in this window "
                     f"({job.gap_summary['seconds']:.3f} s): no edge is interpolated across "
                     "them")
    arrays = RecordingArrays(path=path, rig=job.rig, start_tick=job.start_tick,
                             clock_hz=job.clock_hz, edges=edges, gaps=job.gaps, analog_t=at,
                             analog_code=ac, truth=truth, duration_s=job.t1 - job.t0,
                             gap_summary=job.gap_summary, notes=notes,
                             nominal_speed_rpm=job.nominal_speed_rpm, tach_t=tach_t,
                             tach_ppr=tach_ppr)
    return arrays, defect


def truth_attrs_json(attrs: dict[str, Any]) -> str:
    """The truth's attributes as JSON text (for the table's metadata)."""
    return json.dumps(attrs, default=str, sort_keys=True)

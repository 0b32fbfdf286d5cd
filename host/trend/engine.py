"""Running a trend: the windows of the run as Dask tasks, the rows collected in time order, the
alarms fed, the table written as it grows; in follow mode, the recording polled until the
acquisition completes it.

Dask: the campaign's client (:func:`orbitrig.host.dask_cluster.dask_client`): a local cluster of
single-threaded worker processes by default, or an existing cluster (``scheduler``), whose
workers must see the recordings at the same paths. ``workers=0`` runs the windows in this
process (no cluster: small runs, tests).

Calibration: a table given (``calibration``: a table file or ``"none"``) is applied to every
window; without one the encoder is calibrated once, on the first window of the run that has no
gap (joint method, as ``orbitrig calibrate``), and that table is applied to every window (the
metadata says which window). A ring does not change its signature during a run, and one
table for all windows keeps the trend free of calibration noise.
"""

from __future__ import annotations

import contextlib
import math
import os
import time
from collections.abc import Callable, Iterator
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from orbitrig.common import version
from orbitrig.host.errors import RecordingError, TrendError, UsageError
from orbitrig.host.options import CalibrationOptions, DiagnosisOptions, OrbitOptions
from orbitrig.host.trend import source as S
from orbitrig.host.trend import table as T
from orbitrig.host.trend.alarms import AlarmEvent, AlarmSet
from orbitrig.host.trend.task import diagnose_window, one_line, warm_up

#: exit status of ``orbitrig trend --exit-on-alarm`` when an alarm is raised
EXIT_ALARM = 3


@dataclass
class TrendOptions:
    """How a trend runs: ``window_s`` and ``step_s`` (s), ``calibration`` (a table file,
    ``"none"`` or None: calibrate on the first window without a gap), the pipeline's options,
    ``follow`` (keep up with a recording being written; ``poll_s`` between looks, give up with
    :class:`TrendError` after ``stall_s`` without growth), ``exit_on_alarm`` (stop at the first
    alarm raised), ``truth_comparison`` (on an emulated recording, compare each window's
    orbit with the true motion: the diagnosis' ``truth`` keys; the defect's true size is in
    every row anyway), ``cache_index`` (keep the time index beside the recording)."""

    window_s: float = 10.0
    step_s: float | None = None
    calibration: str | None = None
    diagnosis: DiagnosisOptions = field(default_factory=DiagnosisOptions)
    orbit: OrbitOptions = field(default_factory=OrbitOptions)
    follow: bool = False
    poll_s: float = 1.0
    stall_s: float = 60.0
    exit_on_alarm: bool = False
    truth_comparison: bool = False
    cache_index: bool = True
    write_every_s: float = 5.0

    def __post_init__(self) -> None:
        if not self.window_s > 0 or not math.isfinite(self.window_s):
            raise UsageError(f"--window {self.window_s}: give a window length > 0 s")
        if self.step_s is None:
            self.step_s = self.window_s
        if not self.step_s > 0 or not math.isfinite(self.step_s):
            raise UsageError(f"--step {self.step_s}: give a step > 0 s")


@dataclass
class TrendResult:
    """What :func:`run_trend` did: the rows (time order), the alarm events, the status."""

    rows: list[dict[str, Any]]
    events: list[AlarmEvent]
    output: Path
    meta: dict[str, Any]
    wall_s: float
    workers: int
    stopped_on_alarm: bool = False

    @property
    def exit_status(self) -> int:
        """0, or :data:`EXIT_ALARM` when the run stopped on an alarm."""
        return EXIT_ALARM if self.stopped_on_alarm else 0


class _Inline:
    """The windows run in this process, one at a time, when submitted (``workers=0``)."""

    class _Done:
        def __init__(self, fn: Callable[..., Any], args: tuple[Any, ...]) -> None:
            try:
                self._value, self._exc = fn(*args), None
            except Exception as exc:  # noqa: BLE001 - re-raised by result(), like a future
                self._value, self._exc = None, exc

        def done(self) -> bool:
            return True

        def result(self) -> Any:
            if self._exc is not None:
                raise self._exc
            return self._value

    def submit(self, fn: Callable[..., Any], *args: Any, **_: Any) -> Any:
        return self._Done(fn, args)

    def scatter(self, obj: Any, **_: Any) -> Any:
        return obj


@contextlib.contextmanager
def _executor(client: Any, scheduler: str | None, workers: int | None
              ) -> Iterator[tuple[Any, int]]:
    if client is not None:
        yield client, len(client.scheduler_info().get("workers", {}))
        return
    if workers == 0 and not scheduler:
        yield _Inline(), 0
        return
    from orbitrig.host.dask_cluster import dask_client

    n = None if scheduler else (workers or min(os.cpu_count() or 1, 4))
    with dask_client(scheduler, n) as c:
        try:
            c.run(warm_up)
        except Exception as exc:  # noqa: BLE001 - whatever the workers raise, in one line
            raise TrendError(f"the Dask workers cannot run orbitrig tasks ({one_line(exc)}); "
                             "install orbitrig in every worker's environment") from None
        yield c, len(c.scheduler_info().get("workers", {}))


def check_options(options: DiagnosisOptions, rig: Any) -> None:
    """The diagnosis options against the rig (``UsageError`` naming the option at fault)."""
    options.settings(rig)


def calibrate_window(job: S.WindowJob) -> tuple[Any, str]:
    """A table from one window (the joint method where there are two or more sensors) and the
    line saying so; run as a task, so the command's own process loads no numerics."""
    from orbitrig.host import pipeline

    arrays, _ = S.read_window(job)
    run = pipeline.calibrate(arrays, CalibrationOptions(method=None), source_sha256="")
    t0 = job.offset_s + job.t0
    return run.table, (f"self-calibrated once on the window {t0:.1f}-{t0 + job.t1 - job.t0:.1f}"
                       f" s of {Path(job.path).name} ({run.estimate.method} method, "
                       f"{run.estimate.revolutions} revolutions) and applied to every window")


def _first_look(path: Path, options: TrendOptions) -> S.Segment:
    """The followed recording, once it exists and can be read (the acquisition may still be
    creating it): retried every ``poll_s`` for ``stall_s``."""
    t_end = time.monotonic() + options.stall_s
    while True:
        try:
            return S.refresh(path, cache=options.cache_index)
        except RecordingError:
            if time.monotonic() > t_end:
                raise
            time.sleep(options.poll_s)


def run_trend(recordings: list[str | Path], output: str | Path, options: TrendOptions,
              alarms: AlarmSet | None = None, scheduler: str | None = None,
              workers: int | None = None, client: Any = None,
              on_progress: Callable[[int, int], None] | None = None,
              on_alarm: Callable[[AlarmEvent], None] | None = None,
              on_note: Callable[[str], None] | None = None) -> TrendResult:
    """The trend of one run (the ``recordings`` are its segments, in time order) into the
    Parquet table ``output``; see the module docstring. ``on_progress(done, known)``,
    ``on_alarm(event)`` and ``on_note(text)`` report as it goes."""
    from orbitrig.calibration.table import load as load_table

    t_wall = time.perf_counter()
    paths = [Path(p) for p in recordings]
    if not paths:
        raise UsageError("give one or more recordings")
    out = Path(output)
    if out.exists() and out.is_dir():
        raise UsageError(f"-o {out}: is a folder; give the trend table's file name")
    for i, p in enumerate(paths):
        if not p.exists() and not (options.follow and i == len(paths) - 1):
            raise RecordingError(f"{p}: no such file")
    # the cluster starts first: in follow mode it is ready when the recording appears; the
    # finished segments are opened and indexed meanwhile, in a thread
    n_fixed = len(paths) - 1 if options.follow else len(paths)
    pool = ThreadPoolExecutor(1)
    opened = pool.submit(lambda: [S.refresh(p, cache=options.cache_index)
                                  for p in paths[:n_fixed]])
    pool.shutdown(wait=False)
    with _executor(client, scheduler, workers) as (ex, n_workers):
        alarms = alarms or AlarmSet([])
        assert options.step_s is not None
        segs: list[S.Segment] = []
        fixed = opened.result()
        for i, p in enumerate(paths):
            if i >= n_fixed:
                seg = _first_look(p, options)
            else:
                seg = fixed[i]
            seg.offset_s = S.place(seg, segs[-1] if segs else None)
            if not seg.complete and i < len(paths) - 1:
                raise TrendError(f"{p}: is not complete, but later segments follow it; give the "
                                 "recording still being written last")
            segs.append(seg)
        # bad options fail before the work (checked on a worker: the analysis loads there)
        ex.submit(check_options, options.diagnosis, segs[0].rig, pure=False).result()
        table: Any = None
        cal_text = ""
        if options.calibration is not None and str(options.calibration).lower() == "none":
            table, cal_text = "none", "none (nominal edge angles)"
        elif options.calibration is not None:
            table = load_table(options.calibration, rig=segs[0].rig,
                               sensors=segs[0].sensors or None,
                               allow_serial_mismatch=options.orbit.ignore_serial)
            cal_text = f"{options.calibration} ({table.method} method, made {table.created or '?'})"
        meta: dict[str, Any] = {
            "format": "orbitrig-trend", "orbitrig_version": version(),
            "sources": [str(p) for p in paths], "window_s": options.window_s,
            "step_s": options.step_s, "calibration": cal_text, "alarms": [a.text for a in
                                                                          alarms.alarms],
            "alarm_persist": alarms.persist, "alarm_hysteresis": alarms.hysteresis,
            "follow": options.follow, "complete": False,
            "segments": [{"path": str(s.path), "offset_s": s.offset_s} for s in segs],
        }
        next_k = [0] * len(segs)          # next window to lay on each segment
        jobs: dict[tuple[int, int], Any] = {}
        done: dict[tuple[int, int], dict[str, Any]] = {}
        order: list[tuple[int, int]] = []   # every window laid, in time order
        emitted = 0
        rows: list[dict[str, Any]] = []
        events: list[AlarmEvent] = []
        stopped = False
        last_growth = time.monotonic()
        next_look = time.monotonic() + options.poll_s
        last_write = 0.0
        write_every_s = options.write_every_s
        number = 0

        table_ref: Any = None
        try:
            while True:
                # lay the windows that are ready
                for si, seg in enumerate(segs):
                    ws = S.windows_of(seg, number, options.window_s, options.step_s, next_k[si])
                    if ws and table is None:
                        for w in ws:
                            if S.window_marks(seg, w)[0]["count"] == 0:
                                job = S.job_of(seg, si, w)
                                job.truth_attrs = None
                                table, cal_text = ex.submit(calibrate_window, job,
                                                            pure=False).result()
                                meta["calibration"] = cal_text
                                if on_note:
                                    on_note(f"calibration: {cal_text}")
                                break
                        if table is None:
                            raise TrendError(f"{seg.path}: every ready window has a gap; give a "
                                             "--calibration table")
                    for w in ws:
                        if table_ref is None:
                            table_ref = ex.scatter(table, broadcast=True) if table != "none" \
                                and not isinstance(ex, _Inline) else table
                        key = (si, w.number)
                        job = S.with_truth_comparison(S.job_of(seg, si, w),
                                                      options.truth_comparison)
                        jobs[key] = ex.submit(diagnose_window, job, table_ref,
                                              options.diagnosis, options.orbit,
                                              key=f"trend-{si}-{w.number}-{os.getpid()}",
                                              pure=False)
                        order.append(key)
                    number += len(ws)
                    next_k[si] += len(ws)
                # collect, emit the finished prefix in time order
                for key in [k for k, f in jobs.items() if f.done()]:
                    fut = jobs.pop(key)
                    try:
                        done[key] = fut.result()
                    except Exception as exc:  # noqa: BLE001 - a lost worker fails its window only
                        done[key] = {"status": "failed", "error": f"task lost: {one_line(exc)}"}
                new_rows = False
                while emitted < len(order) and order[emitted] in done:
                    row = done.pop(order[emitted])
                    if "calibration" in row:
                        row["calibration"] = cal_text
                    evs = alarms.feed(row)
                    rows.append(row)
                    emitted += 1
                    new_rows = True
                    for e in evs:
                        events.append(e)
                        if on_alarm:
                            on_alarm(e)
                    if options.exit_on_alarm and any(e.raised for e in evs):
                        stopped = True
                        break
                if on_progress:
                    on_progress(emitted, len(order))
                if stopped:
                    break
                pending = bool(jobs) or emitted < len(order)
                all_complete = all(s.complete for s in segs)
                if new_rows and (options.follow or time.monotonic() - last_write
                                 >= write_every_s):
                    t_w = time.monotonic()
                    T.write(out, rows, meta)
                    last_write = time.monotonic()
                    # the table is rewritten whole: its writes take at most ~2 % of the run
                    write_every_s = max(options.write_every_s, 50.0 * (last_write - t_w))
                if not pending and (all_complete or not options.follow):
                    break
                if options.follow and not segs[-1].complete and \
                        time.monotonic() >= next_look:
                    # look at the growing file every poll_s, also while windows are computed
                    seg = segs[-1]
                    grown = S.refresh(seg.path, seg, seg.offset_s, cache=options.cache_index)
                    if grown.ready_s > seg.ready_s or grown.complete:
                        last_growth = time.monotonic()
                    segs[-1] = grown
                    next_look = time.monotonic() + options.poll_s
                    if not grown.complete and time.monotonic() - last_growth > options.stall_s:
                        T.write(out, rows, meta)
                        raise TrendError(f"{grown.path}: no new data for {options.stall_s:.0f} s "
                                         "and the recording is not complete (the acquisition "
                                         f"stopped or was killed); the trend so far is in {out}")
                time.sleep(0.05 if pending else min(options.poll_s, 0.2))
        except KeyboardInterrupt:
            # the windows finished so far are kept
            meta["rows"] = len(rows)
            T.write(out, rows, meta)
            raise
        for fut in jobs.values():
            with contextlib.suppress(Exception):
                fut.cancel()
        meta["complete"] = not stopped and all(s.complete for s in segs)
        meta["rows"] = len(rows)
        meta["stopped_on_alarm"] = stopped
        T.write(out, rows, meta)
        return TrendResult(rows, events, out, meta, time.perf_counter() - t_wall, n_workers,
                           stopped)

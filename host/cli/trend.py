"""``orbitrig trend REC.h5 [REC2.h5 …] -o TREND.parquet``: the diagnosis window by window over a
long run, one table row per window (docs/how-to/trend-long-runs.md).

Columns: ``t_start_s``, ``t_end_s`` (run time), then ``orbitrig diagnose --json``'s keys
flattened with ``_`` (``speed_rpm``, ``spectral_indicator``, ``semi_major_axis_m``,
``fault_order_estimated``, ``probes_spectral_indicator``, …), then ``gap``/``overflow`` (the
window touches one), ``status``, ``error``, ``alarm``, ``alarms``, ``alarm_raised``. Several
recordings are segments of one run, in time order. Windows are read as slices through a time
index cached beside each recording (``REC.index.npz``), so memory stays bounded by the window;
each window is a Dask task (a local cluster, or ``--scheduler``). Without ``--calibration``
the encoder is calibrated once, on the first window without a gap, and that table is applied
to every window.

``--follow`` keeps up with a recording that ``orbitrig acquire`` is writing: each finished
window is appended (the table is rewritten atomically, so it can be read while it grows) and
the command ends when the acquisition completes the file. ``--alarm "I>0.05" --alarm
"L>1um"``: thresholds on any column (short names I, L, Ip, Lp, f0, rpm), raised after
``--alarm-persist`` windows in a row beyond, cleared after as many back past the
``--alarm-hysteresis`` band; ``--exit-on-alarm`` stops at the first one raised with exit
status 3.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import Any

from orbitrig.host.cli import COMMANDS
from orbitrig.host.cli._common import emit_json
from orbitrig.host.cli.diagnose import add_diagnosis_args, diagnosis_options
from orbitrig.host.cli.orbit import add_calibration_args, orbit_options


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("trend", help=COMMANDS["trend"],
                       description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("recordings", nargs="+", metavar="REC.h5",
                   help="the recording, or the segments of one run in time order")
    p.add_argument("-o", "--output", metavar="TREND.parquet",
                   help="trend table (default: REC.trend.parquet beside the first recording)")
    p.add_argument("--window", type=float, default=10.0, metavar="S",
                   help="window length, s (default 10)")
    p.add_argument("--step", type=float, metavar="S",
                   help="window step, s (default: the window length)")
    add_calibration_args(p)
    add_diagnosis_args(p)
    g = p.add_argument_group("follow and alarms")
    g.add_argument("--follow", action="store_true",
                   help="keep up with a recording being written; end when it is complete")
    g.add_argument("--poll", type=float, default=1.0, metavar="S",
                   help="with --follow: seconds between looks at the file (default 1)")
    g.add_argument("--stall-timeout", type=float, default=60.0, metavar="S",
                   help="with --follow: give up when the file has not grown for S seconds "
                        "and is not complete (default 60)")
    g.add_argument("--alarm", action="append", default=[], metavar="COL>VALUE",
                   help="alarm threshold on a column, e.g. I>0.05 or L>1um (repeatable)")
    g.add_argument("--alarm-persist", type=int, default=3, metavar="N",
                   help="windows in a row to raise (and to clear) an alarm (default 3)")
    g.add_argument("--alarm-hysteresis", type=float, default=0.1, metavar="F",
                   help="clear below the threshold less this fraction of it (default 0.1)")
    g.add_argument("--exit-on-alarm", action="store_true",
                   help="stop at the first alarm raised, exit status 3")
    g = p.add_argument_group("running")
    g.add_argument("--scheduler", metavar="tcp://HOST:8786",
                   help="use this Dask scheduler instead of a local cluster")
    g.add_argument("--workers", type=int, metavar="N",
                   help="local worker processes (default: one per CPU core, at most 4; 0: "
                        "no cluster, windows in this process)")
    g.add_argument("--truth-comparison", action="store_true",
                   help="emulated recordings: compare each window's orbit with the true motion "
                        "(the diagnosis' truth keys; about a third more time per window)")
    g.add_argument("--no-index-cache", action="store_true",
                   help="do not keep the time index beside the recording")
    g.add_argument("--report", metavar="OUT.html",
                   help="also write an HTML report with the trend figures")
    g.add_argument("--plots", metavar="DIR", help="also write the trend figures as PNG files")
    g.add_argument("-q", "--quiet", action="store_true", help="no progress bar")
    g.add_argument("--json", action="store_true", help="print one JSON object of the summary")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, \
        TimeElapsedColumn

    from orbitrig.host.errors import UsageError
    from orbitrig.host.trend import AlarmSet, TrendOptions, parse_alarm, run_trend

    if args.workers is not None and args.workers < 0:
        raise UsageError(f"--workers {args.workers}: give 0 or more")
    alarms = AlarmSet([parse_alarm(a) for a in args.alarm], args.alarm_persist,
                      args.alarm_hysteresis)
    first = Path(args.recordings[0])
    out = Path(args.output) if args.output else first.with_name(first.stem + ".trend.parquet")
    opts = TrendOptions(window_s=args.window, step_s=args.step, calibration=args.calibration,
                        diagnosis=diagnosis_options(args), orbit=orbit_options(args),
                        follow=args.follow, poll_s=args.poll, stall_s=args.stall_timeout,
                        exit_on_alarm=args.exit_on_alarm, truth_comparison=args.truth_comparison,
                        cache_index=not args.no_index_cache)
    console = Console(stderr=True, highlight=False)
    quiet = args.quiet or args.json
    progress = Progress(TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(),
                        TextColumn("windows"), TimeElapsedColumn(), console=console,
                        disable=quiet, transient=False)
    task: Any = None

    def on_progress(done: int, known: int) -> None:
        nonlocal task
        if quiet:
            return
        if task is None:
            task = progress.add_task(first.name, total=known)
            progress.start()
        progress.update(task, completed=done, total=known)

    def say(text: str) -> None:
        if not args.json:
            (progress.console if task is not None else console).print(text, markup=False)

    t0 = time.perf_counter()
    try:
        result = run_trend(args.recordings, out, opts, alarms, args.scheduler, args.workers,
                           on_progress=on_progress, on_alarm=lambda e: say(e.line()),
                           on_note=say)
    finally:
        progress.stop()
    written: list[str] = [str(out)]
    if args.report or args.plots:
        from orbitrig.host.report import save_images
        from orbitrig.host.trend.figures import trend_images, trend_report
        from orbitrig.host.trend.table import read

        if args.report:
            written += [str(p) for p in trend_report(args.report, out, args.plots)]
        else:
            table, _ = read(out)
            written += [str(p) for p in save_images(args.plots, trend_images(table, alarms.alarms))]
    rows = result.rows
    summary = {"output": str(out), "windows": len(rows),
               "failed": sum(r.get("status") != "ok" for r in rows),
               "gap_windows": sum(bool(r.get("gap")) for r in rows),
               "run_s": (rows[-1]["t_end_s"] - rows[0]["t_start_s"]) if rows else 0.0,
               "wall_s": time.perf_counter() - t0, "workers": result.workers,
               "calibration": result.meta.get("calibration"),
               "complete": result.meta.get("complete"),
               "alarms": [{"alarm": e.alarm.text, "raised": e.raised, "t_start_s": e.t_start_s,
                           "t_end_s": e.t_end_s, "value": e.value} for e in result.events],
               "stopped_on_alarm": result.stopped_on_alarm, "written": written}
    if args.json:
        emit_json(summary)
    else:
        print(f"{len(rows)} windows of {args.window:g} s ({summary['failed']} not diagnosed, "
              f"{summary['gap_windows']} touching a gap) in {summary['wall_s']:.1f} s on "
              f"{result.workers or 'no'} workers")
        for w in written:
            print(f"  wrote {w}")
        if result.stopped_on_alarm:
            print("stopped on an alarm (exit status 3)", file=sys.stderr)
    return result.exit_status

"""Trend figures and the trend's HTML report: each indicator against time with its alarm
threshold, the speed below it, windows with a gap shaded and windows under alarm marked
(matplotlib, Agg backend; the style of :mod:`orbitrig.analysis.plots`)."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from orbitrig.host.trend.alarms import ALIASES, Alarm, parse_alarm

#: the indicators drawn by default (column, label, scale to the plotted unit, unit)
INDICATORS = (("spectral_indicator", "I (angle sensors)", 1.0, ""),
              ("semi_major_axis_m", "L (angle sensors)", 1e6, "µm"),
              ("probes_spectral_indicator", "I (probes)", 1.0, ""),
              ("probes_semi_major_axis_m", "L (probes)", 1e6, "µm"),
              ("fault_order_estimated", "fault order f̂0", 1.0, ""))


def _col(table: Any, name: str) -> np.ndarray | None:
    if name not in table.column_names:
        return None
    vals = table.column(name).to_pylist()
    if not any(isinstance(v, (int, float)) and not isinstance(v, bool) for v in vals):
        return None
    return np.array([np.nan if v is None else float(v) for v in vals])


def indicator_figure(table: Any, column: str, label: str, scale: float, unit: str,
                     alarms: Sequence[Alarm] = ()) -> Any:
    """One indicator against the windows' mid time, its alarm thresholds (dashed), the speed
    below; windows with a gap shaded grey, windows under alarm in red."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t0, t1 = _col(table, "t_start_s"), _col(table, "t_end_s")
    v = _col(table, column)
    assert t0 is not None and t1 is not None and v is not None
    tm = 0.5 * (t0 + t1)
    hours = bool(tm.size and np.nanmax(tm) > 3 * 3600)
    tx = tm / 3600 if hours else tm
    fig, (ax, axs) = plt.subplots(2, 1, figsize=(8.5, 4.6), sharex=True,
                                  gridspec_kw={"height_ratios": [3, 1]})
    ax.plot(tx, v * scale, ".-", color="#1f5fa8", lw=0.9, ms=3, label=label)
    gap = table.column("gap").to_pylist() if "gap" in table.column_names else []
    alarm = table.column("alarm").to_pylist() if "alarm" in table.column_names else []
    k = 3600 if hours else 1
    for i, g in enumerate(gap):
        if g:
            for a in (ax, axs):
                a.axvspan(t0[i] / k, t1[i] / k, color="0.85", lw=0, zorder=0)
    sel = np.array([bool(a) for a in alarm]) if alarm else np.zeros(tm.size, bool)
    if sel.any():
        ax.plot(tx[sel], v[sel] * scale, "o", color="#c0392b", ms=4, label="under alarm")
    for a in alarms:
        if a.column == column:
            ax.axhline(a.threshold * scale, color="#c0392b", ls="--", lw=1,
                       label=f"alarm {a.text}")
    ax.set_ylabel(f"{label}" + (f" ({unit})" if unit else ""))
    ax.grid(alpha=0.3)
    ax.legend(loc="best", fontsize=8)
    rpm = _col(table, "speed_rpm")
    if rpm is not None:
        axs.plot(tx, rpm, "-", color="0.3", lw=0.9)
    axs.ticklabel_format(axis="y", useOffset=False)
    axs.set_ylabel("speed (rpm)")
    axs.set_xlabel("run time (h)" if hours else "run time (s)")
    axs.grid(alpha=0.3)
    fig.tight_layout()
    return fig


def trend_images(table: Any, alarms: Sequence[Alarm] = ()) -> list[Any]:
    """The report's figures (:class:`orbitrig.host.report.Image`): each default indicator the
    table has, then each other column an alarm watches."""
    from orbitrig.analysis.plots import png_bytes
    from orbitrig.host.report import Image

    cols = [c for c in INDICATORS if _col(table, c[0]) is not None]
    for a in alarms:
        if a.column not in [c[0] for c in cols] and _col(table, a.column) is not None:
            cols.append((a.column, a.column, 1.0, ""))
    out = []
    for column, label, scale, unit in cols:
        fig = indicator_figure(table, column, label, scale, unit, alarms)
        out.append(Image(f"trend-{column}", f"{label} against time", (
            f"{column} of each window (mid time), the alarm threshold(s) dashed, windows "
            "under alarm in red, windows that touch a gap or an overflow shaded; the speed "
            "below."), png_bytes(fig)))
    return out


def trend_report(path: str | Path, trend: str | Path, png_dir: str | Path | None = None
                 ) -> list[Path]:
    """Write the HTML report of a trend table (figures, the alarms, the windows marked);
    returns the files written (HTML first, then the PNGs with ``png_dir``)."""
    from orbitrig.host.report import Section, default_meta, write_report
    from orbitrig.host.trend.table import read

    table, meta = read(trend)
    alarms = [parse_alarm(a) for a in meta.get("alarms", [])]
    n = table.num_rows
    facts = [["item", "value"],
             ["sources", ", ".join(meta.get("sources", []))],
             ["windows", f"{n} of {meta.get('window_s')} s every {meta.get('step_s')} s"],
             ["calibration", str(meta.get("calibration", ""))],
             ["complete", "yes" if meta.get("complete") else "no (the run was still going or "
                                                           "stopped on an alarm)"]]
    if "gap" in table.column_names:
        facts.append(["windows with a gap", str(sum(bool(g) for g in
                                                    table.column("gap").to_pylist()))])
    if "status" in table.column_names:
        failed = sum(s != "ok" for s in table.column("status").to_pylist())
        facts.append(["windows not diagnosed", str(failed)])
    if "alarm_raised" in table.column_names:
        t = table.column("t_start_s").to_pylist()
        for ti, r in zip(t, table.column("alarm_raised").to_pylist()):
            if r:
                facts.append(["alarm raised", f"{r} at t = {ti:.1f} s"])
    short = ", ".join(f"{k} = {v}" for k, v in ALIASES.items())
    intro = ("One row per window of the run: the diagnosis of orbitrig diagnose on that "
             "window. An alarm is raised after persist windows in a row beyond its threshold "
             f"and cleared after as many back past the hysteresis band. Short names: {short}.")
    sections = [Section("Trend", [intro], facts, trend_images(table, alarms))]
    return write_report(path, f"orbitrig trend: {Path(trend).name}", sections,
                        default_meta(", ".join(meta.get("sources", []))), (), png_dir)

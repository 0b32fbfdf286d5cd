"""Figures and the HTML report of a campaign, from its results table (paper Fig. 22–25).

The items are grouped by an x label (the bearing or defect, in manifest order) and a series
label (the speed); every other label (the repeat) is averaged over: each point is the mean and
its bar the sample standard deviation over the items of the group, as in the paper's figures.
Top row the proximity probes, bottom row the angle sensors, as in the paper.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from orbitrig.analysis import plots  # noqa: E402
from orbitrig.host.campaign_manifest import Manifest  # noqa: E402
from orbitrig.host.errors import ManifestError  # noqa: E402
from orbitrig.host.report import Image, Section, default_meta, write_report  # noqa: E402

UM = 1e6
SOURCES = (("probe", "proximity probes"), ("angle", "angle sensors"))
_X_DEFAULTS = ("bearing", "defect", "defect_mm", "defect_width_mm", "width_mm")
_SERIES_DEFAULTS = ("speed_rpm", "speed")


@dataclass
class Groups:
    """Mean, standard deviation and count of a column per (series, x) level."""

    x_label: str
    series_label: str | None
    x_levels: list[Any]
    series_levels: list[Any]
    mean: np.ndarray      # (n_series, n_x)
    std: np.ndarray
    n: np.ndarray


def axes_of(man: Manifest, df: Any) -> tuple[str | None, str | None]:
    """The x and series labels of the figures: ``[report] x`` / ``series`` or the first of the
    usual names the items have (bearing/defect; speed)."""
    labels = [c for it in man.items for c in it.labels]
    x = man.report.get("x") or next((n for n in _X_DEFAULTS if n in labels), None) \
        or (labels[0] if labels else None)
    series = man.report.get("series") or next((n for n in _SERIES_DEFAULTS if n in labels
                                               and n != x), None)
    for name, what in ((x, "x"), (series, "series")):
        if name is not None and name not in df.columns:
            raise ManifestError(f"{man.path}: [report].{what} = {name!r}: no item has that label")
    return x, series


def _levels(values: Sequence[Any]) -> list[Any]:
    out: list[Any] = []
    for v in values:
        if not any(v == o for o in out):
            out.append(v)
    return out


def group(df: Any, x: str, series: str | None, column: str) -> Groups:
    """Aggregate ``column`` of the ok rows over everything but ``x`` and ``series``."""
    ok = df[df["status"] == "ok"]
    xl = _levels(list(ok[x]))
    sl: list[Any] = _levels(list(ok[series])) if series else [None]
    if all(isinstance(s, (int, float)) and not isinstance(s, bool) for s in sl):
        sl = sorted(sl)
    shape = (len(sl), len(xl))
    mean, std, n = np.full(shape, np.nan), np.full(shape, np.nan), np.zeros(shape, int)
    if column in ok.columns:
        for i, s in enumerate(sl):
            for j, v in enumerate(xl):
                sel = ok[x] == v
                if series:
                    sel &= ok[series] == s
                vals = np.asarray(ok.loc[sel, column], float)
                vals = vals[np.isfinite(vals)]
                n[i, j] = vals.size
                if vals.size:
                    mean[i, j] = vals.mean()
                    std[i, j] = vals.std(ddof=1) if vals.size > 1 else 0.0
    return Groups(x, series, xl, sl, mean, std, n)


def separation(g: Groups) -> list[list[bool]]:
    """Per series, for each pair of neighbouring x levels: does the indicator grow from one to
    the next by more than the sum of their standard deviations (the bars do not overlap)?"""
    out = []
    for i in range(len(g.series_levels)):
        m, s = g.mean[i], g.std[i]
        out.append([bool(m[j + 1] - m[j] > s[j] + s[j + 1]) for j in range(len(m) - 1)])
    return out


def _series_name(g: Groups, s: Any) -> str:
    if g.series_label is None:
        return "all items"
    unit = " rpm" if g.series_label.startswith("speed") else ""
    return f"{s:g}{unit}" if isinstance(s, (int, float)) and not isinstance(s, bool) else str(s)


def _errorbars(ax: Any, g: Groups, scale: float) -> None:
    nx, ns = len(g.x_levels), len(g.series_levels)
    width = 0.5
    for i, s in enumerate(g.series_levels):
        off = (i - (ns - 1) / 2) * (width / max(ns, 1))
        ax.errorbar(np.arange(nx) + off, g.mean[i] * scale, yerr=g.std[i] * scale, marker="o",
                    ms=4, capsize=3, lw=1.0, label=_series_name(g, s))
    ax.set_xticks(np.arange(nx), [str(v) for v in g.x_levels])
    ax.set_xlabel(g.x_label)
    ax.grid(axis="y", color="0.9")


def _sources(df: Any) -> list[tuple[str, str]]:
    return [(p, name) for p, name in SOURCES if f"{p}_L_m" in df.columns
            and np.isfinite(np.asarray(df[f"{p}_L_m"], float)).any()]


def indicator_figure(df: Any, x: str, series: str | None, which: str) -> Any:
    """Fig. 22 (``which = "L"``: semi-major axis, µm) or Fig. 25 (``"I"``): the indicator
    against the x label for each series, mean ± standard deviation; a row per source."""
    srcs = _sources(df)
    fig, axes = plt.subplots(len(srcs), 1, figsize=(7.5, 3.4 * len(srcs)), squeeze=False)
    for ax, (p, name) in zip(axes[:, 0], srcs):
        col = f"{p}_L_m" if which == "L" else f"{p}_I"
        g = group(df, x, series, col)
        _errorbars(ax, g, UM if which == "L" else 1.0)
        ax.set_ylabel("L = √(2λ) (µm)" if which == "L" else "I")
        ax.set_title(f"{name}: " + ("orbit ellipse semi-major axis" if which == "L" else
                                    "spectral indicator I = Σ log(1 + (S⁺+S⁻)/2)"))
        ax.legend(fontsize=8, title=series, title_fontsize=8)
    fig.tight_layout()
    return fig


def harmonics_figure(df: Any, x: str, series: str | None, prefix: str, name: str,
                     harmonics: Sequence[int] = tuple(range(1, 11))) -> Any:
    """Fig. 23–24: the mean energy (S⁺ + S⁻)/2 at each harmonic of the fault order (µm²),
    one panel per harmonic, against the x label for each series."""
    ks = [k for k in harmonics if f"{prefix}_E{k}_m2" in df.columns]
    ncol = 5
    nrow = max(1, math.ceil(len(ks) / ncol))
    fig, axes = plt.subplots(nrow, ncol, figsize=(15, 3.1 * nrow), squeeze=False, sharex=True)
    for ax in axes.flat[len(ks):]:
        ax.set_visible(False)
    for ax, k in zip(axes.flat, ks):
        g = group(df, x, series, f"{prefix}_E{k}_m2")
        _errorbars(ax, g, UM ** 2)
        ax.set_yscale("log")
        ax.set_title(f"H{k}", fontsize=10)
        ax.tick_params(axis="x", labelrotation=30, labelsize=8)
        ax.set_xlabel("")
    axes[0, 0].set_ylabel("(S⁺ + S⁻)/2 (µm²)")
    handles, labels = axes.flat[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="upper right", fontsize=8, title=series, title_fontsize=8)
    fig.suptitle(f"{name}: energy at the harmonics of the fault order")
    fig.tight_layout(rect=(0, 0, 0.93, 1))
    return fig


def summary_table(df: Any, x: str, series: str | None) -> list[list[str]]:
    """Mean ± standard deviation (n) of L and I per group and source, as report rows."""
    srcs = _sources(df)
    head = [x] + ([series] if series else []) + ["n"]
    for _, name in srcs:
        head += [f"L {name} (µm)", f"I {name}"]
    env = "envelope_snr_db" in df.columns and \
        np.isfinite(np.asarray(df["envelope_snr_db"], float)).any()
    if env:
        head += ["envelope fault called (share)", "envelope dB"]
    rows = [head]
    gs = {(p, w): group(df, x, series, f"{p}_L_m" if w == "L" else f"{p}_I")
          for p, _ in srcs for w in ("L", "I")}
    if env:
        gs.update({("envelope", "called"): group(df, x, series, "envelope_fault_called"),
                   ("envelope", "dB"): group(df, x, series, "envelope_snr_db")})
    any_g = next(iter(gs.values()), None)
    if any_g is None:
        return rows
    for i, s in enumerate(any_g.series_levels):
        for j, v in enumerate(any_g.x_levels):
            r = [str(v)] + ([_series_name(any_g, s)] if series else []) + [str(any_g.n[i, j])]
            for p, _ in srcs:
                for w, scale in (("L", UM), ("I", 1.0)):
                    g = gs[(p, w)]
                    r.append(f"{g.mean[i, j] * scale:.3f} ± {g.std[i, j] * scale:.3f}"
                             if g.n[i, j] else "-")
            if env:
                gc, gd = gs[("envelope", "called")], gs[("envelope", "dB")]
                r.append(f"{gc.mean[i, j]:.2f}" if gc.n[i, j] else "-")
                r.append(f"{gd.mean[i, j]:.1f} ± {gd.std[i, j]:.1f}" if gd.n[i, j] else "-")
            rows.append(r)
    return rows


def separation_table(df: Any, x: str, series: str | None) -> list[list[str]]:
    """For each source and indicator, which neighbouring x levels it separates at each series
    (mean grows by more than the two standard deviations together)."""
    srcs = _sources(df)
    rows = [["indicator", "source"] + ([series] if series else []) + ["ordered and separated"]]
    for p, name in srcs:
        for w, col in (("L", f"{p}_L_m"), ("I", f"{p}_I")):
            g = group(df, x, series, col)
            for i, s in enumerate(g.series_levels):
                sep = separation(g)[i]
                chain = str(g.x_levels[0]) + "".join(
                    f" {'<' if ok else '≈'} {g.x_levels[j + 1]}" for j, ok in enumerate(sep))
                rows.append([w, name] + ([_series_name(g, s)] if series else [])
                            + [chain + (": all" if all(sep) else "")])
    return rows


_READING = (
    "Each item was calibrated and diagnosed as orbitrig diagnose does "
    "(docs/explanation/diagnosis-chain.md). "
    "Points are means over the items of a group (e.g. the repeats of one bearing at one "
    "speed) and bars their standard deviation, as in the paper's figures. L is the semi-major "
    "axis of the PCA ellipse of the cage-synchronous orbit (Fig. 22); I sums log(1 + energy) "
    "at harmonics 2-10 of the fault order, energies in µm² (Fig. 25); the energy per harmonic "
    "is shown in Fig. 23 (probes) and 24 (angle sensors). 'a < b' in the separation table: b's "
    "mean exceeds a's by more than their two standard deviations; '≈': it does not.")


def campaign_images(df: Any, x: str, series: str | None) -> list[Image]:
    """The campaign's figures as report images."""
    out = [
        Image("indicator-L", "Semi-major axis L against the defect (paper's Fig. 22)",
              "Mean and standard deviation over the repeats, one line per speed. Top: "
              "proximity probes; bottom: orbit reconstructed from the angle sensors.",
              plots.png_bytes(indicator_figure(df, x, series, "L"))),
        Image("indicator-I", "Spectral indicator I against the defect (paper's Fig. 25)",
              "I = Σ_{k=2..10} log(1 + (S_k⁺ + S_k⁻)/2), S in µm², mean and standard "
              "deviation over the repeats, one line per speed.",
              plots.png_bytes(indicator_figure(df, x, series, "I"))),
    ]
    fig_no = {"probe": 23, "angle": 24}
    for p, name in _sources(df):
        out.append(Image(f"harmonics-{p}", f"Energy per harmonic, {name} (paper's Fig. "
                                           f"{fig_no[p]})",
                         "Mean of the positive- and negative-order energies at harmonic k of "
                         "the fault order (µm², log scale), mean and standard deviation over "
                         "the repeats. H1 is left out of I (the paper finds it uninformative).",
                         plots.png_bytes(harmonics_figure(df, x, series, p, name))))
    return out


def campaign_report(man: Manifest, df: Any, outdir: Path) -> list[Path]:
    """Write ``report.html`` (self-contained) and ``figures/*.png``; returns the paths (HTML
    first). Without any successful item only the status sections are written."""
    x, series = axes_of(man, df)
    counts = df["status"].value_counts().to_dict()
    status = ", ".join(f"{v} {k}" for k, v in counts.items())
    sections = [Section("Summary", [
        f"Manifest {man.path} ({len(df)} items: {status}). Calibration: "
        f"{man.calibration.mode}" + (f" ({man.calibration.path})" if man.calibration.path
                                     else "") + ".", _READING])]
    ok = df[df["status"] == "ok"]
    if len(ok) and x is not None:
        sections.append(Section("Indicators per group", [], summary_table(df, x, series)))
        sections.append(Section("Separation", [], separation_table(df, x, series)))
        sections.append(Section("Figures", [], [], campaign_images(df, x, series)))
    failed = df[df["status"] == "failed"]
    if len(failed):
        sections.append(Section("Failed items", [
            "These items have no result; the others are unaffected. Fix the cause and run the "
            "campaign again: finished items are skipped."],
            [["item", "error"]] + [[r["id"], r["error"]] for _, r in failed.iterrows()]))
    return write_report(outdir / "report.html", f"orbitrig campaign: {man.title}", sections,
                        default_meta(str(man.path)), png_dir=outdir / "figures")

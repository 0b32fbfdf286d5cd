"""Figures of the diagnosis (matplotlib, Agg backend: no display needed). Each function takes
results on arrays and returns a :class:`matplotlib.figure.Figure`; :func:`png_bytes` renders one.

Orbits are drawn in µm, angles in the sensors' frame (x along θ = 0). The figures follow the
paper's: orbits raw and synchronous-averaged (Fig. 20), the projection on the principal
direction (Fig. 21), order spectra before/after the cage-synchronous average with the fault
harmonics marked (Fig. 18), per-harmonic energies (Fig. 23–24) and the indicators (Fig. 22, 25).
"""

from __future__ import annotations

import io
import math
from typing import Any
from collections.abc import Sequence

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402

from orbitrig.analysis.diagnosis import Diagnosis, SourceResult  # noqa: E402
from orbitrig.analysis.orbit import Orbit  # noqa: E402

UM = 1e6
COLORS = {"angle sensors": "#1f5fa8", "probes": "#c0392b"}


def png_bytes(fig: Figure, dpi: int = 110) -> bytes:
    """The figure as PNG bytes (and the figure closed)."""
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi, bbox_inches="tight")
    plt.close(fig)
    return buf.getvalue()


def _sources(d: Diagnosis) -> list[SourceResult]:
    return [d.angle] + ([d.probes] if d.probes is not None else [])


def _equal_limits(ax: Any, *zs: np.ndarray) -> None:
    r = max(float(np.max(np.abs(z))) for z in zs) * UM * 1.15 or 1.0
    ax.set_xlim(-r, r)
    ax.set_ylim(-r, r)
    ax.set_aspect("equal")
    ax.axhline(0, color="0.85", lw=0.6, zorder=0)
    ax.axvline(0, color="0.85", lw=0.6, zorder=0)


def _ellipse_xy(src: SourceResult) -> tuple[np.ndarray, np.ndarray]:
    e = src.ellipse
    u = np.linspace(0, 2 * np.pi, 200)
    a, b = e.semi_major_axis_m, e.semi_minor_axis_m
    c, s = math.cos(e.direction_rad), math.sin(e.direction_rad)
    m = src.cage.pattern.mean()
    xs = a * np.cos(u) * c - b * np.sin(u) * s + m.real
    ys = a * np.cos(u) * s + b * np.sin(u) * c + m.imag
    return xs, ys


def orbit_figure(d: Diagnosis, title: str = "", raw_revs: int = 3) -> Figure:
    """Orbits per source (rows): raw (a few revolutions, revolution pattern included), the
    non-synchronous defect component (band-limited), and the cage-synchronous average with its
    PCA ellipse and its major axis (the defect's axis; the arrow points to the side of the
    larger excursions)."""
    srcs = _sources(d)
    fig, axes = plt.subplots(len(srcs), 3, figsize=(12, 4.1 * len(srcs)), squeeze=False)
    for row, src in zip(axes, srcs):
        col = COLORS.get(src.label, "k")
        spr = src.order.samples_per_rev
        raw = src.order.values[: raw_revs * spr]
        raw = raw - src.order.values.mean()
        row[0].plot(raw.real * UM, raw.imag * UM, color=col, lw=0.6)
        _equal_limits(row[0], raw)
        row[0].set_title(f"{src.label}: raw orbit ({raw_revs} rev)")
        n_show = int(min(src.defect.size, 2 * src.cage.period_samples))
        dz = src.defect[:n_show]
        row[1].plot(dz.real * UM, dz.imag * UM, color=col, lw=0.5, alpha=0.8)
        _equal_limits(row[1], dz)
        row[1].set_title(f"non-synchronous, ≤ {d.settings.band_harmonics} harmonics")
        pat = src.cage.pattern
        closed = np.concatenate([pat, pat[:1]])
        row[2].plot(closed.real * UM, closed.imag * UM, color=col, lw=1.2)
        ex, ey = _ellipse_xy(src)
        row[2].plot(ex * UM, ey * UM, color="0.3", lw=0.8, ls="--", label="PCA ellipse")
        e = src.ellipse
        r = e.semi_major_axis_m * UM
        row[2].annotate("", xy=(r * math.cos(e.direction_rad), r * math.sin(e.direction_rad)),
                        xytext=(0, 0), arrowprops=dict(arrowstyle="->", color="k", lw=1.4))
        _equal_limits(row[2], pat, ex + 1j * ey)
        row[2].set_title(f"cage-synchronous average: L = {r:.3g} µm, axis {e.axis_deg:.0f}°")
        row[2].legend(loc="lower right", fontsize=8)
        for ax in row:
            ax.set_xlabel("X (µm)")
            ax.set_ylabel("Y (µm)")
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    return fig


def projection_figure(d: Diagnosis, title: str = "") -> Figure:
    """Fig. 21: the cage-synchronous average projected on its principal direction over one cage
    period (N_b element passes), per source."""
    fig, ax = plt.subplots(figsize=(10, 3.6))
    for src in _sources(d):
        e = src.ellipse
        pat = src.cage.pattern - src.cage.pattern.mean()
        z = pat.real * math.cos(e.direction_rad) + pat.imag * math.sin(e.direction_rad)
        revs = np.arange(z.size) / src.cage.samples_per_period * (
            src.cage.period_samples / src.order.samples_per_rev)
        probe = src.label == "probes"
        ax.plot(revs, z * UM, color=COLORS.get(src.label, "k"), lw=0.9 if probe else 1.4,
                ls="--" if probe else "-", label=f"{src.label} (+ towards {e.direction_deg:.0f}°)",
                zorder=3 if probe else 2)
    f0 = d.fault_order_used
    ax.set_xlabel("shaft revolutions (one cage period)")
    ax.set_ylabel("displacement on principal direction (µm)")
    ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.0, 1.0))
    ax.set_title(title or f"defect-linked displacement, fault order {f0:.3f}")
    fig.tight_layout()
    return fig


def spectrum_figure(d: Diagnosis, title: str = "") -> Figure:
    """Order spectra (Welch PSD of X + iY, ± orders) of the non-synchronous orbit and of its
    cage-synchronous average, fault harmonics marked (Fig. 18)."""
    srcs = _sources(d)
    f0 = d.fault_order_used
    kmax = max(d.settings.indicator_harmonics + (1,))
    lim = (kmax + 1) * f0
    fig, axes = plt.subplots(len(srcs), 1, figsize=(11, 3.6 * len(srcs)), squeeze=False)
    for ax, src in zip(axes[:, 0], srcs):
        sp, cs = src.spectrum, src.cage_spectrum
        sel = np.abs(sp.orders) <= lim
        floor = max(float(np.max(sp.psd[sel])) * 1e-9, 1e-40)
        sel_c = np.abs(cs.orders) <= lim
        ax.semilogy(cs.orders[sel_c], np.maximum(cs.psd[sel_c], floor) * UM ** 2,
                    color=COLORS.get(src.label, "k"), lw=0.8, alpha=0.9,
                    label=f"after cage-synchronous average (FTF {d.cage_order:.4f})")
        ax.semilogy(sp.orders[sel], np.maximum(sp.psd[sel], floor) * UM ** 2, color="0.35",
                    lw=0.6, alpha=0.7, label="non-synchronous orbit")
        for k in range(1, kmax + 1):
            used = k in d.settings.indicator_harmonics
            for sgn in (1, -1):
                ax.axvline(sgn * k * f0, color="#e67e22" if used else "0.6", lw=0.7,
                           ls="-" if used else ":", alpha=0.45, zorder=0)
        ax.set_xlim(-lim, lim)
        ax.set_xlabel("order (negative: backward whirl)")
        ax.set_ylabel("PSD (µm²/order)")
        ax.set_title(f"{src.label}: fault harmonics ±k·{f0:.3f} (orange: used in I)")
        ax.legend(fontsize=8, loc="upper right")
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    return fig


def harmonics_figure(runs: Sequence[tuple[str, Diagnosis]], title: str = "") -> Figure:
    """Mean energy (S⁺ + S⁻)/2 per fault harmonic (µm²), one group of bars per run, one panel
    per source (Fig. 23–24)."""
    n_src = max(len(_sources(d)) for _, d in runs)
    fig, axes = plt.subplots(1, n_src, figsize=(6.2 * n_src, 3.8), squeeze=False)
    width = 0.8 / len(runs)
    for j in range(n_src):
        ax = axes[0, j]
        label = None
        for i, (name, d) in enumerate(runs):
            srcs = _sources(d)
            if j >= len(srcs):
                continue
            src = srcs[j]
            label = src.label
            ks = [k for k, _, _ in src.indicator.harmonics]
            unit = src.indicator.energy_unit_m2
            e = [(sp + sm) / 2 / unit for _, sp, sm in src.indicator.harmonics]
            ax.bar(np.array(ks) + (i - (len(runs) - 1) / 2) * width, np.maximum(e, 1e-12),
                   width=width, label=name)
        ax.set_yscale("log")
        ax.set_xlabel("harmonic k of the fault order")
        ax.set_ylabel("(S⁺ + S⁻)/2 (µm²)")
        ax.set_title(label or "")
        ax.legend(fontsize=8)
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    return fig


def indicators_figure(runs: Sequence[tuple[str, Diagnosis]], title: str = "") -> Figure:
    """Semi-major axis L (µm, Fig. 22) and spectral indicator I (Fig. 25) per run and source."""
    fig, (ax_l, ax_i) = plt.subplots(1, 2, figsize=(11, 3.6))
    names = [n for n, _ in runs]
    x = np.arange(len(runs))
    labels = ["angle sensors", "probes"]
    width = 0.38
    for j, lab in enumerate(labels):
        ls, is_ = [], []
        for _, d in runs:
            src = d.angle if lab == "angle sensors" else d.probes
            ls.append(src.ellipse.semi_major_axis_m * UM if src else np.nan)
            is_.append(src.indicator.value if src else np.nan)
        if all(np.isnan(ls)):
            continue
        off = (j - 0.5) * width
        for ax, vals, fmt in ((ax_l, ls, "{:.3g}"), (ax_i, is_, "{:.3g}")):
            bars = ax.bar(x + off, vals, width=width, color=COLORS[lab], label=lab)
            ax.bar_label(bars, labels=[fmt.format(v) for v in vals], fontsize=7, padding=2)
    for ax, what in ((ax_l, "L = √(2λ) (µm)"), (ax_i, "I = Σ log(1 + (S⁺+S⁻)/2)")):
        ax.set_xticks(x, names)
        ax.set_ylabel(what)
        ax.legend(fontsize=8)
    ax_l.set_title("orbit ellipse semi-major axis")
    ax_i.set_title("spectral indicator (harmonics 2–10, µm²)")
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    return fig


def orbit_time_figure(orbit: Orbit, revs: float = 4.0, title: str = "") -> Figure:
    """``orbitrig orbit --plot``: X(t), Y(t) over the first revolutions and the (X, Y) orbit over
    the whole record (µm)."""
    v = orbit.longest_valid()
    t, x, y, th = orbit.t[v], orbit.x[v], orbit.y[v], orbit.theta0[v]
    n = int(np.searchsorted(np.abs(th - th[0]), revs * 2 * np.pi)) or t.size
    fig = plt.figure(figsize=(12, 4.2))
    ax_t = fig.add_subplot(1, 2, 1)
    ax_t.plot(t[:n] - t[0], x[:n] * UM, lw=0.7, label="X")
    ax_t.plot(t[:n] - t[0], y[:n] * UM, lw=0.7, label="Y")
    ax_t.set_xlabel(f"time (s) from {t[0]:.3f} s")
    ax_t.set_ylabel("displacement (µm)")
    ax_t.legend(fontsize=8)
    ax_t.set_title(f"first {revs:g} revolutions")
    ax_o = fig.add_subplot(1, 2, 2)
    step = max(1, t.size // 40000)
    ax_o.plot(x[::step] * UM, y[::step] * UM, lw=0.3, color=COLORS["angle sensors"])
    _equal_limits(ax_o, x + 1j * y)
    ax_o.set_xlabel("X (µm)")
    ax_o.set_ylabel("Y (µm)")
    ax_o.set_title(f"orbit, {orbit.duration_s:.1f} s, sensors {', '.join(orbit.sensors)}")
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    return fig

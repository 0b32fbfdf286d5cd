"""Figures of the envelope diagnosis (matplotlib, Agg backend): the fast kurtogram with the band
chosen, and the squared-envelope spectrum against shaft order with the test bearing's fault
bands drawn (inner, outer, element, cage: their first harmonics; shaft-order sidebands of the
rotating ring's). Render one with :func:`orbitrig.analysis.plots.png_bytes`.
"""

from __future__ import annotations

import math

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402

from orbitrig.analysis.bearing_faults import EnvelopeResult  # noqa: E402
from orbitrig.analysis.kurtogram import Kurtogram  # noqa: E402

#: one colour per fault kind
FAULT_COLORS = {"inner": "#c0392b", "outer": "#1f5fa8", "element": "#27864a", "cage": "#8e44ad"}


def kurtogram_figure(k: Kurtogram, title: str = "") -> Figure:
    """Spectral kurtosis over frequency (x, kHz) and level (y, top = the whole band), the band
    chosen outlined."""
    fig, ax = plt.subplots(figsize=(8.0, 3.6))
    nyq = k.fs / 2
    vmax = float(np.nanmax(k.kurtosis)) if np.isfinite(np.nanmax(k.kurtosis)) else 1.0
    for r, nb in enumerate(k.n_bands):
        edges = np.linspace(0, nyq, int(nb) + 1) / 1e3
        vals = np.clip(k.kurtosis[r, : int(nb)], 0, None)[None, :]
        ax.pcolormesh(edges, [r - 0.5, r + 0.5], vals, cmap="viridis", vmin=0,
                      vmax=max(vmax, 1e-6), shading="flat")
    row = int(np.argmin(np.abs(k.levels - k.level)))
    lo, hi = k.band_hz[0] / 1e3, k.band_hz[1] / 1e3
    ax.plot([lo, hi, hi, lo, lo], [row - 0.5, row - 0.5, row + 0.5, row + 0.5, row - 0.5],
            color="#ff5a36", lw=2)
    ax.set_yticks(range(len(k.levels)))
    ax.set_yticklabels([f"{lv:.1f}" for lv in k.levels])
    ax.invert_yaxis()
    ax.set_xlabel("frequency (kHz)")
    ax.set_ylabel("level")
    sm = plt.cm.ScalarMappable(cmap="viridis", norm=plt.Normalize(0, max(vmax, 1e-6)))
    fig.colorbar(sm, ax=ax, label="spectral kurtosis")
    ax.set_title(title or f"fast kurtogram: {k.band_hz[0]:.0f}-{k.band_hz[1]:.0f} Hz, "
                          f"kurtosis {k.kurtosis_max:.2f}")
    fig.tight_layout()
    return fig


def envelope_spectrum_figure(r: EnvelopeResult, title: str = "", harmonics: int = 4) -> Figure:
    """The squared-envelope spectrum (dB above its running median) against shaft order, with the
    theoretical fault bands (± the search range around each harmonic, shaded), the orders found
    (dashed) and the shaft-order sidebands of the rotating ring's harmonics (dotted)."""
    fig, ax = plt.subplots(figsize=(9.0, 3.8))
    o, lvl = r.spectrum.orders, r.levels_db
    ax.plot(o, lvl, color="0.25", lw=0.8)
    top = float(o[-1])
    lo, hi = 1 - r.settings.search, 1 + r.settings.search
    for e in r.evidence:
        c = FAULT_COLORS[e.fault]
        for h in range(1, harmonics + 1):
            if h * e.theoretical * lo > top:
                break
            ax.axvspan(h * e.theoretical * lo, h * e.theoretical * hi, color=c, alpha=0.12,
                       lw=0, label=f"{e.fault} ({e.theoretical:.3f})" if h == 1 else None)
            ax.axvline(h * e.order, color=c, lw=1.1 if e.detected else 0.6,
                       ls="--" if e.detected else ":", alpha=0.9 if e.detected else 0.5)
            if e.fault == r.rotating_ring and e.detected:
                for s in (-1.0, 1.0):
                    ax.axvline(h * e.order + s, color=c, lw=0.6, ls=":")
    thr = r.settings.threshold_db
    ax.axhline(thr, color="#e6a700", lw=0.8, ls="-.", label=f"{thr:.0f} dB")
    ax.set_xlim(0, top)
    ax.set_xlabel("shaft order")
    ax.set_ylabel("level above local median (dB)")
    called = ", ".join(f"{e.fault} {e.snr_db:.0f} dB" for e in r.faults) or "no fault called"
    ax.set_title(title or f"{r.channel}: squared-envelope spectrum, band {r.band_hz[0]:.0f}-"
                          f"{r.band_hz[1]:.0f} Hz ({called})")
    ax.legend(loc="upper right", fontsize=8, ncol=3)
    ylo = float(np.nanpercentile(lvl, 1))
    ax.set_ylim(min(-3.0, ylo), max(15.0, float(np.nanmax(lvl)) + 3 if math.isfinite(
        float(np.nanmax(lvl))) else 15.0))
    fig.tight_layout()
    return fig

"""The data of the view's analysis figures, from the pipeline's diagnosis of a window of the
recording (:func:`orbitrig.host.pipeline.diagnose` on :meth:`Follower.window`): the same
figures as the HTML report (:mod:`orbitrig.host.report`) — orbits, the cage-synchronous
average with its PCA ellipse, the projection on the defect's axis, the order spectra with the
fault harmonics, the energy per harmonic — as JSON arrays the page draws with Plotly, so they
can be zoomed and panned. Lengths in µm, energies in µm², orders in events per revolution.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from orbitrig.fpga.errors import OrbitrigError
from orbitrig.host.view.follow import CURVE_POINTS, Follower, _list, decimate_stride

UM = 1e6
#: revolutions of the raw orbit shown (as the report)
RAW_REVS = 3


def _xy(z: np.ndarray, points: int = CURVE_POINTS) -> dict[str, list[float | None]]:
    st = decimate_stride(z.size, points)
    zz = np.asarray(z)[::st]
    return {"x": _list(zz.real * UM), "y": _list(zz.imag * UM)}


def _source(src: Any, d: Any) -> dict[str, Any]:
    """One source's figures (angle sensors or probes)."""
    spr = src.order.samples_per_rev
    raw = src.order.values[: RAW_REVS * spr]
    raw = raw - src.order.values.mean()
    n_show = int(min(src.defect.size, 2 * src.cage.period_samples))
    pat = src.cage.pattern
    e = src.ellipse
    u = np.linspace(0, 2 * math.pi, 200)
    a, b = e.semi_major_axis_m, e.semi_minor_axis_m
    c, s = math.cos(e.direction_rad), math.sin(e.direction_rad)
    m = pat.mean()
    ell = (a * np.cos(u) * c - b * np.sin(u) * s + m.real) + \
        1j * (a * np.cos(u) * s + b * np.sin(u) * c + m.imag)
    centred = pat - pat.mean()
    proj = centred.real * c + centred.imag * s
    revs = np.arange(proj.size) / src.cage.samples_per_period * (
        src.cage.period_samples / spr)
    f0 = d.fault_order_used
    kmax = max(d.settings.indicator_harmonics + (1,))
    lim = (kmax + 1) * f0
    sp, cs = src.spectrum, src.cage_spectrum
    sel, sel_c = np.abs(sp.orders) <= lim, np.abs(cs.orders) <= lim
    floor = max(float(np.max(sp.psd[sel])) * 1e-9, 1e-40) if np.any(sel) else 1e-40
    unit = d.settings.energy_unit_m2
    return {
        "label": src.label,
        "semi_major_axis_um": e.semi_major_axis_m * UM,
        "semi_minor_axis_um": e.semi_minor_axis_m * UM,
        "axis_deg": e.axis_deg, "direction_deg": e.direction_deg, "sided": bool(e.sided),
        "indicator": src.indicator.value, "fault_order_estimated": src.fault.estimated,
        "raw": _xy(raw), "defect": _xy(src.defect[:n_show]),
        "cage": _xy(np.concatenate([pat, pat[:1]])), "ellipse": _xy(ell),
        "arrow": [a * c * UM, a * s * UM],
        "projection": {"revs": _list(revs), "um": _list(proj * UM)},
        "spectrum": {"orders": _list(sp.orders[sel]),
                     "psd": _list(np.maximum(sp.psd[sel], floor) * UM ** 2),
                     "cage_orders": _list(cs.orders[sel_c]),
                     "cage_psd": _list(np.maximum(cs.psd[sel_c], floor) * UM ** 2)},
        "harmonics": [[int(k), sp_ / unit, sm / unit] for k, sp_, sm in src.indicator.harmonics],
    }


def analysis(follower: Follower, t0: float, t1: float) -> dict[str, Any]:
    """Diagnose ``[t0, t1]`` s of the recording (at most ``MAX_WINDOW_S``: the end is kept) and
    return the figures' data; ``{"error": message}`` when the window cannot be diagnosed (too
    short, the shaft not turning, fewer than three sensors)."""
    from orbitrig.host import pipeline

    arrays = follower.window(t0, t1, probes=True)
    table = follower.table if follower.table is not None else "none"
    try:
        run = pipeline.diagnose(arrays, table)
    except (OrbitrigError, ValueError, IndexError) as exc:
        first = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        return {"error": f"{first}", "t0": arrays_t0(arrays, t0, t1), "t1": t1}
    d = run.diagnosis
    srcs = [d.angle] + ([d.probes] if d.probes is not None else [])
    f0 = d.fault_order_used
    return {
        "t0": arrays_t0(arrays, t0, t1), "t1": t1,
        "summary": {k: run.summary[k] for k in (
            "fault_order_theoretical", "fault_order_estimated", "fault_detected", "cage_order",
            "semi_major_axis_m", "spectral_indicator", "speed_rpm", "duration_s", "n_revs",
            "bearing", "ring", "calibration")},
        "cage_periods": int(d.angle.cage.n_periods),
        "fault_order_used": f0,
        "indicator_harmonics": list(d.settings.indicator_harmonics),
        "band_harmonics": d.settings.band_harmonics,
        "notes": list(d.notes),
        "sources": [_source(s, d) for s in srcs],
    }


def arrays_t0(arrays: Any, t0: float, t1: float) -> float:
    """The window's actual start (s) after the :data:`MAX_WINDOW_S` cap."""
    return float(t1 - arrays.duration_s) if arrays.duration_s else t0


def cage_orbit(follower: Follower, t_end: float) -> dict[str, Any]:
    """The cage-synchronous orbit of the angle sensors over the last ``MAX_WINDOW_S`` seconds
    before ``t_end`` (it builds up as the recording grows: more cage periods averaged)."""
    from orbitrig.host import pipeline
    from orbitrig.host.options import DiagnosisOptions

    arrays = follower.window(0.0, t_end, probes=False)
    table = follower.table if follower.table is not None else "none"
    try:
        run = pipeline.diagnose(arrays, table, DiagnosisOptions(use_probes=False))
    except (OrbitrigError, ValueError, IndexError) as exc:
        first = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        return {"error": f"not yet: {first}", "t_end": t_end}
    d = run.diagnosis
    src = _source(d.angle, d)
    return {"t_end": t_end, "t0": arrays_t0(arrays, 0.0, t_end),
            "cage_periods": int(d.angle.cage.n_periods), "cage": src["cage"],
            "ellipse": src["ellipse"], "arrow": src["arrow"],
            "semi_major_axis_um": src["semi_major_axis_um"], "axis_deg": src["axis_deg"],
            "indicator": src["indicator"], "fault_order_used": d.fault_order_used,
            "fault_detected": bool(d.fault.detected)}

"""The diagnosis chain on arrays (paper §4.6–4.9): orbit → order domain → revolution-synchronous
average removed → fault order found → cage-synchronous average → PCA ellipse and spectral
indicator; the same for the probe orbit, on the same angle grid, for comparison.

Which signal feeds which figure (documented in docs/explanation/diagnosis-chain.md):

- the non-synchronous residual (orbit minus its revolution average) gives the fault order and
  the Welch PSD, hence the spectral indicator I (Fig. 23–25);
- its cage-synchronous average (period N_b/f̂0 revolutions) isolates the defect-linked motion
  of each rolling element; its PCA gives L = √(2λ), the defect's axis and the side of the
  larger excursions along it (Fig. 20–22).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy import fft as sfft

from orbitrig.analysis.errors import SignalError
from orbitrig.analysis.indicators import (ENERGY_UNIT_M2, Ellipse, SpectralIndicator, pca_ellipse,
                                 spectral_indicator)
from orbitrig.analysis.orbit import Orbit, resample_signal
from orbitrig.analysis.angular_resampling import AngleGrid, OrderSignal, angle_grid, resample_on
from orbitrig.analysis.fault_order import (DETECT_RATIO, FaultOrderEstimate, cage_order,
                                           estimate_fault_order)
from orbitrig.analysis.order_filters import anti_alias_xy, lowpass_dft, lowpass_orders, notch
from orbitrig.analysis.order_spectrum import OrderSpectrum, order_psd
from orbitrig.analysis.synchronous_average import (PeriodicAverage, periodic_average,
                                                   synchronous_average)
from orbitrig.analysis.probes import ProbeOrbit, find_resonances


@dataclass
class Settings:
    """What the chain needs beyond the signals.

    ``fault_order``: theoretical f0 (orders, from ``orbitrig.fpga.rig.Bearing.fault_order``);
    ``n_elements``: N_b; ``samples_per_rev``: angle grid (default: the orbit's samples per
    revolution, i.e. the edge density, rounded to even); ``search_halfwidth`` δ (orders,
    default 3 % of f0); ``search_harmonics`` and ``fault_method`` for the fault-order search;
    ``indicator_harmonics`` (default 2..10, as Fig. 25); ``segment_revs``: Welch segment length;
    ``band_harmonics``: the defect component shown in plots is band-limited to
    (band_harmonics + ½)·f̂0; ``orbit_notch_hz``/``probe_notch_hz``: fixed resonance bands
    (Hz) removed before resampling (§4.7); ``probe_notch_hz="auto"`` finds the probes'
    resonances by comparison with the angle sensors
    (:func:`orbitrig.analysis.probes.find_resonances`)."""

    fault_order: float
    n_elements: int
    samples_per_rev: int | None = None
    search_halfwidth: float | None = None
    search_harmonics: tuple[int, ...] = tuple(range(1, 11))
    fault_method: str | int = "comb"
    indicator_harmonics: tuple[int, ...] = tuple(range(2, 11))
    segment_revs: float = 16.0
    band_harmonics: int = 10
    orbit_notch_hz: tuple[tuple[float, float], ...] = ()
    probe_notch_hz: tuple[tuple[float, float], ...] | str = "auto"
    energy_unit_m2: float = ENERGY_UNIT_M2


@dataclass
class SourceResult:
    """The chain's products for one source of orbit (angle sensors or probes).

    ``order``: the complex orbit X + iY on the angle grid; ``sync``: its revolution average
    (one revolution); ``residual``: order − sync repeated; ``defect``: the residual band-limited
    to the fault harmonics; ``cage``: the cage-synchronous average of the residual; ``spectrum``
    / ``cage_spectrum``: Welch PSDs of residual and cage average; ``ellipse`` (of the cage
    average) and ``indicator`` (of the residual spectrum); ``fault``: this source's own
    fault-order estimate."""

    label: str
    order: OrderSignal
    sync: np.ndarray
    residual: np.ndarray
    defect: np.ndarray
    cage: PeriodicAverage
    spectrum: OrderSpectrum
    ellipse: Ellipse
    ellipse_residual: Ellipse
    indicator: SpectralIndicator
    fault: FaultOrderEstimate
    segment_revs: float = 16.0
    _cage_spectrum: OrderSpectrum | None = field(default=None, repr=False)

    @property
    def cage_spectrum(self) -> OrderSpectrum:
        """Welch PSD of the cage-synchronous average repeated over the record (for Fig. 18;
        computed when first asked for)."""
        if self._cage_spectrum is None:
            self._cage_spectrum = order_psd(self.cage.on_grid, self.order.samples_per_rev,
                                            self.segment_revs)
        return self._cage_spectrum

    def summary(self) -> dict[str, Any]:
        """The source's results as plain numbers (SI units; energies in m²)."""
        return {
            "semi_major_axis_m": self.ellipse.semi_major_axis_m,
            "semi_minor_axis_m": self.ellipse.semi_minor_axis_m,
            "axis_deg": self.ellipse.axis_deg,
            "direction_deg": self.ellipse.direction_deg,
            "excursion_skewness": self.ellipse.skewness,
            "excursions_sided": self.ellipse.sided,
            "lambda_max_m2": self.ellipse.lambda_max,
            "semi_major_axis_residual_m": self.ellipse_residual.semi_major_axis_m,
            "spectral_indicator": self.indicator.value,
            "harmonic_energy": [[k, sp, sm] for k, sp, sm in self.indicator.harmonics],
            "fault_order_estimated": self.fault.estimated,
            "sync_rms_m": float(np.sqrt(np.mean(np.abs(self.sync - self.sync.mean()) ** 2))),
            "residual_rms_m": float(np.sqrt(np.mean(np.abs(self.residual) ** 2))),
        }


@dataclass
class Diagnosis:
    """The whole diagnosis: the fault order (from the angle sensors), the cage order and the
    per-source results."""

    fault: FaultOrderEstimate
    cage_order: float
    settings: Settings
    angle: SourceResult
    probes: SourceResult | None = None
    notes: list[str] = field(default_factory=list)
    fault_order_used: float = 0.0
    probe_notch_hz: tuple[tuple[float, float], ...] = ()

    def summary(self) -> dict[str, Any]:
        """What ``orbitrig diagnose --json`` prints (SI units; energies in m²)."""
        a = self.angle.summary()
        out = {
            "fault_order_theoretical": self.fault.theoretical,
            "fault_order_estimated": self.fault.estimated,
            "fault_order_method": self.fault.method,
            "fault_detected": self.fault.detected,
            "fault_peak_ratio": self.fault.peak_ratio,
            "fault_order_used": self.fault_order_used,
            "slip": self.fault.slip,
            "cage_order": self.cage_order,
            "n_elements": self.settings.n_elements,
            "semi_major_axis_m": a["semi_major_axis_m"],
            "axis_deg": a["axis_deg"],
            "direction_deg": a["direction_deg"],
            "excursions_sided": a["excursions_sided"],
            "spectral_indicator": a["spectral_indicator"],
            "harmonic_energy": a["harmonic_energy"],
            "energy_unit_m2": self.settings.energy_unit_m2,
            "n_revs": self.angle.order.n_revs,
            "samples_per_rev": self.angle.order.samples_per_rev,
            "angle_sensors": a,
        }
        if self.probes is not None:
            out["probes"] = self.probes.summary()
            out["probes"]["notch_hz"] = [list(b) for b in self.probe_notch_hz]
        out["notes"] = list(self.notes)
        return out


def default_samples_per_rev(orbit: Orbit) -> int:
    """Samples per revolution matching the orbit's sample density (even, ≥ 64)."""
    s = orbit.longest_valid()
    th = orbit.theta0[s]
    revs = abs(float(th[-1] - th[0])) / (2 * math.pi)
    if revs <= 0:
        raise SignalError("the shaft does not turn in this recording (θ0 is constant)")
    spr = int(round((th.size - 1) / revs / 2)) * 2
    return max(spr, 64)


def _order_residual(label: str, grid: AngleGrid, t: np.ndarray, z: np.ndarray
                    ) -> tuple[OrderSignal, np.ndarray, np.ndarray]:
    """Angle-domain orbit, its revolution average and the non-synchronous residual."""
    osig = resample_on(grid, t, z, name=label)
    if osig.direction < 0:
        # keep positive orders = whirl in the sense of rotation
        osig = osig.with_values(np.conj(osig.values))
    sync, resid = synchronous_average(osig.values, grid.samples_per_rev)
    return osig, sync, resid


def _source(label: str, grid: AngleGrid, t: np.ndarray, z: np.ndarray, settings: Settings,
            fault_order: float | None, skip_orders: tuple[tuple[float, float], ...] = (),
            done: tuple[tuple[OrderSignal, np.ndarray, np.ndarray], OrderSpectrum] | None = None
            ) -> tuple[SourceResult, float]:
    """The chain for one source; ``done``: its order-domain residual and PSD when they are
    already known (the probes' first pass, when no notch changed them)."""
    spr = grid.samples_per_rev
    osig, sync, resid = done[0] if done is not None else _order_residual(label, grid, t, z)
    # harmonics whose search band falls in a notched band cannot vote for the fault order
    delta = settings.search_halfwidth or 0.03 * settings.fault_order
    ks = tuple(k for k in settings.search_harmonics
               if not any(k * (settings.fault_order - delta) < hi and
                          k * (settings.fault_order + delta) > lo for lo, hi in skip_orders))
    # one DFT of the residual serves the fault-order spectrum and the defect's band limit
    dft = sfft.fft(resid)
    own = estimate_fault_order(resid, spr, settings.fault_order, settings.search_halfwidth,
                               ks or settings.search_harmonics, settings.fault_method, 8, dft)
    if fault_order is not None:
        f0 = fault_order
    else:
        # no peak stands out (a healthy bearing): measure at the theoretical order instead of
        # at whichever noise peak won
        f0 = own.estimated if own.detected else settings.fault_order
    cage = periodic_average(resid, spr / cage_order(f0, settings.n_elements))
    spectrum = done[1] if done is not None else order_psd(resid, spr, settings.segment_revs)
    defect = lowpass_dft(dft, spr, (settings.band_harmonics + 0.5) * f0)
    res = SourceResult(
        label=label, order=osig, sync=sync, residual=resid, defect=defect, cage=cage,
        spectrum=spectrum,
        ellipse=pca_ellipse(cage.pattern.real, cage.pattern.imag),
        ellipse_residual=pca_ellipse(defect.real, defect.imag),
        indicator=spectral_indicator(spectrum, f0, settings.indicator_harmonics,
                                     energy_unit_m2=settings.energy_unit_m2),
        fault=own, segment_revs=settings.segment_revs)
    return res, f0


def diagnose(orbit: Orbit, settings: Settings, probes: ProbeOrbit | None = None) -> Diagnosis:
    """Run the chain on a reconstructed orbit (and optionally the probe orbit): see the module
    docstring. Uses the longest stretch of valid orbit samples; with probes, the stretch both
    cover, on one angle grid (θ0 of the angle sensors as the reference for both)."""
    notes: list[str] = []
    sl = orbit.longest_valid()
    if sl.stop - sl.start < orbit.t.size:
        notes.append(f"edge gaps: using the longest valid stretch, "
                     f"{orbit.t[sl.stop - 1] - orbit.t[sl.start]:.2f} s of "
                     f"{orbit.duration_s:.2f} s")
    spr = settings.samples_per_rev or default_samples_per_rev(orbit)
    t = orbit.t[sl]
    span = (float(t[0]), float(t[-1]))
    if probes is not None:
        span = (max(span[0], float(probes.t[0])), min(span[1], float(probes.t[-1])))
    grid = angle_grid(t, orbit.theta0[sl], spr, span, name="θ0 of the orbit")
    x, y = orbit.x[sl], orbit.y[sl]
    if settings.orbit_notch_hz:
        x = notch(x, orbit.rate_hz, settings.orbit_notch_hz)
        y = notch(y, orbit.rate_hz, settings.orbit_notch_hz)
    angle, f0 = _source("angle sensors", grid, t, x + 1j * y, settings, None)
    prob = None
    bands: tuple[tuple[float, float], ...] = ()
    if probes is not None:
        rev_hz = 1.0 / np.diff(grid.t[::spr])
        speed = (float(rev_hz.min()), float(rev_hz.max()))
        # nothing above the angle grid's Nyquist order may fold back into the orders
        limited = anti_alias_xy(probes.t, probes.x, probes.y, 0.8 * spr / 2 * speed[0])
        pt, pz = limited.t, limited.values
        fs = (pt.size - 1) / float(pt[-1] - pt[0])
        first = None
        if settings.probe_notch_hz == "auto":
            first_res = _order_residual("probes", grid, pt, pz)
            first = (first_res, order_psd(first_res[2], spr, settings.segment_revs))
            found = find_resonances(first[1], angle.spectrum, speed, max_order=0.7 * spr / 2)
            bands = tuple((lo, min(hi, 0.49 * fs)) for lo, hi in found if lo < 0.49 * fs)
            if bands:
                notes.append("probe resonance removed (found where the probes exceed the angle "
                             "sensors): " + ", ".join(f"{lo:.0f}-{hi:.0f} Hz" for lo, hi in bands))
        elif isinstance(settings.probe_notch_hz, str):
            raise SignalError(f"probe_notch_hz '{settings.probe_notch_hz}': use \"auto\" or a "
                              "sequence of (low, high) bands in Hz")
        else:
            bands = tuple((lo, hi) for lo, hi in settings.probe_notch_hz)
        if bands:
            pz = limited.notch(fs, bands)
        skip = tuple((lo / speed[1], hi / speed[0]) for lo, hi in bands)
        # without a notch the first pass already is the probes' order-domain residual and PSD
        prob, _ = _source("probes", grid, pt, pz, settings, f0, skip,
                          done=first if not bands else None)
    e = angle.ellipse
    if angle.fault.detected and e.sided:
        notes.append(f"defect axis {e.axis_deg:.1f}° (the defect lies on it); the larger "
                     f"excursions, towards {e.direction_deg:.0f}°, point towards the defect or "
                     "away from it depending on which ring carries it and which turns with the "
                     "shaft (docs/explanation/diagnosis-chain.md)")
    if not angle.fault.detected:
        notes.append(f"no fault peak stands out near order {settings.fault_order:.3f} "
                     f"(peak ratio {angle.fault.peak_ratio:.1f} < {DETECT_RATIO:g}): indicators "
                     "are measured at the theoretical order")
    return Diagnosis(fault=angle.fault, cage_order=cage_order(f0, settings.n_elements),
                     settings=settings, angle=angle, probes=prob, notes=notes,
                     fault_order_used=f0, probe_notch_hz=bands)


def compare_with_truth(source: SourceResult, t: np.ndarray, x: np.ndarray, y: np.ndarray,
                       max_order: float) -> dict[str, Any]:
    """How well a source's non-synchronous orbit matches a known motion (emulated recordings).

    The truth (``t`` s, ``x``, ``y`` m) is taken at the same instants as the source's angle
    grid, its revolution average removed the same way, and both are band-limited to
    |order| ≤ ``max_order`` (what the edge rate resolves). Returns ``correlation`` (real inner
    product of the two complex signals, normalised), ``rms_error_rel`` (RMS of the difference
    over the truth's RMS) and ``truth_rms_m``."""
    o = source.order
    spr = o.samples_per_rev
    zt = resample_signal(t, np.asarray(x, float) + 1j * np.asarray(y, float), o.t, "cubic",
                         "truth")
    if o.direction < 0:
        zt = np.conj(zt)
    _, rt = synchronous_average(zt, spr)
    rt = lowpass_orders(rt, spr, max_order)
    re = lowpass_orders(source.residual, spr, max_order)
    num = float(np.real(np.einsum("i,i->", np.conj(rt), re)))
    den = float(np.linalg.norm(rt) * np.linalg.norm(re))
    truth_rms = float(np.sqrt(np.mean(np.abs(rt) ** 2)))
    return {"correlation": num / den if den > 0 else 0.0,
            "rms_error_rel": float(np.sqrt(np.mean(np.abs(re - rt) ** 2))) / truth_rms
            if truth_rms > 0 else float("inf"),
            "truth_rms_m": truth_rms, "max_order": float(max_order)}

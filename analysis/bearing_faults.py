"""Bearing-fault decisions from the envelope spectrum: the classical envelope diagnosis.

The chain (:func:`envelope_diagnosis`): fast kurtogram → demodulation band (or the user's band)
→ squared-envelope spectrum against shaft order (:mod:`orbitrig.analysis.envelope`) → one
decision per fault kind of the test bearing:

========  =================================  ==============================================
fault     fundamental (shaft orders)         sidebands looked for
========  =================================  ==============================================
inner     BPFI = N/2·(1 + ρ)                 ±1 shaft order when the inner ring rotates (the
                                             defect turns through the load zone once per
                                             revolution), else none
outer     BPFO = N/2·(1 − ρ)                 none when the outer ring is stationary (the
                                             defect stays where it is), else ±1 shaft order
element   2·BSF (a defect strikes both       ±FTF (the element turns with the cage)
          races once per spin)
cage      FTF                                none
========  =================================  ==============================================

with ρ = d/D·cos φ (:meth:`orbitrig.fpga.rig.Bearing.orders`). The envelope spectrum's level
is read against its running median (``median_orders`` wide): a line "stands out" when it is at
least ``threshold_db`` above it. The fundamental is searched within ±``search`` (relative) of
its theoretical order — rolling elements slip, and a nominal speed is not the true one — as the
order whose first ``n_harmonics`` harmonics stand out most together; each harmonic is then read
within ±``tolerance_bins`` bins of its multiple. A fault is called when at least
``min_harmonics`` + 1 of those harmonics stand out, or ``min_harmonics`` by ``strong_db`` on
average (two lines 10 dB up can be a chance alignment in the forest of shaft harmonics and
sidebands of a real envelope spectrum; three, or two 15 dB up, are not). Harmonics that fall
on a shaft harmonic (within two bins of an integer order) are not counted: those lines come
from unbalance, misalignment or the electrical supply, not from the bearing. ``snr_db`` is the
mean level of the harmonics that stand out (of all of them when none does).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from orbitrig.analysis.envelope import (ShaftAngle, SquaredEnvelope, envelope_order_spectrum,
                                        level_db, squared_envelope)
from orbitrig.analysis.errors import SignalError
from orbitrig.analysis.kurtogram import DEFAULT_MAX_LEVEL, Kurtogram, fast_kurtogram
from orbitrig.analysis.order_spectrum import OrderSpectrum
from orbitrig.fpga.rig import Bearing

#: the fault kinds, in the order they are reported
FAULT_KINDS = ("inner", "outer", "element", "cage")


def fault_orders(bearing: Bearing) -> dict[str, float]:
    """Fundamental order of each fault kind of ``bearing`` (shaft orders, no slip)."""
    o = bearing.orders()
    return {"inner": o["bpfi"], "outer": o["bpfo"], "element": 2.0 * o["bsf"], "cage": o["ftf"]}


@dataclass(frozen=True)
class EnvelopeSettings:
    """Parameters of the envelope diagnosis (see the module docstring); ``band_hz``: a fixed
    demodulation band (None: the kurtogram's); ``max_level``: the kurtogram's depth;
    ``min_band_factor``: the band is at least this many times the highest fault frequency
    wide; ``min_frequency_hz``: the band starts at or above it (leaves the shaft harmonics
    out); ``segment_revs``: Welch segments of the envelope spectrum (revolutions)."""

    band_hz: tuple[float, float] | None = None
    max_level: int = DEFAULT_MAX_LEVEL
    min_band_factor: float = 3.0
    min_frequency_hz: float = 0.0
    segment_revs: float = 32.0
    search: float = 0.01
    n_harmonics: int = 4
    tolerance_bins: int = 1
    threshold_db: float = 10.0
    min_harmonics: int = 2
    strong_db: float = 15.0
    median_orders: float = 1.0


@dataclass(frozen=True)
class FaultEvidence:
    """One fault kind's decision: ``theoretical`` and found ``order`` of the fundamental,
    ``levels_db`` of its first harmonics above the local median (NaN where a harmonic is out
    of the spectrum or on a shaft harmonic), ``harmonics`` (how many stand out), ``snr_db``,
    ``sidebands`` (how many of the expected sidebands stand out, of ``sidebands_looked``),
    ``detected``."""

    fault: str
    theoretical: float
    order: float
    levels_db: tuple[float, ...]
    harmonics: int
    snr_db: float
    sidebands: int
    sidebands_looked: int
    detected: bool

    def summary(self) -> dict[str, Any]:
        """Plain numbers for JSON."""
        return {"fault": self.fault, "theoretical_order": self.theoretical,
                "order": self.order, "harmonics": self.harmonics, "snr_db": self.snr_db,
                "levels_db": [None if math.isnan(v) else round(v, 2) for v in self.levels_db],
                "sidebands": self.sidebands, "sidebands_looked": self.sidebands_looked,
                "detected": self.detected}


def _level_at(orders: np.ndarray, lvl: np.ndarray, at: float, tol: int) -> float:
    """Largest level within ±tol bins of the bin nearest ``at`` (NaN outside the spectrum)."""
    res = orders[1] - orders[0]
    i = int(round((at - orders[0]) / res))
    if i < 0 or i >= orders.size:
        return math.nan
    return float(lvl[max(i - tol, 0): i + tol + 1].max())


def _one_kind(kind: str, f0: float, o: np.ndarray, lvl: np.ndarray, ftf: float,
              excluded: np.ndarray, s: EnvelopeSettings, rotating: str = "inner"
              ) -> FaultEvidence:
    res = float(o[1] - o[0])
    h = np.arange(1, s.n_harmonics + 1)

    def blocked(a: np.ndarray) -> np.ndarray:
        out: np.ndarray = np.abs(a - np.round(a)) <= 2 * res
        if excluded.size:
            j = np.clip(np.searchsorted(excluded, a), 1, excluded.size - 1)
            near = np.minimum(np.abs(a - excluded[j - 1]), np.abs(a - excluded[j]))
            out |= near <= 2 * res
        return out

    step = res / (4 * s.n_harmonics)
    cand = np.arange(f0 * (1 - s.search), f0 * (1 + s.search) + step / 2, step)
    at = cand[:, None] * h[None, :]
    use = (at <= o[-1]) & ~blocked(at)
    score = np.clip(np.where(use, np.interp(at, o, lvl), 0.0), 0.0, None).sum(axis=1)
    best = float(cand[int(np.argmax(score))]) if score.max() > 0 else f0
    hb = h * best
    skip = (hb > o[-1]) | blocked(hb)
    arr = np.array([math.nan if sk else _level_at(o, lvl, a, s.tolerance_bins)
                    for a, sk in zip(hb, skip)])
    found = arr[np.isfinite(arr) & (arr >= s.threshold_db)]
    valid = arr[np.isfinite(arr)]
    snr = float(found.mean()) if found.size else (float(valid.mean()) if valid.size else 0.0)
    spacing = {rotating: 1.0, "element": ftf}.get(kind, 0.0)
    sb = looked = 0
    if spacing > 0:
        for a, v0 in zip(hb, arr):
            if not v0 >= s.threshold_db:
                continue
            for v in (_level_at(o, lvl, a - spacing, s.tolerance_bins),
                      _level_at(o, lvl, a + spacing, s.tolerance_bins)):
                if not math.isnan(v):
                    looked += 1
                    sb += int(v >= s.threshold_db)
    n = int(found.size)
    called = n >= s.min_harmonics + 1 or (n >= s.min_harmonics and snr >= s.strong_db)
    return FaultEvidence(kind, float(f0), best, tuple(float(v) for v in arr), n, snr, sb, looked,
                         called)


def _family(e: FaultEvidence, ftf: float, top: float) -> np.ndarray:
    """The lines a called fault explains: its harmonics with ±1, ±2 shaft-order sidebands
    (and ±1, ±2 cage-order ones for an element fault), up to order ``top``."""
    k = np.arange(1, int(top / e.order) + 2) * e.order
    shifts = [0.0, -1.0, 1.0, -2.0, 2.0]
    if e.fault == "element":
        shifts += [-ftf, ftf, -2 * ftf, 2 * ftf]
    lines: np.ndarray = (k[:, None] + np.array(shifts)[None, :]).ravel()
    return lines


def assess(spectrum: OrderSpectrum, orders: dict[str, float],
           settings: EnvelopeSettings = EnvelopeSettings(),
           levels: np.ndarray | None = None, rotating_ring: str = "inner"
           ) -> list[FaultEvidence]:
    """Decide each fault kind of ``orders`` (kind → theoretical fundamental, shaft orders) on
    an envelope spectrum against order; ``levels``: its level above the local median (dB),
    computed when not given; ``rotating_ring``: the ring that turns with the shaft, whose
    defect passes through the load zone once a revolution (±1 shaft-order sidebands).

    The kinds are decided strongest first: once a fault is called, the lines it explains
    (:func:`_family`: its harmonics and their sidebands) no longer count for the others, so
    the third harmonic of BPFO (close to twice BPFI when N = 9) is not taken for an inner-race
    fault."""
    o = spectrum.orders
    if o.size < 8:
        raise SignalError(f"envelope spectrum of {o.size} bins: too few to decide a fault")
    res = float(o[1] - o[0])
    lvl = levels if levels is not None else level_db(spectrum.psd,
                                                     int(round(settings.median_orders / res)))
    ftf = orders.get("cage", 0.0)
    kinds = [k for k in FAULT_KINDS if k in orders]
    decided: dict[str, FaultEvidence] = {}
    excluded = np.empty(0)
    while len(decided) < len(kinds):
        trial = {k: _one_kind(k, orders[k], o, lvl, ftf, excluded, settings, rotating_ring)
                 for k in kinds if k not in decided}
        called = [e for e in trial.values() if e.detected]
        if not called:
            decided.update(trial)
            break
        best = max(called, key=lambda e: e.snr_db * e.harmonics)
        decided[best.fault] = best
        excluded = np.sort(np.concatenate([excluded, _family(best, ftf, float(o[-1]))]))
    return [decided[k] for k in kinds]


@dataclass
class EnvelopeResult:
    """The envelope diagnosis of one vibration channel: the kurtogram (None when the band was
    given), the band used, the speed used (Hz) and where it comes from, the envelope spectrum
    against order with its level above the local median (dB), and the decisions."""

    channel: str
    kurtogram: Kurtogram | None
    band_hz: tuple[float, float]
    speed_hz: float
    speed_source: str
    spectrum: OrderSpectrum
    levels_db: np.ndarray
    evidence: list[FaultEvidence]
    theoretical: dict[str, float]
    settings: EnvelopeSettings = EnvelopeSettings()
    rotating_ring: str = "inner"
    notes: list[str] = field(default_factory=list)

    @property
    def faults(self) -> list[FaultEvidence]:
        """The fault kinds called."""
        return [e for e in self.evidence if e.detected]

    def summary(self) -> dict[str, Any]:
        """The channel's ``envelope`` entry for JSON: band, kurtosis, speed, per-kind evidence."""
        out: dict[str, Any] = {"channel": self.channel, "band_hz": list(self.band_hz),
                               "band_from": "kurtogram" if self.kurtogram else "user",
                               "speed_hz": self.speed_hz, "speed_source": self.speed_source,
                               "resolution_orders": self.spectrum.resolution,
                               "segments": self.spectrum.n_segments,
                               "evidence": [e.summary() for e in self.evidence]}
        if self.kurtogram is not None:
            out["kurtogram"] = self.kurtogram.summary()
        if self.notes:
            out["notes"] = list(self.notes)
        return out

    def fault_rows(self) -> list[dict[str, Any]]:
        """The ``bearing_faults`` entries of this channel (empty when none is called)."""
        return [{"channel": self.channel, "fault": e.fault, "order": e.order,
                 "harmonics": e.harmonics, "snr_db": e.snr_db} for e in self.faults]


def envelope_diagnosis(x: np.ndarray, fs: float, angle: ShaftAngle, bearing: Bearing,
                       channel: str = "", t0: float = 0.0,
                       settings: EnvelopeSettings = EnvelopeSettings()) -> EnvelopeResult:
    """The envelope diagnosis of vibration samples ``x`` (any unit; sampled at ``fs`` Hz from
    ``t0`` s) with the shaft angle ``angle`` for the test bearing ``bearing``."""
    th = fault_orders(bearing)
    speed = angle.mean_speed_hz
    top = max(th.values()) * speed
    kurt = None
    notes: list[str] = []
    if settings.band_hz is None:
        min_bw = min(settings.min_band_factor * top, fs / 2)
        kurt = fast_kurtogram(x, fs, settings.max_level, min_bandwidth_hz=min_bw,
                              min_frequency_hz=settings.min_frequency_hz)
        band = kurt.band_hz
    else:
        band = (float(settings.band_hz[0]), float(min(settings.band_hz[1], fs / 2)))
    env: SquaredEnvelope = squared_envelope(x, fs, band, t0,
                                            kurt.spectrum if kurt is not None else None)
    if kurt is not None:
        kurt = dataclasses.replace(kurt, spectrum=None)       # the result does not keep it
    max_order = min((settings.n_harmonics + 0.5) * max(th.values()) + 2.0,
                    (band[1] - band[0]) / speed)
    spec = envelope_order_spectrum(env, angle, max_order, settings.segment_revs)
    if spec.n_segments < 4:
        notes.append(f"{spec.n_segments} envelope-spectrum segment(s) of "
                     f"{spec.segment_revs:.1f} revolutions: a longer record decides better")
    lvl = level_db(spec.psd, int(round(settings.median_orders / spec.resolution)))
    ev = assess(spec, th, settings, lvl, bearing.rotating_ring)
    return EnvelopeResult(channel, kurt, band, speed, angle.source, spec, lvl, ev, th, settings,
                          bearing.rotating_ring, notes)

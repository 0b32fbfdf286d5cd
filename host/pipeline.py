"""The analysis pipeline on a recording: arrays → calibration table → orbit → diagnosis.

One place holds each step, and every caller uses it: the ``orbitrig`` commands, ``orbitrig
demo``, the campaign tasks, the bench scripts and a notebook (through :mod:`orbitrig`). Options
are frozen dataclasses with the defaults of the commands; :meth:`DiagnosisOptions.from_mapping`
reads them from the strings a command line or a campaign manifest holds.

Units: seconds, radians, metres; ticks of the recording's capture clock for raw edge times.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from orbitrig.common import file_sha256, version
from orbitrig.fpga.rig import Bearing, Rig
from orbitrig.fpga.words import Edges
from orbitrig.host.errors import OutputError, UsageError
from orbitrig.host.options import CalibrationOptions as CalibrationOptions
from orbitrig.host.options import DiagnosisOptions as DiagnosisOptions
from orbitrig.host.options import OrbitOptions as OrbitOptions
from orbitrig.host.recording import Recording, Truth

if TYPE_CHECKING:
    from orbitrig.analysis.bearing_faults import EnvelopeResult
    from orbitrig.analysis.diagnosis import Diagnosis
    from orbitrig.analysis.envelope import ShaftAngle
    from orbitrig.analysis.orbit import Orbit
    from orbitrig.analysis.probes import ProbeOrbit
    from orbitrig.calibration.signature import SignatureEstimate
    from orbitrig.calibration.table import CalibrationTable
    from orbitrig.calibration.toothed_wheel import WheelEstimate

__all__ = [
    "CalibrationOptions", "CalibrationRun", "DiagnosisOptions", "DiagnosisRun", "EnvelopeRun",
    "OrbitOptions", "RecordingArrays", "diagnose_any", "diagnose_envelope", "envelope_of",
    "envelope_summary", "arrays_of", "calibrate", "calibrate_wheel", "diagnose", "orbit",
    "orbit_with_table", "probe_orbit_of", "read_recording", "recording_notes", "speed_rpm",
    "table_for",
]


# --- the recording's arrays ----------------------------------------------------------------

@dataclass
class RecordingArrays:
    """What the analysis needs from a recording, read once (arrays in memory).

    ``edges``: sensor name → :class:`~orbitrig.fpga.words.Edges` (ticks); ``gaps``: sensor →
    (n, 2) tick ranges no edge is interpolated across; ``analog_t``/``analog_code``: probe →
    sample times (s from the start) and raw codes (accelerometers too);
    ``nominal_speed_rpm``/``tach_t``/``tach_ppr``: an imported recording's nominal speed and
    tachometer pulses (s); ``gap_summary``/``notes``: what a command must say about the
    recording's faults (:func:`recording_notes`)."""

    path: Path
    rig: Rig
    start_tick: int
    clock_hz: float
    edges: dict[str, Edges]
    gaps: dict[str, np.ndarray]
    analog_t: dict[str, np.ndarray] = field(default_factory=dict)
    analog_code: dict[str, np.ndarray] = field(default_factory=dict)
    truth: Truth | None = None
    duration_s: float = 0.0
    gap_summary: dict[str, Any] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)
    nominal_speed_rpm: float | None = None
    tach_t: np.ndarray | None = None
    tach_ppr: int = 1


#: event kinds that mark data the downstream steps skip, bridge or drop
_FAULT_KINDS = ("overflow", "missing_edges", "edge_gap", "glitch", "invalid_words",
                "edge_backwards", "time_jump", "stall", "read_timeout", "error")


def recording_notes(rec: Recording) -> tuple[dict[str, Any], list[str]]:
    """What a downstream command must say about a recording's faults: a summary of its gap
    regions (``count``, ``seconds`` in all, ``ranges_s`` of the first 20, events by kind) and
    one-line notes (an incomplete file, gaps, glitches, invalid words, a fatal error)."""
    ev = rec.events
    kinds = {k: int(np.count_nonzero(ev["kind"] == k.encode())) for k in _FAULT_KINDS}
    kinds = {k: v for k, v in kinds.items() if v}
    g = rec.gaps()
    secs = 0.0
    if len(g):
        # union of the ranges (a dropout of one sensor and an overflow may overlap)
        order = np.argsort(g[:, 0])
        lo, hi = g[order, 0], np.maximum.accumulate(g[order, 1])
        new = np.concatenate(([True], lo[1:] > hi[:-1]))
        starts, ends = lo[new], np.append(hi[np.flatnonzero(new)[1:] - 1], hi[-1])
        secs = float(np.sum(ends - starts)) / rec.clock_hz
    ranges = [[round(float(a), 6), round(float(b), 6)]
              for a, b in zip(rec.seconds(g[:20, 0]), rec.seconds(g[:20, 1]), strict=True)]
    summary = {"count": int(len(g)), "seconds": round(secs, 6), "ranges_s": ranges,
               "events": kinds}
    notes = []
    if not rec.complete:
        notes.append("the recording is incomplete (the acquisition was killed or crashed): it "
                     "holds the data up to its last flush")
    elif rec.stop_reason == "error":
        err = ev[ev["kind"] == b"error"]
        why = err["message"][-1].decode("utf-8", "replace") if err.size else "unknown"
        notes.append(f"the acquisition ended on an error ({why}); data up to it is used")
    if len(g):
        what = ", ".join(f"{k} {kinds[k]}" for k in ("overflow", "missing_edges", "edge_gap")
                         if k in kinds)
        notes.append(f"{len(g)} gap region(s) in the edges ({what}; {secs:.3f} s in all): "
                     "no edge is interpolated across them")
    if kinds.get("glitch"):
        n = int(ev["count"][ev["kind"] == b"glitch"].sum())
        notes.append(f"{n} glitch pulses recorded on the sensor lines: their edges are dropped "
                     "before the edges are numbered")
    if kinds.get("invalid_words"):
        n = int(ev["count"][ev["kind"] == b"invalid_words"].sum())
        notes.append(f"{n} invalid words in the stream (not decoded)")
    return summary, notes


def read_recording(path: str | Path, sensors: Sequence[str] | None = None,
                   probes: bool = True) -> RecordingArrays:
    """Edges, gaps, probe samples and truth of a recording (``RecordingError`` if it is bad).

    ``sensors``: the angle sensors to read (default: every sensor of the rig that has a channel
    in the recording); a name the recording lacks is a :class:`UsageError` naming it.
    ``probes``: also read the analog samples, probes' and accelerometers' (a calibration needs
    none)."""
    from orbitrig.calibration.sequence import time_order

    with Recording.open(path) as rec:
        rig = rec.rig
        if sensors is None:
            names = [s.name for s in rig.sensors if s.name in rec.sensors]
        else:
            names = list(sensors)
            for n in names:
                if n not in rec.sensors:
                    raise UsageError(f"{rec.path}: no sensor '{n}' (has: "
                                     f"{', '.join(rec.sensors)})")
        edges = {n: rec.edges(n) for n in names}
        gaps = {n: rec.gaps(n) for n in edges}
        at, ac = {}, {}
        for name, _ in rig.analog_channels if probes else ():
            if name in rec.analog_names and rec.n_analog(name) > 0:
                a = rec.analog(name)
                ok = time_order(a.tick)        # samples of damaged words out of time order
                at[name] = rec.seconds(a.tick[ok])
                ac[name] = a.code[ok]
        summary, notes = recording_notes(rec)
        tach = rec.tach()
        return RecordingArrays(path=Path(rec.path), rig=rig, start_tick=rec.start_tick,
                               clock_hz=rec.clock_hz, edges=edges, gaps=gaps, analog_t=at,
                               analog_code=ac, truth=rec.truth, duration_s=rec.duration_s,
                               gap_summary=summary, notes=notes,
                               nominal_speed_rpm=rec.nominal_speed_rpm,
                               tach_t=None if tach is None else tach[0],
                               tach_ppr=1 if tach is None else tach[1])


def arrays_of(recording: RecordingArrays | str | Path) -> RecordingArrays:
    """``recording`` itself when it is already read, else :func:`read_recording` of the path."""
    return recording if isinstance(recording, RecordingArrays) else read_recording(recording)


# --- calibration ---------------------------------------------------------------------------

@dataclass(frozen=True)
class CalibrationRun:
    """A calibration made from a recording: the table to save or apply, and the estimate it
    came from (its per-sensor uncertainty, residuals and spectra)."""

    table: CalibrationTable
    estimate: SignatureEstimate
    arrays: RecordingArrays

    def summary(self) -> dict[str, Any]:
        """The figures ``orbitrig calibrate --json`` prints about the estimate (rad, rpm, s)."""
        from orbitrig.calibration.procedure import estimate_summary

        out = estimate_summary(self.estimate)
        out["edges"] = self.estimate.stats.get("edges", {})
        return out

    def truth_errors(self) -> dict[str, dict[str, Any]] | None:
        """Per sensor, the estimate's error against an emulated recording's true signature
        (mean and order 1 removed; rad), None without a truth."""
        from orbitrig.calibration.procedure import compare_with_truth

        tr = self.arrays.truth
        if tr is None or not tr.signature:
            return None
        return compare_with_truth(self.estimate, tr.signature)

    @property
    def text(self) -> str:
        """Where the table came from, in one line."""
        e = self.estimate
        return (f"self-calibrated from this recording ({e.method} method, {e.revolutions} "
                "revolutions)")


def calibrate(recording: RecordingArrays | str | Path,
              options: CalibrationOptions = CalibrationOptions(),
              source_sha256: str | None = None) -> CalibrationRun:
    """Estimate the encoder signature from a recording at roughly constant speed and make the
    calibration table (corrections in rad per edge). Raises ``EstimationError`` when the
    recording cannot give one (too short, wrong rig, too few sensors for the joint method).
    ``source_sha256``: the table's record of its source (None: the SHA-256 of the recording's
    file; ``""`` for a stretch of a long or growing recording, whose hash is not read)."""
    from orbitrig.calibration.procedure import estimate_from_edges, make_table
    from orbitrig.calibration.defaults import KNOTS_PER_REV

    arrays = arrays_of(recording)
    if arrays.rig.encoder.toothed:
        raise UsageError(f"{arrays.path}: the rig's encoder is a toothed wheel: orbitrig "
                         "calibrate measures its tooth angles and gaps (calibrate_wheel); the "
                         "signature table, orbit and diagnosis need a multipole ring")
    method = options.method or ("joint" if len(arrays.edges) > 1 else "single")
    est = estimate_from_edges(
        arrays.rig, arrays.edges, arrays.start_tick, arrays.clock_hz, method=method,
        gaps=arrays.gaps, direction=options.direction,
        knots_per_rev=KNOTS_PER_REV if options.knots_per_rev is None else options.knots_per_rev,
        window=options.window, check_period=options.check_period)
    sha = file_sha256(arrays.path) if source_sha256 is None else source_sha256
    table = make_table(est, arrays.rig, source_file=arrays.path.name, source_sha256=sha,
                       orbitrig_version=version())
    return CalibrationRun(table=table, estimate=est, arrays=arrays)


def calibrate_wheel(recording: RecordingArrays | str | Path) -> dict[str, WheelEstimate]:
    """Per sensor, the toothed wheel's edge numbering, tooth angles, gaps and pitch (degrees;
    :func:`orbitrig.calibration.toothed_wheel.estimate_wheel`) of a recording whose rig has
    ``[encoder] teeth``."""
    from orbitrig.calibration.toothed_wheel import estimate_wheel

    arrays = arrays_of(recording)
    rig = arrays.rig
    return {name: estimate_wheel(name, (e.tick - arrays.start_tick) / arrays.clock_hz,
                                 rig.encoder, rig.capture.edge_mode, n_sensors=len(arrays.edges))
            for name, e in arrays.edges.items()}


def table_for(arrays: RecordingArrays, calibration: CalibrationTable | str | Path | None,
              ignore_serial: bool = False) -> tuple[CalibrationTable | None, str]:
    """The calibration table to apply to ``arrays`` and a line saying where it came from.

    ``calibration``: a table, a table file, ``"none"`` (nominal edge angles) or None (estimate
    one from this recording: joint method with two or more sensors, as ``orbitrig calibrate``
    would). ``ignore_serial`` applies a table whose encoder serial differs from the rig's."""
    from orbitrig.calibration.table import CalibrationTable
    from orbitrig.calibration.table import load as load_table

    if isinstance(calibration, CalibrationTable):
        return calibration, (f"{calibration.path or 'table'} ({calibration.method} method, made "
                             f"{calibration.created or '?'})")
    if calibration is not None and str(calibration).lower() == "none":
        return None, "none (nominal edge angles; the revolution average removes the signature)"
    if calibration is not None:
        table = load_table(calibration, rig=arrays.rig, sensors=list(arrays.edges),
                           allow_serial_mismatch=ignore_serial)
        return table, f"{calibration} ({table.method} method, made {table.created or '?'})"
    run = calibrate(arrays, CalibrationOptions(method=None))
    return run.table, f"{run.text}; pass --calibration CAL.json to use a table"


# --- the orbit -----------------------------------------------------------------------------

def orbit(recording: RecordingArrays | str | Path,
          calibration: CalibrationTable | str | Path | None = None,
          options: OrbitOptions = OrbitOptions()) -> Orbit:
    """The shaft orbit θ0(t), X(t), Y(t) (s, rad, m) of a recording, on a common time base.

    ``calibration``: a table, a table file, ``"none"`` (nominal edge angles) or None (estimate one
    from the recording itself, see :func:`table_for`)."""
    arrays = arrays_of(recording)
    table, _ = table_for(arrays, calibration, options.ignore_serial)
    return orbit_with_table(arrays, table, options)


def orbit_with_table(arrays: RecordingArrays, table: CalibrationTable | None,
                     options: OrbitOptions = OrbitOptions()) -> Orbit:
    """Calibrated angles of every sensor, then the orbit θ0(t), X(t), Y(t) (s, rad, m) on a
    common time base; the orbit's ``warnings`` start with what the recording's faults mean.
    ``table`` None uses the nominal edge angles."""
    from orbitrig.analysis.orbit import reconstruct
    from orbitrig.calibration.procedure import angles_from_edges

    if len(arrays.edges) < 3:
        raise UsageError(f"{arrays.path}: {len(arrays.edges)} angle sensors with edges "
                         f"({', '.join(arrays.edges) or 'none'}); an orbit needs 3 or more")
    angles = angles_from_edges(arrays.rig, arrays.edges, arrays.start_tick, arrays.clock_hz,
                               table=table, gaps=arrays.gaps,
                               allow_mismatch=options.ignore_serial)
    names = list(angles)
    rig = arrays.rig
    result = reconstruct([angles[n].t for n in names], [angles[n].angle for n in names],
                         [rig.sensor(n).angle_rad for n in names], rig.encoder.radius_m,
                         names=names, rate_hz=options.rate_hz, exact=options.exact,
                         method=options.interpolation)
    notes = list(arrays.notes)
    for n, a in angles.items():
        missing = int(a.count[-1] - a.count[0] + 1 - a.count.size) if a.count.size else 0
        if missing:
            notes.append(f"{n}: {missing} missing edges in {len(a.run_shifts) - 1} gap(s); "
                         "the runs after them are re-synchronised on the signature")
        if a.glitch_pulses or a.out_of_order:
            notes.append(f"{n}: dropped {a.glitch_pulses} glitch pulses and {a.out_of_order} "
                         "damaged (out-of-order) edges")
    result.warnings[:0] = notes
    return result


def probe_orbit_of(arrays: RecordingArrays) -> ProbeOrbit | None:
    """The probe orbit (m) from two or more probes with samples, else None."""
    from orbitrig.analysis.probes import probe_orbit

    names = [p.name for p in arrays.rig.probes if p.name in arrays.analog_t
             and arrays.analog_t[p.name].size >= 16]
    if len(names) < 2:
        return None
    ps = [next(p for p in arrays.rig.probes if p.name == n) for n in names]
    return probe_orbit([arrays.analog_t[n] for n in names], [arrays.analog_code[n] for n in names],
                       [p.angle_rad for p in ps], [p.metres_per_code for p in ps], names)


def speed_rpm(result: Orbit) -> float:
    """Mean speed over the orbit's valid stretch (rpm)."""
    s = result.longest_valid()
    th, t = result.theta0[s], result.t[s]
    return abs(float(th[-1] - th[0])) / float(t[-1] - t[0]) * 30 / math.pi


def orbit_summary(result: Orbit, calibration_text: str, arrays: RecordingArrays
                  ) -> dict[str, Any]:
    """The figures ``orbitrig orbit --json`` prints (SI units)."""
    xr, yr = result.rms()
    return {
        "recording": str(arrays.path),
        "sensors": [{"name": n, "angle_deg": arrays.rig.sensor(n).angle_deg}
                    for n in result.sensors],
        "radius_m": result.radius_m,
        "condition_number": result.condition_number,
        "exact": result.exact,
        "x_rms_m": xr, "y_rms_m": yr,
        "duration_s": result.duration_s, "samples": int(result.t.size), "rate_hz": result.rate_hz,
        "valid_fraction": float(result.valid.mean()),
        "speed_rpm": speed_rpm(result),
        "residual_rms_rad": result.residual_rms_rad,
        "calibration": calibration_text,
        "gaps": arrays.gap_summary,
        "warnings": list(result.warnings),
    }


def export_orbit(path: str | Path, result: Orbit, calibration_text: str, source: Path) -> Path:
    """Write the orbit to HDF5: /orbit/{t, theta0, x, y, valid} with units as attributes."""
    import h5py

    p = Path(path)
    try:
        with h5py.File(p, "w") as f:
            g = f.create_group("orbit")
            for name, data, unit in (("t", result.t, "s"), ("theta0", result.theta0, "rad"),
                                     ("x", result.x, "m"), ("y", result.y, "m")):
                ds = g.create_dataset(name, data=np.asarray(data, np.float64))
                ds.attrs["unit"] = unit
            g.create_dataset("valid", data=result.valid.astype(np.uint8))
            g.attrs["sensors"] = ",".join(result.sensors)
            g.attrs["sensor_angles_deg"] = np.degrees(result.sensor_angles_rad)
            g.attrs["radius_m"] = result.radius_m
            g.attrs["condition_number"] = result.condition_number
            g.attrs["exact"] = bool(result.exact)
            g.attrs["calibration"] = calibration_text
            g.attrs["source_recording"] = str(source)
            g.attrs["frame"] = ("sensors' frame at the encoder plane (x along theta = 0); X, Y "
                                "about their mean position")
    except OSError as exc:
        raise OutputError(f"{p}: cannot write the orbit ({exc.strerror or exc})") from None
    return p


# --- diagnosis -----------------------------------------------------------------------------

@dataclass
class DiagnosisRun:
    """A diagnosed recording: the analysis result, the orbit it came from, the table applied,
    what ``orbitrig diagnose --json`` prints (``summary``, the one dict every consumer reads)
    and the report's fact lines; ``envelope``: the accelerometers' envelope diagnoses."""

    diagnosis: Diagnosis
    orbit: Orbit
    table: CalibrationTable | None
    calibration_text: str
    summary: dict[str, Any]
    facts: list[tuple[str, str]]
    arrays: RecordingArrays
    envelope: list[EnvelopeResult] = field(default_factory=list)


@dataclass
class EnvelopeRun:
    """A recording without angle sensors (imported vibration data) diagnosed by the envelope
    analysis alone: ``summary`` (what ``orbitrig diagnose --json`` prints, the same keys as a
    :class:`DiagnosisRun`'s where they apply), the fact lines, the arrays and the envelope
    diagnoses. ``diagnosis`` is None (no orbit)."""

    summary: dict[str, Any]
    facts: list[tuple[str, str]]
    arrays: RecordingArrays
    envelope: list[EnvelopeResult]
    diagnosis: None = None


def shaft_angle_of(arrays: RecordingArrays, orbit: Orbit | None) -> ShaftAngle | None:
    """The shaft angle for order tracking: the encoder's (the orbit's θ0), else an imported
    tachometer's, else the nominal speed's (θ = 2π·f·t); None when the recording has none."""
    from orbitrig.analysis.envelope import ShaftAngle

    if orbit is not None:
        return ShaftAngle(orbit.t, orbit.theta0, "encoder")
    if arrays.tach_t is not None:
        return ShaftAngle.from_pulses(arrays.tach_t, arrays.tach_ppr)
    if arrays.nominal_speed_rpm is not None:
        return ShaftAngle.constant(arrays.nominal_speed_rpm / 60.0, 0.0,
                                   max(arrays.duration_s, 1.0))
    return None


def envelope_of(arrays: RecordingArrays, options: DiagnosisOptions = DiagnosisOptions(),
                orbit: Orbit | None = None) -> list[EnvelopeResult]:
    """The envelope diagnosis of every accelerometer with samples (g), order-tracked on
    :func:`shaft_angle_of`; a nominal speed is refined from the shaft's harmonics in each
    channel's spectrum (within ±1 %). Empty when the rig has no accelerometer (or
    ``options.use_envelope`` is off); a :class:`UsageError` when no shaft speed is known."""
    from orbitrig.analysis.bearing_faults import EnvelopeSettings, envelope_diagnosis
    from orbitrig.analysis.envelope import ShaftAngle, refine_speed

    accs = [a for a in arrays.rig.accelerometers
            if a.name in arrays.analog_t and arrays.analog_t[a.name].size >= 1024]
    if not accs or not options.use_envelope:
        return []
    bearing = options.bearing_of(arrays.rig)
    angle = shaft_angle_of(arrays, orbit)
    if angle is None:
        raise UsageError(f"{arrays.path}: no shaft speed for the envelope diagnosis: no angle "
                         "sensor, tachometer or nominal speed (import with --speed-rpm RPM or "
                         "--tach VARIABLE)")
    settings = EnvelopeSettings(band_hz=options.envelope_band)
    out = []
    for a in accs:
        t = arrays.analog_t[a.name]
        x = arrays.analog_code[a.name].astype(np.float64) * a.g_per_code
        fs = (t.size - 1) / float(t[-1] - t[0])     # ticks round each step: the mean rate
        band = options.envelope_band
        if band is not None and not band[0] < fs / 2:
            raise UsageError(f"--envelope-band {band[0]:g}:{band[1]:g}: starts above the "
                             f"Nyquist frequency of '{a.name}' ({fs / 2:g} Hz)")
        ang = angle
        note = None
        if angle.source == "nominal":
            f_nom = angle.mean_speed_hz
            f, lvl = refine_speed(x, fs, f_nom)
            ang = ShaftAngle.constant(f, float(t[0]), float(t[-1]))
            note = (f"nominal speed {60 * f_nom:.1f} rpm; {60 * f:.1f} rpm from the shaft "
                    f"harmonics (mean {lvl:.1f} dB above the local median)" if f != f_nom else
                    f"nominal speed {60 * f_nom:.1f} rpm used as it is (no shaft harmonic "
                    "stands out near it)")
        r = envelope_diagnosis(x, fs, ang, bearing, a.name, float(t[0]), settings)
        if note:
            r.notes.insert(0, note)
        out.append(r)
    return out


def envelope_summary(results: Sequence[EnvelopeResult]) -> dict[str, Any]:
    """The JSON keys of the envelope diagnosis: ``bearing_faults`` (a list of ``{"channel",
    "fault", "order", "harmonics", "snr_db"}``, empty when none is found) and ``envelope``
    (per channel: the band chosen, the speed, the evidence per fault kind)."""
    return {"bearing_faults": [row for r in results for row in r.fault_rows()],
            "envelope": [r.summary() for r in results]}


def envelope_facts(results: Sequence[EnvelopeResult]) -> list[tuple[str, str]]:
    """One report line per accelerometer: the band and the faults called."""
    facts = []
    for r in results:
        how = (f"kurtogram, kurtosis {r.kurtogram.kurtosis_max:.2f}" if r.kurtogram is not None
               else "given")
        called = "; ".join(f"{e.fault} at order {e.order:.4f} ({e.harmonics} harmonics, "
                           f"{e.snr_db:.1f} dB)" for e in r.faults) or "no fault stands out"
        facts.append((f"envelope {r.channel}",
                      f"band {r.band_hz[0]:.0f}-{r.band_hz[1]:.0f} Hz ({how}), "
                      f"{60 * r.speed_hz:.1f} rpm ({r.speed_source}): {called}"))
    return facts


def has_edges(arrays: RecordingArrays) -> bool:
    """Whether any angle sensor of the recording has edges (else only the envelope diagnosis
    applies)."""
    return any(len(e.tick) for e in arrays.edges.values())


def diagnose_envelope(recording: RecordingArrays | str | Path,
                      options: DiagnosisOptions = DiagnosisOptions()) -> EnvelopeRun:
    """The envelope diagnosis alone (a recording without angle sensors: imported vibration
    data): the bearing faults the accelerometers show."""
    arrays = arrays_of(recording)
    if not options.use_envelope:
        raise UsageError(f"{arrays.path}: no angle sensor, and --no-envelope leaves nothing to "
                         "diagnose")
    env = envelope_of(arrays, options)
    if not env:
        raise UsageError(f"{arrays.path}: no angle sensor with edges and no accelerometer with "
                         "samples: nothing to diagnose")
    bearing = options.bearing_of(arrays.rig)
    rpm = 60.0 * env[0].speed_hz
    out = {"recording": str(arrays.path), "speed_rpm": rpm, "duration_s": arrays.duration_s,
           "sensors": [], "bearing": bearing.name, "gaps": arrays.gap_summary,
           **envelope_summary(env), "notes": list(arrays.notes)}
    facts = [("recording", f"{arrays.path} ({arrays.duration_s:.2f} s, no angle sensor: the "
                           "envelope diagnosis alone)"),
             ("bearing", f"{bearing.name} ({bearing.kind}, {bearing.n_elements} elements)"),
             *envelope_facts(env)]
    return EnvelopeRun(summary=out, facts=facts, arrays=arrays, envelope=env)


def diagnose_any(recording: RecordingArrays | str | Path,
                 calibration: CalibrationTable | str | Path | None = None,
                 options: DiagnosisOptions = DiagnosisOptions(),
                 orbit_options: OrbitOptions = OrbitOptions()) -> DiagnosisRun | EnvelopeRun:
    """:func:`diagnose` for a recording with angle-sensor edges, :func:`diagnose_envelope`
    for one without (``orbitrig diagnose``)."""
    arrays = arrays_of(recording)
    if not has_edges(arrays):
        return diagnose_envelope(arrays, options)
    return diagnose(arrays, calibration, options, orbit_options)


def truth_comparison(d: Diagnosis, arrays: RecordingArrays) -> dict[str, Any] | None:
    """Comparison with an emulated recording's truth (None for hardware recordings)."""
    from orbitrig.analysis.diagnosis import compare_with_truth

    tr = arrays.truth
    if tr is None:
        return None
    out: dict[str, Any] = {"fault_order": tr.fault_order,
                           "defect_angle_deg": tr.attrs.get("defect_angle_deg"),
                           "healthy": bool(tr.attrs.get("healthy", tr.fault_order is None))}
    f0 = tr.fault_order or d.fault_order_used
    band = (d.settings.band_harmonics + 0.5) * f0
    out["angle_sensors"] = compare_with_truth(d.angle, tr.t, tr.x, tr.y, band)
    if d.probes is not None:
        out["probes"] = compare_with_truth(d.probes, tr.t, tr.x, tr.y, band)
    if tr.fault_order is not None:
        out["fault_order_error"] = d.fault.estimated - tr.fault_order
    if out["defect_angle_deg"] is not None and not out["healthy"]:
        e = d.angle.ellipse
        err = (e.direction_deg - float(out["defect_angle_deg"]) + 180) % 360 - 180
        out["direction_error_deg"] = err
        out["axis_error_deg"] = (err + 90) % 180 - 90
        out["excursions"] = excursions_word(e.sided, err)
    return out


def excursions_word(sided: bool, error_deg: float) -> str:
    """Where the larger excursions lie against the defect: ``towards``, ``away from`` or
    ``either way`` (no clear side: pulses as long as the gaps, or no defect)."""
    if not sided:
        return "either way"
    return "towards" if abs(error_deg) < 90 else "away from"


def facts_of(d: Diagnosis, arrays: RecordingArrays, calibration_text: str, rpm: float,
             truth: dict[str, Any] | None, bearing: Bearing, ring: str
             ) -> list[tuple[str, str]]:
    """Lines describing a run (for the report and the console)."""
    f = d.fault
    facts = [("recording", f"{arrays.path} ({arrays.duration_s:.2f} s at {rpm:.1f} rpm)"),
             ("calibration", calibration_text),
             ("bearing", f"{bearing.name} ({bearing.kind}, {bearing.n_elements} elements), "
                         f"{ring}-ring fault order {f.theoretical:.4f} (theory)"),
             ("fault order", f"{f.estimated:.4f} estimated ({f.method}, peak ratio "
                             f"{f.peak_ratio:.3g}: "
                             f"{'a line stands out' if f.detected else 'no line stands out'}); "
                             f"cage order {d.cage_order:.4f}")]
    if d.probe_notch_hz:
        facts.append(("probe notch", ", ".join(f"{lo:.0f}-{hi:.0f} Hz"
                                               for lo, hi in d.probe_notch_hz)))
    if truth is not None:
        a = truth["angle_sensors"]
        line = (f"non-synchronous orbit vs truth (≤ {a['max_order']:.1f} orders): correlation "
                f"{a['correlation']:.4f}, RMS error {100 * a['rms_error_rel']:.1f} %")
        if truth.get("fault_order") is not None:
            line += f"; true fault order {truth['fault_order']:.4f}"
        if "axis_error_deg" in truth:
            line += (f"; defect at {float(truth['defect_angle_deg']):.1f}° (axis error "
                     f"{truth['axis_error_deg']:+.1f}°, larger excursions "
                     f"{truth['excursions']} it)")
        facts.append(("truth", line))
    return facts


def diagnose(recording: RecordingArrays | str | Path,
             calibration: CalibrationTable | str | Path | None = None,
             options: DiagnosisOptions = DiagnosisOptions(),
             orbit_options: OrbitOptions = OrbitOptions()) -> DiagnosisRun:
    """Calibrate (or apply ``calibration``: see :func:`table_for`), reconstruct the orbit and
    diagnose one recording: fault order, cage order, the ellipse's semi-major axis L (m), the
    defect direction and the spectral indicator I, from the angle sensors and the probes; and
    the envelope diagnosis of the accelerometers (:func:`envelope_of`). A recording without
    angle-sensor edges (imported vibration data) is for :func:`diagnose_envelope`."""
    from orbitrig.analysis.diagnosis import diagnose as diagnose_orbit

    arrays = arrays_of(recording)
    settings, bearing, ring = options.settings(arrays.rig)
    table, cal_text = table_for(arrays, calibration, orbit_options.ignore_serial)
    result = orbit_with_table(arrays, table, orbit_options)
    probes = probe_orbit_of(arrays) if options.use_probes else None
    d = diagnose_orbit(result, settings, probes)
    d.notes[:0] = list(result.warnings)
    rpm = speed_rpm(result)
    truth = truth_comparison(d, arrays)
    out = {"recording": str(arrays.path), **d.summary(), "speed_rpm": rpm,
           "duration_s": result.duration_s, "condition_number": result.condition_number,
           "sensors": list(result.sensors), "bearing": bearing.name, "ring": ring,
           "calibration": cal_text, "gaps": arrays.gap_summary}
    if truth is not None:
        out["truth"] = truth
    env = envelope_of(arrays, options, result)
    out.update(envelope_summary(env))
    facts = facts_of(d, arrays, cal_text, rpm, truth, bearing, ring) + envelope_facts(env)
    return DiagnosisRun(diagnosis=d, orbit=result, table=table, calibration_text=cal_text,
                        summary=out, facts=facts, arrays=arrays, envelope=env)

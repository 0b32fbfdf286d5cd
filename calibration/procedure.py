"""The calibration procedure on a recording's arrays: edges → signature estimate → table, and the
summary that tells a calibration engineer whether it worked.

Arrays in, arrays (and a :class:`orbitrig.calibration.table.CalibrationTable`) out; the recording
file itself is read by ``host`` (``orbitrig calibrate``), which passes the decoded edges here.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from orbitrig.calibration.angle import (
    SensorAngles,
    binned_pattern,
    edge_times,
    resynchronise,
    sensor_angles,
)
from orbitrig.calibration.defaults import KNOTS_PER_REV
from orbitrig.calibration.errors import EstimationError, TableMismatchError
from orbitrig.calibration.period_check import (PERIOD_MAX_REVOLUTIONS, PeriodCheck,
                                                fft_friendly_length, revolution_period)
from orbitrig.calibration.sensor_track import NominalFit, SensorEdges, nominal_fit
from orbitrig.calibration.sequence import (
    CleanEdges,
    EdgeCount,
    LocalPeriod,
    clean_edges,
    count_edges,
)
from orbitrig.calibration.signature import SignatureEstimate, check_options, estimate_prefitted
from orbitrig.calibration.spectral import remove_low_orders
from orbitrig.calibration.table import CalibrationTable, SensorTable, check_rig
from orbitrig.fpga.rig import Rig
from orbitrig.fpga.words import Edges

ORIGIN_TEXT = ("table edge 0 of each sensor is the edge at which it sits over the maximum of "
               "the ring's low-order profile (orders 2..P/2 without pole-pair multiples)")


def cleaned(edges: Edges) -> tuple[Edges, CleanEdges]:
    """The edges without glitch pulses and out-of-order (damaged) edges
    (:func:`orbitrig.calibration.sequence.clean_edges`), and what was removed."""
    c = clean_edges(edges.tick, edges.level, edges.seq)
    if c.keep.all() and not c.repaired:
        return edges, c
    return Edges(c.tick, c.level, None if c.seq is None else c.seq.astype(np.uint16)), c


def prepare_sensor(name: str, edges: Edges, start_tick: int, clock_hz: float,
                   edges_per_rev: int, angle_rad: float, pole_pairs: int,
                   gaps: np.ndarray | None = None, check_period: bool = True,
                   knots_per_rev: float = KNOTS_PER_REV, *, period: LocalPeriod | None = None
                   ) -> tuple[SensorEdges, EdgeCount, list[int]]:
    """Number one sensor's edges, check the revolution period, re-synchronise runs after gaps
    on the signature pattern of the longest run; the estimator's input for that sensor.
    ``period``: the local edge period of the edges' intervals when known
    (:attr:`orbitrig.calibration.sequence.CleanEdges.period`)."""
    return _prepare_sensor(name, edges, start_tick, clock_hz, edges_per_rev, angle_rad,
                           pole_pairs, gaps, check_period, knots_per_rev, period)[:3]


def _prepare_sensor(name: str, edges: Edges, start_tick: int, clock_hz: float,
                    edges_per_rev: int, angle_rad: float, pole_pairs: int,
                    gaps: np.ndarray | None, check_period: bool, knots_per_rev: float,
                    period: LocalPeriod | None
                    ) -> tuple[SensorEdges, EdgeCount, list[int], NominalFit | None]:
    """:func:`prepare_sensor`, and the speed fit of the longest run when that run is all the
    edges (the estimator's first fit of the sensor, made once)."""
    N = int(edges_per_rev)
    ec = count_edges(edges.tick, edges.level, edges.seq, gaps, name=name, period=period)
    t = edge_times(edges.tick, start_tick, clock_hz)
    runs = ec.runs()
    longest = max(range(len(runs)), key=lambda i: runs[i].stop - runs[i].start)
    lr = runs[longest]
    if lr.stop - lr.start < 2 * N:
        raise EstimationError(f"sensor '{name}': the longest run without a gap has "
                              f"{lr.stop - lr.start} edges, fewer than two revolutions ({2 * N})")
    nf = nominal_fit(t[lr], ec.count[lr], N, knots_per_rev)
    resid = nf.resid
    if check_period:
        # on the run's first revolutions (at most PERIOD_MAX_REVOLUTIONS), cut to an
        # FFT-friendly length (a little shorter): the check's transforms of an arbitrary length
        # are slow
        n_check = min(resid.size, PERIOD_MAX_REVOLUTIONS * N)
        pc = revolution_period(resid[:fft_friendly_length(n_check)], N, pole_pairs)
        if not pc.ok:
            raise EstimationError(_period_message(name, pc))
    count, shifts = ec.count, [0] * len(runs)
    if len(runs) > 1:
        ref = binned_pattern(resid, ec.count[lr], N)
        count, shifts = resynchronise(t, ec, N, ref, pole_pairs, longest, knots_per_rev)
        if shifts[0]:
            # the first run counts from arm exactly (sequence numbers); a longest run after a
            # gap counted by timing (a dropout) is what moved: keep the first run's numbers
            count = count - shifts[0]
            shifts = [s - shifts[0] for s in shifts]
    lv = None if edges.level is None else np.asarray(edges.level)
    return SensorEdges(name, t, count, N, angle_rad, lv), ec, shifts, \
        (nf if len(runs) == 1 else None)


def _period_message(name: str, pc: PeriodCheck) -> str:
    """The one-line refusal of a rig whose edges per revolution the data contradict."""
    fix = "fix [encoder].pole_pairs or the sensor's interpolation in the rig file"
    if pc.expected % pc.period == 0:
        # every revolution holds the same pattern k times: the rig counts k revolutions as one
        return (f"sensor '{name}': the edge pattern repeats every {pc.period} edges, "
                f"1/{pc.expected // pc.period} of the {pc.expected} the rig says; {fix}")
    head = (f"sensor '{name}': the edge pattern repeats every {pc.period} edges (agreement "
            f"{pc.rho_best:.3f}), not every {pc.expected} ({pc.rho_expected:.3f}) as the rig says")
    if pc.period % pc.expected == 0:
        # a whole number of revolutions: a rig count that is a fraction of the ring's, or a
        # motion that itself repeats over those revolutions (a line at a half-integer order)
        k = pc.period // pc.expected
        return (f"{head}: {fix} if the ring has {k}x the edges, or, if the shaft's motion "
                f"repeats every {k} revolutions, calibrate with --no-period-check")
    return f"{head}; {fix}"


def estimate_from_edges(rig: Rig, edges: Mapping[str, Edges], start_tick: int,
                        clock_hz: float, method: str = "joint",
                        gaps: Mapping[str, np.ndarray] | None = None,
                        direction: int | None = None, knots_per_rev: float = KNOTS_PER_REV,
                        window: str = "rect", check_period: bool = True) -> SignatureEstimate:
    """Signature estimate of the sensors in ``edges`` (name → :class:`Edges`), with the
    rig (an :class:`orbitrig.fpga.rig.Rig`) giving edges per revolution, angles and pole pairs."""
    check_options(method, knots_per_rev, window)
    inputs, prefits = [], []
    resync = {}
    for name, e in edges.items():
        s = rig.sensor(name)
        e, cl = cleaned(e)
        se, ec, shifts, prefit = _prepare_sensor(
            name, e, start_tick, clock_hz, rig.edges_per_rev(s), s.angle_rad,
            rig.encoder.pole_pairs, None if gaps is None else gaps.get(name), check_period,
            knots_per_rev, cl.period)
        inputs.append(se)
        prefits.append(prefit)
        # after re-synchronisation: the edges the numbering skips (the ring's, exactly, once
        # the runs are placed on the signature pattern)
        missing = int(se.count[-1] - se.count[0] + 1 - se.count.size)
        resync[name] = {"missing_edges": missing, "runs": len(shifts),
                        "resync_shifts": [int(x) for x in shifts],
                        "glitch_pulses_removed": cl.glitch_pulses,
                        "out_of_order_removed": cl.out_of_order,
                        "fields_repaired": cl.repaired,
                        "dropouts": cl.after_dropout}
    est = estimate_prefitted(inputs, prefits, method=method, pole_pairs=rig.encoder.pole_pairs,
                             direction=direction, knots_per_rev=knots_per_rev, window=window)
    est.stats["edges"] = resync
    return est


def make_table(est: SignatureEstimate, rig: Rig, source_file: str = "",
               source_sha256: str = "", orbitrig_version: str = "") -> CalibrationTable:
    """The calibration table of an estimate, for the rig it was made on."""
    sensors = {}
    for name, s in est.sensors.items():
        rs = rig.sensor(name)
        sensors[name] = SensorTable(
            name=name, channel=rs.channel, angle_deg=rs.angle_deg, edges_per_rev=s.edges_per_rev,
            corrections=s.corrections - float(np.mean(s.corrections)),
            uncertainty=s.uncertainty, level0=s.level0, measured_angle_deg=s.measured_angle_deg,
            residual_rms_rad=s.residual_rms_rad, crlb_rms_rad=s.crlb_rms_rad)
    stats = {k: v for k, v in est.stats.items() if k != "edges"}
    return CalibrationTable(
        encoder_serial=rig.encoder.serial, pole_pairs=rig.encoder.pole_pairs, method=est.method,
        sensors=sensors, direction=next(iter(est.sensors.values())).direction,
        origin=ORIGIN_TEXT, speed_rpm=est.speed_rpm, source_file=source_file,
        source_sha256=source_sha256, duration_s=est.duration_s, revolutions=est.revolutions,
        orbitrig_version=orbitrig_version, stats=stats)


def count_order(corrections: np.ndarray, origin_count: int, direction: int) -> np.ndarray:
    """A table's corrections in count order: entry i for the recording's edges n ≡ i (mod N)
    (table edge j = direction·(n − origin) mod N)."""
    c = np.asarray(corrections, dtype=np.float64)
    N = c.size
    return c[np.mod(direction * (np.arange(N) - origin_count), N)]


def signature_error(estimate_count: np.ndarray, truth_count: np.ndarray) -> dict[str, Any]:
    """Error of an estimated signature against the truth, both in count order (rad per edge).

    Both lose their mean and once-per-revolution component (unobservable); ``rms_rad`` is the
    RMS difference as aligned by the edge numbers, ``best_shift``/``rms_best_rad`` the circular
    shift (edges) that minimises it (0 when the revolution origin bookkeeping is right)."""
    a = remove_low_orders(np.asarray(estimate_count, dtype=np.float64))
    b = remove_low_orders(np.asarray(truth_count, dtype=np.float64))
    if a.size != b.size:
        raise EstimationError(f"the truth has {b.size} edges per revolution, the estimate {a.size}")
    N = a.size
    xc = np.fft.irfft(np.fft.rfft(a) * np.conj(np.fft.rfft(b)), N)
    s = int(np.argmax(xc))
    shifted = np.roll(b, s)
    return {"rms_rad": float(np.sqrt(np.mean((a - b) ** 2))),
            "best_shift": s if s <= N // 2 else s - N,
            "rms_best_rad": float(np.sqrt(np.mean((a - shifted) ** 2))),
            "truth_rms_rad": float(np.sqrt(np.mean(b ** 2)))}


def compare_with_truth(est: SignatureEstimate,
                       truth: Mapping[str, np.ndarray]) -> dict[str, dict[str, Any]]:
    """Per sensor, :func:`signature_error` of the estimate against ``truth`` (sensor → rad per
    edge, count order: entry i for the edges n ≡ i mod N, n = 0 the first edge after arm)."""
    out = {}
    for name, s in est.sensors.items():
        if name not in truth:
            continue
        out[name] = signature_error(count_order(s.corrections, s.origin_count, s.direction),
                                    truth[name])
    return out


def estimate_summary(est: SignatureEstimate) -> dict[str, Any]:
    """What an engineer reads after a calibration (see docs/how-to/calibrate.md): per sensor the
    signature's size (rad), its uncertainty and the residuals before and after it; the run's
    speed range (rpm), duration (s), revolutions and iterations; the joint model's checks."""
    sens = {}
    for name, s in est.sensors.items():
        sens[name] = {
            "signature_rms_rad": float(np.sqrt(np.mean(s.corrections ** 2))),
            "signature_pp_rad": float(np.ptp(s.corrections)),
            "uncertainty_rms_rad": float(np.sqrt(np.mean(s.uncertainty ** 2))),
            "crlb_rms_rad": s.crlb_rms_rad,
            "raw_residual_rms_rad": s.raw_rms_rad,
            "residual_rms_rad": s.residual_rms_rad,
            "revolutions": s.revolutions,
            "measured_angle_deg": s.measured_angle_deg,
        }
    return {"method": est.method, "speed_rpm": list(est.speed_rpm),
            "duration_s": est.duration_s, "revolutions": est.revolutions,
            "iterations": est.iterations, "sensors": sens,
            "joint": {k: est.stats[k] for k in ("ring_model_misfit", "joint_variance_ratio",
                                                "sensor_specific_rms_rad", "ring_order1_rad")
                      if k in est.stats}}


def angles_from_edges(rig: Rig, edges: Mapping[str, Edges], start_tick: int,
                      clock_hz: float, table: CalibrationTable | None = None,
                      gaps: Mapping[str, np.ndarray] | None = None,
                      allow_mismatch: bool = False, direction: int | None = None
                      ) -> dict[str, SensorAngles]:
    """Every sensor's angle samples (s, rad), calibrated with ``table`` when given.

    What ``orbitrig orbit``/``diagnose`` call with ``--calibration``: ``rig`` the recording's
    :class:`orbitrig.fpga.rig.Rig`, ``edges`` name → :class:`Edges`, the recording's time base and
    gap ranges. With a table, it is first checked against the rig
    (:func:`orbitrig.calibration.table.check_rig`; ``allow_mismatch`` passes a serial mismatch and
    a weak fingerprint), then each sensor is aligned on it
    (:func:`orbitrig.calibration.angle.sensor_angles`); the direction found on the data must agree
    between sensors."""
    if table is not None:
        check_rig(table, rig, list(edges), allow_serial_mismatch=allow_mismatch)
    out = {}
    for name, e in edges.items():
        n = rig.edges_per_rev(name)
        g = None if gaps is None else gaps.get(name)
        e, cl = cleaned(e)
        if table is None:
            out[name] = sensor_angles(name, e.tick, e.level, start_tick, clock_hz, n, seq=e.seq,
                                      gaps=g, direction=direction, period=cl.period)
        else:
            st = table.sensor(name)
            out[name] = sensor_angles(name, e.tick, e.level, start_tick, clock_hz, n,
                                      seq=e.seq, gaps=g, corrections=st.corrections,
                                      level0=st.level0, pole_pairs=table.pole_pairs,
                                      direction=direction, allow_mismatch=allow_mismatch,
                                      period=cl.period)
        out[name].glitch_pulses, out[name].out_of_order = cl.glitch_pulses, cl.out_of_order
    dirs = {a.direction for a in out.values()}
    if len(dirs) > 1:
        raise TableMismatchError(
            f"{table.path if table else '<table>'}: the sensors disagree on the direction of "
            f"rotation ({', '.join(f'{k}: {v.direction:+d}' for k, v in out.items())}); the table "
            "does not fit this recording: recalibrate")
    return out

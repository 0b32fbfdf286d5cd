"""``orbitrig calibrate REC.h5 -o CAL.json``: estimate the encoder signature from a recording at
roughly constant speed and write the calibration table.

Prints, per sensor, the signature that was removed, its uncertainty and what is left of the
angle after calibration (noise and the non-synchronous orbit); when the recording comes from the
emulator (``/truth/signature``), also the error against the true signature (mean and
once-per-revolution component removed: they are not observable). ``--json`` prints one JSON
object (last line). docs/how-to/calibrate.md explains the procedure and how to read the figures.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import TYPE_CHECKING, Any

from orbitrig.calibration.defaults import KNOTS_PER_REV
from orbitrig.host.cli import COMMANDS
from orbitrig.host.cli._common import emit_json
from orbitrig.host.errors import OutputError

if TYPE_CHECKING:
    from orbitrig.calibration.signature import SignatureEstimate
    from orbitrig.fpga.rig import Rig

#: speed ratio (max/min over the recording) above which the operator is warned
SPEED_WARN_RATIO = 1.10


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("calibrate", help=COMMANDS["calibrate"], description=__doc__,
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("recording", metavar="REC.h5", help="a recording at roughly constant speed")
    p.add_argument("-o", "--output", metavar="CAL.json", required=True,
                   help="the calibration table to write")
    p.add_argument("--method", choices=("single", "joint"), default="joint",
                   help="joint: all sensors together (default, needs >= 2 sensors); "
                   "single: each sensor alone")
    p.add_argument("--sensors", metavar="A,B,..", help="sensors to calibrate (default: all)")
    p.add_argument("--direction", choices=("auto", "+1", "-1"), default="auto",
                   help="direction of rotation during the recording (default: from the "
                   "sensor layout; +1 when it cannot tell)")
    p.add_argument("--knots-per-rev", type=float, default=KNOTS_PER_REV, metavar="K",
                   help=f"spline knots per revolution of the speed fit (default {KNOTS_PER_REV}; "
                   "1.5 to 4.5: more follow faster speed fluctuation)")
    p.add_argument("--window", choices=("rect", "hann"), default="rect",
                   help="weights of the revolutions in the synchronous average: rect (equal, "
                   "default) or hann (a taper: less leakage of strong non-synchronous lines, "
                   "more broadband noise)")
    p.add_argument("--no-period-check", action="store_true",
                   help="do not verify the rig's edges per revolution on the data")
    p.add_argument("--plot", metavar="PNG", help="save a figure of the signatures")
    p.add_argument("--json", action="store_true", help="print one JSON object of the figures")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from orbitrig.host import pipeline

    out = Path(args.output)
    if out.exists() and out.is_dir():
        raise OutputError(f"{out}: is a directory; give the calibration table's file name")
    names = None if not args.sensors else [x.strip() for x in args.sensors.split(",")]
    arrays = pipeline.read_recording(args.recording, sensors=names, probes=False)
    options = pipeline.CalibrationOptions(
        method=args.method, direction=None if args.direction == "auto" else int(args.direction),
        knots_per_rev=args.knots_per_rev, window=args.window,
        check_period=not args.no_period_check)
    cal = pipeline.calibrate(arrays, options)
    cal.table.save(out)
    est = cal.estimate
    figures = cal.summary()
    errors = cal.truth_errors()
    warnings = arrays.notes + _warnings(est)
    if args.plot:
        truth = arrays.truth
        _plot(args.plot, est, truth.signature if truth is not None else None)
    if args.json:
        doc = {"output": str(out), "recording": str(arrays.path), **figures,
               "gaps": arrays.gap_summary, "warnings": warnings}
        if errors:
            doc["truth_error_rms_rad"] = {k: v["rms_rad"] for k, v in errors.items()}
            doc["residual_rms_rad"] = max(v["rms_rad"] for v in errors.values())
        emit_json(doc)
    else:
        _print(out, arrays.path, arrays.rig, figures, errors, warnings)
    return 0


def _warnings(est: SignatureEstimate) -> list[str]:
    w = []
    lo, hi = est.speed_rpm
    if lo > 0 and hi / lo > SPEED_WARN_RATIO:
        w.append(f"speed varied from {lo:.1f} to {hi:.1f} rpm: calibrate at a constant speed "
                 "(the signature of a speed-dependent sensor lag is averaged over this range)")
    if est.stats.get("direction_conflict"):
        w.append("the sensor layout says the shaft turned the other way than --direction")
    if est.stats.get("layout_direction") is None and len(est.sensors) > 1:
        w.append("the sensor layout cannot tell the direction of rotation; +1 assumed")
    if est.revolutions < 20:
        w.append(f"only {est.revolutions} complete revolutions: record at least 60 for "
                 "micro-radian tables (docs/how-to/calibrate.md)")
    return w


def _urad(x: float | None) -> str:
    return "-" if x is None else f"{x * 1e6:9.3f}"


def _print(out: Path, path: object, rig: Rig, fig: dict[str, Any], errors: dict[str, Any] | None,
           warnings: list[str]) -> None:
    lo, hi = fig["speed_rpm"]
    print(f"{path}: {fig['method']} calibration of encoder {rig.encoder.serial or '-'} "
          f"({rig.encoder.pole_pairs} pole pairs), {fig['revolutions']} revolutions, "
          f"{fig['duration_s']:.2f} s at {lo:.1f}..{hi:.1f} rpm, {fig['iterations']} iterations")
    head = "  sensor    edges/rev  signature  unc.rms   before   after   angle_deg"
    if errors:
        head += "   truth_err"
    print(head + "   (µrad)")
    for name, s in fig["sensors"].items():
        row = (f"  {name:9s} {rig.edges_per_rev(name):9d} {_urad(s['signature_rms_rad'])} "
               f"{_urad(s['uncertainty_rms_rad'])} {_urad(s['raw_residual_rms_rad'])} "
               f"{_urad(s['residual_rms_rad'])}  "
               + ("      -   " if s["measured_angle_deg"] is None
                  else f"{s['measured_angle_deg']:10.4f}"))
        if errors and name in errors:
            row += f"  {_urad(errors[name]['rms_rad'])}"
        print(row)
    j = fig.get("joint") or {}
    if j:
        print(f"  joint model: misfit {j.get('ring_model_misfit', 0):.2e} of the signature, "
              f"sensor-specific {_urad(j.get('sensor_specific_rms_rad')).strip()} µrad, "
              f"noise gain {j.get('joint_variance_ratio', 0):.3f} of a plain average")
    for name, e in fig.get("edges", {}).items():
        if e.get("missing_edges"):
            print(f"  {name}: {e['missing_edges']} missing edges in {e['runs'] - 1} gaps, "
                  f"re-synchronised by {e['resync_shifts']} edges")
        if e.get("glitch_pulses_removed") or e.get("out_of_order_removed"):
            print(f"  {name}: dropped {e.get('glitch_pulses_removed', 0)} glitch pulses and "
                  f"{e.get('out_of_order_removed', 0)} damaged (out-of-order) edges")
    for w in warnings:
        print(f"  warning: {w}")
    print(f"wrote {out}")


def _plot(png: str, est: SignatureEstimate, truth: dict[str, Any] | None) -> None:
    import matplotlib
    import numpy as np

    from orbitrig.calibration.procedure import count_order
    from orbitrig.calibration.spectral import remove_low_orders
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    n_rows = 3 if truth else 2
    fig, axes = plt.subplots(n_rows, 1, figsize=(10, 3.2 * n_rows))
    for name, s in est.sensors.items():
        j = np.arange(s.edges_per_rev)
        axes[0].plot(j, s.corrections * 1e6, lw=0.8, label=name)
        spec = np.abs(np.fft.rfft(s.corrections)) * 2 / s.edges_per_rev
        uspec = np.sqrt(np.mean(s.uncertainty ** 2) * 2 / s.edges_per_rev)
        line, = axes[1].semilogy(np.arange(spec.size)[2:], spec[2:] * 1e6, lw=0.7, label=name)
        axes[1].axhline(uspec * 1e6, color=line.get_color(), ls=":", lw=0.8)
        if truth and name in truth:
            tc = count_order(s.corrections, s.origin_count, s.direction)
            err = remove_low_orders(tc) - remove_low_orders(truth[name])
            axes[2].plot(np.arange(err.size), err * 1e6, lw=0.7, label=name)
    axes[0].set(xlabel="table edge", ylabel="correction (µrad)",
                title=f"encoder signature ({est.method})")
    axes[1].set(xlabel="order (cycles per revolution)", ylabel="amplitude (µrad)",
                title="signature spectrum (dotted: uncertainty per order)")
    if truth:
        axes[2].set(xlabel="edge (count order)", ylabel="error (µrad)",
                    title="estimate − truth (mean and order 1 removed)")
    for a in axes:
        a.legend(loc="upper right", fontsize=8)
        a.grid(alpha=0.3)
    fig.tight_layout()
    try:
        fig.savefig(png, dpi=110)
    except OSError as exc:
        raise OutputError(f"{png}: cannot write the plot ({exc.strerror})") from None
    finally:
        plt.close(fig)

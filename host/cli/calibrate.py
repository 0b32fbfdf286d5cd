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
import math
from pathlib import Path
from typing import TYPE_CHECKING, Any

from orbitrig.calibration.defaults import KNOTS_PER_REV
from orbitrig.host.cli import COMMANDS
from orbitrig.host.cli._common import emit_json
from orbitrig.host.errors import OutputError, UsageError

if TYPE_CHECKING:
    from orbitrig.calibration.signature import SignatureEstimate
    from orbitrig.fpga.rig import Rig

#: speed ratio (max/min over the recording) above which the operator is warned
SPEED_WARN_RATIO = 1.10


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("calibrate", help=COMMANDS["calibrate"], description=__doc__,
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("recording", metavar="REC.h5", nargs="?",
                   help="a recording at roughly constant speed")
    p.add_argument("-o", "--output", metavar="CAL.json",
                   help="the calibration table to write (needed but with --plan and --compare)")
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
    g = p.add_argument_group("planning, the routine and the store")
    g.add_argument("--plan", action="store_true",
                   help="say how many revolutions (and seconds at --speed) a recording needs for "
                   "--target-urad, from the bound (of --trial REC.h5 when given)")
    g.add_argument("--rig", metavar="R.toml", help="the rig file (--plan, --auto)")
    g.add_argument("--target-urad", type=float, default=0.5, metavar="U",
                   help="wanted uncertainty, µrad RMS per edge (default 0.5)")
    g.add_argument("--speed", type=float, metavar="RPM", help="--plan: the calibration speed")
    g.add_argument("--trial", metavar="REC.h5",
                   help="--plan: a short trial recording whose noise the plan uses")
    g.add_argument("--noise-urad", type=float, default=2.0, metavar="U",
                   help="--plan without --trial: the sensors' reading noise, µrad RMS per edge "
                   "(default 2, the emulator's; the shaft's own motion comes on top)")
    g.add_argument("--auto", action="store_true",
                   help="the calibration routine: ramp the drive to each of --speeds, acquire "
                   "until --target-urad, verify on a second recording, write -o and store it")
    g.add_argument("--speeds", metavar="RPM,..", help="--auto: the calibration speeds")
    g.add_argument("--max-duration", type=float, default=120.0, metavar="S",
                   help="--auto: the most seconds recorded per speed (default 120)")
    g.add_argument("--scenario", metavar="S.toml",
                   help="--auto on the emulator (sim:S.toml) instead of the rig's board")
    g.add_argument("--verify-scenario", metavar="S.toml",
                   help="--auto on the emulator: the scenario of the verification recordings "
                   "(default --scenario)")
    g.add_argument("--store", metavar="DIR",
                   help="the calibration store (default: calibrations/ beside the rig file)")
    g.add_argument("--compare", nargs=2, metavar=("OLD.json", "NEW.json"),
                   help="report the change per sensor between two tables of one ring")
    g.add_argument("--force", action="store_true", help="--auto: overwrite earlier recordings")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from orbitrig.host import pipeline

    if args.compare:
        return _run_compare(args)
    if args.plan:
        return _run_plan(args)
    if not args.output:
        raise UsageError("calibrate: give the table to write (-o CAL.json)")
    if args.auto:
        return _run_auto(args)
    if not args.recording:
        raise UsageError("calibrate: give a recording (REC.h5), or --auto, --plan or --compare")
    out = Path(args.output)
    if out.exists() and out.is_dir():
        raise OutputError(f"{out}: is a directory; give the calibration table's file name")
    names = None if not args.sensors else [x.strip() for x in args.sensors.split(",")]
    arrays = pipeline.read_recording(args.recording, sensors=names, probes=False)
    if arrays.rig.encoder.toothed:
        return _wheel(args, out, arrays)
    options = pipeline.CalibrationOptions(
        method=args.method, direction=None if args.direction == "auto" else int(args.direction),
        knots_per_rev=args.knots_per_rev, window=args.window,
        check_period=not args.no_period_check)
    cal = pipeline.calibrate(arrays, options)
    cal.table.save(out)
    if args.store:
        from orbitrig.host.calibration_store import store_table
        store_table(args.store, cal.table, rig=str(args.rig or ""))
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


def _wheel(args: argparse.Namespace, out: Path, arrays: Any) -> int:
    """A toothed wheel: the tooth angles, gaps and pitch measured (written to CAL.json)."""
    import json

    from orbitrig.calibration.toothed_wheel import LOW_ORDERS
    from orbitrig.host import pipeline

    wheels = {k: w.summary() for k, w in pipeline.calibrate_wheel(arrays).items()}
    doc = {"kind": "toothed-wheel", "recording": str(arrays.path), "wheels": wheels}
    try:
        out.write_text(json.dumps(doc, indent=1) + "\n", encoding="utf-8")
    except OSError as exc:
        raise OutputError(f"{out}: cannot write ({exc.strerror})") from None
    if args.json:
        emit_json({"output": str(out), **doc, "warnings": arrays.notes})
        return 0
    for name, w in wheels.items():
        print(f"{arrays.path}: toothed wheel, sensor {name}: {w['revolutions']} revolutions at "
              f"{w['speed_rpm'][0]:.1f}..{w['speed_rpm'][1]:.1f} rpm, {w['edges_per_rev']} "
              "edges per revolution")
        gaps = ", ".join(f"{g:.3f} deg (rig {n:g})" for g, n in zip(w["gap_deg"],
                                                                    w["gap_nominal_deg"]))
        print(f"  gaps      {gaps}")
        print(f"  pitch     {w['pitch_deg']:.4f} deg")
        print(f"  pattern   {w['pattern_rms_deg']:.4f} deg RMS above order {LOW_ORDERS} "
              f"(uncertainty {w['uncertainty_rms_deg']:.4f} deg RMS; the two halves differ by "
              f"{w['split_half_rms_deg']:.4f} deg RMS)")
        for note in w["notes"] + arrays.notes:
            print(f"  note      {note}")
    print(f"wrote {out}")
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
    head = "  sensor    edges/rev  signature  unc.rms    bound   before   after   angle_deg"
    if errors:
        head += "   truth_err"
    print(head + "   (µrad)")
    for name, s in fig["sensors"].items():
        row = (f"  {name:9s} {rig.edges_per_rev(name):9d} {_urad(s['signature_rms_rad'])} "
               f"{_urad(s['uncertainty_rms_rad'])} {_urad(s.get('crlb_rms_rad'))} "
               f"{_urad(s['raw_residual_rms_rad'])} "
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


def _run_compare(args: argparse.Namespace) -> int:
    from orbitrig.host.calibration_store import compare

    c = compare(args.compare[0], args.compare[1])
    if args.json:
        emit_json(c.to_dict())
        return 0
    _print_comparison(c.to_dict())
    return 0


def _print_comparison(doc: dict[str, Any]) -> None:
    print(f"{doc['old']} -> {doc['new']}: change per sensor (µrad RMS, mean and order 1 "
          "removed) against the combined uncertainty")
    print("  sensor      change  combined  ratio  angle_change_deg")
    for name, s in doc["sensors"].items():
        ang = "-" if s["angle_change_deg"] is None else f"{s['angle_change_deg']:+.4f}"
        print(f"  {name:9s} {_urad(s['change_rms_rad'])} {_urad(s['combined_uncertainty_rms_rad'])}"
              f" {s['ratio']:6.2f}  {ang:>10s}" + ("   CHANGED: " + s["reason"] if s["flagged"]
                                                   else ""))
    print("  no change beyond the uncertainties" if not doc["flagged"] else
          f"  changed: {', '.join(doc['flagged'])} (a remounted sensor, a damaged ring?)")


def _run_plan(args: argparse.Namespace) -> int:
    from orbitrig.calibration.bound import white_noise_bound
    from orbitrig.fpga.rig import Rig
    from orbitrig.host import pipeline
    from orbitrig.host.calibration_routine import revolutions_for, seconds_for
    from orbitrig.host.drive_can import RAD_S_PER_RPM

    target = args.target_urad * 1e-6
    if not target > 0:
        raise UsageError("--target-urad must be > 0")
    doc: dict[str, Any] = {"target_rad": target}
    if args.trial:
        cal = pipeline.calibrate(args.trial)
        est = cal.estimate
        bound = max(float(s.crlb_rms_rad or 0.0) for s in est.sensors.values())
        revs = revolutions_for(target, bound, est.revolutions)
        rpm = args.speed or 0.5 * sum(est.speed_rpm)
        doc.update(source=str(args.trial), trial_revolutions=est.revolutions,
                   trial_crlb_rms_rad=bound, model="the trial's measured noise and motion")
    else:
        if not args.rig:
            raise UsageError("--plan: give --rig R.toml (and --speed RPM), or --trial REC.h5")
        if not args.speed or not args.speed > 0:
            raise UsageError("--plan without --trial: give the calibration speed (--speed RPM)")
        rig = Rig.from_toml(args.rig)
        rpm = args.speed
        n = rig.edges_per_rev(rig.sensors[0].name)
        one = white_noise_bound(args.noise_urad * 1e-6, rig.capture.clock_hz,
                                rpm * RAD_S_PER_RPM, len(rig.sensors), n,
                                rig.encoder.pole_pairs, 1.0)
        revs = revolutions_for(target, one, 1.0)
        doc.update(source=str(args.rig), noise_rad=args.noise_urad * 1e-6,
                   model="sensor reading noise and edge-time quantisation only (a floor: the "
                   "shaft's non-synchronous motion adds to it; give --trial for its figure)")
    secs = seconds_for(revs, rpm)
    doc.update(revolutions=int(math.ceil(revs)), speed_rpm=rpm, seconds=secs)
    if args.json:
        emit_json(doc)
    else:
        print(f"{doc['source']}: for {args.target_urad:g} µrad RMS per edge record "
              f"{doc['revolutions']} revolutions, {secs:.1f} s at {rpm:g} rpm")
        print(f"  bound from: {doc['model']}")
    return 0


def _run_auto(args: argparse.Namespace) -> int:
    from rich.console import Console
    from rich.live import Live
    from rich.table import Table

    from orbitrig.fpga.rig import Rig
    from orbitrig.host.calibration_routine import Routine
    from orbitrig.host.calibration_store import default_store

    if not args.speeds:
        raise UsageError("--auto: give the calibration speeds (--speeds 300,600)")
    try:
        speeds = [float(x) for x in args.speeds.split(",") if x.strip()]
    except ValueError:
        raise UsageError(f"--speeds '{args.speeds}': give rpm values separated by commas") from None
    if args.scenario:
        resource, rig = f"sim:{args.scenario}", None
        verify = f"sim:{args.verify_scenario}" if args.verify_scenario else None
        rig_file = args.rig or args.scenario
        options: dict[str, Any] = {"pace": "fast"}
    else:
        if not args.rig:
            raise UsageError("--auto: give the rig file (--rig R.toml) or --scenario S.toml")
        rig = Rig.from_toml(args.rig)
        resource, verify, rig_file, options = rig.capture.resource, None, args.rig, {}
    store = Path(args.store) if args.store else default_store(rig_file)
    console = Console(stderr=True, quiet=bool(args.json))
    live_state: dict[str, Any] = {}

    def panel() -> Table:
        t = Table(show_header=True, header_style="bold", box=None)
        for col in ("speed (rpm)", "drive (rpm)", "recording", "revolutions", "uncertainty",
                    "target"):
            t.add_column(col, justify="right")
        st = live_state
        if st:
            drive = st.get("drive_rpm")
            unc = st.get("uncertainty_rms_rad")
            t.add_row(f"{st.get('speed_rpm', 0):g}",
                      "settling" if not st.get("settled") else
                      ("-" if drive is None else f"{drive:.1f}"),
                      f"{st.get('elapsed_s', 0):.1f} / {st.get('seconds', 0):.1f} s",
                      f"{st.get('revolutions', 0)}",
                      "-" if unc is None else f"{unc * 1e6:.3f} µrad",
                      f"{args.target_urad:g} µrad")
        return t

    live = Live(panel(), console=console, refresh_per_second=4, transient=True)

    def progress(ev: dict[str, Any]) -> None:
        kind = ev["event"]
        if kind == "tick":
            live_state.update(ev)
            live.update(panel())
            return
        if kind == "acquire":
            live_state.update(speed_rpm=ev["speed_rpm"], seconds=ev["seconds"], elapsed_s=0.0,
                              settled=False)
            live.console.print(f"[bold]{ev['speed_rpm']:g} rpm[/]: recording {ev['seconds']:.1f}"
                               f" s -> {ev['file']}")
        elif kind == "estimate":
            live_state.update(revolutions=ev["revolutions"],
                              uncertainty_rms_rad=ev["uncertainty_rms_rad"])
            met = ev["uncertainty_rms_rad"] <= ev["target_rad"]
            lo, hi = ev["speed_measured_rpm"]
            live.console.print(
                f"  speed {lo:.1f}..{hi:.1f} rpm, {ev['revolutions']} revolutions, uncertainty "
                f"{ev['uncertainty_rms_rad'] * 1e6:.3f} µrad (target {ev['target_rad'] * 1e6:.3f})"
                + (" [green]target met[/]" if met else " [yellow]recording more[/]"))
        elif kind == "verify":
            live.console.print(f"  verification: recording {ev['seconds']:.1f} s -> {ev['file']}")
        elif kind == "verified":
            live.console.print("  verification " + ("[green]passed[/]" if ev["passed"]
                                                    else "[red]failed[/]"))
        elif kind == "warning":
            live.console.print(f"  [red]warning[/]: {ev['text']}")
        live.update(panel())

    routine = Routine(resource, args.output, speeds, args.target_urad * 1e-6, rig=rig,
                      max_duration_s=args.max_duration, verify_resource=verify,
                      resource_options=options, store=store, rig_name=str(rig_file),
                      progress=progress, overwrite=args.force)
    with live:
        result = routine.run()
    if args.json:
        emit_json(result.to_dict())
    else:
        if result.interrupted:
            print("stopped by Ctrl-C: the drive was stopped, the recordings are kept: "
                  + ", ".join(r for s in result.speeds for r in s.recordings))
            return 130
        for s in result.speeds:
            print(f"{s.speed_rpm:g} rpm: {s.revolutions} revolutions, uncertainty "
                  + ", ".join(f"{n} {u * 1e6:.3f}" for n, u in s.uncertainty_rms_rad.items())
                  + f" µrad, target {'met' if s.target_met else 'NOT met (max duration)'}, "
                  f"verification passed -> {s.table}")
        if result.previous is not None:
            _print_comparison(result.previous)
        print(f"wrote {result.output}; stored {result.stored}")
    return 130 if result.interrupted else 0

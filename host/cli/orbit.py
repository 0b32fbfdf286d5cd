"""``orbitrig orbit REC.h5``: the shaft orbit θ0(t), X(t), Y(t) reconstructed from the angle
sensors (paper Eq. 17; docs/explanation/diagnosis-chain.md).

``--calibration CAL.json`` applies a calibration table (``orbitrig calibrate``); without it the
encoder is calibrated from the recording itself (joint method) and the output says so;
``--calibration none`` uses the nominal edge angles. ``--export OUT.h5`` writes ``/orbit/t``,
``/orbit/theta0``, ``/orbit/x``, ``/orbit/y`` (s, rad, m, m) and ``/orbit/valid``; ``--plot PNG``
draws X, Y and the orbit; ``--json`` prints one JSON object.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import TYPE_CHECKING

from orbitrig.host.cli import COMMANDS
from orbitrig.host.cli._common import check_output, emit_json, save_png

if TYPE_CHECKING:
    from orbitrig.host.options import OrbitOptions


def add_calibration_args(p: argparse.ArgumentParser) -> None:
    """The options every orbit-based command shares."""
    p.add_argument("--calibration", metavar="CAL.json",
                   help="calibration table to apply; 'none' for nominal edge angles (default: "
                        "calibrate from this recording, joint method)")
    p.add_argument("--ignore-serial", action="store_true",
                   help="apply a table although its encoder serial differs from the rig's")
    p.add_argument("--exact", action="store_true",
                   help="solve Eq. 11 exactly instead of the small-displacement Eq. 17")
    p.add_argument("--interpolation", choices=("cubic", "pchip"), default="cubic",
                   help="interpolant of each sensor's angle onto the common time base")
    p.add_argument("--rate", type=float, metavar="HZ",
                   help="rate of the common time base (default: the fastest edge rate)")


def orbit_options(args: argparse.Namespace) -> OrbitOptions:
    """The orbit options of a parsed command line."""
    from orbitrig.host.options import OrbitOptions

    return OrbitOptions(exact=args.exact, interpolation=args.interpolation, rate_hz=args.rate,
                        ignore_serial=args.ignore_serial)


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("orbit", help=COMMANDS["orbit"],
                       description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("recording", metavar="REC.h5", help="the recording")
    add_calibration_args(p)
    p.add_argument("--export", metavar="OUT.h5", help="write /orbit/t, theta0, x, y (HDF5)")
    p.add_argument("--plot", metavar="PNG", help="draw X(t), Y(t) and the orbit")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from orbitrig.host import pipeline

    check_output(args.export, "--export")
    check_output(args.plot, "--plot")
    options = orbit_options(args)
    arrays = pipeline.read_recording(args.recording)
    if not args.json and args.calibration is None:
        print("calibrating the encoder from the recording (joint method)...", file=sys.stderr)
    table, cal_text = pipeline.table_for(arrays, args.calibration, args.ignore_serial)
    orbit = pipeline.orbit_with_table(arrays, table, options)
    fig = pipeline.orbit_summary(orbit, cal_text, arrays)
    written = []
    if args.export:
        written.append(str(pipeline.export_orbit(args.export, orbit, cal_text, arrays.path)))
    if args.plot:
        from orbitrig.analysis import plots

        png = plots.png_bytes(plots.orbit_time_figure(orbit, title=Path(arrays.path).name))
        written.append(str(save_png(args.plot, png)))
    fig["written"] = written
    if args.json:
        emit_json(fig)
        return 0
    print(f"orbit of {arrays.path} ({orbit.duration_s:.2f} s at {fig['speed_rpm']:.1f} rpm)")
    print(f"  calibration  {cal_text}")
    print("  sensors      " + ", ".join(f"{s['name']} at {s['angle_deg']:.1f}°"
                                        for s in fig["sensors"])
          + f" on R = {orbit.radius_m * 1e3:g} mm; cond(P) = {orbit.condition_number:.3f}"
          + (" (least squares)" if len(orbit.sensors) > 3 else ""))
    print(f"  time base    {orbit.t.size} samples at {orbit.rate_hz:.1f} Hz "
          f"({args.interpolation} interpolation; {100 * fig['valid_fraction']:.2f} % valid)"
          + ("; exact Eq. 11 inversion" if orbit.exact else ""))
    print(f"  X RMS        {fig['x_rms_m'] * 1e6:.3f} µm   Y RMS {fig['y_rms_m'] * 1e6:.3f} µm "
          "(about the mean position; revolution pattern included, with the ring's own "
          "once-per-revolution error that no calibration can tell from runout)")
    for w in orbit.warnings:
        print(f"  warning      {w}")
    for w in written:
        print(f"  wrote        {w}")
    return 0

"""``orbitrig diagnose REC.h5``: bearing-fault indicators from a recording (paper §4.6–4.9;
docs/how-to/diagnose.md).

The orbit from the angle sensors (and from the probes, when the recording has two or more) is
taken to the angle domain, its revolution average removed, the fault order searched near the
test bearing's theoretical order, the orbit averaged at the cage period; the semi-major axis L
of its PCA ellipse, the defect direction and the spectral indicator I follow. ``--report
OUT.html`` writes a self-contained report with the figures; ``--json`` prints one JSON object.
Without ``--calibration`` the encoder is calibrated from the recording itself (joint method).

Accelerometers get the envelope diagnosis beside it: the fast kurtogram chooses the band (or
``--envelope-band``), the squared envelope is order-tracked on the shaft angle (encoder, tach or
nominal speed), and inner, outer, element and cage faults of the test bearing are called from the
harmonics that stand out (JSON keys ``bearing_faults`` and ``envelope``). A recording without
angle sensors (imported vibration data) gets the envelope diagnosis alone.
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path
from typing import TYPE_CHECKING

from orbitrig.host.cli import COMMANDS
from orbitrig.host.cli._common import emit_json
from orbitrig.host.cli.orbit import add_calibration_args, orbit_options
from orbitrig.host.errors import OutputError

if TYPE_CHECKING:
    from orbitrig.analysis.bearing_faults import EnvelopeResult
    from orbitrig.analysis.diagnosis import Diagnosis
    from orbitrig.host.options import DiagnosisOptions

#: the options of add_diagnosis_args, by their argparse names
DIAGNOSIS_DESTS = ("bearing", "ring", "fault_order", "search_halfwidth", "fault_method",
                   "harmonics", "samples_per_rev", "segment_revs", "probe_notch", "orbit_notch",
                   "no_probes", "envelope_band", "no_envelope")


def add_diagnosis_args(p: argparse.ArgumentParser) -> None:
    """Options of the diagnosis chain (shared with the demo)."""
    g = p.add_argument_group("diagnosis")
    g.add_argument("--bearing", metavar="NAME",
                   help="[[bearing]] to diagnose (default: the rig's role = \"test\" bearing)")
    g.add_argument("--ring", choices=("inner", "outer"),
                   help="ring of the defect to look for (default: the bearing's stationary "
                        "ring, the paper's case)")
    g.add_argument("--fault-order", type=float, metavar="F",
                   help="theoretical fault order (default: from the bearing geometry)")
    g.add_argument("--search-halfwidth", type=float, metavar="ORDERS",
                   help="fault-order search half-width δ (default: 3 %% of the fault order)")
    g.add_argument("--fault-method", default="comb", metavar="comb|K",
                   help="fault-order search: comb (every harmonic votes, default) or a harmonic "
                        "number K (the paper's f̂0 = f̂_K/K)")
    g.add_argument("--harmonics", default="2-10", help="harmonics summed in I (default 2-10)")
    g.add_argument("--samples-per-rev", type=int, metavar="N",
                   help="angle grid (default: the edge density)")
    g.add_argument("--segment-revs", type=float, default=16.0, metavar="R",
                   help="Welch segment length in revolutions (default 16)")
    g.add_argument("--probe-notch", action="append", metavar="LO:HI|auto|none",
                   help="probe resonance band to remove, Hz (repeatable; default auto: bands "
                        "where the probes exceed the angle sensors)")
    g.add_argument("--orbit-notch", action="append", metavar="LO:HI",
                   help="band to remove from the angle-sensor orbit, Hz (repeatable)")
    g.add_argument("--no-probes", action="store_true", help="leave the probes out")
    g.add_argument("--envelope-band", metavar="LO:HI",
                   help="accelerometers' demodulation band, Hz (default: the fast kurtogram's "
                        "choice)")
    g.add_argument("--no-envelope", action="store_true",
                   help="leave the accelerometers' envelope diagnosis out")


def diagnosis_options(args: argparse.Namespace) -> DiagnosisOptions:
    """The diagnosis options of a parsed command line (malformed values: ``UsageError``)."""
    from orbitrig.host.options import DiagnosisOptions

    return DiagnosisOptions.from_mapping({k: getattr(args, k) for k in DIAGNOSIS_DESTS})


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("diagnose", help=COMMANDS["diagnose"],
                       description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("recording", metavar="REC.h5", help="the recording")
    add_calibration_args(p)
    add_diagnosis_args(p)
    p.add_argument("--report", metavar="OUT.html", help="write a self-contained HTML report")
    p.add_argument("--plots", metavar="DIR", help="also write the report's figures as PNG files")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=run)


def _um(v: float) -> str:
    return f"{v * 1e6:.3f} µm"


def print_envelope_table(results: list[EnvelopeResult]) -> None:
    """The envelope evidence of each accelerometer and fault kind."""
    for r in results:
        print(f"  envelope {r.channel}: band {r.band_hz[0]:.0f}-{r.band_hz[1]:.0f} Hz, "
              f"{60 * r.speed_hz:.1f} rpm ({r.speed_source})")
        print(f"    {'fault':8s}{'theory':>9s}{'found':>9s}{'harmonics':>11s}{'dB':>7s}"
              f"{'sidebands':>11s}  called")
        for e in r.evidence:
            sb = f"{e.sidebands}/{e.sidebands_looked}" if e.sidebands_looked else "-"
            print(f"    {e.fault:8s}{e.theoretical:9.4f}{e.order:9.4f}{e.harmonics:>11d}"
                  f"{e.snr_db:7.1f}{sb:>11s}  {'yes' if e.detected else 'no'}")


def print_table(d: Diagnosis) -> None:
    """The indicators of each source, side by side."""
    srcs = [d.angle] + ([d.probes] if d.probes is not None else [])
    rows = [("", [s.label for s in srcs]),
            ("L (semi-major axis)", [_um(s.ellipse.semi_major_axis_m) for s in srcs]),
            ("defect axis (0-180°)", [f"{s.ellipse.axis_deg:.1f}°" for s in srcs]),
            ("larger excursions towards", [f"{s.ellipse.direction_deg:.1f}°" if s.ellipse.sided
                                           else "either way" for s in srcs]),
            ("I (harmonics " + "-".join(str(k) for k in (d.settings.indicator_harmonics[0],
                                                        d.settings.indicator_harmonics[-1]))
             + ")", [f"{s.indicator.value:.4f}" for s in srcs]),
            ("non-synchronous RMS",
             [_um(math.sqrt(float((abs(s.residual) ** 2).mean()))) for s in srcs]),
            ("own fault-order estimate", [f"{s.fault.estimated:.4f}" for s in srcs])]
    for label, vals in rows:
        print(f"  {label:26s}" + "".join(f"{v:>18s}" for v in vals))


def run(args: argparse.Namespace) -> int:
    from orbitrig.host import pipeline
    from orbitrig.host.report import Run, diagnosis_images, diagnosis_report, save_images

    options = diagnosis_options(args)
    o_options = orbit_options(args)
    arrays = pipeline.read_recording(args.recording)
    if pipeline.has_edges(arrays):
        options.settings(arrays.rig)      # bad options fail before the long steps
    else:
        options.bearing_of(arrays.rig)
    if args.plots and Path(args.plots).exists() and not Path(args.plots).is_dir():
        raise OutputError(f"--plots {args.plots}: is a file; give a folder")
    if not args.json and args.calibration is None and pipeline.has_edges(arrays):
        print("calibrating the encoder from the recording (joint method)...", file=sys.stderr)
    run_ = pipeline.diagnose_any(arrays, args.calibration, options, o_options)
    d, out = run_.diagnosis, run_.summary
    written = []
    if args.report:
        name = Path(arrays.path).stem
        written = [str(p) for p in diagnosis_report(
            args.report, f"orbitrig diagnosis: {name}",
            [Run(name, d, run_.facts, run_.envelope)],
            source=str(arrays.path), png_dir=args.plots)]
    elif args.plots:
        written = [str(p) for p in save_images(args.plots, diagnosis_images(
            Path(arrays.path).stem, d, run_.envelope))]
    out["written"] = written
    if args.json:
        emit_json(out)
        return 0
    print(f"diagnosis of {arrays.path}")
    for k, v in run_.facts:
        print(f"  {k:12s} {v}")
    if d is not None:
        print_table(d)
    print_envelope_table(run_.envelope)
    for n in (d.notes if d is not None else []) + [x for r in run_.envelope for x in r.notes]:
        print(f"  note         {n}")
    for w in written:
        print(f"  wrote        {w}")
    return 0

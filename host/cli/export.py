"""``orbitrig export REC.h5 --to tdms|mat -o OUT``: a recording for other programs.

The edges of every sensor (ticks, seconds and levels), the analog channels as waveforms in SI
units with their scale, the events, the drive's telemetry, the rig file's text and, with
``--calibration CAL.json``, the calibration table. The layouts (TDMS groups and channels, MAT
variables) are in docs/reference/recording-format.md; ``orbitrig import`` reads the TDMS back
without ``--map``.
"""

from __future__ import annotations

import argparse

from orbitrig.host.cli import COMMANDS
from orbitrig.host.cli._common import emit_json


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("export", help=COMMANDS["export"], description=__doc__,
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("recording", metavar="REC.h5", help="the recording")
    p.add_argument("--to", choices=("tdms", "mat"), required=True, help="the file format")
    p.add_argument("-o", "--output", metavar="OUT", required=True, help="the file to write")
    p.add_argument("--calibration", metavar="CAL.json",
                   help="a calibration table to include (checked against the recording's rig)")
    p.add_argument("--force", action="store_true", help="overwrite OUT if it exists")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from orbitrig.host.exporting import export_recording

    res = export_recording(args.recording, args.output, args.to, calibration=args.calibration,
                           overwrite=args.force)
    if args.json:
        emit_json(res.to_dict())
        return 0
    edges = ", ".join(f"{k} {v}" for k, v in res.edges.items()) or "none"
    analog = ", ".join(f"{k} {v}" for k, v in res.analog.items()) or "none"
    print(f"{res.path}: {res.format.upper()} of {args.recording}: edges {edges}; analog "
          f"samples {analog}; {res.events} events, {res.drive} drive samples")
    return 0

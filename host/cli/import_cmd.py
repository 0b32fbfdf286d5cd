"""``orbitrig import SRC -o REC.h5 --rig RIG.toml``: another program's file as an orbitrig
recording (logic-analyser CSV, LabVIEW TDMS, MATLAB MAT; the format from the suffix or
``--format``). The recording has no ``/raw/words``; its root attributes name the source file,
its SHA-256 and these options, and every other command reads it as usual
(docs/how-to/import-export.md).
"""

from __future__ import annotations

import argparse
from orbitrig.host.cli import COMMANDS
from orbitrig.host.cli._common import emit_json


def _fs(text: str) -> float | str:
    try:
        return float(text)
    except ValueError:
        return text


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("import", help=COMMANDS["import"], description=__doc__,
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("source", metavar="SRC", help="the file to import (.csv, .tdms, .mat)")
    p.add_argument("-o", "--output", metavar="REC.h5", required=True,
                   help="the recording to write")
    p.add_argument("--rig", metavar="RIG.toml",
                   help="rig file naming the sensors and analog channels (default: the one a "
                        "file written by orbitrig export carries)")
    p.add_argument("--format", choices=("csv", "mat", "tdms"),
                   help="the source's format (default: from its suffix)")
    p.add_argument("--map", action="append", metavar="NAME=ITEM", default=[],
                   help="rig channel NAME takes the file's ITEM: a CSV column, a TDMS "
                        "GROUP/CHANNEL, a MAT variable or STRUCT.FIELD (repeatable)")
    p.add_argument("--edges", choices=("rising", "falling", "both"),
                   help="edges kept from a level column (default: the rig's [capture] "
                        "edge_mode)")
    p.add_argument("--clock-hz", type=float, metavar="HZ",
                   help="tick of the imported timestamps (default: the finest time step of "
                        "the file, reported)")
    p.add_argument("--fs", type=_fs, metavar="HZ|VARIABLE",
                   help="sampling rate of signals without a time vector, or the variable "
                        "holding it")
    p.add_argument("--unit", choices=("g", "m/s2", "m", "V"),
                   help="unit of the imported signals (a rig channel's scale applies to V)")
    p.add_argument("--speed-rpm", type=float, metavar="RPM",
                   help="nominal shaft speed (rev/min; searched around, not trusted)")
    p.add_argument("--tach", metavar="VARIABLE", help="tachometer signal for the shaft angle")
    p.add_argument("--tach-ppr", type=int, default=1, metavar="N",
                   help="tachometer pulses per revolution (default 1)")
    p.add_argument("--force", action="store_true", help="overwrite REC.h5 if it exists")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from orbitrig.host.importing.base import ImportOptions, import_recording

    opts = ImportOptions(mapping=args.map, edges=args.edges, clock_hz=args.clock_hz,
                         fs=args.fs, unit=args.unit, speed_rpm=args.speed_rpm, tach=args.tach,
                         tach_ppr=args.tach_ppr)
    res = import_recording(args.source, args.output, args.rig, fmt=args.format, options=opts,
                           overwrite=args.force)
    if args.json:
        emit_json(res.to_dict())
        return 0
    print(f"{res.path}: imported from {res.source} ({res.format})")
    for name, n in res.edges.items():
        print(f"  edges     {name}: {n}")
    for name, n in res.analog.items():
        print(f"  analog    {name}: {n} samples")
    for note in res.notes:
        print(f"  note      {note}")
    return 0

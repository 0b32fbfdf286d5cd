"""The ``orbitrig`` command line: a thin layer over the Python API (:mod:`orbitrig`).

Each built-in subcommand is a module of this package defining ``register(subparsers)`` (of
the command's name; ``import`` is ``import_cmd``);
packages that ``host`` must not import (``sim``) add theirs through the ``orbitrig.commands``
entry-point group. Only the subcommand being run is imported (with what it needs): the others
appear in the parser as their one-line help, so ``orbitrig --help`` and ``orbitrig COMMAND
--help`` start without loading numpy, numba or the acquisition stack. Errors of orbitrig print
as one line naming what is wrong, with exit status 2.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys
from collections.abc import Sequence
from importlib.metadata import entry_points

#: built-in subcommands: name → one-line help (the module of the same name registers it)
COMMANDS = {
    "acquire": "record a test (emulator or real board) into an HDF5 file",
    "calibrate": "estimate the encoder signature, write a calibration table",
    "campaign": "run a study of many recordings on Dask",
    "demo": "run the whole chain on the built-in emulator",
    "diagnose": "bearing-fault indicators from a recording",
    "drive": "rig drive over CAN: status, set-speed, stop, reset",
    "export": "write a recording as TDMS or MAT for other programs",
    "import": "make a recording from a CSV, TDMS or MAT file of another program",
    "info": "summarise a recording",
    "orbit": "reconstruct the shaft orbit from the angle sensors",
    "sensor": "configure and check an angle sensor's iC-MQ (serial bridge)",
    "view": "watch a recording live in the browser (also one being written)",
    "trend": "indicator trends over a long run, window by window (also while it records)",
}


#: subcommands whose module has another name (``import`` is a Python keyword)
_MODULES = {"import": "import_cmd"}


def _version() -> str:
    from orbitrig.common import version

    return version()


def build_parser(command: str | None = None) -> argparse.ArgumentParser:
    """The argument parser. ``command``: register only that subcommand in full (the others
    show their one-line help); None registers every one (the CLI reference is made so)."""
    parser = argparse.ArgumentParser(
        prog="orbitrig",
        description="Acquisition, calibration and orbit analysis for angle-sensor bearing rigs.")
    parser.add_argument("--version", action="version", version=f"orbitrig {_version()}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name in sorted(COMMANDS):
        if command is None or command == name:
            importlib.import_module(f"{__name__}.{_MODULES.get(name, name)}").register(sub)
        else:
            sub.add_parser(name, help=COMMANDS[name])
    for ep in entry_points(group="orbitrig.commands"):
        ep.load()(sub)
    return parser


def _command_of(argv: Sequence[str]) -> str:
    """The subcommand named on a command line ("" when none is: ``orbitrig --help``)."""
    for a in argv:
        if not a.startswith("-"):
            return a
    return ""


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``orbitrig`` console script."""
    # One BLAS thread, set before numpy is first imported (a limit set later reaches only the
    # libraries already loaded): BLAS is not on orbitrig's hot paths, and parallel work is done
    # by our own threads and Dask workers, which inherit this and so do not oversubscribe the
    # cores. An operator's own setting wins.
    for var in ("OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ.setdefault(var, "1")
    from orbitrig.fpga.errors import OrbitrigError

    args_in = sys.argv[1:] if argv is None else list(argv)
    parser = build_parser(_command_of(args_in))
    args = parser.parse_args(args_in)
    if "numpy" in sys.modules:
        # called in-process (tests, notebooks) numpy may be loaded already: limit what is loaded
        from threadpoolctl import threadpool_limits

        threadpool_limits(limits=1, user_api="blas")
    try:
        return int(args.func(args) or 0)
    except OrbitrigError as exc:
        print(f"orbitrig {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"orbitrig {args.command}: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        # the reader of our output went away (e.g. `| head`): not an error of the command
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0


if __name__ == "__main__":
    sys.exit(main())

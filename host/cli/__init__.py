"""The ``orbitrig`` command line.

Each subcommand is a module of this package defining ``register(subparsers)``; packages that
``host`` must not import (``sim``) add their subcommands through the ``orbitrig.commands`` entry
point group. Errors of orbitrig print as one line naming what is wrong, with exit status 2.
"""

from __future__ import annotations

import argparse
import importlib
import os
import pkgutil
import sys
from importlib.metadata import entry_points

# One BLAS thread, set before numpy is first imported (a limit set later through threadpoolctl
# reaches only the libraries already loaded): BLAS is not on orbitrig's hot paths (measured:
# bench/analyze.py takes the same time with one or two OpenBLAS threads), and parallel work is
# done by our own threads and Dask workers, which inherit this and so do not oversubscribe the
# cores. An operator's own setting wins.
for _var in ("OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

from threadpoolctl import threadpool_limits  # noqa: E402

from orbitrig.fpga.errors import OrbitrigError


def build_parser() -> argparse.ArgumentParser:
    """The full argument parser (built-in and plugged-in subcommands)."""
    parser = argparse.ArgumentParser(
        prog="orbitrig",
        description="Acquisition, calibration and orbit analysis for angle-sensor bearing rigs.")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for mod in sorted(m.name for m in pkgutil.iter_modules(__path__) if not m.name.startswith("_")):
        importlib.import_module(f"{__name__}.{mod}").register(sub)
    for ep in entry_points(group="orbitrig.commands"):
        ep.load()(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``orbitrig`` console script."""
    parser = build_parser()
    # called in-process (tests, notebooks) numpy may be loaded already: limit what is loaded
    threadpool_limits(limits=1, user_api="blas")
    args = parser.parse_args(argv)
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

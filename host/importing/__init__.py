"""Making orbitrig recordings from other programs' files: logic-analyser CSV exports, LabVIEW
TDMS files and MATLAB MAT files.

:func:`import_recording` (``orbitrig import``) reads a file with the reader of its format and
writes a normal orbitrig recording (``docs/reference/recording-format.md``), so every command
works on it. Each format is one module of this package providing
``read_source(path, rig, options) -> ImportedData`` (:mod:`orbitrig.host.importing.base`);
:data:`FORMATS` names them and :func:`guess_format` picks one from the file's suffix.
"""

from __future__ import annotations

import importlib
from pathlib import Path
from types import ModuleType
from typing import TYPE_CHECKING

from orbitrig.host.errors import ImportFormatError, UsageError

if TYPE_CHECKING:
    from orbitrig.fpga.rig import Rig
    from orbitrig.host.importing.base import ImportOptions, ImportResult

#: format name → the module holding its ``read_source``
FORMATS = {"csv": "orbitrig.host.importing.csv_edges",
           "tdms": "orbitrig.host.importing.tdms",
           "mat": "orbitrig.host.importing.mat"}

#: file suffix (lower case) → format name
SUFFIXES = {".csv": "csv", ".txt": "csv", ".tdms": "tdms", ".mat": "mat"}

__all__ = ["FORMATS", "SUFFIXES", "guess_format", "import_recording", "reader"]


def guess_format(path: str | Path, fmt: str | None = None) -> str:
    """The format of ``path``: ``fmt`` when given (checked), else from the file's suffix."""
    if fmt is not None:
        if fmt not in FORMATS:
            raise UsageError(f"--format {fmt}: use one of {', '.join(sorted(FORMATS))}")
        return fmt
    suffix = Path(path).suffix.lower()
    try:
        return SUFFIXES[suffix]
    except KeyError:
        raise UsageError(f"{path}: cannot tell the format from the suffix '{suffix}'; give "
                         f"--format ({', '.join(sorted(FORMATS))})") from None


def reader(fmt: str) -> ModuleType:
    """The module reading format ``fmt`` (an :class:`ImportFormatError` when it is missing)."""
    name = FORMATS[guess_format("", fmt)]
    try:
        return importlib.import_module(name)
    except ModuleNotFoundError as exc:
        if exc.name != name:
            raise
        raise ImportFormatError(f"format '{fmt}': its reader {name} is not part of this "
                                "orbitrig installation; install a version that has it") from None


def import_recording(src: str | Path, out: str | Path, rig: Rig | str | Path | None,
                     fmt: str | None = None, options: ImportOptions | None = None,
                     overwrite: bool = False) -> ImportResult:
    """Read ``src`` and write the orbitrig recording ``out``
    (:func:`orbitrig.host.importing.base.import_recording`, loaded when called)."""
    from orbitrig.host.importing.base import import_recording as _impl

    return _impl(src, out, rig, fmt, options, overwrite)

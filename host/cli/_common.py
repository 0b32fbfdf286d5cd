"""Helpers shared by the subcommands: JSON output, output-file checks and the example files.

Only the standard library at import time: building the parser must stay quick."""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

from orbitrig.host.errors import OutputError


def _plain(obj: Any) -> Any:
    import numpy as np

    if isinstance(obj, dict):
        return {str(k): _plain(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_plain(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return _plain(obj.tolist())
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, Path):
        return str(obj)
    return obj


def emit_json(obj: dict[str, Any]) -> None:
    """Print one JSON object on one line (the last line of the command's output)."""
    print(json.dumps(_plain(obj), sort_keys=False), flush=True)


def examples_dir() -> Path:
    """Where the shipped example rig and scenario files are (ORBITRIG_EXAMPLES overrides)."""
    env = os.environ.get("ORBITRIG_EXAMPLES")
    if env:
        return Path(env)
    return Path(__file__).resolve().parents[2] / "examples"


def check_output(path: str | Path | None, option: str) -> None:
    """Fail before the long steps when an output file cannot be created (missing folder)."""
    if path is None:
        return
    parent = Path(path).expanduser().resolve().parent
    if not parent.is_dir():
        raise OutputError(f"{option} {path}: folder {parent} does not exist; create it first")
    if Path(path).is_dir():
        raise OutputError(f"{option} {path}: is a folder; give a file name")


def save_png(path: str | Path, png: bytes) -> Path:
    """Write PNG bytes, with a one-line error naming the file."""
    p = Path(path)
    try:
        p.write_bytes(png)
    except OSError as exc:
        raise OutputError(f"{p}: cannot write the plot ({exc.strerror})") from None
    return p

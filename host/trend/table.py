"""The trend table on disk: Parquet (pyarrow), one row per window, its metadata under the
schema key ``orbitrig.trend`` (JSON: source files, window and step, calibration, alarms,
whether the run is complete). The file is rewritten whole and renamed into place at each
update, so a reader (the browser view, a notebook) always opens a complete table while it
grows."""

from __future__ import annotations

import json
import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from orbitrig.host.errors import OutputError, RecordingError

META_KEY = b"orbitrig.trend"


def columns_of(rows: Sequence[dict[str, Any]]) -> list[str]:
    """The union of the rows' keys, in the order they first appear."""
    seen: dict[str, None] = {}
    for r in rows:
        for k in r:
            seen.setdefault(k, None)
    return list(seen)


def to_arrow(rows: Sequence[dict[str, Any]], meta: dict[str, Any]) -> Any:
    """The rows as a ``pyarrow.Table`` (a key missing from a row is null there)."""
    import pyarrow as pa

    cols = columns_of(rows)
    arrays = {}
    for c in cols:
        vals = [r.get(c) for r in rows]
        try:
            arrays[c] = pa.array(vals)
        except (pa.ArrowInvalid, pa.ArrowTypeError):
            # mixed kinds across windows (a number here, a text there): keep the text
            arrays[c] = pa.array([None if v is None else str(v) for v in vals], pa.string())
    table = pa.table(arrays) if arrays else pa.table({"t_start_s": pa.array([], pa.float64()),
                                                      "t_end_s": pa.array([], pa.float64())})
    return table.replace_schema_metadata({META_KEY: json.dumps(meta, default=str).encode()})


def write(path: str | Path, rows: Sequence[dict[str, Any]], meta: dict[str, Any]) -> Path:
    """Write the trend table (atomically: a temporary file renamed into place)."""
    import pyarrow.parquet as pq

    p = Path(path)
    tmp = p.with_name(f".{p.name}.tmp{os.getpid()}")
    try:
        pq.write_table(to_arrow(rows, meta), tmp)
        os.replace(tmp, p)
    except OSError as exc:
        tmp.unlink(missing_ok=True)
        raise OutputError(f"{p}: cannot write the trend table ({exc.strerror or exc}); check "
                          "the folder exists and has room") from None
    return p


def read_parquet(path: str | Path) -> Any:
    """The ``pyarrow.Table`` of a Parquet file, from one read of its bytes: opened by its path,
    pyarrow opens the file more than once, and a writer renaming a new table into place between
    two opens gives a footer and pages of different versions. A whole read takes one version
    (the open file is the old one after a rename). Raises OSError or pyarrow's ArrowInvalid."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    return pq.read_table(pa.BufferReader(Path(path).read_bytes()))


def read(path: str | Path) -> tuple[Any, dict[str, Any]]:
    """A trend table and its metadata (``RecordingError`` for a file that is not one)."""
    import pyarrow as pa

    p = Path(path)
    try:
        table = read_parquet(p)
    except (OSError, pa.ArrowInvalid) as exc:
        raise RecordingError(f"{p}: not a readable trend table ({exc})") from None
    raw = (table.schema.metadata or {}).get(META_KEY)
    if raw is None:
        raise RecordingError(f"{p}: not an orbitrig trend table (no '{META_KEY.decode()}' "
                             "metadata); make one with orbitrig trend")
    try:
        meta = json.loads(raw)
    except ValueError:
        raise RecordingError(f"{p}: the trend metadata is not JSON") from None
    return table, meta

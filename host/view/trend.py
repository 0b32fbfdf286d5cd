"""The view's trend panel: a trend table (Parquet, one row per analysis window, written by
``orbitrig trend``) read again whenever the file changes, so a trend still being written is
followed. Every numeric column is plotted against ``t_start_s``; the ``alarm`` column marks the
windows where an alarm was active (``alarms`` names them).
"""

from __future__ import annotations

import math
import os
from pathlib import Path
from typing import Any

#: columns that are the time axis or bookkeeping, not a quantity to plot
_NOT_PLOTTED = frozenset({"t_start_s", "t_end_s", "alarm", "alarm_raised", "window",
                          "segment"})


def default_trend(recording: str | Path) -> Path | None:
    """``REC.trend.parquet`` beside ``REC.h5`` when it exists, else None."""
    p = Path(recording)
    q = p.with_name(p.stem + ".trend.parquet")
    return q if q.is_file() else None


class TrendFile:
    """A trend table re-read on change (size or modification time)."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self._stamp: tuple[int, int] | None = None
        self.data: dict[str, Any] = {"file": self.path.name, "columns": {}, "t": [],
                                     "alarm": [], "alarms": [], "error": "not read yet"}
        self.version = 0

    def poll(self) -> bool:
        """Read the table again if it changed; True when :attr:`data` changed. A table being
        rewritten (unreadable for a moment) keeps the previous data and is tried again."""
        try:
            st = os.stat(self.path)
        except OSError:
            if self._stamp is not None or self.data.get("error") != "no such file":
                self._stamp = None
                self.data = {**self.data, "error": f"{self.path.name}: no such file (yet)"}
                self.version += 1
                return True
            return False
        stamp = (st.st_mtime_ns, st.st_size)
        if stamp == self._stamp:
            return False
        try:
            from orbitrig.host.trend.table import read_parquet   # (not at start: pyarrow)

            table = read_parquet(self.path)
        except (OSError, ValueError) as exc:     # pyarrow's errors derive from these
            self.data = {**self.data, "error": f"{self.path.name}: not readable as Parquet "
                                               f"({str(exc).splitlines()[0]})"}
            self.version += 1
            return True
        self._stamp = stamp
        self.data = self._columns(table)
        self.version += 1
        return True

    def _columns(self, table: Any) -> dict[str, Any]:
        import pyarrow as pa

        names = table.column_names
        if "t_start_s" not in names:
            return {"file": self.path.name, "columns": {}, "t": [], "alarm": [], "alarms": [],
                    "error": f"{self.path.name}: no column t_start_s (not a trend table)"}
        t = _floats(table.column("t_start_s").to_pylist())
        cols: dict[str, list[float | None]] = {}
        for name in names:
            if name in _NOT_PLOTTED:
                continue
            typ = table.schema.field(name).type
            if pa.types.is_integer(typ) or pa.types.is_floating(typ):
                cols[name] = _floats(table.column(name).to_pylist())
        alarm: list[bool] = []
        if "alarm" in names:
            alarm = [bool(v) for v in table.column("alarm").to_pylist()]
        alarms: list[str] = []
        if "alarms" in names:
            alarms = ["" if v is None else str(v) for v in table.column("alarms").to_pylist()]
        return {"file": self.path.name, "columns": cols, "t": t, "alarm": alarm,
                "alarms": alarms, "error": None, "rows": table.num_rows}


def _floats(values: list[Any]) -> list[float | None]:
    out: list[float | None] = []
    for v in values:
        try:
            f = float(v)
        except (TypeError, ValueError):
            f = math.nan
        out.append(f if math.isfinite(f) else None)
    return out

"""The time index of a recording: from a time to the rows of its tick datasets, so a window of
a long recording is read as a slice (memory bounded by the window, not by the recording).

For each tick dataset (``/edges/<sensor>/tick``, ``/analog/<probe>/tick``) and the truth's
time axis (``/truth/t``), the index keeps the tick of every :data:`STRIDE`-th row and of the
last row. A query for ``[t0, t1)`` gives a row range that holds every row of that time span
(one stride of margin each side of the sampled ticks); :func:`trim` selects the span's rows
once it is read. A sampled tick out of order with its neighbours (a damaged timestamp) is
left out at query time (:func:`ordered`), so it only widens the range read, never loses rows.

The index is built once (only the sampled rows are read, one strided read per dataset: about
1.1 ms per 100 sampled rows on an uncompressed recording, measured on a shared 2-core machine)
and cached beside the recording as ``REC.index.npz`` (a plain numpy archive, read without
pickle); where that folder cannot be written, under ``$XDG_CACHE_HOME/orbitrig/index``. A
growing recording's index is extended from its last sampled row; a cached index whose identity
(start tick, start time, rig) or last sampled tick differs from the recording is rebuilt.
"""

from __future__ import annotations

import hashlib
import json
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import h5py
import numpy as np

#: rows between two sampled ticks: 8192 rows are 64 KiB of ticks, a small read around a window
STRIDE = 8192
INDEX_FORMAT = "orbitrig-time-index"
INDEX_VERSION = 1


@dataclass
class ColumnIndex:
    """The sampled ticks of one tick dataset: ``tick[k]`` is the tick of row ``k·STRIDE``;
    ``rows``: the dataset's length when indexed; ``last``: the tick of its last row."""

    tick: np.ndarray
    rows: int = 0
    last: int = 0
    _kept: tuple[Any, ...] | None = field(default=None, init=False, repr=False, compare=False)

    def kept(self) -> tuple[np.ndarray, np.ndarray]:
        """The sampled rows and their ticks in time order (:func:`ordered`), last row included;
        worked out once per state of the column (a run asks it for every window)."""
        key = (self.tick, self.tick.size, self.rows, self.last)
        if self._kept is None or self._kept[0] is not key[0] or self._kept[1:4] != key[1:]:
            pos = np.append(np.arange(self.tick.size, dtype=np.int64) * STRIDE, self.rows - 1)
            tk = np.append(self.tick, self.last)
            ok = ordered(tk)
            self._kept = (*key, pos[ok], tk[ok])
        return self._kept[4], self._kept[5]

    def span(self, tick0: float, tick1: float) -> tuple[int, int]:
        """A row range ``[a, b)`` holding every row with ``tick0 <= tick < tick1``."""
        if self.rows == 0:
            return 0, 0
        pos, tk = self.kept()
        k0 = int(np.searchsorted(tk, tick0, side="right")) - 1
        a = 0 if k0 < 0 else int(pos[k0])
        k1 = int(np.searchsorted(tk, tick1, side="left"))
        b = self.rows if k1 >= pos.size else int(pos[k1]) + 1
        return a, max(a, min(b, self.rows))


def ordered(tick: np.ndarray) -> np.ndarray:
    """Mask of the sampled ticks that keep the time order: a sample out of order with its
    neighbours (a damaged timestamp) is left out, with the one after a jump back; what is left
    is non-decreasing. Leaving a sample out only widens the rows read around it."""
    n = tick.size
    if n < 3:
        return np.ones(n, bool)
    up = np.ones(n, bool)
    up[1:] = tick[1:] >= tick[:-1]
    down = np.ones(n, bool)
    down[:-1] = tick[:-1] <= tick[1:]
    ok = up & down
    ok[0] = down[0] or not up[1]
    ok[-1] = up[-1] or not down[-2]
    big = np.where(ok, tick, np.iinfo(np.int64).min)
    small = np.where(ok, tick, np.iinfo(np.int64).max)
    ok &= (tick >= np.maximum.accumulate(big)) & (tick <= np.minimum.accumulate(small[::-1])[::-1])
    return ok


@dataclass
class TimeIndex:
    """The index of one recording: column name (dataset path) → :class:`ColumnIndex`."""

    identity: dict[str, Any]
    columns: dict[str, ColumnIndex] = field(default_factory=dict)

    def span(self, column: str, tick0: float, tick1: float) -> tuple[int, int]:
        """Rows of ``column`` covering ``[tick0, tick1)`` (``(0, 0)`` for an unknown column)."""
        c = self.columns.get(column)
        return (0, 0) if c is None else c.span(tick0, tick1)


def tick_columns(f: h5py.File) -> dict[str, str]:
    """The tick datasets of an open recording: index name → dataset path."""
    out = {}
    for group in ("edges", "analog"):
        if group in f:
            for name in f[group]:
                if f"{group}/{name}/tick" in f:
                    out[f"{group}/{name}"] = f"{group}/{name}/tick"
    if "truth/t" in f:
        out["truth"] = "truth/t"
    return out


def column_rows(f: h5py.File, name: str) -> int:
    """Rows of a column group (the shortest of its datasets: a crash between two writes)."""
    if name == "truth":
        keys = [k for k in f["truth"] if isinstance(f[f"truth/{k}"], h5py.Dataset)]
        return min(int(f[f"truth/{k}"].shape[0]) for k in keys) if keys else 0
    g = f[name]
    return min(int(g[k].shape[0]) for k in g if isinstance(g[k], h5py.Dataset))


def identity_of(f: h5py.File) -> dict[str, Any]:
    """What ties an index to its recording: start tick, start time, clock, and the rig's hash."""
    rig = f.attrs.get("rig", "")
    rig_b = rig.encode("utf-8") if isinstance(rig, str) else bytes(rig)
    st = f.attrs.get("start_time", "")
    return {"start_tick": int(f.attrs.get("start_tick", 0)),
            "start_time": st.decode() if isinstance(st, bytes) else str(st),
            "clock_hz": float(f.attrs.get("clock_hz", 0.0)),
            "rig_sha256": hashlib.sha256(rig_b).hexdigest()}


def as_ticks(name: str, values: np.ndarray, identity: dict[str, Any]) -> np.ndarray:
    """Values of a column's time axis as capture-clock ticks (int64): ``/truth/t`` holds
    seconds since arm, the others ticks."""
    if name != "truth":
        return np.asarray(values, dtype=np.int64)
    t = np.asarray(values, dtype=np.float64)
    return (identity["start_tick"] + np.round(t * identity["clock_hz"])).astype(np.int64)


def update(index: TimeIndex | None, f: h5py.File) -> TimeIndex:
    """``index`` extended to the rows ``f`` holds now (a new one when None or not of ``f``).
    Only the sampled rows are read."""
    ident = identity_of(f)
    if index is None or index.identity != ident:
        index = TimeIndex(ident)
    for name, path in tick_columns(f).items():
        ds = f[path]
        rows = column_rows(f, name)
        old = index.columns.get(name)
        k = (old.tick.size - 1) * STRIDE if old is not None else -1
        if old is not None and (old.rows > rows or (k >= 0 and int(
                as_ticks(name, ds[k:k + 1], ident)[0]) != int(old.tick[-1]))):
            old = None                      # shorter, or rewritten: index it again
        if old is not None and old.rows == rows:
            continue
        have = old.tick if old is not None else np.empty(0, np.int64)
        first = have.size * STRIDE
        # one strided read (a hyperslab: about 2.5 times faster than a list of rows)
        new = as_ticks(name, ds[first:rows:STRIDE], ident) if first < rows \
            else np.empty(0, np.int64)
        last = int(as_ticks(name, ds[rows - 1:rows], ident)[0]) if rows else 0
        index.columns[name] = ColumnIndex(np.concatenate((have, new)), rows, last)
    return index


def cache_path(recording: Path) -> Path:
    """Where the index of ``recording`` is cached: ``REC.index.npz`` beside it, or under
    ``$XDG_CACHE_HOME/orbitrig/index`` when its folder cannot be written."""
    beside = recording.with_name(recording.stem + ".index.npz")
    if os.access(recording.parent, os.W_OK):
        return beside
    base = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache")
    key = hashlib.sha256(str(recording.resolve()).encode()).hexdigest()[:24]
    return base / "orbitrig" / "index" / f"{recording.stem}-{key}.index.npz"


def load(path: Path) -> TimeIndex | None:
    """A cached index, or None (missing, unreadable or of another format: rebuilt)."""
    try:
        with np.load(path, allow_pickle=False) as z:
            meta = json.loads(str(z["meta"]))
            if meta.get("format") != INDEX_FORMAT or meta.get("version") != INDEX_VERSION \
                    or meta.get("stride") != STRIDE:
                return None
            cols = {name: ColumnIndex(np.asarray(z[f"tick{i}"], np.int64), int(rows), int(last))
                    for i, (name, rows, last) in enumerate(meta["columns"])}
            return TimeIndex(meta["identity"], cols)
    except (OSError, ValueError, KeyError, TypeError):
        return None


def save(index: TimeIndex, path: Path) -> Path | None:
    """Write the index (atomically); None when it cannot be written (it is only a cache)."""
    names = list(index.columns)
    meta = {"format": INDEX_FORMAT, "version": INDEX_VERSION, "stride": STRIDE,
            "identity": index.identity,
            "columns": [[n, index.columns[n].rows, index.columns[n].last] for n in names]}
    arrays: dict[str, np.ndarray] = {"meta": np.array(json.dumps(meta))}
    for i, n in enumerate(names):
        arrays[f"tick{i}"] = index.columns[n].tick
    tmp = path.with_name(path.name + f".tmp{os.getpid()}.npz")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        np.savez(tmp, **arrays)   # type: ignore[arg-type]
        os.replace(tmp, path)
    except OSError:
        tmp.unlink(missing_ok=True)
        return None
    return path


def trim(tick: np.ndarray, tick0: float, tick1: float) -> np.ndarray:
    """The rows of a read slice with ``tick0 <= tick < tick1`` (a mask: a damaged timestamp
    outside the span is left out wherever it lies, one inside it is kept for the pipeline's
    own cleaning, as a whole-recording read would give it)."""
    return (tick >= tick0) & (tick < tick1)


def rows_of(keep: np.ndarray) -> slice | np.ndarray:
    """``keep`` (a mask from :func:`trim`) as a slice where its rows are one run (the usual
    case: a view of the read arrays, no copy), else the mask itself."""
    n = int(np.count_nonzero(keep))
    if n == 0:
        return slice(0, 0)
    a = int(np.argmax(keep))
    b = keep.size - int(np.argmax(keep[::-1]))       # one past the last row kept
    return slice(a, b) if b - a == n else keep

"""Edge timestamps from a logic analyser's CSV export.

The form common logic analysers write: a header ``Time[s], Channel 0, Channel 1, …`` and one row
per transition, holding its time (s) and the level of every channel after it. A file without a
header (``time,state`` rows) is read the same way, its columns after the time being ``Channel
0``, ``Channel 1``, …. The rig's sensor with ``channel = N`` takes the column ``Channel N``
(``--map NAME=COLUMN`` names another); a level is high when it is above half the column's
largest value. The first row gives the lines' levels at the start (no edge); after it, a row
where a channel's level equals the previous row's is no edge of that channel (it changed on
another channel, or the file repeats a level: counted in the notes).

Times become integer ticks of ``--clock-hz``; without it, of the finest time step of the file
(the largest step of which every time difference is a whole multiple: the greatest common
divisor of the differences, counted in the finest decimal place the times are written to). The
recording's time zero is the first row.
"""

from __future__ import annotations

import math
import re
from pathlib import Path

import numpy as np

from orbitrig.fpga.rig import Rig
from orbitrig.host.errors import ImportFormatError
from orbitrig.host.importing.base import EdgeTrack, ImportedData, ImportOptions

__all__ = ["finest_step", "read_source", "read_table"]


def _is_number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def read_table(path: Path) -> tuple[list[str], np.ndarray]:
    """The column names and the float64 table (rows × columns) of a CSV export."""
    import pandas as pd

    try:
        with open(path, encoding="utf-8", errors="replace") as f:
            first = f.readline()
    except OSError as exc:
        raise ImportFormatError(f"{path}: cannot read ({exc.strerror})") from None
    cells = [c.strip() for c in first.split(",")]
    header = not all(_is_number(c) for c in cells if c)
    if len(cells) < 2:
        raise ImportFormatError(f"{path}: not a CSV export of transitions (need a time column "
                                "and at least one channel column, comma-separated)")
    try:
        df = pd.read_csv(path, header=0 if header else None, skipinitialspace=True,
                         dtype=np.float64, engine="c")
    except (ValueError, pd.errors.ParserError) as exc:
        line = str(exc).splitlines()[0]
        raise ImportFormatError(f"{path}: not a numeric CSV table ({line})") from None
    names = ([str(c).strip() for c in df.columns] if header
             else ["Time[s]"] + [f"Channel {i}" for i in range(df.shape[1] - 1)])
    table = df.to_numpy(dtype=np.float64)
    if table.shape[0] < 2:
        raise ImportFormatError(f"{path}: fewer than two rows of data")
    bad = ~np.isfinite(table)
    if bad.any():
        r, c = (int(x[0]) for x in np.nonzero(bad))
        raise ImportFormatError(f"{path}: row {r + 1 + header}, column '{names[c]}' is empty "
                                "or not a number")
    return names, table


def finest_step(t: np.ndarray) -> float:
    """The largest time step (s) of which every difference of ``t`` is a whole multiple.

    The times are decimal text: each one's decimal places are found (to within its float
    precision, at most 12: 1 ps), the times become integers of the finest of them and the step is
    the greatest common divisor of their differences (exact integer arithmetic)."""
    t = np.asarray(t, np.float64)
    if t.size > 1 and np.any(t[1:] < t[:-1]):
        t = np.sort(t)
    if t.size < 2 or t[-1] == t[0]:
        raise ValueError("no time difference")
    todo = np.ones(t.size, bool)
    k = 0
    for k in range(13):
        scaled = t[todo] * 10.0 ** k
        err = np.abs(scaled - np.rint(scaled))
        todo[np.flatnonzero(todo)[err <= np.maximum(1e-6, 8 * 2.3e-16 * np.abs(scaled))]] = False
        if not todo.any():
            break
    n = np.rint((t - t[0]) * 10.0 ** k).astype(np.int64)
    d = np.diff(n)
    return float(np.gcd.reduce(d[d > 0])) / 10.0 ** k


def _round_clock(hz: float) -> float:
    """A clock found from float times, rounded to 9 significant digits (4e6, not 3999999.98)."""
    digits = 9 - int(math.floor(math.log10(hz))) - 1
    return float(round(hz, digits))


def _column(names: list[str], want: str, path: Path, what: str) -> int:
    norm = [re.sub(r"\s+", " ", n).lower() for n in names]
    key = re.sub(r"\s+", " ", want).strip().lower()
    if key in norm:
        return norm.index(key)
    raise ImportFormatError(f"{path}: no column '{want}' for {what} (columns: "
                            f"{', '.join(names)}); map it with --map NAME=COLUMN")


def read_source(path: Path, rig: Rig, options: ImportOptions) -> ImportedData:
    """Edges of the rig's sensors from a logic-analyser CSV export (see the module's text)."""
    names, table = read_table(path)
    t = table[:, 0]
    back = np.flatnonzero(np.diff(t) < 0)
    if back.size:
        raise ImportFormatError(f"{path}: time goes backwards at data row {int(back[0]) + 2} "
                                f"({t[back[0]]!r} s then {t[back[0] + 1]!r} s)")
    notes: list[str] = []
    if options.clock_hz is not None:
        clock = float(options.clock_hz)
        step_note = "given with --clock-hz"
    else:
        try:
            step = finest_step(t)
        except ValueError:
            raise ImportFormatError(f"{path}: every row has the same time; give --clock-hz") \
                from None
        clock = _round_clock(1.0 / step)
        step_note = "the finest time step found in the file"
    notes.append(f"clock {clock:.9g} Hz ({step_note}: {1e6 / clock:.6g} µs per tick)")
    ticks = np.rint(t * clock).astype(np.int64)
    same = int(np.count_nonzero((np.diff(ticks) == 0) & (np.diff(t) > 0)))
    if same:
        notes.append(f"{same} rows fall on the tick of the previous row at this clock")
    mode = options.edge_mode(rig)
    edges: dict[str, EdgeTrack] = {}
    mapped = options.mapping
    unknown = set(mapped) - {s.name for s in rig.sensors}
    if unknown:
        raise ImportFormatError(f"{path}: --map names {', '.join(sorted(unknown))}, not a "
                                "sensor of the rig file")
    for s in rig.sensors:
        col = _column(names, mapped.get(s.name, f"Channel {s.channel}"), path,
                      f"sensor '{s.name}'")
        if col == 0:
            raise ImportFormatError(f"{path}: sensor '{s.name}' is mapped to the time column")
        v = table[:, col]
        top = float(v.max())
        level = (v > 0.5 * top).astype(np.uint8) if top > 0 else np.zeros(v.size, np.uint8)
        change = np.flatnonzero(level[1:] != level[:-1]) + 1
        keep = change if mode == "both" else change[level[change] == (mode == "rising")]
        edges[s.name] = EdgeTrack(tick=ticks[keep], level=level[keep])
        if not keep.size:
            notes.append(f"column '{names[col]}' has no {'' if mode == 'both' else mode + ' '}"
                         f"transition: sensor '{s.name}' has no edges")
    # rows where no column changes: no transition at all
    repeated = int(np.count_nonzero(np.all(table[1:, 1:] == table[:-1, 1:], axis=1)))
    if repeated:
        notes.append(f"{repeated} rows repeat the previous level (no transition; skipped)")
    return ImportedData(clock_hz=clock, edges=edges, start_tick=int(ticks[0]),
                        attrs={"columns": names, "rows": int(table.shape[0]),
                               "time_offset_s": float(t[0])},
                        notes=notes)

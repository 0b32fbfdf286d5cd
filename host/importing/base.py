"""What every importer shares: the options (:class:`ImportOptions`), what a reader returns
(:class:`ImportedData`), and :func:`import_recording`, which writes it as an orbitrig recording.

A format module provides ``read_source(path: Path, rig: Rig, options: ImportOptions) ->
ImportedData`` (and may provide ``embedded_rig(path) -> str | None``, the rig text the file
carries, used when no rig file is given). It reads the file, maps its columns, groups,
channels or variables onto the rig's sensors and analog channels (``options.mapping`` or the
rig's channel numbers) and raises :class:`~orbitrig.host.errors.ImportFormatError` naming the
file and the item for anything it cannot use. :func:`import_recording` then writes the
recording to a temporary file beside the output and renames it at the end: a failed import
leaves nothing behind.

The recording is a normal one (``docs/reference/recording-format.md``) without ``/raw/words``;
its root attributes say where it came from: ``imported`` (true), ``source`` (the file's name),
``source_sha256``, ``source_format``, ``import_options`` (JSON), ``source_properties`` (JSON:
the file's own metadata) and ``import_notes`` (JSON list). A nominal speed is the root
attribute ``nominal_speed_rpm``; a tachometer's pulses are ``/tach/t`` (s since the start,
attribute ``ppr``: pulses per revolution).
"""

from __future__ import annotations

import math
import os
import tempfile
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from orbitrig.common import file_sha256
from orbitrig.fpga.errors import RigFileError
from orbitrig.fpga.rig import Rig
from orbitrig.host.errors import ImportFormatError, OutputError, RecordingError, UsageError
from orbitrig.host.recording_format import DRIVE_DTYPE, EVENT_DTYPE, json_attr

__all__ = ["AnalogTrack", "EdgeTrack", "ImportOptions", "ImportResult", "ImportedData",
           "import_recording", "parse_mapping", "per_code"]

EDGE_CHOICES = ("rising", "falling", "both")
G = 9.80665      # m/s² per g (standard gravity)


# -- options ---------------------------------------------------------------------------------
def parse_mapping(items: Sequence[str] | Mapping[str, str] | None) -> dict[str, str]:
    """``NAME=ITEM`` strings (``--map``) as a dict NAME → ITEM (column, GROUP/CHANNEL or
    variable); one :class:`UsageError` naming a malformed one."""
    if items is None:
        return {}
    if isinstance(items, Mapping):
        return {str(k): str(v) for k, v in items.items()}
    out: dict[str, str] = {}
    for item in items:
        name, sep, target = item.partition("=")
        if not sep or not name.strip() or not target.strip():
            raise UsageError(f"--map {item}: use NAME=COLUMN (or NAME=GROUP/CHANNEL, "
                             "NAME=VARIABLE)")
        if name.strip() in out:
            raise UsageError(f"--map {item}: '{name.strip()}' is mapped twice")
        out[name.strip()] = target.strip()
    return out


@dataclass(frozen=True)
class ImportOptions:
    """How to read a file (the options of ``orbitrig import``; None = the default).

    ``mapping``: rig channel name → the file's item (CSV column, TDMS ``GROUP/CHANNEL``, MAT
    variable or ``STRUCT.FIELD``); ``edges``: which edges of a level column are kept
    (``rising``, ``falling``, ``both``; None: the rig's ``[capture] edge_mode``); ``clock_hz``:
    the tick of the imported timestamps (Hz; None: the finest time step of the file);
    ``fs``: the sampling rate of signals without a time vector (Hz, or the name of a variable
    holding it); ``unit``: the unit of those signals (``g``, ``m/s2``, ``m``, ``V``);
    ``speed_rpm``: a nominal shaft speed (rev/min; only nominal: what uses it searches around
    it); ``tach``/``tach_ppr``: a tachometer signal and its pulses per revolution."""

    mapping: Mapping[str, str] = field(default_factory=dict)
    edges: str | None = None
    clock_hz: float | None = None
    fs: float | str | None = None
    unit: str | None = None
    speed_rpm: float | None = None
    tach: str | None = None
    tach_ppr: int = 1

    def __post_init__(self) -> None:
        object.__setattr__(self, "mapping", parse_mapping(self.mapping))
        if self.edges is not None and self.edges not in EDGE_CHOICES:
            raise UsageError(f"--edges {self.edges}: use rising, falling or both")
        if self.clock_hz is not None and not (math.isfinite(self.clock_hz)
                                              and self.clock_hz > 0):
            raise UsageError(f"--clock-hz {self.clock_hz}: must be a positive number (Hz)")
        if isinstance(self.fs, (int, float)) and not (math.isfinite(self.fs) and self.fs > 0):
            raise UsageError(f"--fs {self.fs}: must be a positive number (Hz) or a variable")
        if self.speed_rpm is not None and not (math.isfinite(self.speed_rpm)
                                               and self.speed_rpm > 0):
            raise UsageError(f"--speed-rpm {self.speed_rpm}: must be a positive number")
        if self.tach_ppr < 1:
            raise UsageError(f"--tach-ppr {self.tach_ppr}: must be >= 1")

    def __hash__(self) -> int:
        return hash((tuple(sorted(self.mapping.items())), self.edges, self.clock_hz, self.fs,
                     self.unit, self.speed_rpm, self.tach, self.tach_ppr))

    def edge_mode(self, rig: Rig) -> str:
        """The edges kept: the option, else the rig's ``[capture] edge_mode``."""
        return self.edges or rig.capture.edge_mode

    def to_dict(self) -> dict[str, Any]:
        """The options as plain data (stored as the recording's ``import_options``)."""
        d = asdict(self)
        d["mapping"] = dict(self.mapping)
        return d


# -- what a reader returns -------------------------------------------------------------------
@dataclass
class EdgeTrack:
    """One sensor's edges: ``tick`` (int64, of :attr:`ImportedData.clock_hz`, increasing) and
    ``level`` (uint8, the line's level after each edge)."""

    tick: np.ndarray
    level: np.ndarray


@dataclass
class AnalogTrack:
    """One analog channel sampled at a constant rate: ``values`` in ``unit`` (SI: ``m``,
    ``m/s2``, or ``V``, or ``g``), the first sample ``t0_s`` seconds after the source's time
    zero (tick 0 of :attr:`ImportedData.clock_hz`);
    ``tick``: each sample's tick when the source has them (then they are used as they are)."""

    values: np.ndarray
    rate_hz: float
    unit: str
    t0_s: float = 0.0
    tick: np.ndarray | None = None


@dataclass
class ImportedData:
    """Everything a reader found, in orbitrig's terms.

    ``edges``: sensor name → :class:`EdgeTrack`; ``analog``: channel name → :class:`AnalogTrack`;
    ``clock_hz``: the tick of the edge timestamps (counted from the source's time zero);
    ``start_tick``: the tick at which the recording starts (its time zero);
    ``nominal_speed_rpm``: a speed given by hand (rev/min); ``tach_t``/``tach_ppr``: a
    tachometer's pulse times (s since the start) and pulses per revolution; ``events``,
    ``drive``: rows of the recording's ``/events`` and ``/drive`` tables; ``rig_text``: a rig
    file found in the source (kept as the recording's ``source_rig``); ``attrs``: the source's
    own properties; ``notes``: what the import must say (one line each)."""

    clock_hz: float
    edges: dict[str, EdgeTrack] = field(default_factory=dict)
    analog: dict[str, AnalogTrack] = field(default_factory=dict)
    start_tick: int = 0
    nominal_speed_rpm: float | None = None
    tach_t: np.ndarray | None = None
    tach_ppr: int = 1
    events: np.ndarray | None = None
    drive: np.ndarray | None = None
    rig_text: str = ""
    attrs: dict[str, Any] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)


@dataclass
class ImportResult:
    """What :func:`import_recording` wrote: the recording, the format, the clock, the edge and
    sample counts, and the notes (what the command prints)."""

    path: Path
    source: Path
    format: str
    clock_hz: float
    edges: dict[str, int]
    analog: dict[str, int]
    notes: list[str]

    def to_dict(self) -> dict[str, Any]:
        """Plain data (``orbitrig import --json``)."""
        return {"path": str(self.path), "source": str(self.source), "format": self.format,
                "clock_hz": self.clock_hz, "edges": self.edges, "analog": self.analog,
                "notes": self.notes}


# -- analog scale ----------------------------------------------------------------------------
def per_code(rig: Rig, name: str, unit: str, source: Path) -> float:
    """What one ADC code of the rig's analog channel ``name`` is in ``unit`` (the recording
    stores codes): a probe's ``volts_per_code`` (V) times ``metres_per_volt`` (m); an
    accelerometer's ``volts_per_code`` over ``volts_per_g`` (g, and m/s² through g)."""
    for p in rig.probes:
        if p.name == name:
            scales = {"V": p.volts_per_code, "m": p.metres_per_code}
            break
    else:
        for a in getattr(rig, "accelerometers", ()):
            if getattr(a, "name", None) == name:
                g_per_code = float(a.volts_per_code) / float(a.volts_per_g)
                scales = {"V": float(a.volts_per_code), "g": g_per_code,
                          "m/s2": g_per_code * G}
                break
        else:
            raise ImportFormatError(f"{source}: the rig file has no analog channel '{name}'")
    try:
        return float(scales[unit])
    except KeyError:
        raise ImportFormatError(f"{source}: channel '{name}' holds {unit}; the rig's channel "
                                f"takes {', '.join(scales)}") from None


def _codes(values: np.ndarray, scale: float, name: str, source: Path) -> np.ndarray:
    codes = np.rint(np.asarray(values, np.float64) / scale)
    if not np.all(np.isfinite(codes)):
        raise ImportFormatError(f"{source}: channel '{name}' holds NaN or infinite samples")
    if codes.size and (codes.max() > 32767 or codes.min() < -32768):
        raise ImportFormatError(f"{source}: channel '{name}' exceeds the rig channel's range "
                                f"(±{32767 * scale:.4g} in its unit): check --unit or the rig "
                                "file's scale")
    return codes.astype(np.int16)


# -- writing ---------------------------------------------------------------------------------
def _check(data: ImportedData, rig: Rig, source: Path) -> None:
    names = {s.name for s in rig.sensors}
    for name, e in data.edges.items():
        if name not in names:
            raise ImportFormatError(f"{source}: edges for '{name}', a sensor the rig file does "
                                    "not name")
        if e.tick.shape != e.level.shape or e.tick.ndim != 1:
            raise ImportFormatError(f"{source}: sensor '{name}': ticks and levels differ in "
                                    "length")
        if e.tick.size > 1 and np.any(np.diff(e.tick) < 0):
            i = int(np.flatnonzero(np.diff(e.tick) < 0)[0])
            raise ImportFormatError(f"{source}: sensor '{name}': time goes backwards after "
                                    f"edge {i}")
    for name, a in data.analog.items():
        if not (math.isfinite(a.rate_hz) and a.rate_hz > 0):
            raise ImportFormatError(f"{source}: channel '{name}': sampling rate {a.rate_hz}")
    if not data.edges and not data.analog:
        raise ImportFormatError(f"{source}: nothing the rig file names was found (no edges, no "
                                "analog channel): map the file's items with --map NAME=ITEM")
    if not (math.isfinite(data.clock_hz) and data.clock_hz > 0):
        raise ImportFormatError(f"{source}: clock {data.clock_hz} Hz; give --clock-hz")


def _load_rig(rig: Rig | str | Path | None, mod: Any, source: Path) -> Rig:
    """The rig: given, read from its file, or (None) the one an orbitrig export carries."""
    if isinstance(rig, Rig):
        return rig
    if rig is not None:
        return Rig.from_toml(rig)
    embedded = getattr(mod, "embedded_rig", None)
    text = embedded(source) if embedded is not None else None
    if not text:
        raise UsageError(f"{source}: the file carries no rig file: give --rig RIG.toml")
    return Rig.from_text(text, f"{source}:rig", lenient=True)


def import_recording(src: str | Path, out: str | Path, rig: Rig | str | Path | None,
                     fmt: str | None = None, options: ImportOptions | None = None,
                     overwrite: bool = False) -> ImportResult:
    """Read ``src`` (format ``fmt`` or from its suffix) with the rig file ``rig`` and write the
    orbitrig recording ``out``; nothing is written when anything fails. ``rig`` None takes the
    rig text an ``orbitrig export`` file carries (the format module's ``embedded_rig``)."""
    from orbitrig.host.importing import guess_format, reader
    from orbitrig.host.recording_writer import RecordingWriter

    source, dest = Path(src), Path(out)
    options = options or ImportOptions()
    fmt = guess_format(source, fmt)
    if not source.is_file():
        raise ImportFormatError(f"{source}: no such file")
    if dest.exists() and not overwrite:
        raise OutputError(f"{dest}: file exists; choose another name or overwrite it (--force)")
    if not dest.resolve().parent.is_dir():
        raise OutputError(f"{dest}: folder {dest.resolve().parent} does not exist; create it")
    mod = reader(fmt)
    rig_obj = _load_rig(rig, mod, source)
    data: ImportedData = mod.read_source(source, rig_obj, options)
    _check(data, rig_obj, source)
    codes = {n: (_codes(a.values, per_code(rig_obj, n, a.unit, source), n, source), a)
             for n, a in data.analog.items()}
    attrs: dict[str, Any] = {
        "imported": True,
        "source_format": fmt,
        "source_sha256": file_sha256(source),
        "import_options": json_attr(options.to_dict()),
        "source_properties": json_attr(data.attrs),
        "import_notes": json_attr(data.notes),
    }
    if data.rig_text:
        attrs["source_rig"] = data.rig_text
    if data.nominal_speed_rpm is not None:
        attrs["nominal_speed_rpm"] = float(data.nominal_speed_rpm)
    fd, tmp_name = tempfile.mkstemp(prefix=f".{dest.name}.", suffix=".importing",
                                    dir=dest.resolve().parent)
    os.close(fd)
    tmp = Path(tmp_name)
    try:
        w = RecordingWriter(tmp, rig_obj, source=source.name, start_tick=data.start_tick,
                            clock_hz=data.clock_hz, attrs=attrs, overwrite=True,
                            raw_words=False)
        try:
            for name, e in data.edges.items():
                w.append_edges(name, e.tick, e.level,
                               (np.arange(e.tick.size) & 0xFFFF).astype(np.uint16))
            for name, (c, a) in codes.items():
                if a.tick is not None:
                    tick = np.asarray(a.tick, np.int64)
                else:
                    t = a.t0_s + np.arange(c.size) / a.rate_hz
                    tick = np.rint(t * data.clock_hz).astype(np.int64)
                w.append_analog(name, tick, c)
            if data.events is not None and len(data.events):
                w.append_events(np.asarray(data.events, EVENT_DTYPE))
            if data.drive is not None and len(data.drive):
                d = np.asarray(data.drive, DRIVE_DTYPE)
                w.append_drive(d["t"], d["setpoint"], d["speed"], d["torque"], d["status"],
                               d["wall_time"])
        except BaseException:
            w.abandon()
            raise
        w.close("imported")
        if data.tach_t is not None:
            _write_tach(tmp, np.asarray(data.tach_t, np.float64), data.tach_ppr)
        os.replace(tmp, dest)
    except (RecordingError, RigFileError, OSError) as exc:
        tmp.unlink(missing_ok=True)
        if isinstance(exc, OSError):
            raise OutputError(f"{dest}: cannot write ({exc})") from None
        raise
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return ImportResult(path=dest, source=source, format=fmt, clock_hz=data.clock_hz,
                        edges={n: int(e.tick.size) for n, e in data.edges.items()},
                        analog={n: int(a.values.size) for n, a in data.analog.items()},
                        notes=list(data.notes))


def _write_tach(path: Path, t: np.ndarray, ppr: int) -> None:
    import h5py

    with h5py.File(path, "r+") as f:
        g = f.create_group("tach")
        g.create_dataset("t", data=t)
        g.attrs.update({"ppr": int(ppr), "t": "s since the start: one tachometer pulse each"})

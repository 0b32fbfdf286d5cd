"""A recording written for other programs: TDMS (LabVIEW, DIAdem, npTDMS) and MAT (MATLAB v5,
scipy.io).

Both hold the same things (``docs/reference/recording-format.md`` "Export layouts"): each
sensor's edges as ticks, seconds and levels; each analog channel as a waveform in SI units
with its scale; the events; the drive's telemetry; the rig file's text and the recording's
root attributes; and a calibration table when one is given. ``orbitrig import`` recognises
the TDMS layout by its root property ``orbitrig_format`` and reads it back without ``--map``.
"""

from __future__ import annotations

import os
import re
import tempfile
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from orbitrig.host.errors import OutputError, UsageError
from orbitrig.host.recording import Recording
from orbitrig.host.recording_format import json_attr

__all__ = ["EXPORT_FORMAT", "ExportResult", "export_recording", "mat_name"]

#: the root property / variable naming the layout, and its version
EXPORT_FORMAT = "orbitrig-export"
EXPORT_VERSION = "1.0"
#: the MAT file's event fields (the recording's /events columns)
EVENT_FIELDS = ("kind", "channel", "pos", "tick_start", "tick_end", "count", "wall_time",
                "message")
DRIVE_FIELDS = ("t", "wall_time", "setpoint", "speed", "torque", "status")


@dataclass
class ExportResult:
    """What :func:`export_recording` wrote: the file, its format and the counts."""

    path: Path
    format: str
    edges: dict[str, int]
    analog: dict[str, int]
    events: int
    drive: int

    def to_dict(self) -> dict[str, Any]:
        """Plain data (``orbitrig export --json``)."""
        return {"path": str(self.path), "format": self.format, "edges": self.edges,
                "analog": self.analog, "events": self.events, "drive": self.drive}


@dataclass
class _Content:
    attrs: dict[str, Any]
    clock_hz: float
    start_tick: int
    rig_text: str
    edges: dict[str, dict[str, Any]]
    analog: dict[str, dict[str, Any]]
    events: np.ndarray
    drive: np.ndarray
    calibration: str
    start_unix: float


def _analog_scale(rec: Recording, name: str) -> tuple[float, float, str]:
    """(volts per code, SI unit per code, unit) of an analog channel."""
    for p in rec.rig.probes:
        if p.name == name:
            return p.volts_per_code, p.metres_per_code, "m"
    for a in getattr(rec.rig, "accelerometers", ()):
        if a.name == name:
            return float(a.volts_per_code), float(a.volts_per_code) / float(a.volts_per_g), "g"
    return 1.0, 1.0, "code"


def _content(rec: Recording, calibration: str | Path | None) -> _Content:
    edges: dict[str, dict[str, Any]] = {}
    for s in rec.rig.sensors:
        e = rec.edges(s.name)
        edges[s.name] = {"tick": np.asarray(e.tick, np.int64),
                         "seconds": rec.seconds(e.tick),
                         "level": np.asarray(e.level, np.uint8),
                         "channel": s.channel, "angle_deg": s.angle_deg,
                         "edges_per_rev": rec.rig.edges_per_rev(s)}
    analog: dict[str, dict[str, Any]] = {}
    for name in rec.analog_names:
        a = rec.analog(name)
        vpc, per, unit = _analog_scale(rec, name)
        tick = np.asarray(a.tick, np.int64)
        step = float(np.median(np.diff(tick))) if tick.size > 1 else 0.0
        analog[name] = {"tick": tick, "values": np.asarray(a.code, np.float64) * per,
                        "code": np.asarray(a.code, np.int16), "unit": unit,
                        "volts_per_code": vpc, "unit_per_code": per,
                        "rate_hz": rec.clock_hz / step if step > 0 else 0.0,
                        "t0_s": float(rec.seconds(tick[:1])[0]) if tick.size else 0.0}
    cal = ""
    if calibration is not None:
        from orbitrig.calibration.table import load as load_table

        load_table(calibration, rig=rec.rig)          # checked against the recording's rig
        cal = Path(calibration).read_text(encoding="utf-8")
    attrs = {k: v for k, v in rec.attrs.items() if k != "rig"}
    return _Content(attrs=attrs, clock_hz=rec.clock_hz, start_tick=rec.start_tick,
                    rig_text=rec.rig.text, edges=edges, analog=analog, events=rec.events,
                    drive=rec.drive, calibration=cal,
                    start_unix=float(rec.attrs.get("start_time_unix", 0.0)))


def _prop(v: Any) -> Any:
    """A value TDMS can hold as a property (numbers, text, booleans; the rest as JSON)."""
    if isinstance(v, (bool, np.bool_)):
        return bool(v)
    if isinstance(v, (int, np.integer)):
        return int(v)
    if isinstance(v, (float, np.floating)):
        return float(v)
    if isinstance(v, str):
        return v
    return json_attr(v)


def _write_tdms(path: Path, c: _Content) -> None:
    from nptdms import ChannelObject, GroupObject, RootObject, TdmsWriter

    root = {f"attr_{k}": _prop(v) for k, v in c.attrs.items()}
    root.update({"orbitrig_format": EXPORT_FORMAT, "orbitrig_format_version": EXPORT_VERSION,
                 "clock_hz": float(c.clock_hz), "start_tick": int(c.start_tick),
                 "rig": c.rig_text, "calibration": c.calibration})
    objs: list[Any] = [RootObject(properties=root),
                       GroupObject("edges", properties={"clock_hz": float(c.clock_hz)})]
    for name, e in c.edges.items():
        props = {"sensor": name, "channel": int(e["channel"]), "angle_deg": float(e["angle_deg"]),
                 "edges_per_rev": int(e["edges_per_rev"])}
        objs += [ChannelObject("edges", f"{name} tick", e["tick"],
                               properties={**props, "unit_string": "tick",
                                           "clock_hz": float(c.clock_hz)}),
                 ChannelObject("edges", f"{name} seconds", e["seconds"],
                               properties={**props, "unit_string": "s"}),
                 ChannelObject("edges", f"{name} level", e["level"], properties=props)]
    objs.append(GroupObject("analog"))
    for name, a in c.analog.items():
        props = {"unit_string": a["unit"], "volts_per_code": float(a["volts_per_code"]),
                 "wf_start_time": np.datetime64(int(round(c.start_unix * 1e6)), "us"),
                 "unit_per_code": float(a["unit_per_code"]), "wf_start_offset": a["t0_s"],
                 "wf_increment": 1.0 / a["rate_hz"] if a["rate_hz"] else 0.0,
                 "wf_samples": int(a["values"].size)}
        objs += [ChannelObject("analog", name, a["values"], properties=props),
                 ChannelObject("analog", f"{name} tick", a["tick"],
                               properties={"unit_string": "tick"})]
    ev = c.events
    objs.append(GroupObject("events"))
    for f in EVENT_FIELDS:
        col = ev[f]
        data = np.array([x.decode("utf-8", "replace") for x in col]) if col.dtype.kind == "S" \
            else np.asarray(col)
        objs.append(ChannelObject("events", f, data))
    objs.append(GroupObject("drive", properties={"t": "s since the recording started",
                                                 "speed": "rad/s", "setpoint": "rad/s",
                                                 "torque": "N m"}))
    for f in DRIVE_FIELDS:
        objs.append(ChannelObject("drive", f, np.asarray(c.drive[f])))
    with TdmsWriter(str(path)) as w:
        w.write_segment(objs)


def mat_name(name: str) -> str:
    """A MATLAB identifier for a channel name (letters, digits, underscores; a letter first)."""
    out = re.sub(r"\W", "_", name)
    return out if out[:1].isalpha() else f"x{out}"


def _write_mat(path: Path, c: _Content) -> None:
    from scipy.io import savemat

    names: dict[str, str] = {}
    for name in list(c.edges) + list(c.analog):
        m = mat_name(name)
        if m in names:
            raise UsageError(f"channels '{names[m]}' and '{name}' have the same MATLAB name "
                             f"'{m}': rename one in the rig file")
        names[m] = name
    ev = c.events
    doc: dict[str, Any] = {
        "orbitrig_format": EXPORT_FORMAT, "orbitrig_format_version": EXPORT_VERSION,
        "clock_hz": float(c.clock_hz), "start_tick": np.int64(c.start_tick), "rig": c.rig_text,
        "calibration": c.calibration, "attrs": json_attr(c.attrs),
        "edges": {mat_name(n): {"name": n, "tick": e["tick"], "seconds": e["seconds"],
                                "level": e["level"], "channel": e["channel"],
                                "angle_deg": e["angle_deg"], "edges_per_rev": e["edges_per_rev"]}
                  for n, e in c.edges.items()},
        "analog": {mat_name(n): {"name": n, "values": a["values"], "unit": a["unit"],
                                 "fs": a["rate_hz"], "t0": a["t0_s"], "tick": a["tick"],
                                 "volts_per_code": a["volts_per_code"],
                                 "unit_per_code": a["unit_per_code"]}
                   for n, a in c.analog.items()},
        "events": {f: (np.array([x.decode("utf-8", "replace") for x in ev[f]], dtype=object)
                       if ev[f].dtype.kind == "S" else np.asarray(ev[f]))
                   for f in EVENT_FIELDS},
        "drive": {f: np.asarray(c.drive[f]) for f in DRIVE_FIELDS},
    }
    savemat(str(path), doc, format="5", long_field_names=True, do_compression=True,
            oned_as="column")


_WRITERS: dict[str, Callable[[Path, _Content], None]] = {"tdms": _write_tdms, "mat": _write_mat}


def export_recording(recording: str | Path, out: str | Path, fmt: str,
                     calibration: str | Path | None = None, overwrite: bool = False
                     ) -> ExportResult:
    """Write ``recording`` as ``fmt`` (``tdms`` or ``mat``) to ``out``, with the calibration
    table ``calibration`` when given; written to a temporary file and renamed at the end."""
    if fmt not in _WRITERS:
        raise UsageError(f"--to {fmt}: use tdms or mat")
    dest = Path(out)
    if dest.exists() and not overwrite:
        raise OutputError(f"{dest}: file exists; choose another name or overwrite it (--force)")
    parent = dest.resolve().parent
    if not parent.is_dir():
        raise OutputError(f"{dest}: folder {parent} does not exist; create it first")
    with Recording.open(recording) as rec:
        c = _content(rec, calibration)
    fd, tmp_name = tempfile.mkstemp(prefix=f".{dest.name}.", suffix=".exporting", dir=parent)
    os.close(fd)
    tmp = Path(tmp_name)
    try:
        _WRITERS[fmt](tmp, c)
        os.replace(tmp, dest)
    except OSError as exc:
        tmp.unlink(missing_ok=True)
        raise OutputError(f"{dest}: cannot write ({exc})") from None
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return ExportResult(path=dest, format=fmt,
                        edges={n: int(e["tick"].size) for n, e in c.edges.items()},
                        analog={n: int(a["tick"].size) for n, a in c.analog.items()},
                        events=int(c.events.size), drive=int(c.drive.size))

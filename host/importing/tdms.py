"""Edges and analog waveforms from a TDMS file (LabVIEW, DIAdem; read with npTDMS).

``--map NAME=GROUP/CHANNEL`` names the channel a rig sensor or analog channel takes. A
sensor's channel holds either

* edge timestamps: integers are ticks of ``--clock-hz`` (or of the channel's, the group's or
  the file's ``clock_hz`` property), floats are seconds (made ticks of ``--clock-hz``, default
  the rig's ``[capture] clock_hz``); levels alternate, or come from a channel named
  ``<CHANNEL> level`` beside it; or
* the sampled line itself (a waveform, ``wf_increment`` set, two levels): each change of level
  is an edge at its sample's time, filtered by ``--edges``.

An analog channel is a waveform (``wf_increment``; its start from ``wf_start_time``, relative to
the earliest of the mapped waveforms', plus ``wf_start_offset``) in its ``unit_string``
(``m``, ``V``, ``g``, ``m/s2``) or ``--unit``. All analog channels must share one sampling
rate, as the capture core does. The file's, groups' and channels' properties are kept in the
recording's ``source_properties``.

A file written by ``orbitrig export --to tdms`` (root property ``orbitrig_format``) is read
without ``--map``, and without ``--rig`` (it carries its rig text): its edges (exact ticks),
analog codes, events and drive telemetry come back as they were.
"""

from __future__ import annotations

import datetime as _dt
from pathlib import Path
from typing import Any

import numpy as np

from orbitrig.fpga.rig import Rig
from orbitrig.host.errors import ImportFormatError
from orbitrig.host.importing.base import (AnalogTrack, EdgeTrack, ImportedData, ImportOptions,
                                          per_code)
from orbitrig.host.recording_format import DRIVE_DTYPE, EVENT_DTYPE, MESSAGE_BYTES, clip_utf8

__all__ = ["embedded_rig", "read_source"]

EXPORT_FORMAT = "orbitrig-export"


def _plain(v: Any) -> Any:
    if isinstance(v, np.generic):
        return v.item()
    if isinstance(v, (_dt.datetime, np.datetime64)):
        return str(v)
    if isinstance(v, (int, float, str, bool)) or v is None:
        return v
    return str(v)


def _props(obj: Any) -> dict[str, Any]:
    return {str(k): _plain(v) for k, v in obj.properties.items()}


def _open(path: Path) -> Any:
    from nptdms import TdmsFile

    try:
        return TdmsFile.read(str(path))
    except (OSError, ValueError, KeyError, IndexError) as exc:
        raise ImportFormatError(f"{path}: not a readable TDMS file ({exc})") from None


def _channel(f: Any, path: Path, item: str) -> Any:
    group, sep, chan = item.partition("/")
    if not sep:
        raise ImportFormatError(f"{path}: --map ...={item}: use GROUP/CHANNEL")
    names = [g.name for g in f.groups()]
    if group not in names:
        raise ImportFormatError(f"{path}: no group '{group}' (groups: {', '.join(names)})")
    g = f[group]
    chans = [c.name for c in g.channels()]
    if chan not in chans:
        raise ImportFormatError(f"{path}: group '{group}' has no channel '{chan}' (channels: "
                                f"{', '.join(chans)})")
    return g[chan]


def _attrs(f: Any) -> dict[str, Any]:
    out: dict[str, Any] = {"file": _props(f)}
    for g in f.groups():
        out[f"{g.name}"] = {"properties": _props(g),
                            "channels": {c.name: _props(c) for c in g.channels()}}
    return out


def embedded_rig(path: Path) -> str | None:
    """The rig text of a file written by ``orbitrig export`` (None for another program's)."""
    from nptdms import TdmsFile

    try:
        with TdmsFile.open(str(path)) as f:
            if str(f.properties.get("orbitrig_format", "")) != EXPORT_FORMAT:
                return None
            return str(f.properties.get("rig", "")) or None
    except (OSError, ValueError, KeyError, IndexError) as exc:
        raise ImportFormatError(f"{path}: not a readable TDMS file ({exc})") from None


def read_source(path: Path, rig: Rig, options: ImportOptions) -> ImportedData:
    """Edges, analog channels (and, from orbitrig's own layout, events and drive telemetry) of
    a TDMS file (see the module's text)."""
    f = _open(path)
    if str(f.properties.get("orbitrig_format", "")) == EXPORT_FORMAT and not options.mapping:
        return _read_own(f, path, rig)
    return _read_foreign(f, path, rig, options)


# -- orbitrig's own layout -------------------------------------------------------------------
def _read_own(f: Any, path: Path, rig: Rig) -> ImportedData:
    clock = float(f.properties["clock_hz"])
    start = int(f.properties["start_tick"])
    groups = {g.name: g for g in f.groups()}

    def chan(group: str, name: str) -> np.ndarray:
        try:
            return np.asarray(groups[group][name][:])
        except KeyError:
            raise ImportFormatError(f"{path}: orbitrig layout without {group}/{name}: the rig "
                                    "file names a channel the exported recording lacks") from None

    edges = {s.name: EdgeTrack(tick=chan("edges", f"{s.name} tick").astype(np.int64),
                               level=chan("edges", f"{s.name} level").astype(np.uint8))
             for s in rig.sensors}
    analog = {}
    for name, _ in rig.analog_channels:
        values = chan("analog", name).astype(np.float64)
        props = groups["analog"][name].properties
        inc = float(props.get("wf_increment", 0.0))
        analog[name] = AnalogTrack(values=values, rate_hz=1.0 / inc if inc > 0 else clock,
                                   unit=str(props.get("unit_string", "V")),
                                   t0_s=float(props.get("wf_start_offset", 0.0)),
                                   tick=chan("analog", f"{name} tick").astype(np.int64))
    events = None
    if "events" in groups and len(groups["events"].channels()):
        g = groups["events"]
        n = len(g["kind"][:])
        events = np.zeros(n, EVENT_DTYPE)
        for k in EVENT_DTYPE.names or ():
            col = g[k][:]
            if EVENT_DTYPE[k].kind == "S":
                events[k] = [clip_utf8(str(x), MESSAGE_BYTES if k == "message" else 24)
                             for x in col]
            else:
                events[k] = col
        events = events[events["kind"] != b"start"]
        events = events[events["kind"] != b"stop"]
    drive = None
    if "drive" in groups and len(groups["drive"].channels()):
        g = groups["drive"]
        drive = np.zeros(len(g["t"][:]), DRIVE_DTYPE)
        for k in DRIVE_DTYPE.names or ():
            drive[k] = g[k][:]
    src_attrs = _props(f)
    notes = ["orbitrig's own TDMS layout (orbitrig export): read without --map"]
    rig_text = str(f.properties.get("rig", ""))
    if rig_text.strip() != rig.text.strip():
        notes.append("the file carries another rig text than --rig (kept as source_rig)")
    return ImportedData(clock_hz=clock, edges=edges, analog=analog, start_tick=start,
                        events=events, drive=drive, rig_text=rig_text, attrs=src_attrs,
                        notes=notes)


# -- another program's file ------------------------------------------------------------------
def _clock_of(ch: Any, f: Any, options: ImportOptions) -> float | None:
    if options.clock_hz is not None:
        return float(options.clock_hz)
    for obj in (ch, f[ch.group_name] if hasattr(ch, "group_name") else None, f):
        if obj is not None and "clock_hz" in obj.properties:
            return float(obj.properties["clock_hz"])
    return None


def _start_offsets(chans: list[Any]) -> dict[str, float]:
    """Each waveform's start (s) from the earliest ``wf_start_time`` among them, plus its
    ``wf_start_offset``; channels without ``wf_start_time`` start at their offset."""
    times = {c.path: c.properties.get("wf_start_time") for c in chans}
    stamps = [int(np.datetime64(v, "ns").astype(np.int64)) for v in times.values()
              if v is not None]
    ref = min(stamps) if stamps else None
    out = {}
    for c in chans:
        off = float(c.properties.get("wf_start_offset", 0.0))
        v = times[c.path]
        if v is not None and ref is not None:
            off += (int(np.datetime64(v, "ns").astype(np.int64)) - ref) * 1e-9
        out[c.path] = off
    return out


def _level_waveform(ch: Any) -> bool:
    if "wf_increment" not in ch.properties:
        return False
    data = np.asarray(ch[:])
    return data.size > 1 and np.unique(data[: 1 << 16]).size <= 2


def _edges_from_waveform(ch: Any, t0: float, clock: float, mode: str) -> EdgeTrack:
    data = np.asarray(ch[:], np.float64)
    inc = float(ch.properties["wf_increment"])
    top = float(data.max())
    level = (data > 0.5 * top).astype(np.uint8) if top > 0 else np.zeros(data.size, np.uint8)
    change = np.flatnonzero(level[1:] != level[:-1]) + 1
    keep = change if mode == "both" else change[level[change] == (mode == "rising")]
    tick = np.rint((t0 + keep * inc) * clock).astype(np.int64)
    return EdgeTrack(tick=tick, level=level[keep])


def _read_foreign(f: Any, path: Path, rig: Rig, options: ImportOptions) -> ImportedData:
    mapped = dict(options.mapping)
    known = {s.name for s in rig.sensors} | {n for n, _ in rig.analog_channels}
    unknown = sorted(set(mapped) - known)
    if unknown:
        raise ImportFormatError(f"{path}: --map names {', '.join(unknown)}, not a sensor or "
                                "analog channel of the rig file")
    if not mapped:
        raise ImportFormatError(f"{path}: not an orbitrig export; map its channels onto the "
                                "rig's with --map NAME=GROUP/CHANNEL")
    mode = options.edge_mode(rig)
    notes: list[str] = []
    edges: dict[str, EdgeTrack] = {}
    clock_used: float | None = None
    waves = [ch for ch in (_channel(f, path, item) for item in mapped.values())
             if "wf_increment" in ch.properties]
    starts = _start_offsets(waves)
    for s in rig.sensors:
        if s.name not in mapped:
            continue
        ch = _channel(f, path, mapped[s.name])
        data = np.asarray(ch[:])
        clock = _clock_of(ch, f, options)
        if _level_waveform(ch):
            clock = clock or 1.0 / float(ch.properties["wf_increment"])
            edges[s.name] = _edges_from_waveform(ch, starts[ch.path], clock, mode)
            notes.append(f"sensor '{s.name}': edges of the sampled line {mapped[s.name]}")
        else:
            if data.ndim != 1 or data.dtype.kind not in "iuf":
                raise ImportFormatError(f"{path}: channel {mapped[s.name]} holds "
                                        f"{data.dtype} data, not edge timestamps")
            if data.dtype.kind in "iu":
                if clock is None:
                    raise ImportFormatError(f"{path}: channel {mapped[s.name]} holds integer "
                                            "ticks and no clock_hz property: give --clock-hz")
                tick = data.astype(np.int64)
            else:
                if clock is None:
                    clock = rig.capture.clock_hz
                    notes.append(f"sensor '{s.name}': timestamps in seconds made ticks of the "
                                 "rig's [capture] clock_hz (--clock-hz sets another)")
                tick = np.rint(data.astype(np.float64) * clock).astype(np.int64)
            if tick.size > 1 and np.any(np.diff(tick) < 0):
                i = int(np.flatnonzero(np.diff(tick) < 0)[0])
                raise ImportFormatError(f"{path}: channel {mapped[s.name]}: time goes backwards "
                                        f"after edge {i}")
            lvl_name = f"{ch.name} level"
            g = f[mapped[s.name].partition("/")[0]]
            if lvl_name in [c.name for c in g.channels()]:
                level = np.asarray(g[lvl_name][:]).astype(np.uint8)
            else:
                first = 1 if mode != "falling" else 0
                level = ((np.arange(tick.size) + first) % 2).astype(np.uint8) \
                    if mode == "both" else np.full(tick.size, first, np.uint8)
            edges[s.name] = EdgeTrack(tick=tick, level=level)
        if clock_used is not None and clock != clock_used:
            raise ImportFormatError(f"{path}: the sensors' channels have different clocks "
                                    f"({clock_used:g} and {clock:g} Hz): give --clock-hz")
        clock_used = clock
    analog: dict[str, AnalogTrack] = {}
    rates: dict[str, float] = {}
    for name, _ in rig.analog_channels:
        if name not in mapped:
            continue
        ch = _channel(f, path, mapped[name])
        inc = ch.properties.get("wf_increment")
        if inc is None or not float(inc) > 0:
            raise ImportFormatError(f"{path}: channel {mapped[name]} has no wf_increment: not a "
                                    "waveform")
        unit = options.unit or str(ch.properties.get("unit_string", "")).strip()
        if unit not in ("m", "V", "g", "m/s2"):
            raise ImportFormatError(f"{path}: channel {mapped[name]}: unit '{unit}' (give "
                                    "--unit g, m/s2, m or V)")
        per_code(rig, name, unit, path)           # a unit the rig channel cannot take: now
        rates[mapped[name]] = 1.0 / float(inc)
        analog[name] = AnalogTrack(values=np.asarray(ch[:], np.float64),
                                   rate_hz=1.0 / float(inc), unit=unit,
                                   t0_s=starts[ch.path])
    if len({round(r, 6) for r in rates.values()}) > 1:
        listed = ", ".join(f"{k} {v:g} Hz" for k, v in rates.items())
        raise ImportFormatError(f"{path}: mixed sampling rates ({listed}): the analog channels "
                                "of a recording share one rate")
    clock = clock_used or options.clock_hz or rig.capture.clock_hz
    notes.insert(0, f"clock {clock:.9g} Hz")
    firsts = [int(e.tick[0]) for e in edges.values() if e.tick.size]
    firsts += [int(np.rint(a.t0_s * clock)) for a in analog.values()]
    start = min(firsts, default=0)
    return ImportedData(clock_hz=float(clock), edges=edges, analog=analog, start_tick=start,
                        attrs=_attrs(f), notes=notes)

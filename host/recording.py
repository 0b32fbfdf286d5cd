"""Reading a recording: :class:`Recording` opens one (also one still being written, or one left
by a crash), checks it against the format (:mod:`orbitrig.host.recording_format`), and gives its
metadata, raw words, decoded views, events, drive telemetry, sensor configuration and ground
truth; :meth:`Recording.verify` re-decodes the raw words against the views and
:meth:`Recording.summary` gives the figures ``orbitrig info`` prints. The writer is
:class:`orbitrig.host.recording_writer.RecordingWriter`.
"""

from __future__ import annotations

import functools
import hashlib
import json
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from orbitrig.common import ticks_to_seconds
from orbitrig.fpga import words as W
from orbitrig.fpga.errors import RigFileError
from orbitrig.fpga.rig import Rig
from orbitrig.host.errors import RecordingError
from orbitrig.host.recording_format import (DRIVE_DTYPE, EVENT_DTYPE, FORMAT_NAME, FORMAT_VERSION,
                                            GAP_KINDS, attr_text)

#: the datasets of an /edges/<sensor> and of an /analog/<probe> group, with their dtypes
_EDGE_COLUMNS: tuple[tuple[str, type[np.generic]], ...] = (
    ("tick", np.int64), ("level", np.uint8), ("seq", np.uint16))
_ANALOG_COLUMNS: tuple[tuple[str, type[np.generic]], ...] = (("tick", np.int64), ("code", np.int16))


@dataclass(frozen=True)
class Truth:
    """Ground truth of an emulated run: the shaft at the encoder plane in the sensors' frame."""

    t: np.ndarray          # s since arm
    theta0: np.ndarray     # rad, unwrapped
    x: np.ndarray          # m
    y: np.ndarray          # m
    signature: dict[str, np.ndarray]   # per sensor: rad per edge of one revolution
    attrs: dict[str, Any]  # defect, fault_order, cage_order, seed, …

    @property
    def fault_order(self) -> float | None:
        """The true fault order (events per revolution), if the scenario has a defect."""
        v = self.attrs.get("fault_order")
        return None if v is None else float(v)


@dataclass(frozen=True)
class StoredSensorConfig:
    """The iC-MQ configuration stored for one sensor (latest record)."""

    registers: bytes
    info: dict[str, Any]
    wall_time: float


def _open_h5(path: Path) -> h5py.File:
    if not path.exists():
        raise RecordingError(f"{path}: no such file")
    if path.is_dir():
        raise RecordingError(f"{path}: is a directory, not a recording")
    # Without HDF5's file lock: recordings are written in SWMR mode, where readers need none,
    # and a reader's lock would make the writer's final reopen (its closing attributes) wait.
    try:
        return h5py.File(path, "r", locking=False)
    except OSError as exc:
        msg = str(exc)
        if "already open for write" in msg or "consistency flags" in msg:
            # written in SWMR mode and still open (or killed): read it as an SWMR reader
            try:
                return h5py.File(path, "r", swmr=True, locking=False)
            except OSError as exc2:
                msg = str(exc2)
        if "signature" in msg.lower():
            raise RecordingError(f"{path}: not an HDF5 file (an orbitrig recording is HDF5)") \
                from None
        if "truncated" in msg.lower() or "eof" in msg.lower():
            raise RecordingError(f"{path}: truncated HDF5 file (the end of the file is missing; "
                                 "copy it again from the rig)") from None
        raise RecordingError(f"{path}: cannot open as HDF5 ({msg.splitlines()[0]})") from None


class Recording:
    """Read access to one recording: metadata, raw words, decoded views, events, truth.

    Use ``with Recording.open(path) as rec: ...``. Arrays are read when asked for; a group whose
    datasets have unequal lengths (a crash between two of their writes) is cut to the shortest.
    """

    def __init__(self, path: Path, f: h5py.File) -> None:
        self.path = path
        self._f = f
        self._check()

    @classmethod
    def open(cls, path: str | Path) -> Recording:
        """Open a recording (also one still being written, or one left by a crash)."""
        p = Path(path)
        f = _open_h5(p)
        try:
            return cls(p, f)
        except BaseException:
            f.close()
            raise

    def close(self) -> None:
        """Close the file."""
        self._f.close()

    def __enter__(self) -> Recording:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- validation -------------------------------------------------------------------------
    def _err(self, what: str, fix: str = "the recording is truncated or was modified") -> \
            RecordingError:
        return RecordingError(f"{self.path}: {what}; {fix}")

    def _attr(self, name: str) -> Any:
        try:
            return self._f.attrs[name]
        except KeyError:
            raise self._err(f"root attribute '{name}' missing") from None
        except OSError as exc:
            raise self._err(f"root attribute '{name}' unreadable ({exc})") from None

    def _ds(self, name: str, dtype: Any, ndim: int = 1) -> h5py.Dataset:
        try:
            obj = self._f[name]
        except KeyError:
            raise self._err(f"dataset {name} missing") from None
        except (OSError, RuntimeError) as exc:
            raise self._err(f"dataset {name} unreadable ({exc})") from None
        if not isinstance(obj, h5py.Dataset):
            raise self._err(f"{name} is not a dataset")
        if obj.ndim != ndim:
            raise self._err(f"dataset {name} has {obj.ndim} dimensions, expected {ndim}")
        want = np.dtype(dtype)
        if want.names:
            missing = [n for n in want.names if n not in (obj.dtype.names or ())]
            if missing:
                raise self._err(f"dataset {name} lacks the fields {', '.join(missing)}")
        elif obj.dtype != want:
            raise self._err(f"dataset {name} has dtype {obj.dtype}, expected {want}")
        return obj

    def _check(self) -> None:
        fmt = self._f.attrs.get("format")
        if fmt is None or attr_text(fmt) != FORMAT_NAME:
            raise RecordingError(f"{self.path}: not an orbitrig recording (root attribute "
                                 f"'format' is {attr_text(fmt) if fmt is not None else 'missing'}, "
                                 f"expected '{FORMAT_NAME}')")
        ver = attr_text(self._attr("format_version"))
        try:
            major, minor = (int(x) for x in ver.split("."))
        except ValueError:
            raise self._err(f"root attribute 'format_version' is '{ver}'") from None
        if major != FORMAT_VERSION[0]:
            raise RecordingError(f"{self.path}: recording format {ver} is not readable by this "
                                 f"orbitrig (reads {FORMAT_VERSION[0]}.x): use a matching orbitrig")
        self.format_version = ver
        text = attr_text(self._attr("rig"))
        try:
            self.rig = Rig.from_text(text, f"{self.path}:/@rig", lenient=True)
        except RigFileError as exc:
            raise RecordingError(f"{self.path}: root attribute 'rig' is not a valid rig file "
                                 f"({exc})") from None
        try:
            self.clock_hz = float(self._attr("clock_hz"))
            self.start_tick = int(self._attr("start_tick"))
        except (TypeError, ValueError):
            raise self._err("root attribute 'clock_hz' or 'start_tick' is not a number") from None
        if not self.clock_hz > 0:
            raise self._err(f"root attribute 'clock_hz' is {self.clock_hz}")
        self.source = attr_text(self._attr("source"))
        #: made by ``orbitrig import`` from another program's file: no /raw/words
        self.imported = bool(self._f.attrs.get("imported", False))
        if not self.imported or "raw/words" in self._f:
            self._ds("raw/words", np.uint64)
        self._ds("events", EVENT_DTYPE)
        for s in self.rig.sensors:
            for k, dt in _EDGE_COLUMNS:
                self._ds(f"edges/{s.name}/{k}", dt)
        for name in self.analog_names:
            for k, dt in _ANALOG_COLUMNS:
                self._ds(f"analog/{name}/{k}", dt)

    # -- metadata ---------------------------------------------------------------------------
    @property
    def attrs(self) -> dict[str, Any]:
        """All root attributes (numpy scalars turned into Python values)."""
        out = {}
        for k, v in self._f.attrs.items():
            out[k] = v.item() if isinstance(v, np.generic) else \
                attr_text(v) if isinstance(v, bytes) else v
        return out

    @property
    def complete(self) -> bool:
        """True when the acquisition closed the file cleanly."""
        return bool(self._f.attrs.get("complete", False))

    @property
    def stop_reason(self) -> str | None:
        """Why the acquisition stopped (None for a file left by a crash)."""
        v = self._f.attrs.get("stop_reason")
        return None if v is None else attr_text(v)

    @property
    def start_time(self) -> str:
        """Arm time, ISO 8601 UTC."""
        return attr_text(self._f.attrs.get("start_time", ""))

    @property
    def firmware(self) -> dict[str, Any]:
        """Firmware identity recorded at start (id, version, clock, channel counts, signature)."""
        return {k[len("firmware_"):]: v for k, v in self.attrs.items() if k.startswith("firmware_")}

    @property
    def sensors(self) -> list[str]:
        """Sensor names (the rig's order)."""
        return [s.name for s in self.rig.sensors]

    @property
    def probes(self) -> list[str]:
        """Probe names (the rig's order)."""
        return [p.name for p in self.rig.probes]

    @property
    def accelerometers(self) -> list[str]:
        """Accelerometer names (the rig's order)."""
        return [a.name for a in self.rig.accelerometers]

    @property
    def nominal_speed_rpm(self) -> float | None:
        """A nominal shaft speed given at import (rev/min; None when none was)."""
        v = self._f.attrs.get("nominal_speed_rpm")
        return None if v is None else float(v)

    def tach(self) -> tuple[np.ndarray, int] | None:
        """An imported tachometer's pulse times (s since the start) and pulses per revolution,
        or None."""
        if "tach/t" not in self._f:
            return None
        return self._read(self._f["tach/t"]), int(self._f["tach"].attrs.get("ppr", 1))

    @property
    def analog_names(self) -> list[str]:
        """Every analog channel: the probes, then the accelerometers."""
        return [n for n, _ in self.rig.analog_channels]

    # -- data -------------------------------------------------------------------------------
    @property
    def n_words(self) -> int:
        """Number of raw words (0 in an imported recording)."""
        if "raw/words" not in self._f:
            return 0
        return int(self._f["raw/words"].shape[0])

    def words(self, start: int = 0, stop: int | None = None) -> np.ndarray:
        """Raw DMA words ``[start, stop)`` (uint64)."""
        if "raw/words" not in self._f:
            return np.zeros(0, np.uint64)
        return self._read(self._f["raw/words"], start, stop)

    def _read(self, ds: h5py.Dataset, start: int = 0, stop: int | None = None) -> np.ndarray:
        try:
            return ds[start:stop]
        except (OSError, RuntimeError) as exc:
            raise self._err(f"dataset {ds.name} unreadable ({exc})") from None

    def _group(self, base: str, keys: tuple[str, ...]) -> list[np.ndarray]:
        dss = [self._f[f"{base}/{k}"] for k in keys]
        n = min(d.shape[0] for d in dss)
        return [self._read(d, 0, n) for d in dss]

    def edges(self, sensor: str) -> W.Edges:
        """Decoded edges of one sensor: tick (int64), level (uint8), seq (uint16)."""
        self._known(sensor, self.sensors, "sensor")
        return W.Edges(*self._group(f"edges/{sensor}", ("tick", "level", "seq")))

    def n_edges(self, sensor: str) -> int:
        """Number of edges of one sensor (without reading them)."""
        self._known(sensor, self.sensors, "sensor")
        return min(self._f[f"edges/{sensor}/{k}"].shape[0] for k in ("tick", "level", "seq"))

    def analog(self, probe: str) -> W.Samples:
        """Decoded samples of one probe or accelerometer: tick (int64) and code (int16)."""
        self._known(probe, self.analog_names, "analog channel")
        return W.Samples(*self._group(f"analog/{probe}", ("tick", "code")))

    def n_analog(self, probe: str) -> int:
        """Number of samples of one probe or accelerometer."""
        self._known(probe, self.analog_names, "analog channel")
        return min(self._f[f"analog/{probe}/{k}"].shape[0] for k in ("tick", "code"))

    def _known(self, name: str, names: list[str], what: str) -> None:
        if name not in names:
            raise RecordingError(f"{self.path}: no {what} '{name}' (has: {', '.join(names)})")

    @property
    def events(self) -> np.ndarray:
        """All events (structured array of :data:`EVENT_DTYPE`)."""
        return self._read(self._f["events"])

    def events_of(self, kind: str) -> np.ndarray:
        """The events of one kind."""
        ev = self.events
        return ev[ev["kind"] == kind.encode()]

    def gaps(self, sensor: str | None = None) -> np.ndarray:
        """Tick ranges [start, end) where edges are missing: the core's overflow records (all
        channels), sequence jumps and dropouts (``edge_gap``) of ``sensor``'s channel (or of
        every channel). (n, 2) int64."""
        ev = self.events
        sel = np.isin(ev["kind"], GAP_KINDS)
        if sensor is not None:
            ch = self.rig.sensor(sensor).channel
            sel &= (ev["kind"] == b"overflow") | (ev["channel"] == ch)
        g = np.stack([ev["tick_start"][sel], ev["tick_end"][sel]], axis=1).astype(np.int64)
        return g[np.argsort(g[:, 0], kind="stable")] if g.size else g.reshape(0, 2)

    @property
    def drive(self) -> np.ndarray:
        """Drive telemetry (structured array of :data:`DRIVE_DTYPE`; empty if none)."""
        return self._read(self._ds("drive", DRIVE_DTYPE))

    def sensor_config(self, sensor: str) -> StoredSensorConfig | None:
        """The latest iC-MQ configuration stored for ``sensor``, or None."""
        self._known(sensor, self.sensors, "sensor")
        base = f"sensor_config/{sensor}"
        if base not in self._f:
            return None
        rec = self._read(self._f[f"{base}/records"])
        if rec.size == 0:
            return None
        r = rec[-1]
        regs = self._read(self._f[f"{base}/registers"], int(r["reg_offset"]),
                          int(r["reg_offset"] + r["reg_length"]))
        info = self._read(self._f[f"{base}/info"], int(r["info_offset"]),
                          int(r["info_offset"] + r["info_length"]))
        try:
            meta = json.loads(info.tobytes().decode("utf-8")) if info.size else {}
        except (UnicodeDecodeError, json.JSONDecodeError):
            raise self._err(f"dataset {base}/info is not JSON text") from None
        return StoredSensorConfig(regs.tobytes(), meta, float(r["wall_time"]))

    @property
    def truth(self) -> Truth | None:
        """Ground truth of an emulated run, or None for a hardware recording."""
        if "truth" not in self._f:
            return None
        g = self._f["truth"]
        for k in ("t", "theta0", "x", "y"):
            self._ds(f"truth/{k}", np.float64)
        t, theta0, x, y = self._group("truth", ("t", "theta0", "x", "y"))
        sig = {}
        if "signature" in g:
            sig = {k: self._read(v) for k, v in g["signature"].items()}
        return Truth(t, theta0, x, y, sig, self._truth_attrs())

    def _truth_attrs(self) -> dict[str, Any]:
        if "truth" not in self._f:
            return {}
        try:
            return json.loads(attr_text(self._f["truth"].attrs.get("attrs_json", "{}")))
        except json.JSONDecodeError:
            raise self._err("attribute /truth/@attrs_json is not JSON") from None

    @property
    def has_truth(self) -> bool:
        """True for an emulated run's recording."""
        return "truth" in self._f

    # -- derived ----------------------------------------------------------------------------
    def last_tick(self) -> int:
        """The latest timestamp in the recording (ticks): last heartbeat, edge or sample."""
        best = self.start_tick
        n = self.n_words
        if n:
            tail = self.words(max(0, n - (1 << 16)), n)
            hb = tail[W.tags(tail) == W.TAG_HEARTBEAT]
            if hb.size:
                v = int(hb[-1] & np.uint64(W.TIMESTAMP_MASK))
                best = max(best, self.start_tick + ((v - self.start_tick) & W.TIMESTAMP_MASK))
        for s in self.sensors:
            k = self.n_edges(s)
            if k:
                best = max(best, int(self._f[f"edges/{s}/tick"][k - 1]))
        for p in self.analog_names:
            k = self.n_analog(p)
            if k:
                best = max(best, int(self._f[f"analog/{p}/tick"][k - 1]))
        return best

    @property
    def duration_s(self) -> float:
        """Captured span: (last timestamp − start tick) / clock (s)."""
        return float(ticks_to_seconds(self.last_tick(), self.start_tick, self.clock_hz))

    def seconds(self, tick: np.ndarray) -> np.ndarray:
        """Seconds since arm of capture-clock ticks."""
        return ticks_to_seconds(tick, self.start_tick, self.clock_hz)

    def verify(self, chunk_words: int = 1 << 20) -> list[str]:
        """Check the decoded views against the raw words (re-decoded in chunks, bounded memory)
        and the completion checksum. Returns the list of problems (empty: consistent; an
        imported recording has no raw words to check against)."""
        if "raw/words" not in self._f:
            return []
        problems: list[str] = []
        dec = W.StreamDecoder()
        sha = hashlib.sha256()
        ch_sensor = {s.channel: s.name for s in self.rig.sensors}
        ch_probe = {ch: name for name, ch in self.rig.analog_channels}
        pos_e = {s: 0 for s in self.sensors}
        pos_a = {p: 0 for p in self.analog_names}
        n = self.n_words
        bad = set()
        for start in range(0, n, chunk_words):
            w = self.words(start, min(n, start + chunk_words))
            sha.update(np.ascontiguousarray(w).data)
            out = dec.feed(w)
            for ch, e in out.edges.items():
                name = ch_sensor.get(ch)
                if name is None or name in bad or not len(e):
                    continue
                stored = self._read(self._f[f"edges/{name}/tick"], pos_e[name],
                                    pos_e[name] + len(e))
                if stored.size != len(e) or not np.array_equal(stored, e.tick):
                    bad.add(name)
                    problems.append(f"/edges/{name}: ticks differ from the raw words near word "
                                    f"{start}")
                pos_e[name] += len(e)
            for ch, a in out.analog.items():
                name = ch_probe.get(ch)
                if name is None or name in bad or not len(a):
                    continue
                stored = self._read(self._f[f"analog/{name}/code"], pos_a[name],
                                    pos_a[name] + len(a))
                if stored.size != len(a) or not np.array_equal(stored, a.code):
                    bad.add(name)
                    problems.append(f"/analog/{name}: codes differ from the raw words near word "
                                    f"{start}")
                pos_a[name] += len(a)
        for name, k in pos_e.items():
            if name not in bad and k != self.n_edges(name):
                problems.append(f"/edges/{name}: {self.n_edges(name)} edges stored, the raw words "
                                f"hold {k}")
        for name, k in pos_a.items():
            if name not in bad and k != self.n_analog(name):
                problems.append(f"/analog/{name}: {self.n_analog(name)} samples stored, the raw "
                                f"words hold {k}")
        want = self._f.attrs.get("raw_sha256")
        if want is not None and attr_text(want) != sha.hexdigest():
            problems.append("/raw/words: SHA-256 differs from the one recorded at close")
        return problems

    def summary(self) -> dict[str, Any]:
        """The figures ``orbitrig info --json`` prints."""
        ev = self.events
        kinds, counts = np.unique(ev["kind"], return_counts=True)
        by_kind = {attr_text(k): int(c) for k, c in zip(kinds, counts)}
        ovf = ev[ev["kind"] == b"overflow"]
        inv = ev[ev["kind"] == b"invalid_words"]
        fw = self.firmware
        return {
            "path": str(self.path),
            "format_version": self.format_version,
            "source": self.source,
            "start_time": self.start_time,
            "complete": self.complete,
            "stop_reason": self.stop_reason,
            "duration_s": round(self.duration_s, 9),
            "clock_hz": self.clock_hz,
            "start_tick": self.start_tick,
            "firmware": {k: fw[k] for k in sorted(fw)},
            "words": self.n_words,
            "invalid_words": int(inv["count"].sum()),
            "edges": {s: self.n_edges(s) for s in self.sensors},
            "analog": {p: self.n_analog(p) for p in self.analog_names},
            "overflow_events": int(ovf.size),
            "dropped_events": int(ovf["count"].sum()),
            "events": by_kind,
            "gaps": int(len(self.gaps())),
            "drive_samples": int(self._f["drive"].shape[0]) if "drive" in self._f else 0,
            "has_truth": self.has_truth,
            "imported": self.imported,
            "fault_order": self._truth_attrs().get("fault_order"),
        }


def _guarded(fn: Callable[..., Any]) -> Callable[..., Any]:
    """Turn low-level h5py failures (a damaged chunk, a missing object) into one-line errors."""

    @functools.wraps(fn)
    def wrapper(self: Recording, *args: Any, **kwargs: Any) -> Any:
        try:
            return fn(self, *args, **kwargs)
        except RecordingError:
            raise
        except (OSError, RuntimeError, KeyError, ValueError) as exc:
            first = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
            raise RecordingError(f"{self.path}: damaged recording ({first}); the file is "
                                 "truncated or was modified") from None
    return wrapper


for _name in ("words", "edges", "n_edges", "analog", "n_analog", "events_of", "gaps",
              "sensor_config", "last_tick", "verify", "summary", "seconds"):
    setattr(Recording, _name, _guarded(getattr(Recording, _name)))
for _name in ("events", "drive", "truth", "duration_s", "n_words", "attrs"):
    _prop = getattr(Recording, _name)
    setattr(Recording, _name, property(_guarded(_prop.fget), doc=_prop.__doc__))
del _name, _prop

"""HDF5 recordings: the crash-safe writer used during acquisition and the reader API.

Layout and rules are the reference in ``docs/recording-format.md``. In short: ``/raw/words`` holds
the DMA words exactly as read (the source of truth), ``/edges/<sensor>`` and ``/analog/<probe>``
the decoded views, ``/events`` everything that went wrong or was marked, ``/drive`` the rig
drive's telemetry, ``/sensor_config/<sensor>`` the iC-MQ configuration read back at start,
``/truth`` the emulator's ground truth. Every object is created before streaming starts and the
file is then switched to HDF5 SWMR (single-writer/multiple-reader) mode, so each flush leaves a
file that is consistent on disk: a crash or ``kill -9`` loses at most what came after the last
flush, and a running recording can be inspected (``orbitrig info``) while it grows. A clean close
reopens the file once to add the final attributes (``complete``, ``stop_reason``, ``raw_sha256``).
"""

from __future__ import annotations

import datetime as _dt
import errno
import hashlib
import json
import os
import resource
import threading
import time
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from orbitrig.fpga import words as W
from orbitrig.fpga.errors import RigFileError
from orbitrig.fpga.rig import Rig
from orbitrig.host.errors import RecordingError

FORMAT_NAME = "orbitrig-recording"
FORMAT_VERSION = (1, 0)

EVENT_DTYPE = np.dtype([
    ("kind", "S24"), ("channel", "<i2"), ("pos", "<i8"), ("tick_start", "<i8"),
    ("tick_end", "<i8"), ("count", "<i8"), ("wall_time", "<f8"), ("message", "S200")])
DRIVE_DTYPE = np.dtype([
    ("t", "<f8"), ("wall_time", "<f8"), ("setpoint", "<f8"), ("speed", "<f8"),
    ("torque", "<f8"), ("status", "<u4")])
_CONFIG_DTYPE = np.dtype([("reg_offset", "<i8"), ("reg_length", "<i8"), ("info_offset", "<i8"),
                          ("info_length", "<i8"), ("wall_time", "<f8")])

#: Event kinds and what they mean (``docs/recording-format.md`` has the full table).
EVENT_KINDS = {
    "start": "the core was armed; tick_start = start tick",
    "stop": "acquisition ended; message = reason",
    "error": "a fatal error ended the acquisition; message = the error",
    "mark": "an operator mark",
    "overflow": "the core dropped `count` events in [tick_start, tick_end)",
    "missing_edges": "the channel's sequence number jumped: `count` edges never arrived",
    "edge_backwards": "an edge earlier than the previous edge of its channel",
    "analog_backwards": "an analog sample earlier than the previous one of its channel",
    "time_jump": "a heartbeat far from the running time",
    "stall": "heartbeats further apart than 1.5 periods without an overflow record",
    "no_anchor": "a timestamped word before any heartbeat",
    "overflow_unanchored": "an overflow word not followed by its heartbeat",
    "invalid_words": "`count` words that are not valid capture words; pos = the first",
    "header": "a HEADER word in mid-stream (the core was re-armed)",
    "unexpected_channel": "words of a channel the rig file does not name",
    "edge_gap": "no edge on the channel in [tick_start, tick_end) while the other sensors "
                "turned: `count` edges missing (estimated; a sensor dropout)",
    "glitch": "`count` pulses shorter than a real edge interval passed the glitch filter in "
              "[tick_start, tick_end] (interference; calibration and analysis drop them)",
    "channel_silent": "no edge on the channel since tick_start (detected at tick_end)",
    "channel_resumed": "edges again on the channel after a silence [tick_start, tick_end)",
    "fifo_near_full": "the host-side DMA buffer held `count` words (message: fill)",
    "read_timeout": "`count` consecutive DMA reads timed out (FifoTimeoutError)",
    "dropped_mismatch": "the DroppedEvents register disagrees with the overflow records",
}

# Stream-derived event kinds whose tick ranges are holes in a channel's edge sequence.
_GAP_KINDS = (b"overflow", b"missing_edges", b"edge_gap")
_RAW_CHUNK = 1 << 16        # words per HDF5 chunk of /raw/words (512 KiB)
_COL_CHUNK = 1 << 15
_MESSAGE_BYTES = EVENT_DTYPE["message"].itemsize


def _now() -> float:
    return time.time()


#: room kept free for the file's metadata, the last events and the final attributes (bytes)
_META_RESERVE = 1 << 20


def _first_line(exc: BaseException) -> str:
    text = str(exc).strip()
    return text.splitlines()[0] if text else type(exc).__name__


def _is_full(exc: BaseException) -> bool:
    """An OS error (or HDF5's report of one) that means no space: ENOSPC, EFBIG, EDQUOT."""
    if isinstance(exc, OSError) and exc.errno in (errno.ENOSPC, errno.EFBIG, errno.EDQUOT):
        return True
    text = str(exc)
    return any(f"errno = {e}," in text for e in (errno.ENOSPC, errno.EFBIG, errno.EDQUOT)) or \
        "File too large" in text or "No space left" in text


def _iso(t: float) -> str:
    return _dt.datetime.fromtimestamp(t, _dt.timezone.utc).isoformat(timespec="milliseconds")


def _clip_utf8(text: str, n: int) -> bytes:
    b = text.encode("utf-8")
    if len(b) <= n:
        return b
    return b[:n].decode("utf-8", errors="ignore").encode("utf-8")


def _orbitrig_version() -> str:
    try:
        from importlib.metadata import version
        return version("orbitrig")
    except Exception:  # noqa: BLE001 - running from a source tree without metadata
        return "unknown"


def _json_attr(value: Any) -> str:
    return json.dumps(value, sort_keys=True, default=_json_default)


def _json_default(obj: Any) -> Any:
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, np.generic):
        return obj.item()
    return str(obj)


def _h5_attr_value(value: Any) -> Any | None:
    """A value h5py can store as an attribute, or None (stored as JSON elsewhere)."""
    if isinstance(value, (bool, np.bool_, int, float, np.integer, np.floating)):
        return value
    if isinstance(value, str):
        return value
    if isinstance(value, (list, tuple, np.ndarray)):
        arr = np.asarray(value)
        if arr.dtype.kind in "biuf" and arr.ndim == 1:
            return arr
    return None


def make_events(n: int) -> np.ndarray:
    """An empty block of ``n`` event rows with the neutral values (channel/pos/ticks −1)."""
    ev = np.zeros(n, EVENT_DTYPE)
    for k in ("channel", "pos", "tick_start", "tick_end"):
        ev[k] = -1
    return ev


def event_row(kind: str, *, channel: int = -1, pos: int = -1, tick_start: int = -1,
              tick_end: int = -1, count: int = 0, message: str = "",
              wall_time: float | None = None) -> np.ndarray:
    """One event as a 1-row array of :data:`EVENT_DTYPE` (ticks in capture-clock ticks)."""
    if kind not in EVENT_KINDS:
        raise RecordingError(f"event kind '{kind}' is unknown (known: {', '.join(EVENT_KINDS)})")
    ev = make_events(1)
    ev[0] = (kind.encode(), channel, pos, tick_start, tick_end, count,
             _now() if wall_time is None else wall_time, _clip_utf8(message, _MESSAGE_BYTES))
    return ev


class _Column:
    """One appendable 1-D dataset with an in-memory tail that is written on flush."""

    def __init__(self, ds: h5py.Dataset) -> None:
        self.ds = ds
        self.parts: list[np.ndarray] = []
        self.pending = 0
        self.written = int(ds.shape[0])

    def add(self, arr: np.ndarray) -> None:
        if arr.size:
            self.parts.append(arr)
            self.pending += int(arr.size)

    def write(self) -> None:
        if not self.pending:
            return
        data = self.parts[0] if len(self.parts) == 1 else np.concatenate(self.parts)
        n0 = self.written
        self.ds.resize((n0 + data.size,))
        self.ds[n0:] = data
        self.written = n0 + int(data.size)
        self.parts, self.pending = [], 0

    @property
    def total(self) -> int:
        return self.written + self.pending


class RecordingWriter:
    """Writes one recording; every object exists before streaming, then the file runs in SWMR.

    Data handed to ``append_*`` is buffered in memory and written by :meth:`flush` (which the
    acquisition calls at least every second) or when ``flush_words`` words are pending.
    :meth:`append_drive` and :meth:`set_sensor_config` may be called from any thread; the other
    methods belong to the acquisition thread.
    """

    def __init__(self, path: str | Path, rig: Rig, *, source: str, start_tick: int,
                 clock_hz: float, firmware: Mapping[str, Any] | None = None,
                 truth: Any = None, attrs: Mapping[str, Any] | None = None,
                 overwrite: bool = False, compression: str | None = None,
                 flush_words: int = 1 << 20) -> None:
        self.path = Path(path)
        self.rig = rig
        self.start_tick = int(start_tick)
        self.clock_hz = float(clock_hz)
        self.flush_words = int(flush_words)
        self._lock = threading.Lock()
        self._sha = hashlib.sha256()
        self._closed = False
        self._full = False
        self._full_message = ""
        self.unwritten_words = 0
        self._t0 = time.monotonic()
        if self.path.exists() and not overwrite:
            raise RecordingError(f"{self.path}: file exists; choose another name or overwrite it "
                                 "explicitly (--force)")
        if compression not in (None, "lzf", "gzip"):
            raise RecordingError(f"compression '{compression}': use none, lzf or gzip")
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self.f = h5py.File(self.path, "w", libver="latest")
        except OSError as exc:
            raise RecordingError(f"{self.path}: cannot create the recording ({exc})") from None
        try:
            self._create(rig, source, firmware or {}, truth, attrs or {}, compression)
            self.f.swmr_mode = True
        except Exception:
            self.f.close()
            raise

    # -- layout -----------------------------------------------------------------------------
    def _dataset(self, where: h5py.Group, name: str, dtype: Any, chunk: int,
                 compression: str | None) -> _Column:
        ds = where.create_dataset(name, shape=(0,), maxshape=(None,), dtype=dtype,
                                  chunks=(chunk,), compression=compression)
        return _Column(ds)

    def _create(self, rig: Rig, source: str, firmware: Mapping[str, Any], truth: Any,
                attrs: Mapping[str, Any], compression: str | None) -> None:
        f = self.f
        t = _now()
        self.start_time = t
        root = {
            "format": FORMAT_NAME,
            "format_version": f"{FORMAT_VERSION[0]}.{FORMAT_VERSION[1]}",
            "orbitrig_version": _orbitrig_version(),
            "rig": rig.text,
            "rig_source": rig.source,
            "source": source,
            "start_time": _iso(t),
            "start_time_unix": t,
            "start_tick": np.int64(self.start_tick),
            "clock_hz": self.clock_hz,
            "emulated": truth is not None,
        }
        for key, val in firmware.items():
            root[f"firmware_{key}"] = val
        root.update(attrs)
        for key, val in root.items():
            v = _h5_attr_value(val)
            f.attrs[key] = v if v is not None else _json_attr(val)
        raw = f.create_group("raw")
        self.words = self._dataset(raw, "words", np.uint64, _RAW_CHUNK, compression)
        raw["words"].attrs["meaning"] = "64-bit capture words exactly as read from the DMA FIFO"
        self.edges: dict[str, tuple[_Column, _Column, _Column]] = {}
        g = f.create_group("edges")
        for s in rig.sensors:
            sg = g.create_group(s.name)
            sg.attrs.update({"channel": s.channel, "angle_deg": s.angle_deg,
                             "interpolation": s.interpolation,
                             "edges_per_rev": rig.edges_per_rev(s)})
            self.edges[s.name] = (self._dataset(sg, "tick", np.int64, _COL_CHUNK, compression),
                                  self._dataset(sg, "level", np.uint8, _COL_CHUNK, compression),
                                  self._dataset(sg, "seq", np.uint16, _COL_CHUNK, compression))
        self.analog: dict[str, tuple[_Column, _Column]] = {}
        g = f.create_group("analog")
        for p in rig.probes:
            pg = g.create_group(p.name)
            pg.attrs.update({"channel": p.channel, "angle_deg": p.angle_deg,
                             "volts_per_code": p.volts_per_code,
                             "metres_per_volt": p.metres_per_volt})
            self.analog[p.name] = (self._dataset(pg, "tick", np.int64, _COL_CHUNK, compression),
                                   self._dataset(pg, "code", np.int16, _COL_CHUNK, compression))
        self.events = self._dataset(f, "events", EVENT_DTYPE, 256, None)
        f["events"].attrs["kinds"] = _json_attr(EVENT_KINDS)
        self.drive = self._dataset(f, "drive", DRIVE_DTYPE, 1024, None)
        f["drive"].attrs.update({"t": "s since the recording started (host clock)",
                                 "wall_time": "s since 1970 (UTC)", "setpoint": "rad/s",
                                 "speed": "rad/s", "torque": "N m",
                                 "status": "drive status word (see docs/recording-format.md)"})
        self.config: dict[str, tuple[_Column, _Column, _Column]] = {}
        g = f.create_group("sensor_config")
        for s in rig.sensors:
            cg = g.create_group(s.name)
            self.config[s.name] = (self._dataset(cg, "registers", np.uint8, 256, None),
                                   self._dataset(cg, "info", np.uint8, 1024, None),
                                   self._dataset(cg, "records", _CONFIG_DTYPE, 16, None))
        self.truth: dict[str, _Column] | None = None
        if truth is not None:
            tg = f.create_group("truth")
            tattrs = dict(truth.attrs())
            for key, val in tattrs.items():
                v = _h5_attr_value(val)
                if v is not None:
                    tg.attrs[key] = v
            tg.attrs["attrs_json"] = _json_attr(tattrs)
            tg.attrs.update({"t": "s since arm", "theta0": "rad", "x": "m", "y": "m"})
            self.truth = {k: self._dataset(tg, k, np.float64, _COL_CHUNK, compression)
                          for k in ("t", "theta0", "x", "y")}
            sig = tg.create_group("signature")
            for name, arr in dict(truth.signature()).items():
                sig.create_dataset(name, data=np.asarray(arr, dtype=np.float64))
        self._drive_pending: list[np.ndarray] = []
        self._config_pending: list[tuple[str, bytes, bytes, float]] = []

    # -- appending (acquisition thread) -----------------------------------------------------
    def append_words(self, words: np.ndarray) -> None:
        """Raw DMA words (uint64), in the order read."""
        w = np.ascontiguousarray(words, dtype=np.uint64)
        self.words.add(w)
        if self.words.pending >= self.flush_words:
            self.flush()

    def append_edges(self, sensor: str, tick: np.ndarray, level: np.ndarray,
                     seq: np.ndarray) -> None:
        """Decoded edges of one sensor: full ticks (int64), level after the edge, sequence."""
        cols = self._edge_cols(sensor)
        cols[0].add(np.asarray(tick, np.int64))
        cols[1].add(np.asarray(level, np.uint8))
        cols[2].add(np.asarray(seq, np.uint16))

    def append_analog(self, probe: str, tick: np.ndarray, code: np.ndarray) -> None:
        """Decoded samples of one probe: full ticks (int64) and raw ADC codes (int16)."""
        try:
            cols = self.analog[probe]
        except KeyError:
            raise RecordingError(f"{self.path}: no probe '{probe}' in the rig file") from None
        cols[0].add(np.asarray(tick, np.int64))
        cols[1].add(np.asarray(code, np.int16))

    def append_events(self, events: np.ndarray) -> None:
        """Event rows of :data:`EVENT_DTYPE` (see :func:`event_row`, :func:`make_events`)."""
        self.events.add(np.asarray(events, EVENT_DTYPE))

    def append_event(self, kind: str, **fields: Any) -> None:
        """One event (keywords of :func:`event_row`)."""
        self.append_events(event_row(kind, **fields))

    def mark(self, message: str, tick: int = -1) -> None:
        """An operator mark (a note with the wall time and, if known, the tick)."""
        self.append_event("mark", tick_start=tick, tick_end=tick, message=message)

    def append_truth(self, samples: Mapping[str, np.ndarray]) -> None:
        """Ground-truth samples (``t``, ``theta0``, ``x``, ``y``: s, rad, m, m) of an emulated run."""
        if self.truth is None or not samples:
            return
        arrs = {k: np.asarray(samples.get(k, ()), np.float64).reshape(-1) for k in self.truth}
        n = {a.size for a in arrs.values()}
        if len(n) != 1:
            raise RecordingError(f"{self.path}: truth samples of unequal lengths "
                                 f"{ {k: a.size for k, a in arrs.items()} }")
        for k, a in arrs.items():
            self.truth[k].add(a)

    def _edge_cols(self, sensor: str) -> tuple[_Column, _Column, _Column]:
        try:
            return self.edges[sensor]
        except KeyError:
            raise RecordingError(f"{self.path}: no sensor '{sensor}' in the rig file") from None

    # -- appending (any thread) -------------------------------------------------------------
    def append_drive(self, t: Any, setpoint: Any, speed: Any, torque: Any, status: Any = 0,
                     wall_time: Any = None) -> None:
        """Drive telemetry: ``t`` s since the recording started (host clock; None = now),
        ``setpoint`` and ``speed`` rad/s, ``torque`` N·m, ``status`` the drive's status word.
        Scalars or equal-length arrays; thread-safe."""
        if t is None:
            t = time.monotonic() - self._t0
        cols = np.broadcast_arrays(*(np.asarray(v, np.float64) for v in (t, setpoint, speed,
                                                                           torque)),
                                   np.asarray(status, np.int64))
        rows = np.zeros(cols[0].size, DRIVE_DTYPE)
        for k, c in zip(("t", "setpoint", "speed", "torque", "status"), cols):
            rows[k] = c.reshape(-1)
        rows["wall_time"] = _now() if wall_time is None else np.asarray(wall_time, np.float64)
        with self._lock:
            self._drive_pending.append(rows)

    def seconds_since_start(self) -> float:
        """Host-clock seconds since the recording was created (the ``t`` of ``/drive``)."""
        return time.monotonic() - self._t0

    def set_sensor_config(self, sensor: str, registers: bytes | np.ndarray,
                          info: Mapping[str, Any] | None = None) -> None:
        """Store the configuration read back from a sensor's iC-MQ (register bytes from address
        0x00, plus free-form ``info`` such as the chip release or the port). May be called more
        than once; readers get the latest. Thread-safe."""
        self._edge_cols(sensor)
        regs = bytes(np.asarray(registers, np.uint8).reshape(-1).tobytes()) \
            if not isinstance(registers, (bytes, bytearray)) else bytes(registers)
        text = json.dumps(dict(info or {}), sort_keys=True, default=_json_default).encode()
        with self._lock:
            self._config_pending.append((sensor, regs, text, _now()))

    # -- flushing ---------------------------------------------------------------------------
    def _room(self) -> int:
        """Bytes the file may still grow by: the free space of its file system, and the
        process's file-size limit (``RLIMIT_FSIZE``) when one is set."""
        room = 1 << 62
        try:
            st = os.statvfs(self.path.parent)
            room = st.f_bavail * st.f_frsize
        except OSError:
            pass
        soft = resource.getrlimit(resource.RLIMIT_FSIZE)[0]
        if soft != resource.RLIM_INFINITY:
            try:
                size = self.path.stat().st_size
            except OSError:
                size = 0
            room = min(room, soft - size)
        return room

    def _bulk(self) -> list[_Column]:
        cols = [self.words, self.drive]
        for group in (self.edges, self.analog, self.config):
            for c in group.values():
                cols.extend(c)
        if self.truth:
            cols.extend(self.truth.values())
        return cols

    def _need(self) -> int:
        """Bytes the next flush may add: the chunks it allocates (HDF5 stores whole chunks;
        an upper bound with compression) and room for the metadata and the final attributes."""
        need = _META_RESERVE
        for c in self._bulk() + [self.events]:
            if c.pending:
                per = c.ds.chunks[0]
                new = -(-(c.written + c.pending) // per) - -(-c.written // per)
                need += new * per * c.ds.dtype.itemsize
        return need

    def _disk_full(self, detail: str) -> RecordingError:
        """Enter the disk-full state: from now on only events are written (small, inside the
        reserve) and the bulk data is counted as unwritten."""
        self._full = True
        self._full_message = (f"{self.path}: the disk is full ({detail}): the recording holds "
                              "the data up to the previous flush; free space (or move the "
                              "recording elsewhere) and record again")
        return RecordingError(self._full_message)

    def flush(self) -> None:
        """Write everything buffered and flush the file (SWMR: readers and a crash see it).

        When the file system (or the process's file-size limit) has no room for the next
        flush plus a reserve, nothing more is written but events, the pending data is counted
        in ``unwritten_words`` and :class:`RecordingError` says the disk is full (once), so the
        file stays readable and can still be closed and marked."""
        if self._closed:
            return
        with self._lock:
            drive, self._drive_pending = self._drive_pending, []
            configs, self._config_pending = self._config_pending, []
        for rows in drive:
            self.drive.add(rows)
        for sensor, regs, text, wall in configs:
            reg_col, info_col, rec_col = self.config[sensor]
            rec = np.zeros(1, _CONFIG_DTYPE)
            rec[0] = (reg_col.total, len(regs), info_col.total, len(text), wall)
            reg_col.add(np.frombuffer(regs, np.uint8))
            info_col.add(np.frombuffer(text, np.uint8))
            rec_col.add(rec)
        first = None
        if not self._full:
            room, need = self._room(), self._need()
            if need > room:
                first = self._disk_full(f"{max(room, 0) / 1e6:.1f} MB left, the next write "
                                        f"needs {need / 1e6:.1f} MB")
        if self._full:
            self.unwritten_words += self.words.pending
            for c in self._bulk():
                c.parts, c.pending = [], 0
        try:
            if not self._full:
                parts = list(self.words.parts)
                self.words.write()
                for part in parts:                  # the checksum covers what is on disk
                    self._sha.update(np.ascontiguousarray(part).data)
            for c in ([] if self._full else self._bulk()) + [self.events]:
                c.write()
            self.f.flush()
        except (OSError, RuntimeError) as exc:
            if not self._full:
                raise self._disk_full(_first_line(exc)) if _is_full(exc) else RecordingError(
                    f"{self.path}: writing failed ({_first_line(exc)}); the file holds the data "
                    "up to the previous flush") from None
            raise RecordingError(self._full_message) from None
        if first is not None:
            raise first

    @property
    def n_words(self) -> int:
        """Words appended so far (written or buffered)."""
        return self.words.total

    @property
    def disk_full(self) -> bool:
        """True once a flush found no room (see :meth:`flush`)."""
        return self._full

    def close(self, stop_reason: str = "stopped", final: Mapping[str, Any] | None = None) -> None:
        """Flush, close, and mark the file complete with its final attributes (after a full
        disk too: the attributes fit in the reserve)."""
        if self._closed:
            return
        try:
            self.flush()
        except RecordingError:
            if not self._full:
                self._close_file()
                raise
        self._close_file()
        t = _now()
        attrs = {"complete": True, "stop_reason": stop_reason, "stop_time": _iso(t),
                 "stop_time_unix": t, "words": np.int64(self.words.written),
                 "raw_sha256": self._sha.hexdigest(),
                 "unwritten_words": np.int64(self.unwritten_words)}
        attrs.update(final or {})
        try:
            with h5py.File(self.path, "r+") as f:
                for key, val in attrs.items():
                    v = _h5_attr_value(val)
                    f.attrs[key] = v if v is not None else _json_attr(val)
        except (OSError, RuntimeError) as exc:
            raise RecordingError(f"{self.path}: cannot write the final attributes "
                                 f"({_first_line(exc)})") from None

    def _close_file(self) -> None:
        self._closed = True
        try:
            self.f.close()
        except (OSError, RuntimeError) as exc:
            raise RecordingError(f"{self.path}: closing failed ({_first_line(exc)}); the file "
                                 "holds the data up to the previous flush") from None

    def abandon(self) -> None:
        """Close without the completion marker (after a fatal error has been recorded)."""
        if not self._closed:
            try:
                self.flush()
            finally:
                self._close_file()


# --- reading -------------------------------------------------------------------------------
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
    try:
        return h5py.File(path, "r")
    except OSError as exc:
        msg = str(exc)
        if "already open for write" in msg or "consistency flags" in msg:
            # written in SWMR mode and still open (or killed): read it as an SWMR reader
            try:
                return h5py.File(path, "r", swmr=True)
            except OSError as exc2:
                msg = str(exc2)
        if "signature" in msg.lower():
            raise RecordingError(f"{path}: not an HDF5 file (an orbitrig recording is HDF5)") \
                from None
        if "truncated" in msg.lower() or "eof" in msg.lower():
            raise RecordingError(f"{path}: truncated HDF5 file (the end of the file is missing; "
                                 "copy it again from the rig)") from None
        raise RecordingError(f"{path}: cannot open as HDF5 ({msg.splitlines()[0]})") from None


def _text(v: Any) -> str:
    if isinstance(v, bytes):
        return v.decode("utf-8", errors="replace")
    return str(v)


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
        if fmt is None or _text(fmt) != FORMAT_NAME:
            raise RecordingError(f"{self.path}: not an orbitrig recording (root attribute "
                                 f"'format' is {_text(fmt) if fmt is not None else 'missing'}, "
                                 f"expected '{FORMAT_NAME}')")
        ver = _text(self._attr("format_version"))
        try:
            major, minor = (int(x) for x in ver.split("."))
        except ValueError:
            raise self._err(f"root attribute 'format_version' is '{ver}'") from None
        if major != FORMAT_VERSION[0]:
            raise RecordingError(f"{self.path}: recording format {ver} is not readable by this "
                                 f"orbitrig (reads {FORMAT_VERSION[0]}.x): use a matching orbitrig")
        self.format_version = ver
        text = _text(self._attr("rig"))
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
        self.source = _text(self._attr("source"))
        self._ds("raw/words", np.uint64)
        self._ds("events", EVENT_DTYPE)
        for s in self.rig.sensors:
            for k, dt in (("tick", np.int64), ("level", np.uint8), ("seq", np.uint16)):
                self._ds(f"edges/{s.name}/{k}", dt)
        for p in self.rig.probes:
            for k, dt in (("tick", np.int64), ("code", np.int16)):
                self._ds(f"analog/{p.name}/{k}", dt)

    # -- metadata ---------------------------------------------------------------------------
    @property
    def attrs(self) -> dict[str, Any]:
        """All root attributes (numpy scalars turned into Python values)."""
        out = {}
        for k, v in self._f.attrs.items():
            out[k] = v.item() if isinstance(v, np.generic) else _text(v) if isinstance(v, bytes) \
                else v
        return out

    @property
    def complete(self) -> bool:
        """True when the acquisition closed the file cleanly."""
        return bool(self._f.attrs.get("complete", False))

    @property
    def stop_reason(self) -> str | None:
        """Why the acquisition stopped (None for a file left by a crash)."""
        v = self._f.attrs.get("stop_reason")
        return None if v is None else _text(v)

    @property
    def start_time(self) -> str:
        """Arm time, ISO 8601 UTC."""
        return _text(self._f.attrs.get("start_time", ""))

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

    # -- data -------------------------------------------------------------------------------
    @property
    def n_words(self) -> int:
        """Number of raw words."""
        return int(self._f["raw/words"].shape[0])

    def words(self, start: int = 0, stop: int | None = None) -> np.ndarray:
        """Raw DMA words ``[start, stop)`` (uint64)."""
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
        """Decoded samples of one probe: tick (int64) and code (int16)."""
        self._known(probe, self.probes, "probe")
        return W.Samples(*self._group(f"analog/{probe}", ("tick", "code")))

    def n_analog(self, probe: str) -> int:
        """Number of samples of one probe."""
        self._known(probe, self.probes, "probe")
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
        sel = np.isin(ev["kind"], _GAP_KINDS)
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
            return json.loads(_text(self._f["truth"].attrs.get("attrs_json", "{}")))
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
        for p in self.probes:
            k = self.n_analog(p)
            if k:
                best = max(best, int(self._f[f"analog/{p}/tick"][k - 1]))
        return best

    @property
    def duration_s(self) -> float:
        """Captured span: (last timestamp − start tick) / clock (s)."""
        return (self.last_tick() - self.start_tick) / self.clock_hz

    def seconds(self, tick: np.ndarray) -> np.ndarray:
        """Seconds since arm of capture-clock ticks."""
        return (np.asarray(tick, np.int64) - self.start_tick) / self.clock_hz

    def verify(self, chunk_words: int = 1 << 20) -> list[str]:
        """Check the decoded views against the raw words (re-decoded in chunks, bounded memory)
        and the completion checksum. Returns the list of problems (empty: consistent)."""
        problems: list[str] = []
        dec = W.StreamDecoder()
        sha = hashlib.sha256()
        ch_sensor = {s.channel: s.name for s in self.rig.sensors}
        ch_probe = {p.channel: p.name for p in self.rig.probes}
        pos_e = {s: 0 for s in self.sensors}
        pos_a = {p: 0 for p in self.probes}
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
        if want is not None and _text(want) != sha.hexdigest():
            problems.append("/raw/words: SHA-256 differs from the one recorded at close")
        return problems

    def summary(self) -> dict[str, Any]:
        """The figures ``orbitrig info --json`` prints."""
        ev = self.events
        kinds, counts = np.unique(ev["kind"], return_counts=True)
        by_kind = {_text(k): int(c) for k, c in zip(kinds, counts)}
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
            "analog": {p: self.n_analog(p) for p in self.probes},
            "overflow_events": int(ovf.size),
            "dropped_events": int(ovf["count"].sum()),
            "events": by_kind,
            "gaps": int(len(self.gaps())),
            "drive_samples": int(self._f["drive"].shape[0]) if "drive" in self._f else 0,
            "has_truth": self.has_truth,
            "fault_order": self._truth_attrs().get("fault_order"),
        }


def _guarded(fn: Any) -> Any:
    """Turn low-level h5py failures (a damaged chunk, a missing object) into one-line errors."""
    import functools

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

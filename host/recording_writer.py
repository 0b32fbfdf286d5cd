"""Writing a recording during acquisition, crash-safe.

Every object of the layout (:mod:`orbitrig.host.recording_format`) is created before streaming
starts and the file is then switched to HDF5 SWMR (single-writer/multiple-reader) mode, so each
flush leaves a file that is consistent on disk: a crash or ``kill -9`` loses at most what came
after the last flush, and a running recording can be inspected (``orbitrig info``) while it
grows. A full disk (or file-size limit) is seen before the flush that would hit it: from then on
only events are written, so the file stays readable and can still be marked. A clean close
reopens the file once to add the final attributes (``complete``, ``stop_reason``,
``raw_sha256``).
"""

from __future__ import annotations

import errno
import hashlib
import json
import os
import resource
import threading
import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from orbitrig.common import version
from orbitrig.fpga.rig import Rig
from orbitrig.host.errors import RecordingError
from orbitrig.host.recording_format import (COLUMN_CHUNK, CONFIG_RECORD_DTYPE, DRIVE_DTYPE,
                                            EVENT_DTYPE, EVENT_KINDS, FORMAT_NAME, FORMAT_VERSION,
                                            RAW_CHUNK_WORDS, attr_value, event_row, h5_attr_value,
                                            iso_time, json_attr, json_default)


def _now() -> float:
    return time.time()


def _reopen(path: Path, wait_s: float = 10.0) -> h5py.File:
    """The closed recording opened for writing its final attributes. A reader that has it open
    at that moment (``orbitrig trend --follow``, the browser view, ``orbitrig info``) holds
    the file lock for a short read: retried for ``wait_s``."""
    t_end = time.monotonic() + wait_s
    while True:
        try:
            return h5py.File(path, "r+")
        except OSError as exc:
            locked = "unable to lock file" in str(exc) or getattr(exc, "errno", None) in (
                errno.EAGAIN, errno.EACCES)
            if not locked or time.monotonic() > t_end:
                raise
            time.sleep(0.05)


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


class _NoWords(_Column):
    """The place of ``/raw/words`` in a recording made without it (an imported one)."""

    def __init__(self, path: Path) -> None:  # noqa: D107 - no dataset behind it
        self.path = path
        self.parts, self.pending, self.written = [], 0, 0

    def add(self, arr: np.ndarray) -> None:
        if arr.size:
            raise RecordingError(f"{self.path}: this recording has no /raw/words (it was made "
                                 "from decoded data)")

    def write(self) -> None:
        pass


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
                 flush_words: int = 1 << 20, raw_words: bool = True) -> None:
        self.path = Path(path)
        self.rig = rig
        self.start_tick = int(start_tick)
        self.clock_hz = float(clock_hz)
        self.flush_words = int(flush_words)
        self.raw_words = bool(raw_words)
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
            "orbitrig_version": version(),
            "rig": rig.text,
            "rig_source": rig.source,
            "source": source,
            "start_time": iso_time(t),
            "start_time_unix": t,
            "start_tick": np.int64(self.start_tick),
            "clock_hz": self.clock_hz,
            "emulated": truth is not None,
        }
        for key, val in firmware.items():
            root[f"firmware_{key}"] = val
        root.update(attrs)
        for key, val in root.items():
            f.attrs[key] = attr_value(val)
        if self.raw_words:
            raw = f.create_group("raw")
            self.words = self._dataset(raw, "words", np.uint64, RAW_CHUNK_WORDS, compression)
            raw["words"].attrs["meaning"] = "64-bit capture words exactly as read from the DMA FIFO"
        else:       # an imported recording: the decoded views are all there is
            self.words = _NoWords(self.path)
        self.edges: dict[str, tuple[_Column, _Column, _Column]] = {}
        g = f.create_group("edges")
        for s in rig.sensors:
            sg = g.create_group(s.name)
            sg.attrs.update({"channel": s.channel, "angle_deg": s.angle_deg,
                             "interpolation": s.interpolation,
                             "edges_per_rev": rig.edges_per_rev(s)})
            self.edges[s.name] = (self._dataset(sg, "tick", np.int64, COLUMN_CHUNK, compression),
                                  self._dataset(sg, "level", np.uint8, COLUMN_CHUNK, compression),
                                  self._dataset(sg, "seq", np.uint16, COLUMN_CHUNK, compression))
        self.analog: dict[str, tuple[_Column, _Column]] = {}
        g = f.create_group("analog")
        groups: list[tuple[str, dict[str, object]]] = [
            (p.name, {"channel": p.channel, "angle_deg": p.angle_deg,
                      "volts_per_code": p.volts_per_code, "metres_per_volt": p.metres_per_volt})
            for p in rig.probes]
        groups += [(a.name, {"channel": a.channel, "axis_deg": a.axis_deg, "kind": "accelerometer",
                             "volts_per_code": a.volts_per_code, "volts_per_g": a.volts_per_g})
                   for a in rig.accelerometers]
        for name, attrs in groups:
            pg = g.create_group(name)
            pg.attrs.update(attrs)
            self.analog[name] = (self._dataset(pg, "tick", np.int64, COLUMN_CHUNK, compression),
                                 self._dataset(pg, "code", np.int16, COLUMN_CHUNK, compression))
        self.events = self._dataset(f, "events", EVENT_DTYPE, 256, None)
        f["events"].attrs["kinds"] = json_attr(EVENT_KINDS)
        self.drive = self._dataset(f, "drive", DRIVE_DTYPE, 1024, None)
        f["drive"].attrs.update({"t": "s since the recording started (host clock)",
                                 "wall_time": "s since 1970 (UTC)", "setpoint": "rad/s",
                                 "speed": "rad/s", "torque": "N m",
                                 "status": "drive status word "
                                            "(see docs/reference/recording-format.md)"})
        self.config: dict[str, tuple[_Column, _Column, _Column]] = {}
        g = f.create_group("sensor_config")
        for s in rig.sensors:
            cg = g.create_group(s.name)
            self.config[s.name] = (self._dataset(cg, "registers", np.uint8, 256, None),
                                   self._dataset(cg, "info", np.uint8, 1024, None),
                                   self._dataset(cg, "records", CONFIG_RECORD_DTYPE, 16, None))
        self.truth: dict[str, _Column] | None = None
        if truth is not None:
            tg = f.create_group("truth")
            tattrs = dict(truth.attrs())
            for key, val in tattrs.items():
                v = h5_attr_value(val)
                if v is not None:
                    tg.attrs[key] = v
            tg.attrs["attrs_json"] = json_attr(tattrs)
            # a board's truth may give more columns on the same time axis (the defect's size)
            extra = dict(truth.columns()) if hasattr(truth, "columns") else {}
            tg.attrs.update({"t": "s since arm", "theta0": "rad", "x": "m", "y": "m", **extra})
            self.truth = {k: self._dataset(tg, k, np.float64, COLUMN_CHUNK, compression)
                          for k in ("t", "theta0", "x", "y", *extra)}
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
        """Ground-truth samples (``t``, ``theta0``, ``x``, ``y``: s, rad, m, m) of an emulated
        run."""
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
        text = json.dumps(dict(info or {}), sort_keys=True, default=json_default).encode()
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
        cols = [self.words, self.drive] if self.raw_words else [self.drive]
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
            rec = np.zeros(1, CONFIG_RECORD_DTYPE)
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
        attrs = {"complete": True, "stop_reason": stop_reason, "stop_time": iso_time(t),
                 "stop_time_unix": t, "words": np.int64(self.words.written),
                 "raw_sha256": self._sha.hexdigest(),
                 "unwritten_words": np.int64(self.unwritten_words)}
        attrs.update(final or {})
        try:
            with _reopen(self.path) as f:
                for key, val in attrs.items():
                    f.attrs[key] = attr_value(val)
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

"""The recording's format: its name and version, the dtypes of its tables, the event kinds,
the chunk sizes, and how values become HDF5 attributes.

The layout and its rules are the reference in ``docs/reference/recording-format.md``. In short:
``/raw/words`` holds the DMA words exactly as read (the source of truth), ``/edges/<sensor>`` and
``/analog/<probe>`` the decoded views, ``/events`` everything that went wrong or was marked
(:data:`EVENT_DTYPE`, kinds in :data:`EVENT_KINDS`), ``/drive`` the rig drive's telemetry
(:data:`DRIVE_DTYPE`), ``/sensor_config/<sensor>`` the iC-MQ configuration read back at start
(:data:`CONFIG_RECORD_DTYPE` indexes its bytes), ``/truth`` the emulator's ground truth. The
writer is :mod:`orbitrig.host.recording_writer`, the reader :mod:`orbitrig.host.recording`.
"""

from __future__ import annotations

import datetime as _dt
import json
import time
from typing import Any

import numpy as np

from orbitrig.host.errors import RecordingError

FORMAT_NAME = "orbitrig-recording"
FORMAT_VERSION = (1, 0)

EVENT_DTYPE = np.dtype([
    ("kind", "S24"), ("channel", "<i2"), ("pos", "<i8"), ("tick_start", "<i8"),
    ("tick_end", "<i8"), ("count", "<i8"), ("wall_time", "<f8"), ("message", "S200")])
DRIVE_DTYPE = np.dtype([
    ("t", "<f8"), ("wall_time", "<f8"), ("setpoint", "<f8"), ("speed", "<f8"),
    ("torque", "<f8"), ("status", "<u4")])
#: one row of ``/sensor_config/<sensor>/records``: where a stored configuration's register and
#: info bytes lie in that group's ``registers`` and ``info`` datasets
CONFIG_RECORD_DTYPE = np.dtype([("reg_offset", "<i8"), ("reg_length", "<i8"),
                                ("info_offset", "<i8"), ("info_length", "<i8"),
                                ("wall_time", "<f8")])

#: Event kinds and what they mean (``docs/reference/recording-format.md`` has the full table).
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

#: stream-derived event kinds whose tick ranges are holes in a channel's edge sequence
GAP_KINDS = (b"overflow", b"missing_edges", b"edge_gap")
#: HDF5 chunk lengths (rows): /raw/words (512 KiB), the decoded views and /truth
RAW_CHUNK_WORDS = 1 << 16
COLUMN_CHUNK = 1 << 15
MESSAGE_BYTES = EVENT_DTYPE["message"].itemsize


# -- attribute encoding ----------------------------------------------------------------------
def iso_time(t: float) -> str:
    """UNIX seconds as ISO 8601 UTC with milliseconds (the ``start_time``/``stop_time`` form)."""
    return _dt.datetime.fromtimestamp(t, _dt.UTC).isoformat(timespec="milliseconds")


def clip_utf8(text: str, n: int) -> bytes:
    """``text`` as UTF-8 in at most ``n`` bytes, cut at a character boundary."""
    b = text.encode("utf-8")
    if len(b) <= n:
        return b
    return b[:n].decode("utf-8", errors="ignore").encode("utf-8")


def json_attr(value: Any) -> str:
    """A value as the JSON text of an attribute h5py cannot hold natively (keys sorted)."""
    return json.dumps(value, sort_keys=True, default=json_default)


def json_default(obj: Any) -> Any:
    """``json.dumps`` fallback: numpy arrays and scalars as Python values, anything else as text."""
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, np.generic):
        return obj.item()
    return str(obj)


def h5_attr_value(value: Any) -> Any | None:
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


def attr_value(value: Any) -> Any:
    """What an attribute stores for ``value``: itself where h5py can hold it, else JSON text."""
    v = h5_attr_value(value)
    return v if v is not None else json_attr(value)


def attr_text(v: Any) -> str:
    """A stored text attribute (bytes or str) as str."""
    if isinstance(v, bytes):
        return v.decode("utf-8", errors="replace")
    return str(v)


# -- events ----------------------------------------------------------------------------------
def make_events(n: int) -> np.ndarray:
    """An empty block of ``n`` event rows with the neutral values (channel/pos/ticks −1)."""
    ev = np.zeros(n, EVENT_DTYPE)
    for k in ("channel", "pos", "tick_start", "tick_end"):
        ev[k] = -1
    return ev


def event_row(kind: str, *, channel: int = -1, pos: int = -1, tick_start: int = -1,
              tick_end: int = -1, count: int = 0, message: str = "",
              wall_time: float | None = None) -> np.ndarray:
    """One event as a 1-row array of :data:`EVENT_DTYPE` (ticks in capture-clock ticks,
    ``wall_time`` UNIX s, default now)."""
    if kind not in EVENT_KINDS:
        raise RecordingError(f"event kind '{kind}' is unknown (known: {', '.join(EVENT_KINDS)})")
    ev = make_events(1)
    ev[0] = (kind.encode(), channel, pos, tick_start, tick_end, count,
             time.time() if wall_time is None else wall_time, clip_utf8(message, MESSAGE_BYTES))
    return ev

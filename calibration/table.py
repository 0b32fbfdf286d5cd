"""The calibration table: a versioned JSON file of per-sensor edge corrections.

Format ``orbitrig-calibration``, version 1 (docs/reference/calibration-table.md)::

    {"format": "orbitrig-calibration", "version": 1,
     "created": "2025-01-01T00:00:00Z", "orbitrig_version": "0.1.0",
     "encoder": {"serial": "...", "pole_pairs": 48},
     "method": "joint", "direction": 1, "origin": "<how edge 0 was fixed>",
     "speed_rpm": {"min": 495.1, "max": 504.9},
     "source": {"file": "rec.h5", "sha256": "<64 hex>", "duration_s": 10.0, "revolutions": 81},
     "sensors": {"s0": {"channel": 0, "angle_deg": 0.0, "edges_per_rev": 768, "level0": 1,
                        "measured_angle_deg": 0.0, "residual_rms_rad": 1.2e-6,
                        "uncertainty_rms_rad": 2.1e-7, "crlb_rms_rad": 1.9e-7,
                        "corrections_rad": [...], "uncertainty_rad": [...]}, ...},
     "figures": {...}}

``corrections_rad[j]``: true angle of table edge j minus its nominal angle 2πj/N (mean and
once-per-revolution component zero); ``uncertainty_rad[j]``: its standard uncertainty;
``level0``: level of channel A after table edge 0 in forward rotation (null if unknown).

Loading never evaluates anything: it is ``json.loads`` (NaN and Infinity refused) followed by
checks of every key; an error names the file and the key. :func:`check_rig` refuses a table
for another encoder (serial, pole pairs, edges per revolution, sensor names).
"""

from __future__ import annotations

import json
import math
import os
import re
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any, Literal, overload

import numpy as np

from orbitrig.calibration.errors import TableError, TableMismatchError
from orbitrig.fpga.rig import Rig

FORMAT = "orbitrig-calibration"
VERSION = 1
METHODS = ("single", "joint")
#: a table's corrections must average to zero within this (rad)
MEAN_TOLERANCE = 1e-6
_HEX64 = re.compile(r"^[0-9a-f]{64}$")


@dataclass(frozen=True)
class SensorTable:
    """Corrections of one sensor (rad per table edge) and what goes with them."""

    name: str
    channel: int
    angle_deg: float
    edges_per_rev: int
    corrections: np.ndarray
    uncertainty: np.ndarray
    level0: int | None = None
    measured_angle_deg: float | None = None
    residual_rms_rad: float | None = None
    #: Cramér–Rao bound of the per-edge error (RMS, rad; :mod:`orbitrig.calibration.bound`)
    crlb_rms_rad: float | None = None

    @property
    def uncertainty_rms_rad(self) -> float:
        """RMS over the edges of the corrections' standard uncertainty (rad)."""
        return float(np.sqrt(np.mean(np.asarray(self.uncertainty) ** 2)))


@dataclass(frozen=True)
class CalibrationTable:
    """A calibration table: the encoder it belongs to, how it was made, per-sensor corrections."""

    encoder_serial: str
    pole_pairs: int
    method: str
    sensors: dict[str, SensorTable]
    direction: int = 1
    origin: str = ""
    speed_rpm: tuple[float, float] = (0.0, 0.0)
    source_file: str = ""
    source_sha256: str = ""
    duration_s: float = 0.0
    revolutions: int = 0
    created: str = ""
    orbitrig_version: str = ""
    #: the estimate's statistics (:attr:`orbitrig.calibration.signature.SignatureEstimate.stats`
    #: without the edge bookkeeping); the file keeps them under ``"figures"``
    stats: dict[str, Any] = field(default_factory=dict)
    path: str = ""

    def sensor(self, name: str) -> SensorTable:
        """The table of one sensor; :class:`TableMismatchError` naming the file if absent."""
        try:
            return self.sensors[name]
        except KeyError:
            raise TableMismatchError(
                f"{self.path or '<table>'}: no sensor '{name}' in the calibration table (has: "
                f"{', '.join(self.sensors)}); calibrate with a recording of this sensor") from None

    # -- writing -----------------------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        """The JSON document (plain Python types)."""
        sensors = {}
        for name, s in self.sensors.items():
            sensors[name] = {
                "channel": int(s.channel), "angle_deg": float(s.angle_deg),
                "edges_per_rev": int(s.edges_per_rev),
                "level0": None if s.level0 is None else int(s.level0),
                "measured_angle_deg": (None if s.measured_angle_deg is None
                                       else float(s.measured_angle_deg)),
                "residual_rms_rad": (None if s.residual_rms_rad is None
                                     else float(s.residual_rms_rad)),
                "uncertainty_rms_rad": s.uncertainty_rms_rad,
                "crlb_rms_rad": None if s.crlb_rms_rad is None else float(s.crlb_rms_rad),
                "corrections_rad": [float(x) for x in s.corrections],
                "uncertainty_rad": [float(x) for x in s.uncertainty],
            }
        return {
            "format": FORMAT, "version": VERSION,
            "created": self.created or utc_now(), "orbitrig_version": self.orbitrig_version,
            "encoder": {"serial": self.encoder_serial, "pole_pairs": int(self.pole_pairs)},
            "method": self.method, "direction": int(self.direction), "origin": self.origin,
            "speed_rpm": {"min": float(self.speed_rpm[0]), "max": float(self.speed_rpm[1])},
            "source": {"file": self.source_file, "sha256": self.source_sha256,
                       "duration_s": float(self.duration_s), "revolutions": int(self.revolutions)},
            "sensors": sensors,
            "figures": _plain(self.stats),
        }

    def save(self, path: str | Path) -> Path:
        """Write the table as JSON (atomically: a temporary file renamed into place)."""
        p = Path(path)
        text = json.dumps(self.to_dict(), indent=1, allow_nan=False) + "\n"
        tmp = p.with_name(p.name + ".tmp")
        try:
            tmp.write_text(text, encoding="utf-8")
            os.replace(tmp, p)
        except OSError as exc:
            raise TableError(f"{p}: cannot write the calibration table ({exc.strerror})") from None
        return p


def utc_now() -> str:
    """Current UTC time, ISO 8601 with a Z."""
    return datetime.now(UTC).replace(microsecond=0).isoformat().replace("+00:00", "Z")


def _plain(obj: Any) -> Any:
    if isinstance(obj, dict):
        return {str(k): _plain(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_plain(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return _plain(obj.tolist())
    if isinstance(obj, (np.floating, float)):
        v = float(obj)
        return v if math.isfinite(v) else None
    if isinstance(obj, np.generic):
        return obj.item()
    return obj


# --- reading ----------------------------------------------------------------------------------
def _refuse_constant(name: str) -> None:
    raise ValueError(f"{name} is not a number a calibration table may hold")


class _Doc:
    """Typed access to a JSON object with errors that name the file and the key path."""

    def __init__(self, path: str, obj: Any, where: str = "") -> None:
        self.path = path
        self.obj = obj
        self.where = where

    def err(self, key: str, what: str) -> TableError:
        """The error for ``key`` of this object: the file, the key path and ``what``."""
        k = f"{self.where}.{key}" if self.where else key
        return TableError(f"{self.path}: key '{k}' {what}")

    def get(self, key: str, types: tuple[type, ...], required: bool = True,
            default: Any = None) -> Any:
        """The value of ``key``, one of ``types`` (bool is never taken for int); ``default``
        when absent and not ``required``."""
        if key not in self.obj:
            if required:
                raise self.err(key, "is missing (write the table with orbitrig calibrate)")
            return default
        v = self.obj[key]
        if v is None and not required:
            return None
        if isinstance(v, bool) and bool not in types:
            raise self.err(key, f"must be {_names(types)}, got true/false")
        if not isinstance(v, types):
            raise self.err(key, f"must be {_names(types)}, got {type(v).__name__}")
        return v

    def sub(self, key: str) -> _Doc:
        """The JSON object under ``key``."""
        v = self.get(key, (dict,))
        return _Doc(self.path, v, f"{self.where}.{key}" if self.where else key)

    @overload
    def number(self, key: str, required: Literal[True] = True, default: float | None = None,
               minimum: float | None = None) -> float: ...

    @overload
    def number(self, key: str, required: bool, default: float | None = None,
               minimum: float | None = None) -> float | None: ...

    def number(self, key: str, required: bool = True, default: float | None = None,
               minimum: float | None = None) -> float | None:
        """A finite number (≥ ``minimum`` when given); None only where not ``required``."""
        v = self.get(key, (int, float), required, default)
        if v is None:
            return None
        v = float(v)
        if not math.isfinite(v):
            raise self.err(key, "must be a finite number")
        if minimum is not None and v < minimum:
            raise self.err(key, f"must be >= {minimum}, got {v}")
        return v

    def array(self, key: str, n: int, nonneg: bool = False) -> np.ndarray:
        """A list of ``n`` finite numbers as float64 (≥ 0 each when ``nonneg``)."""
        v = self.get(key, (list,))
        if len(v) != n:
            raise self.err(key, f"has {len(v)} values, edges_per_rev says {n}")
        if not all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in v):
            raise self.err(key, "must hold numbers only")
        a = np.asarray(v, dtype=np.float64)
        if not np.all(np.isfinite(a)):
            raise self.err(key, "must hold finite numbers only")
        if nonneg and np.any(a < 0):
            raise self.err(key, "must hold values >= 0 (standard uncertainties)")
        return a


def _names(types: tuple[type, ...]) -> str:
    n = {int: "an integer", float: "a number", str: "a string", dict: "an object",
         list: "a list", bool: "true/false"}
    return " or ".join(n.get(t, t.__name__) for t in types)


def parse(text: str, path: str = "<table>") -> CalibrationTable:
    """Validate the text of a calibration file; :class:`TableError` names ``path`` and the key."""
    try:
        obj = json.loads(text, parse_constant=_refuse_constant)
    except ValueError as exc:
        raise TableError(f"{path}: not a calibration table (JSON error: {exc})") from None
    if not isinstance(obj, dict):
        raise TableError(f"{path}: not a calibration table (the top level must be a JSON object)")
    d = _Doc(path, obj)
    fmt = d.get("format", (str,))
    if fmt != FORMAT:
        raise d.err("format", f"is '{fmt}', expected '{FORMAT}': not an orbitrig calibration table")
    version = d.get("version", (int,))
    if version > VERSION:
        raise d.err("version", f"is {version}: written by a newer orbitrig (this one reads "
                                f"version {VERSION}); update orbitrig")
    if version < 1:
        raise d.err("version", f"must be >= 1, got {version}")
    enc = d.sub("encoder")
    serial = enc.get("serial", (str,))
    pole_pairs = enc.get("pole_pairs", (int,))
    if pole_pairs < 1:
        raise enc.err("pole_pairs", f"must be >= 1, got {pole_pairs}")
    method = d.get("method", (str,))
    if method not in METHODS:
        raise d.err("method", f"is '{method}', expected one of {', '.join(METHODS)}")
    direction = d.get("direction", (int,), required=False, default=1)
    if direction not in (1, -1):
        raise d.err("direction", f"must be 1 or -1, got {direction}")
    created = d.get("created", (str,))
    try:
        datetime.fromisoformat(created.replace("Z", "+00:00"))
    except ValueError:
        raise d.err("created", f"is '{created}', not an ISO 8601 date") from None
    sp = d.sub("speed_rpm")
    lo, hi = sp.number("min", minimum=0.0), sp.number("max", minimum=0.0)
    if lo > hi:
        raise sp.err("min", f"({lo}) is above max ({hi})")
    src = d.sub("source")
    sha = src.get("sha256", (str,))
    if sha and not _HEX64.match(sha):
        raise src.err("sha256", "must be 64 lower-case hex digits (SHA-256 of the recording)")
    sens = d.sub("sensors")
    if not sens.obj:
        raise sens.err("", "holds no sensor")
    sensors = {}
    for name in sens.obj:
        s = sens.sub(name)
        n = s.get("edges_per_rev", (int,))
        if n < 8:
            raise s.err("edges_per_rev", f"must be >= 8, got {n}")
        corr = s.array("corrections_rad", n)
        if abs(float(corr.mean())) > MEAN_TOLERANCE:
            raise s.err("corrections_rad", f"must average to zero (mean {corr.mean():.3g} rad): "
                                           "the mean of a signature is not observable")
        unc = s.array("uncertainty_rad", n, nonneg=True)
        level0 = s.get("level0", (int,), required=False)
        if level0 not in (None, 0, 1):
            raise s.err("level0", f"must be 0, 1 or null, got {level0}")
        sensors[name] = SensorTable(
            name=name, channel=s.get("channel", (int,)), angle_deg=s.number("angle_deg"),
            edges_per_rev=n, corrections=corr, uncertainty=unc, level0=level0,
            measured_angle_deg=s.number("measured_angle_deg", required=False),
            residual_rms_rad=s.number("residual_rms_rad", required=False),
            crlb_rms_rad=s.number("crlb_rms_rad", required=False, minimum=0.0))
    stats = d.get("figures", (dict,), required=False, default={}) or {}
    return CalibrationTable(
        encoder_serial=serial, pole_pairs=pole_pairs, method=method, sensors=sensors,
        direction=direction, origin=d.get("origin", (str,), required=False, default="") or "",
        speed_rpm=(lo, hi), source_file=src.get("file", (str,), required=False, default="") or "",
        source_sha256=sha, duration_s=src.number("duration_s", required=False, default=0.0) or 0.0,
        revolutions=int(src.number("revolutions", required=False, default=0) or 0),
        created=created,
        orbitrig_version=d.get("orbitrig_version", (str,), required=False, default="") or "",
        stats=stats, path=path)


def load(path: str | Path, rig: Rig | None = None, sensors: list[str] | None = None,
         allow_serial_mismatch: bool = False) -> CalibrationTable:
    """Read and validate a calibration file; with ``rig`` (an :class:`orbitrig.fpga.rig.Rig`),
    also check it belongs to that rig's encoder (:func:`check_rig`, for ``sensors`` or all the
    rig's)."""
    p = Path(path)
    try:
        raw = p.read_bytes()
    except FileNotFoundError:
        raise TableError(f"{p}: no such calibration table") from None
    except IsADirectoryError:
        raise TableError(f"{p}: is a directory, not a calibration table") from None
    except OSError as exc:
        raise TableError(f"{p}: cannot read ({exc.strerror})") from None
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError:
        raise TableError(f"{p}: not a calibration table (not UTF-8 text)") from None
    table = parse(text, str(p))
    if rig is not None:
        check_rig(table, rig, sensors, allow_serial_mismatch)
    return table


def check_rig(table: CalibrationTable, rig: Rig, sensors: list[str] | None = None,
              allow_serial_mismatch: bool = False) -> None:
    """Refuse a table that does not belong to ``rig`` (an :class:`orbitrig.fpga.rig.Rig`).

    The encoder serial must agree when both are set (``allow_serial_mismatch`` overrides: a
    re-labelled ring); the pole pairs and each sensor's edges per revolution must agree (a
    table for another edge count cannot be applied: recalibrate); every sensor asked for (all
    of the rig's by default) must be in the table."""
    where = table.path or "<table>"
    rs = rig.encoder.serial
    if table.encoder_serial and rs and table.encoder_serial != rs and not allow_serial_mismatch:
        raise TableMismatchError(
            f"{where}: encoder serial '{table.encoder_serial}' is not the rig's "
            f"[encoder].serial '{rs}' ({rig.source}): this table belongs to another encoder; "
            "recalibrate, or override the serial check (allow_serial_mismatch) if the ring is the "
            "same one")
    if table.pole_pairs != rig.encoder.pole_pairs:
        raise TableMismatchError(
            f"{where}: table for {table.pole_pairs} pole pairs, the rig's [encoder].pole_pairs is "
            f"{rig.encoder.pole_pairs} ({rig.source}): recalibrate for this encoder")
    for name in (sensors if sensors is not None else [s.name for s in rig.sensors]):
        st = table.sensor(name)
        n = rig.edges_per_rev(name)
        if st.edges_per_rev != n:
            raise TableMismatchError(
                f"{where}: sensor '{name}' has {st.edges_per_rev} edges per revolution in the "
                f"table, {n} in the rig ({rig.source}: pole_pairs × interpolation × edges "
                "captured per cycle); recalibrate with this configuration")


def combine(tables: list[CalibrationTable], source_file: str = "") -> CalibrationTable:
    """The inverse-variance mean of tables of one ring made from independent recordings: per
    edge ĉ = Σ c/u² / Σ 1/u², u = (Σ 1/u²)^-½; the bound combines alike; durations and
    revolutions add, the speed range spans them all."""
    if not tables:
        raise TableError("no tables to combine")
    first = tables[0]
    for t in tables[1:]:
        if (t.encoder_serial, t.pole_pairs, set(t.sensors)) != (
                first.encoder_serial, first.pole_pairs, set(first.sensors)):
            raise TableMismatchError(f"{t.path or '<table>'}: another ring or other sensors than "
                                     f"{first.path or '<table>'}; combine tables of one ring")
    sensors = {}
    for name, s0 in first.sensors.items():
        parts = [t.sensors[name] for t in tables]
        if any(p.edges_per_rev != s0.edges_per_rev for p in parts):
            raise TableMismatchError(f"sensor '{name}': the tables have different edge counts")
        w = [1.0 / np.maximum(np.asarray(p.uncertainty) ** 2, 1e-30) for p in parts]
        wsum = np.sum(w, axis=0)
        corr = np.sum([wi * np.asarray(p.corrections) for wi, p in zip(w, parts)], axis=0) / wsum
        corr = corr - float(np.mean(corr))
        bounds = [p.crlb_rms_rad for p in parts]
        crlb = None if any(b is None or b <= 0 for b in bounds) else float(
            1.0 / math.sqrt(sum(1.0 / b ** 2 for b in bounds if b)))
        angles = [p.measured_angle_deg for p in parts]
        angle = None if any(a is None for a in angles) else float(
            np.mean([a for a in angles if a is not None]))
        res = [p.residual_rms_rad for p in parts if p.residual_rms_rad is not None]
        sensors[name] = SensorTable(
            name=name, channel=s0.channel, angle_deg=s0.angle_deg, edges_per_rev=s0.edges_per_rev,
            corrections=corr, uncertainty=np.sqrt(1.0 / wsum), level0=s0.level0,
            measured_angle_deg=angle, residual_rms_rad=float(np.mean(res)) if res else None,
            crlb_rms_rad=crlb)
    return CalibrationTable(
        encoder_serial=first.encoder_serial, pole_pairs=first.pole_pairs, method=first.method,
        sensors=sensors, direction=first.direction, origin=first.origin,
        speed_rpm=(min(t.speed_rpm[0] for t in tables), max(t.speed_rpm[1] for t in tables)),
        source_file=source_file, source_sha256="",
        duration_s=float(sum(t.duration_s for t in tables)),
        revolutions=int(sum(t.revolutions for t in tables)),
        orbitrig_version=first.orbitrig_version,
        stats={"combined_tables": len(tables),
               "sources": [t.source_file for t in tables]})

"""The calibration store: every table of a ring, with its date, rig, speeds and figures, and the
comparison of two tables of one ring.

Layout: ``DIR/<serial>/<created>-<n>.json`` (the tables, as ``orbitrig calibrate`` writes them)
and ``DIR/<serial>/history.json`` (one entry per table: file, created, rig, speeds, duration,
revolutions, per sensor the uncertainty and the bound, the verification's verdict when the
routine made it). The default folder is ``calibrations`` beside the rig file.

:func:`compare` reports, per sensor, the change of the corrections between two tables (mean and
order 1 removed: unobservable) against their combined uncertainty √(u_old² + u_new²), and the
change of the sensor's measured angle; a change beyond ``CHANGE_FACTOR`` times what the
uncertainties explain is flagged (a remounted sensor, a damaged ring).
"""

from __future__ import annotations

import json
import math
import os
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from orbitrig.calibration.spectral import remove_low_orders
from orbitrig.calibration.table import CalibrationTable
from orbitrig.calibration.table import load as load_table
from orbitrig.host.errors import OutputError, UsageError

HISTORY = "history.json"
STORE_FORMAT = "orbitrig-calibration-history"
#: a change of the corrections (RMS) beyond this many combined uncertainties (RMS) is flagged
CHANGE_FACTOR = 2.0
#: a change of a sensor's measured angle beyond this (deg) is flagged: the ring shifts between
#: the sensors are measured to a few thousandths of a degree (0.0003–0.002° on the emulator,
#: 10 s recordings), a remounted sensor moves by far more
ANGLE_TOLERANCE_DEG = 0.01
_SAFE = re.compile(r"[^A-Za-z0-9._-]+")


def default_store(rig_path: str | Path) -> Path:
    """The store beside a rig file: ``<rig folder>/calibrations``."""
    return Path(rig_path).resolve().parent / "calibrations"


def _serial_dir(store: Path, serial: str) -> Path:
    name = _SAFE.sub("_", serial).strip("._") or "no-serial"
    return store / name


def history(store: str | Path, serial: str) -> list[dict[str, Any]]:
    """The store's entries for a ring serial, oldest first (empty when there are none)."""
    p = _serial_dir(Path(store), serial) / HISTORY
    if not p.exists():
        return []
    try:
        doc = json.loads(p.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise UsageError(f"{p}: not a calibration history ({exc}); move it aside") from None
    if not isinstance(doc, dict) or doc.get("format") != STORE_FORMAT or not isinstance(
            doc.get("entries"), list):
        raise UsageError(f"{p}: not a calibration history (key 'format' must be "
                         f"'{STORE_FORMAT}' with a list 'entries'); move it aside")
    return [e for e in doc["entries"] if isinstance(e, dict)]


def latest(store: str | Path, serial: str) -> Path | None:
    """The newest table of a ring serial in the store, or None."""
    entries = history(store, serial)
    if not entries:
        return None
    p = _serial_dir(Path(store), serial) / str(entries[-1].get("file", ""))
    return p if p.is_file() else None


def store_table(store: str | Path, table: CalibrationTable, *, rig: str = "",
                speeds_rpm: list[float] | None = None,
                verification: dict[str, Any] | None = None) -> Path:
    """Copy ``table`` into the store and add its entry to the ring's history; returns the
    stored file. ``speeds_rpm``: the calibration speeds (default the table's speed range)."""
    d = _serial_dir(Path(store), table.encoder_serial)
    try:
        d.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OutputError(f"{d}: cannot create the calibration store ({exc.strerror})") from None
    entries = history(store, table.encoder_serial)
    doc = table.to_dict()
    stamp = re.sub(r"[^0-9TZ]", "", str(doc["created"]))
    name = f"{stamp}-{len(entries) + 1}.json"
    table.save(d / name) if table.created else _save_doc(d / name, doc)
    entry = {
        "file": name, "created": doc["created"], "rig": rig, "method": table.method,
        "speeds_rpm": list(speeds_rpm) if speeds_rpm else [float(x) for x in table.speed_rpm],
        "duration_s": float(table.duration_s), "revolutions": int(table.revolutions),
        "source": table.source_file,
        "sensors": {n: {"uncertainty_rms_rad": s.uncertainty_rms_rad,
                        "crlb_rms_rad": s.crlb_rms_rad,
                        "measured_angle_deg": s.measured_angle_deg}
                    for n, s in table.sensors.items()},
    }
    if verification is not None:
        entry["verification"] = verification
    entries.append(entry)
    _save_doc(d / HISTORY, {"format": STORE_FORMAT, "serial": table.encoder_serial,
                            "entries": entries})
    return d / name


def _save_doc(p: Path, doc: dict[str, Any]) -> None:
    tmp = p.with_name(p.name + ".tmp")
    try:
        tmp.write_text(json.dumps(doc, indent=1, allow_nan=False) + "\n", encoding="utf-8")
        os.replace(tmp, p)
    except OSError as exc:
        raise OutputError(f"{p}: cannot write ({exc.strerror})") from None


@dataclass(frozen=True)
class SensorChange:
    """How one sensor's table changed (rad, deg)."""

    name: str
    change_rms_rad: float
    combined_uncertainty_rms_rad: float
    ratio: float
    angle_change_deg: float | None
    flagged: bool
    reason: str = ""


@dataclass(frozen=True)
class Comparison:
    """Two tables of one ring compared sensor by sensor."""

    old: str
    new: str
    sensors: dict[str, SensorChange] = field(default_factory=dict)

    @property
    def flagged(self) -> list[str]:
        """The sensors whose change the uncertainties do not explain."""
        return [n for n, s in self.sensors.items() if s.flagged]

    def to_dict(self) -> dict[str, Any]:
        """Plain form for JSON output."""
        return {"old": self.old, "new": self.new, "flagged": self.flagged,
                "change_factor": CHANGE_FACTOR, "angle_tolerance_deg": ANGLE_TOLERANCE_DEG,
                "sensors": {n: dict(s.__dict__) for n, s in self.sensors.items()}}


def compare(old: CalibrationTable | str | Path, new: CalibrationTable | str | Path
            ) -> Comparison:
    """Per sensor, the change from ``old`` to ``new`` against the combined uncertainty (see the
    module docstring). Refuses tables of different rings or edge counts."""
    a = old if isinstance(old, CalibrationTable) else load_table(old)
    b = new if isinstance(new, CalibrationTable) else load_table(new)
    an, bn = a.path or "<old>", b.path or "<new>"
    if a.encoder_serial != b.encoder_serial or a.pole_pairs != b.pole_pairs:
        raise UsageError(f"{an} (ring {a.encoder_serial or '-'}, {a.pole_pairs} pole pairs) and "
                         f"{bn} (ring {b.encoder_serial or '-'}, {b.pole_pairs} pole pairs) are "
                         "tables of different rings; compare two tables of one ring")
    out = {}
    for name, sb in b.sensors.items():
        if name not in a.sensors:
            continue
        sa = a.sensors[name]
        if sa.edges_per_rev != sb.edges_per_rev:
            raise UsageError(f"{bn}: sensor '{name}' has {sb.edges_per_rev} edges per revolution, "
                             f"{an} {sa.edges_per_rev}; compare tables of one configuration")
        # the direction of table edges is the ring's (edge 0 = the ring's origin feature)
        d = remove_low_orders(np.asarray(sb.corrections) - np.asarray(sa.corrections))
        change = float(np.sqrt(np.mean(d ** 2)))
        comb = math.hypot(sa.uncertainty_rms_rad, sb.uncertainty_rms_rad)
        ratio = change / comb if comb > 0 else math.inf
        dang = None
        if sa.measured_angle_deg is not None and sb.measured_angle_deg is not None:
            dang = float((sb.measured_angle_deg - sa.measured_angle_deg + 180.0) % 360.0 - 180.0)
        reasons = []
        if ratio > CHANGE_FACTOR:
            reasons.append(f"corrections changed by {change * 1e6:.2f} µrad RMS, "
                           f"{ratio:.1f}x the combined uncertainty {comb * 1e6:.2f} µrad")
        if dang is not None and abs(dang) > ANGLE_TOLERANCE_DEG:
            reasons.append(f"measured angle moved by {dang:+.4f}° (tolerance "
                           f"{ANGLE_TOLERANCE_DEG}°)")
        out[name] = SensorChange(name, change, comb, ratio, dang, bool(reasons),
                                 "; ".join(reasons))
    return Comparison(an, bn, out)

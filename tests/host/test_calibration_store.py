"""The calibration store and the comparison of two tables of one ring."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from orbitrig.calibration.table import CalibrationTable, SensorTable, combine
from orbitrig.host.calibration_store import (
    compare,
    default_store,
    history,
    latest,
    store_table,
)
from orbitrig.host.errors import UsageError

N = 96


def table(seed: int, *, shift: float = 0.0, change: float = 0.0, unc: float = 1e-7,
          serial: str = "R-1") -> CalibrationTable:
    rng = np.random.default_rng(seed)
    ring = np.sin(2 * np.pi * 5 * np.arange(N) / N) * 3e-4
    sensors = {}
    for k, name in enumerate(("a", "b", "c")):
        c = ring + rng.normal(0, unc, N)
        if name == "b":
            c = c + change * np.cos(2 * np.pi * 7 * np.arange(N) / N)
        c -= c.mean()
        sensors[name] = SensorTable(name, k, 120.0 * k, N, c, np.full(N, unc),
                                    measured_angle_deg=120.0 * k + (shift if name == "b" else 0),
                                    crlb_rms_rad=0.9 * unc)
    return CalibrationTable(serial, 12, "joint", sensors, speed_rpm=(499.0, 501.0),
                            duration_s=10.0, revolutions=83, created="2026-01-01T00:00:00Z")


def test_two_tables_within_their_uncertainty_are_not_flagged() -> None:
    c = compare(table(1), table(2))
    assert c.flagged == []
    assert all(0.5 < s.ratio < 1.5 for s in c.sensors.values())


def test_a_changed_or_moved_sensor_is_flagged() -> None:
    c = compare(table(1), table(2, change=1e-6))
    assert c.flagged == ["b"] and "corrections changed" in c.sensors["b"].reason
    c = compare(table(1), table(2, shift=0.05))
    assert c.flagged == ["b"] and "measured angle moved by +0.0500" in c.sensors["b"].reason


def test_tables_of_other_rings_are_refused() -> None:
    with pytest.raises(UsageError, match="different rings"):
        compare(table(1), table(2, serial="R-2"))


def test_the_store_keeps_every_table_with_its_figures(tmp_path: Path) -> None:
    assert default_store(tmp_path / "rig.toml") == tmp_path.resolve() / "calibrations"
    assert history(tmp_path, "R-1") == [] and latest(tmp_path, "R-1") is None
    p1 = store_table(tmp_path, table(1), rig="rig.toml", speeds_rpm=[500.0])
    p2 = store_table(tmp_path, table(2), rig="rig.toml", speeds_rpm=[300.0, 600.0],
                     verification={"300": {"passed": True}})
    h = history(tmp_path, "R-1")
    assert [e["file"] for e in h] == [p1.name, p2.name] and p1 != p2
    assert h[1]["speeds_rpm"] == [300.0, 600.0] and h[1]["verification"]["300"]["passed"]
    assert h[0]["sensors"]["a"]["crlb_rms_rad"] == pytest.approx(0.9e-7)
    assert latest(tmp_path, "R-1") == p2
    assert json.loads(p2.read_text())["encoder"]["serial"] == "R-1"


def test_a_damaged_history_is_named(tmp_path: Path) -> None:
    (tmp_path / "R-1").mkdir()
    (tmp_path / "R-1" / "history.json").write_text("[1, 2]")
    with pytest.raises(UsageError, match="history.json: not a calibration history"):
        history(tmp_path, "R-1")


def test_combined_tables_weigh_by_uncertainty() -> None:
    a, b = table(1, unc=1e-7), table(2, unc=2e-7)
    c = combine([a, b])
    u = c.sensors["a"].uncertainty
    assert u == pytest.approx(np.full(N, 1 / np.sqrt(1 / 1e-14 + 1 / 4e-14)))
    w = np.array([1 / 1e-14, 1 / 4e-14])
    want = (w[0] * a.sensors["a"].corrections + w[1] * b.sensors["a"].corrections) / w.sum()
    assert c.sensors["a"].corrections == pytest.approx(want - want.mean(), abs=1e-12)
    assert c.revolutions == 166 and c.duration_s == 20.0

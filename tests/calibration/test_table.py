"""The calibration file: round trip, validation with named errors, refusal for another rig."""

from __future__ import annotations

import json

import numpy as np
import pytest

from orbitrig.calibration.errors import TableError, TableMismatchError
from orbitrig.calibration.table import CalibrationTable, SensorTable, check_rig, load
from orbitrig.common import file_sha256
from tests.calibration.conftest import rig_for


def _table(rig) -> CalibrationTable:
    rng = np.random.default_rng(0)
    sensors = {}
    for s in rig.sensors:
        c = rng.normal(0, 3e-4, rig.edges_per_rev(s))
        sensors[s.name] = SensorTable(s.name, s.channel, s.angle_deg, rig.edges_per_rev(s),
                                      c - c.mean(), np.full(c.size, 1e-7), level0=1,
                                      measured_angle_deg=s.angle_deg + 0.01,
                                      residual_rms_rad=1e-6)
    return CalibrationTable(encoder_serial=rig.encoder.serial, pole_pairs=rig.encoder.pole_pairs,
                            method="joint", sensors=sensors, speed_rpm=(495.0, 505.0),
                            source_file="rec.h5", source_sha256="ab" * 32, duration_s=10.0,
                            revolutions=81, stats={"ring_model_misfit": 1e-3})


def test_round_trip_is_exact(tmp_path, rig):
    t = _table(rig)
    p = t.save(tmp_path / "cal.json")
    back = load(p, rig)
    assert back.encoder_serial == rig.encoder.serial and back.method == "joint"
    for name, s in t.sensors.items():
        assert np.array_equal(back.sensors[name].corrections, s.corrections)
        assert np.array_equal(back.sensors[name].uncertainty, s.uncertainty)
        assert back.sensors[name].level0 == 1
    assert back.speed_rpm == (495.0, 505.0) and back.revolutions == 81
    assert back.created.endswith("Z")


def test_file_hash(tmp_path):
    p = tmp_path / "x.bin"
    p.write_bytes(b"abc")
    assert file_sha256(p) == "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad"


def _edited(tmp_path, rig, edit):
    doc = _table(rig).to_dict()
    edit(doc)
    p = tmp_path / "cal.json"
    p.write_text(json.dumps(doc), encoding="utf-8")
    return p


@pytest.mark.parametrize("edit, match", [
    (lambda d: d.pop("method"), r"key 'method' is missing"),
    (lambda d: d.update(format="something"), r"key 'format' is 'something'"),
    (lambda d: d.update(version=2), r"key 'version' is 2: written by a newer orbitrig"),
    (lambda d: d["encoder"].update(pole_pairs="48"),
     r"key 'encoder.pole_pairs' must be an integer"),
    (lambda d: d["sensors"]["s0"]["corrections_rad"].pop(),
     r"'sensors.s0.corrections_rad' has 767"),
    (lambda d: d["sensors"]["s120"]["uncertainty_rad"].__setitem__(3, -1.0), r"values >= 0"),
    (lambda d: d["sensors"]["s0"]["corrections_rad"].__setitem__(0, 1.0), r"must average to zero"),
    (lambda d: d["speed_rpm"].update(min=600.0), r"'speed_rpm.min' \(600.0\) is above max"),
    (lambda d: d["source"].update(sha256="xyz"), r"'source.sha256' must be 64"),
    (lambda d: d.update(created="yesterday"), r"'created' is 'yesterday', not an ISO 8601"),
    (lambda d: d["sensors"]["s0"].update(level0=3), r"'sensors.s0.level0' must be 0, 1"),
])
def test_a_malformed_table_names_file_and_key(tmp_path, rig, edit, match):
    p = _edited(tmp_path, rig, edit)
    with pytest.raises(TableError, match=match) as exc:
        load(p)
    assert str(p) in str(exc.value) and "\n" not in str(exc.value)


def test_nan_and_garbage_are_refused(tmp_path, rig):
    p = tmp_path / "cal.json"
    text = _table(rig).save(p).read_text().replace('"residual_rms_rad": 1e-06',
                                                   '"residual_rms_rad": NaN', 1)
    p.write_text(text)
    with pytest.raises(TableError, match="not a calibration table"):
        load(p)
    p.write_bytes(b"\xff\xfe garbage")
    with pytest.raises(TableError, match="not UTF-8"):
        load(p)
    with pytest.raises(TableError, match="no such calibration table"):
        load(tmp_path / "missing.json")


def test_a_table_for_another_encoder_is_refused(tmp_path, rig):
    p = _table(rig).save(tmp_path / "cal.json")
    other = rig_for(rig, serial="SPARE-RING-2")
    with pytest.raises(TableMismatchError, match="encoder serial 'PAPER-BENCH-48' is not the rig"):
        load(p, other)
    assert load(p, other, allow_serial_mismatch=True).encoder_serial == "PAPER-BENCH-48"
    with pytest.raises(TableMismatchError, match="table for 48 pole pairs"):
        check_rig(load(p), rig_for(rig, pole_pairs=40), allow_serial_mismatch=True)


def test_a_sensor_missing_from_the_table_is_named(tmp_path, rig):
    t = _table(rig)
    t.sensors.pop("s240")
    p = t.save(tmp_path / "cal.json")
    with pytest.raises(TableMismatchError, match="no sensor 's240'"):
        load(p, rig)
    assert load(p, rig, sensors=["s0"]).sensors.keys() == {"s0", "s120"}

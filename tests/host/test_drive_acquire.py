"""``orbitrig acquire`` with the rig devices: drive telemetry in /drive (ramp and settle before
recording) and the iC-MQ read-back in /sensor_config, on the fake board of the host tests."""

from __future__ import annotations

import json
import uuid

import numpy as np
import pytest

from orbitrig.host.cli import main
from orbitrig.host.drive_can import RAD_S_PER_RPM
from orbitrig.host.drive_telemetry import decode_status_word, status_word
from orbitrig.host.recording import Recording
from orbitrig.sim import icmq_chip as S
from tests.host.conftest import RIG_PATH, rig_file


def test_status_word_round_trip():
    w = status_word(np.array([2, 4]), np.array([1, 0]), np.array([0, 7]))
    assert w.dtype == np.uint32
    assert decode_status_word(int(w[0])) == {"state": 2, "setpoint_reached": 1,
                                             "fault_active": 0, "fault_code": 0}
    assert decode_status_word(int(w[1])) == {"state": 4, "setpoint_reached": 0,
                                             "fault_active": 1, "fault_code": 7}


def test_acquire_ramps_settles_and_records_the_drive(fake_backend, tmp_path, capsys):
    rig = rig_file(tmp_path, f"acq-{uuid.uuid4().hex[:8]}")
    out = tmp_path / "rec.h5"
    rc = main(["acquire", "--rig", str(rig), "--resource", "fake:x", "-o", str(out), "-q",
               "-O", "duration_s=0.3", "--speed", "300", "--accel", "3000", "--settle-s", "0.1",
               "--json"])
    summary = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert rc == 0 and summary["warnings"] == []
    with Recording.open(out) as r:
        d = r.drive
        marks = [m for m in r.events_of("mark")["message"]]
        armed = float(r.events_of("start")["wall_time"][0])
        ended = float(r.events_of("stop")["wall_time"][0])
    # Every 10 ms Feedback cycle from the one after the recorder subscribed (before arm) to the
    # one stamped at its stop (after the stream ended): the whole recording, however long the
    # loaded machine took over it.
    cycles = np.diff(d["wall_time"])
    odd = np.abs(cycles - 0.010) > 1e-6
    assert len(d) >= 2 and not odd.any(), (np.flatnonzero(odd), cycles[odd])
    assert d["wall_time"][0] <= armed + 0.010 + 1e-3 and d["wall_time"][-1] >= ended
    assert np.all(np.abs(d["speed"] / RAD_S_PER_RPM - 300) < 2)   # settled before recording
    assert np.all(np.diff(d["t"]) >= 0) and np.all(d["wall_time"] > 1e9)
    assert {decode_status_word(int(w))["state"] for w in d["status"]} == {2}
    assert d["setpoint"][-1] == pytest.approx(300 * RAD_S_PER_RPM)
    assert any(b"drive settled at" in m for m in marks)


def test_acquire_with_sensor_ports_stores_their_configuration(fake_backend, tmp_path):
    tag = uuid.uuid4().hex[:6]
    ports = {"s0": f"icmqsim://acq-s0-{tag}?chprel=0x08", "s120": f"icmqsim://acq-s120-{tag}"}
    rig = rig_file(tmp_path, f"acq-{tag}", ports)
    out = tmp_path / "rec.h5"
    try:
        assert main(["acquire", "--rig", str(rig), "--resource", "fake:x", "-o", str(out), "-q",
                     "-O", "duration_s=0.1", "--no-drive"]) == 0
        with Recording.open(out) as r:
            c0, c120, c240 = (r.sensor_config(n) for n in ("s0", "s120", "s240"))
            assert len(r.drive) == 0
    finally:
        S.forget(f"acq-s0-{tag}")
        S.forget(f"acq-s120-{tag}")
    assert c240 is None                             # no port: nothing read
    assert c0.registers == S.default_config()[:2] + b"\x00" + S.default_config()[3:]
    assert c0.info["release"] == "iC-MQX" and c0.info["when"] == "stop"
    assert c0.info["errors_buffer"] == "00000000" and "[registers]" in c0.info["toml"]
    assert c120.info["chprel"] == 0x09


def test_unreadable_sensor_stops_the_acquisition_before_arm(fake_backend, tmp_path, capsys):
    tag = uuid.uuid4().hex[:6]
    rig = rig_file(tmp_path, f"acq-{tag}", {"s0": f"icmqsim://acq-x-{tag}?absent=1"})
    try:
        rc = main(["acquire", "--rig", str(rig), "--resource", "fake:x", "-o",
                   str(tmp_path / "r.h5"), "-q", "-O", "duration_s=0.1", "--no-drive"])
    finally:
        S.forget(f"acq-x-{tag}")
    err = capsys.readouterr().err.strip()
    assert rc == 2 and "sensor 's0'" in err and "did not acknowledge" in err
    assert len(err.splitlines()) == 1


def test_speed_without_a_drive_section(fake_backend, tmp_path, capsys):
    text = RIG_PATH.read_text()
    rig = tmp_path / "nodrive.toml"
    rig.write_text(text[:text.index("[drive]")])
    rc = main(["acquire", "--rig", str(rig), "--resource", "fake:x", "-o", str(tmp_path / "r.h5"),
               "-q", "-O", "duration_s=0.1", "--speed", "200"])
    err = capsys.readouterr().err
    assert rc == 2 and "no [drive] section" in err


def test_speed_and_no_drive_conflict(fake_backend, tmp_path, capsys):
    rc = main(["acquire", "--rig", str(RIG_PATH), "--resource", "fake:x", "-o",
               str(tmp_path / "r.h5"), "--speed", "200", "--no-drive"])
    assert rc == 2 and "--speed needs the drive" in capsys.readouterr().err

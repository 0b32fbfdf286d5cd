"""The CiA 402 drive (:class:`orbitrig.host.drive_cia402.CiA402Drive`) against the simulated
CiA 402 node on python-can's ``virtual`` bus: bring-up by NMT and SDO, PDO mapping, the state
machine, ramps and settling, the command watchdog, heartbeat loss, drive faults, bus-off, and the
drive in a recording."""

from __future__ import annotations

import dataclasses
import json
import threading
import time
import uuid

import can
import numpy as np
import pytest

from orbitrig.host.cli import main
from orbitrig.host.drive_can import RAD_S_PER_RPM, rpm
from orbitrig.host.drive_cia402 import EDS_PATH, CiA402Drive, decode_statusword, error_name
from orbitrig.host.drive_select import make_drive, start_simulated
from orbitrig.host.drive_telemetry import DriveHook, TelemetryRecorder, decode_status_word
from orbitrig.host.errors import DriveBusError, DriveError, DriveFault, DriveHeartbeatLost
from orbitrig.host.recording import Recording
from tests.host.conftest import RIG_PATH, rig_file

WAIT_S = 20.0      # generous: reached only when something is broken


def until(cond, timeout_s=WAIT_S):
    end = time.monotonic() + timeout_s
    while not cond():
        assert time.monotonic() < end, "condition not met in time"
        time.sleep(0.005)


@pytest.fixture
def bench():
    """``bench(**drive_options)`` → (drive, simulated node, observer bus) on a fresh channel."""
    made = []

    def make(sim_options=None, **opts):
        channel = f"c402-{uuid.uuid4().hex[:8]}"
        sim = start_simulated("cia402", "virtual", channel, 3, **(sim_options or {}))
        obs = can.Bus(interface="virtual", channel=channel)
        opts.setdefault("online_timeout_s", WAIT_S)
        opts.setdefault("heartbeat_timeout_s", 2.0)
        drv = CiA402Drive("virtual", channel, 3, **opts).open()
        made.append((drv, sim, obs))
        return drv, sim, obs

    yield make
    for drv, sim, obs in made:
        drv.close()
        sim.close()
        obs.shutdown()


def frames(obs, cob):
    """The frames with id ``cob`` queued on the observer bus."""
    out = []
    while (m := obs.recv(timeout=0)) is not None:
        if m.arbitration_id == cob:
            out.append(bytes(m.data))
    return out


def test_statusword_and_error_names():
    assert decode_statusword(0x0250) == ("Switch on disabled", 0)
    assert decode_statusword(0x0231) == ("Ready to switch on", 0)
    assert decode_statusword(0x0233) == ("Switched on", 1)
    assert decode_statusword(0x1637) == ("Operation enabled", 2)
    assert decode_statusword(0x0217) == ("Quick stop active", 3)
    assert decode_statusword(0x0208) == ("Fault", 4)
    assert error_name(0x4310) == "Overtemperature" and error_name(0x8250) == "CommandTimeout"
    assert error_name(0x2311) == "Overcurrent" and error_name(0x9ABC) == "0x9ABC"


def test_bring_up_configures_the_node_by_nmt_and_sdo(bench):
    drv, sim, _ = bench()
    assert sim.nmt_state_name == "OPERATIONAL"
    until(lambda: drv.nmt_state == "OPERATIONAL")                      # its next heartbeat
    assert (0.0 < sim.nmt_commands[0][0]) and sim.nmt_commands[0][1] == 0x01   # NMT Start
    assert sim.object(0x6060) == 3 and sim.object(0x6061) == 3           # profile velocity
    assert sim.object(0x1017) == 100                                     # heartbeat, ms
    assert sim.object(0x1400, 5) == 500                                  # the watchdog, ms
    assert [sim.object(0x1600, i) for i in range(3)] == [2, 0x60400010, 0x60FF0020]
    assert [sim.object(0x1A00, i) for i in range(3)] == [2, 0x60410010, 0x606C0020]
    assert [sim.object(0x1A01, i) for i in range(4)] == [3, 0x60770010, 0x606B0020, 0x603F0010]
    assert sim.object(0x1800, 1) == 0x183 and sim.object(0x1800, 5) == 10
    s = drv.status()
    assert (s.state, s.profile_state, s.fault_code) == ("Disabled", "Switch on disabled", 0)


def test_heartbeat_is_the_one_byte_canopen_heartbeat(bench):
    drv, sim, obs = bench()
    frames(obs, 0x703)                     # the pre-operational ones before the NMT Start
    time.sleep(0.35)
    hb = frames(obs, 0x703)
    assert len(hb) >= 2 and set(hb) == {b"\x05"}                      # operational


def test_ramp_settle_hold_and_stop(bench):
    drv, sim, _ = bench()
    with TelemetryRecorder(drv) as rec:
        drv.ramp(rpm(600), rpm(1500), tolerance_rad_s=rpm(2), settle_s=0.2)
        time.sleep(0.5)
        held = drv.status()
        drv.stop(rpm(3000), wait=True, timeout_s=WAIT_S)
        until(lambda: drv.status().state == "Disabled")
    rows = rec.array()
    assert held.state == "Running" and held.setpoint_reached
    assert held.speed_rpm == pytest.approx(600, abs=2)
    assert held.profile_state == "Operation enabled"
    up = rows[rows["time_s"] < held.time_s]
    ramp = up[(up["setpoint_rad_s"] > rpm(50)) & (up["setpoint_rad_s"] < rpm(550))]
    t, sp = ramp["time_s"], ramp["setpoint_rad_s"] / RAD_S_PER_RPM
    slope = np.polyfit(t - t[0], sp, 1)[0]
    assert slope == pytest.approx(1500, rel=0.02)          # the profile acceleration, rpm/s
    assert drv.status().profile_state == "Ready to switch on"   # disabled: power stage off
    assert abs(drv.status().speed_rpm) <= 1


def test_enable_walks_the_state_machine(bench):
    drv, sim, obs = bench()
    frames(obs, 0x203)
    seen = []
    drv.subscribe(lambda s: seen.append(s.profile_state))
    drv.set_speed(rpm(100))
    until(lambda: "Operation enabled" in seen)
    cws = [int.from_bytes(f[:2], "little") for f in frames(obs, 0x203)]
    assert cws[0] == 0x06 and 0x0F in cws                 # Shutdown, then Enable operation
    order = [s for i, s in enumerate(seen) if i == 0 or seen[i - 1] != s]
    assert order[-2:] == ["Ready to switch on", "Operation enabled"]


def test_commands_are_refreshed_under_the_watchdog(bench):
    """The command goes out every 50 ms, so the 0.5 s watchdog never fires while open."""
    drv, sim, obs = bench()
    drv.set_speed(rpm(200), rpm(3000))
    frames(obs, 0x203)
    time.sleep(1.5)
    n = len(frames(obs, 0x203))
    assert n >= 20
    assert drv.error is None and sim.cia_state == 4 and drv.status().state == "Running"


def test_a_host_that_stops_commanding_is_stopped_by_the_watchdog(bench):
    # a watchdog of 20 command periods: a loaded test machine that stalls the host's threads
    # for a few periods during the ramp must not trip it before the host "dies"
    drv, sim, _ = bench(watchdog_s=1.0)
    drv.ramp(rpm(300), rpm(3000), settle_s=0.05)
    drv._closing.set()                     # the host "dies": no refresh, no receive
    drv._supervisor.join()
    drv._receiver.join()
    until(lambda: sim.fault_code == 0x8250)
    assert sim.emcy_sent[-1][1] == 0x8250 and sim.cia_state == 7   # EMCY, Fault


def test_close_leaves_a_running_drive_holding_its_command(bench):
    drv, sim, _ = bench()
    drv.ramp(rpm(250), rpm(3000), settle_s=0.05)
    drv.close()
    time.sleep(0.8)                        # longer than the 0.5 s watchdog
    assert sim.object(0x1400, 5) == 0 and sim.cia_state == 4 and sim.fault_code == 0
    assert sim.speed_rpm == pytest.approx(250, abs=2)


def test_quick_stop(bench):
    drv, sim, _ = bench()
    drv.ramp(rpm(400), rpm(3000), settle_s=0.05)
    seen = []
    drv.subscribe(lambda s: seen.append(s.profile_state))
    drv.quick_stop()
    until(lambda: "Switch on disabled" in seen)
    assert "Quick stop active" in seen
    assert abs(drv.status().speed_rpm) < 1


def test_heartbeat_loss_latches_and_stops_the_drive_safely(bench):
    drv, sim, obs = bench(heartbeat_timeout_s=0.5)
    drv.ramp(rpm(300), rpm(3000), settle_s=0.05)
    lost = []
    drv.on_error(lost.append)
    sim.stop_heartbeat()
    until(lambda: isinstance(drv.error, DriveHeartbeatLost))
    assert "no heartbeat for" in str(lost[0]) and "stop requested" in str(lost[0])
    frames(obs, 0x203)
    until(lambda: sim.cia_state == 1)      # quick stop, at rest: Switch on disabled
    cws = {int.from_bytes(f[:2], "little") for f in frames(obs, 0x203)}
    assert cws == {0x02}                                     # only Quick stop goes out
    assert abs(sim.speed_rpm) < 1 and drv.stop_requests >= 1
    with pytest.raises(DriveHeartbeatLost):
        drv.set_speed(rpm(100))


def test_drive_fault_is_raised_named_and_reset(bench):
    drv, sim, _ = bench()
    drv.ramp(rpm(300), rpm(3000), settle_s=0.05)
    sim.inject_fault("Overtemperature")
    with pytest.raises(DriveFault, match=r"drive fault 0x4310 Overtemperature") as e:
        drv.wait_settled(rpm(999), timeout_s=WAIT_S)
    assert e.value.code == 0x4310 and e.value.name == "Overtemperature"
    s = drv.status()
    assert (s.state, s.profile_state, s.fault_code) == ("Fault", "Fault", 0x4310)
    back = drv.reset_fault(timeout_s=WAIT_S)
    assert back.fault_code == 0 and drv.error is None
    assert back.profile_state in ("Switch on disabled", "Ready to switch on")
    drv.ramp(rpm(200), rpm(3000), settle_s=0.05)           # runs again


def test_a_persistent_fault_survives_the_reset(bench):
    drv, sim, _ = bench()
    sim.inject_fault(0x2310, persist=True)
    until(lambda: isinstance(drv.error, DriveFault))
    with pytest.raises(DriveFault, match="0x2310 Overcurrent still active after reset"):
        drv.reset_fault(timeout_s=0.5)


class _FlakyBus(can.BusABC):
    """A virtual bus whose sends can be made to fail (an adapter gone bus-off)."""

    def __init__(self, channel: str) -> None:
        self._inner = can.Bus(interface="virtual", channel=channel)
        self.fail = False
        super().__init__(channel=channel)

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        if self.fail:
            raise can.CanOperationError("Transmit failed: bus-off")
        self._inner.send(msg, timeout)

    def _recv_internal(self, timeout: float | None):
        return self._inner.recv(timeout), False

    def shutdown(self) -> None:
        self._inner.shutdown()
        super().shutdown()


def test_bus_off_adapter_latches_a_bus_error(bench):
    channel = f"c402-off-{uuid.uuid4().hex[:6]}"
    sim = start_simulated("cia402", "virtual", channel, 3)
    bus = _FlakyBus(channel)
    try:
        drv = CiA402Drive("virtual", channel, 3, bus=bus, online_timeout_s=WAIT_S,
                          heartbeat_timeout_s=5.0).open()
        drv.ramp(rpm(200), rpm(3000), settle_s=0.05)
        bus.fail = True
        until(lambda: isinstance(drv.error, DriveBusError))
        assert "commands cannot be sent" in str(drv.error) and "bus-off" in str(drv.error)
        until(lambda: sim.fault_code == 0x8250)          # the drive's watchdog stopped it
        with pytest.raises(DriveBusError):
            drv.set_speed(rpm(100))
        bus.fail = False
        drv.close()
    finally:
        sim.close()
        bus.shutdown()


def test_bus_off_error_frame_latches_a_bus_error(bench):
    drv, sim, obs = bench()
    obs.send(can.Message(arbitration_id=0x40, is_error_frame=True, data=bytes(8),
                         is_extended_id=False))
    until(lambda: isinstance(drv.error, DriveBusError))
    assert "bus-off" in str(drv.error)


def test_no_node_and_a_wrong_eds_are_one_line_errors(tmp_path):
    with pytest.raises(DriveError, match="no heartbeat within 0.2 s") as e:
        CiA402Drive("virtual", f"none-{uuid.uuid4().hex[:6]}", online_timeout_s=0.2).open()
    assert "\n" not in str(e.value)
    bad = tmp_path / "bad.eds"
    bad.write_text(EDS_PATH.read_text().replace("[6041]", "[6999]").replace("=0x6041", "=0x6999"))
    with pytest.raises(DriveError, match="lacks object.*0x6041"):
        CiA402Drive(eds=bad)
    with pytest.raises(DriveError, match="protocol must be cia402 or dbc"):
        make_drive("j1939", "virtual", "x")


# -- in a recording -----------------------------------------------------------------------

def _rig(tmp_path, channel):
    from orbitrig.fpga.rig import Rig
    return Rig.from_toml(rig_file(tmp_path, channel))


@pytest.mark.parametrize("trouble", ["fault", "heartbeat"])
def test_trouble_during_a_recording_is_an_event_and_a_clear_error(fake_backend, tmp_path, trouble):
    from orbitrig.host.acquire import acquire
    from orbitrig.host.rio import open_session

    rig = _rig(tmp_path, f"c402-rec-{uuid.uuid4().hex[:6]}")
    assert rig.drive is not None and rig.drive.protocol == "cia402"
    hook = DriveHook(rig.drive, speed_rad_s=rpm(300), accel_rad_s2=rpm(3000),
                     settle_s=0.1, heartbeat_timeout_s=0.5)

    def make_trouble():
        until(lambda: hook.recorder is not None)
        time.sleep(0.2)
        if trouble == "fault":
            hook.sim.inject_fault("Overtemperature")
        else:
            hook.sim.stop_heartbeat()

    t = threading.Thread(target=make_trouble)
    t.start()
    with open_session("fake:x", duration_s=1.2, pace="realtime") as b:
        summary = acquire(b, tmp_path / "d.h5", rig=rig, quiet=True, hooks=[hook],
                          handle_signals=False)
    t.join()
    warnings = " ".join(str(w) for w in summary.warnings)
    with Recording.open(tmp_path / "d.h5") as r:
        marks = [m.decode() for m in r.events_of("mark")["message"]]
        d = r.drive
    err = [m for m in marks if m.startswith("drive error at")]
    assert len(err) == 1
    states = {decode_status_word(int(w))["state"] for w in d["status"]}
    if trouble == "fault":
        assert "drive fault 0x4310 Overtemperature" in err[0] and "0x4310" in warnings
        codes = {decode_status_word(int(w))["fault_code"] for w in d["status"]}
        assert 4 in states and 0x4310 in codes               # Fault, in /drive too
    else:
        assert "no heartbeat for" in err[0] and "no heartbeat" in warnings
    assert 2 in states


def test_acquire_speed_with_a_cia402_drive(fake_backend, tmp_path, capsys):
    rig = rig_file(tmp_path, f"c402-a-{uuid.uuid4().hex[:6]}")
    out = tmp_path / "rec.h5"
    rc = main(["acquire", "--rig", str(rig), "--resource", "fake:x", "-o", str(out), "-q",
               "-O", "duration_s=0.3", "--speed", "450", "--accel", "3000", "--settle-s", "0.1",
               "--json"])
    summary = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert rc == 0 and summary["warnings"] == []
    with Recording.open(out) as r:
        d = r.drive
    # TPDO1 every 10 ms over 0.3 s: about 30 samples; the simulated drive's thread runs late on a
    # loaded machine (19 seen in CI), so a third of them is asked for
    assert len(d) >= 10 and np.all(np.abs(d["speed"] / RAD_S_PER_RPM - 450) <= 2)
    assert {decode_status_word(int(w))["state"] for w in d["status"]} == {2}


def test_from_rig_picks_the_protocol(tmp_path):
    from orbitrig.host.drive_can import Drive
    rig = _rig(tmp_path, "c402-x")
    assert type(Drive.from_rig(rig.drive)) is CiA402Drive
    dbc = dataclasses.replace(rig.drive, protocol="dbc")
    assert type(Drive.from_rig(dbc)) is Drive


def test_velocity_units_other_than_rpm(tmp_path, capsys):
    """A drive working in 0.1 rpm units: the rig says so, setpoints and readings scale."""
    rig = tmp_path / "rig.toml"
    rig.write_text(RIG_PATH.read_text().replace(
        'can_channel = "orbitrig-drive"',
        f'can_channel = "c402-u-{uuid.uuid4().hex[:6]}"\nvelocity_unit_rpm = 0.1'))
    assert main(["drive", "set-speed", "123.4", "--wait", "--settle-s", "0.1", "--tolerance",
                 "0.5", "--rig", str(rig), "--sim", "--json"]) == 0
    d = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert d["speed_rpm"] == pytest.approx(123.4, abs=0.5) and d["settled"]

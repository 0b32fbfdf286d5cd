"""The rig drive over CAN: DBC coding, set speed/ramp/settle, heartbeat supervision, faults,
telemetry — against the simulated drive on python-can's virtual bus."""

from __future__ import annotations

import threading
import time
import uuid

import can
import cantools
import numpy as np
import pytest

from orbitrig.fpga.rig import Rig
from orbitrig.host import drive_can as D
from orbitrig.host.drive_can import Drive, rpm, start_simulated_drive
from orbitrig.host.drive_telemetry import TELEMETRY_DTYPE, TelemetryRecorder
from orbitrig.host.errors import DriveError, DriveFault, DriveHeartbeatLost, DriveTimeout

DB = cantools.database.load_file(str(D.DBC_PATH))


WAIT_S = 20.0      # generous: reached only when something is broken


@pytest.fixture
def bench():
    """make(**sim_options) -> (Drive, simulated drive, observer bus) on a private channel.

    The heartbeat timeout is long (5 s) where a heartbeat loss is not the subject, and 2 s (100
    cycles) where it is: the simulated drive runs in this process, so a loaded machine delays its
    frames (orbitrig.host.drive_can.SIMULATED_DRIVE_TIMEOUT_S says why)."""
    channel = f"drv-{uuid.uuid4().hex[:8]}"
    opened = []

    def make(node_id=1, heartbeat_timeout_s=D.SIMULATED_DRIVE_TIMEOUT_S, **opts):
        opts.setdefault("time_constant_s", 0.04)
        opts.setdefault("heartbeat_period_s", 0.02)
        sim = start_simulated_drive(channel=channel, node_id=node_id, **opts)
        obs = can.Bus(interface="virtual", channel=channel)
        drv = Drive("virtual", channel, node_id, heartbeat_timeout_s=heartbeat_timeout_s,
                    online_timeout_s=WAIT_S).open()
        opened.extend([drv, sim, obs])
        return drv, sim, obs
    yield make
    for x in opened:
        x.shutdown() if isinstance(x, can.BusABC) else x.close()


def until(cond, timeout_s=WAIT_S):
    """Wait for a condition the Drive has no wait of its own for."""
    end = time.monotonic() + timeout_s
    while not cond():
        assert time.monotonic() < end, "condition not met in time"
        time.sleep(0.002)


# -- the DBC ---------------------------------------------------------------------------------

def test_dbc_describes_the_drive_messages():
    names = {m.name for m in DB.messages}
    assert names == {"Command", "Feedback", "Status", "Heartbeat"}
    fb = DB.get_message_by_name("Feedback")
    assert fb.get_signal_by_name("ActualSpeed").unit == "rpm"
    assert fb.get_signal_by_name("Torque").unit == "N.m"
    st = DB.get_message_by_name("Status")
    assert st.get_signal_by_name("FaultCode").choices[4] == "Overtemperature"
    assert DB.get_message_by_name("Heartbeat").cycle_time == 100


@pytest.mark.parametrize("name, values", [
    ("Command", {"SpeedSetpoint": -123.45, "Acceleration": 1500, "Enable": 1, "QuickStop": 0,
                 "FaultReset": 1, "Counter": 200}),
    ("Feedback", {"ActualSpeed": 499.99, "Torque": -12.34, "Counter": 7}),
    ("Status", {"State": 4, "SetpointReached": 0, "FaultActive": 1, "FaultCode": 5,
                "RampSetpoint": 250.0, "Counter": 1}),
    ("Heartbeat", {"NodeState": 127}),
])
def test_dbc_round_trip(name, values):
    m = DB.get_message_by_name(name)
    back = m.decode(m.encode(values), decode_choices=False)
    for k, v in values.items():
        assert back[k] == pytest.approx(v)


def test_speed_signal_layout():
    # 0.01 rpm per bit, signed 32-bit little-endian at bit 0: 300 rpm = 30000 = 0x7530.
    m = DB.get_message_by_name("Command")
    data = m.encode({"SpeedSetpoint": 300.0, "Acceleration": 0, "Enable": 1, "QuickStop": 0,
                     "FaultReset": 0, "Counter": 0})
    assert data[:4] == bytes((0x30, 0x75, 0, 0)) and data[6] == 0x01


# -- connecting --------------------------------------------------------------------------------

def test_no_drive_on_the_bus_is_a_one_line_error():
    with pytest.raises(DriveError, match="no heartbeat within 0.2 s") as e:
        Drive("virtual", f"empty-{uuid.uuid4().hex[:6]}", online_timeout_s=0.2).open()
    assert "\n" not in str(e.value)


def test_bad_settings():
    with pytest.raises(DriveError, match="node_id must be 1..127"):
        Drive(node_id=200)
    with pytest.raises(DriveError, match="not a usable drive DBC"):
        Drive(dbc="/nonexistent/drive.dbc")
    with pytest.raises(DriveError, match="cannot open the CAN bus"):
        Drive("no-such-interface", "x").open()


def test_from_rig(examples_dir):
    rig = Rig.from_toml(examples_dir / "paper-bench-rig.toml")
    d = Drive.from_rig(rig.drive)
    assert (d.interface, d.channel, d.node_id) == ("virtual", "orbitrig-drive", 1)


def test_node_ids_keep_drives_apart(bench):
    drv, sim, _ = bench(node_id=7)
    assert drv.status().state == "Disabled"
    other = Drive("virtual", drv.channel, 8, online_timeout_s=0.2)
    with pytest.raises(DriveError, match="drive node 8"):
        other.open()


# -- speed --------------------------------------------------------------------------------------

def test_ramp_and_settle_with_telemetry(bench):
    drv, sim, _ = bench()
    with TelemetryRecorder(drv, flush_s=0.05) as rec:
        t0 = time.monotonic()
        s = drv.ramp(rpm(300), rpm(1500), tolerance_rad_s=rpm(1), settle_s=0.1)
        took = time.monotonic() - t0
        t_end = time.time()
    assert s.speed_rpm == pytest.approx(300, abs=1) and s.state == "Running"
    assert took >= 300 / 1500 + 0.1                 # the ramp and the settle window
    rows = rec.array()
    assert rows.dtype == TELEMETRY_DTYPE and len(rows) == rec.count >= 20
    # one row per 10 ms Feedback cycle, stamped with the drive's instants: no gap, no jitter
    assert np.allclose(np.diff(rows["time_s"]), 0.010, rtol=0, atol=1e-6)
    assert rows["time_s"][-1] >= t_end              # the rows reach the end of the recording
    sp = rows["setpoint_rad_s"]
    assert np.all(np.diff(sp) >= -1e-9) and sp[-1] == pytest.approx(rpm(300))
    mid = (sp > rpm(50)) & (sp < rpm(250))
    slope = np.polyfit(rows["time_s"][mid], sp[mid], 1)[0]
    assert slope == pytest.approx(rpm(1500), rel=1e-3)
    assert rows["state"][-1] == 2 and rows["setpoint_reached"][-1] == 1
    assert np.all(rows["torque_nm"][mid] > 0)


def test_settling_is_judged_on_the_drives_own_time(bench):
    drv, sim, _ = bench()
    samples = []
    drv.subscribe(samples.append)
    drv.set_speed(rpm(150), rpm(3000))
    s = drv.wait_settled(rpm(150), tolerance_rad_s=rpm(1), settle_s=0.2, timeout_s=WAIT_S)
    # every sample of the 0.2 s before the settled one was within tolerance
    seen = [x for x in samples if s.time_s - 0.2 - 1e-6 <= x.time_s <= s.time_s]
    assert len(seen) >= 20 and all(abs(x.speed_rpm - 150) <= 1 for x in seen)


def test_set_speed_without_waiting_and_stop(bench):
    drv, sim, _ = bench()
    drv.set_speed(rpm(120))
    drv.wait_settled(rpm(120), tolerance_rad_s=rpm(1), settle_s=0.05, timeout_s=WAIT_S)
    s = drv.stop(rpm(2000), wait=True, timeout_s=WAIT_S)
    assert abs(s.speed_rpm) < 1
    drv.wait_for(lambda x: x.state == "Disabled", timeout_s=WAIT_S, what="Disabled")
    assert sim.enable is False                     # the drive reports what it acted on


def test_quick_stop(bench):
    drv, sim, _ = bench()
    drv.ramp(rpm(200), rpm(4000), tolerance_rad_s=rpm(2), settle_s=0.05)
    drv.quick_stop()
    r = drv.wait_for(lambda x: x.state == "Ready", timeout_s=WAIT_S, what="Ready")
    assert abs(r.speed_rpm) <= 0.5                  # it holds once at rest (< 0.5 rpm)
    s = drv.wait_settled(0.0, tolerance_rad_s=rpm(0.5), settle_s=0.05, timeout_s=WAIT_S)
    assert s.state == "Ready" and abs(s.speed_rpm) < 0.5


def test_unreachable_speed_times_out(bench):
    drv, _, _ = bench(max_speed_rpm=100.0)
    with pytest.raises(DriveTimeout, match=r"not settled at 300.0 .* within 0.5 s \(now"):
        drv.ramp(rpm(300), rpm(5000), timeout_s=0.5)


def test_out_of_range_commands_are_refused(bench):
    drv, _, _ = bench()
    with pytest.raises(DriveError, match="outside the DBC range"):
        drv.set_speed(rpm(1e6))
    with pytest.raises(DriveError, match="acceleration must be"):
        drv.set_speed(rpm(100), -1.0)


def test_wait_for_names_what_it_waited_for(bench):
    drv, _, _ = bench()
    with pytest.raises(DriveTimeout, match=r"state Running not reported within 0.1 s \(now "
                                           r"Disabled, 0.0 rpm\)"):
        drv.wait_for(lambda s: s.state == "Running", timeout_s=0.1, what="state Running")


# -- supervision and faults -----------------------------------------------------------------

CMD = DB.get_message_by_name("Command")


def commands_on(obs, node_id, into):
    """Decode the Command frames queued on the observer bus into ``into``; returns ``into``."""
    while (m := obs.recv(timeout=0)) is not None:
        if m.arbitration_id == CMD.frame_id + node_id:
            into.append(CMD.decode(m.data, decode_choices=False))
    return into


@pytest.mark.parametrize("how", ["stop_heartbeat", "go_silent"])
def test_heartbeat_loss_latches_an_error_and_requests_a_stop(bench, how):
    drv, sim, obs = bench(heartbeat_timeout_s=2.0)
    drv.ramp(rpm(150), rpm(3000), tolerance_rad_s=rpm(2), settle_s=0.05)
    seen = []
    drv.on_error(seen.append)
    commands_on(obs, 1, [])                           # the ramp's own command
    getattr(sim, how)()
    until(lambda: isinstance(drv.error, DriveHeartbeatLost))
    commands_on(obs, 1, [])                           # the refreshes sent before the loss
    cmds = []
    until(lambda: commands_on(obs, 1, cmds))
    assert seen == [drv.error]
    assert "no heartbeat for" in str(drv.error) and "stop requested" in str(drv.error)
    assert all(c["QuickStop"] == 1 and c["Enable"] == 0 and c["SpeedSetpoint"] == 0 for c in cmds)
    until(lambda: sim.commands[-1].quick_stop)       # the drive received it
    with pytest.raises(DriveHeartbeatLost):
        drv.set_speed(rpm(100))
    with pytest.raises(DriveHeartbeatLost):
        drv.wait_settled(rpm(150), timeout_s=0.1)
    assert all(c["QuickStop"] == 1 for c in commands_on(obs, 1, cmds))   # set_speed sent nothing
    if how == "stop_heartbeat":                        # the drive obeyed: it stops
        drv.wait_settled(0.0, tolerance_rad_s=rpm(1), settle_s=0.02, timeout_s=WAIT_S,
                         allow_error=True)


def test_commands_are_refreshed_periodically(bench):
    """From the first command on, the latest one goes out every command period (50 ms), so a
    drive with a command watchdog keeps running; before it, nothing is sent."""
    drv, sim, obs = bench(command_timeout_s=0.3)
    time.sleep(0.2)
    assert commands_on(obs, 1, []) == []
    drv.set_speed(rpm(120), rpm(3000))
    time.sleep(1.0)
    cmds = commands_on(obs, 1, [])
    assert len(cmds) >= 8 and all(c["SpeedSetpoint"] == 120 and c["Enable"] for c in cmds)
    assert drv.error is None and drv.status().state == "Running"   # no CommandTimeout


def test_heartbeat_is_one_canopen_byte_and_nmt_start_is_sent():
    """A drive that boots pre-operational sends only its 1-byte heartbeat until NMT Start."""
    channel = f"nmt-{uuid.uuid4().hex[:8]}"
    sim = start_simulated_drive("virtual", channel, 1, pre_operational=True)
    obs = can.Bus(interface="virtual", channel=channel)
    try:
        hb = None
        while hb is None:
            m = obs.recv(timeout=WAIT_S)
            assert m is not None
            if m.arbitration_id == 0x701:
                hb = bytes(m.data)
        assert hb in (b"\x00", b"\x7f")                      # boot-up or pre-operational
        with Drive("virtual", channel, 1, online_timeout_s=WAIT_S) as drv:
            assert drv.status().state == "Disabled"
        assert (0x01) in [c for _, c in sim.nmt_commands]
        assert sim.nmt_state == 5
    finally:
        obs.shutdown()
        sim.close()


def test_drive_fault_is_raised_and_can_be_reset(bench):
    drv, sim, _ = bench()
    drv.set_speed(rpm(200), rpm(4000))
    drv.wait_for(lambda s: s.speed_rpm > 50, timeout_s=WAIT_S, what="50 rpm")
    sim.inject_fault("Overcurrent")
    with pytest.raises(DriveFault, match="drive fault 1 Overcurrent"):
        drv.wait_settled(rpm(200), timeout_s=WAIT_S)
    # latched before the faulted sample was published: status() shows it at once
    assert drv.status().fault == "Overcurrent" and drv.error.code == 1
    s = drv.reset_fault(timeout_s=WAIT_S)
    assert drv.error is None and s.state == "Disabled" and s.fault_code == 0
    drv.ramp(rpm(100), rpm(4000), tolerance_rad_s=rpm(2), settle_s=0.05)


def test_reset_fails_while_the_fault_persists(bench):
    drv, sim, _ = bench()
    sim.inject_fault("EncoderLoss", persist=True)
    drv.wait_for(lambda s: s.fault_code == 5, timeout_s=WAIT_S, allow_error=True)
    # the drive's status after the reset still shows the fault (or, if none came in time, the
    # latched fault stands: either way it is still active)
    with pytest.raises(DriveFault, match="fault 5 EncoderLoss still active after reset"):
        drv.reset_fault(timeout_s=0.3)
    assert isinstance(drv.error, DriveFault) and drv.status().fault == "EncoderLoss"
    sim.clear_fault_cause()
    s = drv.reset_fault(timeout_s=WAIT_S)
    assert drv.error is None and (s.state, s.fault_code) == ("Disabled", 0)


def test_a_latched_fault_stays_in_status_until_reset():
    """A drive that drops its fault report by itself (frames made by hand, stamps chosen)."""
    channel = f"hand-{uuid.uuid4().hex[:8]}"
    node = can.Bus(interface="virtual", channel=channel, preserve_timestamps=True)
    own = can.Bus(interface="virtual", channel=channel)
    msgs = {n: DB.get_message_by_name(n) for n in ("Status", "Feedback", "Heartbeat")}

    def frame(name, t, **sig):
        m = msgs[name]
        node.send(can.Message(timestamp=t, arbitration_id=m.frame_id + 1, data=m.encode(sig),
                              is_extended_id=False))

    def cycle(marker_rpm, state, fault, t=None):
        t = time.time() if t is None else t
        frame("Status", t, State=state, SetpointReached=0, FaultActive=int(fault != 0),
              FaultCode=fault, RampSetpoint=0, Counter=0)
        frame("Feedback", t, ActualSpeed=marker_rpm, Torque=0, Counter=0)

    def responder():       # answers a FaultReset: first a stale "no fault", then a fresh one
        while not done.is_set():
            m = node.recv(timeout=0.02)
            if m is not None and m.arbitration_id == CMD.frame_id + 1 and \
                    CMD.decode(m.data)["FaultReset"]:
                cycle(40, 0, 0, t=m.timestamp - 1.0)
                frame("Heartbeat", time.time(), NodeState=5)
                cycle(50, 0, 0)
                return

    frame("Heartbeat", time.time(), NodeState=5)
    cycle(10, 2, 0)
    drv = Drive("virtual", channel, 1, bus=own, heartbeat_timeout_s=600,
                online_timeout_s=WAIT_S).open()
    done = threading.Event()
    try:
        rows = []
        drv.subscribe(rows.append)
        cycle(20, 4, 3)                                  # Undervoltage
        cycle(30, 2, 0)                                  # and the report is gone
        drv.wait_for(lambda s: s.speed_rpm == pytest.approx(30), timeout_s=WAIT_S,
                     allow_error=True)
        assert isinstance(drv.error, DriveFault) and drv.error.code == 3
        st = drv.status()
        assert (st.state, st.fault, st.fault_code) == ("Running", "Undervoltage", 3)
        assert [r.fault_code for r in rows] == [3, 0]    # the telemetry is what was sent
        with pytest.raises(DriveFault, match="drive fault 3 Undervoltage"):
            drv.check()
        t = threading.Thread(target=responder, daemon=True)
        t.start()
        s = drv.reset_fault(timeout_s=WAIT_S)
        assert s.speed_rpm == pytest.approx(50) and drv.error is None   # not the stale one
        assert drv.status().fault == "None"
    finally:
        done.set()
        drv.close()
        own.shutdown()
        node.shutdown()


# -- the recorder -------------------------------------------------------------------------------

def test_recorder_hands_batches_to_a_sink_from_its_thread(bench):
    drv, _, _ = bench()
    batches, threads = [], set()

    def sink(rows):
        batches.append(rows)
        threads.add(threading.current_thread().name)
    with TelemetryRecorder(drv, sink, flush_s=0.03):
        until(lambda: len(batches) >= 3)
    assert all(b.dtype == TELEMETRY_DTYPE for b in batches)
    assert threads <= {"drive-telemetry", threading.current_thread().name}
    times = np.concatenate([b["time_s"] for b in batches])
    assert np.allclose(np.diff(times), 0.010, rtol=0, atol=1e-6)   # no row lost between batches


def test_recorder_reports_a_failing_sink(bench):
    drv, _, _ = bench()

    def sink(rows):
        raise OSError("disk full")
    rec = TelemetryRecorder(drv, sink, flush_s=0.02).start()
    until(lambda: rec.error is not None)
    with pytest.raises(OSError, match="disk full"):
        rec.stop()


def test_reset_after_the_heartbeat_returns(bench):
    drv, sim, _ = bench(heartbeat_timeout_s=2.0)
    sim.stop_heartbeat()
    until(lambda: isinstance(drv.error, DriveHeartbeatLost))
    with pytest.raises(DriveHeartbeatLost, match="still no heartbeat"):
        drv.reset_fault(timeout_s=0.2)              # no heartbeat yet: not cleared
    assert isinstance(drv.error, DriveHeartbeatLost)
    sim.resume()
    drv.reset_fault(timeout_s=WAIT_S)
    assert drv.error is None
    n = drv.stop_requests
    drv.ramp(rpm(60), rpm(3000), tolerance_rad_s=rpm(2), settle_s=0.05)
    assert drv.stop_requests == n                   # no more stop requests once it is back


def test_a_failing_subscriber_is_dropped_and_telemetry_goes_on(bench):
    drv, _, _ = bench()
    good = []

    def bad(s):
        raise RuntimeError("subscriber bug")
    drv.subscribe(bad)
    drv.subscribe(good.append)
    until(lambda: len(good) >= 5)
    t = good[-1].time_s
    drv.wait_for(lambda s: s.time_s > t, timeout_s=WAIT_S)       # the bus thread lives on
    assert bad not in drv._subscribers

"""The simulated drive on python-can's virtual bus, driven with raw frames (sim side only).

Its frames carry the instant their values hold (the drive's clock, UNIX s) as their timestamp and
lie on the DBC's cycle grid, so the checks compare values against the closed-form response at
those instants; no check depends on when this process gets to read a frame. Waits are for
conditions, with generous timeouts that only a broken drive reaches."""

from __future__ import annotations

import math
import time
import uuid
from pathlib import Path

import can
import cantools
import numpy as np
import pytest

from orbitrig.sim.drive import DriveSimError, SimulatedDrive, start
from orbitrig.sim.drive_dynamics import SpeedSegment

DBC = Path(__file__).resolve().parents[2] / "host" / "data" / "drive.dbc"
DB = cantools.database.load_file(str(DBC))
CMD = DB.get_message_by_name("Command")
NODE = 3
K = 2 * math.pi / 60          # rad/s per rpm
WAIT_S = 20.0                 # generous: reached only when something is broken


@pytest.fixture
def drive_and_bus():
    """A started simulated drive and a raw bus on a private channel."""
    channel = f"simdrive-{uuid.uuid4().hex[:8]}"
    bus = can.Bus(interface="virtual", channel=channel)
    drives = []

    def make(**opts):
        opts.setdefault("time_constant_s", 0.05)
        opts.setdefault("heartbeat_period_s", 0.02)
        d = start(dbc=DBC, channel=channel, node_id=NODE, **opts)
        drives.append(d)
        return d
    yield make, bus
    for d in drives:
        d.close()
    bus.shutdown()


def command(bus, speed=0.0, accel=0, enable=1, quick=0, reset=0):
    data = CMD.encode({"SpeedSetpoint": speed, "Acceleration": accel, "Enable": enable,
                       "QuickStop": quick, "FaultReset": reset, "Counter": 0})
    bus.send(can.Message(arbitration_id=CMD.frame_id + NODE, data=data, is_extended_id=False))


def decode(m):
    msg = DB.get_message_by_frame_id(m.arbitration_id - NODE)
    return (m.timestamp, msg.name, msg.decode(m.data, decode_choices=False))


def collect(bus, seconds):
    """Decoded frames of the drive for ``seconds``: list of (time, name, signals)."""
    out = []
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        m = bus.recv(timeout=0.01)
        if m is not None:
            out.append(decode(m))
    return out


def collect_until(bus, done, timeout_s=WAIT_S):
    """Decoded frames up to and including the first one for which ``done(frame)`` is true."""
    out = []
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        m = bus.recv(timeout=0.05)
        if m is None:
            continue
        out.append(decode(m))
        if done(out[-1]):
            return out
    raise AssertionError(f"condition not met within {timeout_s} s ({len(out)} frames)")


def drain(bus):
    while bus.recv(timeout=0) is not None:
        pass


def until(cond, timeout_s=WAIT_S):
    end = time.monotonic() + timeout_s
    while not cond():
        assert time.monotonic() < end, "condition not met in time"
        time.sleep(0.002)


def of(frames, name, signal):
    return np.array([(t, d[signal]) for t, n, d in frames if n == name]).reshape(-1, 2)


def is_(name, signal=None, test=None):
    return lambda f: f[1] == name and (signal is None or test(f[2][signal]))


def sent(d, bus, n, **cmd):
    """Send a command and wait until the drive has acted on it (its ``commands`` log)."""
    command(bus, **cmd)
    until(lambda: len(d.commands) >= n)
    return d.commands[n - 1]


# -- the closed-form dynamics -----------------------------------------------------------------

def test_ramp_response_is_continuous_and_matches_its_derivative():
    seg = SpeedSegment(t0=10.0, speed0_rpm=50.0, powered=True, tau_s=0.05, ramp0_rpm=50.0,
                       goal_rpm=300.0, slope_rpm_s=1000.0)
    t = 10.0 + np.linspace(0.0, 1.0, 4001)
    p = [seg.at(x) for x in t]
    w = np.array([q.speed_rpm for q in p])
    a = np.array([q.accel_rpm_s for q in p])
    r = np.array([q.ramp_rpm for q in p])
    # dω/dt = (r − ω)/τ everywhere, and the reported derivative is the speed's derivative
    assert np.allclose(a, (r - w) / 0.05, rtol=0, atol=1e-9)
    # (central differences: ω″ jumps by slope/τ at the ramp's end, hence 1.5 rpm/s there)
    assert np.allclose(np.gradient(w, t)[1:-1], a[1:-1], rtol=0, atol=1.5)
    assert r[0] == 50.0 and r[-1] == 300.0 and np.all(np.diff(r) >= 0)
    assert np.all(np.abs(np.diff(w)) < 0.3)              # no jump at the ramp's end (t0+0.25)
    assert w[-1] == pytest.approx(300.0 - 50.0 * math.exp(-0.75 / 0.05), abs=1e-6)   # lag b·τ


def test_a_segment_split_anywhere_gives_the_same_motion():
    seg = SpeedSegment(0.0, 20.0, True, 0.08, 30.0, -100.0, 700.0)
    for cut in (0.01, 0.1, 0.18, 0.5):
        p = seg.at(cut)
        cont = SpeedSegment(cut, p.speed_rpm, True, 0.08, p.ramp_rpm, -100.0, 700.0)
        for t in (cut, cut + 0.03, cut + 0.2, 1.5):
            a, b = seg.at(t), cont.at(t)
            assert (a.speed_rpm, a.ramp_rpm, a.accel_rpm_s) == pytest.approx(
                (b.speed_rpm, b.ramp_rpm, b.accel_rpm_s), abs=1e-9)
    coast = SpeedSegment(0.0, 200.0, False, 2.0)
    assert coast.at(2.0).speed_rpm == pytest.approx(200.0 / math.e)
    assert coast.at(-1.0).speed_rpm == 200.0                # before t0 counts as t0


# -- on the bus ---------------------------------------------------------------------------------

def test_periodic_frames_lie_on_the_dbc_cycle_grid(drive_and_bus):
    make, bus = drive_and_bus
    make(heartbeat_period_s=None)          # Heartbeat cycle from the DBC: 100 ms
    first = collect_until(bus, is_("Feedback"))[-1][0]
    end = first + 0.445                    # half a cycle off the grid: no edge to round
    frames = collect_until(bus, lambda f: f[0] > end)
    fb, st, hb = (np.array([t for t, n, _ in frames if n == name and t < end])
                  for name in ("Feedback", "Status", "Heartbeat"))
    assert np.allclose(np.diff(np.r_[first, fb]), 0.010, rtol=0, atol=1e-6)   # 10 ms, no gap
    assert len(fb) == 44 and np.array_equal(st, fb)     # one Status per Feedback, same instant
    assert len(hb) in (4, 5) and np.allclose(np.diff(hb), 0.100, rtol=0, atol=1e-6)
    counters = [d["Counter"] for _, n, d in frames if n == "Feedback"]
    assert np.all(np.diff(counters) % 256 == 1)


def test_step_response_is_first_order(drive_and_bus):
    make, bus = drive_and_bus
    tau = 0.05
    d = make(time_constant_s=tau, max_accel_rpm_s=1e12)
    t0 = sent(d, bus, 1, speed=300.0).time           # the instant the drive acted on it
    frames = collect_until(bus, is_("Feedback", "ActualSpeed", lambda v: v >= 299.9))
    fb = of(frames, "Feedback", "ActualSpeed")
    fb = fb[fb[:, 0] > t0]
    assert len(fb) >= 10
    # every sample is the closed-form step response at its own instant (0.01 rpm on the wire)
    expected = 300.0 * (1.0 - np.exp(-(fb[:, 0] - t0) / tau))
    assert np.abs(fb[:, 1] - expected).max() <= 0.006
    # and between successive samples, (300 − ω) shrinks by exp(−Δt/τ)
    rising = fb[(fb[:, 1] > 20) & (fb[:, 1] < 280)]
    assert len(rising) >= 5
    gap = 300.0 - rising[:, 1]
    est_tau = -np.diff(rising[:, 0]) / np.log(gap[1:] / gap[:-1])
    assert np.median(est_tau) == pytest.approx(tau, rel=0.01)


def test_ramp_follows_the_commanded_acceleration(drive_and_bus):
    make, bus = drive_and_bus
    d = make()
    drain(bus)
    command(bus, speed=240.0, accel=1200)
    frames = collect_until(bus, is_("Status", "SetpointReached", lambda v: v == 1))
    assert d.commands[-1].accel_rpm_s == 1200
    ramp = of(frames, "Status", "RampSetpoint")
    mid = ramp[(ramp[:, 1] > 30) & (ramp[:, 1] < 210)]
    slope = np.polyfit(mid[:, 0], mid[:, 1], 1)[0]
    assert slope == pytest.approx(1200, rel=1e-3)
    assert ramp[-1, 1] == pytest.approx(240.0)
    reached = of(frames, "Status", "SetpointReached")
    assert reached[-1, 1] == 1 and reached[0, 1] == 0
    assert np.all(np.diff(ramp[:, 1]) >= 0)


def test_torque_is_inertia_times_acceleration_plus_friction(drive_and_bus):
    make, bus = drive_and_bus
    J, c, tau, a = 0.5, 0.1, 0.05, 600.0
    d = make(inertia_kg_m2=J, viscous_nm_s_rad=c, time_constant_s=tau)
    t0 = sent(d, bus, 1, speed=300.0, accel=int(a)).time
    frames = collect_until(bus, is_("Feedback", "ActualSpeed", lambda v: v > 260))
    tq = of(frames, "Feedback", "Torque")
    sp = of(frames, "Feedback", "ActualSpeed")
    assert np.array_equal(tq[:, 0], sp[:, 0])       # speed and torque of one instant per frame
    # Late in the ramp the lag is steady, dω/dt = 600 rpm/s: J·a = 0.5·62.83 = 31.4 N·m, + c·ω.
    k = np.flatnonzero((sp[:, 1] > 150) & (sp[:, 1] < 260))
    assert len(k) >= 3
    w = sp[k, 1] * K
    assert tq[k, 1] == pytest.approx(J * a * K + c * w, rel=0.05)
    # Exactly, at every instant of the ramp from rest: dω/dt = a·(1 − e^(−x/τ)).
    x = sp[:, 0] - t0
    on = (x > 0) & (x < 300.0 / a)
    assert on.sum() >= 10
    exact = J * a * (1 - np.exp(-x[on] / tau)) * K + c * sp[on, 1] * K
    assert np.abs(tq[on, 1] - exact).max() <= 0.006
    assert d.state == 2


def test_quick_stop_then_ready(drive_and_bus):
    make, bus = drive_and_bus
    d = make(max_accel_rpm_s=6000)
    command(bus, speed=300.0, accel=6000)
    collect_until(bus, is_("Status", "SetpointReached", lambda v: v == 1))
    command(bus, speed=300.0, quick=1)
    frames = collect_until(bus, is_("Status", "State", lambda v: v == 1))
    states = of(frames, "Status", "State")[:, 1]
    assert 3 in states and states[-1] == 1          # Stopping, then Ready
    assert abs(d.speed_rpm) < 0.5


def test_faults_on_demand_and_reset(drive_and_bus):
    make, bus = drive_and_bus
    d = make(coast_time_constant_s=0.5)
    command(bus, speed=200.0, accel=4000)
    collect_until(bus, is_("Status", "SetpointReached", lambda v: v == 1))
    t_fault = d.inject_fault("Overtemperature")
    frames = collect_until(bus, lambda f: f[0] > t_fault + 0.2)
    after = [(t, n, x) for t, n, x in frames if t > t_fault]
    before = [(t, n, x) for t, n, x in frames if t <= t_fault]
    assert all(x["State"] == 2 for _, n, x in before if n == "Status")
    st = [x for _, n, x in after if n == "Status"]
    assert len(st) >= 19 and all((x["State"], x["FaultActive"], x["FaultCode"]) == (4, 1, 4)
                                 for x in st)
    tq = of(after, "Feedback", "Torque")
    assert np.all(tq[:, 1] == 0)                      # power stage off: the shaft coasts
    sp = of(after, "Feedback", "ActualSpeed")
    coast = sp[0, 1] * np.exp(-(sp[:, 0] - sp[0, 0]) / 0.5)          # ω·e^(−t/τ_coast)
    assert np.abs(sp[:, 1] - coast).max() <= 0.011 and 100 < sp[-1, 1] < sp[0, 1]
    sent(d, bus, 2, enable=1)                         # enable alone does not clear a fault
    assert d.state == 4
    sent(d, bus, 3, enable=0, reset=1)
    assert d.state == 0 and d.fault_code == 0
    d.inject_fault(6)
    assert d.fault_code == 6
    with pytest.raises(DriveSimError, match="not in the DBC"):
        d.inject_fault("Gremlins")
    with pytest.raises(DriveSimError, match="not a DBC fault"):
        d.inject_fault(99)


def test_a_persistent_fault_survives_a_reset_until_its_cause_is_cleared(drive_and_bus):
    make, bus = drive_and_bus
    d = make()
    d.inject_fault("EncoderLoss", persist=True)
    sent(d, bus, 1, enable=0, reset=1)
    sent(d, bus, 2, enable=0, reset=0)
    assert (d.state, d.fault_code) == (4, 5)
    d.clear_fault_cause()
    assert d.state == 4                                # the fault itself waits for a reset
    sent(d, bus, 3, enable=0, reset=1)
    assert (d.state, d.fault_code) == (0, 0)


def test_heartbeat_stop_and_silence(drive_and_bus):
    make, bus = drive_and_bus
    d = make()
    d.stop_heartbeat()
    drain(bus)                        # what was sent before the call is already queued
    t0 = d.now()
    frames = collect_until(bus, lambda f: f[0] > t0 + 0.1)    # five heartbeat cycles
    names = [n for t, n, _ in frames if t > t0]
    assert "Heartbeat" not in names and names.count("Feedback") >= 9
    d.go_silent()
    drain(bus)
    assert collect(bus, 0.1) == []
    sent(d, bus, 1, speed=0.0, enable=0, quick=1)   # still listening
    assert d.commands[-1].quick_stop and not d.commands[-1].enable
    d.resume()
    collect_until(bus, is_("Heartbeat"))


def test_command_timeout_faults_the_drive(drive_and_bus):
    make, bus = drive_and_bus
    d = make(command_timeout_s=0.1)
    t_cmd = sent(d, bus, 1, speed=100.0).time
    frames = collect_until(bus, is_("Status", "State", lambda v: v == 4))
    st = of(frames, "Status", "State")
    st = st[st[:, 0] > t_cmd]
    first_fault = st[st[:, 1] == 4, 0][0]
    assert np.all(st[st[:, 0] < first_fault, 1] == 2)
    # it faulted at t_cmd + 0.1 s, so the first frame showing it is the next one on the grid
    assert 0.1 - 1e-6 <= first_fault - t_cmd < 0.1 + d.period_s + 1e-6
    assert d.state == 4 and d.fault_code == 7


def test_setpoint_is_clamped_to_max_speed(drive_and_bus):
    make, bus = drive_and_bus
    d = make(max_speed_rpm=100.0, max_accel_rpm_s=1e5)
    command(bus, speed=500.0)
    frames = collect_until(bus, is_("Feedback", "ActualSpeed", lambda v: v >= 99.0))
    assert of(frames, "Status", "RampSetpoint")[:, 1].max() == pytest.approx(100.0)
    assert of(frames, "Feedback", "ActualSpeed")[:, 1].max() <= 100.0   # a lag never overshoots
    assert d.target_rpm == 100.0 and d.speed_rpm == pytest.approx(100.0, abs=1.0)


def test_other_frames_are_ignored(drive_and_bus):
    make, bus = drive_and_bus
    d = make()
    bus.send(can.Message(arbitration_id=CMD.frame_id + NODE + 1, data=bytes(8),
                         is_extended_id=False))
    bus.send(can.Message(arbitration_id=CMD.frame_id + NODE, data=b"\x01", is_extended_id=False))
    marker = sent(d, bus, 1, enable=0)   # the bus is read in order: the two came first
    assert d.commands == [marker] and d.state == 0


@pytest.mark.parametrize("opts, message", [
    ({"node_id": 0}, "node_id must be 1..127"), ({"time_constant_s": 0}, "time_constant_s"),
    ({"period_s": -1.0}, "period_s must be > 0"),
    ({"dbc": "/nonexistent.dbc"}, "not a usable drive DBC")])
def test_bad_parameters(opts, message):
    kw = {"dbc": DBC, **opts}
    with pytest.raises(DriveSimError, match=message):
        SimulatedDrive(kw.pop("dbc"), **kw)


# -- the CiA 402 node ------------------------------------------------------------------------

EDS = DBC.with_name("cia402-drive.eds")


@pytest.fixture
def cia402():
    """A started simulated CiA 402 node, a raw observer bus and a canopen client node (canopen's
    own SDO client and NMT master, independent of the host's drive code)."""
    import canopen

    from orbitrig.sim.drive_cia402 import start as start402

    channel = f"sim402-{uuid.uuid4().hex[:8]}"
    obs = can.Bus(interface="virtual", channel=channel)
    sim = start402(eds=EDS, channel=channel, node_id=NODE, time_constant_s=0.05)
    net = canopen.Network()
    net.connect(interface="virtual", channel=channel)
    node = net.add_node(NODE, str(EDS))
    node.sdo.RESPONSE_TIMEOUT = 2.0
    yield sim, obs, node
    net.disconnect()
    sim.close()
    obs.shutdown()


def raw(obs, cob, timeout_s=WAIT_S, n=1):
    """The next ``n`` frames with id ``cob`` on the observer bus (timestamp, data)."""
    out, end = [], time.monotonic() + timeout_s
    while len(out) < n:
        m = obs.recv(timeout=max(0.0, end - time.monotonic()))
        assert m is not None, f"no frame 0x{cob:X}"
        if m.arbitration_id == cob:
            out.append((m.timestamp, bytes(m.data)))
    return out


def test_cia402_boots_pre_operational_and_obeys_nmt(cia402):
    import canopen
    sim, obs, node = cia402
    assert raw(obs, 0x700 + NODE)[0][1] in (b"\x00", b"\x7f")       # boot-up / heartbeat
    time.sleep(0.05)
    assert sim.nmt_state_name == "PRE-OPERATIONAL"
    assert node.sdo[0x1000].raw == 0x00020192                        # answered while pre-op
    while obs.recv(timeout=0) is not None:
        pass
    time.sleep(0.1)
    ids = set()
    while (m := obs.recv(timeout=0)) is not None:
        ids.add(m.arbitration_id)
    assert 0x180 + NODE not in ids                                   # no PDOs yet
    node.nmt.state = "OPERATIONAL"
    ts = [t for t, _ in raw(obs, 0x180 + NODE, n=5)]
    assert np.allclose(np.diff(ts), 0.010, atol=1e-6)                # TPDO1 every 10 ms
    node.nmt.state = "STOPPED"
    until_state = time.monotonic() + WAIT_S
    while raw(obs, 0x700 + NODE)[0][1] != b"\x04":
        assert time.monotonic() < until_state
    with pytest.raises(canopen.SdoCommunicationError):
        node.sdo.RESPONSE_TIMEOUT = 0.2
        node.sdo.MAX_RETRIES = 1                               # one attempt
        _ = node.sdo[0x1000].raw                                     # no SDO when stopped
    node.nmt.send_command(0x81)                                      # reset node
    while raw(obs, 0x700 + NODE)[0][1] != b"\x00":                   # boot-up again
        assert time.monotonic() < until_state
    assert raw(obs, 0x700 + NODE)[0][1] == b"\x7f"
    assert sim.nmt_state_name == "PRE-OPERATIONAL"


def test_cia402_sdo_checks_access_and_existence(cia402):
    import canopen
    _, _, node = cia402
    with pytest.raises(canopen.SdoAbortedError) as e:
        node.sdo[0x6041].raw = 1                                     # read-only
    assert e.value.code == 0x06010002
    with pytest.raises(canopen.SdoAbortedError) as e:
        node.sdo.upload(0x5FFF, 0)
    assert e.value.code == 0x06020000                                # no such object
    node.sdo[0x1017].raw = 50
    assert node.sdo[0x1017].raw == 50


def test_cia402_state_machine_and_pdo_remapping(cia402):
    sim, obs, node = cia402
    node.nmt.state = "OPERATIONAL"
    node.sdo[0x6060].raw = 3

    def statusword():
        while obs.recv(timeout=0) is not None:
            pass
        return int.from_bytes(raw(obs, 0x180 + NODE)[0][1][:2], "little")

    assert statusword() & 0x4F == 0x40                               # switch on disabled
    node.sdo[0x6040].raw = 0x0F                                      # not valid from here
    assert statusword() & 0x4F == 0x40
    # at standstill a quick stop is over at once: Switch on disabled (option code 2)
    for cw, want in ((0x06, 0x21), (0x07, 0x23), (0x0F, 0x27), (0x02, 0x40)):
        node.sdo[0x6040].raw = cw
        assert statusword() & 0x6F == want, hex(cw)
    # the host's mapping is what the node sends: TPDO1 with the statusword alone
    tpdo = node.tpdo[1]
    tpdo.read(from_od=True)
    tpdo.clear()
    tpdo.add_variable(0x6041)
    tpdo.save()
    assert len(raw(obs, 0x180 + NODE, n=2)[-1][1]) == 2


def test_cia402_rpdo_drives_the_motion_and_its_watchdog_faults(cia402):
    sim, obs, node = cia402
    node.sdo[0x6060].raw = 3
    node.sdo[0x1400][5].raw = 100                                    # RPDO1 deadline, ms
    node.rpdo.read(from_od=True)
    node.nmt.state = "OPERATIONAL"
    r1 = node.rpdo[1]
    for cw in (0x06, 0x0F):
        time.sleep(0.03)
        r1[0x6040].raw = cw
        r1[0x60FF].raw = 500
        t_last = time.time()
        r1.transmit()
    emcy = raw(obs, 0x80 + NODE)[0]
    code = int.from_bytes(emcy[1][:2], "little")
    assert code == 0x8250 and emcy[1][2] & 0x11 == 0x11              # RPDO timeout, comm error
    assert emcy[0] >= t_last + 0.1 - 0.011                            # not before the deadline
    assert node.sdo[0x603F].raw == 0x8250 and sim.cia_state == 7      # Fault
    node.sdo[0x6040].raw = 0x80                                      # fault reset
    assert int.from_bytes(raw(obs, 0x80 + NODE)[0][1][:2], "little") == 0    # error reset


def test_cia402_refuses_a_bad_eds(tmp_path):
    from orbitrig.sim.drive_cia402 import SimulatedCiA402Drive
    bad = tmp_path / "x.eds"
    bad.write_text(EDS.read_text().replace("[6040]", "[6998]").replace("=0x6040", "=0x6998"))
    with pytest.raises(DriveSimError, match="no object 0x6040"):
        SimulatedCiA402Drive(bad)
    with pytest.raises(DriveSimError, match="velocity_unit_rpm"):
        SimulatedCiA402Drive(EDS, velocity_unit_rpm=0)
    with pytest.raises(DriveSimError, match="command_timeout_s"):
        SimulatedCiA402Drive(EDS, command_timeout_s=1.0)

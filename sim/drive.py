"""A simulated rig drive on a python-can bus (normally the ``virtual`` interface).

It speaks the messages of the drive's DBC file (the host's ``host/data/drive.dbc``, handed in by
whoever starts it: ``sim`` does not import ``host``), encoded and decoded with cantools:

- receives ``Command`` (base id + node id): speed setpoint, ramp acceleration, enable, quick
  stop, fault reset;
- sends ``Status`` (state, fault, ramp setpoint) and then ``Feedback`` (measured speed, torque),
  both with the same Counter, every Feedback cycle, and ``Heartbeat`` every Heartbeat cycle
  (cycle times from the DBC): the one-byte CANopen heartbeat with its NMT state;
- obeys CANopen NMT commands (id 0x000): with ``pre_operational`` it starts PreOperational and
  sends only its heartbeat until an NMT Start.

:class:`SimulatedDrive` is also the base of the CiA 402 drive (:mod:`orbitrig.sim.drive_cia402`):
the protocol lives in :meth:`~SimulatedDrive._load`, :meth:`~SimulatedDrive._on_frame`,
:meth:`~SimulatedDrive._send_cycle`, :meth:`~SimulatedDrive._send_heartbeat` and
:meth:`~SimulatedDrive._fault_code`; the motion, the clock and the frame grid are shared.

Dynamics (:mod:`orbitrig.sim.drive_dynamics`, closed form): the setpoint goes through a ramp (the
commanded acceleration, or ``max_accel_rpm_s``), and the speed follows the ramp with a first-order
lag of ``time_constant_s`` (the speed loop's closed-loop response). Torque = J·dω/dt + c·ω while
powered, 0 when the power stage is off (disabled or faulted), when the shaft coasts down with
``coast_time_constant_s``. Defaults: J = 0.024 kg·m² (the paper's 30 kg, 80 mm shaft as a solid
cylinder, ½·m·r²); c = 0.01 N·m·s/rad and the time constants are assumptions, all configurable.

Time: the drive has its own clock (:meth:`SimulatedDrive.now`, UNIX seconds that advance with
``time.monotonic``). Its cyclic frames lie on a fixed grid of that clock; each frame carries the
state at its grid instant, computed there in closed form, and that instant as its timestamp (on
the ``virtual`` interface the bus is opened with ``preserve_timestamps``, so a receiver sees it,
as a hardware-stamped adapter would show the instant a frame was on the wire). A thread that runs
late sends the frames it owes in a burst (up to :data:`MAX_BACKLOG_S`), so neither the values nor
the number of frames depend on scheduling. A command takes effect at its own bus timestamp, or at
the latest instant already reported if that is later (what was sent is never rewritten).

Faults on demand: :meth:`SimulatedDrive.inject_fault` (any DBC fault code; ``persist=True`` keeps
its cause until :meth:`clear_fault_cause`, so a FaultReset does not clear it),
:meth:`stop_heartbeat` (the heartbeat stops, the rest goes on), :meth:`go_silent` (the node sends
nothing but still listens, so a test can see the host's stop request arrive);
``command_timeout_s`` makes the drive fault by itself when commands stop coming. These calls act
at once: when they return, every frame stamped before them has been sent and none stamped after
them shows the old behaviour.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import can
import cantools

from orbitrig.sim.drive_dynamics import SpeedPoint, SpeedSegment
from orbitrig.sim.errors import SimError

RAD_S_PER_RPM = 2.0 * math.pi / 60.0
DISABLED, READY, RUNNING, STOPPING, FAULT = range(5)
_POWERED = (RUNNING, STOPPING, READY)
_STOPPED_RPM = 0.5
NMT_OPERATIONAL, NMT_STOPPED, NMT_PRE_OPERATIONAL, NMT_BOOT = 5, 4, 127, 0
#: NMT command specifier → the state it enters (CiA 301); 0x81/0x82 reset, then boot.
NMT_COMMANDS = {0x01: NMT_OPERATIONAL, 0x02: NMT_STOPPED, 0x80: NMT_PRE_OPERATIONAL,
                0x81: NMT_BOOT, 0x82: NMT_BOOT}
_TORQUE_LIMIT_NM = 327.67            # the DBC's Torque range
#: The most a late drive thread catches up, s: older cyclic frames are skipped. Longer than any
#: host's heartbeat timeout (an in-process host waits 5 s), so a stall it cannot cover is a
#: heartbeat loss anyway. With 1 s, the gaps a busy acquisition on a loaded 2-core machine left
#: in /drive showed this thread starved for up to 1.5 s.
MAX_BACKLOG_S = 10.0


class DriveSimError(SimError, ValueError):
    """A simulated-drive parameter is invalid; the message names it."""


@dataclass
class ReceivedCommand:
    """One Command frame the drive received (physical values); ``time`` is the instant it took
    effect on the drive's clock (UNIX s)."""

    time: float
    speed_rpm: float
    accel_rpm_s: float
    enable: bool
    quick_stop: bool
    fault_reset: bool


class SimulatedDrive:
    """A drive node answering on ``interface``/``channel`` (see the module docstring)."""

    def __init__(self, dbc: str | Path, *, interface: str = "virtual",
                 channel: str = "orbitrig-drive", node_id: int = 1, bitrate: int | None = None,
                 time_constant_s: float = 0.1, max_speed_rpm: float = 3000.0,
                 max_accel_rpm_s: float = 3000.0, inertia_kg_m2: float = 0.024,
                 viscous_nm_s_rad: float = 0.01, coast_time_constant_s: float = 2.0,
                 period_s: float | None = None, heartbeat_period_s: float | None = None,
                 reached_window_rpm: float = 2.0, command_timeout_s: float | None = None,
                 pre_operational: bool = False, bus: can.BusABC | None = None) -> None:
        if not 1 <= node_id <= 127:
            raise DriveSimError(f"node_id must be 1..127, got {node_id}")
        for name, v in (("time_constant_s", time_constant_s), ("max_speed_rpm", max_speed_rpm),
                        ("max_accel_rpm_s", max_accel_rpm_s), ("inertia_kg_m2", inertia_kg_m2),
                        ("coast_time_constant_s", coast_time_constant_s)):
            if not v > 0:
                raise DriveSimError(f"{name} must be > 0, got {v}")
        for name, opt in (("period_s", period_s), ("heartbeat_period_s", heartbeat_period_s),
                          ("command_timeout_s", command_timeout_s)):
            if opt is not None and not opt > 0:
                raise DriveSimError(f"{name} must be > 0 (or None), got {opt}")
        self.node_id = node_id
        cycle_s, heartbeat_s = self._load(dbc)
        self.tau = time_constant_s
        self.max_speed_rpm = max_speed_rpm
        self.max_accel_rpm_s = max_accel_rpm_s
        self.inertia = inertia_kg_m2
        self.viscous = viscous_nm_s_rad
        self.coast_tau = coast_time_constant_s
        self.period_s = period_s or cycle_s
        self.heartbeat_period_s = heartbeat_period_s or heartbeat_s
        self.window_rpm = reached_window_rpm
        self.command_timeout_s = command_timeout_s
        self._bus = bus
        self._own_bus = bus is None
        self._bus_args: dict[str, Any] = {"interface": interface, "channel": channel}
        if interface == "virtual":
            self._bus_args["preserve_timestamps"] = True   # frames keep the instant they hold
        if bitrate:
            self._bus_args["bitrate"] = bitrate
        self.channel = channel
        self._wall0 = time.time() - time.monotonic()
        self._lock = threading.RLock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        # what the commands and faults asked for
        self.state = DISABLED
        self.fault_code = 0
        self._fault_cause = 0          # a persistent fault: a reset leaves the drive faulted
        self.target_rpm = 0.0
        self.accel_rpm_s = 0.0
        self.enable = False
        self.quick_stop = False
        self._fault_reset = False
        self.commands: list[ReceivedCommand] = []
        self._heartbeat = True
        self._silent = False
        self.nmt_state = NMT_PRE_OPERATIONAL if pre_operational else NMT_OPERATIONAL
        self.nmt_commands: list[tuple[float, int]] = []
        self._counter = 0
        # the motion, and the clock's bookkeeping
        t = self.now()
        self._segment = SpeedSegment(t, 0.0, False, self.coast_tau)
        self._t_done = t               # everything up to here is reported or acted on
        self._last_command = t
        self._t_grid: float | None = None     # the cyclic frames' grid origin (set by start)
        self._k_fb = 1
        self._k_hb = 0

    # -- the protocol ---------------------------------------------------------------------------
    def _load(self, source: str | Path) -> tuple[float, float]:
        """Read the protocol description (here the DBC); returns the default cyclic-frame and
        heartbeat periods, s."""
        try:
            db = cantools.database.load_file(str(source))
            if not isinstance(db, cantools.database.can.Database):
                raise DriveSimError(f"{source}: not a usable drive DBC (not a CAN database)")
            self.db = db
            self._cmd = self.db.get_message_by_name("Command")
            self._fb = self.db.get_message_by_name("Feedback")
            self._st = self.db.get_message_by_name("Status")
            self._hb = self.db.get_message_by_name("Heartbeat")
        except (OSError, KeyError, cantools.database.UnsupportedDatabaseFormatError) as exc:
            raise DriveSimError(f"{source}: not a usable drive DBC ({exc})") from None
        return (self._fb.cycle_time or 10) / 1000.0, (self._hb.cycle_time or 100) / 1000.0

    def _on_frame(self, msg: can.Message, t: float) -> None:
        """A frame from the bus, acting at ``t`` (lock held)."""
        if msg.is_extended_id or msg.is_error_frame or msg.is_remote_frame:
            return
        if msg.arbitration_id == 0:
            self._on_nmt(bytes(msg.data), t)
        elif msg.arbitration_id == self._cmd.frame_id + self.node_id and \
                self.nmt_state == NMT_OPERATIONAL:
            self._on_command(msg, t)

    def _on_nmt(self, data: bytes, t: float) -> None:
        """An NMT command (CiA 301: command specifier, node id or 0 for all)."""
        if len(data) != 2 or data[1] not in (0, self.node_id) or data[0] not in NMT_COMMANDS:
            return
        self.nmt_commands.append((t, data[0]))
        state = NMT_COMMANDS[data[0]]
        if state == NMT_BOOT:
            self._reset_node(t, application=data[0] == 0x81)
            self._send_heartbeat_frame(t, NMT_BOOT)          # the boot-up message
            state = NMT_PRE_OPERATIONAL
        self.nmt_state = state

    def _reset_node(self, t: float, application: bool) -> None:
        """NMT reset: the power stage goes off (the shaft coasts) and the command is forgotten."""
        def mutate() -> None:
            self.enable = self.quick_stop = False
            self.target_rpm = 0.0
            if self.state != FAULT:
                self.state = DISABLED
        self._change(t, mutate)

    # -- clock and state ---------------------------------------------------------------------
    def now(self) -> float:
        """The drive's clock, UNIX s (advances with ``time.monotonic``; its frames' stamps)."""
        return self._wall0 + time.monotonic()

    def _point(self) -> SpeedPoint:
        with self._lock:
            return self._segment.at(max(self.now(), self._segment.t0))

    @property
    def speed_rpm(self) -> float:
        """Shaft speed now, rpm."""
        return self._point().speed_rpm

    @property
    def ramp_rpm(self) -> float:
        """The ramp setpoint the speed loop follows now, rpm."""
        return self._point().ramp_rpm

    @property
    def torque_nm(self) -> float:
        """Motor torque now, N·m."""
        with self._lock:
            return self._torque(self._point())

    def _torque(self, p: SpeedPoint) -> float:
        if self.state not in _POWERED:
            return 0.0
        return (self.inertia * p.accel_rpm_s + self.viscous * p.speed_rpm) * RAD_S_PER_RPM

    def _change(self, t: float, mutate: Callable[[], None]) -> None:
        """Apply a change of state or command at ``t``: the motion goes on from the state there."""
        p = self._segment.at(t)
        was_powered, old = self.state in _POWERED, self.state
        mutate()
        if self.state in _POWERED:
            # bumpless: a start, or power coming back, ramps from the present speed
            fresh = not was_powered or (self.state == RUNNING and old in (DISABLED, READY))
            goal = self.target_rpm if self.state == RUNNING else 0.0
            slope = self.accel_rpm_s if (self.accel_rpm_s > 0 and self.state == RUNNING) \
                else self.max_accel_rpm_s
            self._segment = SpeedSegment(t, p.speed_rpm, True, self.tau,
                                         p.speed_rpm if fresh else p.ramp_rpm, goal, slope)
        else:
            self._segment = SpeedSegment(t, p.speed_rpm, False, self.coast_tau)

    def _set_state(self, state: int, fault_code: int | None = None) -> Callable[[], None]:
        def mutate() -> None:
            self.state = state
            if fault_code is not None:
                self.fault_code = fault_code
        return mutate

    # -- life ----------------------------------------------------------------------------------
    def start(self) -> SimulatedDrive:
        """Open the bus and start answering (in a daemon thread)."""
        if self._thread is not None:
            return self
        if self._bus is None:
            try:
                self._bus = can.Bus(**self._bus_args)
            except (can.CanError, ValueError, OSError, TypeError) as exc:
                raise DriveSimError(f"simulated drive: cannot open {self._bus_args} "
                                    f"({exc})") from None
        with self._lock:
            self._t_grid = self._t_done = max(self.now(), self._t_done)
            self._k_fb, self._k_hb = 1, 0
            if self.nmt_state == NMT_PRE_OPERATIONAL:
                self._send_heartbeat_frame(self._t_grid, NMT_BOOT)    # the boot-up message
        self._thread = threading.Thread(target=self._run, name=f"sim-drive-{self.node_id}",
                                        daemon=True)
        self._thread.start()
        return self

    def close(self) -> None:
        """Stop answering and release the bus."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
            self._thread = None
        with self._lock:
            self._t_grid = None
            if self._own_bus and self._bus is not None:
                self._bus.shutdown()
                self._bus = None

    def __enter__(self) -> SimulatedDrive:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- faults on demand ------------------------------------------------------------------------
    def _sync(self) -> float:
        """Send what is owed up to now; the instant an outside call acts at."""
        t = max(self.now(), self._t_done)
        self._catch_up(t)
        return t

    def inject_fault(self, fault: str | int, *, persist: bool = False) -> float:
        """Fault now (a DBC FaultCode name such as ``"Overtemperature"`` or its number): the power
        stage turns off and the shaft coasts; a FaultReset command clears it, unless ``persist``
        (the cause stays: the drive stays faulted until :meth:`clear_fault_cause` and a reset).
        Returns the instant it faulted (:meth:`now`'s clock): frames stamped after it show it."""
        code = self._fault_code(fault)
        with self._lock:
            t = self._sync()
            self._change(t, self._set_state(FAULT, code))
            if persist:
                self._fault_cause = code
            return t

    def clear_fault_cause(self) -> None:
        """The persistent fault's cause is gone; the fault itself stays until a FaultReset."""
        with self._lock:
            self._sync()
            self._fault_cause = 0

    def _fault_code(self, fault: str | int) -> int:
        choices: dict[int, Any] = self._st.get_signal_by_name("FaultCode").choices or {}
        if isinstance(fault, int):
            if fault == 0 or (choices and fault not in choices):
                raise DriveSimError(f"fault code {fault} is not a DBC fault "
                                    f"({', '.join(f'{k} {v}' for k, v in choices.items() if k)})")
            return fault
        for k, v in choices.items():
            if str(v).lower() == fault.lower() and k:
                return int(k)
        raise DriveSimError(f"fault '{fault}' is not in the DBC "
                            f"({', '.join(str(v) for k, v in choices.items() if k)})")

    def stop_heartbeat(self) -> None:
        """The heartbeat stops; feedback and status go on (a half-dead node)."""
        with self._lock:
            self._sync()
            self._heartbeat = False

    def go_silent(self) -> None:
        """Send nothing any more (a dead node); commands are still received and logged."""
        with self._lock:
            self._sync()
            self._silent = True

    def resume(self) -> None:
        """Undo :meth:`stop_heartbeat` and :meth:`go_silent`."""
        with self._lock:
            self._sync()
            self._heartbeat = True
            self._silent = False

    # -- the loop ----------------------------------------------------------------------------------
    def _run(self) -> None:
        assert self._bus is not None
        while not self._stop.is_set():
            with self._lock:
                due = self._next_due()
            try:
                msg = self._bus.recv(timeout=max(0.0, due - self.now()))
            except (can.CanError, ValueError, OSError):
                return                          # the bus went away: nothing left to answer
            with self._lock:
                if msg is None:                 # nothing queued: send what is due
                    self._catch_up(max(self.now(), self._t_done))
                    continue
                t = self._bus_time(msg)
                self._catch_up(t)               # frames owed before the message, first
                self._on_frame(msg, t)

    def _next_due(self) -> float:
        if self._t_grid is None:
            return self.now() + self.period_s
        return min(self._t_grid + self._k_fb * self.period_s,
                   self._t_grid + self._k_hb * self.heartbeat_period_s)

    def _bus_time(self, msg: can.Message) -> float:
        """The instant a received frame acts at: its bus timestamp when that is on this clock
        (the virtual bus and hardware adapters stamp UNIX time), never before what was already
        reported and never in the future."""
        now = self.now()
        ts = float(msg.timestamp or 0.0)
        t = min(ts, now) if abs(now - ts) < MAX_BACKLOG_S else now
        return max(t, self._t_done)

    def _catch_up(self, t: float) -> None:
        """Send every cyclic frame due up to ``t`` (each with the state at its own instant), and
        apply the drive's own timed events up to ``t``."""
        while self._t_grid is not None:
            t_fb = self._t_grid + self._k_fb * self.period_s
            t_hb = self._t_grid + self._k_hb * self.heartbeat_period_s
            t_next = min(t_fb, t_hb)
            if t_next > t:
                break
            if t - t_next > MAX_BACKLOG_S:      # stalled for long: skip what is too old
                first = t - MAX_BACKLOG_S - self._t_grid
                self._k_fb = max(self._k_fb, math.ceil(first / self.period_s))
                self._k_hb = max(self._k_hb, math.ceil(first / self.heartbeat_period_s))
                continue
            self._timed_events(t_next)
            if t_fb <= t_hb:
                self._k_fb += 1
                self._send_cycle(t_fb)
            else:
                self._k_hb += 1
                self._send_heartbeat(t_hb)
            self._t_done = max(self._t_done, t_next)
        self._timed_events(t)
        self._t_done = max(self._t_done, t)

    def _timed_events(self, t: float) -> None:
        if self.command_timeout_s and self.state in (RUNNING, STOPPING):
            t_fault = self._last_command + self.command_timeout_s
            if t_fault <= t:
                self._change(max(t_fault, self._segment.t0),
                             self._set_state(FAULT, self._fault_code("CommandTimeout")))

    def _on_command(self, msg: can.Message, t: float) -> None:
        try:
            d: Any = self._cmd.decode(bytes(msg.data), decode_choices=False)
        except Exception:  # noqa: BLE001 - a malformed frame from another node is not ours to crash on
            return
        rc = ReceivedCommand(t, float(d["SpeedSetpoint"]), float(d["Acceleration"]),
                             bool(d["Enable"]), bool(d["QuickStop"]), bool(d["FaultReset"]))
        self.commands.append(rc)
        self._last_command = t

        def mutate() -> None:
            self.target_rpm = max(-self.max_speed_rpm, min(self.max_speed_rpm, rc.speed_rpm))
            self.accel_rpm_s = rc.accel_rpm_s
            self.enable = rc.enable
            self.quick_stop = rc.quick_stop
            if rc.fault_reset and not self._fault_reset and self.state == FAULT \
                    and not self._fault_cause:
                self.state, self.fault_code = DISABLED, 0
            self._fault_reset = rc.fault_reset
            self._transition(self._segment.at(t).speed_rpm)
        self._change(t, mutate)

    def _transition(self, speed_rpm: float) -> None:
        s = self.state
        if s == FAULT:
            return
        if self.quick_stop:
            # Quick stop brakes to rest whatever Enable says; Enable then decides whether the
            # drive holds (Ready) or switches its power stage off (Disabled).
            if s in (RUNNING, STOPPING):
                self.state = STOPPING
            else:
                self.state = READY if self.enable else DISABLED
        elif not self.enable:
            self.state = DISABLED
        elif s in (DISABLED, READY):
            self.state = RUNNING
        elif s == STOPPING and abs(speed_rpm) < _STOPPED_RPM:
            self.state = RUNNING

    def _send_cycle(self, t: float) -> None:
        p = self._segment.at(t)
        if self.state == STOPPING and abs(p.speed_rpm) < _STOPPED_RPM:
            # the drive checks for rest once per cycle, as a real one does
            self._change(t, self._set_state(READY if self.enable else DISABLED))
            p = self._segment.at(t)
        self._counter = (self._counter + 1) & 0xFF
        if self._silent or self.nmt_state != NMT_OPERATIONAL:
            return
        goal = self.target_rpm if self.state == RUNNING else 0.0
        reached = self.state in (RUNNING, READY) and abs(p.speed_rpm - goal) <= self.window_rpm
        torque = max(-_TORQUE_LIMIT_NM, min(_TORQUE_LIMIT_NM, self._torque(p)))
        st = self._st.encode({"State": self.state, "SetpointReached": int(reached),
                              "FaultActive": int(self.state == FAULT),
                              "FaultCode": self.fault_code, "RampSetpoint": round(p.ramp_rpm, 2),
                              "Counter": self._counter})
        fb = self._fb.encode({"ActualSpeed": round(p.speed_rpm, 2), "Torque": round(torque, 2),
                              "Counter": self._counter})
        # Status first: a host that makes one row per Feedback then merges this cycle's Status.
        self._put(t, self._st.frame_id, st)
        self._put(t, self._fb.frame_id, fb)

    def _send_heartbeat(self, t: float) -> None:
        if self._silent or not self._heartbeat:
            return
        self._send_heartbeat_frame(t, self.nmt_state)

    def _send_heartbeat_frame(self, t: float, state: int) -> None:
        """The CANopen heartbeat (or, with state 0, boot-up) frame: one byte, the NMT state."""
        self._put(t, 0x700, bytes((state & 0x7F,)))

    def _put(self, t: float, base_id: int, data: bytes) -> None:
        if self._bus is None:
            return
        try:
            self._bus.send(can.Message(timestamp=t, arbitration_id=base_id + self.node_id,
                                       data=data, is_extended_id=False))
        except can.CanError:
            pass                # a full or closed bus drops the frame, as a real node would


def start(*, dbc: str | Path, interface: str = "virtual", channel: str = "orbitrig-drive",
          node_id: int = 1, bitrate: int | None = None, **options: object) -> SimulatedDrive:
    """Entry point ``orbitrig.simulators:drive``: a started :class:`SimulatedDrive`."""
    return SimulatedDrive(dbc, interface=interface, channel=channel, node_id=node_id,
                          bitrate=bitrate, **options).start()  # type: ignore[arg-type]

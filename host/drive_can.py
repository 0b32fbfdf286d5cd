"""The rig drive over CAN (python-can), its messages described by ``host/data/drive.dbc``.

:class:`Drive` sets the shaft speed, ramps it, stops the drive, streams telemetry and supervises
the drive's heartbeat: when no Heartbeat frame arrives for ``heartbeat_timeout_s`` the drive is
declared lost (:class:`DriveHeartbeatLost`, latched) and a safe stop request (QuickStop: brake
to rest; Enable off: then switch the power stage off; setpoint 0) is sent, and repeated every
heartbeat cycle while the heartbeat stays missing. Every frame is encoded
and decoded with cantools from the DBC; the frame id on the bus is the DBC's base id plus the
drive's node id (CANopen style), so one DBC serves every node. The heartbeat is CANopen's
(one byte, the NMT state); a drive that reports PreOperational or Stopped is sent an NMT Start.
:class:`~orbitrig.host.drive_cia402.CiA402Drive` is the same interface for a CANopen CiA 402
drive; the telemetry, latching, waiting and supervision here serve both.

Units: the Python interface is SI (rad/s, rad/s², N·m, s); the wire carries rpm (the drive's own
unit, as the DBC says), converted here at the edge. From the first command on, the latest
command is sent again every ``command_period_s`` (the DBC's Command cycle time, 50 ms), so a
drive with a command watchdog keeps running while this object is open; the drive holds the last
one after :meth:`Drive.close`, so a one-shot ``orbitrig drive set-speed`` leaves it running.
A command that cannot be sent by the refresh (a bus-off adapter), or an error frame reporting
bus-off, latches :class:`DriveBusError`.

Time: a sample's ``time_s`` is its Feedback frame's timestamp (python-can stamps UNIX seconds,
in hardware where the adapter can; the simulated drive stamps the instant its values hold), so
settling and telemetry are judged on the drive's own timeline, not on when this process got
round to reading the frame. An adapter whose stamps are on another clock is shifted onto the
host clock at the first frame; one without stamps gets the reception time. Deadlines
(``timeout_s``) and heartbeat supervision run on the host's monotonic clock.

Latching: a fault is latched from the sample that reports it, before that sample is published,
so once :class:`DriveFault` is visible :meth:`Drive.status` already shows it, and keeps showing
it until :meth:`Drive.reset_fault` succeeds. A reset succeeds only on a sample stamped after the
reset was asked that shows no fault (and, after a heartbeat loss, after a heartbeat stamped
after it), so a status the drive sent before it saw the reset never clears anything.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from importlib.metadata import entry_points
from pathlib import Path
from typing import Any, cast

import can
import cantools

from orbitrig.host.drive_defaults import RAD_S_PER_RPM as RAD_S_PER_RPM
from orbitrig.host.drive_defaults import SIMULATED_DRIVE_TIMEOUT_S as SIMULATED_DRIVE_TIMEOUT_S
from orbitrig.host.errors import (DriveBusError, DriveError, DriveFault, DriveHeartbeatLost,
                                  DriveTimeout)

DBC_PATH = Path(__file__).with_name("data") / "drive.dbc"
SIMULATOR_GROUP = "orbitrig.simulators"
_FAULT_STATE = 4                  # the DBC's State "Fault"
_SAME_CLOCK_S = 60.0              # frame stamps this close to the host clock are on it
_RECENT_SAMPLES = 4096            # samples a waiter can still catch up on (~40 s at 10 ms)
_RECV_POLL_S = 0.05               # the receive thread's longest wait (how fast close() ends it)
_CAN_ERR_BUSOFF = 0x40            # error-frame class bit of bus-off (SocketCAN's CAN_ERR_BUSOFF)
_NMT_PRE_OPERATIONAL, _NMT_STOPPED = 127, 4


@dataclass(frozen=True)
class DriveSample:
    """The drive's telemetry at one instant (SI units; ``time_s`` UNIX s, the frame's stamp)."""

    time_s: float
    speed_rad_s: float
    setpoint_rad_s: float
    torque_nm: float
    state: str
    state_code: int
    fault: str
    fault_code: int
    setpoint_reached: bool
    profile_state: str = ""        # the CiA 402 state name, for a CiA 402 drive

    @property
    def speed_rpm(self) -> float:
        """Measured speed in rpm (for people)."""
        return self.speed_rad_s / RAD_S_PER_RPM

    def as_dict(self) -> dict[str, Any]:
        """Plain form for JSON output."""
        d = dict(self.__dict__)
        d["speed_rpm"] = self.speed_rpm
        return d


def rpm(value_rpm: float) -> float:
    """rpm → rad/s."""
    return value_rpm * RAD_S_PER_RPM


@dataclass
class _Reset:
    """A :meth:`Drive.reset_fault` in progress: what it waits for, filled in the bus thread."""

    t_asked: float                       # host clock (UNIX s) when the reset was asked
    need_heartbeat: bool
    heartbeat_back: bool = False
    latest: DriveSample | None = None    # the latest sample stamped after t_asked
    done: DriveSample | None = None      # the sample that cleared it


class Drive:
    """A rig drive node on a CAN bus. Use as a context manager or call :meth:`open`/:meth:`close`.

    ``heartbeat_timeout_s`` defaults to 5 × the DBC's Heartbeat cycle time; ``online_timeout_s``
    is how long :meth:`open` waits for the first heartbeat and status; ``command_period_s``
    (default: the DBC's Command cycle time) is how often the latest command is sent again."""

    protocol = "dbc"

    def __init__(self, interface: str = "virtual", channel: str = "orbitrig-drive",
                 node_id: int = 1, bitrate: int | None = None, *, dbc: str | Path = DBC_PATH,
                 heartbeat_timeout_s: float | None = None, online_timeout_s: float = 1.0,
                 command_period_s: float | None = None,
                 bus: can.BusABC | None = None) -> None:
        if not 1 <= node_id <= 127:
            raise DriveError(f"drive node_id must be 1..127, got {node_id}")
        self.interface, self.channel = interface, channel
        self.node_id, self.bitrate = node_id, bitrate
        hb_cycle, cmd_cycle = self._load(dbc)
        self.heartbeat_period_s = hb_cycle
        self.heartbeat_timeout_s = heartbeat_timeout_s or 5.0 * hb_cycle
        self.online_timeout_s = online_timeout_s
        self.command_period_s = command_period_s or cmd_cycle
        if not self.command_period_s > 0:
            raise DriveError(f"{self.where}: command_period_s must be > 0")
        self._bus = bus
        self._own_bus = bus is None
        self._receiver: threading.Thread | None = None
        # Everything the bus thread updates is guarded by this (re-entrant) condition.
        self._cond = threading.Condition()
        self._status: dict[str, Any] | None = None
        self._sample: DriveSample | None = None
        self._recent: deque[DriveSample] = deque(maxlen=_RECENT_SAMPLES)
        self._n_samples = 0
        self._last_hb: float | None = None       # host monotonic time the last heartbeat came
        # host monotonic time up to which every queued frame has been read (None: the receive
        # thread is gone, so supervision falls back to the plain host clock)
        self._read_up_to: float | None = time.monotonic()
        self._clock_offset: float | None = None  # frame stamp → host clock (nan: no stamps)
        self._reset: _Reset | None = None
        self._subscribers: list[Callable[[DriveSample], None]] = []
        self._error_callbacks: list[Callable[[DriveError], None]] = []
        self.error: DriveError | None = None
        self._cmd: dict[str, float] = {"SpeedSetpoint": 0.0, "Acceleration": 0, "Enable": 0,
                                       "QuickStop": 0, "FaultReset": 0, "Counter": 0}
        self._commanded = False                   # a command was given: refresh it
        self._nmt_start_at = -math.inf            # host monotonic time of the last NMT Start
        self._send_lock = threading.RLock()
        self._closing = threading.Event()
        self._supervisor: threading.Thread | None = None
        self.stop_requests = 0

    def _load(self, dbc: str | Path) -> tuple[float, float]:
        """Read the DBC; returns the Heartbeat and Command cycle times, s."""
        try:
            db = cantools.database.load_file(str(dbc))
            if not isinstance(db, cantools.database.can.Database):
                raise TypeError("a diagnostics database, not a CAN one")
            self._m = {n: db.get_message_by_name(n)
                       for n in ("Command", "Feedback", "Status", "Heartbeat")}
        except (OSError, KeyError, TypeError,
                cantools.database.UnsupportedDatabaseFormatError) as exc:
            raise DriveError(f"{dbc}: not a usable drive DBC ({exc}); it needs Command, Feedback,"
                             " Status and Heartbeat messages") from None
        self.db: cantools.database.can.Database | None = db
        st = self._m["Status"]
        self._state_names = {int(k): str(v) for k, v in
                             (st.get_signal_by_name("State").choices or {}).items()}
        self._fault_names = {int(k): str(v) for k, v in
                             (st.get_signal_by_name("FaultCode").choices or {}).items()}
        self._ids = {self._m[n].frame_id + self.node_id: n
                     for n in ("Feedback", "Status", "Heartbeat")}
        return ((self._m["Heartbeat"].cycle_time or 100) / 1000.0,
                (self._m["Command"].cycle_time or 50) / 1000.0)

    @classmethod
    def from_rig(cls, drive: Any, **kwargs: Any) -> Drive:
        """A drive for a rig file's ``[drive]`` section (``orbitrig.fpga.rig.Drive``): called
        on :class:`Drive`, the class its ``protocol`` names (a
        :class:`~orbitrig.host.drive_cia402.CiA402Drive` for ``cia402``)."""
        if cls is Drive:
            from orbitrig.host.drive_select import drive_from_rig
            return drive_from_rig(drive, **kwargs)
        return cls(drive.can_interface, drive.can_channel, drive.node_id,
                   getattr(drive, "bitrate", None), **kwargs)

    @property
    def where(self) -> str:
        """Bus and node, for messages."""
        return f"drive node {self.node_id} on {self.interface}:{self.channel}"

    # -- life --------------------------------------------------------------------------------
    def open(self) -> Drive:
        """Open the bus, start listening and supervising, wait until the drive is online."""
        if self._bus is None:
            kw: dict[str, Any] = {"interface": self.interface, "channel": self.channel}
            if self.bitrate:
                kw["bitrate"] = self.bitrate
            try:
                self._bus = can.Bus(**kw)
            except (can.CanError, ValueError, OSError, ImportError) as exc:
                msg = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
                raise DriveError(f"{self.where}: cannot open the CAN bus ({msg}); check "
                                 "[drive].can_interface and can_channel") from None
        self._closing.clear()
        self._receiver = threading.Thread(target=self._receive, args=(self._bus,),
                                          name="drive-receive", daemon=True)
        self._receiver.start()
        self._supervisor = threading.Thread(target=self._supervise, name="drive-supervisor",
                                            daemon=True)
        self._supervisor.start()
        try:
            self._bring_up()
            self.wait_online(self.online_timeout_s)
        except BaseException:
            self.close()
            raise
        return self

    def _bring_up(self) -> None:
        """Protocol steps between opening the bus and the first sample (here none: the NMT
        Start a pre-operational drive needs is sent when its heartbeat says so)."""

    def close(self) -> None:
        """Stop listening and release the bus (the drive keeps its last command)."""
        self._closing.set()
        if self._supervisor is not None:
            self._supervisor.join(timeout=2.0)
            self._supervisor = None
        if self._receiver is not None:
            self._receiver.join(timeout=2.0)
            self._receiver = None
        if self._own_bus and self._bus is not None:
            self._bus.shutdown()
            self._bus = None

    def __enter__(self) -> Drive:
        return self.open()

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- receiving -----------------------------------------------------------------------------
    def _frame_time(self, msg: can.Message) -> float:
        """The frame's instant on the host clock (UNIX s); the policy is set by the first frame."""
        now = time.time()
        ts = float(msg.timestamp or 0.0)
        if self._clock_offset is None:
            if ts <= 0.0:
                self._clock_offset = math.nan           # the adapter does not stamp
            else:
                self._clock_offset = 0.0 if abs(now - ts) <= _SAME_CLOCK_S else now - ts
        if math.isnan(self._clock_offset) or ts <= 0.0:
            return now
        return ts + self._clock_offset

    def _receive(self, bus: can.BusABC) -> None:
        """The bus thread: read frames in order, and note when the queue was drained."""
        try:
            while not self._closing.is_set():
                t_before = time.monotonic()
                msg = bus.recv(timeout=0)
                if msg is None:
                    # nothing queued at t_before or later: every frame sent before is read
                    self._read_up_to = t_before
                    msg = bus.recv(timeout=_RECV_POLL_S)
                if msg is None:
                    continue
                if msg.is_error_frame:
                    self._on_error_frame(msg)
                else:
                    self._on_message(msg)
        except (can.CanError, OSError, ValueError):
            pass                                 # the bus went away (closed, adapter gone)
        finally:
            self._read_up_to = None              # supervision falls back to the host clock

    def _on_error_frame(self, msg: can.Message) -> None:
        """An error frame (SocketCAN-style class bits in the id): bus-off is latched."""
        if msg.arbitration_id & _CAN_ERR_BUSOFF:
            with self._cond:
                self._latch_bus_error("the CAN adapter reports bus-off")
                self._cond.notify_all()

    def _latch_bus_error(self, what: str) -> None:
        if not isinstance(self.error, (DriveBusError, DriveHeartbeatLost)):
            self._latch(DriveBusError(f"{self.where}: {what}; the drive's own watchdog stops "
                                      "it; check the CAN cabling, termination and bit rate"))

    def _nmt_start(self) -> None:
        """Send NMT Start to this node (at most once per heartbeat period)."""
        now = time.monotonic()
        if now - self._nmt_start_at < self.heartbeat_period_s or self._bus is None:
            return
        self._nmt_start_at = now
        try:
            self._bus.send(can.Message(arbitration_id=0, data=bytes((0x01, self.node_id)),
                                       is_extended_id=False), timeout=0.1)
        except can.CanError:
            pass                    # tried again at the next heartbeat that says so

    def _on_message(self, msg: can.Message) -> None:
        name = self._ids.get(msg.arbitration_id)
        if name is None or msg.is_extended_id or msg.is_error_frame:
            return
        try:
            # the drive's messages are not multiplexed: each decodes to one signal → value dict
            d = cast("dict[str, Any]",
                     self._m[name].decode(bytes(msg.data), decode_choices=False))
        except Exception:        # noqa: BLE001 - a malformed frame is skipped, not fatal
            return
        with self._cond:
            t = self._frame_time(msg)
            if name == "Heartbeat":
                self._last_hb = time.monotonic()
                if self._reset is not None and t >= self._reset.t_asked:
                    self._reset.heartbeat_back = True
                if int(d["NodeState"]) in (_NMT_PRE_OPERATIONAL, _NMT_STOPPED):
                    self._nmt_start()
            elif name == "Status":
                self._status = d
            elif name == "Feedback" and self._status is not None:
                st = self._status
                self._publish(self._make_sample(t, d, st),
                              bool(st["FaultActive"]) or int(st["State"]) == _FAULT_STATE)
            self._cond.notify_all()

    def _make_sample(self, t: float, fb: dict[str, Any], st: dict[str, Any]) -> DriveSample:
        sc, fc = int(st["State"]), int(st["FaultCode"])
        return DriveSample(
            time_s=t, speed_rad_s=float(fb["ActualSpeed"]) * RAD_S_PER_RPM,
            setpoint_rad_s=float(st["RampSetpoint"]) * RAD_S_PER_RPM,
            torque_nm=float(fb["Torque"]), state=self._state_names.get(sc, str(sc)),
            state_code=sc, fault=self._fault_names.get(fc, str(fc)), fault_code=fc,
            setpoint_reached=bool(st["SetpointReached"]))

    def _publish(self, s: DriveSample, faulted: bool) -> None:
        """Latch or clear faults from the sample, then make it visible (under the lock)."""
        if faulted and self.error is None:
            self._latch(DriveFault(f"{self.where}: drive fault {self._code(s.fault_code)} "
                                   f"{s.fault}; clear "
                                   "the cause, then `orbitrig drive reset` or "
                                   "Drive.reset_fault()", s.fault_code, s.fault))
        r = self._reset
        if r is not None and r.done is None and s.time_s >= r.t_asked:
            r.latest = s
            hb_needed = r.need_heartbeat or isinstance(self.error, DriveHeartbeatLost)
            if not faulted and (r.heartbeat_back or not hb_needed):
                self.error = None
                r.done = s
        self._sample = s
        self._recent.append(s)
        self._n_samples += 1
        self._call(self._subscribers, s)

    @staticmethod
    def _code(code: int) -> str:
        """A fault code as messages show it (the DBC's FaultCode: decimal)."""
        return str(code)

    def _latch(self, err: DriveError) -> None:
        self.error = err
        self._call(self._error_callbacks, err)

    @staticmethod
    def _call(callbacks: list[Callable[[Any], None]], arg: Any) -> None:
        """Call each callback; one that raises is dropped (it must not stop the bus thread)."""
        for cb in list(callbacks):
            try:
                cb(arg)
            except Exception:   # noqa: BLE001 - the callback's own bug, not the drive's
                callbacks.remove(cb)

    def _supervise(self) -> None:
        tick = min(self.heartbeat_timeout_s / 4.0, self.command_period_s / 2.0, 0.05)
        last_stop = last_refresh = -math.inf
        while not self._closing.wait(tick):
            # Decide and send under the lock: a reset that saw the heartbeat come back is never
            # followed by a stop request decided before it.
            with self._cond:
                hb = self._last_hb
                now = time.monotonic()
                if self._commanded and now - last_refresh >= self.command_period_s:
                    last_refresh = now
                    try:
                        self._send()            # the latest command, again (the watchdog's)
                    except DriveError as exc:
                        self._latch_bus_error(f"commands cannot be sent ({exc})")
                        self._cond.notify_all()
                # Judged on what has been read: a receive thread that runs late (a loaded
                # machine) has frames still queued, and a heartbeat may be among them.
                read = self._read_up_to if self._read_up_to is not None else now
                if hb is None or read - hb <= self.heartbeat_timeout_s:
                    continue
                if not isinstance(self.error, DriveHeartbeatLost):
                    self._latch(DriveHeartbeatLost(
                        f"{self.where}: no heartbeat for {read - hb:.2f} s "
                        f"(timeout {self.heartbeat_timeout_s:g} s); stop requested; check the "
                        "drive's power and the CAN cabling"))
                    self._cond.notify_all()
                if now - last_stop >= self.heartbeat_period_s:
                    try:
                        self._send(SpeedSetpoint=0.0, Acceleration=0, Enable=0, QuickStop=1,
                                   FaultReset=0)
                    except DriveError:
                        continue            # the bus is closing or full: try again next tick
                    self.stop_requests += 1
                    last_stop = now

    # -- telemetry -------------------------------------------------------------------------------
    def wait_online(self, timeout_s: float = 1.0) -> DriveSample:
        """Wait for a heartbeat and a first telemetry sample."""
        deadline = time.monotonic() + timeout_s
        with self._cond:
            while self._last_hb is None or self._sample is None:
                left = deadline - time.monotonic()
                if left <= 0:
                    what = "heartbeat" if self._last_hb is None else "feedback/status"
                    raise DriveError(f"{self.where}: no {what} within {timeout_s:g} s; check that"
                                     " the drive is powered, its node id and the bitrate")
                self._cond.wait(left)
            return self._sample

    def status(self) -> DriveSample:
        """The latest telemetry sample. While a :class:`DriveFault` is latched its ``fault`` and
        ``fault_code`` are the latched fault's, even if the drive no longer reports it."""
        with self._cond:
            if self._sample is None:
                raise DriveError(f"{self.where}: no telemetry yet; open the drive first")
            s, err = self._sample, self.error
            if isinstance(err, DriveFault) and s.fault_code == 0 and err.code:
                s = dataclasses.replace(s, fault=err.name, fault_code=err.code)
            return s

    def subscribe(self, callback: Callable[[DriveSample], None]) -> Callable[[], None]:
        """Call ``callback(sample)`` for every telemetry sample, in order. It runs in the bus
        thread with the drive's lock held, before any waiter sees the sample: keep it short and
        do not wait on the drive from it; one that raises is unsubscribed. Returns a function
        that unsubscribes."""
        with self._cond:
            self._subscribers.append(callback)

        def unsubscribe() -> None:
            with self._cond:
                if callback in self._subscribers:
                    self._subscribers.remove(callback)
        return unsubscribe

    def on_error(self, callback: Callable[[DriveError], None]) -> None:
        """Call ``callback(error)`` when a fault or a heartbeat loss is latched (in the bus or
        supervisor thread, lock held: keep it short)."""
        with self._cond:
            self._error_callbacks.append(callback)

    def check(self) -> None:
        """Raise the latched error, if any."""
        with self._cond:
            if self.error is not None:
                raise self.error

    def _follow(self, accept: Callable[[DriveSample], bool], timeout_s: float,
                allow_error: bool, expired: Callable[[DriveSample | None], DriveError]
                ) -> DriveSample:
        """Feed ``accept`` every sample, in order, from the latest one on, until it accepts one.
        Raises the latched error (unless ``allow_error``) or ``expired(latest)`` at the deadline."""
        deadline = time.monotonic() + timeout_s
        with self._cond:
            seen = max(0, self._n_samples - 1)
            while True:
                if self.error is not None and not allow_error:
                    raise self.error
                new = self._n_samples - seen
                if new > 0:
                    k = min(new, len(self._recent))
                    for s in itertools.islice(self._recent, len(self._recent) - k, None):
                        if accept(s):
                            return s
                    seen = self._n_samples
                left = deadline - time.monotonic()
                if left <= 0:
                    raise expired(self._sample)
                self._cond.wait(left)

    def wait_for(self, accept: Callable[[DriveSample], bool], *, timeout_s: float = 10.0,
                 what: str = "the awaited state", allow_error: bool = False) -> DriveSample:
        """The first sample, from the latest one on, for which ``accept(sample)`` is true.
        Raises :class:`DriveTimeout` naming ``what`` after ``timeout_s``, or the latched error."""
        def expired(s: DriveSample | None) -> DriveError:
            now = f"{s.state}, {s.speed_rpm:.1f} rpm" if s is not None else "no telemetry"
            return DriveTimeout(f"{self.where}: {what} not reported within {timeout_s:g} s "
                                f"(now {now})")
        return self._follow(accept, timeout_s, allow_error, expired)

    # -- commanding ------------------------------------------------------------------------------
    def _send(self, **changes: float) -> None:
        """Update the command with ``changes`` and send it (from then on also periodically)."""
        if self._bus is None:
            raise DriveError(f"{self.where}: not open")
        with self._send_lock:
            self._commanded = True
            self._cmd.update(changes)
            self._cmd["Counter"] = (int(self._cmd["Counter"]) + 1) & 0xFF
            data = self._m["Command"].encode(self._cmd)
            msg = can.Message(arbitration_id=self._m["Command"].frame_id + self.node_id,
                              data=data, is_extended_id=False)
            try:
                self._bus.send(msg, timeout=0.1)
            except can.CanError as exc:
                raise DriveError(f"{self.where}: cannot send a command ({exc}); check the bus")\
                    from None

    def _to_wire_rpm(self, speed_rad_s: float) -> float:
        sig = self._m["Command"].get_signal_by_name("SpeedSetpoint")
        v = speed_rad_s / RAD_S_PER_RPM
        if not math.isfinite(v) or (sig.maximum is not None and abs(v) > sig.maximum):
            raise DriveError(f"{self.where}: speed {v:.6g} rpm is outside the DBC range "
                             f"±{sig.maximum:g} rpm")
        return round(v, 2)

    def _to_wire_accel(self, accel_rad_s2: float | None) -> int:
        if accel_rad_s2 is None:
            return 0
        v = accel_rad_s2 / RAD_S_PER_RPM
        if not v > 0 or v > 65535:
            raise DriveError(f"{self.where}: acceleration must be 0 < a ≤ 65535 rpm/s, got "
                             f"{v:.6g} rpm/s")
        return max(1, int(round(v)))

    def set_speed(self, speed_rad_s: float, accel_rad_s2: float | None = None) -> None:
        """Enable the drive and command a speed (rad/s), ramped at ``accel_rad_s2`` (rad/s²;
        None: the drive's own limit). Raises the latched error if the drive faulted or was
        lost (checked and sent atomically with the heartbeat supervision)."""
        speed, accel = self._to_wire_rpm(speed_rad_s), self._to_wire_accel(accel_rad_s2)
        with self._cond:
            self.check()
            self._send(SpeedSetpoint=speed, Acceleration=accel, Enable=1, QuickStop=0,
                       FaultReset=0)

    def ramp(self, speed_rad_s: float, accel_rad_s2: float, *, tolerance_rad_s: float = 0.5,
             settle_s: float = 0.5, timeout_s: float | None = None) -> DriveSample:
        """Ramp to a speed at ``accel_rad_s2`` and wait until it has settled (see
        :meth:`wait_settled`); the default timeout is the ramp time plus 10 s."""
        start = self.status().speed_rad_s
        self.set_speed(speed_rad_s, accel_rad_s2)
        if timeout_s is None:
            timeout_s = abs(speed_rad_s - start) / accel_rad_s2 + settle_s + 10.0
        return self.wait_settled(speed_rad_s, tolerance_rad_s=tolerance_rad_s, settle_s=settle_s,
                                 timeout_s=timeout_s)

    def stop(self, decel_rad_s2: float | None = None, *, wait: bool = False,
             timeout_s: float = 30.0) -> DriveSample | None:
        """Bring the shaft to rest with a ramp (``decel_rad_s2``; None: the drive's limit); with
        ``wait``, wait until it is at rest and then disable the drive."""
        self._send(SpeedSetpoint=0.0, Acceleration=self._to_wire_accel(decel_rad_s2), QuickStop=0,
                   FaultReset=0)
        if not wait:
            return None
        s = self.wait_settled(0.0, tolerance_rad_s=rpm(1.0), settle_s=0.1, timeout_s=timeout_s,
                              allow_error=True)
        self.disable()
        return s

    def quick_stop(self) -> None:
        """Stop at once with the drive's maximum deceleration (allowed also after an error)."""
        self._send(SpeedSetpoint=0.0, Acceleration=0, QuickStop=1, FaultReset=0)

    def disable(self) -> None:
        """Turn the power stage off (the shaft coasts)."""
        self._send(SpeedSetpoint=0.0, Enable=0, QuickStop=0, FaultReset=0)

    def reset_fault(self, timeout_s: float = 1.0) -> DriveSample:
        """Clear a drive fault (disable, FaultReset pulse) and the latched error. Returns the
        first sample stamped after this call that shows no fault (after a heartbeat loss: that
        follows a heartbeat stamped after this call); the latched error is cleared with it, in
        the bus thread. Raises :class:`DriveHeartbeatLost` (no heartbeat back),
        :class:`DriveFault` (the drive still reports a fault) or :class:`DriveTimeout` (no
        status at all, and no fault latched) after ``timeout_s``."""
        with self._cond:
            r = _Reset(time.time(), isinstance(self.error, DriveHeartbeatLost))
            self._reset = r
        try:
            self._send(SpeedSetpoint=0.0, Enable=0, QuickStop=0, FaultReset=1)
            self._send(FaultReset=0)
            deadline = time.monotonic() + timeout_s
            with self._cond:
                while r.done is None:
                    left = deadline - time.monotonic()
                    if left <= 0:
                        raise self._reset_failed(r, timeout_s)
                    self._cond.wait(left)
                return r.done
        finally:
            with self._cond:
                if self._reset is r:
                    self._reset = None

    def _reset_failed(self, r: _Reset, timeout_s: float) -> DriveError:
        if (r.need_heartbeat or isinstance(self.error, DriveHeartbeatLost)) and \
                not r.heartbeat_back:
            return DriveHeartbeatLost(f"{self.where}: still no heartbeat after {timeout_s:g} s; "
                                      "check the drive's power and the CAN cabling")
        s = r.latest
        if s is None:                       # nothing stamped after the reset came: the latest
            err = self.error               # knowledge is the latched fault, if any
            if not isinstance(err, DriveFault):
                return DriveTimeout(f"{self.where}: no status from the drive within "
                                    f"{timeout_s:g} s after the reset; check the drive and the "
                                    "CAN cabling")
            code, name = err.code, err.name
        else:
            code, name = s.fault_code, s.fault
        return DriveFault(f"{self.where}: fault {self._code(code)} {name} still active after reset "
                          f"({timeout_s:g} s); clear its cause first", code, name)

    def wait_settled(self, speed_rad_s: float, *, tolerance_rad_s: float = 0.5,
                     settle_s: float = 0.5, timeout_s: float = 30.0,
                     allow_error: bool = False) -> DriveSample:
        """Wait until the measured speed has stayed within ``tolerance_rad_s`` of
        ``speed_rad_s`` for ``settle_s`` seconds of the drive's own time: every sample from the
        first in-tolerance one to the returned one (``time_s`` at least ``settle_s`` later) is
        in tolerance. Raises :class:`DriveTimeout` after ``timeout_s``, or the latched error."""
        since: list[float] = []

        def settled(s: DriveSample) -> bool:
            if abs(s.speed_rad_s - speed_rad_s) > tolerance_rad_s:
                since.clear()
                return False
            if not since:
                since.append(s.time_s)
            return s.time_s - since[0] >= settle_s

        def expired(s: DriveSample | None) -> DriveError:
            have = f"{s.speed_rpm:.1f} rpm" if s is not None else "no telemetry"
            return DriveTimeout(f"{self.where}: speed not settled at "
                                f"{speed_rad_s / RAD_S_PER_RPM:.1f} ± "
                                f"{tolerance_rad_s / RAD_S_PER_RPM:.1f} rpm within "
                                f"{timeout_s:g} s (now {have})")
        return self._follow(settled, timeout_s, allow_error, expired)



def start_simulated_drive(interface: str = "virtual", channel: str = "orbitrig-drive",
                          node_id: int = 1, **options: Any) -> Any:
    """Start the simulated drive of the ``orbitrig.simulators`` entry point ``drive`` on a bus
    (host does not import sim). Returns its object: ``close()``, ``inject_fault(name)``,
    ``stop_heartbeat()``, ``go_silent()``, ``resume()``."""
    eps = [ep for ep in entry_points(group=SIMULATOR_GROUP) if ep.name == "drive"]
    if not eps:
        raise DriveError(f"no simulated drive installed (entry point {SIMULATOR_GROUP}:drive); "
                         "reinstall orbitrig")
    try:
        return eps[0].load()(dbc=DBC_PATH, interface=interface, channel=channel,
                             node_id=node_id, **options)
    except ValueError as exc:   # the simulator's own parameter errors
        raise DriveError(f"simulated drive: {exc}") from None


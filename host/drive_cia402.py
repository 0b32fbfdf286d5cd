"""The rig drive as a CANopen CiA 402 drive in profile velocity mode (the ``canopen`` package).

:class:`CiA402Drive` has :class:`~orbitrig.host.drive_can.Drive`'s interface (set the speed, ramp,
stop, reset, telemetry, heartbeat supervision, latched errors) and speaks CANopen instead of the
DBC's messages. The object dictionary is ``host/data/cia402-drive.eds``: only standard CiA 301 and
CiA 402 objects, so it describes any drive that implements profile velocity mode; everything the
host relies on is configured by SDO when the drive is opened, not taken from the drive's defaults.

Opening (:meth:`CiA402Drive.open`):

1. wait for the drive's heartbeat (CiA 301: one byte, the NMT state; a boot-up message counts);
2. SDO configuration: heartbeat producer time 0x1017 (``heartbeat_period_s``), modes of operation
   0x6060 = 3 (profile velocity, checked in 0x6061), the PDOs (each one disabled, mapped, then
   enabled, as CiA 301 asks):

   ========  ==========================================================  =====================
   PDO       objects                                                     transmission
   ========  ==========================================================  =====================
   RPDO1     controlword 0x6040, target velocity 0x60FF                  host, every
                                                                         ``command_period_s``;
                                                                         event timer 0x1400:05
                                                                         = ``watchdog_s``
   RPDO2     profile acceleration 0x6083, profile deceleration 0x6084    host, with RPDO1
   TPDO2     torque actual 0x6077, velocity demand 0x606B, error 0x603F  drive, every 10 ms
   TPDO1     statusword 0x6041, velocity actual value 0x606C             drive, every 10 ms
   ========  ==========================================================  =====================

   and reads the motor rated torque 0x6076 (mN·m; 0x6077 is in per mille of it) and the maximum
   acceleration 0x60C5 (the ramp's slope when none is asked for);
3. NMT Start (the node goes operational and its PDOs flow); the first TPDO1 is the first sample.

RPDO1's event timer is the drive's command watchdog (CiA 301 deadline monitoring): a drive that
gets no RPDO1 for ``watchdog_s`` faults (EMCY 0x8250), so a host that dies cannot leave it
running. While this object is open the command goes out every ``command_period_s`` (a quarter of
the watchdog at most). :meth:`close` leaves the drive as it is; a drive that is enabled then gets
its watchdog switched off first (0x1400:05 = 0), so it holds the last command, as the DBC drive
does; ``orbitrig drive set-speed --hold`` runs a speed under the watchdog and stops at the end.

Commands become controlwords from the state the statusword reports, one CiA 402 transition at a
time: Shutdown (0x06) from Switch on disabled, then Enable operation (0x0F, through Switched on);
Quick stop 0x02; Fault reset 0x80 (a rising edge). Samples: ``state`` is the common name
(Disabled: Switch on disabled, Ready to switch on, Not ready; Ready: Switched on; Running:
Operation enabled; Stopping: Quick stop active; Fault: Fault, Fault reaction active) with
``state_code`` 0–4 as the DBC's State, ``profile_state`` the CiA 402 name, ``fault_code`` the
error code 0x603F (CiA 301/402 codes; the EMCY frame's code names the latched fault),
``setpoint_reached`` statusword bit 10 (target reached). Velocities are in ``velocity_unit_rpm``
rpm per unit (1: the drive works in rpm; set it from the drive's factor group / SI unit 0x60A9).
"""

from __future__ import annotations

import math
import time
from pathlib import Path
from typing import Any

import can
import canopen
from canopen.emcy import EmcyError
from canopen.sdo import SdoAbortedError, SdoCommunicationError

from orbitrig.host.drive_can import _FAULT_STATE, RAD_S_PER_RPM, Drive, DriveSample
from orbitrig.host.errors import DriveError

EDS_PATH = Path(__file__).with_name("data") / "cia402-drive.eds"
PROFILE_VELOCITY = 3
DEFAULT_WATCHDOG_S = 0.5
_TPDO_PERIOD_MS = 10
_SDO_TIMEOUT_S = 1.0               # per SDO answer (canopen's default 0.3 s is tight on a busy PC)

#: CiA 402 states from the statusword (mask, value, name, common state code).
_STATES = (
    (0x4F, 0x00, "Not ready to switch on", 0), (0x4F, 0x40, "Switch on disabled", 0),
    (0x6F, 0x21, "Ready to switch on", 0), (0x6F, 0x23, "Switched on", 1),
    (0x6F, 0x27, "Operation enabled", 2), (0x6F, 0x07, "Quick stop active", 3),
    (0x4F, 0x0F, "Fault reaction active", 4), (0x4F, 0x08, "Fault", 4))
_COMMON = {0: "Disabled", 1: "Ready", 2: "Running", 3: "Stopping", 4: "Fault"}

#: CiA 301 / CiA 402 error codes (EMCY, 0x603F) and their names.
ERROR_NAMES = {0x0000: "None", 0x1000: "Generic", 0x2310: "Overcurrent",
               0x3210: "Overvoltage", 0x3220: "Undervoltage", 0x4310: "Overtemperature",
               0x5000: "DeviceHardware", 0x6000: "DeviceSoftware", 0x7305: "EncoderLoss",
               0x8110: "CANOverrun", 0x8120: "CANErrorPassive", 0x8130: "HeartbeatError",
               0x8140: "BusOffRecovered", 0x8250: "CommandTimeout", 0x8400: "Overspeed",
               0x8611: "FollowingError", 0xFF00: "Manufacturer"}


def decode_statusword(sw: int) -> tuple[str, int]:
    """The CiA 402 state named by a statusword and its common state code (0–4)."""
    for mask, value, name, code in _STATES:
        if sw & mask == value:
            return name, code
    return f"statusword 0x{sw:04X}", 0


def error_name(code: int) -> str:
    """A CiA 301/402 error code's name (its class's where the code itself is not listed)."""
    if code in ERROR_NAMES:
        return ERROR_NAMES[code]
    for c in (code & 0xFFF0, code & 0xFF00, code & 0xF000):
        if c in ERROR_NAMES:
            return ERROR_NAMES[c]
    return f"0x{code:04X}"


class CiA402Drive(Drive):
    """A CiA 402 drive node in profile velocity mode (see the module docstring).

    ``velocity_unit_rpm``: rpm per velocity unit of 0x606B/0x606C/0x60FF (acceleration units
    are velocity units per second); ``watchdog_s``: the drive's command watchdog (0: off);
    ``heartbeat_period_s``: the producer heartbeat time the drive is given; the other
    arguments as :class:`~orbitrig.host.drive_can.Drive`'s."""

    protocol = "cia402"

    def __init__(self, interface: str = "virtual", channel: str = "orbitrig-drive",
                 node_id: int = 1, bitrate: int | None = None, *, eds: str | Path = EDS_PATH,
                 velocity_unit_rpm: float = 1.0, watchdog_s: float = DEFAULT_WATCHDOG_S,
                 heartbeat_period_s: float = 0.1, heartbeat_timeout_s: float | None = None,
                 online_timeout_s: float = 1.0, command_period_s: float | None = None,
                 bus: can.BusABC | None = None) -> None:
        if not velocity_unit_rpm > 0 or not math.isfinite(velocity_unit_rpm):
            raise DriveError(f"drive velocity_unit_rpm must be > 0, got {velocity_unit_rpm}")
        if not 0 <= watchdog_s <= 65.535:
            raise DriveError(f"drive watchdog_s must be 0 (off) .. 65.535 s, got {watchdog_s}")
        if not 0.001 <= heartbeat_period_s <= 65.535:
            raise DriveError(f"drive heartbeat period must be 0.001 .. 65.535 s, got "
                             f"{heartbeat_period_s}")
        self.unit = velocity_unit_rpm
        self.watchdog_s = watchdog_s
        self._hb_period = heartbeat_period_s
        self._eds = eds
        if command_period_s is None:
            command_period_s = min(0.05, watchdog_s / 4.0) if watchdog_s else 0.05
        super().__init__(interface, channel, node_id, bitrate, dbc=eds,
                         heartbeat_timeout_s=heartbeat_timeout_s,
                         online_timeout_s=online_timeout_s, command_period_s=command_period_s,
                         bus=bus)
        self._tpdo2: tuple[float, float, int] = (0.0, 0.0, 0)  # torque N·m, demand rpm, error
        self._statusword: int | None = None
        self._emcy_code = 0
        self._rated_torque_nm = 1.0
        self._max_accel_rpm_s = 0.0
        self._max_rpm = math.inf
        self._sent_cw: int | None = None
        self._configured = False
        self.nmt_state: str | None = None

    # -- the protocol ----------------------------------------------------------------------
    def _load(self, eds: str | Path) -> tuple[float, float]:
        try:
            self.node = canopen.RemoteNode(self.node_id, str(eds))
        except (OSError, ValueError, KeyError) as exc:
            raise DriveError(f"{eds}: not a usable EDS ({exc})") from None
        od = self.node.object_dictionary
        missing = [f"0x{i:04X}" for i in (0x1017, 0x1400, 0x1401, 0x1600, 0x1601, 0x1800,
                                          0x1801, 0x1A00, 0x1A01, 0x603F, 0x6040, 0x6041,
                                          0x6060, 0x6061, 0x606B, 0x606C, 0x6076, 0x6077,
                                          0x6083, 0x6084, 0x60C5, 0x60FF) if i not in od]
        if missing:
            raise DriveError(f"{eds}: the EDS lacks object(s) {', '.join(missing)} of a CiA 402 "
                             "drive in profile velocity mode")
        self.node.sdo.RESPONSE_TIMEOUT = _SDO_TIMEOUT_S
        self.network = canopen.Network()
        self.network.add_node(self.node)
        self.node.nmt.add_heartbeat_callback(self._on_heartbeat)
        self.node.emcy.add_callback(self._on_emcy)
        self.db = None
        return self._hb_period, 0.05

    @staticmethod
    def _code(code: int) -> str:
        """A CiA 301/402 error code as messages show it (hex)."""
        return f"0x{code:04X}"

    def _bring_up(self) -> None:
        assert self._bus is not None
        self.network.bus = self._bus
        deadline = time.monotonic() + self.online_timeout_s
        with self._cond:
            while self._last_hb is None:
                left = deadline - time.monotonic()
                if left <= 0:
                    raise DriveError(f"{self.where}: no heartbeat within "
                                     f"{self.online_timeout_s:g} s; check that the drive is "
                                     "powered, its node id and the bitrate")
                self._cond.wait(left)
        self._configure()
        self.node.nmt.send_command(0x01)                 # NMT Start
        self._configured = True

    def _sdo(self, what: str, index: int, sub: int | None = None,
             value: int | None = None) -> int:
        """One SDO transfer (write ``value``, or read); errors name the object."""
        var = self.node.sdo[index] if sub is None else self.node.sdo[index][sub]
        where = f"0x{index:04X}" + (f":{sub:02X}" if sub is not None else "")
        try:
            if value is None:
                return int(var.raw)
            var.raw = value
            return value
        except SdoAbortedError as exc:
            raise DriveError(f"{self.where}: the drive refused {what} ({where}: {exc}); is it a "
                             "CiA 402 drive with profile velocity mode?") from None
        except SdoCommunicationError as exc:
            raise DriveError(f"{self.where}: no SDO answer for {what} ({where}: {exc}); check "
                             "the node id, the bitrate and that the drive is powered") from None
        except (can.CanError, RuntimeError) as exc:
            raise DriveError(f"{self.where}: cannot send the SDO request for {what} "
                             f"({exc})") from None

    def _configure(self) -> None:
        """SDO configuration (see the module docstring)."""
        n = self.node_id
        self._sdo("the heartbeat producer time", 0x1017, None, round(self._hb_period * 1000))
        self._sdo("profile velocity mode", 0x6060, None, PROFILE_VELOCITY)
        mode = self._sdo("the mode display", 0x6061)
        if mode != PROFILE_VELOCITY:
            raise DriveError(f"{self.where}: the drive reports mode of operation {mode}, not "
                             f"{PROFILE_VELOCITY} (profile velocity); it does not support it")
        maps = (
            (self.node.rpdo[1], 0x200, (0x6040, 0x60FF), None),
            (self.node.rpdo[2], 0x300, (0x6083, 0x6084), None),
            (self.node.tpdo[2], 0x280, (0x6077, 0x606B, 0x603F), _TPDO_PERIOD_MS),
            (self.node.tpdo[1], 0x180, (0x6041, 0x606C), _TPDO_PERIOD_MS))
        for pdo, base, objects, event_ms in maps:
            pdo.read(from_od=True)                      # the layout, without SDO traffic
            pdo.clear()
            for index in objects:
                pdo.add_variable(index)
            pdo.cob_id = base + n
            pdo.trans_type = 255
            pdo.inhibit_time = None
            pdo.event_timer = event_ms
            pdo.enabled = True
            try:
                pdo.save()
            except SdoAbortedError as exc:
                raise DriveError(f"{self.where}: the drive refused the mapping of {pdo.name} "
                                 f"({exc}); it must map {', '.join(f'0x{i:04X}' for i in objects)}"
                                 ) from None
            except SdoCommunicationError as exc:
                raise DriveError(f"{self.where}: no SDO answer while mapping {pdo.name} "
                                 f"({exc})") from None
        self._tpdo = (self.node.tpdo[1], self.node.tpdo[2])
        self._rpdo = (self.node.rpdo[1], self.node.rpdo[2])
        self.node.tpdo[2].add_callback(self._on_tpdo2)
        self.node.tpdo[1].add_callback(self._on_tpdo1)
        self._sdo("the command watchdog (RPDO1 event timer)", 0x1400, 5,
                  round(self.watchdog_s * 1000))
        self._rated_torque_nm = max(1, self._sdo("the rated torque", 0x6076)) / 1000.0
        self._max_accel_rpm_s = self._sdo("the maximum acceleration", 0x60C5) * self.unit
        self._max_rpm = self._sdo("the maximum profile velocity", 0x607F) * self.unit

    def close(self) -> None:
        """Release the bus; an enabled drive first has its watchdog switched off, so it holds
        the last command (see the module docstring)."""
        try:
            if self._configured and self._bus is not None and self.watchdog_s and \
                    self._statusword is not None and \
                    decode_statusword(self._statusword)[1] == 2 and self.error is None:
                self._sdo("switching the command watchdog off", 0x1400, 5, 0)
        except DriveError:
            pass                    # the drive's watchdog then stops it: the safe side
        finally:
            self._configured = False
            super().close()

    # -- receiving ---------------------------------------------------------------------------
    def _on_message(self, msg: can.Message) -> None:
        if msg.is_extended_id or msg.is_remote_frame:
            return
        # canopen routes the node's frames: SDO answers, heartbeat, EMCY, the TPDOs
        self.network.notify(msg.arbitration_id, bytearray(msg.data),
                            float(msg.timestamp or 0.0))

    def _on_heartbeat(self, state: int) -> None:
        names = {0: "BOOT-UP", 4: "STOPPED", 5: "OPERATIONAL", 127: "PRE-OPERATIONAL"}
        with self._cond:
            self._last_hb = time.monotonic()
            self.nmt_state = names.get(state, str(state))
            if self._reset is not None and time.time() >= self._reset.t_asked:
                self._reset.heartbeat_back = True
            if self._configured and state in (0, 4, 127):
                # the node left operational (a reset or an NMT command of another master):
                # its PDOs stop; after a boot-up its configuration is gone
                if state == 0:
                    self._latch(DriveError(f"{self.where}: the drive restarted (boot-up "
                                           "message); reopen it to configure it again"))
                else:
                    self.node.nmt.send_command(0x01)
            self._cond.notify_all()

    def _on_emcy(self, err: EmcyError) -> None:
        with self._cond:
            self._emcy_code = int(err.code)

    def _on_tpdo2(self, pdo: Any) -> None:
        torque = int(pdo[0x6077].raw) * self._rated_torque_nm / 1000.0
        self._tpdo2 = (torque, int(pdo[0x606B].raw) * self.unit, int(pdo[0x603F].raw))

    def _on_tpdo1(self, pdo: Any) -> None:
        sw, v = int(pdo[0x6041].raw), int(pdo[0x606C].raw)
        with self._cond:
            t = self._frame_time(can.Message(timestamp=pdo.timestamp or 0.0))
            self._statusword = sw
            torque, demand, code = self._tpdo2
            name, common = decode_statusword(sw)
            faulted = common == _FAULT_STATE or bool(sw & 0x08)
            if faulted and not code:
                code = self._emcy_code
            s = DriveSample(time_s=t, speed_rad_s=v * self.unit * RAD_S_PER_RPM,
                            setpoint_rad_s=demand * RAD_S_PER_RPM, torque_nm=torque,
                            state=_COMMON[common], state_code=common,
                            fault=error_name(code) if code else "None", fault_code=code,
                            setpoint_reached=bool(sw & 0x0400) and common == 2,
                            profile_state=name)
            self._publish(s, faulted)
            if self._commanded:
                self._step()                    # the next CiA 402 transition, at once
            self._cond.notify_all()

    # -- commanding --------------------------------------------------------------------------
    def _controlword(self) -> int:
        """The controlword for the wanted command from the state the drive reports."""
        c = self._cmd
        if c["FaultReset"]:
            return 0x80
        if c["QuickStop"]:
            return 0x02
        if not c["Enable"]:
            return 0x06
        state = decode_statusword(self._statusword or 0)[0]
        if state in ("Ready to switch on", "Switched on", "Operation enabled"):
            return 0x0F
        return 0x06                                  # Switch on disabled → Ready to switch on

    def _step(self) -> None:
        cw = self._controlword()
        if cw != self._sent_cw:
            try:
                self._transmit(cw)
            except DriveError:
                pass                                 # the refresh reports a dead bus

    def _send(self, **changes: float) -> None:
        if self._bus is None or not self._configured:
            raise DriveError(f"{self.where}: not open")
        with self._send_lock:
            self._commanded = True
            self._cmd.update(changes)
            self._transmit(self._controlword())

    def _transmit(self, cw: int) -> None:
        with self._send_lock:
            c = self._cmd
            accel = float(c["Acceleration"]) or self._max_accel_rpm_s
            r1, r2 = self._rpdo
            r1[0x6040].raw = cw
            r1[0x60FF].raw = int(round(float(c["SpeedSetpoint"]) / self.unit))
            units = max(1, int(round(accel / self.unit)))
            r2[0x6083].raw = units
            r2[0x6084].raw = units
            try:
                r2.transmit()
                r1.transmit()
            except (can.CanError, RuntimeError) as exc:
                raise DriveError(f"{self.where}: cannot send a command ({exc}); check the "
                                 "bus") from None
            self._sent_cw = cw

    def _to_wire_rpm(self, speed_rad_s: float) -> float:
        v = speed_rad_s / RAD_S_PER_RPM
        if not math.isfinite(v) or abs(v) > self._max_rpm:
            raise DriveError(f"{self.where}: speed {v:.6g} rpm is above the drive's max profile "
                             f"velocity (0x607F: {self._max_rpm:g} rpm)")
        return v

    def reset_fault(self, timeout_s: float = 1.0) -> DriveSample:
        """Clear a drive fault (Fault reset, a rising edge of controlword bit 7) and the
        latched error; see :meth:`Drive.reset_fault`."""
        with self._cond:
            self._emcy_code = 0
        return super().reset_fault(timeout_s)


def start_simulated_cia402(interface: str, channel: str, node_id: int,
                           **options: Any) -> Any:
    """Start the simulated CiA 402 drive of the ``orbitrig.simulators`` entry point
    ``drive-cia402`` (host does not import sim) with this EDS."""
    from importlib.metadata import entry_points

    eps = [ep for ep in entry_points(group="orbitrig.simulators") if ep.name == "drive-cia402"]
    if not eps:
        raise DriveError("no simulated CiA 402 drive installed (entry point "
                         "orbitrig.simulators:drive-cia402); reinstall orbitrig")
    try:
        return eps[0].load()(eds=EDS_PATH, interface=interface, channel=channel,
                             node_id=node_id, **options)
    except ValueError as exc:
        raise DriveError(f"simulated drive: {exc}") from None


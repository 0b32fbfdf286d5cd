"""A simulated CiA 402 drive in profile velocity mode, a CANopen node on a python-can bus.

The node's object dictionary is the EDS file handed in by whoever starts it (the host's
``host/data/cia402-drive.eds``: ``sim`` does not import ``host``), read with the ``canopen``
package, which also answers the SDO requests (:class:`canopen.sdo.SdoServer`). The rest is
here, on the frame grid and the closed-form motion of :class:`orbitrig.sim.drive.SimulatedDrive`:

- **NMT** (CiA 301): the node sends its boot-up message and starts pre-operational; NMT Start
  makes it operational, Stop stops it (heartbeat only), Enter pre-operational, Reset node
  (every object back to the EDS value, power stage off) and Reset communication (0x1000–0x1FFF
  back) are obeyed. PDOs flow only while operational; leaving operational while the operation
  is enabled is a quick stop.
- **Heartbeat**: one byte, the NMT state, every 0x1017 ms (0: none).
- **PDOs**: the receive and transmit PDOs are decoded and built from their mapping objects
  (0x1600…, 0x1A00…) and COB-IDs (0x1400…, 0x1800…) as the host configured them by SDO; every
  valid transmit PDO is sent each cycle, the cycle being TPDO1's event timer (0x1800:05, ms).
  RPDO1's event timer (0x1400:05, ms) is the command watchdog: while the operation is enabled,
  a gap longer than that is a fault (EMCY 0x8250, RPDO timeout).
- **CiA 402 state machine** on the controlword (0x6040): Shutdown, Switch on, Enable operation
  (also straight from Ready to switch on), Disable operation, Disable voltage, Quick stop, Fault
  reset (rising edge of bit 7), Halt (bit 8: decelerate to rest and hold). The statusword
  (0x6041) reports the state, target reached (bit 10: within the velocity window 0x606D of the
  target) and speed zero (bit 12). Quick stop brakes at the maximum deceleration; at rest the
  drive goes to Switch on disabled (quick stop option code 2). Only Operation enabled powers the
  motor; in every other state the shaft coasts.
- **Profile velocity** (0x6060 = 3): target velocity 0x60FF, profile acceleration and
  deceleration 0x6083/0x6084 (the ramp's slope, at most 0x60C5), in velocity units of
  ``velocity_unit_rpm`` rpm (1: rpm). It reports the velocity demand (0x606B, the ramp's
  present value), the velocity actual value (0x606C) and the torque (0x6077, per mille of the
  rated torque 0x6076 in mN·m). Another mode holds zero velocity.
- **Faults**: :meth:`~SimulatedCiA402Drive.inject_fault` with a name (``"Overtemperature"``…,
  :data:`FAULT_CODES`) or a CiA 301 / CiA 402 error code; the node sends an EMCY frame (error
  code, error register 0x1001) and reports the code in 0x603F; a Fault reset clears it (and
  sends the EMCY "error reset", code 0) unless its cause persists.

Frames the node sends on its grid carry their instant as timestamp; SDO answers go out when the
request is handled (unstamped).
"""

from __future__ import annotations

import math
import struct
from pathlib import Path
from typing import Any

import can
import canopen
from canopen.objectdictionary import ODArray, ODRecord, ODVariable
from canopen.sdo import SdoAbortedError, SdoServer

from orbitrig.sim.drive import (DISABLED, FAULT, NMT_BOOT, NMT_OPERATIONAL,
                                NMT_PRE_OPERATIONAL, NMT_STOPPED, RUNNING, STOPPING,
                                DriveSimError, SimulatedDrive)

#: Fault names → CiA 301 / CiA 402 error codes (the EMCY and 0x603F code).
FAULT_CODES = {"Overcurrent": 0x2310, "Overvoltage": 0x3210, "Undervoltage": 0x3220,
               "Overtemperature": 0x4310, "EncoderLoss": 0x7305, "Overspeed": 0x8400,
               "CommandTimeout": 0x8250}
#: The error register (0x1001) bit each error code's class sets (CiA 301).
_ERROR_REGISTER = {0x2: 0x02, 0x3: 0x04, 0x4: 0x08, 0x7: 0x01, 0x8: 0x10}

# CiA 402 states
NOT_READY, SWITCH_ON_DISABLED, READY_TO_SWITCH_ON, SWITCHED_ON, OPERATION_ENABLED, \
    QUICK_STOP_ACTIVE, FAULT_REACTION_ACTIVE, FAULT_STATE = range(8)
_STATUS_BITS = {SWITCH_ON_DISABLED: 0x0040, READY_TO_SWITCH_ON: 0x0021, SWITCHED_ON: 0x0023,
                OPERATION_ENABLED: 0x0027, QUICK_STOP_ACTIVE: 0x0007, FAULT_STATE: 0x0008,
                FAULT_REACTION_ACTIVE: 0x000F, NOT_READY: 0x0000}
_PROFILE_VELOCITY = 3
_STOPPED_RPM = 0.5
_NEVER_S = 1e9


class _Objects:
    """The node's object values (what ``canopen.LocalNode`` keeps, without its NMT and
    heartbeat services: those run on the drive's frame grid). ``on_write(index, subindex)``
    is called after each write that came over SDO or a PDO."""

    def __init__(self, od: canopen.ObjectDictionary, on_write: Any) -> None:
        self.object_dictionary = od
        self.data: dict[tuple[int, int], bytes] = {}
        self._on_write = on_write

    def _find(self, index: int, subindex: int) -> ODVariable:
        if index not in self.object_dictionary:
            raise SdoAbortedError(0x06020000)          # object does not exist
        obj = self.object_dictionary[index]
        if isinstance(obj, (ODRecord, ODArray)):
            if subindex not in obj:
                raise SdoAbortedError(0x06090011)      # sub-index does not exist
            obj = obj[subindex]
        assert isinstance(obj, ODVariable)
        return obj

    def get_data(self, index: int, subindex: int, check_readable: bool = False) -> bytes:
        obj = self._find(index, subindex)
        if check_readable and not obj.readable:
            raise SdoAbortedError(0x06010001)
        if (index, subindex) in self.data:
            return self.data[index, subindex]
        value = obj.value if obj.value is not None else obj.default
        if value is None:
            raise SdoAbortedError(0x060A0023)
        return obj.encode_raw(value)

    def set_data(self, index: int, subindex: int, data: bytes,
                 check_writable: bool = False) -> None:
        obj = self._find(index, subindex)
        if check_writable and not obj.writable:
            raise SdoAbortedError(0x06010002)
        if obj.data_type in canopen.objectdictionary.NUMBER_TYPES and 8 * len(data) != len(obj):
            raise SdoAbortedError(0x06070010)
        self.data[index, subindex] = bytes(data)
        self._on_write(index, subindex)

    def get(self, index: int, subindex: int = 0) -> int:
        obj = self._find(index, subindex)
        return int(obj.decode_raw(self.get_data(index, subindex)))

    def put(self, index: int, subindex: int, value: int) -> None:
        """Store a value the drive itself produces (no write hooks)."""
        self.data[index, subindex] = self._find(index, subindex).encode_raw(value)

    def reset(self, first: int = 0, last: int = 0xFFFF) -> None:
        for key in [k for k in self.data if first <= k[0] <= last]:
            del self.data[key]

    def mapping(self, index: int) -> list[tuple[int, int, int]]:
        """A PDO mapping object's entries: (index, subindex, bits)."""
        out = []
        for sub in range(1, self.get(index, 0) + 1):
            v = self.get(index, sub)
            if v >> 16 and v & 0xFF:
                out.append((v >> 16, (v >> 8) & 0xFF, v & 0xFF))
        return out


class SimulatedCiA402Drive(SimulatedDrive):
    """A CiA 402 drive node on ``interface``/``channel`` (see the module docstring).

    Besides :class:`~orbitrig.sim.drive.SimulatedDrive`'s motion parameters: ``eds`` (the
    object dictionary), ``velocity_unit_rpm`` (rpm per velocity unit). The node starts
    pre-operational, as a CANopen node does; ``operational=True`` skips that (a node
    configured to start by itself)."""

    def __init__(self, eds: str | Path, *, velocity_unit_rpm: float = 1.0,
                 operational: bool = False, **options: Any) -> None:
        if not velocity_unit_rpm > 0:
            raise DriveSimError(f"velocity_unit_rpm must be > 0, got {velocity_unit_rpm}")
        if options.get("command_timeout_s") is not None:
            raise DriveSimError("command_timeout_s: the CiA 402 drive's command watchdog is "
                                "RPDO1's event timer (object 0x1400:05), set by the host")
        self.unit = velocity_unit_rpm
        self.cia_state = SWITCH_ON_DISABLED
        self._controlword = 0
        self._halt = False
        self._last_rpdo1: float | None = None
        self._emcy_code = 0
        self.emcy_sent: list[tuple[float, int]] = []
        self._t_now = 0.0
        super().__init__(eds, pre_operational=not operational, **options)
        self.max_speed_rpm = min(self.max_speed_rpm, self._o.get(0x607F) * self.unit)

    # -- the protocol ----------------------------------------------------------------------
    def _load(self, source: str | Path) -> tuple[float, float]:
        try:
            od = canopen.import_od(str(source), self.node_id)
        except (OSError, ValueError, KeyError) as exc:
            raise DriveSimError(f"{source}: not a usable EDS ({exc})") from None
        for index in (0x6040, 0x6041, 0x60FF, 0x606C, 0x1400, 0x1600, 0x1800, 0x1A00, 0x1017):
            if index not in od:
                raise DriveSimError(f"{source}: the EDS has no object 0x{index:04X}")
        self.eds = str(source)
        self._o = _Objects(od, self._written)
        self._sdo = SdoServer(0x600 + self.node_id, 0x580 + self.node_id, self._o)
        self._network = canopen.Network()
        self._sdo.network = self._network
        return self._o.get(0x1800, 5) / 1000.0 or 0.01, self._heartbeat_s()

    def _heartbeat_s(self) -> float:
        """0x1017 in s; with 0 (no heartbeat) a period no run reaches."""
        return self._o.get(0x1017) / 1000.0 or _NEVER_S

    def start(self) -> SimulatedCiA402Drive:
        """Open the bus and start answering (in a daemon thread)."""
        super().start()
        self._network.bus = self._bus
        return self

    def _written(self, index: int, subindex: int) -> None:
        """An object was written over SDO or a PDO (lock held; ``self._t_now`` is when)."""
        t = self._t_now
        if index == 0x1017:
            self._regrid(heartbeat_s=self._heartbeat_s())
        elif index == 0x1800 and subindex == 5:
            ms = self._o.get(0x1800, 5)
            if ms:
                self._regrid(cycle_s=ms / 1000.0)
        elif index == 0x6060:
            self._o.put(0x6061, 0, self._o.get(0x6060))
            self._apply(t)
        elif index == 0x6040:
            self._on_controlword(self._o.get(0x6040), t)
        elif index in (0x60FF, 0x6083, 0x6084):
            self._apply(t)

    def _regrid(self, cycle_s: float | None = None, heartbeat_s: float | None = None) -> None:
        """Change a period; the next frame of that kind is the next instant of the new grid."""
        if self._t_grid is None:
            self.period_s = cycle_s or self.period_s
            self.heartbeat_period_s = heartbeat_s or self.heartbeat_period_s
            return
        x = self._t_done - self._t_grid
        if cycle_s is not None:
            self.period_s = cycle_s
            self._k_fb = math.floor(x / cycle_s) + 1
        if heartbeat_s is not None:
            self.heartbeat_period_s = heartbeat_s
            self._k_hb = math.floor(x / heartbeat_s) + 1

    def _on_frame(self, msg: can.Message, t: float) -> None:
        if msg.is_extended_id or msg.is_error_frame or msg.is_remote_frame:
            return
        cob, data = msg.arbitration_id, bytes(msg.data)
        self._t_now = t
        if cob == 0:
            self._on_nmt(data, t)
            if self.nmt_state != NMT_OPERATIONAL and self.cia_state == OPERATION_ENABLED:
                self._enter(t, QUICK_STOP_ACTIVE)
        elif cob == 0x600 + self.node_id and self.nmt_state != NMT_STOPPED:
            self._sdo.on_request(cob, data, t)
        elif self.nmt_state == NMT_OPERATIONAL:
            for n in range(4):
                if 0x1400 + n in self._o.object_dictionary and self._pdo_cob(0x1400 + n) == cob:
                    self._on_rpdo(n, data, t)

    def _pdo_cob(self, comm: int) -> int | None:
        v = self._o.get(comm, 1)
        return None if v & 0x80000000 else v & 0x7FF

    def _on_rpdo(self, n: int, data: bytes, t: float) -> None:
        """Write a received PDO's fields into the objects they map (then act on them)."""
        bit = 0
        fields = []
        for index, sub, bits in self._o.mapping(0x1600 + n):
            if bit + bits > 8 * len(data):
                return                     # too short for its mapping: not this PDO
            value = (int.from_bytes(data, "little") >> bit) & ((1 << bits) - 1)
            fields.append((index, sub, value.to_bytes((bits + 7) // 8, "little")))
            bit += bits
        if n == 0:
            self._last_rpdo1 = t
        for index, sub, field in fields:
            try:
                self._o.set_data(index, sub, field)
            except SdoAbortedError:
                pass                       # a mapping the host got wrong: ignore the field

    def _on_nmt(self, data: bytes, t: float) -> None:
        super()._on_nmt(data, t)
        if self.nmt_state == NMT_OPERATIONAL:
            self._last_rpdo1 = t           # the watchdog starts with the operational state

    def _reset_node(self, t: float, application: bool) -> None:
        self._o.reset(0 if application else 0x1000, 0xFFFF if application else 0x1FFF)
        self._regrid(cycle_s=self._o.get(0x1800, 5) / 1000.0 or 0.01,
                     heartbeat_s=self._heartbeat_s())
        if application:
            self._controlword = 0
            self._enter(t, FAULT_STATE if self.state == FAULT else SWITCH_ON_DISABLED)

    # -- the CiA 402 state machine ------------------------------------------------------------
    def _on_controlword(self, cw: int, t: float) -> None:
        rising_reset = bool(cw & 0x80) and not self._controlword & 0x80
        self._controlword = cw
        self._halt = bool(cw & 0x100)
        s = self.cia_state
        if s == FAULT_STATE:
            if rising_reset and not self._fault_cause:
                self.fault_code = 0
                self._enter(t, SWITCH_ON_DISABLED)
            return
        if cw & 0x80:
            return                         # fault reset outside Fault: no transition
        low = cw & 0x0F
        if not low & 0x02:                                  # Disable voltage
            new = SWITCH_ON_DISABLED
        elif not low & 0x04:                                # Quick stop
            new = QUICK_STOP_ACTIVE if s == OPERATION_ENABLED else \
                (s if s == QUICK_STOP_ACTIVE else SWITCH_ON_DISABLED)
        elif low & 0x07 == 0x06:                            # Shutdown
            new = READY_TO_SWITCH_ON if s in (SWITCH_ON_DISABLED, READY_TO_SWITCH_ON,
                                              SWITCHED_ON, OPERATION_ENABLED) else s
        elif low == 0x07:                                   # Switch on / Disable operation
            new = SWITCHED_ON if s in (READY_TO_SWITCH_ON, SWITCHED_ON,
                                       OPERATION_ENABLED) else s
        else:                                               # 0x0F: Enable operation
            new = OPERATION_ENABLED if s in (READY_TO_SWITCH_ON, SWITCHED_ON,
                                             OPERATION_ENABLED) else s
        if new != s:
            self._enter(t, new)
        else:
            self._apply(t)

    def _enter(self, t: float, state: int) -> None:
        self.cia_state = state
        self._apply(t)

    def _apply(self, t: float) -> None:
        """Map the CiA 402 state and the profile objects onto the motion from ``t`` on."""
        o = self._o

        def mutate() -> None:
            s = self.cia_state
            if s == FAULT_STATE:
                self.state = FAULT
            elif s == OPERATION_ENABLED:
                self.state = RUNNING
            elif s == QUICK_STOP_ACTIVE:
                self.state = STOPPING
            else:
                self.state = DISABLED
            pv = o.get(0x6060) == _PROFILE_VELOCITY
            target = o.get(0x60FF) * self.unit if pv and not self._halt else 0.0
            self.target_rpm = max(-self.max_speed_rpm, min(self.max_speed_rpm, target))
            faster = abs(self.target_rpm) > abs(self._segment.at(t).ramp_rpm)
            accel = o.get(0x6083) if faster else o.get(0x6084)
            self.accel_rpm_s = min(accel, o.get(0x60C5)) * self.unit
            self.enable = s == OPERATION_ENABLED
            self.quick_stop = s == QUICK_STOP_ACTIVE
        self._change(t, mutate)

    def _timed_events(self, t: float) -> None:
        ms = self._o.get(0x1400, 5)
        if ms and self.cia_state == OPERATION_ENABLED and self._last_rpdo1 is not None:
            t_fault = self._last_rpdo1 + ms / 1000.0
            if t_fault <= t:
                self.fault_code = FAULT_CODES["CommandTimeout"]
                self._enter(max(t_fault, self._segment.t0), FAULT_STATE)

    # -- faults ---------------------------------------------------------------------------------
    def _fault_code(self, fault: str | int) -> int:
        if isinstance(fault, int):
            if not 0 < fault <= 0xFFFF:
                raise DriveSimError(f"fault code {fault} is not a CiA 301 error code (1..0xFFFF)")
            return fault
        for name, code in FAULT_CODES.items():
            if name.lower() == fault.lower():
                return code
        raise DriveSimError(f"fault '{fault}' is not known ({', '.join(FAULT_CODES)})")

    def inject_fault(self, fault: str | int, *, persist: bool = False) -> float:
        """Fault now (a :data:`FAULT_CODES` name or an error code): EMCY, Fault state, the
        shaft coasts (see :meth:`SimulatedDrive.inject_fault`)."""
        t = super().inject_fault(fault, persist=persist)
        with self._lock:
            self.cia_state = FAULT_STATE
        return t

    # -- frames ----------------------------------------------------------------------------
    def _send_cycle(self, t: float) -> None:
        p = self._segment.at(t)
        if self.cia_state == QUICK_STOP_ACTIVE and abs(p.speed_rpm) < _STOPPED_RPM:
            self._enter(t, SWITCH_ON_DISABLED)           # quick stop option code 2
            p = self._segment.at(t)
        if self.state == FAULT and self.cia_state != FAULT_STATE:
            self.cia_state = FAULT_STATE                 # a fault of the motion's own timers
        code = self.fault_code if self.cia_state == FAULT_STATE else 0
        if code != self._emcy_code:
            self._emcy(t, code)
        o, s = self._o, self.cia_state
        goal = self.target_rpm if s == OPERATION_ENABLED else 0.0
        sw = _STATUS_BITS[s] | 0x0200                                # bit 9: remote
        if s in (SWITCH_ON_DISABLED, READY_TO_SWITCH_ON, SWITCHED_ON, OPERATION_ENABLED) or \
                s == QUICK_STOP_ACTIVE:
            sw |= 0x0010                                             # voltage enabled
        if s == OPERATION_ENABLED and abs(p.speed_rpm - goal) <= o.get(0x606D) * self.unit:
            sw |= 0x0400                                             # target reached
        if abs(p.speed_rpm) < _STOPPED_RPM:
            sw |= 0x1000                                             # speed = 0
        rated = max(1, o.get(0x6076))
        torque_permille = 1e6 * self._torque(p) / rated
        o.put(0x6041, 0, sw)
        o.put(0x606C, 0, _clamp(round(p.speed_rpm / self.unit), 32))
        o.put(0x606B, 0, _clamp(round(p.ramp_rpm / self.unit), 32))
        o.put(0x6077, 0, _clamp(round(torque_permille), 16))
        o.put(0x603F, 0, code)
        self._counter = (self._counter + 1) & 0xFF
        if self._silent or self.nmt_state != NMT_OPERATIONAL:
            return
        # highest-numbered PDO first: the host makes one sample per TPDO1 and merges the rest
        for n in (3, 2, 1, 0):
            comm = 0x1800 + n
            if comm not in o.object_dictionary:
                continue
            cob = self._pdo_cob(comm)
            if cob is None or o.get(comm, 2) < 254:
                continue
            self._put_raw(t, cob, self._build(0x1A00 + n))

    def _build(self, mapping: int) -> bytes:
        value, bit = 0, 0
        for index, sub, bits in self._o.mapping(mapping):
            raw = int.from_bytes(self._o.get_data(index, sub), "little") & ((1 << bits) - 1)
            value |= raw << bit
            bit += bits
        return value.to_bytes((bit + 7) // 8, "little")

    def _emcy(self, t: float, code: int) -> None:
        register = _ERROR_REGISTER.get(code >> 12, 0x80) | 0x01 if code else 0
        self._o.put(0x1001, 0, register)
        self._emcy_code = code
        if not self._silent and self.nmt_state in (NMT_OPERATIONAL, NMT_PRE_OPERATIONAL):
            self.emcy_sent.append((t, code))
            self._put_raw(t, 0x80 + self.node_id,
                          struct.pack("<HB5x", code, register))

    def _send_heartbeat(self, t: float) -> None:
        if self._silent or not self._heartbeat or not self._o.get(0x1017):
            return
        self._send_heartbeat_frame(t, self.nmt_state)

    def _send_heartbeat_frame(self, t: float, state: int) -> None:
        self._put_raw(t, 0x700 + self.node_id, bytes((state & 0x7F,)))

    def _put_raw(self, t: float, cob: int, data: bytes) -> None:
        if self._bus is None:
            return
        try:
            self._bus.send(can.Message(timestamp=t, arbitration_id=cob, data=data,
                                       is_extended_id=False))
        except can.CanError:
            pass

    # -- what tests look at --------------------------------------------------------------------
    @property
    def nmt_state_name(self) -> str:
        """The NMT state, as CiA 301 names it."""
        return {NMT_OPERATIONAL: "OPERATIONAL", NMT_STOPPED: "STOPPED",
                NMT_PRE_OPERATIONAL: "PRE-OPERATIONAL", NMT_BOOT: "INITIALISING"}[self.nmt_state]

    def object(self, index: int, subindex: int = 0) -> int:
        """An object's present value (as an SDO upload would read it)."""
        with self._lock:
            return self._o.get(index, subindex)


def _clamp(v: int, bits: int) -> int:
    lim = 1 << (bits - 1)
    return max(-lim, min(lim - 1, v))


def start(*, eds: str | Path, interface: str = "virtual", channel: str = "orbitrig-drive",
          node_id: int = 1, bitrate: int | None = None, **options: Any) -> SimulatedCiA402Drive:
    """Entry point ``orbitrig.simulators:drive-cia402``: a started :class:`SimulatedCiA402Drive`."""
    return SimulatedCiA402Drive(eds, interface=interface, channel=channel, node_id=node_id,
                                bitrate=bitrate, **options).start()

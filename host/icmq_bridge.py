"""The host side of the serial-to-I²C bridge that reaches each sensor's iC-MQ.

The protocol is ours and is specified in ``docs/reference/icmq-bridge.md``: length-prefixed frames
with a start byte, a sequence number and a CRC-16/CCITT-FALSE; every request gets exactly one
response carrying a status (ACK or one of the NAKs). Transport faults (no answer, a corrupt answer,
the bridge reporting a corrupt request, an I²C bus error) are retried; an I²C NAK is reported at
once.

:class:`I2CBridge` is the small interface the chip code talks to, so another adapter (an FTDI
MPSSE, a Linux ``/dev/i2c-N``) can be added beside :class:`SerialBridge`. Simulated bridges are
reached through pyserial URL schemes whose handler packages are listed in the entry-point group
``orbitrig.serial_handlers`` (``icmqsim://`` from ``sim``), so host never imports them.
"""

from __future__ import annotations

import time
from abc import ABC, abstractmethod
from dataclasses import dataclass
from importlib.metadata import entry_points
from types import TracebackType

import serial

from orbitrig.host.errors import BridgeError, BridgeTimeoutError, I2CNakError

PROTOCOL_VERSION = 1
SOF_REQUEST = 0xA5
SOF_RESPONSE = 0x5A

CMD_INFO = 0x01
CMD_I2C_READ = 0x10
CMD_I2C_WRITE = 0x11

ST_ACK = 0x00
ST_NAK_FRAME = 0x01
ST_NAK_ADDRESS = 0x02
ST_NAK_DATA = 0x03
ST_BAD_COMMAND = 0x04
ST_BUS_ERROR = 0x05

STATUS_NAMES = {ST_ACK: "ACK", ST_NAK_FRAME: "NAK_FRAME", ST_NAK_ADDRESS: "NAK_ADDRESS",
                ST_NAK_DATA: "NAK_DATA", ST_BAD_COMMAND: "BAD_COMMAND",
                ST_BUS_ERROR: "BUS_ERROR"}
#: Statuses after which the same request is sent again (the request did not take effect).
RETRYABLE = frozenset({ST_NAK_FRAME, ST_BUS_ERROR})

#: Largest payload of one frame (the length byte), and of one I²C transfer in protocol v1.
MAX_PAYLOAD = 255
MAX_TRANSFER = 64
DEFAULT_BAUD = 115200
#: How long opening a bridge waits for its first answer, s: a microcontroller board that resets
#: when the port opens (DTR) needs a second or two before its firmware listens.
DEFAULT_READY_TIMEOUT_S = 2.0
ENTRY_POINT_GROUP = "orbitrig.serial_handlers"


def _crc16_table() -> tuple[int, ...]:
    table = []
    for i in range(256):
        c = i << 8
        for _ in range(8):
            c = ((c << 1) ^ 0x1021) if c & 0x8000 else (c << 1)
        table.append(c & 0xFFFF)
    return tuple(table)


_CRC16 = _crc16_table()


def crc16(data: bytes, crc: int = 0xFFFF) -> int:
    """CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF, no reflection); ``b"123456789"`` → 0x29B1."""
    for b in data:
        crc = ((crc << 8) & 0xFFFF) ^ _CRC16[((crc >> 8) ^ b) & 0xFF]
    return crc


def encode_frame(sof: int, seq: int, code: int, payload: bytes = b"") -> bytes:
    """One frame: SOF, SEQ, CMD/STATUS, LEN, payload, CRC-16 (big-endian) over SEQ..payload."""
    if len(payload) > MAX_PAYLOAD:
        raise ValueError(f"frame payload is at most {MAX_PAYLOAD} bytes, got {len(payload)}")
    body = bytes((seq & 0xFF, code & 0xFF, len(payload))) + bytes(payload)
    c = crc16(body)
    return bytes((sof,)) + body + bytes((c >> 8, c & 0xFF))


@dataclass(frozen=True)
class Frame:
    """A decoded frame: ``code`` is the command (request) or status (response)."""

    seq: int
    code: int
    payload: bytes


def decode_frame(raw: bytes, sof: int) -> Frame:
    """Decode one complete frame; raises ValueError naming what is wrong."""
    if len(raw) < 6 or raw[0] != sof:
        raise ValueError("not a frame (too short or wrong start byte)")
    n = raw[3]
    if len(raw) != 6 + n:
        raise ValueError(f"frame length byte says {n} payload bytes, frame has {len(raw) - 6}")
    body = raw[1:4 + n]
    if crc16(body) != (raw[4 + n] << 8 | raw[5 + n]):
        raise ValueError("frame CRC mismatch")
    return Frame(raw[1], raw[2], bytes(raw[4:4 + n]))


class I2CBridge(ABC):
    """What the chip code needs from any adapter: register reads and writes on an I²C device."""

    @abstractmethod
    def read(self, device: int, register: int, count: int) -> bytes:
        """Read ``count`` bytes starting at ``register`` of 7-bit I²C ``device``."""

    @abstractmethod
    def write(self, device: int, register: int, data: bytes) -> None:
        """Write ``data`` starting at ``register`` of 7-bit I²C ``device``."""

    def close(self) -> None:  # noqa: B027 - optional: most adapters have nothing to release
        """Release the adapter (default: nothing to release)."""

    @property
    def description(self) -> str:
        """Where the bridge is (for messages)."""
        return type(self).__name__

    def __enter__(self) -> I2CBridge:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()


@dataclass
class BridgeStats:
    """Counters of one bridge connection (what the retries absorbed)."""

    requests: int = 0
    attempts: int = 0
    timeouts: int = 0
    crc_errors: int = 0
    naks: int = 0
    stale: int = 0

    def as_dict(self) -> dict[str, int]:
        """Plain form for JSON output."""
        return dict(self.__dict__)


@dataclass(frozen=True)
class BridgeInfo:
    """The bridge's answer to INFO: protocol version, largest transfer, firmware name."""

    protocol: int
    max_transfer: int
    name: str


def register_serial_handlers() -> list[str]:
    """Append the pyserial handler packages of ``orbitrig.serial_handlers`` to pyserial's search
    list (idempotent); returns the packages added so far."""
    added = []
    for ep in entry_points(group=ENTRY_POINT_GROUP):
        pkg = ep.module
        if pkg not in serial.protocol_handler_packages:
            serial.protocol_handler_packages.append(pkg)
        added.append(pkg)
    return added


def open_port(url: str, baudrate: int = DEFAULT_BAUD) -> serial.SerialBase:
    """Open a serial port or URL (``/dev/ttyUSB0``, ``COM3``, ``icmqsim://s0``…) for the bridge."""
    register_serial_handlers()
    try:
        return serial.serial_for_url(url, baudrate=baudrate, timeout=0)
    except (serial.SerialException, ValueError, OSError) as exc:
        msg = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise BridgeError(f"port {url}: cannot open ({msg}); check the device name or URL") \
            from None


class SerialBridge(I2CBridge):
    """Our bridge protocol over a pyserial port.

    ``timeout_s`` bounds the wait for each response (s); ``retries`` is how many times a request
    is sent again after a timeout, a corrupt response, NAK_FRAME or BUS_ERROR. Every operation
    of protocol v1 is idempotent (register reads, writes of given bytes), so a repeat is safe
    even when only the response was lost."""

    def __init__(self, port: serial.SerialBase, *, timeout_s: float = 0.25, retries: int = 3,
                 name: str = "") -> None:
        if timeout_s <= 0 or retries < 0:
            raise ValueError("timeout_s must be > 0 and retries >= 0")
        self.port = port
        self.timeout_s = timeout_s
        self.retries = retries
        self.name = name
        self.stats = BridgeStats()
        self.max_transfer = MAX_TRANSFER
        self._seq = 0
        self.bridge_info: BridgeInfo | None = None

    @classmethod
    def open(cls, url: str, *, baudrate: int = DEFAULT_BAUD, timeout_s: float = 0.25,
             retries: int = 3, ready_timeout_s: float = DEFAULT_READY_TIMEOUT_S) -> SerialBridge:
        """Open the port at ``url`` and check the bridge speaks our protocol version.

        A board that resets when the port opens (DTR on many USB-serial microcontrollers)
        answers only once it has booted: INFO is sent again, ``timeout_s`` apart, until an
        answer comes or ``ready_timeout_s`` (s) has passed (at least ``retries`` + 1 attempts)."""
        if not ready_timeout_s >= 0:
            raise ValueError("ready_timeout_s must be >= 0")
        bridge = cls(open_port(url, baudrate), timeout_s=timeout_s, retries=retries, name=url)
        try:
            info = bridge.info(ready_timeout_s=ready_timeout_s)
            if info.protocol != PROTOCOL_VERSION:
                raise BridgeError(f"port {url}: bridge '{info.name}' speaks protocol "
                                  f"v{info.protocol}, this host v{PROTOCOL_VERSION}; "
                                  "update the bridge firmware")
        except BaseException:
            bridge.close()
            raise
        bridge.max_transfer = max(1, min(info.max_transfer, MAX_TRANSFER))
        bridge.bridge_info = info
        return bridge

    @property
    def description(self) -> str:
        """The port's name or URL."""
        return self.name or str(getattr(self.port, "port", "serial bridge"))

    def close(self) -> None:
        """Close the port."""
        if self.port.is_open:
            self.port.close()

    # -- operations ----------------------------------------------------------------------
    def info(self, ready_timeout_s: float = 0.0) -> BridgeInfo:
        """Ask the bridge for its protocol version, largest transfer and name; unanswered
        attempts go on until ``ready_timeout_s`` (s) has passed (a bridge still booting)."""
        p = self.transact(CMD_INFO, b"", ready_timeout_s=ready_timeout_s)
        if len(p) < 2:
            raise BridgeError(f"port {self.description}: INFO answer too short ({len(p)} bytes); "
                              "is this an orbitrig bridge?")
        return BridgeInfo(p[0], p[1], p[2:].decode("ascii", "replace"))

    def read(self, device: int, register: int, count: int) -> bytes:
        """Read ``count`` bytes from ``register`` of ``device`` (split into transfers)."""
        out = bytearray()
        while len(out) < count:
            n = min(self.max_transfer, count - len(out))
            reg = register + len(out)
            data = self._i2c(CMD_I2C_READ, device, reg, bytes((device, reg & 0xFF, n)))
            if len(data) != n:
                raise BridgeError(f"port {self.description}: asked {n} bytes at 0x{reg:02X} of "
                                  f"device 0x{device:02X}, bridge returned {len(data)}")
            out += data
        return bytes(out)

    def write(self, device: int, register: int, data: bytes) -> None:
        """Write ``data`` from ``register`` of ``device`` (split into transfers)."""
        for i in range(0, len(data), self.max_transfer):
            chunk = bytes(data[i:i + self.max_transfer])
            reg = register + i
            self._i2c(CMD_I2C_WRITE, device, reg, bytes((device, reg & 0xFF)) + chunk)

    def _i2c(self, cmd: int, device: int, reg: int, payload: bytes) -> bytes:
        try:
            return self.transact(cmd, payload)
        except _Nak as nak:
            what = "read" if cmd == CMD_I2C_READ else "write"
            if nak.status in (ST_NAK_ADDRESS, ST_NAK_DATA):
                part = "address" if nak.status == ST_NAK_ADDRESS else "data"
                raise I2CNakError(
                    f"port {self.description}: I²C device 0x{device:02X} did not acknowledge "
                    f"the {part} ({what} at 0x{reg:02X}); check the sensor's supply and wiring"
                ) from None
            status = STATUS_NAMES.get(nak.status, nak.status)
            raise BridgeError(f"port {self.description}: bridge refused the {what} at 0x{reg:02X}"
                              f" of device 0x{device:02X} ({status})"
                              "; update the bridge firmware") from None

    # -- the transaction with retries -------------------------------------------------------
    def transact(self, cmd: int, payload: bytes, *, ready_timeout_s: float = 0.0) -> bytes:
        """Send one request and return the ACK payload, retrying transport faults: ``retries``
        more attempts, and more while attempts go unanswered until ``ready_timeout_s`` (s)."""
        self.stats.requests += 1
        last = ""
        until = time.monotonic() + ready_timeout_s
        tries = 0
        while tries <= self.retries or (last.startswith("no answer")
                                        and time.monotonic() < until):
            tries += 1
            self.stats.attempts += 1
            self._seq = (self._seq + 1) & 0xFF
            seq = self._seq
            self._flush_input()
            self.port.write(encode_frame(SOF_REQUEST, seq, cmd, payload))
            try:
                resp = self._receive(seq)
            except _Timeout as t:
                self.stats.timeouts += 1
                last = f"no answer within {self.timeout_s:g} s{t.detail}"
                continue
            except _Corrupt as c:
                self.stats.crc_errors += 1
                last = f"corrupt answer ({c})"
                continue
            if resp.code == ST_ACK:
                return resp.payload
            self.stats.naks += 1
            if resp.code in RETRYABLE:
                last = f"bridge answered {STATUS_NAMES[resp.code]}"
                continue
            raise _Nak(resp.code)
        err = BridgeTimeoutError if last.startswith("no answer") else BridgeError
        waited = (f" (waited {ready_timeout_s:g} s for the bridge to start; a board that resets "
                  "on open may need a longer --ready-timeout)"
                  if ready_timeout_s > 0 and err is BridgeTimeoutError else "")
        raise err(f"port {self.description}: {last} after {tries} attempt"
                  f"{'s' if tries > 1 else ''}{waited}; check the port, baud rate and bridge "
                  "power")

    def _flush_input(self) -> None:
        # A late answer to an earlier attempt must not be taken for this one's.
        if self.port.in_waiting:
            self.port.reset_input_buffer()

    def _read_exact(self, n: int, deadline: float) -> bytes:
        buf = bytearray()
        while len(buf) < n:
            left = deadline - time.monotonic()
            if left <= 0:
                break
            self.port.timeout = left
            buf += self.port.read(n - len(buf))
        return bytes(buf)

    def _receive(self, seq: int) -> Frame:
        deadline = time.monotonic() + self.timeout_s
        while True:
            b = self._read_exact(1, deadline)
            if not b:
                raise _Timeout("")
            if b[0] != SOF_RESPONSE:
                continue                    # resynchronise on the start byte
            head = self._read_exact(3, deadline)
            if len(head) < 3:
                raise _Timeout(" (answer cut short)")
            rest = self._read_exact(head[2] + 2, deadline)
            if len(rest) < head[2] + 2:
                raise _Timeout(" (answer cut short)")
            try:
                frame = decode_frame(b + head + rest, SOF_RESPONSE)
            except ValueError as exc:
                raise _Corrupt(str(exc)) from None
            if frame.seq != seq:
                self.stats.stale += 1       # an answer to an earlier attempt: skip it
                continue
            return frame


class _Timeout(Exception):
    def __init__(self, detail: str) -> None:
        super().__init__(detail)
        self.detail = detail


class _Corrupt(Exception):
    pass


class _Nak(Exception):
    def __init__(self, status: int) -> None:
        super().__init__(status)
        self.status = status


def open_bridge(url: str, *, baudrate: int = DEFAULT_BAUD, timeout_s: float = 0.25,
                retries: int = 3, ready_timeout_s: float = DEFAULT_READY_TIMEOUT_S) -> I2CBridge:
    """Open the bridge behind a port name or URL (the one adapter so far: :class:`SerialBridge`;
    ``ready_timeout_s``: how long to wait for a bridge that is still booting, s)."""
    return SerialBridge.open(url, baudrate=baudrate, timeout_s=timeout_s, retries=retries,
                             ready_timeout_s=ready_timeout_s)

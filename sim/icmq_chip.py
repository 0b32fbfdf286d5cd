"""A simulated iC-MQ with its configuration EEPROM, behind a simulated serial-to-I²C bridge.

Two independent pieces, so each can be tested on its own:

- :class:`ICMQChip` — the I²C side: the chip in slave mode (device 0x55: registers 0x00–0x2E,
  CHPREL ROM at 0x2F, error RAM 0x30–0x33, error buffer 0x40–0x43) and its serial EEPROM
  (device 0x50, 256 bytes; it NAKs its address while a write cycle is in progress). At power-up
  the chip loads 0x00–0x2E from the EEPROM when the EEPROM's CRC-8 at 0x2F matches (datasheet
  routine: poly 0x11D, start value 1), otherwise it starts blank in standby. Faults on demand:
  registers that ignore writes (``stuck``: a chip that does not verify), EEPROM bytes that ignore
  writes, an absent chip.
- :class:`BridgeFirmware` — the bridge's end of the serial protocol of
  ``docs/reference/icmq-bridge.md``, written from that document independently of the host's
  implementation (a second reading of the spec, as real bridge firmware would be). Faults on
  demand: NAK_FRAME answers, dropped answers (timeouts), corrupt answer CRCs, line noise before
  answers, random faults.

The datasheet says a read of END (0x02 bit 7) "does not return the chip's state"; the model
reads it as 0, so a host that compares that bit fails here as it could on a chip. Which bytes of
the error buffer hold ERR1/ERR2/ERR3 is not in the facts: the model copies RAM 0x30–0x33 into
0x40–0x43 when the chip is enabled.

Chips are kept by name in this process (:func:`chip`), so a port opened twice with the same URL
talks to the same chip, as a real sensor keeps its state between connections.
"""

from __future__ import annotations

import random
import threading
import time
from dataclasses import dataclass, field

from orbitrig.sim.errors import SimError

CHIP_DEVICE = 0x55
EEPROM_DEVICE = 0x50
EEPROM_SIZE = 256
CONFIG_SIZE = 47
END_ADDRESS = 0x02
CHPREL_ADDRESS = 0x2F
CRC_ADDRESS = 0x2F


class ChipSimError(SimError, ValueError):
    """A simulated chip or bridge option is invalid; the message names the option."""


class I2CNak(Exception):
    """The addressed I²C device did not acknowledge (``part`` is "address" or "data")."""

    def __init__(self, part: str) -> None:
        super().__init__(part)
        self.part = part


def config_crc(config: bytes) -> int:
    """CRC-8 of the 47 configuration bytes as the chip checks the EEPROM (poly 0x11D, init 1)."""
    crc = 1
    for byte in config:
        for _ in range(8):
            crc = ((crc << 1) ^ 0x11D) & 0xFF if (crc ^ byte) & 0x80 else (crc << 1) & 0xFF
            byte = (byte << 1) & 0xFF
    return crc


def eeprom_image(config: bytes) -> bytes:
    """A 256-byte EEPROM holding ``config`` (47 bytes) and its CRC, the rest erased (0xFF)."""
    if len(config) != CONFIG_SIZE:
        raise ChipSimError(f"an iC-MQ configuration has {CONFIG_SIZE} bytes, got {len(config)}")
    return bytes(config) + bytes((config_crc(config),)) + b"\xff" * (EEPROM_SIZE - CONFIG_SIZE - 1)


def default_config() -> bytes:
    """The configuration a fresh simulated sensor ships with: DEVID 0x50 (datasheet default),
    ENSL = 1 (slave mode, so the host can reach it), END = 1, all other bytes 0 (a simulation
    choice: the meaning of those bytes is not in the datasheet facts)."""
    c = bytearray(CONFIG_SIZE)
    c[0x00] = EEPROM_DEVICE
    c[0x02] = 0x80
    c[0x17] = 0x08
    return bytes(c)


@dataclass
class Transaction:
    """One I²C transaction as the chip side saw it (for tests of the programming order)."""

    op: str            # "read" or "write"
    device: int
    register: int
    data: bytes


@dataclass
class ICMQChip:
    """An iC-MQ in I²C slave mode plus its EEPROM (see the module docstring)."""

    chprel: int = 0x09
    eeprom: bytearray = field(default_factory=lambda: bytearray(eeprom_image(default_config())))
    error_ram: bytes = bytes(4)
    stuck: frozenset[int] = frozenset()
    eeprom_stuck: frozenset[int] = frozenset()
    eeprom_busy_s: float = 0.002
    absent: bool = False
    registers: bytearray = field(default_factory=lambda: bytearray(0x100))
    enabled: bool = False
    log: list[Transaction] = field(default_factory=list)
    power_ups: int = 0
    _busy_until: float = 0.0
    _lock: threading.RLock = field(default_factory=threading.RLock)

    def __post_init__(self) -> None:
        if len(self.eeprom) != EEPROM_SIZE:
            raise ChipSimError(f"eeprom: expected {EEPROM_SIZE} bytes, got {len(self.eeprom)}")
        if len(self.error_ram) != 4:
            raise ChipSimError(f"errors: expected 4 bytes, got {len(self.error_ram)}")
        self.eeprom = bytearray(self.eeprom)
        self.power_up()

    # -- power -------------------------------------------------------------------------------
    def power_up(self) -> None:
        """Load the configuration from the EEPROM (if its CRC is valid) and enable per END."""
        with self._lock:
            self.power_ups += 1
            self.registers = bytearray(0x100)
            cfg = bytes(self.eeprom[:CONFIG_SIZE])
            valid = config_crc(cfg) == self.eeprom[CRC_ADDRESS]
            if valid:
                self.registers[:CONFIG_SIZE] = cfg
            self.registers[CHPREL_ADDRESS] = self.chprel
            self.registers[0x30:0x34] = self.error_ram
            self.enabled = False
            if valid and cfg[END_ADDRESS] & 0x80:
                self._enable()

    def eeprom_valid(self) -> bool:
        """Whether the EEPROM's CRC matches its configuration bytes."""
        return config_crc(bytes(self.eeprom[:CONFIG_SIZE])) == self.eeprom[CRC_ADDRESS]

    def _enable(self) -> None:
        self.enabled = True
        self.registers[0x40:0x44] = self.registers[0x30:0x34]

    # -- I²C ---------------------------------------------------------------------------------
    def i2c_read(self, device: int, register: int, count: int) -> bytes:
        """A register read (pointer write + repeated-start read) on the chip's bus."""
        with self._lock:
            self._address(device)
            if device == CHIP_DEVICE:
                data = bytearray(self.registers[(register + i) & 0xFF] for i in range(count))
                if register <= END_ADDRESS < register + count:
                    data[END_ADDRESS - register] &= 0x7F   # END does not read back
            else:
                data = bytearray(self.eeprom[(register + i) % EEPROM_SIZE] for i in range(count))
            self.log.append(Transaction("read", device, register, bytes(data)))
            return bytes(data)

    def i2c_write(self, device: int, register: int, data: bytes) -> None:
        """A register write on the chip's bus."""
        with self._lock:
            self._address(device)
            self.log.append(Transaction("write", device, register, bytes(data)))
            if device == CHIP_DEVICE:
                for i, b in enumerate(data):
                    self._write_register((register + i) & 0xFF, b)
            else:
                for i, b in enumerate(data):
                    a = (register + i) % EEPROM_SIZE
                    if a not in self.eeprom_stuck:
                        self.eeprom[a] = b
                self._busy_until = time.monotonic() + self.eeprom_busy_s

    def _address(self, device: int) -> None:
        if device == CHIP_DEVICE and not self.absent:
            return
        if device == EEPROM_DEVICE and time.monotonic() >= self._busy_until:
            return
        raise I2CNak("address")

    def _write_register(self, a: int, b: int) -> None:
        if a > 0x2E:
            return              # ROM and error memory: a write does not change them
        if a in self.stuck:
            return
        self.registers[a] = b
        if a == END_ADDRESS:
            end = bool(b & 0x80)
            if end and not self.enabled:
                self._enable()
            self.enabled = end

    @property
    def config(self) -> bytes:
        """The chip's configuration registers 0x00–0x2E as stored (END bit included)."""
        return bytes(self.registers[:CONFIG_SIZE])


# -- the bridge ----------------------------------------------------------------------------

SOF_REQUEST = 0xA5
SOF_RESPONSE = 0x5A
CMD_INFO, CMD_READ, CMD_WRITE = 0x01, 0x10, 0x11
ACK, NAK_FRAME, NAK_ADDRESS, NAK_DATA, BAD_COMMAND, BUS_ERROR = range(6)
MAX_TRANSFER = 64
FIRMWARE_NAME = b"orbitrig-sim-bridge"


def crc16_ccitt(data: bytes) -> int:
    """CRC-16/CCITT-FALSE, bitwise (the bridge's own implementation)."""
    crc = 0xFFFF
    for b in data:
        crc ^= b << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1021) & 0xFFFF if crc & 0x8000 else (crc << 1) & 0xFFFF
    return crc


def response_frame(seq: int, status: int, payload: bytes = b"") -> bytes:
    """A response frame: 0x5A, SEQ, STATUS, LEN, payload, CRC-16 big-endian over SEQ..payload."""
    body = bytes((seq, status, len(payload))) + payload
    c = crc16_ccitt(body)
    return bytes((SOF_RESPONSE,)) + body + bytes((c >> 8, c & 0xFF))


@dataclass
class BridgeFaults:
    """Faults the simulated bridge injects: the first ``nak`` requests are answered NAK_FRAME,
    the next ``drop`` ones are not answered, the next ``corrupt`` answers carry a wrong CRC;
    ``noise`` garbage bytes precede every answer; with probability ``flaky`` any request meets
    one of those faults (seeded by ``seed``); ``bus_error`` I²C requests answer BUS_ERROR."""

    nak: int = 0
    drop: int = 0
    corrupt: int = 0
    bus_error: int = 0
    noise: int = 0
    flaky: float = 0.0
    seed: int = 0
    delay_s: float = 0.0


class BridgeFirmware:
    """The bridge's side of the protocol: bytes in from the host, bytes out to the host."""

    def __init__(self, chip: ICMQChip, faults: BridgeFaults | None = None,
                 gap_s: float = 0.02) -> None:
        self.chip = chip
        self.faults = faults or BridgeFaults()
        self._left = {"nak": self.faults.nak, "drop": self.faults.drop,
                      "corrupt": self.faults.corrupt, "bus_error": self.faults.bus_error}
        self._rng = random.Random(self.faults.seed)
        self._buf = bytearray()
        self._last = 0.0
        self.gap_s = gap_s
        self.requests = 0
        self.injected: list[str] = []

    def feed(self, data: bytes, now: float | None = None) -> bytes:
        """Consume bytes from the host; return the bytes the bridge sends back. A partial frame
        is dropped when no byte came for ``gap_s`` (the frame gap of the protocol)."""
        now = time.monotonic() if now is None else now
        if self._buf and now - self._last > self.gap_s:
            self._buf.clear()
        self._last = now
        self._buf += data
        out = bytearray()
        while True:
            start = self._buf.find(SOF_REQUEST)
            if start < 0:
                self._buf.clear()
                return bytes(out)
            del self._buf[:start]
            if len(self._buf) < 4:
                return bytes(out)
            n = self._buf[3]
            if len(self._buf) < 6 + n:
                return bytes(out)
            frame = bytes(self._buf[:6 + n])
            body = frame[1:4 + n]
            if crc16_ccitt(body) != (frame[4 + n] << 8 | frame[5 + n]):
                # A corrupt request: answer NAK_FRAME with its SEQ (which may itself be wrong;
                # the host then times out and retries) and resynchronise after its start byte.
                del self._buf[:1]
                out += response_frame(frame[1], NAK_FRAME)
                continue
            del self._buf[:6 + n]
            out += self._answer(frame[1], frame[2], frame[4:4 + n])

    def _fault(self, cmd: int) -> str | None:
        for kind in ("nak", "drop", "corrupt", "bus_error"):
            if kind == "bus_error" and cmd not in (CMD_READ, CMD_WRITE):
                continue                        # only I²C transfers meet the bus
            if self._left[kind] > 0:
                self._left[kind] -= 1
                return kind
        if self.faults.flaky and self._rng.random() < self.faults.flaky:
            return self._rng.choice(("nak", "drop", "corrupt"))
        return None

    def _answer(self, seq: int, cmd: int, p: bytes) -> bytes:
        self.requests += 1
        fault = self._fault(cmd)
        if fault:
            self.injected.append(fault)
        if fault == "drop":
            return b""
        if fault == "nak":
            return self._send(response_frame(seq, NAK_FRAME))
        if fault == "bus_error":
            return self._send(response_frame(seq, BUS_ERROR))
        resp = self._execute(seq, cmd, p)
        if fault == "corrupt":
            resp = resp[:-1] + bytes((resp[-1] ^ 0xFF,))
        return self._send(resp)

    def _send(self, frame: bytes) -> bytes:
        noise = bytes(self._rng.randrange(256) for _ in range(self.faults.noise))
        return noise.replace(bytes((SOF_RESPONSE,)), b"\x00") + frame

    def _execute(self, seq: int, cmd: int, p: bytes) -> bytes:
        if cmd == CMD_INFO:
            if p:
                return response_frame(seq, BAD_COMMAND)
            return response_frame(seq, ACK, bytes((1, MAX_TRANSFER)) + FIRMWARE_NAME)
        if cmd == CMD_READ:
            if len(p) != 3 or not 1 <= p[2] <= MAX_TRANSFER:
                return response_frame(seq, BAD_COMMAND)
            try:
                return response_frame(seq, ACK, self.chip.i2c_read(p[0], p[1], p[2]))
            except I2CNak as nak:
                return response_frame(seq, NAK_ADDRESS if nak.part == "address" else NAK_DATA)
        if cmd == CMD_WRITE:
            if not 3 <= len(p) <= 2 + MAX_TRANSFER:
                return response_frame(seq, BAD_COMMAND)
            try:
                self.chip.i2c_write(p[0], p[1], p[2:])
            except I2CNak as nak:
                return response_frame(seq, NAK_ADDRESS if nak.part == "address" else NAK_DATA)
            return response_frame(seq, ACK)
        return response_frame(seq, BAD_COMMAND)


# -- chips by name ---------------------------------------------------------------------------

_CHIPS: dict[str, ICMQChip] = {}
_CHIPS_LOCK = threading.Lock()


def chip(name: str, **options: object) -> ICMQChip:
    """The simulated chip called ``name`` in this process, created with ``options`` (fields of
    :class:`ICMQChip`) the first time it is asked for."""
    with _CHIPS_LOCK:
        if name not in _CHIPS:
            _CHIPS[name] = ICMQChip(**options)  # type: ignore[arg-type]
        return _CHIPS[name]


def forget(name: str | None = None) -> None:
    """Forget one simulated chip (or all): the next :func:`chip` call creates it afresh."""
    with _CHIPS_LOCK:
        if name is None:
            _CHIPS.clear()
        else:
            _CHIPS.pop(name, None)

"""Register model of the iC-Haus iC-MQ interpolator, from the datasheet facts only.

Sources: iC-MQ datasheet Rev D4 p.14 and Rev F3 p.15 (serial configuration interface, I²C slave
mode, CHPREL, END, error buffer, EEPROM CRC routine) and ``reference/hardware.md`` (CFGABZ, ADJ).
What those pages give is modelled as named fields; every other bit of the configuration range
0x00–0x2E is kept as a raw byte, because its address and encoding were not found (interpolation
factor, hysteresis, minimum transition distance, offset/gain among them).

Addresses are chip register addresses (I²C device 0x55 in slave mode, ENSL = 1). The EEPROM the
chip loads at power-up (device ID 0x50 unless DEVID says otherwise) holds the same 47 bytes at the
same addresses, followed by a CRC-8 check value (poly 0x11D, start value 1, datasheet routine).
"""

from __future__ import annotations

from dataclasses import dataclass

#: I²C device address of the iC-MQ in slave mode (ENSL = 1), datasheet Table 6.
CHIP_DEVICE = 0x55
#: Device ID of the configuration EEPROM at power-up, datasheet D4 p.14 (DEVID can move it).
EEPROM_DEVICE = 0x50

CONFIG_FIRST = 0x00
CONFIG_LAST = 0x2E
#: Number of configuration bytes (0x00..0x2E), what the programming sequence writes.
CONFIG_SIZE = CONFIG_LAST - CONFIG_FIRST + 1

CHPREL_ADDRESS = 0x2F
END_ADDRESS = 0x02
END_MASK = 0x80
#: RAM error memory; ERR1/ERR3 are copied from here into the buffer when the chip is enabled.
ERROR_RAM = range(0x30, 0x34)
#: Intermediate error information buffer (re-initialised at every END 0 → 1).
ERROR_BUFFER = range(0x40, 0x44)
#: Where the EEPROM's CRC-8 check value is kept. Inferred: the datasheet routine covers the 47
#: bytes 0x00..0x2E and protects "the 0x00 to 0x2F memory"; 0x2F is the next EEPROM byte (in
#: the chip, 0x2F is the CHPREL ROM). Configurable in ``orbitrig.host.icmq.EepromLayout``.
EEPROM_CRC_ADDRESS = 0x2F

#: CHPREL codes, datasheet F3 Table 7 (0x00 means "not available").
CHIP_RELEASES: dict[int, str] = {0x04: "iC-MQ3", 0x08: "iC-MQX", 0x09: "iC-MQX1"}


@dataclass(frozen=True)
class Field:
    """A named bit field of one register: bits ``msb..lsb`` of ``address``."""

    name: str
    address: int
    msb: int
    lsb: int
    access: str          # "rw" or "ro"
    meaning: str
    source: str

    @property
    def mask(self) -> int:
        """Mask of the field's bits within the register byte."""
        return ((1 << (self.msb - self.lsb + 1)) - 1) << self.lsb

    @property
    def width(self) -> int:
        """Number of bits."""
        return self.msb - self.lsb + 1

    def get(self, byte: int) -> int:
        """The field's value in a register byte."""
        return (byte & self.mask) >> self.lsb

    def put(self, byte: int, value: int) -> int:
        """``byte`` with the field set to ``value`` (which must fit)."""
        if not 0 <= value < (1 << self.width):
            raise ValueError(f"{self.name} takes 0..{(1 << self.width) - 1}, got {value}")
        return (byte & ~self.mask & 0xFF) | (value << self.lsb)


@dataclass(frozen=True)
class Register:
    """One register address: its name where the datasheet gives one, access, meaning."""

    address: int
    name: str
    access: str
    meaning: str
    fields: tuple[Field, ...] = ()

    @property
    def known_mask(self) -> int:
        """Bits covered by named fields (the rest is raw)."""
        m = 0
        for f in self.fields:
            m |= f.mask
        return m


_D4 = "datasheet Rev D4 p.14"
_F3 = "datasheet Rev F3 p.15"
_REF = "reference/hardware.md"

FIELDS: tuple[Field, ...] = (
    Field("ENFAST", 0x00, 7, 7, "rw", "configuration interface clock: 0 ≈ 80 kHz, 1 ≈ 320 kHz",
          _D4),
    Field("DEVID", 0x00, 6, 0, "rw", "device ID of the configuration EEPROM", _D4),
    Field("END", 0x02, 7, 7, "rw",
          "0 standby, 1 enabled; a read does not return the chip's state", _F3),
    Field("ENSL", 0x17, 3, 3, "rw", "1: I²C slave mode (device 0x55)", _D4),
    Field("INVA", 0x19, 7, 7, "rw", "invert output A", _REF),
    Field("INVB", 0x19, 6, 6, "rw", "invert output B", _REF),
    Field("INVZ", 0x19, 5, 5, "rw", "invert output Z", _REF),
    Field("SWAPAB", 0x19, 4, 4, "rw", "swap outputs A and B", _REF),
    Field("ZGATE", 0x19, 3, 0, "rw", "zero-signal (index) gating", _REF),
)
FIELD_BY_NAME: dict[str, Field] = {f.name: f for f in FIELDS}

_NAMED = {
    0x00: ("DEVID", "ENFAST and EEPROM device ID"),
    0x02: ("END", "device enable (bit 7); bits 6:0 not in the datasheet facts"),
    0x10: ("ADJ", "ACO current range (5/10/25/50 mA), control mode, amplitude setpoint; "
                  "bit layout not in the datasheet facts"),
    0x17: ("ENSL", "I²C slave mode enable (bit 3); other bits not in the datasheet facts"),
    0x19: ("CFGABZ", "A/B/Z output configuration"),
}


def _registers() -> dict[int, Register]:
    regs: dict[int, Register] = {}
    for a in range(CONFIG_FIRST, CONFIG_LAST + 1):
        name, meaning = _NAMED.get(a, (f"CFG{a:02X}", "configuration byte, meaning not in the "
                                                      "datasheet facts (kept raw)"))
        regs[a] = Register(a, name, "rw", meaning, tuple(f for f in FIELDS if f.address == a))
    regs[CHPREL_ADDRESS] = Register(CHPREL_ADDRESS, "CHPREL", "ro",
                                    "chip release (ROM): 0x04 iC-MQ3, 0x08 iC-MQX, 0x09 iC-MQX1")
    for i, a in enumerate(ERROR_RAM):
        regs[a] = Register(a, f"ERRRAM{i}", "ro",
                           "error memory (RAM), bit meaning not in the facts")
    for i, a in enumerate(ERROR_BUFFER):
        regs[a] = Register(a, f"ERRBUF{i}", "ro",
                           "intermediate error information buffer, bit meaning not in the facts")
    return regs


#: Every register address the model knows, configuration and read-only.
REGISTERS: dict[int, Register] = _registers()


def release_name(code: int) -> str | None:
    """Chip release named by a CHPREL code, or None if it is not an iC-MQ release."""
    return CHIP_RELEASES.get(code)


def release_code(name_or_code: str | int) -> int:
    """CHPREL code of a release given as a name (``"iC-MQX1"``, case-insensitive) or a code."""
    if isinstance(name_or_code, int):
        if name_or_code not in CHIP_RELEASES:
            raise ValueError(f"CHPREL 0x{name_or_code:02X} is not an iC-MQ release")
        return name_or_code
    key = name_or_code.strip().lower().replace(" ", "").replace("-", "")
    for code, name in CHIP_RELEASES.items():
        if name.lower().replace("-", "") == key:
            return code
    raise ValueError(f"'{name_or_code}' is not an iC-MQ release "
                     f"(known: {', '.join(CHIP_RELEASES.values())})")


def crc8_11d(data: bytes, init: int = 1) -> int:
    """CRC-8 with polynomial 0x11D, MSB first, no reflection or final XOR, from ``init``."""
    crc = init
    for byte in data:
        for _ in range(8):
            if (crc ^ byte) & 0x80:
                crc = ((crc << 1) ^ 0x11D) & 0xFF
            else:
                crc = (crc << 1) & 0xFF
            byte = (byte << 1) & 0xFF
    return crc


def eeprom_crc(config: bytes) -> int:
    """CRC-8 check value of the 47 configuration bytes as the chip checks it in the EEPROM:
    polynomial 0x11D, start value 1 (datasheet D4 p.14 routine)."""
    if len(config) != CONFIG_SIZE:
        raise ValueError(f"the EEPROM CRC covers {CONFIG_SIZE} bytes, got {len(config)}")
    return crc8_11d(config, 1)


def decode_fields(image: bytes) -> dict[str, int]:
    """Named field values of a 47-byte configuration image (END excluded: not readable)."""
    if len(image) != CONFIG_SIZE:
        raise ValueError(f"a configuration image has {CONFIG_SIZE} bytes, got {len(image)}")
    return {f.name: f.get(image[f.address]) for f in FIELDS if f.name != "END"}


def describe(address: int, value: int) -> str:
    """One-line decoding of a register byte: name, its named fields and its raw bits."""
    reg = REGISTERS.get(address)
    if reg is None:
        return f"0x{address:02X}"
    parts = [f"{f.name}=" + (f"0x{f.get(value):02X}" if f.width >= 4 else str(f.get(value)))
             for f in reg.fields if f.name != "END"]
    if reg.fields and reg.known_mask != 0xFF:
        parts.append(f"raw bits 0x{value & ~reg.known_mask & 0xFF:02X}")
    if address == END_ADDRESS:
        parts.append("(bit 7 END is set by programming)")
    return reg.name + (": " + " ".join(parts) if parts else "")

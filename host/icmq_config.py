"""Sensor configuration files (TOML): one iC-MQ's 47 configuration bytes, readable and diffable.

Layout (see ``docs/reference/icmq-sensor.md``)::

    format = "orbitrig-icmq"
    version = 1
    chip = "iC-MQX1"          # optional: the release (CHPREL) the file was made for
    sensor = "s0"             # optional: which rig sensor it belongs to

    [registers]               # 0x00..0x2E, one byte each (what `orbitrig sensor dump` writes)
    0x00 = 0x50               # DEVID: ENFAST=0 DEVID=80
    0x01 = 0x00               # CFG01
    ...

    [fields]                  # optional: named fields applied on top of [registers]
    INVA = 1
    ZGATE = 3

``[registers]`` is the complete image; dumps write nothing else, with a comment decoding each
byte. ``[fields]`` lets an engineer change a named field without touching the hex; the fields
are applied after the bytes. Bit 7 of 0x02 (END) is not part of a configuration: programming
always ends with END = 1 (in the chip and in the EEPROM), so a file's END bit is ignored.
"""

from __future__ import annotations

import tomllib
from dataclasses import dataclass, field
from pathlib import Path

from orbitrig.host import icmq_registers as R
from orbitrig.host.errors import SensorConfigError

FORMAT = "orbitrig-icmq"
VERSION = 1
_TOP = {"format", "version", "chip", "sensor", "registers", "fields", "note"}


@dataclass(frozen=True)
class SensorConfig:
    """A complete iC-MQ configuration: 47 bytes for 0x00..0x2E, END forced to 1."""

    image: bytes
    chip: int | None = None
    sensor: str = ""
    note: str = ""
    source: str = "<config>"
    overrides: dict[str, int] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if len(self.image) != R.CONFIG_SIZE:
            raise SensorConfigError(f"{self.source}: a configuration has {R.CONFIG_SIZE} bytes "
                                    f"(0x00..0x2E), got {len(self.image)}")
        img = bytearray(self.image)
        img[R.END_ADDRESS] |= R.END_MASK
        object.__setattr__(self, "image", bytes(img))

    @property
    def fields(self) -> dict[str, int]:
        """Named field values."""
        return R.decode_fields(self.image)

    @property
    def chip_name(self) -> str:
        """Release name, or "" when the file does not say."""
        return R.release_name(self.chip) or "" if self.chip is not None else ""

    # -- reading ---------------------------------------------------------------------------
    @classmethod
    def from_toml(cls, path: str | Path) -> SensorConfig:
        """Read and validate a sensor configuration file."""
        p = Path(path)
        try:
            text = p.read_text(encoding="utf-8")
        except OSError as exc:
            raise SensorConfigError(f"{p}: cannot read ({exc.strerror})") from None
        except UnicodeDecodeError:
            raise SensorConfigError(f"{p}: not a text file (a sensor configuration is TOML)") \
                from None
        return cls.from_text(text, str(p))

    @classmethod
    def from_text(cls, text: str, source: str = "<config>") -> SensorConfig:
        """Parse configuration text; ``source`` names it in errors."""
        try:
            doc = tomllib.loads(text)
        except tomllib.TOMLDecodeError as exc:
            raise SensorConfigError(f"{source}: not valid TOML ({exc})") from None
        for key in doc:
            if key not in _TOP:
                raise SensorConfigError(f"{source}: unknown key '{key}' (known: "
                                        f"{', '.join(sorted(_TOP))})")
        if doc.get("format", FORMAT) != FORMAT:
            raise SensorConfigError(f"{source}: format = {doc['format']!r}, expected '{FORMAT}'")
        if doc.get("version", VERSION) != VERSION:
            raise SensorConfigError(f"{source}: version {doc['version']!r} is not supported "
                                    f"(this orbitrig reads version {VERSION})")
        chip = None
        if "chip" in doc:
            try:
                chip = R.release_code(doc["chip"])
            except (ValueError, TypeError) as exc:
                raise SensorConfigError(f"{source}: chip: {exc}") from None
        regs = doc.get("registers")
        if not isinstance(regs, dict):
            raise SensorConfigError(f"{source}: missing [registers] table (all of 0x00..0x2E; "
                                    "`orbitrig sensor dump` writes one)")
        image: dict[int, int] = {}
        for key, val in regs.items():
            try:
                addr = int(key, 0)
            except ValueError:
                raise SensorConfigError(f"{source}: [registers].{key}: a key is an address like "
                                        "0x19") from None
            if not R.CONFIG_FIRST <= addr <= R.CONFIG_LAST:
                raise SensorConfigError(f"{source}: [registers].{key}: only 0x00..0x2E are "
                                        "configuration registers")
            if addr in image:
                raise SensorConfigError(f"{source}: [registers] gives 0x{addr:02X} twice")
            if isinstance(val, bool) or not isinstance(val, int) or not 0 <= val <= 0xFF:
                raise SensorConfigError(f"{source}: [registers].{key} must be a byte 0..0xFF, "
                                        f"got {val!r}")
            image[addr] = val
        missing = [a for a in range(R.CONFIG_SIZE) if a not in image]
        if missing:
            shown = ", ".join(f"0x{a:02X}" for a in missing[:8]) + \
                (" …" if len(missing) > 8 else "")
            raise SensorConfigError(f"{source}: [registers] lacks {len(missing)} of 0x00..0x2E "
                                    f"({shown}); a configuration gives every byte")
        img = bytearray(image[a] for a in range(R.CONFIG_SIZE))
        overrides: dict[str, int] = {}
        flds = doc.get("fields", {})
        if not isinstance(flds, dict):
            raise SensorConfigError(f"{source}: [fields] must be a table")
        for name, val in flds.items():
            img = bytearray(apply_setting(img, name, val, f"{source}: [fields]"))
            overrides[name] = int(val)
        cfg = cls(bytes(img), chip=chip, sensor=str(doc.get("sensor", "")),
                  note=str(doc.get("note", "")), source=source, overrides=overrides)
        check_reachable(cfg.image, source)
        return cfg

    # -- writing -----------------------------------------------------------------------------
    def to_toml(self) -> str:
        """The file text: the full image as ``[registers]`` with a decoding comment per byte."""
        lines = ["# iC-MQ sensor configuration (orbitrig; see docs/reference/icmq-sensor.md).",
                 "# [registers] holds all of 0x00..0x2E. Add a [fields] table to change a named",
                 "# field on top of the bytes. Bit 7 of 0x02 (END) is set by programming.",
                 f'format = "{FORMAT}"', f"version = {VERSION}"]
        if self.chip is not None:
            lines.append(f'chip = "{R.release_name(self.chip)}"')
        if self.sensor:
            lines.append(f"sensor = {_quote(self.sensor)}")
        if self.note:
            lines.append(f"note = {_quote(self.note)}")
        lines += ["", "[registers]"]
        for a, b in enumerate(self.image):
            lines.append(f"0x{a:02X} = 0x{b:02X}   # {R.describe(a, b)}")
        return "\n".join(lines) + "\n"


def _quote(s: str) -> str:
    return '"' + s.replace("\\", "\\\\").replace('"', '\\"') + '"'


def apply_setting(image: bytes | bytearray, name: str, value: object,
                  where: str = "setting") -> bytes:
    """``image`` with one named field or raw register (``"0x19"``) set to ``value``."""
    if isinstance(value, bool):
        value = int(value)
    if not isinstance(value, int):
        raise SensorConfigError(f"{where}.{name}: expected an integer or boolean, got {value!r}")
    img = bytearray(image)
    f = R.FIELD_BY_NAME.get(name.upper())
    if f is not None:
        if f.name == "END":
            raise SensorConfigError(f"{where}.END: END is set by the programming sequence, "
                                    "not by a configuration")
        try:
            img[f.address] = f.put(img[f.address], value)
        except ValueError as exc:
            raise SensorConfigError(f"{where}.{name}: {exc}") from None
        return bytes(img)
    try:
        addr = int(name, 0)
    except ValueError:
        known = ", ".join(x.name for x in R.FIELDS if x.name != "END")
        raise SensorConfigError(f"{where}.{name}: unknown field (named fields: {known}; or give "
                                "an address like 0x19)") from None
    if not R.CONFIG_FIRST <= addr <= R.CONFIG_LAST:
        raise SensorConfigError(f"{where}.{name}: only 0x00..0x2E are writable configuration")
    if not 0 <= value <= 0xFF:
        raise SensorConfigError(f"{where}.{name}: a register takes 0..0xFF, got {value}")
    img[addr] = value
    return bytes(img)


def check_reachable(image: bytes, source: str) -> None:
    """Refuse an image with ENSL = 0: once enabled the chip would leave I²C slave mode and the
    host could neither verify nor read it back at acquisition start."""
    if not R.FIELD_BY_NAME["ENSL"].get(image[0x17]):
        raise SensorConfigError(f"{source}: ENSL (0x17 bit 3) is 0: the chip would leave I²C "
                                "slave mode and could not be verified; set ENSL = 1")

"""Configure and check a sensor's iC-MQ interpolator through an I²C bridge.

:class:`ICMQ` does what a calibration engineer does with a sensor: check the chip release
(CHPREL, 0x2F), read the configuration and the error registers, diff it against a file, and
program a file with the datasheet's sequence (END = 0, write 0x00..0x2E, END = 1 changing only
bit 7 of 0x02), verifying every step by read-back before anything goes to the EEPROM.

The EEPROM write keeps a power loss safe: the 47 bytes go first with END = 0 and the CRC-8 the
chip checks at power-up; only when the EEPROM reads back equal is END = 1 written (with its new
CRC) and read back. A sensor interrupted half-way therefore boots in standby or with its old
configuration, never enabled with a half-written one. EEPROM layout (device 0x50 per DEVID,
same addresses as the registers, CRC at 0x2F, page size) is in :class:`EepromLayout`: the
device ID and CRC routine are datasheet facts, the CRC address and page size are assumptions
(configurable).

:func:`read_sensor_config` returns a plain dict for the recording, and :class:`SensorConfigHook`
stores it in ``/sensor_config/<sensor>`` at the start and the end of an acquisition.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any

from orbitrig.host import icmq_registers as R
from orbitrig.host.icmq_bridge import I2CBridge, open_bridge
from orbitrig.host.icmq_config import SensorConfig, apply_setting, check_reachable
from orbitrig.host.errors import ChipReleaseError, I2CNakError, SensorError, VerifyError

def _compare_mask(address: int) -> int:
    # Read-back compares every bit but END, whose read "does not return the chip's state"
    # (datasheet F3 Table 8).
    return 0x7F if address == R.END_ADDRESS else 0xFF


@dataclass(frozen=True)
class EepromLayout:
    """Where the configuration lives in the sensor's serial EEPROM.

    ``device``: 7-bit I²C address (0x50: the datasheet's power-up device ID); ``crc_address``:
    the CRC-8 byte (0x2F, inferred, see ``icmq_registers``); ``page_size``: bytes per EEPROM
    write (8, an assumption that suits the smallest common I²C EEPROMs; a larger page also
    accepts 8-byte writes); ``ready_timeout_s``: how long to poll for the end of a write cycle."""

    device: int = R.EEPROM_DEVICE
    crc_address: int = R.EEPROM_CRC_ADDRESS
    page_size: int = 8
    ready_timeout_s: float = 0.1


@dataclass(frozen=True)
class Difference:
    """One configuration byte that differs between a file (``want``) and the chip (``have``)."""

    address: int
    name: str
    want: int
    have: int
    fields: dict[str, tuple[int, int]]

    def __str__(self) -> str:
        detail = ", ".join(f"{k} {w} → {h}" for k, (w, h) in self.fields.items())
        raw = f"0x{self.want:02X} → 0x{self.have:02X}"
        return f"0x{self.address:02X} {self.name}: file→chip {raw}" + \
            (f" ({detail})" if detail else "")


@dataclass(frozen=True)
class ErrorReadout:
    """The error registers: RAM 0x30–0x33 and the intermediate buffer 0x40–0x43 (raw bytes:
    the bit meanings are not in the datasheet facts)."""

    ram: bytes
    buffer: bytes

    @property
    def any(self) -> bool:
        """Whether any error bit is set."""
        return any(self.ram) or any(self.buffer)

    def as_dict(self) -> dict[str, str]:
        """Hex strings, for JSON and the recording."""
        return {"ram_0x30": self.ram.hex(), "buffer_0x40": self.buffer.hex()}


@dataclass
class ProgramReport:
    """What :meth:`ICMQ.program` did."""

    chip: str
    written: int = 0
    stored: bool = False
    steps: list[str] = field(default_factory=list)
    errors_after: ErrorReadout | None = None


def diff_images(want: bytes, have: bytes) -> list[Difference]:
    """Byte-by-byte differences of two 47-byte images, END bit ignored, fields decoded."""
    out = []
    for a in range(R.CONFIG_SIZE):
        m = _compare_mask(a)
        if (want[a] ^ have[a]) & m:
            reg = R.REGISTERS[a]
            fields = {f.name: (f.get(want[a]), f.get(have[a])) for f in reg.fields
                      if f.name != "END" and f.get(want[a]) != f.get(have[a])}
            out.append(Difference(a, reg.name, want[a], have[a], fields))
    return out


class ICMQ:
    """One sensor's iC-MQ on an :class:`~orbitrig.host.icmq_bridge.I2CBridge`."""

    def __init__(self, bridge: I2CBridge, *, device: int = R.CHIP_DEVICE,
                 eeprom: EepromLayout | None = None) -> None:
        self.bridge = bridge
        self.device = device
        self.eeprom = eeprom or EepromLayout()

    @property
    def where(self) -> str:
        """The port, for messages."""
        return f"port {self.bridge.description}"

    # -- reading -----------------------------------------------------------------------------
    def chip_release(self, expected: int | None = None) -> int:
        """Read CHPREL; raise ChipReleaseError unless it is an iC-MQ (and ``expected``)."""
        code = self.bridge.read(self.device, R.CHPREL_ADDRESS, 1)[0]
        name = R.release_name(code)
        if name is None:
            known = ", ".join(f"0x{c:02X} {n}" for c, n in R.CHIP_RELEASES.items())
            raise ChipReleaseError(f"{self.where}: CHPREL (0x2F) reads 0x{code:02X}, not an iC-MQ "
                                   f"release ({known}); check which device answers at 0x55")
        if expected is not None and code != expected:
            raise ChipReleaseError(f"{self.where}: chip is {name} (CHPREL 0x{code:02X}) but the "
                                   f"configuration is for {R.release_name(expected)} "
                                   f"(0x{expected:02X}); use a configuration made for {name}")
        return code

    def read_config(self) -> bytes:
        """The 47 configuration registers 0x00..0x2E (bit 7 of 0x02 as the chip reads it)."""
        return self.bridge.read(self.device, R.CONFIG_FIRST, R.CONFIG_SIZE)

    def read_errors(self) -> ErrorReadout:
        """Error RAM 0x30–0x33 and error buffer 0x40–0x43."""
        ram = self.bridge.read(self.device, R.ERROR_RAM.start, len(R.ERROR_RAM))
        buf = self.bridge.read(self.device, R.ERROR_BUFFER.start, len(R.ERROR_BUFFER))
        return ErrorReadout(ram, buf)

    def read_eeprom(self) -> tuple[bytes, int]:
        """The EEPROM's 47 configuration bytes and its stored CRC-8."""
        e = self.eeprom
        data = self._eeprom_read(0, R.CONFIG_SIZE)
        crc = self._eeprom_read(e.crc_address, 1)[0]
        return data, crc

    def snapshot(self, expected_release: int | None = None) -> SensorConfig:
        """The chip's current configuration as a :class:`SensorConfig` (END shown as 1)."""
        code = self.chip_release(expected_release)
        return SensorConfig(self.read_config(), chip=code, source=self.where)

    def diff(self, config: SensorConfig) -> list[Difference]:
        """Differences between a file and the chip's registers (END ignored)."""
        return diff_images(config.image, self.read_config())

    def diff_eeprom(self, config: SensorConfig) -> list[Difference]:
        """Differences between a file and the EEPROM (plus a bad CRC, reported at 0x2F)."""
        data, crc = self.read_eeprom()
        out = diff_images(config.image, data)
        if crc != R.eeprom_crc(data):
            out.append(Difference(self.eeprom.crc_address, "CRC", R.eeprom_crc(data), crc, {}))
        return out

    # -- writing -----------------------------------------------------------------------------
    def _write_verified(self, address: int, data: bytes, step: str) -> None:
        self.bridge.write(self.device, address, data)
        back = self.bridge.read(self.device, address, len(data))
        bad = [address + i for i, (w, h) in enumerate(zip(data, back))
               if (w ^ h) & _compare_mask(address + i)]
        if bad:
            shown = ", ".join(f"0x{a:02X} wrote 0x{data[a - address]:02X} "
                              f"read 0x{back[a - address]:02X}" for a in bad[:4])
            raise VerifyError(f"{self.where}: {step}: read-back differs at {len(bad)} address"
                              f"{'es' if len(bad) > 1 else ''} ({shown}); EEPROM not written, "
                              "chip left in standby (END = 0); check the supply and retry")

    def _set_end(self, end: bool) -> int:
        """Change only bit 7 of 0x02 (as the datasheet prescribes); returns the byte written."""
        cur = self.bridge.read(self.device, R.END_ADDRESS, 1)[0]
        val = (cur | R.END_MASK) if end else (cur & ~R.END_MASK & 0xFF)
        self.bridge.write(self.device, R.END_ADDRESS, bytes((val,)))
        return val

    def write_settings(self, settings: dict[str, int], *, enable: bool = True) -> bytes:
        """Change named fields or raw registers in the chip's RAM (not the EEPROM), with the END
        sequence and read-back. Returns the new image."""
        self.chip_release()
        image = self.read_config()
        new = image
        for name, value in settings.items():
            new = apply_setting(new, name, value, "setting")
        check_reachable(new, "setting")
        self._set_end(False)
        changed = [a for a in range(R.CONFIG_SIZE) if (new[a] ^ image[a]) & _compare_mask(a)]
        for a in changed:
            val = new[a] & ~R.END_MASK & 0xFF if a == R.END_ADDRESS else new[a]
            self._write_verified(a, bytes((val,)), f"write 0x{a:02X}")
        if enable:
            self._set_end(True)
        return new

    def program(self, config: SensorConfig, *, store: bool = True) -> ProgramReport:
        """Write a configuration with the END sequence, verify it, and (``store``) commit it to
        the EEPROM, which is written only after the chip's read-back matched."""
        code = self.chip_release(config.chip)
        check_reachable(config.image, config.source)
        rep = ProgramReport(chip=R.release_name(code) or "")
        standby = bytearray(config.image)
        standby[R.END_ADDRESS] &= ~R.END_MASK & 0xFF

        self._set_end(False)
        rep.steps.append("END=0")
        self._write_verified(R.CONFIG_FIRST, bytes(standby), "write 0x00..0x2E")
        rep.written = R.CONFIG_SIZE
        rep.steps.append("write 0x00..0x2E, verified")
        end_byte = self._set_end(True)
        rep.steps.append("END=1")
        if (end_byte ^ config.image[R.END_ADDRESS]) & 0x7F:
            raise VerifyError(f"{self.where}: 0x02 changed while enabling (bits 6:0 "
                              f"0x{end_byte & 0x7F:02X}, file "
                              f"0x{config.image[R.END_ADDRESS] & 0x7F:02X}); EEPROM not written")
        bad = diff_images(config.image, self.read_config())
        if bad:
            raise VerifyError(f"{self.where}: after END=1 the chip reads differently ({bad[0]}); "
                              "EEPROM not written")
        rep.steps.append("read-back after END=1 verified")
        rep.errors_after = self.read_errors()
        if store:
            self._store(config.image, standby)
            rep.stored = True
            rep.steps.append("EEPROM written and verified, END=1 stored last")
        return rep

    # -- EEPROM ------------------------------------------------------------------------------
    def _store(self, image: bytes, standby: bytes | bytearray) -> None:
        e = self.eeprom
        self._eeprom_write(0, bytes(standby))
        self._eeprom_write(e.crc_address, bytes((R.eeprom_crc(bytes(standby)),)))
        data, crc = self.read_eeprom()
        if data != bytes(standby) or crc != R.eeprom_crc(bytes(standby)):
            bad = [a for a in range(R.CONFIG_SIZE) if data[a] != standby[a]]
            which = "at " + ", ".join(f"0x{a:02X}" for a in bad[:4]) if bad else "CRC"
            raise VerifyError(f"{self.where}: EEPROM read-back differs ({which})"
                              "; END=1 not stored, the sensor will boot in standby; "
                              "retry, or replace the EEPROM")
        # END = 1 last, with the CRC that matches it.
        self._eeprom_write(R.END_ADDRESS, bytes((image[R.END_ADDRESS],)))
        self._eeprom_write(e.crc_address, bytes((R.eeprom_crc(image),)))
        data, crc = self.read_eeprom()
        if data != image or crc != R.eeprom_crc(image):
            raise VerifyError(f"{self.where}: EEPROM read-back after storing END=1 differs; "
                              "the sensor may boot in standby; program it again")

    def _eeprom_ready(self, deadline: float) -> None:
        # Acknowledge polling: the EEPROM NAKs its address until its write cycle is over.
        while True:
            try:
                self.bridge.read(self.eeprom.device, 0, 1)
                return
            except I2CNakError:
                if time.monotonic() > deadline:
                    raise I2CNakError(f"{self.where}: EEPROM 0x{self.eeprom.device:02X} still "
                                      f"busy after {self.eeprom.ready_timeout_s:g} s; check "
                                      "its supply and write protection") from None
                time.sleep(0.0005)

    def _eeprom_read(self, address: int, count: int) -> bytes:
        self._eeprom_ready(time.monotonic() + self.eeprom.ready_timeout_s)
        return self.bridge.read(self.eeprom.device, address, count)

    def _eeprom_write(self, address: int, data: bytes) -> None:
        page = self.eeprom.page_size
        i = 0
        while i < len(data):
            a = address + i
            n = min(page - a % page, len(data) - i)
            self._eeprom_ready(time.monotonic() + self.eeprom.ready_timeout_s)
            self.bridge.write(self.eeprom.device, a, data[i:i + n])
            i += n
        self._eeprom_ready(time.monotonic() + self.eeprom.ready_timeout_s)


def read_sensor_config(port: str, *, name: str = "", bridge: I2CBridge | None = None,
                       timeout_s: float = 0.25, retries: int = 3) -> dict:
    """Read one sensor's configuration for the recording: a plain dict with ``sensor``,
    ``port``, ``chprel`` (int), ``release`` (str), ``registers`` (47 bytes, END bit as read),
    ``errors_ram``/``errors_buffer`` (4 bytes each), ``fields`` (name → int), ``toml`` (the
    configuration as a file, what ``orbitrig sensor dump`` writes) and ``read_at`` (UNIX s)."""
    own = bridge is None
    br = bridge if bridge is not None else open_bridge(port, timeout_s=timeout_s, retries=retries)
    try:
        chip = ICMQ(br)
        cfg = chip.snapshot()
        regs = chip.read_config()
        err = chip.read_errors()
    finally:
        if own:
            br.close()
    cfg = SensorConfig(cfg.image, chip=cfg.chip, sensor=name, source=cfg.source)
    return {"sensor": name, "port": port, "chprel": cfg.chip,
            "release": R.release_name(cfg.chip) if cfg.chip is not None else "",
            "registers": regs, "errors_ram": err.ram, "errors_buffer": err.buffer,
            "fields": cfg.fields, "toml": cfg.to_toml(), "read_at": time.time()}


def read_rig_sensor_configs(sensors: list, **kwargs: object) -> dict[str, dict]:
    """:func:`read_sensor_config` for every rig ``[[sensor]]`` that names a ``port``; a sensor
    that cannot be read raises SensorError naming it."""
    out = {}
    for s in sensors:
        if not getattr(s, "port", ""):
            continue
        try:
            out[s.name] = read_sensor_config(s.port, name=s.name, **kwargs)  # type: ignore[arg-type]
        except SensorError as exc:
            raise type(exc)(f"sensor '{s.name}': {exc}") from None
    return out


def recording_info(config: dict, when: str) -> dict:
    """The JSON-able ``info`` of a :func:`read_sensor_config` dict for the recording."""
    info = {k: v for k, v in config.items() if not isinstance(v, (bytes, bytearray))}
    info["errors_ram"] = config["errors_ram"].hex()
    info["errors_buffer"] = config["errors_buffer"].hex()
    info["when"] = when
    return info


class SensorConfigHook:
    """Acquisition hook (``orbitrig.host.acquire.AcquisitionHook`` protocol): reads back the iC-MQ
    of every rig sensor that names a ``port`` and stores it with ``writer.set_sensor_config`` —
    at the start (a sensor that cannot be read stops the acquisition before arm: its data could
    not be trusted), and again at the stop (the error registers then tell whether the chip saw
    errors during the run; a failure there only warns)."""

    def __init__(self, sensors: list | None = None, *, timeout_s: float = 0.25,
                 retries: int = 3) -> None:
        self.sensors = sensors
        self.timeout_s = timeout_s
        self.retries = retries
        self.read: dict[str, dict] = {}

    def _read(self, writer: Any, when: str) -> None:
        sensors = self.sensors if self.sensors is not None else list(writer.rig.sensors)
        got = read_rig_sensor_configs(sensors, timeout_s=self.timeout_s, retries=self.retries)
        for name, cfg in got.items():
            writer.set_sensor_config(name, cfg["registers"], recording_info(cfg, when))
        self.read.update(got)

    def on_start(self, writer: Any, board: Any) -> None:
        """Read every configured sensor before arm."""
        self._read(writer, "start")

    def on_stop(self, writer: Any, board: Any) -> None:
        """Read them again after the stream ended."""
        self._read(writer, "stop")

"""Sensor configuration files and the register model."""

from __future__ import annotations

import pytest
from hypothesis import given
from hypothesis import strategies as st

from orbitrig.host import icmq_registers as R
from orbitrig.host.errors import SensorConfigError
from orbitrig.host.icmq_config import SensorConfig, apply_setting
from orbitrig.sim import icmq_chip as S


def base_text(**extra: str) -> str:
    return SensorConfig(S.default_config(), chip=0x09, sensor="s0").to_toml() + "".join(
        extra.values())


def test_crc8_routine_matches_catalogue_variants():
    # The datasheet routine (poly 0x11D, MSB first) with other start values is a catalogued
    # CRC-8: HITAG (init 0xFF) checks 0xB4, I-CODE (init 0xFD) 0x7E, MIFARE-MAD (init 0xC7) 0x99.
    assert R.crc8_11d(b"123456789", 0xFF) == 0xB4
    assert R.crc8_11d(b"123456789", 0xFD) == 0x7E
    assert R.crc8_11d(b"123456789", 0xC7) == 0x99


@given(st.binary(min_size=47, max_size=47))
def test_host_and_chip_crc_agree(cfg):
    assert R.eeprom_crc(cfg) == S.config_crc(cfg)


def test_register_model_facts():
    assert R.REGISTERS[0x2F].name == "CHPREL" and R.REGISTERS[0x2F].access == "ro"
    assert R.FIELD_BY_NAME["END"].address == 0x02 and R.FIELD_BY_NAME["END"].mask == 0x80
    assert R.FIELD_BY_NAME["ENSL"].mask == 0x08 and R.FIELD_BY_NAME["ENSL"].address == 0x17
    abz = R.REGISTERS[0x19]
    assert abz.name == "CFGABZ" and abz.known_mask == 0xFF
    assert [f.name for f in abz.fields] == ["INVA", "INVB", "INVZ", "SWAPAB", "ZGATE"]
    assert R.REGISTERS[0x10].name == "ADJ" and R.REGISTERS[0x10].fields == ()
    assert all(R.REGISTERS[a].access == "ro" for a in list(R.ERROR_RAM) + list(R.ERROR_BUFFER))
    assert R.release_code("iC-MQX1") == 0x09 and R.release_code("ic-mq3") == 0x04
    with pytest.raises(ValueError):
        R.release_code("iC-MU")


def test_round_trip():
    cfg = SensorConfig(bytes(range(47)), chip=0x08, sensor="s120", note='a "quoted" note')
    img = bytearray(cfg.image)
    img[0x17] |= 0x08
    cfg = SensorConfig(bytes(img), chip=0x08, sensor="s120", note=cfg.note)
    again = SensorConfig.from_text(cfg.to_toml())
    assert again.image == cfg.image and again.chip == 0x08
    assert again.sensor == "s120" and again.note == cfg.note
    assert again.image[0x02] & 0x80                  # END always 1 in a configuration


def test_fields_apply_on_top_of_registers():
    cfg = SensorConfig.from_text(base_text(f="[fields]\nINVA = true\nZGATE = 0x9\n0x05 = 0x44\n"))
    assert cfg.image[0x19] == 0x89 and cfg.image[0x05] == 0x44
    assert cfg.fields["INVA"] == 1 and cfg.overrides == {"INVA": 1, "ZGATE": 9, "0x05": 0x44}


@pytest.mark.parametrize("extra, message", [
    ("[fields]\nEND = 0\n", "END is set by the programming sequence"),
    ("[fields]\nIPF = 4\n", "unknown field"),
    ("[fields]\nZGATE = 16\n", "ZGATE takes 0..15"),
    ("[fields]\n0x2F = 1\n", "only 0x00..0x2E"),
    ("[fields]\nENSL = 0\n", "ENSL .0x17 bit 3. is 0"),
    ("[fields]\nINVA = 'yes'\n", "expected an integer"),
])
def test_bad_fields(extra, message):
    with pytest.raises(SensorConfigError, match=message):
        SensorConfig.from_text(base_text(f=extra), "s0.toml")


@pytest.mark.parametrize("edit, message", [
    (lambda t: t.replace("0x2E = 0x00", ""), r"lacks 1 of 0x00..0x2E \(0x2E\)"),
    (lambda t: t.replace("0x05 = 0x00", "0x05 = 0x100"), r"\[registers\].0x05 must be a byte"),
    (lambda t: t.replace("0x05 = 0x00", "0x30 = 0x00"), "only 0x00..0x2E"),
    (lambda t: t.replace("0x05 = 0x00", "abc = 0x00"), "a key is an address"),
    (lambda t: t.replace("0x05 = 0x00", "0x05 = 0x00\n0x005 = 1"), "gives 0x05 twice"),
    (lambda t: t.replace('version = 1', 'version = 2'), "version 2 is not supported"),
    (lambda t: t.replace('chip = "iC-MQX1"', 'chip = "iC-MU"'), "chip: 'iC-MU' is not"),
    (lambda t: t.replace("\n[registers]", "\ncolour = 1\n[registers]"), "unknown key 'colour'"),
    (lambda t: t.replace("\n[registers]", "\n[regs]"), "unknown key 'regs'"),
    (lambda t: "x = [", "not valid TOML"),
])
def test_malformed_files_name_file_and_key(edit, message):
    with pytest.raises(SensorConfigError, match=message) as e:
        SensorConfig.from_text(edit(base_text()), "s0.toml")
    assert str(e.value).startswith("s0.toml: ") and "\n" not in str(e.value)


def test_unreadable_file(tmp_path):
    with pytest.raises(SensorConfigError, match="cannot read"):
        SensorConfig.from_toml(tmp_path / "missing.toml")
    p = tmp_path / "bin.toml"
    p.write_bytes(b"\xff\xfe\x00")
    with pytest.raises(SensorConfigError, match="not a text file"):
        SensorConfig.from_toml(p)


def test_apply_setting_raw_register():
    img = apply_setting(bytes(47), "0x2e", 0x7F)
    assert img[0x2E] == 0x7F
    with pytest.raises(SensorConfigError, match="takes 0..0xFF"):
        apply_setting(bytes(47), "0x01", 300)

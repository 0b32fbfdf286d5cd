"""iC-MQ programming: release check, END sequence order, verification, EEPROM commit, diff."""

from __future__ import annotations

import uuid

import pytest

from orbitrig.host.errors import ChipReleaseError, I2CNakError, SensorConfigError, VerifyError
from orbitrig.host.icmq import (ICMQ, EepromLayout, diff_images, read_rig_sensor_configs,
                                read_sensor_config)
from orbitrig.host.icmq_bridge import SerialBridge
from orbitrig.host.icmq_config import SensorConfig
from orbitrig.sim import icmq_chip as S


@pytest.fixture
def sensor():
    """Open a fresh simulated sensor: sensor(query) -> (ICMQ, simulated chip)."""
    names = []

    def make(query: str = "", name: str | None = None, **bridge):
        name = name or f"c{uuid.uuid4().hex[:8]}"
        names.append(name)
        bridge.setdefault("timeout_s", 0.05)
        br = SerialBridge.open(f"icmqsim://{name}" + (f"?{query}" if query else ""), **bridge)
        return ICMQ(br), S.chip(name)
    yield make
    for n in names:
        S.forget(n)


def target_config(**fields) -> SensorConfig:
    img = bytearray(S.default_config())
    img[0x05] = 0x3C
    img[0x10] = 0x21        # ADJ, kept raw
    img[0x2E] = 0xA5
    cfg = SensorConfig(bytes(img), chip=0x09)
    text = cfg.to_toml()
    if fields:
        text += "[fields]\n" + "".join(f"{k} = {v}\n" for k, v in fields.items())
    return SensorConfig.from_text(text)


@pytest.mark.parametrize("code", [0x04, 0x08, 0x09])
def test_known_releases_are_accepted(sensor, code):
    chip, _ = sensor(f"chprel={code:#x}")
    assert chip.chip_release() == code
    with pytest.raises(ChipReleaseError, match="use a configuration made for"):
        chip.chip_release(expected=0x04 if code != 0x04 else 0x09)


@pytest.mark.parametrize("code", [0x00, 0x07, 0xFF])
def test_other_releases_are_refused(sensor, code):
    chip, _ = sensor(f"chprel={code:#x}")
    with pytest.raises(ChipReleaseError, match="not an iC-MQ release"):
        chip.chip_release()


def test_program_follows_the_end_sequence(sensor):
    chip, sim = sensor()
    cfg = target_config(INVA=1, ZGATE=5)
    rep = chip.program(cfg)
    assert rep.stored and rep.written == 47
    writes = [t for t in sim.log if t.op == "write"]
    chip_w = [t for t in writes if t.device == 0x55]
    # 1: END = 0, changing only bit 7 of 0x02.
    assert chip_w[0].register == 0x02 and chip_w[0].data[0] & 0x80 == 0
    # 2: the whole configuration 0x00..0x2E, with END still 0.
    assert chip_w[1].register == 0x00 and len(chip_w[1].data) == 47
    assert chip_w[1].data[0x02] & 0x80 == 0
    assert chip_w[1].data[:2] + chip_w[1].data[3:] == cfg.image[:2] + cfg.image[3:]
    # 3: END = 1, bits 6:0 unchanged.
    assert chip_w[2].register == 0x02 and chip_w[2].data[0] == cfg.image[0x02] | 0x80
    assert len(chip_w) == 3
    # The EEPROM is written only after every chip write, and END = 1 goes to it last.
    first_eeprom = writes.index(next(t for t in writes if t.device == 0x50))
    assert all(t.device == 0x50 for t in writes[first_eeprom:])
    assert writes.index(chip_w[-1]) < first_eeprom
    eeprom_w = writes[first_eeprom:]
    end_writes = [t for t in eeprom_w if t.register <= 0x02 < t.register + len(t.data)]
    assert end_writes[0].data[0x02 - end_writes[0].register] & 0x80 == 0
    assert eeprom_w[-2].register == 0x02 and eeprom_w[-2].data == bytes((cfg.image[0x02],))
    assert eeprom_w[-1].register == 0x2F          # its CRC
    # Every EEPROM write stays inside one 8-byte page.
    assert all(t.register // 8 == (t.register + len(t.data) - 1) // 8 for t in eeprom_w)
    # Result: the chip and the EEPROM hold the file; a power cycle comes up enabled with it.
    assert sim.enabled and chip.diff(cfg) == [] and chip.diff_eeprom(cfg) == []
    sim.power_up()
    assert sim.enabled and sim.config == cfg.image


def test_non_verifying_chip_never_reaches_the_eeprom(sensor):
    chip, sim = sensor("stuck=0x05")
    before = bytes(sim.eeprom)
    with pytest.raises(VerifyError, match=r"0x05 wrote 0x3C read 0x00.*EEPROM not written"):
        chip.program(target_config())
    assert bytes(sim.eeprom) == before
    assert not any(t.device == 0x50 and t.op == "write" for t in sim.log)
    assert not sim.enabled                       # left in standby


def test_eeprom_that_does_not_verify_leaves_the_sensor_booting_in_standby(sensor):
    chip, sim = sensor("eeprom_stuck=0x2E")
    with pytest.raises(VerifyError, match="END=1 not stored"):
        chip.program(target_config())
    assert sim.eeprom[0x02] & 0x80 == 0          # END = 1 was never stored
    sim.power_up()
    assert not sim.enabled


def test_no_store_leaves_the_eeprom(sensor):
    chip, sim = sensor()
    before = bytes(sim.eeprom)
    rep = chip.program(target_config(SWAPAB=1), store=False)
    assert not rep.stored and bytes(sim.eeprom) == before
    assert chip.diff(target_config(SWAPAB=1)) == []


def test_program_refuses_another_release(sensor):
    chip, sim = sensor("chprel=0x04")
    with pytest.raises(ChipReleaseError, match="configuration is for iC-MQX1"):
        chip.program(target_config())
    assert not any(t.op == "write" for t in sim.log)


def test_programming_survives_a_flaky_bridge(sensor):
    chip, sim = sensor("flaky=0.15&seed=4", retries=8, timeout_s=0.02)
    cfg = target_config(INVB=1)
    chip.program(cfg)
    assert chip.bridge.stats.attempts > chip.bridge.stats.requests
    assert sim.config[:2] == cfg.image[:2] and chip.diff(cfg) == []


def test_eeprom_busy_is_polled_and_bounded(sensor):
    chip, _ = sensor("eeprom_busy_ms=3")
    chip.program(target_config())                # waits out each write cycle
    slow, _ = sensor("eeprom_busy_ms=200")
    slow.eeprom = EepromLayout(ready_timeout_s=0.01)
    with pytest.raises(I2CNakError, match="still busy"):
        slow.program(target_config())


def test_error_registers(sensor):
    chip, _ = sensor("errors=01020304")
    rep = chip.program(target_config())
    # Enabling copies the error RAM into the buffer.
    assert rep.errors_after.ram == bytes((1, 2, 3, 4))
    assert rep.errors_after.buffer == bytes((1, 2, 3, 4)) and rep.errors_after.any
    assert chip.read_errors().as_dict() == {"ram_0x30": "01020304", "buffer_0x40": "01020304"}


def test_diff_names_fields_and_ignores_end(sensor):
    chip, _ = sensor()
    cfg = target_config(INVA=1)
    d = {x.address: x for x in chip.diff(cfg)}
    assert set(d) == {0x05, 0x10, 0x19, 0x2E}
    assert d[0x19].fields == {"INVA": (1, 0)} and d[0x19].name == "CFGABZ"
    assert "INVA 1 → 0" in str(d[0x19])
    a = bytearray(cfg.image)
    a[0x02] ^= 0x80
    assert diff_images(cfg.image, bytes(a)) == []


def test_diff_eeprom_reports_a_bad_crc(sensor):
    chip, sim = sensor()
    sim.eeprom[0x2F] ^= 1
    cfg = SensorConfig(S.default_config())
    assert [x.name for x in chip.diff_eeprom(cfg)] == ["CRC"]


def test_write_settings_changes_only_what_is_asked(sensor):
    chip, sim = sensor()
    before = bytes(sim.eeprom)
    new = chip.write_settings({"INVZ": 1, "0x07": 0x11})
    assert new[0x19] == 0x20 and new[0x07] == 0x11
    chip_writes = [t for t in sim.log if t.op == "write"]
    assert [t.register for t in chip_writes] == [0x02, 0x07, 0x19, 0x02]
    assert sim.enabled and bytes(sim.eeprom) == before
    with pytest.raises(SensorConfigError, match="ENSL"):
        chip.write_settings({"ENSL": 0})


def test_blank_eeprom_chip_starts_in_standby_and_can_be_programmed(sensor):
    chip, sim = sensor("blank=1")
    assert not sim.enabled
    cfg = target_config()
    chip.program(cfg)
    sim.power_up()
    assert sim.enabled and sim.config == cfg.image


def test_read_sensor_config_is_plain_data(sensor):
    _, sim = sensor("chprel=0x08&errors=00000080", name="rec-s0")
    d = read_sensor_config("icmqsim://rec-s0", name="s0")
    assert d["sensor"] == "s0" and d["chprel"] == 0x08 and d["release"] == "iC-MQX"
    assert isinstance(d["registers"], bytes) and len(d["registers"]) == 47
    assert d["errors_ram"] == b"\x00\x00\x00\x80" and d["errors_buffer"] == b"\x00\x00\x00\x80"
    assert d["fields"]["DEVID"] == 0x50 and d["fields"]["ENSL"] == 1
    again = SensorConfig.from_text(d["toml"])
    assert again.image == SensorConfig(d["registers"]).image and again.sensor == "s0"


def test_read_rig_sensor_configs_names_the_failing_sensor(sensor):
    sensor(name="rig-a")
    sensor("absent=1", name="rig-b")

    class Sen:
        def __init__(self, name, port):
            self.name, self.port = name, port
    ok = read_rig_sensor_configs([Sen("a", "icmqsim://rig-a"), Sen("x", "")])
    assert list(ok) == ["a"]
    with pytest.raises(I2CNakError, match="^sensor 'b': "):
        read_rig_sensor_configs([Sen("b", "icmqsim://rig-b")], timeout_s=0.05)

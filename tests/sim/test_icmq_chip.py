"""The simulated iC-MQ, its EEPROM and the simulated bridge firmware (sim side only)."""

from __future__ import annotations

import time

import pytest
import serial

from orbitrig.sim import icmq_chip as S
from orbitrig.sim.serial_handlers import protocol_icmqsim as P


@pytest.fixture(autouse=True)
def _handlers():
    # What host does from the orbitrig.serial_handlers entry point; sim tests do it by hand.
    if "orbitrig.sim.serial_handlers" not in serial.protocol_handler_packages:
        serial.protocol_handler_packages.append("orbitrig.sim.serial_handlers")


def req(seq: int, cmd: int, payload: bytes = b"") -> bytes:
    body = bytes((seq, cmd, len(payload))) + payload
    c = S.crc16_ccitt(body)
    return bytes((S.SOF_REQUEST,)) + body + bytes((c >> 8, c & 0xFF))


def parse(out: bytes) -> list[tuple[int, int, bytes]]:
    frames = []
    while out:
        i = out.index(S.SOF_RESPONSE)
        n = out[i + 3]
        f = out[i:i + 6 + n]
        assert S.crc16_ccitt(f[1:4 + n]) == f[4 + n] << 8 | f[5 + n]
        frames.append((f[1], f[2], f[4:4 + n]))
        out = out[i + 6 + n:]
    return frames


def test_power_up_loads_a_valid_eeprom_and_enables_on_end():
    cfg = bytearray(S.default_config())
    cfg[0x19] = 0x90
    chip = S.ICMQChip(eeprom=bytearray(S.eeprom_image(bytes(cfg))))
    assert chip.enabled and chip.config == bytes(cfg)
    cfg[0x02] = 0x00                       # END = 0 in the EEPROM: comes up in standby
    chip = S.ICMQChip(eeprom=bytearray(S.eeprom_image(bytes(cfg))))
    assert not chip.enabled and chip.config[0x19] == 0x90


def test_power_up_with_a_bad_crc_starts_blank_in_standby():
    e = bytearray(S.eeprom_image(S.default_config()))
    e[0x05] ^= 0x01
    chip = S.ICMQChip(eeprom=e)
    assert not chip.eeprom_valid() and not chip.enabled and chip.config == bytes(47)


def test_end_does_not_read_back_and_enable_copies_errors():
    chip = S.ICMQChip(error_ram=b"\x11\x22\x33\x44", eeprom=bytearray(b"\xff" * 256))
    assert chip.i2c_read(0x55, 0x40, 4) == bytes(4)
    chip.i2c_write(0x55, 0x02, b"\x80")
    assert chip.enabled and chip.i2c_read(0x55, 0x02, 1) == b"\x00"
    assert chip.i2c_read(0x55, 0x40, 4) == b"\x11\x22\x33\x44"
    chip.i2c_write(0x55, 0x02, b"\x05")
    assert not chip.enabled and chip.i2c_read(0x55, 0x02, 1) == b"\x05"


def test_rom_and_stuck_registers_ignore_writes():
    chip = S.ICMQChip(chprel=0x08, stuck=frozenset({0x19}))
    chip.i2c_write(0x55, 0x2F, b"\x00")
    chip.i2c_write(0x55, 0x18, b"\x01\x02")
    assert chip.i2c_read(0x55, 0x2F, 1) == b"\x08"
    assert chip.i2c_read(0x55, 0x18, 2) == b"\x01\x00"


def test_eeprom_naks_during_its_write_cycle():
    chip = S.ICMQChip(eeprom_busy_s=0.02)
    chip.i2c_write(0x50, 0x10, b"\xAB")
    with pytest.raises(S.I2CNak):
        chip.i2c_read(0x50, 0x10, 1)
    time.sleep(0.025)
    assert chip.i2c_read(0x50, 0x10, 1) == b"\xAB"


def test_absent_chip_and_unknown_device_nak():
    chip = S.ICMQChip(absent=True)
    with pytest.raises(S.I2CNak):
        chip.i2c_read(0x55, 0, 1)
    with pytest.raises(S.I2CNak):
        S.ICMQChip().i2c_write(0x33, 0, b"\x00")


def test_firmware_answers_and_resynchronises():
    fw = S.BridgeFirmware(S.ICMQChip())
    info = parse(fw.feed(req(1, S.CMD_INFO)))
    assert info == [(1, S.ACK, bytes((1, 64)) + S.FIRMWARE_NAME)]
    # Two requests in one write, garbage between them.
    out = fw.feed(req(2, S.CMD_READ, bytes((0x55, 0x2F, 1))) + b"\x01\x02"
                  + req(3, S.CMD_WRITE, bytes((0x55, 0x07, 0x42))))
    assert parse(out) == [(2, S.ACK, b"\x09"), (3, S.ACK, b"")]
    assert fw.chip.registers[0x07] == 0x42


def test_corrupt_request_gets_nak_frame():
    fw = S.BridgeFirmware(S.ICMQChip())
    bad = bytearray(req(9, S.CMD_READ, bytes((0x55, 0x00, 1))))
    bad[-1] ^= 0xFF
    assert parse(fw.feed(bytes(bad))) == [(9, S.NAK_FRAME, b"")]
    assert parse(fw.feed(req(10, S.CMD_READ, bytes((0x55, 0x2F, 1))))) == [(10, S.ACK, b"\x09")]


def test_partial_frame_is_dropped_after_the_gap():
    fw = S.BridgeFirmware(S.ICMQChip(), gap_s=0.02)
    r = req(4, S.CMD_READ, bytes((0x55, 0x2F, 1)))
    assert fw.feed(r[:3], now=1.0) == b""
    # The rest arrives too late: the fragment is gone, and the next full request is answered.
    assert fw.feed(r[3:], now=1.5) == b""
    assert parse(fw.feed(r, now=1.51)) == [(4, S.ACK, b"\x09")]


@pytest.mark.parametrize("cmd, payload", [
    (0x7E, b""), (S.CMD_READ, bytes((0x55, 0, 0))), (S.CMD_READ, bytes((0x55, 0, 65))),
    (S.CMD_WRITE, bytes((0x55, 0))), (S.CMD_INFO, b"\x00")])
def test_bad_commands(cmd, payload):
    fw = S.BridgeFirmware(S.ICMQChip())
    assert parse(fw.feed(req(5, cmd, payload))) == [(5, S.BAD_COMMAND, b"")]


def test_i2c_naks_are_reported():
    fw = S.BridgeFirmware(S.ICMQChip(absent=True))
    assert parse(fw.feed(req(6, S.CMD_READ, bytes((0x55, 0, 1)))))[0][1] == S.NAK_ADDRESS


def test_scripted_faults_in_order():
    fw = S.BridgeFirmware(S.ICMQChip(), S.BridgeFaults(nak=1, drop=1, corrupt=1, bus_error=1))
    r = req(7, S.CMD_READ, bytes((0x55, 0x2F, 1)))
    assert parse(fw.feed(r))[0][1] == S.NAK_FRAME
    assert fw.feed(r) == b""
    with pytest.raises(AssertionError):
        parse(fw.feed(r))                       # wrong CRC
    assert parse(fw.feed(r))[0][1] == S.BUS_ERROR
    assert parse(fw.feed(r))[0] == (7, S.ACK, b"\x09")
    assert fw.injected == ["nak", "drop", "corrupt", "bus_error"]


def test_url_options():
    name, chip, faults, gap = P.parse_url(
        "icmqsim://s9?chprel=0x08&stuck=0x19,0x05&nak=2&flaky=0.5&seed=3&delay_ms=4&gap_ms=30")
    assert name == "s9" and chip["chprel"] == 8 and chip["stuck"] == {0x19, 0x05}
    assert (faults.nak, faults.flaky, faults.seed, faults.delay_s) == (2, 0.5, 3, 0.004)
    assert gap == 0.03
    assert P.parse_url("icmqsim://s9?nak=1")[1] is None     # no chip option: reuse the chip
    for bad in ("icmqsim://x?nak=many", "icmqsim://x?what=1", "icmqsim://x?config=zz",
                "icmqsim://x?errors=00"):
        with pytest.raises(serial.SerialException):
            P.parse_url(bad)


def test_port_keeps_the_chip_between_opens_and_delays_answers():
    S.forget("keep")
    try:
        p = serial.serial_for_url("icmqsim://keep?fresh=1&delay_ms=30", timeout=0.2)
        p.write(req(1, S.CMD_WRITE, bytes((0x55, 0x09, 0x5A))))
        assert p.in_waiting == 0                 # the answer is still on its way
        assert p.read(6)[2] == S.ACK
        p.close()
        p = serial.serial_for_url("icmqsim://keep", timeout=0.2)
        p.write(req(2, S.CMD_READ, bytes((0x55, 0x09, 1))))
        assert p.read(7)[4] == 0x5A
        p.close()
    finally:
        S.forget("keep")


def test_read_times_out_when_nothing_comes():
    p = serial.serial_for_url("icmqsim://quiet?fresh=1", timeout=0.02)
    try:
        t0 = time.monotonic()
        assert p.read(1) == b""
        assert time.monotonic() - t0 >= 0.015
    finally:
        p.close()
        S.forget("quiet")

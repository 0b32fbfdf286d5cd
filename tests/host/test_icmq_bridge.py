"""The bridge protocol: framing and CRC, and the host's retry/NAK/timeout handling."""

from __future__ import annotations

import uuid

import pytest
import serial
from hypothesis import given
from hypothesis import strategies as st

from orbitrig.host import icmq_bridge as B
from orbitrig.host.errors import BridgeError, BridgeTimeoutError, I2CNakError
from orbitrig.sim import icmq_chip as S


@pytest.fixture
def url():
    """A fresh simulated chip per test: returns a function building its URL with options."""
    name = f"t{uuid.uuid4().hex[:8]}"

    def make(query: str = "") -> str:
        return f"icmqsim://{name}" + (f"?{query}" if query else "")
    yield make
    S.forget(name)


def test_crc16_check_value():
    # CRC-16/CCITT-FALSE catalogue check value.
    assert B.crc16(b"123456789") == 0x29B1
    assert S.crc16_ccitt(b"123456789") == 0x29B1


@given(st.binary(max_size=300))
def test_host_and_bridge_crc_agree(data):
    assert B.crc16(data) == S.crc16_ccitt(data)


@given(st.integers(0, 255), st.integers(0, 255), st.binary(max_size=255))
def test_frame_round_trip(seq, code, payload):
    raw = B.encode_frame(B.SOF_REQUEST, seq, code, payload)
    assert len(raw) == 6 + len(payload)
    f = B.decode_frame(raw, B.SOF_REQUEST)
    assert (f.seq, f.code, f.payload) == (seq, code, payload)


@given(st.binary(min_size=1, max_size=40), st.data())
def test_any_single_bit_flip_is_detected(payload, data):
    raw = bytearray(B.encode_frame(B.SOF_RESPONSE, 7, 0, payload))
    i = data.draw(st.integers(4, len(raw) - 1))     # payload and CRC bytes
    raw[i] ^= 1 << data.draw(st.integers(0, 7))
    with pytest.raises(ValueError):
        B.decode_frame(bytes(raw), B.SOF_RESPONSE)


def test_decode_rejects_wrong_length_and_start():
    raw = B.encode_frame(B.SOF_RESPONSE, 1, 0, b"ab")
    with pytest.raises(ValueError, match="length"):
        B.decode_frame(raw + b"x", B.SOF_RESPONSE)
    with pytest.raises(ValueError, match="start"):
        B.decode_frame(raw, B.SOF_REQUEST)
    with pytest.raises(ValueError):
        B.encode_frame(B.SOF_REQUEST, 0, 0, bytes(256))


def test_host_request_is_understood_by_the_simulated_bridge():
    fw = S.BridgeFirmware(S.ICMQChip(chprel=0x08))
    req = B.encode_frame(B.SOF_REQUEST, 42, B.CMD_I2C_READ, bytes((0x55, 0x2F, 1)))
    # Split across writes, with line noise first: the bridge resynchronises on the start byte.
    out = fw.feed(b"\x00\x13" + req[:3]) + fw.feed(req[3:])
    f = B.decode_frame(out, B.SOF_RESPONSE)
    assert (f.seq, f.code, f.payload) == (42, B.ST_ACK, b"\x08")


def test_open_reads_info(url):
    with B.open_bridge(url()) as br:
        assert br.bridge_info.protocol == B.PROTOCOL_VERSION
        assert br.bridge_info.name == "orbitrig-sim-bridge"
        assert br.read(0x55, 0x2F, 1) == b"\x09"


def test_handlers_registered_once():
    B.register_serial_handlers()
    B.register_serial_handlers()
    assert serial.protocol_handler_packages.count("orbitrig.sim.serial_handlers") == 1


@pytest.mark.parametrize("query, counter", [
    ("nak=2", "naks"), ("drop=2", "timeouts"), ("corrupt=2", "crc_errors"),
    ("bus_error=2", "naks")])
def test_transport_faults_are_retried(url, query, counter):
    with B.SerialBridge.open(url(query), timeout_s=0.03, retries=3) as br:
        # INFO on open took the first faulted attempts; the chip read works afterwards.
        assert br.read(0x55, 0x2F, 1) == b"\x09"
        assert getattr(br.stats, counter) == 2
        assert br.stats.attempts == br.stats.requests + 2


def test_line_noise_before_answers_is_skipped(url):
    with B.SerialBridge.open(url("noise=7"), timeout_s=0.05) as br:
        assert br.read(0x55, 0x00, 47)[0] == 0x50
        assert br.stats.attempts == br.stats.requests


def test_persistent_nak_fails_after_retries(url):
    with pytest.raises(BridgeError, match="NAK_FRAME after 3 attempts") as e:
        B.SerialBridge.open(url("nak=10"), timeout_s=0.03, retries=2)
    assert "\n" not in str(e.value)


def test_silent_bridge_times_out(url):
    with pytest.raises(BridgeTimeoutError, match="no answer within 0.02 s after 2 attempts"):
        B.SerialBridge.open(url("drop=10"), timeout_s=0.02, retries=1, ready_timeout_s=0)


def test_open_waits_for_a_booting_bridge(url):
    """INFO is asked again until ``ready_timeout_s`` has passed, not only ``retries`` times."""
    with B.SerialBridge.open(url("drop=6"), timeout_s=0.02, retries=1,
                             ready_timeout_s=2.0) as br:
        assert br.stats.timeouts == 6 and br.bridge_info is not None
    with pytest.raises(BridgeTimeoutError, match=r"waited 0.05 s for the bridge to start"):
        B.SerialBridge.open(url("drop=50"), timeout_s=0.02, retries=0, ready_timeout_s=0.05)


def test_i2c_nak_is_not_retried(url):
    with B.SerialBridge.open(url("absent=1"), timeout_s=0.05) as br:
        with pytest.raises(I2CNakError, match="0x55 did not acknowledge"):
            br.read(0x55, 0x2F, 1)
        assert br.stats.attempts == br.stats.requests


def test_long_transfers_are_split(url):
    with B.SerialBridge.open(url("eeprom_busy_ms=0")) as br:
        br.max_transfer = 5
        data = bytes(range(1, 48))
        br.write(0x50, 0, data)       # the EEPROM stores any byte
        assert br.read(0x50, 0, 47) == data
        assert br.stats.requests == 1 + 10 + 10


def test_unknown_url_option_and_bad_port_give_one_line_errors(url):
    with pytest.raises(BridgeError, match="unknown option 'bogus'"):
        B.open_bridge(url("bogus=1"))
    with pytest.raises(BridgeError, match="cannot open"):
        B.open_bridge("/dev/orbitrig-no-such-port")


class ScriptedPort:
    """A pyserial-like port whose answers a test scripts per request."""

    def __init__(self, answer):
        self.answer = answer
        self.rx = bytearray()
        self.is_open = True
        self.timeout = 0
        self.port = "scripted"

    @property
    def in_waiting(self):
        return len(self.rx)

    def reset_input_buffer(self):
        self.rx.clear()

    def write(self, data):
        f = B.decode_frame(bytes(data), B.SOF_REQUEST)
        self.rx += self.answer(f)

    def read(self, n):
        out = bytes(self.rx[:n])
        del self.rx[:n]
        return out

    def close(self):
        self.is_open = False


def test_stale_answers_are_skipped():
    def answer(f):
        stale = B.encode_frame(B.SOF_RESPONSE, (f.seq - 1) & 0xFF, B.ST_ACK, b"old")
        return stale + B.encode_frame(B.SOF_RESPONSE, f.seq, B.ST_ACK, b"new")
    br = B.SerialBridge(ScriptedPort(answer), timeout_s=0.05)
    assert br.transact(B.CMD_INFO, b"") == b"new"
    assert br.stats.stale == 1


def test_protocol_version_mismatch_is_refused(monkeypatch):
    port = ScriptedPort(lambda f: B.encode_frame(B.SOF_RESPONSE, f.seq, B.ST_ACK, b"\x02\x40fw"))
    monkeypatch.setattr(B, "open_port", lambda url, baudrate: port)
    with pytest.raises(BridgeError, match="protocol v2, this host v1"):
        B.SerialBridge.open("scripted")
    assert not port.is_open


def test_bad_command_is_reported_not_retried():
    port = ScriptedPort(lambda f: B.encode_frame(B.SOF_RESPONSE, f.seq, B.ST_BAD_COMMAND))
    br = B.SerialBridge(port, timeout_s=0.05)
    with pytest.raises(BridgeError, match="BAD_COMMAND"):
        br.read(0x55, 0, 1)
    assert br.stats.attempts == 1


def test_short_answer_is_an_error():
    port = ScriptedPort(lambda f: B.encode_frame(B.SOF_RESPONSE, f.seq, B.ST_ACK, b"\x01"))
    br = B.SerialBridge(port, timeout_s=0.05)
    with pytest.raises(BridgeError, match="returned 1"):
        br.read(0x55, 0, 3)

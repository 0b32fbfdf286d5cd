# orbitrig iC-MQ bridge firmware (MicroPython, Raspberry Pi Pico / RP2040).
#
# The serial-to-I2C bridge of docs/reference/icmq-bridge.md (protocol v1): binary frames from
# the host over the board's USB serial (sys.stdin / sys.stdout), register reads and writes on
# the I2C bus to the iC-MQ (device 0x55) and its configuration EEPROM (device 0x50).
#
# Copy this file to the board as main.py (firmware/icmq_bridge/README.md); it runs at every
# power-up. The wiring is the four constants below.
#
# Only MicroPython's standard modules are used (sys, select, time, machine, micropython), so
# the same file runs under CPython with stand-ins for machine/micropython (the tests do that).

import select
import sys
import time

import machine
import micropython

I2C_ID = 0            # the RP2040's I2C0 ...
SDA_PIN = 4           # ... on GP4 (Pico pin 6)
SCL_PIN = 5           # ... and GP5 (Pico pin 7)
I2C_FREQ = 80000      # Hz: the iC-MQ's configuration clock without ENFAST

NAME = b"orbitrig-pico-bridge"
PROTOCOL = 1
MAX_TRANSFER = 64
GAP_MS = 20           # a partial request is dropped after this long without a byte

SOF_REQUEST = 0xA5
SOF_RESPONSE = 0x5A
CMD_INFO = 0x01
CMD_READ = 0x10
CMD_WRITE = 0x11
ACK = 0x00
NAK_FRAME = 0x01
NAK_ADDRESS = 0x02
NAK_DATA = 0x03
BAD_COMMAND = 0x04
BUS_ERROR = 0x05

# errno values of machine.I2C's OSError: no device at the address, I/O error (a byte not
# acknowledged), a timeout (SCL held low, clock stretched too long).
_ENODEV = 19
_EIO = 5
_ETIMEDOUT = 110


def _crc_table():
    t = []
    for i in range(256):
        c = i << 8
        for _ in range(8):
            c = ((c << 1) ^ 0x1021) if c & 0x8000 else (c << 1)
        t.append(c & 0xFFFF)
    return t


_CRC = _crc_table()


def crc16(data, crc=0xFFFF):
    """CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF), table-driven."""
    for b in data:
        crc = ((crc << 8) & 0xFFFF) ^ _CRC[((crc >> 8) ^ b) & 0xFF]
    return crc


def frame(seq, status, payload=b""):
    """A response frame: 0x5A, SEQ, STATUS, LEN, payload, CRC-16 high byte first."""
    body = bytes((seq, status, len(payload))) + payload
    c = crc16(body)
    return bytes((SOF_RESPONSE,)) + body + bytes((c >> 8, c & 0xFF))


def i2c_status(exc):
    """The protocol status for an OSError of machine.I2C."""
    code = exc.args[0] if exc.args else 0
    if code == _ENODEV:
        return NAK_ADDRESS
    if code == _EIO:
        return NAK_DATA
    return BUS_ERROR       # ETIMEDOUT and anything else: the bus itself is at fault


def execute(i2c, seq, cmd, p):
    """Carry out one well-formed request; returns the response frame."""
    if cmd == CMD_INFO:
        if p:
            return frame(seq, BAD_COMMAND)
        return frame(seq, ACK, bytes((PROTOCOL, MAX_TRANSFER)) + NAME)
    if cmd == CMD_READ:
        if len(p) != 3 or not 1 <= p[2] <= MAX_TRANSFER:
            return frame(seq, BAD_COMMAND)
        try:
            data = i2c.readfrom_mem(p[0], p[1], p[2])
        except OSError as exc:
            return frame(seq, i2c_status(exc))
        return frame(seq, ACK, bytes(data))
    if cmd == CMD_WRITE:
        if not 3 <= len(p) <= 2 + MAX_TRANSFER:
            return frame(seq, BAD_COMMAND)
        try:
            i2c.writeto_mem(p[0], p[1], p[2:])
        except OSError as exc:
            return frame(seq, i2c_status(exc))
        return frame(seq, ACK)
    return frame(seq, BAD_COMMAND)


class Parser:
    """Collects request bytes (``buf`` always starts with a start byte); :meth:`feed` returns
    the responses owed once a frame is complete."""

    def __init__(self, i2c):
        self.i2c = i2c
        self.buf = bytearray()

    def feed(self, byte):
        buf = self.buf
        if not buf and byte != SOF_REQUEST:
            return ()                         # line noise between frames
        buf.append(byte)
        out = []
        while len(buf) >= 4 and len(buf) >= 6 + buf[3]:
            n = buf[3]
            body = bytes(buf[1:4 + n])
            if crc16(body) == (buf[4 + n] << 8 | buf[5 + n]):
                out.append(execute(self.i2c, body[0], body[1], body[3:]))
                buf[:] = buf[6 + n:]
                continue
            # a corrupt request: NAK_FRAME with its (possibly corrupt) SEQ, then go on from
            # the next start byte after this one
            out.append(frame(buf[1], NAK_FRAME))
            i = 1
            while i < len(buf) and buf[i] != SOF_REQUEST:
                i += 1
            buf[:] = buf[i:]
        return out

    def drop_partial(self):
        self.buf[:] = b""


def write_all(out, data):
    mv = memoryview(data)
    while len(mv):
        n = out.write(mv)
        mv = mv[n if n else len(mv):]
    flush = getattr(out, "flush", None)
    if flush is not None:
        flush()


def serve(stdin, inp, out, i2c):
    """Answer requests from ``inp`` on ``out`` (``stdin`` is what is polled) until a Ctrl-C
    byte (0x03) arrives between frames: then return, so the board's REPL (and ``mpremote``)
    is reachable again."""
    poller = select.poll()
    poller.register(stdin, select.POLLIN)
    parser = Parser(i2c)
    last = time.ticks_ms()
    while True:
        if not poller.poll(GAP_MS):
            continue
        b = inp.read(1)
        if not b:
            continue
        now = time.ticks_ms()
        if parser.buf and time.ticks_diff(now, last) > GAP_MS:
            parser.drop_partial()
        last = now
        if b[0] == 0x03 and not parser.buf:
            return
        for resp in parser.feed(b[0]):
            write_all(out, resp)


def main():
    # 0x03 is an ordinary byte inside a binary frame, not Ctrl-C (serve() handles it)
    micropython.kbd_intr(-1)
    try:
        i2c = machine.I2C(I2C_ID, sda=machine.Pin(SDA_PIN), scl=machine.Pin(SCL_PIN),
                          freq=I2C_FREQ)
        serve(sys.stdin, getattr(sys.stdin, "buffer", sys.stdin),
              getattr(sys.stdout, "buffer", sys.stdout), i2c)
    finally:
        micropython.kbd_intr(3)


main()

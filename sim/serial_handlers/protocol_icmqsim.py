"""``icmqsim://NAME?options`` — a pyserial port with a simulated bridge and iC-MQ behind it.

``NAME`` names the simulated chip in this process (default ``default``): opening the same name
again reaches the same chip, with whatever was written to it. Options (``&``-separated):

Chip options: any of them makes a new chip of that name (as if a new sensor were plugged in):
  ``chprel=0x09``        CHPREL code (0x04 iC-MQ3, 0x08 iC-MQX, 0x09 iC-MQX1; others for tests)
  ``config=HEX``         47 configuration bytes (94 hex digits) in the EEPROM, with a valid CRC
  ``blank=1``            an erased EEPROM (CRC invalid): the chip starts blank, in standby
  ``errors=HEX``         4 bytes of error RAM (0x30–0x33), copied to 0x40–0x43 on enable
  ``stuck=A[,A…]``       registers that ignore writes (a chip that does not verify)
  ``eeprom_stuck=A[,A…]`` EEPROM bytes that ignore writes
  ``eeprom_busy_ms=2``   EEPROM write-cycle time (its address is NAKed meanwhile)
  ``absent=1``           no chip answers at 0x55
  ``fresh=1``            a new default chip even without other chip options
Bridge options (this port only):
  ``nak=N`` ``drop=N`` ``corrupt=N`` ``bus_error=N``  fault the first N requests that way
  ``noise=N``  N garbage bytes before every answer;  ``flaky=P&seed=S``  random faults
  ``delay_ms=D``  answer latency;  ``gap_ms=G``  partial-frame drop time (default 20)
"""

from __future__ import annotations

import threading
import time
import urllib.parse

from serial.serialutil import PortNotOpenError, SerialBase, SerialException, to_bytes

from orbitrig.sim import icmq_chip as C

_CHIP_INT = {"chprel", "eeprom_busy_ms"}
_CHIP_OPTS = {"chprel", "config", "blank", "errors", "stuck", "eeprom_stuck", "eeprom_busy_ms",
              "absent", "fresh"}
_BRIDGE_INT = {"nak", "drop", "corrupt", "bus_error", "noise", "seed"}
_BRIDGE_FLOAT = {"flaky", "delay_ms", "gap_ms"}
USAGE = "icmqsim://NAME[?option=value&...] (see sim/serial_handlers/protocol_icmqsim.py)"


def _int(key: str, text: str) -> int:
    try:
        return int(text, 0)
    except ValueError:
        raise SerialException(f"icmqsim: option {key}={text!r} is not an integer") from None


def _hex(key: str, text: str, size: int) -> bytes:
    try:
        data = bytes.fromhex(text)
    except ValueError:
        raise SerialException(f"icmqsim: option {key} is not hex") from None
    if len(data) != size:
        raise SerialException(f"icmqsim: option {key} needs {size} bytes, got {len(data)}")
    return data


def parse_url(url: str) -> tuple[str, dict[str, object] | None, C.BridgeFaults, float]:
    """Split an ``icmqsim://`` URL into chip name, chip options (None: reuse the chip), bridge
    faults and frame gap (s)."""
    parts = urllib.parse.urlsplit(url)
    if parts.scheme.lower() != "icmqsim":
        raise SerialException(f"expected {USAGE}, got {url!r}")
    name = parts.netloc or parts.path.strip("/") or "default"
    chip_opts: dict[str, object] = {}
    faults = C.BridgeFaults()
    gap_s = 0.02
    given_chip = False
    for key, values in urllib.parse.parse_qs(parts.query, keep_blank_values=True).items():
        val = values[-1]
        if key in _CHIP_OPTS:
            given_chip = True
            if key == "chprel":
                chip_opts["chprel"] = _int(key, val) & 0xFF
            elif key == "config":
                chip_opts["eeprom"] = bytearray(C.eeprom_image(_hex(key, val, C.CONFIG_SIZE)))
            elif key == "blank":
                if _int(key, val):
                    chip_opts["eeprom"] = bytearray(b"\xff" * C.EEPROM_SIZE)
            elif key == "errors":
                chip_opts["error_ram"] = _hex(key, val, 4)
            elif key in ("stuck", "eeprom_stuck"):
                chip_opts[key] = frozenset(_int(key, a) for a in val.split(",") if a)
            elif key == "eeprom_busy_ms":
                chip_opts["eeprom_busy_s"] = _int(key, val) / 1000.0
            elif key == "absent":
                chip_opts["absent"] = bool(_int(key, val))
        elif key in _BRIDGE_INT:
            setattr(faults, key, _int(key, val))
        elif key in _BRIDGE_FLOAT:
            try:
                x = float(val)
            except ValueError:
                raise SerialException(f"icmqsim: option {key}={val!r} is not a number") from None
            if key == "flaky":
                faults.flaky = x
            elif key == "delay_ms":
                faults.delay_s = x / 1000.0
            else:
                gap_s = x / 1000.0
        else:
            known = ", ".join(sorted(_CHIP_OPTS | _BRIDGE_INT | _BRIDGE_FLOAT))
            raise SerialException(f"icmqsim: unknown option {key!r} (known: {known})")
    return name, (chip_opts if given_chip else None), faults, gap_s


class Serial(SerialBase):
    """The simulated port: bytes written go to the bridge firmware; its answers are read back."""

    is_open: bool           # set by SerialBase; declared for the type checker

    def open(self) -> None:
        """Parse the URL, attach to (or create) the chip, start a fresh bridge."""
        if self.is_open:
            raise SerialException("Port is already open.")
        if self._port is None:
            raise SerialException("Port must be configured before it can be used.")
        name, chip_opts, faults, gap_s = parse_url(self.portstr)
        try:
            if chip_opts is not None:
                C.forget(name)
                self.chip = C.chip(name, **chip_opts)
            else:
                self.chip = C.chip(name)
        except C.ChipSimError as exc:
            raise SerialException(f"icmqsim: {exc}") from None
        self.firmware = C.BridgeFirmware(self.chip, faults, gap_s=gap_s)
        self._pending: list[tuple[float, bytes]] = []
        self._rx = bytearray()
        self._cond = threading.Condition()
        self.is_open = True

    def close(self) -> None:
        """Close the port (the chip stays, as a sensor keeps its state)."""
        if self.is_open:
            self.is_open = False
            with self._cond:
                self._cond.notify_all()

    def _reconfigure_port(self) -> None:
        # Baud rate and framing do not matter to a simulated line.
        return

    def _collect(self) -> None:
        now = time.monotonic()
        keep = []
        for ready, data in self._pending:
            if ready <= now:
                self._rx += data
            else:
                keep.append((ready, data))
        self._pending = keep

    @property
    def in_waiting(self) -> int:
        """Bytes ready to be read."""
        if not self.is_open:
            raise PortNotOpenError()
        with self._cond:
            self._collect()
            return len(self._rx)

    def read(self, size: int = 1) -> bytes:
        """Read up to ``size`` bytes, waiting at most ``timeout`` seconds (None: forever)."""
        if not self.is_open:
            raise PortNotOpenError()
        deadline = None if self._timeout is None else time.monotonic() + self._timeout
        with self._cond:
            while True:
                self._collect()
                if len(self._rx) >= size or not self.is_open:
                    break
                now = time.monotonic()
                if deadline is not None and now >= deadline:
                    break
                waits = [r - now for r, _ in self._pending]
                if deadline is not None:
                    waits.append(deadline - now)
                self._cond.wait(max(0.0, min(waits)) if waits else None)
            out = bytes(self._rx[:size])
            del self._rx[:size]
            return out

    def write(self, data: bytes) -> int:
        """Hand the bytes to the bridge; its answer becomes readable after ``delay_ms``."""
        if not self.is_open:
            raise PortNotOpenError()
        data = to_bytes(data)
        answer = self.firmware.feed(data)
        if answer:
            with self._cond:
                self._pending.append((time.monotonic() + self.firmware.faults.delay_s, answer))
                self._cond.notify_all()
        return len(data)

    def reset_input_buffer(self) -> None:
        """Discard what was received (and answers still in flight)."""
        if not self.is_open:
            raise PortNotOpenError()
        with self._cond:
            self._rx.clear()
            self._pending.clear()

    def reset_output_buffer(self) -> None:
        """Nothing is buffered on the way out."""
        if not self.is_open:
            raise PortNotOpenError()

    def cancel_read(self) -> None:
        """Wake a blocked read."""
        with self._cond:
            self._cond.notify_all()

"""A stand-in for MicroPython's ``machine`` module, as much of it as the bridge firmware uses:
``Pin`` and ``I2C``, the I2C bus wired to a simulated iC-MQ and its EEPROM
(:class:`orbitrig.sim.icmq_chip.ICMQChip`).

``I2C`` raises what MicroPython's does: ``OSError(19)`` (ENODEV) when no device acknowledges
its address, ``OSError(5)`` (EIO) when a data byte is not acknowledged. The chip is
:data:`CHIP`, set by whoever runs the firmware (``tests/firmware/micropython_host.py``).
"""

from __future__ import annotations

from orbitrig.sim.icmq_chip import I2CNak, ICMQChip

ENODEV = 19
EIO = 5

#: The chip on the bus.
CHIP = ICMQChip()


class Pin:
    """A GPIO pin (only its number is kept)."""

    def __init__(self, pin: int | str, *args: object, **kwargs: object) -> None:
        self.pin = pin


class I2C:
    """``machine.I2C(id, *, scl, sda, freq)``: register reads and writes on :data:`CHIP`."""

    def __init__(self, bus_id: int, *, scl: Pin, sda: Pin, freq: int = 400_000,
                 timeout: int = 50_000) -> None:
        if bus_id not in (0, 1):
            raise ValueError(f"bad I2C id {bus_id}")
        self.bus_id, self.scl, self.sda, self.freq = bus_id, scl, sda, freq
        self.transfers = 0

    @staticmethod
    def _oserror(nak: I2CNak) -> OSError:
        return OSError(ENODEV if nak.part == "address" else EIO)

    def readfrom_mem(self, addr: int, memaddr: int, nbytes: int) -> bytes:
        """START, addr+W, memaddr, repeated START, addr+R, ``nbytes`` bytes, STOP."""
        self.transfers += 1
        try:
            return CHIP.i2c_read(addr, memaddr, nbytes)
        except I2CNak as nak:
            raise self._oserror(nak) from None

    def writeto_mem(self, addr: int, memaddr: int, buf: bytes) -> None:
        """START, addr+W, memaddr, ``buf``, STOP."""
        self.transfers += 1
        try:
            CHIP.i2c_write(addr, memaddr, bytes(buf))
        except I2CNak as nak:
            raise self._oserror(nak) from None

"""The capture core's register map (``fpga/SPEC.md`` §7) as data.

Names are the LabVIEW front-panel controls and indicators of the top-level VI, which is also
what ``nifpga.Session.registers[name]`` uses. The host, the emulator and the HDL tests all read
this table; nobody re-types a name or an address.
"""

from __future__ import annotations

from dataclasses import dataclass

from orbitrig.fpga.errors import RegisterError

FIRMWARE_ID = 0x4F524247          # ASCII "ORBG"
FIRMWARE_VERSION = (1, 0, 0)      # major, minor, patch; the host accepts the same major
DMA_FIFO_NAME = "Words"           # target-to-host DMA FIFO, element type U64

_TYPE_BITS = {"Bool": 1, "U8": 8, "U16": 16, "U32": 32, "U64": 64}


@dataclass(frozen=True)
class Register:
    """One control (``RW``/``W``) or indicator (``R``) of the core."""

    name: str
    type: str        # Bool, U8, U16, U32, U64
    access: str      # R, RW, W (W: a pulse, reads back False)
    reset: int       # reset value (for configuration registers: the default)
    meaning: str

    @property
    def bits(self) -> int:
        """Width of the register in bits."""
        return _TYPE_BITS[self.type]

    def check(self, value: int) -> int:
        """Validate a value for this register and return it as int."""
        v = int(value)
        if not 0 <= v < (1 << self.bits):
            raise RegisterError(f"register {self.name} ({self.type}): value {value} out of range "
                                f"0..{(1 << self.bits) - 1}")
        return v


def firmware_version_word(version: tuple[int, int, int] = FIRMWARE_VERSION) -> int:
    """FirmwareVersion register value: major << 16 | minor << 8 | patch."""
    major, minor, patch = version
    return (major << 16) | (minor << 8) | patch


def register_map(n_digital: int = 3, n_analog: int = 2, clock_hz: int = 80_000_000,
                 fifo_depth: int = 1024) -> dict[str, Register]:
    """The register map of a core built with these generics (reset values depend on them)."""
    regs = [
        Register("FirmwareId", "U32", "R", FIRMWARE_ID, "identity constant 0x4F524247 ('ORBG')"),
        Register("FirmwareVersion", "U32", "R", firmware_version_word(),
                 "major<<16 | minor<<8 | patch; the host refuses another major"),
        Register("ClockHz", "U32", "R", clock_hz, "capture clock frequency (Hz)"),
        Register("NumDigital", "U8", "R", n_digital, "digital edge channels built (1..16)"),
        Register("NumAnalog", "U8", "R", n_analog, "analog channels built (0..4)"),
        Register("FifoDepth", "U32", "R", fifo_depth, "output FIFO depth D (words)"),
        Register("Arm", "Bool", "RW", 0, "0->1 arms (cycle 0 follows), 1->0 disarms"),
        Register("ChannelEnable", "U16", "RW", (1 << n_digital) - 1,
                 "bit k enables edge channel k"),
        Register("EdgeMode", "U32", "RW", (1 << (2 * n_digital)) - 1,
                 "bit 2k: rising edges of channel k, bit 2k+1: falling edges"),
        Register("GlitchFilterTicks", "U16", "RW", 8,
                 "G: a level is accepted after G stable cycles (0 acts as 1)"),
        Register("AnalogEnable", "U16", "RW", (1 << n_analog) - 1,
                 "bit m enables analog channel m"),
        Register("AnalogPeriodTicks", "U32", "RW", 1600,
                 "analog sample period in cycles (1600 = 50 kHz at 80 MHz); 0 stops sampling"),
        Register("HeartbeatPeriodTicks", "U32", "RW", 800_000,
                 "heartbeat period in cycles (800000 = 10 ms at 80 MHz); "
                 "0 = only the arm heartbeat"),
        Register("TimestampPreload", "U64", "RW", 0, "counter value at cycle 0 (low 60 bits used)"),
        Register("ClearOverflow", "Bool", "W", 0,
                 "1 clears OverflowSticky (DroppedEvents keeps the run total)"),
        Register("Armed", "Bool", "R", 0, "1 while capturing"),
        Register("OverflowSticky", "Bool", "R", 0,
                 "set by any dropped event; cleared by arm or ClearOverflow"),
        Register("DroppedEvents", "U32", "R", 0,
                 "events dropped since arm (saturating; ClearOverflow does not reset it)"),
        Register("Timestamp", "U64", "R", 0, "current counter value"),
        Register("FifoLevel", "U32", "R", 0, "words in the output FIFO now"),
    ]
    return {r.name: r for r in regs}


# The configuration registers a write schedule may change while armed.
LIVE_REGISTERS = ("ChannelEnable", "EdgeMode", "GlitchFilterTicks", "AnalogEnable",
                  "AnalogPeriodTicks", "HeartbeatPeriodTicks")

"""Errors of the host package, all of them. Each one's docstring says what to do next.

    OrbitrigError (orbitrig.fpga.errors)
    └── HostError
        ├── ResourceError           the resource name cannot be opened (unknown backend, driver)
        ├── FirmwareError           firmware identity/version or bitfile signature mismatch
        ├── AcquisitionError        the acquisition stopped on a fatal condition
        ├── RecordingError          a recording is missing, truncated, foreign or tampered
        ├── UsageError              an option or argument value is malformed (names the option)
        ├── OutputError             an output file or folder cannot be written (names it)
        ├── ImportFormatError       a file to import lacks an item or holds bad data (names both)
        ├── ReportError             a report cannot be written (names the path)
        ├── ManifestError           a campaign manifest is malformed (names the file and key)
        ├── CampaignError           a campaign cannot run (output folder, scheduler, workers)
        ├── TrendError              a trend cannot run (recordings that are not one run, a stall)
        ├── CalibrationRefused      the calibration routine's verification refused the table
        ├── ViewError               the live view cannot serve (recording, trend table, port)
        ├── DriveError              the rig drive failed or cannot be reached
        │   ├── DriveHeartbeatLost  the drive's heartbeat stopped (a stop request was sent)
        │   ├── DriveFault          the drive reports a fault (``code``, ``name``)
        │   ├── DriveBusError       the CAN bus failed (bus-off, commands cannot be sent)
        │   └── DriveTimeout        the drive did not reach the requested state in time
        └── SensorError             anything about a sensor's iC-MQ
            ├── BridgeError         the serial bridge gave no valid answer after retries
            │   └── BridgeTimeoutError  no (complete) answer within the timeout
            ├── I2CNakError         the I²C device did not acknowledge (absent chip, address)
            ├── ChipReleaseError    CHPREL is not an iC-MQ release, or not the file's release
            ├── VerifyError         a read-back differs from what was written (EEPROM untouched)
            └── SensorConfigError   a sensor configuration file is malformed (names file, key)

``UsageError``, ``ImportFormatError`` and ``SensorConfigError`` are also ``ValueError``s (a bad
value handed in).
"""

from __future__ import annotations

from orbitrig.fpga.errors import OrbitrigError

__all__ = ["AcquisitionError", "BridgeError", "BridgeTimeoutError", "CalibrationRefused",
           "CampaignError",
           "ChipReleaseError", "DriveBusError", "DriveError", "DriveFault", "DriveHeartbeatLost",
           "DriveTimeout",
           "FirmwareError", "HostError", "I2CNakError", "ImportFormatError", "ManifestError",
           "OutputError", "RecordingError", "ReportError", "ResourceError", "SensorConfigError",
           "SensorError", "TrendError", "UsageError", "VerifyError", "ViewError"]


class HostError(OrbitrigError):
    """Base class of the host package's errors; each message names what failed and what to do."""


class ResourceError(HostError):
    """The resource cannot be opened; check the name (RIO0, rio://host/RIO0, sim:<scenario>)."""


class FirmwareError(HostError):
    """The board runs firmware this host does not support, or a different bitfile; load the
    bitfile named in the rig file."""


class AcquisitionError(HostError):
    """The acquisition stopped on a fatal condition; the recording holds the data up to it (and
    the error in ``/events``). Fix the cause the message names, then record again."""


class RecordingError(HostError):
    """A recording cannot be read or written; the message names the file (and dataset) and what
    to do: copy a truncated file again, choose another name, or free disk space."""


class UsageError(HostError, ValueError):
    """An option or argument value is malformed; the message names the option and the form
    it takes."""


class CalibrationRefused(HostError):
    """The calibration routine's second, independent acquisition disagrees with the table beyond
    the uncertainties (a sensor moved, a loose ring, a speed that did not hold): nothing was
    stored; the message names the sensor and the change. Fix the mounting and run it again."""


class OutputError(HostError):
    """An output file cannot be written; the message names it (create its folder, or free the
    name)."""


class ImportFormatError(HostError, ValueError):
    """A file to import cannot become a recording: a column, channel or variable is missing, its
    time is not increasing, its sampling rates differ, or a tachometer never crosses; the message
    names the file and the item. Nothing was written: fix the file or the ``--map`` option."""


# -- reports and campaigns ------------------------------------------------------------------
class ReportError(HostError):
    """The report cannot be written; the message names the path (create its folder, free
    space, or choose another path)."""


class ManifestError(HostError):
    """A campaign manifest is malformed; the message names the file and the key to fix."""


class CampaignError(HostError):
    """A campaign cannot run (output folder, scheduler, workers); the message says what to do."""


class TrendError(HostError):
    """A trend cannot run: the recordings given are not segments of one run, or a followed
    recording stopped growing before it was complete; the message names the file."""


class ViewError(HostError):
    """The live view cannot serve: its recording, trend table, address or port is unusable; the
    message names the file or option at fault."""


# -- the rig drive --------------------------------------------------------------------------
class DriveError(HostError):
    """The rig drive failed or cannot be reached; the message says what to check."""


class DriveHeartbeatLost(DriveError):
    """The drive's heartbeat stopped; a stop request was sent. Check the drive and CAN cabling,
    then reconnect."""


class DriveFault(DriveError):
    """The drive reports a fault (``code``: the DBC FaultCode, ``name`` its DBC name); clear its
    cause, then reset the drive."""

    def __init__(self, message: str, code: int = 0, name: str = "") -> None:
        super().__init__(message)
        self.code = code
        self.name = name


class DriveBusError(DriveError):
    """The CAN bus failed under the drive (bus-off, commands that cannot be sent); check the
    cabling, the termination and the bit rate, then reconnect."""


class DriveTimeout(DriveError):
    """The drive did not reach the requested state in time; check its telemetry (``orbitrig
    drive status``), the load and the ramp, or allow more time."""


# -- the iC-MQ sensors ----------------------------------------------------------------------
class SensorError(HostError):
    """An iC-MQ sensor could not be configured or read; the message says what to check."""


class BridgeError(SensorError):
    """The serial bridge failed (bad frames, NAKs) after all retries; check the port and cable."""


class BridgeTimeoutError(BridgeError):
    """The bridge did not answer in time; check the port, baud rate and that it is powered."""


class I2CNakError(SensorError):
    """The I²C device did not acknowledge; check the sensor's supply, wiring and ENSL."""


class ChipReleaseError(SensorError):
    """The chip is not the iC-MQ release expected; use a configuration made for this chip."""


class VerifyError(SensorError):
    """Read-back differs from what was written; nothing was committed to the EEPROM. Check the
    sensor's supply and wiring, then program it again."""


class SensorConfigError(SensorError, ValueError):
    """A sensor configuration file is malformed; fix the named key."""

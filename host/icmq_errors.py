"""Errors of the iC-MQ configuration path (bridge, chip, configuration files).

    HostError (orbitrig.host.errors)
    └── SensorError                 anything about a sensor's iC-MQ
        ├── BridgeError             the serial bridge did not deliver a valid answer after retries
        │   └── BridgeTimeoutError  no (complete) answer within the timeout
        ├── I2CNakError             the I²C device did not acknowledge (absent chip, wrong address)
        ├── ChipReleaseError        CHPREL is not an iC-MQ release, or not the file's release
        ├── VerifyError             a read-back differs from what was written (EEPROM untouched)
        └── SensorConfigError       a sensor configuration file is malformed (names file and key)
"""

from __future__ import annotations

from orbitrig.host.errors import HostError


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
    """Read-back differs from what was written; nothing was committed to the EEPROM."""


class SensorConfigError(SensorError, ValueError):
    """A sensor configuration file is malformed; fix the named key."""

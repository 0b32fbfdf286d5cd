"""Errors of the host package. Each says what to do next.

    OrbitrigError (orbitrig.fpga.errors)
    └── HostError
        ├── ResourceError        the resource name cannot be opened (unknown backend, missing driver)
        ├── FirmwareError        firmware identity/version or bitfile signature mismatch
        ├── AcquisitionError     the acquisition stopped on a fatal condition
        ├── RecordingError       a recording is missing, truncated, foreign or tampered
        ├── UsageError           an option or argument value is malformed (names the option)
        └── OutputError          an output file or folder cannot be written (names it)
"""

from __future__ import annotations

from orbitrig.fpga.errors import OrbitrigError


class HostError(OrbitrigError):
    """Base class of the host package's errors."""


class ResourceError(HostError):
    """The resource cannot be opened; check the name (RIO0, rio://host/RIO0, sim:<scenario>)."""


class FirmwareError(HostError):
    """The board runs firmware this host does not support, or a different bitfile; load the
    bitfile named in the rig file."""


class AcquisitionError(HostError):
    """The acquisition stopped on a fatal condition; the recording holds data up to it."""


class RecordingError(HostError):
    """A recording cannot be read; the message names the file and dataset."""


class UsageError(HostError, ValueError):
    """An option or argument value is malformed; the message names the option and the form
    it takes."""


class OutputError(HostError):
    """An output file cannot be written; the message names it (create its folder, or free the
    name)."""

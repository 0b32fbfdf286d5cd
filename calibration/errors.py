"""Errors of the calibration package. Each message is one line that names the file, key, sensor
or array at fault and says what to do.

    OrbitrigError (orbitrig.fpga.errors)
    └── CalibrationError
        ├── EdgeDataError        edge arrays are malformed (lengths, order, too few edges)
        ├── EstimationError      the data do not allow an estimate (too short, period not found)
        ├── TableError           a calibration file is malformed (names the file and the key)
        └── TableMismatchError   a table does not belong to this rig/encoder (serial, edge count,
                                 sensor names, or its pattern is not found in the data)
"""

from __future__ import annotations

from orbitrig.fpga.errors import OrbitrigError


class CalibrationError(OrbitrigError):
    """Base class of the calibration package's errors."""


class EdgeDataError(CalibrationError, ValueError):
    """Edge arrays cannot be used: fix the arrays named in the message (equal lengths, ticks
    increasing, enough edges)."""


class EstimationError(CalibrationError):
    """The recording does not allow a signature estimate; the message says what is missing
    (more revolutions, steadier speed, the right edge count in the rig file)."""


class TableError(CalibrationError):
    """A calibration file is malformed; the message names the file and the key."""


class TableMismatchError(CalibrationError):
    """A calibration table does not belong to this rig or encoder; recalibrate, or pass the
    override named in the message if you know the table is right."""

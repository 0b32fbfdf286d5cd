"""Errors and warnings of the analysis package. Each message names the input at fault and says
what to do.

    OrbitrigError (orbitrig.fpga.errors)
    └── AnalysisError
        ├── LayoutError         the sensor layout cannot give an orbit (too few or repeated angles)
        ├── SignalError         an input signal is unusable (too short, not monotone, wrong shape)
        └── FaultOrderError     the fault order cannot be found in the search range

    UserWarning
    └── IllConditionedLayoutWarning   the layout works but amplifies noise (large condition number)
"""

from __future__ import annotations

from orbitrig.fpga.errors import OrbitrigError


class AnalysisError(OrbitrigError):
    """Base class of the analysis package's errors."""


class LayoutError(AnalysisError, ValueError):
    """The sensor layout cannot give an orbit; use at least three sensors at distinct angles."""


class SignalError(AnalysisError, ValueError):
    """An input signal is unusable; the message names it and says what is wrong."""


class FaultOrderError(AnalysisError):
    """The fault order could not be estimated; widen the search range or record longer."""


class IllConditionedLayoutWarning(UserWarning):
    """The sensor layout is close to singular: the orbit is valid but noisier."""

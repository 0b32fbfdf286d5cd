"""Errors raised by ``sim`` (physics, sensor models, the emulator).

Every message is one line that names the file, key or quantity at fault and says what to do.
Hierarchy::

    OrbitrigError
    └── SimError
        ├── PhysicsConfigError   a [physics]/[defect] key or a model parameter is invalid
        ├── IntegrationError     the time integration failed (diverged, non-finite state)
        ├── ScenarioError        a scenario file key is missing, unknown, mistyped or out of range
        ├── ModelError           an encoder/sensor/probe/motion model parameter is unusable
        └── EmulatorError        the emulated board was used in a way the board does not allow

Other ``sim`` modules (the emulator, the scenario parser) add their own subclasses here.
"""

from __future__ import annotations

from orbitrig.fpga.errors import OrbitrigError


class SimError(OrbitrigError):
    """Base class of every error raised by ``sim``."""


class PhysicsConfigError(SimError, ValueError):
    """A physics or defect parameter is invalid; the message names the key to fix."""


class IntegrationError(SimError, RuntimeError):
    """The time integration failed; reduce the step or check loads and stiffnesses."""


class ScenarioError(SimError, ValueError):
    """A scenario file is malformed; the message names the file, the section and the key."""


class ModelError(SimError, ValueError):
    """An encoder, sensor, probe or motion model cannot be built from these parameters."""


class EmulatorError(SimError, RuntimeError):
    """The emulated board was driven in a way a real board would refuse (e.g. writing an
    indicator register); the message names the register or FIFO."""

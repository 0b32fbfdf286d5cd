"""The drive's unit and default timeouts, in a module that loads no CAN library: the command
line shows them in its help before anything talks to a bus."""

from __future__ import annotations

import math

#: rad/s in one rpm
RAD_S_PER_RPM = 2.0 * math.pi / 60.0

#: Default heartbeat and online timeouts, s, where this process also runs the simulated drive
#: (``DriveHook``/``orbitrig drive --sim``): its frames then wait for this process's CPU, so on a
#: loaded machine a gap of half a second says nothing about a cable or a power stage.
SIMULATED_DRIVE_TIMEOUT_S = 5.0

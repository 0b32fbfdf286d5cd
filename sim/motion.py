"""Shaft motion at the encoder plane: what the physics (``orbitrig.sim.physics``) or the
kinematic model (``orbitrig.sim.kinematic``) produce and what the sensor models
(``orbitrig.sim.encoder``, ``orbitrig.sim.probes``) read.

Frame: the sensors' frame (sensor k at angle θ_k, x along θ = 0). ``theta`` is the shaft's
rotation angle θ0 (rad, unwrapped, increasing for the positive direction); ``x``, ``y`` the
displacement of the shaft centre at the encoder plane (m).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol

import numpy as np


@dataclass
class Motion:
    """Samples of the shaft motion on a uniform time grid (s, rad, m, m; omega in rad/s)."""

    t: np.ndarray
    theta: np.ndarray
    x: np.ndarray
    y: np.ndarray
    omega: np.ndarray | None = None
    meta: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        n = self.t.size
        for name in ("theta", "x", "y"):
            if getattr(self, name).shape != (n,):
                raise ValueError(f"Motion.{name} must have the shape of t ({n},)")

    @property
    def dt(self) -> float:
        """Sample step (s)."""
        return float(self.t[1] - self.t[0]) if self.t.size > 1 else 0.0

    def slice(self, t0: float, t1: float) -> Motion:
        """Samples with t0 <= t <= t1."""
        sel = (self.t >= t0) & (self.t <= t1)
        om = self.omega[sel] if self.omega is not None else None
        return Motion(self.t[sel], self.theta[sel], self.x[sel], self.y[sel], om, dict(self.meta))


class MotionSource(Protocol):
    """Produces the motion sequentially, chunk by chunk (bounded memory for long streams)."""

    #: theoretical characteristic fault order of the defect (None when healthy)
    fault_order: float | None

    def advance(self, t_end: float) -> Motion:
        """Motion samples from the end of the previous chunk up to at least ``t_end`` (s).

        Consecutive chunks share their boundary sample, so a consumer can interpolate across
        the seam."""
        ...

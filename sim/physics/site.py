"""One bearing on the shaft of the physics model: its contact model, where it sits, which ring
the shaft carries, its fixed ring's position and its state at static equilibrium."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from orbitrig.sim.physics.bearing import Defect, RollingBearing


@dataclass
class BearingSite:
    """One bearing on the shaft: contact model, axial position (m), which ring the shaft carries
    (``sign`` +1 inner, −1 outer), the fixed ring's centre (m), cage phase (rad), defect,
    friction torque (N·m), prescribed load on the shaft (test bearings, N) and static state."""

    bearing: RollingBearing
    z_m: float
    sign: float
    role: str
    housing: np.ndarray = field(default_factory=lambda: np.zeros(3))
    phase: float = 0.0
    defect: Defect | None = None
    friction_nm: float = 0.0
    load: np.ndarray | None = None
    static_force: np.ndarray = field(default_factory=lambda: np.zeros(4))
    tangent: np.ndarray = field(default_factory=lambda: np.zeros((3, 3)))
    phase_t0: float = 0.0
    static_u: np.ndarray = field(default_factory=lambda: np.zeros(3))

    @property
    def name(self) -> str:
        """The rig's bearing name."""
        return self.bearing.name

    @property
    def prescribed_load(self) -> np.ndarray:
        """The load (N, x y z) a test bearing puts on the shaft; set by the model's builder."""
        if self.load is None:
            raise ValueError(f"bearing '{self.name}' has no prescribed load")
        return self.load


def shaft_force(site: BearingSite, ub: np.ndarray) -> np.ndarray:
    """Contact force on the shaft (N, x y z) at shaft displacement ub (m), healthy, t = 0."""
    c = site.bearing.contact(site.sign * (ub[:3] - site.housing), 0.0, None, site.phase_t0)
    return site.sign * c.force


def static_loads(site: BearingSite) -> np.ndarray:
    """Normal load of every rolling element (N, rows × elements) at static equilibrium."""
    w = site.sign * (site.static_u[:3] - site.housing)
    return site.bearing.contact(w, 0.0, None, site.phase_t0).loads


def loaded_zone_deg(site: BearingSite) -> float | None:
    """Direction (deg, sensors' frame) of the loaded zone at static equilibrium; None when the
    bearing carries no load."""
    loads = static_loads(site)
    if not loads.any():
        return None
    ang = site.bearing.element_angles(0.0, site.phase_t0)
    q = loads.sum(axis=0)
    return float(np.degrees(np.arctan2((q * np.sin(ang)).sum(), (q * np.cos(ang)).sum())) % 360)

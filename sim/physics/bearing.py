"""Rolling-element bearings: geometry, Hertz contact stiffness, cage kinematics, contact forces
from the rings' relative displacement (paper Eq. 2–7), raceway defects (Eq. 8) and the
non-radial contact force along the raceway normal (Eq. 9, section 2.4).

The geometry and the characteristic orders come from the rig file's
:class:`orbitrig.fpga.rig.Bearing` (``orders()``, ``fault_order()``), so ``sim`` and ``analysis``
use one formula.

Conventions (SI): ``w`` is the displacement of the inner ring relative to the outer ring (m);
``theta_rot`` the rotation of the rotating ring relative to the fixed one (rad). Element j of
every row sits at θ_j = phase + FTF·θ_rot + 2πj/N (rigid cage without slip, paper hypothesis 1).
A double-row bearing has rows at contact angles +φ and −φ (back-to-back), so each row carries
one direction of axial load. The gap of every element is the bearing's ``clearance_m`` as in the
paper's Eq. 4–5 (δ_j = r_j − c), not half of it.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from orbitrig.fpga.rig import Bearing as BearingSpec
from orbitrig.sim.errors import PhysicsConfigError
from orbitrig.sim.physics.kernels import (
    DEFECT_INNER,
    DEFECT_OUTER,
    bearing_contact,
    bearing_tangent,
)

#: Hertz load–deflection exponents (paper Eq. 6): point contact 3/2, line contact 10/9.
EXPONENT = {"ball": 1.5, "roller": 10.0 / 9.0}

#: Default groove conformity f = groove radius / element diameter of ball bearings (assumption:
#: 0.52 is the typical value for deep-groove and angular-contact bearings, Harris & Kotzalas,
#: Rolling Bearing Analysis, 5th ed., vol. 1, ch. 2).
GROOVE_CONFORMITY = 0.52

PROFILES = ("rectangular", "smooth_entry", "smooth_exit", "table")


def ball_contact_stiffness(element_diameter_m: float, pitch_diameter_m: float,
                           contact_angle_deg: float, conformity_inner: float = GROOVE_CONFORMITY,
                           conformity_outer: float = GROOVE_CONFORMITY, E: float = 210e9,
                           nu: float = 0.3) -> float:
    """Load–deflection constant k_b (N/m^1.5) of one ball between both raceways, Q = k_b δ^1.5.

    Hertz point contact with the Hamrock–Brewe approximations (J. Lubr. Technol. 105, 1983;
    reproduced in Harris & Kotzalas, Rolling Bearing Analysis, ch. 6): per contact
    K = π k̄ E′ √(2 Ē R / (9 F̄³)), k̄ = 1.0339 (R_y/R_x)^0.636, Ē = 1.0003 + 0.5968 R_x/R_y,
    F̄ = 1.5277 + 0.6023 ln(R_y/R_x), E′ = E/(1 − ν²); inner and outer contacts in series:
    k_b = (K_i^(−2/3) + K_o^(−2/3))^(−3/2)."""
    d, D = element_diameter_m, pitch_diameter_m
    cphi = math.cos(math.radians(contact_angle_deg))
    Ep = E / (1.0 - nu * nu)
    ks = []
    for f, sign in ((conformity_inner, 1.0), (conformity_outer, -1.0)):
        if not f > 0.5:
            raise PhysicsConfigError(f"groove conformity must be > 0.5, got {f}")
        inv_rx = 2.0 / d + sign * 2.0 * cphi / (D - sign * d * cphi)
        inv_ry = 2.0 / d - 1.0 / (f * d)
        rx, ry = 1.0 / inv_rx, 1.0 / inv_ry
        ratio = ry / rx
        kbar = 1.0339 * ratio ** 0.636
        ebar = 1.0003 + 0.5968 / ratio
        fbar = 1.5277 + 0.6023 * math.log(ratio)
        R = 1.0 / (inv_rx + inv_ry)
        ks.append(math.pi * kbar * Ep * math.sqrt(2.0 * ebar * R / (9.0 * fbar ** 3)))
    return (ks[0] ** (-2.0 / 3.0) + ks[1] ** (-2.0 / 3.0)) ** -1.5


def roller_contact_stiffness(element_length_m: float) -> float:
    """Load–deflection constant k_b (N/m^(10/9)) of one steel roller between both raceways,
    Q = k_b δ^(10/9), from Palmgren's line-contact formula δ = 3.84e-5 Q^0.9 / l^0.8 per contact
    (δ, l in mm, Q in N; Palmgren, Ball and Roller Bearing Engineering, 1959, as given in Harris &
    Kotzalas ch. 6), two equal contacts in series."""
    if not element_length_m > 0:
        raise PhysicsConfigError("roller bearing needs element_length_m > 0 to compute k_b "
                                 "(or give k_b in [physics])")
    l_mm = element_length_m * 1e3
    k_mm = (2.0 * 3.84e-5 / l_mm ** 0.8) ** (-1.0 / 0.9)        # N / mm^(10/9)
    return k_mm * 1e3 ** (10.0 / 9.0)


def _smootherstep(x: np.ndarray) -> np.ndarray:
    x = np.clip(x, 0.0, 1.0)
    return x * x * x * (x * (6.0 * x - 15.0) + 10.0)


def _rolled_envelope(u: np.ndarray, c: np.ndarray, R: float) -> np.ndarray:
    """Depth of the centre of a disk of radius R rolling over the surface −c(u) (c = 0 outside
    the tabulated span): R − max_s [√(R² − (s − u)²) − c(s)] over the contact points s."""
    a = 0.5 * (u[-1] - u[0])
    if not R > 0:
        raise PhysicsConfigError(f"element radius must be > 0, got {R}")
    if R <= a:
        return c.copy()          # the element fits in the defect: it reaches every point
    # nominal surface beyond the edges: the nearest edge point bounds the drop
    edge = np.minimum(u - u[0], u[-1] - u)
    best = np.sqrt(R * R - edge * edge)
    du = u[1] - u[0]
    reach = int(min(u.size - 1, np.ceil(2 * a / du)))
    for k in range(-reach, reach + 1):           # vectorised over u, one shift at a time
        if k >= 0:
            cu, cs = slice(0, u.size - k), slice(k, u.size)
        else:
            cu, cs = slice(-k, u.size), slice(0, u.size + k)
        d = k * du
        if abs(d) >= R:
            continue
        np.maximum(best[cu], math.sqrt(R * R - d * d) - c[cs], out=best[cu])
    return np.clip(R - best, 0.0, None)


@dataclass(frozen=True)
class Defect:
    """A localised raceway defect (Eq. 8): the extra clearance c_d(u) (m) over the defect's
    extent, u (m) the arc coordinate along the raceway in the elements' direction of travel,
    from the centre (−half_width at the entry, +half_width at the exit).

    ``ring`` inner|outer, ``angle_rad`` the centre's angle in the frame of the defective ring
    (the sensors' frame for a fixed ring). The profile is tabulated (``n_table`` points) so any
    shape runs in the same compiled kernel; the slope table gives Eq. 9's ċ = dc_d/ds."""

    ring: str
    angle_rad: float
    width_m: float
    depth_m: float
    profile: str
    edge_m: float
    table_c: np.ndarray = field(repr=False)
    table_s: np.ndarray = field(repr=False)

    @property
    def half_width_m(self) -> float:
        """a = width/2 (m)."""
        return 0.5 * self.width_m

    @property
    def table_step_m(self) -> float:
        """Spacing of the tabulated profile (m)."""
        return self.width_m / (self.table_c.size - 1)

    def clearance(self, u_m: np.ndarray) -> np.ndarray:
        """c_d(u) (m) at travel coordinates u (m) from the centre; 0 outside the defect."""
        u = np.asarray(u_m, float)
        grid = np.linspace(-self.half_width_m, self.half_width_m, self.table_c.size)
        return np.where(np.abs(u) < self.half_width_m, np.interp(u, grid, self.table_c), 0.0)

    def slope(self, u_m: np.ndarray) -> np.ndarray:
        """dc_d/du (dimensionless) at travel coordinates u (m)."""
        u = np.asarray(u_m, float)
        grid = np.linspace(-self.half_width_m, self.half_width_m, self.table_c.size)
        return np.where(np.abs(u) < self.half_width_m, np.interp(u, grid, self.table_s), 0.0)

    @classmethod
    def build(cls, ring: str, angle_deg: float, width_m: float, depth_m: float,
              profile: str | Callable[[np.ndarray], np.ndarray] = "rectangular",
              edge_m: float | None = None,
              table: tuple[Sequence[float], Sequence[float]] | None = None,
              n_table: int = 4001, where: str = "[defect]",
              element_radius_m: float | None = None) -> Defect:
        """Build a defect. ``profile``: ``rectangular`` (window with smoothed edges of length
        ``edge_m``), ``smooth_entry`` (depth grows over the whole width, sharp exit),
        ``smooth_exit`` (sharp entry, depth decreasing over the whole width), ``table`` (points
        ``(u_m, depth_m)`` across the width, joined by a monotone cubic) or any callable
        ``f(u) -> depth`` on u ∈ [−a, a] (m). ``edge_m`` defaults to 0.2 mm, of the order of the
        Hertz contact half-width in the rolling direction on the test bearing's inner raceway
        (0.17 mm at 1 kN, 0.25 mm at the largest element load of the paper's test rig, 3.5 kN,
        from Hertz's solution), so an edge is not sharper than the contact patch that rolls over
        it.

        With ``element_radius_m`` (the equivalent radius R_x of element and raceway in the
        rolling direction, :meth:`RollingBearing.rolling_radius`) the clearance is the path of
        the element's centre rolling over the profile (its envelope), so an element bridges a
        narrow defect: it drops at most R_x − √(R_x² − a²) into a defect of half-width a."""
        if ring not in ("inner", "outer"):
            raise PhysicsConfigError(f"{where}.ring must be inner or outer, got {ring!r}")
        if not width_m > 0:
            raise PhysicsConfigError(f"{where}.width_m must be > 0, got {width_m}")
        if not depth_m >= 0:
            raise PhysicsConfigError(f"{where}.depth_m must be >= 0, got {depth_m}")
        a = 0.5 * width_m
        e = 2e-4 if edge_m is None else float(edge_m)
        u = np.linspace(-a, a, int(n_table))
        name = profile if isinstance(profile, str) else getattr(profile, "__name__", "callable")
        if isinstance(profile, str) and profile in ("rectangular", "smooth_entry", "smooth_exit"):
            if not 0 < e <= (width_m if profile != "rectangular" else a):
                top = a if profile == "rectangular" else width_m
                raise PhysicsConfigError(f"{where}: the edge length (defect_edge_m) must be in "
                                         f"(0, {top:g}] m for this width, got {e:g}")
            if profile == "rectangular":
                c = _smootherstep((u + a) / e) * _smootherstep((a - u) / e)
            elif profile == "smooth_entry":
                c = _smootherstep((u + a) / (width_m - e)) * _smootherstep((a - u) / e)
            else:
                c = _smootherstep((u + a) / e) * _smootherstep((a - u) / (width_m - e))
            c = depth_m * c
        elif isinstance(profile, str) and profile == "table":
            if table is None:
                raise PhysicsConfigError(f"{where}: profile = 'table' needs [physics] "
                                         "defect_table_u_m and defect_table_depth_m")
            from scipy.interpolate import PchipInterpolator
            tu, tc = (np.asarray(v, float) for v in table)
            if tu.ndim != 1 or tu.shape != tc.shape or tu.size < 2 or np.any(np.diff(tu) <= 0):
                raise PhysicsConfigError(f"{where}: [physics].defect_table_u_m must increase and "
                                         "match defect_table_depth_m")
            if tu[0] < -a - 1e-12 or tu[-1] > a + 1e-12:
                raise PhysicsConfigError(f"{where}: [physics].defect_table_u_m must lie within "
                                         f"±width_m/2 = ±{a:g} m")
            if np.any(tc < 0):
                raise PhysicsConfigError(f"{where}: [physics].defect_table_depth_m must be >= 0")
            c = np.where((u >= tu[0]) & (u <= tu[-1]), PchipInterpolator(tu, tc)(
                np.clip(u, tu[0], tu[-1])), 0.0)
            depth_m = float(c.max())
        elif callable(profile):
            c = np.asarray(profile(u), float)
            if c.shape != u.shape or not np.all(np.isfinite(c)) or np.any(c < 0):
                raise PhysicsConfigError(f"{where}: profile function must return finite depths >= 0"
                                         " with the shape of its argument")
            depth_m = float(c.max())
        else:
            raise PhysicsConfigError(f"{where}.profile must be one of {', '.join(PROFILES)}, "
                                     f"got {profile!r}")
        if element_radius_m is not None:
            c = _rolled_envelope(u, c, float(element_radius_m))
        s = np.gradient(c, u)
        return cls(ring, math.radians(angle_deg), float(width_m), float(depth_m), name, e,
                   np.ascontiguousarray(c), np.ascontiguousarray(s))


@dataclass(frozen=True)
class Contact:
    """Result of a contact evaluation: force (N) and torque about z (N·m) on the inner ring
    (the outer ring gets the opposite), and the normal load Q_j (N) of each element
    (rows × N)."""

    force: np.ndarray
    torque: float
    loads: np.ndarray


_EMPTY = np.zeros(2)


@dataclass(frozen=True)
class RollingBearing:
    """A rolling-element bearing model built on the rig file's :class:`orbitrig.fpga.rig.Bearing`.

    ``k_b`` (N/m^α) defaults to the geometric value (:func:`ball_contact_stiffness`,
    :func:`roller_contact_stiffness`)."""

    spec: BearingSpec
    k_b: float
    exponent: float

    @classmethod
    def from_spec(cls, spec: BearingSpec, k_b: float | None = None,
                  conformity: float = GROOVE_CONFORMITY, E: float = 210e9,
                  nu: float = 0.3) -> RollingBearing:
        """Model of a rig-file bearing; ``k_b`` overrides the geometric contact stiffness."""
        if k_b is None:
            if spec.kind == "ball":
                k_b = ball_contact_stiffness(spec.element_diameter_m, spec.pitch_diameter_m,
                                             spec.contact_angle_deg, conformity, conformity, E, nu)
            else:
                if not spec.element_length_m > 0:
                    raise PhysicsConfigError(
                        f"bearing '{spec.name}': roller bearing needs element_length_m > 0 in the "
                        "rig file to compute k_b, or give [physics.k_b] " + spec.name)
                k_b = roller_contact_stiffness(spec.element_length_m)
        if not k_b > 0:
            raise PhysicsConfigError(f"bearing '{spec.name}': k_b must be > 0, got {k_b}")
        return cls(spec, float(k_b), EXPONENT[spec.kind])

    # -- geometry and kinematics -------------------------------------------------------
    @property
    def name(self) -> str:
        """The rig file's bearing name."""
        return self.spec.name

    @property
    def n_elements(self) -> int:
        """Elements per row."""
        return self.spec.n_elements

    @property
    def rows(self) -> int:
        """Number of rows (1 or 2)."""
        return self.spec.rows

    @property
    def contact_angles_rad(self) -> np.ndarray:
        """Contact angle of each row (rad): +φ, then −φ for the second row."""
        phi = math.radians(self.spec.contact_angle_deg)
        return np.array([phi if r % 2 == 0 else -phi for r in range(self.rows)])

    def orders(self) -> dict[str, float]:
        """Characteristic orders (per revolution of the rotating ring), from the rig's formula."""
        return self.spec.orders()

    @property
    def cage_order(self) -> float:
        """Cage rotation per revolution of the rotating ring (FTF order)."""
        return self.spec.orders()["ftf"]

    def raceway_radius(self, ring: str) -> float:
        """Radius of the contact point on the inner or outer raceway in the radial plane (m):
        (D ∓ d cos φ)/2."""
        D, d = self.spec.pitch_diameter_m, self.spec.element_diameter_m
        dc = d * math.cos(math.radians(self.spec.contact_angle_deg))
        return 0.5 * (D - dc) if ring == "inner" else 0.5 * (D + dc)

    def rolling_radius(self, ring: str) -> float:
        """Equivalent radius R_x (m) of element and ``ring``'s raceway in the rolling
        direction, 1/R_x = 2/d ± 2cosφ/(D ∓ d cosφ) (+ inner, − outer): the curvature with which
        an element rolls over a raceway feature."""
        d, D = self.spec.element_diameter_m, self.spec.pitch_diameter_m
        dc = d * math.cos(math.radians(self.spec.contact_angle_deg))
        sign = 1.0 if ring == "inner" else -1.0
        return 1.0 / (2.0 / d + sign * 2.0 * (dc / d) / (D - sign * dc))

    def element_angles(self, theta_rot: float, phase: float = 0.0) -> np.ndarray:
        """Angular positions θ_j (rad, fixed frame) of the elements, one row (all rows share
        them)."""
        n = self.n_elements
        return phase + self.cage_order * theta_rot + 2 * np.pi * np.arange(n) / n

    def relative_travel(self, ring: str) -> float:
        """+1 when the elements move towards +θ relative to ``ring`` for a positive rotation,
        −1 otherwise (the cage turns slower than the rotating ring, faster than the fixed one)."""
        return 1.0 if ring != self.spec.rotating_ring else -1.0

    # -- kernel arguments ----------------------------------------------------------------
    def kernel_args(self) -> tuple:
        """(n_el, n_rows, cos φ_r, sin φ_r, k_b, α, clearance, ftf) for the compiled kernels."""
        ang = self.contact_angles_rad
        return (self.n_elements, self.rows, np.cos(ang), np.sin(ang), self.k_b, self.exponent,
                self.spec.clearance_m, self.cage_order)

    def defect_args(self, defect: Defect | None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(geometry vector, clearance table, slope table) describing ``defect`` to the kernel."""
        if defect is None:
            return np.zeros(7), _EMPTY, _EMPTY
        where = DEFECT_INNER if defect.ring == "inner" else DEFECT_OUTER
        rotates = 1.0 if defect.ring == self.spec.rotating_ring else 0.0
        r_line = self.raceway_radius(defect.ring)
        if defect.half_width_m >= 0.5 * math.pi * r_line:
            raise PhysicsConfigError(
                f"[defect].width_m = {defect.width_m:g} m exceeds half the circumference of the "
                f"{defect.ring} raceway of bearing '{self.name}'; give a smaller width")
        g = np.array([where, defect.angle_rad, rotates, r_line, defect.half_width_m,
                      defect.table_step_m, self.relative_travel(defect.ring)])
        return g, defect.table_c, defect.table_s

    # -- forces --------------------------------------------------------------------------
    def contact(self, w: np.ndarray, theta_rot: float = 0.0, defect: Defect | None = None,
                phase: float = 0.0) -> Contact:
        """Contact force and torque on the inner ring for a relative displacement ``w`` (m, 3
        components x, y, z) of the inner ring with respect to the outer ring, at rotation
        ``theta_rot`` (rad) of the rotating ring (Eq. 2–9)."""
        w = np.asarray(w, float)
        n_el, n_rows, cphi, sphi, k_b, alpha, clr, ftf = self.kernel_args()
        g, tc, ts = self.defect_args(defect)
        loads = np.zeros(n_rows * n_el)
        fx, fy, fz, tz = bearing_contact(float(w[0]), float(w[1]), float(w[2]), float(theta_rot),
                                         n_el, n_rows, cphi, sphi, k_b, alpha, clr, ftf,
                                         float(phase), g, tc, ts, loads, True)
        return Contact(np.array([fx, fy, fz]), tz, loads.reshape(n_rows, n_el))

    def stiffness(self, w: np.ndarray, theta_rot: float = 0.0, phase: float = 0.0) -> np.ndarray:
        """Tangent stiffness −∂F_inner/∂w (3×3, N/m) of the healthy bearing."""
        n_el, n_rows, cphi, sphi, k_b, alpha, clr, ftf = self.kernel_args()
        return bearing_tangent(float(w[0]), float(w[1]), float(w[2]), float(theta_rot), n_el,
                               n_rows, cphi, sphi, k_b, alpha, clr, ftf, float(phase))

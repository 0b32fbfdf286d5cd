"""The paper's bench (Bruand et al. 2020, section 2.5, Fig. 5): a Timoshenko shaft on rolling
bearings with a raceway defect, driven at a set speed; ``simulate`` gives the shaft motion.

Model (details and the reasons for every assumption in ``docs/physics.md``):

* shaft: :class:`orbitrig.sim.beam.Beam` (10 nodes, 6 dofs per node, paper section 2.1);
* bearings: every ``[[bearing]]`` of the rig at its ``position_m``; the ring that rotates
  (``rotating_ring``) is carried by the shaft, the other one by a housing. Main bearings' housings
  are rigid. The test bearings' fixed rings sit in the loading frame: with ``loading =
  "displacement"`` (default) the frame is rigid and preloaded, its position solved so that at
  static equilibrium each test bearing carries the radial and axial loads, which the shaft passes
  on to the main bearings (the shaft bends, as the paper says); with ``loading = "force"`` (the
  paper's Eq. 1 literally: only the shaft has dofs) the housing is at the nominal centre and the
  opposite load acts on the shaft at the test bearing, which reacts it;
* contact forces: :mod:`orbitrig.sim.bearing` (Eq. 2–9), with the defect on one bearing;
* gravity along ``gravity_deg`` in the sensors' frame; the radial load along ``radial_load_deg``;
* drive: a motor (inertia, PI speed loop) coupled to the shaft by a torsional coupling, or an
  imposed angle Ω t through the coupling, so torque disturbances appear as speed variations;
* damping: modal ratios of the linearised bench (or Rayleigh).

Numerics: torsion is written relative to the reference angle Ω t and lateral/axial motion
relative to the static equilibrium u0, so the state stays small; the gyroscopic matrix uses the
set speed. The equations are projected on the modes of the bench linearised at u0 (bearings'
tangent stiffness included) up to ``mode_cutoff_hz``; the bearings' nonlinear forces are
evaluated exactly at every stage (numba) and the reduced system is integrated with an adaptive
Dormand–Prince 5(4) scheme in numba (``orbitrig.sim._physics_kernels``). Keeping every mode gives the
full finite-element model (``full=True``), which ``bench/sim.py`` uses as the reference.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Callable

import numpy as np
from scipy import linalg

from orbitrig.fpga.rig import Rig
from orbitrig.sim._physics_kernels import dopri5, etdrk4
from orbitrig.sim._physics_params import PhysicsParams, check_defect_table
from orbitrig.sim.beam import RZ, Beam, Disk, Material
from orbitrig.sim.bearing import Defect, RollingBearing
from orbitrig.sim.errors import IntegrationError, PhysicsConfigError
from orbitrig.sim.motion import Motion

#: SKF's constant coefficients of friction μ for the simplified friction torque M = ½ μ P d
#: (SKF rolling bearings catalogue, "Estimating the frictional moment"): double-row angular
#: contact ball 0.0024, single-row angular contact 0.0020, spherical/cylindrical roller 0.0018.
#: ETD steps per passage of a defect edge (the shortest event of the motion)
EDGE_STEPS = 6.0

FRICTION_MU = {("ball", 1): 0.0020, ("ball", 2): 0.0024, ("roller", 1): 0.0018,
               ("roller", 2): 0.0018}


@dataclass
class BearingSite:
    """One bearing on the shaft: model, axial position (m), which ring the shaft carries
    (``sign`` +1 inner, −1 outer), the fixed ring's centre (m), cage phase (rad), defect,
    friction torque (N·m), prescribed load on the shaft (test bearings, N) and static state."""

    model: RollingBearing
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
        return self.model.name


@dataclass
class Bench:
    """The assembled bench: matrices, static equilibrium, linearised modes and the reduced
    model the integrator runs. Build it with :func:`build_bench`."""

    params: PhysicsParams
    rig: Rig
    beam: Beam
    sites: list[BearingSite]
    speed_rad_s: float
    n_dof: int
    M: np.ndarray
    K: np.ndarray
    C: np.ndarray
    G: np.ndarray
    u0: np.ndarray
    omega: np.ndarray            # linearised natural frequencies (rad/s), ascending
    Phi: np.ndarray              # mass-normalised modes (n_dof × n_modes), all of them
    C_total: np.ndarray          # damping + Ω·gyroscopic, physical
    encoder_z: float
    drive_kp: float
    drive_ki: float
    source: str = "<bench>"
    cache: dict = field(default_factory=dict, repr=False)   # reduced models, ETD coefficients

    # -- derived -------------------------------------------------------------------------
    @property
    def contact_sites(self) -> list[BearingSite]:
        """Bearings whose contact forces are evaluated in time (all, unless support_model =
        "linear" replaces the healthy support bearings by their tangent stiffness)."""
        if self.params.support_model == "hertz":
            return list(self.sites)
        return [s for s in self.sites if s.role == "test" or s.defect is not None]

    @property
    def defect_site(self) -> BearingSite | None:
        """The bearing with the defect, if any."""
        return next((s for s in self.sites if s.defect is not None), None)

    @property
    def fault_order(self) -> float | None:
        """Characteristic order of the defect's shocks (per shaft revolution), None if healthy."""
        s = self.defect_site
        return None if s is None else s.model.spec.fault_order(s.defect.ring)

    @property
    def cage_order(self) -> float | None:
        """Cage order of the defective bearing (or the first test bearing)."""
        s = self.defect_site or next((x for x in self.sites if x.role == "test"), None)
        return None if s is None else s.model.cage_order

    def n_modes(self, cutoff_hz: float | None = None) -> int:
        """Number of linearised modes at or below ``cutoff_hz`` (default: mode_cutoff_hz)."""
        fc = self.params.mode_cutoff_hz if cutoff_hz is None else cutoff_hz
        if fc is None:
            return int(self.omega.size)
        return max(1, int(np.searchsorted(self.omega / (2 * np.pi), fc, side="right")))

    def rows_at(self, z_m: float) -> np.ndarray:
        """(6, n_dof) interpolation rows (x, y, z, θx, θy, θz) at axial position z (m)."""
        r = np.zeros((6, self.n_dof))
        r[:, :self.beam.n_dof] = self.beam.interpolation(z_m)
        return r

    def summary(self) -> dict:
        """Plain-data description of the model: assumptions, static loads, frequencies."""
        f = self.omega / (2 * np.pi)
        return {
            "speed_rpm": self.speed_rad_s * 30 / math.pi,
            "shaft_mass_kg": self.beam.mass_kg,
            "n_dof": self.n_dof,
            "encoder_position_m": self.encoder_z,
            "modes_below_cutoff": self.n_modes(),
            "mode_cutoff_hz": self.params.mode_cutoff_hz,
            "lowest_frequencies_hz": [round(float(x), 1) for x in f[:8]],
            "fault_order": self.fault_order,
            "cage_order": self.cage_order,
            "drive": {"kind": self.params.drive, "kp_nms_rad": self.drive_kp,
                      "ki_nm_rad": self.drive_ki},
            "bearings": [{
                "name": s.name, "position_m": s.z_m, "role": s.role, "k_b": s.model.k_b,
                "exponent": s.model.exponent,
                "static_force_n": [round(float(x), 3) for x in s.static_force[:3]],
                "friction_torque_nm": s.friction_nm,
                "housing_offset_m": [float(x) for x in s.housing],
                "max_element_load_n": float(_static_loads(s).max()),
                "loaded_zone_deg": _loaded_zone_deg(s),
            } for s in self.sites],
        }

    # -- running -------------------------------------------------------------------------
    def simulate(self, duration_s: float, **kw) -> PhysicsMotion:
        """See :func:`simulate`."""
        return simulate(self, duration_s, **kw)

    def motion_source(self, **kw) -> PhysicsMotionSource:
        """A chunked :class:`orbitrig.sim.motion.MotionSource` of this bench (see PhysicsMotionSource)."""
        return PhysicsMotionSource(self, **kw)


def _static_loads(site: BearingSite) -> np.ndarray:
    w = site.sign * (site.static_u[:3] - site.housing)
    return site.model.contact(w, 0.0, None, site.phase_t0).loads


def _loaded_zone_deg(site: BearingSite) -> float | None:
    loads = _static_loads(site)
    if not loads.any():
        return None
    ang = site.model.element_angles(0.0, site.phase_t0)
    q = loads.sum(axis=0)
    return float(np.degrees(np.arctan2((q * np.sin(ang)).sum(), (q * np.cos(ang)).sum())) % 360)


# -- construction ----------------------------------------------------------------------------
def build_bench(rig: Rig, speed_rpm: float, defect: dict | None = None,
                physics: dict | PhysicsParams | None = None, source: str = "<scenario>",
                defect_profile: Callable[[np.ndarray], np.ndarray] | None = None) -> Bench:
    """Build the bench model from a rig, a set speed (rpm), a ``[defect]`` table (None or {}
    for a healthy bearing) and a ``[physics]`` table (keys in ``docs/physics.md``).

    ``defect_profile`` (Python API) replaces the profile by any function f(u) -> depth (m) of the
    travel coordinate u ∈ [−a, a] (m). Errors name ``source`` and the key at fault."""
    p = physics if isinstance(physics, PhysicsParams) else PhysicsParams.from_table(
        physics, f"{source}: [physics]")
    if not (isinstance(speed_rpm, (int, float)) and speed_rpm > 0 and math.isfinite(speed_rpm)):
        raise PhysicsConfigError(f"{source}: [run].speed_rpm must be > 0 for the beam model, "
                                 f"got {speed_rpm!r}")
    if not rig.bearings:
        raise PhysicsConfigError(f"{source}: the beam model needs [[bearing]] entries with "
                                 "position_m along the shaft")
    omega_ref = float(speed_rpm) * math.pi / 30.0
    mat = Material(p.youngs_modulus_pa, p.poisson_ratio, p.density_kg_m3)
    if p.diameters_m:
        beam = Beam.stepped(np.linspace(0, p.shaft_length_m, p.n_nodes), list(p.diameters_m), mat)
    else:
        beam = Beam.uniform(p.shaft_length_m, p.shaft_diameter_m, p.n_nodes, mat.E, mat.nu,
                            mat.rho)
    for i, d in enumerate(p.disks):
        _check_z(d.z_m, beam, f"{source}: [[physics.disk]] #{i + 1}.z_m")
        beam.add_disk(Disk(d.z_m, d.mass_kg, d.polar_kg_m2, d.diametral_kg_m2))

    unknown = set(p.k_b) - {b.name for b in rig.bearings}
    if unknown:
        raise PhysicsConfigError(f"{source}: [physics.k_b] names unknown bearing(s) "
                                 f"{', '.join(sorted(unknown))}; the rig has "
                                 f"{', '.join(b.name for b in rig.bearings)}")
    sites = []
    for b in rig.bearings:
        _check_z(b.position_m, beam, f"{source}: [[bearing]] '{b.name}'.position_m")
        model = RollingBearing.from_spec(b, p.k_b.get(b.name), p.groove_conformity, mat.E, mat.nu)
        sites.append(BearingSite(model, b.position_m, 1.0 if b.rotating_ring == "inner" else -1.0,
                                 b.role))
    for s in sites:
        s.phase_t0 = math.radians(p.cage_phase_deg)

    # defect
    dsite = None
    if defect:
        dtab = check_defect_table(defect, f"{source}: [defect]")
        name = dtab.get("bearing") or (rig.test_bearing().name if rig.test_bearing() else None)
        dsite = next((s for s in sites if s.name == name), None)
        if dsite is None:
            raise PhysicsConfigError(f"{source}: [defect].bearing '{name}' is not a [[bearing]] "
                                     f"of the rig ({', '.join(s.name for s in sites)})")

    # degrees of freedom: beam (+ motor)
    nb = beam.n_dof
    n = nb + (1 if p.drive == "controller" else 0)
    M = np.zeros((n, n))
    K = np.zeros((n, n))
    C = np.zeros((n, n))
    G = np.zeros((n, n))
    M[:nb, :nb] = beam.mass_matrix()
    K[:nb, :nb] = beam.stiffness_matrix()
    G[:nb, :nb] = beam.gyroscopic_matrix()
    _check_z(p.drive_position_m, beam, f"{source}: [physics].drive_position_m")
    rz = np.zeros(n)
    rz[:nb] = beam.interpolation(p.drive_position_m)[RZ]
    kc, cc = p.coupling_stiffness_nm_rad, p.coupling_damping_nms_rad
    kp = ki = 0.0
    if p.drive == "controller":
        # motor dof n-1, coupled to the shaft's θz at the drive position; PI speed loop on the
        # motor: T = −kp·φ̇′ − ki·φ′ in coordinates relative to Ω t (the integral of the speed
        # error is the angle lag), tuned for the bandwidth on the total inertia.
        M[n - 1, n - 1] = p.motor_inertia_kg_m2
        dc = rz.copy()
        dc[n - 1] -= 1.0
        K += kc * np.outer(dc, dc)
        C += cc * np.outer(dc, dc)
        j_tot = p.motor_inertia_kg_m2 + float(np.sum(M[:nb, :nb][RZ::6, RZ::6]))
        wc = 2 * math.pi * p.speed_loop_bandwidth_hz
        kp = j_tot * wc
        ki = kp * wc / 4.0
        K[n - 1, n - 1] += ki
        C[n - 1, n - 1] += kp
    else:
        K += kc * np.outer(rz, rz)
        C += cc * np.outer(rz, rz)

    # external static loads
    f_ext = np.zeros(n)
    if p.gravity_m_s2 > 0:
        g = p.gravity_m_s2
        ga = math.radians(p.gravity_deg)
        f_ext[:nb] += beam.distributed_load((g * math.cos(ga), g * math.sin(ga), 0.0))
    ra = math.radians(p.radial_load_deg)
    tests = [s for s in sites if s.role == "test"]
    for s in tests:
        az = 1.0 if s.z_m < 0.5 * beam.length_m else -1.0   # compresses the shaft
        s.load = np.array([p.radial_load_n * math.cos(ra), p.radial_load_n * math.sin(ra),
                           az * p.axial_load_n])
    prescribed = [s for s in tests] if p.loading == "displacement" else []
    active = [s for s in sites if s not in prescribed]
    for s in tests:
        # displacement loading: the test bearing passes s.load to the shaft (a prescribed force
        # at equilibrium); force loading: −s.load acts on the shaft and the grounded test
        # bearing reacts it, so the loaded zone is the same in both modes
        rows = np.zeros((3, n))
        rows[:, :nb] = beam.interpolation(s.z_m)[:3]
        f_ext += rows.T @ (s.load if p.loading == "displacement" else -s.load)
    if p.loading == "displacement":
        net_axial = sum(float(s.load[2]) for s in tests)
        carries_axial = any(s.model.spec.contact_angle_deg > 0 for s in active)
        if abs(net_axial) > 1e-9 and not carries_axial:
            raise PhysicsConfigError(
                f"{source}: [physics].axial_load_n = {p.axial_load_n:g} N cannot be reacted: "
                "with loading = 'displacement' the axial loads of the test bearings must "
                "balance (one test bearing at each end) or a support bearing needs a contact "
                "angle; set axial_load_n = 0 or loading = 'force'")
        if not active:
            raise PhysicsConfigError(f"{source}: loading = 'displacement' needs support "
                                     "bearings (role = 'support') to carry the shaft; or use "
                                     "loading = 'force'")

    bench_rows = {id(s): _rows(beam, n, s.z_m) for s in sites}
    reg = None
    if not any(s.model.spec.contact_angle_deg > 0 for s in active):
        # nothing in the residual holds the shaft axially (the balanced test-bearing loads do):
        # pin the mean axial position so the static problem is regular; the pin carries no load
        reg = np.zeros(n)
        reg[2:nb:6] = 1.0 / math.sqrt(beam.n_nodes)      # unit vector of the mean z

    # static equilibrium: first without friction (loads), then with the friction torques
    u0 = _static_solve(K, f_ext, active, bench_rows, reg, source)
    for s in sites:
        mu = p.friction_coefficient if p.friction_coefficient is not None else FRICTION_MU[
            (s.model.spec.kind, min(s.model.rows, 2))]
        if s in prescribed:
            load = float(np.linalg.norm(s.load))
        else:
            load = float(np.linalg.norm(_shaft_force(s, bench_rows[id(s)] @ u0)[:3]))
        bore = s.model.spec.pitch_diameter_m - s.model.spec.element_diameter_m
        s.friction_nm = 0.5 * mu * load * bore
        f_ext -= s.friction_nm * _rows(beam, n, s.z_m, fields=(RZ,))[0]
    u0 = _static_solve(K, f_ext, active, bench_rows, reg, source, u_init=u0)
    for s in prescribed:
        s.housing = _solve_housing(s, bench_rows[id(s)] @ u0, source)
    for s in sites:
        ub = bench_rows[id(s)] @ u0
        s.static_u = ub
        s.static_force = np.append(_shaft_force(s, ub)[:3], 0.0)
        s.tangent = s.model.stiffness(s.sign * (ub - s.housing), 0.0, s.phase_t0)
    # the cage phase in the kernel is relative to the total rotation Ω t + θz(t)
    for s in sites:
        th_static = float(_rows(beam, n, s.z_m, fields=(RZ,))[0] @ u0)
        s.phase = s.phase_t0 - s.model.cage_order * th_static
    if dsite is not None:
        ring = dtab.get("ring", "inner")
        angle = dtab.get("angle_deg")
        if angle is None:
            angle = _loaded_zone_deg(dsite)
            if angle is None:
                raise PhysicsConfigError(f"{source}: [defect].angle_deg is needed: bearing "
                                         f"'{dsite.name}' carries no load at equilibrium")
        profile = defect_profile if defect_profile is not None else dtab.get("profile",
                                                                             "rectangular")
        table = (p.defect_table_u_m, p.defect_table_depth_m) if p.defect_table_u_m else None
        if ring not in ("inner", "outer"):
            raise PhysicsConfigError(f"{source}: [defect].ring must be inner or outer, "
                                     f"got {ring!r}")
        radius = dsite.model.rolling_radius(ring) if p.defect_envelope else None
        dsite.defect = Defect.build(ring, float(angle), dtab["width_m"], dtab.get("depth_m", 0.0),
                                    profile, p.defect_edge_m, table,
                                    where=f"{source}: [defect]", element_radius_m=radius)
        dsite.model.defect_args(dsite.defect)      # validates the width on that raceway

    # linearised bench: tangent bearing stiffness at u0 (with support_model = "linear" this is
    # the support bearings' whole model); viscous damping of the support bearings
    K_lin = K.copy()
    for s in sites:
        R = bench_rows[id(s)]
        K_lin += R.T @ s.tangent @ R
        if s.role == "support" and p.support_damping_ns_m > 0:
            C += p.support_damping_ns_m * R[:2].T @ R[:2]
    if reg is not None and not any(s.model.spec.contact_angle_deg > 0 for s in sites):
        raise PhysicsConfigError(f"{source}: no bearing holds the shaft axially (all contact "
                                 "angles are 0): give a bearing a contact angle")
    lam, Phi = linalg.eigh(K_lin, M)
    if lam[0] <= 1e-12 * lam[-1]:
        raise PhysicsConfigError(f"{source}: the bench has a free rigid-body motion at "
                                 "equilibrium (unloaded bearings?); check the loads and bearings")
    omega = np.sqrt(lam)
    if p.damping == "modal":
        MPhi = M @ Phi
        C_modal = MPhi @ np.diag(2.0 * p.damping_ratio * omega) @ MPhi.T
    else:
        C_modal = p.rayleigh_alpha * M + p.rayleigh_beta * K_lin
    C_total = C_modal + C + omega_ref * G

    enc_z = p.encoder_position_m
    if enc_z is None:
        t0 = tests[0] if tests else sites[0]
        inward = 1.0 if t0.z_m < 0.5 * beam.length_m else -1.0
        enc_z = float(np.clip(t0.z_m + inward * 0.05, 0.0, beam.length_m))
    _check_z(enc_z, beam, f"{source}: [physics].encoder_position_m")
    return Bench(p, rig, beam, sites, omega_ref, n, M, K, C, G, u0, omega, Phi, C_total,
                 float(enc_z), kp, ki, source)


def _check_z(z: float, beam: Beam, where: str) -> None:
    if not 0.0 <= z <= beam.length_m:
        raise PhysicsConfigError(f"{where} = {z:g} m is outside the shaft [0, {beam.length_m:g}] m")


def _rows(beam: Beam, n: int, z: float, fields: tuple[int, ...] = (0, 1, 2)) -> np.ndarray:
    r = np.zeros((len(fields), n))
    r[:, :beam.n_dof] = beam.interpolation(z)[list(fields)]
    return r


def _shaft_force(s: BearingSite, ub: np.ndarray) -> np.ndarray:
    """Contact force on the shaft (N, x y z) at shaft displacement ub, healthy, t = 0."""
    c = s.model.contact(s.sign * (ub[:3] - s.housing), 0.0, None, s.phase_t0)
    return s.sign * c.force


def _static_solve(K: np.ndarray, f: np.ndarray, active: list[BearingSite], rows: dict,
                  reg: np.ndarray | None, source: str,
                  u_init: np.ndarray | None = None) -> np.ndarray:
    """Newton–Levenberg–Marquardt solution of K u = f + Σ Rᵀ F_b(R u) (bearings' contact)."""
    Kr = K.copy()
    kscale = float(np.max(np.diag(K)))
    if reg is not None:
        Kr += 1e-3 * kscale * np.outer(reg, reg)
    n = K.shape[0]

    def residual(u: np.ndarray) -> np.ndarray:
        r = Kr @ u - f
        for s in active:
            R = rows[id(s)]
            r -= R.T @ _shaft_force(s, R @ u)
        return r

    def jacobian(u: np.ndarray) -> np.ndarray:
        J = Kr.copy()
        for s in active:
            R = rows[id(s)]
            J += R.T @ s.model.stiffness(s.sign * (R @ u - s.housing), 0.0, s.phase_t0) @ R
        return J

    if u_init is None:
        Kg = Kr.copy()
        for s in active:
            R = rows[id(s)]
            Kg += 5e8 * R.T @ R
        u = linalg.solve(Kg, f, assume_a="sym")
    else:
        u = u_init.copy()
    r = residual(u)
    fscale = max(float(np.abs(f).max()), 1.0)
    mu = 1e-6
    for _ in range(300):
        J = jacobian(u)
        d = np.diag(J).copy()
        d[d <= 0] = kscale * 1e-6
        try:
            du = linalg.solve(J + mu * np.diag(d), -r)
        except linalg.LinAlgError:
            mu = max(mu * 10, 1e-6)
            continue
        u_new = u + du
        r_new = residual(u_new)
        if np.linalg.norm(r_new) < np.linalg.norm(r) or np.abs(r).max() < 1e-9 * fscale:
            u, r = u_new, r_new
            mu = max(mu * 0.1, 1e-12)
            if np.abs(du).max() < 1e-14 and np.abs(r).max() < 1e-7 * fscale:
                return u
        else:
            mu *= 10.0
            if mu > 1e12:
                break
    if np.abs(r).max() < 1e-6 * fscale:
        return u
    raise PhysicsConfigError(f"{source}: no static equilibrium found for the bench (largest "
                             f"force residual {np.abs(r).max():.3g} N); check loads, clearances "
                             "and bearing positions")


def _solve_housing(s: BearingSite, ub: np.ndarray, source: str) -> np.ndarray:
    """Fixed-ring position (m) at which bearing ``s`` carries its prescribed load on the shaft."""
    target = s.load
    tn = float(np.linalg.norm(target))
    if tn == 0.0:
        return ub[:3].copy()
    m = s.model
    defl = (tn / (m.n_elements * m.k_b)) ** (1.0 / m.exponent)   # first guess
    h = ub[:3] + target / tn * (m.spec.clearance_m + defl)
    mu = 1e-3
    kscale = m.n_elements * m.exponent * m.k_b * defl ** (m.exponent - 1.0)   # N/m

    def err(hh: np.ndarray) -> np.ndarray:
        s.housing = hh
        return _shaft_force(s, ub) - target

    e = err(h)
    for _ in range(300):
        Kt = m.stiffness(s.sign * (ub[:3] - h), 0.0, s.phase_t0)
        d = np.maximum(np.diag(Kt), kscale * 1e-3)
        dh = linalg.solve(Kt + mu * np.diag(d), -e)
        e_new = err(h + dh)
        if np.linalg.norm(e_new) < np.linalg.norm(e):
            h, e = h + dh, e_new
            mu = max(mu * 0.1, 1e-12)
            if np.abs(e).max() < 1e-9 * tn:
                s.housing = h
                return h
        else:
            mu *= 10
            if mu > 1e12:
                break
    s.housing = h
    if np.abs(e).max() < 1e-6 * tn:
        return h
    raise PhysicsConfigError(f"{source}: bearing '{s.name}' cannot carry the prescribed load "
                             f"{target.round(1).tolist()} N (residual {np.abs(e).max():.3g} N); "
                             "an axial load needs a contact angle > 0")


# -- reduced model and integration ---------------------------------------------------------
@dataclass
class _Reduced:
    """Arrays of the reduced model, in the layout the kernels take."""

    m: int
    lam: np.ndarray
    D: np.ndarray
    Phi: np.ndarray
    P: np.ndarray
    args: tuple
    atol_q: np.ndarray
    atol_v: np.ndarray
    hmax: float
    step: float


def reduce(bench: Bench, n_modes: int | None = None) -> _Reduced:
    """Project the bench on its ``n_modes`` lowest linearised modes (default: those up to
    mode_cutoff_hz) and lay out the kernel arguments."""
    m = bench.n_modes() if n_modes is None else int(min(max(n_modes, 1), bench.Phi.shape[1]))
    Phi = bench.Phi[:, :m]
    lam = bench.omega[:m] ** 2
    D = Phi.T @ bench.C_total @ Phi
    sites = bench.contact_sites
    B = len(sites)
    rows = np.vstack([bench.rows_at(s.z_m)[[0, 1, 2, RZ]] for s in sites])
    P = np.ascontiguousarray(rows @ Phi)
    u0b = rows @ bench.u0
    F0b = np.concatenate([s.static_force for s in sites])
    KL = np.array([s.tangent for s in sites])
    hous = np.array([s.housing for s in sites])
    sgn = np.array([s.sign for s in sites])
    maxrows = max(s.model.rows for s in sites)
    nel = np.array([s.model.n_elements for s in sites], dtype=np.int64)
    nrow = np.array([s.model.rows for s in sites], dtype=np.int64)
    cphi = np.zeros((B, maxrows))
    sphi = np.zeros((B, maxrows))
    for i, s in enumerate(sites):
        ang = s.model.contact_angles_rad
        cphi[i, :ang.size] = np.cos(ang)
        sphi[i, :ang.size] = np.sin(ang)
    kb = np.array([s.model.k_b for s in sites])
    alpha = np.array([s.model.exponent for s in sites])
    clr = np.array([s.model.spec.clearance_m for s in sites])
    ftf = np.array([s.model.cage_order for s in sites])
    phase = np.array([s.phase for s in sites])
    dsite = bench.defect_site
    if dsite is None:
        dbear, (dgeom, tabc, tabs) = -1, sites[0].model.defect_args(None)
    else:
        dbear = sites.index(dsite)
        dgeom, tabc, tabs = dsite.model.defect_args(dsite.defect)
    args = tuple(np.ascontiguousarray(a) if isinstance(a, np.ndarray) else a for a in (
        lam, D, P, u0b, F0b, KL, hous, sgn, float(bench.speed_rad_s), nel, nrow, cphi, sphi, kb,
        alpha, clr, ftf, phase, int(dbear), dgeom, tabc, tabs))
    # tolerances: a modal error maps to a displacement error through the mode's largest
    # translation (or rotation times the encoder radius); velocity errors over 1/ω
    R = bench.rig.encoder.radius_m
    trans = np.zeros(bench.n_dof, bool)
    for f_ in (0, 1, 2):
        trans[f_:bench.beam.n_dof:6] = True
    scale = np.maximum(np.abs(Phi[trans]).max(axis=0), R * np.abs(Phi[~trans]).max(axis=0))
    atol_q = bench.params.atol_m / scale
    atol_v = atol_q * bench.omega[:m]
    hmax = 1e-3
    if dsite is not None:
        d = dsite.defect
        cage_rel = abs(dsite.model.cage_order - (1.0 if d.ring == dsite.model.spec.rotating_ring
                                                 else 0.0)) * bench.speed_rad_s
        v_rel = cage_rel * dsite.model.raceway_radius(d.ring)
        hmax = min(hmax, 0.5 * d.edge_m / v_rel, 0.25 * d.width_m / v_rel)
    # the fixed ETD step: [physics].step_s, and at least 16 steps per defect edge passage
    step = bench.params.step_s
    if dsite is not None:
        step = min(step, d.edge_m / v_rel / EDGE_STEPS)
    return _Reduced(m, lam, D, Phi, P, args, np.ascontiguousarray(atol_q),
                    np.ascontiguousarray(atol_v), hmax, step)


class _Stepper:
    """Integrator state carried across chunks (adaptive Dormand–Prince 5(4)): time, modal
    state, step size."""

    def __init__(self, bench: Bench, red: _Reduced, Rq: np.ndarray, Sv: np.ndarray,
                 rate_hz: float) -> None:
        self.bench, self.red = bench, red
        self.Rq = np.ascontiguousarray(Rq @ red.Phi)
        self.Sv = np.ascontiguousarray(Sv @ red.Phi)
        self.dt = 1.0 / rate_hz
        self.t = 0.0
        self.q = np.zeros(red.m)
        self.v = np.zeros(red.m)
        self.h = min(1e-6, red.hmax)
        self.facold = 1e-4
        self.k_next = 0            # next output sample index
        self.steps = 0
        self.rejected = 0

    def _fail(self, t: float, what: str) -> IntegrationError:
        return IntegrationError(
            f"{self.bench.source}: integration failed at t = {t:.6g} s ({what}); check loads, "
            "k_b and clearances, or lower [physics].step_s / rtol")

    def run_to(self, k_last: int) -> np.ndarray:
        """Integrate up to output sample ``k_last``; returns samples k_next..k_last as rows
        [Rq·q, Sv·v]."""
        n_out = k_last - self.k_next + 1
        out = np.zeros((max(n_out, 0), self.Rq.shape[0] + self.Sv.shape[0]))
        if n_out <= 0:
            return out
        t_end = 0.0 + k_last * self.dt
        p = self.bench.params
        t, h, facold, written, acc, rej, status = dopri5(
            self.t, t_end, self.q, self.v, self.h, self.facold, p.rtol, self.red.atol_q,
            self.red.atol_v, self.red.hmax, 0.0, self.dt, self.k_next, k_last, self.Rq,
            self.Sv, out, *self.red.args)
        self.steps += acc
        self.rejected += rej
        if status != 0 or written != n_out:
            raise self._fail(t, "non-finite state" if status == 1 else
                             "step size underflow" if status == 2 else "output gap")
        self.t, self.h, self.facold = t, h, facold
        self.k_next = k_last + 1
        return out


def etd_coefficients(lam: np.ndarray, dd: np.ndarray, h: float) -> tuple[np.ndarray, ...]:
    """Per-mode ETDRK4 matrices for modal equations q̈ + d q̇ + λ q = N and step h (s):
    E = e^{Lh}, E2 = e^{Lh/2} (m×2×2) and the forcing vectors Qv = (h/2)φ1(Lh/2)e2,
    F1 = h(φ1 − 3φ2 + 4φ3)e2, F2 = h(φ2 − 2φ3)e2, F3 = h(−φ2 + 4φ3)e2 (m×2), with the
    φ-functions from one exponential of an augmented matrix (Sidje, ACM TOMS 24, 1998), which
    avoids the cancellation of their closed forms for small λh."""
    m = lam.size
    E = np.zeros((m, 2, 2))
    E2 = np.zeros((m, 2, 2))
    Qv = np.zeros((m, 2))
    F = np.zeros((3, m, 2))
    for i in range(m):
        L = np.array([[0.0, 1.0], [-lam[i], -dd[i]]])
        for scale, full in ((h, True), (0.5 * h, False)):
            W = np.zeros((5, 5))
            W[:2, :2] = L * scale
            W[1, 2] = 1.0
            W[2, 3] = 1.0
            W[3, 4] = 1.0
            X = linalg.expm(W)
            phi1, phi2, phi3 = X[:2, 2], X[:2, 3], X[:2, 4]
            if full:
                E[i] = X[:2, :2]
                F[0, i] = scale * (phi1 - 3 * phi2 + 4 * phi3)
                F[1, i] = scale * (phi2 - 2 * phi3)
                F[2, i] = scale * (-phi2 + 4 * phi3)
            else:
                E2[i] = X[:2, :2]
                Qv[i] = scale * phi1
    return E, E2, Qv, F[0].copy(), F[1].copy(), F[2].copy()


class _EtdStepper:
    """Integrator state carried across chunks (fixed-step ETDRK4 on the grid t_n = n h)."""

    def __init__(self, bench: Bench, red: _Reduced, Rq: np.ndarray, Sv: np.ndarray,
                 rate_hz: float) -> None:
        self.bench, self.red = bench, red
        self.Rq = np.ascontiguousarray(Rq @ red.Phi)
        self.Sv = np.ascontiguousarray(Sv @ red.Phi)
        self.dt = 1.0 / rate_hz
        self.h = red.step
        m = red.m
        self.q, self.v = np.zeros(m), np.zeros(m)
        self.qp, self.vp, self.ap = np.zeros(m), np.zeros(m), np.zeros(m)
        self.have_prev = False
        self.n = 0
        self.k_next = 0
        dd = np.ascontiguousarray(np.diag(red.D).copy())
        key = ("etd", red.m, self.h)
        if key not in bench.cache:        # a one-off per bench, like its matrices
            bench.cache[key] = etd_coefficients(red.lam, dd, self.h) + (
                np.ascontiguousarray(red.D - np.diag(dd)),)
        self._args = (red.lam, dd) + bench.cache[key] + red.args[2:]
        self.steps = 0
        self.rejected = 0

    @property
    def t(self) -> float:
        """Time of the integrator state (s)."""
        return self.n * self.h

    def run_to(self, k_last: int) -> np.ndarray:
        """Integrate until output sample ``k_last`` is covered; returns samples k_next..k_last
        as rows [Rq·q, Sv·v]."""
        n_out = k_last - self.k_next + 1
        out = np.zeros((max(n_out, 0), self.Rq.shape[0] + self.Sv.shape[0]))
        if n_out <= 0:
            return out
        n0 = self.n
        n, written, status = etdrk4(self.n, self.h, self.q, self.v, self.qp, self.vp, self.ap,
                                    self.have_prev, 0.0, self.dt, self.k_next, k_last, self.Rq,
                                    self.Sv, out, *self._args)
        self.steps += n - n0
        if status != 0 or written != n_out:
            raise IntegrationError(
                f"{self.bench.source}: integration failed at t = {n * self.h:.6g} s "
                f"({'non-finite state' if status else 'output gap'}); lower [physics].step_s "
                "or check loads, k_b and clearances")
        self.n = n
        self.have_prev = True
        self.k_next = k_last + 1
        return out


def _stepper(bench: Bench, red: _Reduced, Rq: np.ndarray, Sv: np.ndarray, rate: float):
    cls = _EtdStepper if bench.params.integrator == "etd4" else _Stepper
    return cls(bench, red, Rq, Sv, rate)


@dataclass
class PhysicsMotion(Motion):
    """Motion at the encoder plane plus, when stored, node displacements ``nodes`` (n_t ×
    n_dof, m and rad, absolute: static equilibrium included, torsion relative to Ω t) and
    per-element normal loads ``contact_loads`` (bearing name → n_t × rows × N, N)."""

    nodes: np.ndarray | None = None
    contact_loads: dict | None = None
    bench: Bench | None = field(default=None, repr=False)

    def displacement_at(self, z_m: float) -> tuple[np.ndarray, np.ndarray]:
        """Radial displacements X, Y (m) of the shaft centre at axial position z (m), from the
        stored node states and the element shape functions, in the same reference as x, y."""
        if self.nodes is None or self.bench is None:
            raise PhysicsConfigError("displacement_at needs simulate(..., store_nodes=True)")
        r = self.bench.rows_at(z_m)[:2]
        xy = self.nodes @ r.T
        if self.bench.params.orbit_reference == "equilibrium":
            xy = xy - r @ self.bench.u0
        return xy[:, 0], xy[:, 1]


def _encoder_rows(bench: Bench) -> np.ndarray:
    return bench.rows_at(bench.encoder_z)[[0, 1, RZ]]


def _motion_meta(bench: Bench) -> dict:
    d = bench.defect_site
    meta = {"model": "beam", "speed_rpm": bench.speed_rad_s * 30 / math.pi,
            "fault_order": bench.fault_order, "cage_order": bench.cage_order,
            "encoder_position_m": bench.encoder_z,
            "orbit_reference": bench.params.orbit_reference}
    if d is not None:
        meta["defect"] = {"bearing": d.name, "ring": d.defect.ring,
                          "angle_deg": math.degrees(d.defect.angle_rad),
                          "width_m": d.defect.width_m, "depth_m": d.defect.depth_m,
                          "profile": d.defect.profile}
    return meta


def _to_motion(bench: Bench, k0: int, out: np.ndarray, dt: float) -> tuple:
    """Encoder-plane samples from output columns [x, y, θz, ẋ, ẏ, θ̇z] (relative to u0, Ω t)."""
    enc = _encoder_rows(bench)
    static = enc @ bench.u0
    t = (k0 + np.arange(out.shape[0])) * dt
    x, y = out[:, 0], out[:, 1]
    if bench.params.orbit_reference == "housing":
        x, y = x + static[0], y + static[1]
    theta = bench.speed_rad_s * t + out[:, 2]
    omega = bench.speed_rad_s + out[:, 5]
    return t, theta, x, y, omega, out[:, 3].copy(), out[:, 4].copy()


def simulate(bench: Bench, duration_s: float, *, output_rate_hz: float | None = None,
             store_nodes: bool = False, store_contacts: bool = False, progress: bool = False,
             n_modes: int | None = None, chunk_s: float = 0.05) -> PhysicsMotion:
    """Simulate the bench for ``duration_s`` (s) from its static equilibrium.

    Returns the motion at the encoder plane on a uniform grid (``output_rate_hz``, default
    [physics].output_rate_hz): t (s), theta = Ω t + torsion (rad, 0 at t = 0), x, y (m, the
    shaft centre in the sensors' frame, relative to the static equilibrium unless
    orbit_reference = "housing"), omega (rad/s); optionally every node's state and the
    elements' loads. ``n_modes`` overrides the modal truncation (``bench.Phi.shape[1]`` keeps
    all: the full model). A rich progress bar shows on long runs when ``progress``."""
    if not duration_s > 0:
        raise PhysicsConfigError(f"duration_s must be > 0, got {duration_s}")
    rate = bench.params.output_rate_hz if output_rate_hz is None else float(output_rate_hz)
    if not rate > 0:
        raise PhysicsConfigError(f"output_rate_hz must be > 0, got {rate}")
    red = reduce(bench, n_modes)
    enc = _encoder_rows(bench)
    blocks = [enc]
    if store_contacts:
        blocks.append(np.vstack([bench.rows_at(s.z_m)[[0, 1, 2, RZ]]
                                 for s in bench.contact_sites]))
    if store_nodes:
        blocks.append(np.eye(bench.n_dof))
    Rq = np.vstack(blocks)
    stepper = _stepper(bench, red, Rq, enc, rate)
    k_end = int(math.ceil(duration_s * rate - 1e-9))
    chunk = max(1, int(round(chunk_s * rate)))
    out = np.empty((k_end + 1, Rq.shape[0] + enc.shape[0]))
    bar = _progress(progress, duration_s)
    k = 0
    try:
        while k <= k_end:
            k_last = min(k + chunk - 1, k_end)
            out[k:k_last + 1] = stepper.run_to(k_last)
            k = k_last + 1
            if bar is not None:
                bar[0].update(bar[1], completed=k_last / rate)
    finally:
        if bar is not None:
            bar[0].stop()
    nq = Rq.shape[0]
    t, theta, x, y, omega, vx, vy = _to_motion(
        bench, 0, out[:, [0, 1, 2, nq, nq + 1, nq + 2]], 1.0 / rate)
    meta = _motion_meta(bench)
    meta.update(steps=stepper.steps, rejected=stepper.rejected, n_modes=red.m,
                output_rate_hz=rate, vx=vx, vy=vy)
    col = 3
    loads = None
    if store_contacts:
        cs = bench.contact_sites
        ub = out[:, col:col + 4 * len(cs)] + np.concatenate(
            [bench.rows_at(s.z_m)[[0, 1, 2, RZ]] @ bench.u0 for s in cs])
        col += 4 * len(cs)
        loads = _contact_series(bench, t, ub)
    nodes = None
    if store_nodes:
        nodes = out[:, col:col + bench.n_dof] + bench.u0
    return PhysicsMotion(t, theta, x, y, omega, meta, nodes, loads, bench)


def _contact_series(bench: Bench, t: np.ndarray, ub: np.ndarray) -> dict:
    loads = {}
    for i, s in enumerate(bench.contact_sites):
        g, tc, ts = s.model.defect_args(s.defect)
        n_el, n_rows, cphi, sphi, k_b, alpha, clr, ftf = s.model.kernel_args()
        arr = np.zeros((t.size, n_rows * n_el))
        _loads_loop(t, ub[:, 4 * i:4 * i + 4], s.sign, s.housing, bench.speed_rad_s, n_el, n_rows,
                    cphi, sphi, k_b, alpha, clr, ftf, s.phase, g, tc, ts, arr)
        loads[s.name] = arr.reshape(t.size, n_rows, n_el)
    return loads


def _loads_loop(t, ub, sign, hous, omega, n_el, n_rows, cphi, sphi, k_b, alpha, clr, ftf, phase,
                g, tc, ts, arr):
    from orbitrig.sim._physics_kernels import loads_series
    loads_series(t, np.ascontiguousarray(ub), sign, hous, omega, n_el, n_rows, cphi, sphi, k_b,
                 alpha, clr, ftf, phase, g, tc, ts, arr)


def _progress(enabled: bool, total_s: float):
    if not enabled:
        return None
    from rich.progress import BarColumn, Progress, TextColumn, TimeRemainingColumn
    prog = Progress(TextColumn("simulating"), BarColumn(),
                    TextColumn("{task.completed:.2f}/{task.total:.2f} s"), TimeRemainingColumn(),
                    transient=True)
    prog.start()
    return prog, prog.add_task("sim", total=total_s)


class PhysicsMotionSource:
    """The bench as a :class:`orbitrig.sim.motion.MotionSource`: the integrator state is carried from
    chunk to chunk, so a long recording streams with bounded memory.

    ``advance(t_end)`` returns the samples from the previous chunk's last one (shared) to the
    first sample at or after ``t_end``, on the grid k·``dt``; ``meta`` carries the velocities
    ``vx``, ``vy`` (m/s) of the same samples and ``k0``, the index of the first one."""

    def __init__(self, bench: Bench, output_rate_hz: float | None = None,
                 n_modes: int | None = None) -> None:
        self.bench = bench
        self.rate = bench.params.output_rate_hz if output_rate_hz is None else float(output_rate_hz)
        if not self.rate > 0:
            raise PhysicsConfigError(f"output_rate_hz must be > 0, got {self.rate}")
        self.dt = 1.0 / self.rate
        red = reduce(bench, n_modes)
        enc = _encoder_rows(bench)
        self._stepper = _stepper(bench, red, enc, enc, self.rate)
        self._last: np.ndarray | None = None
        self.fault_order = bench.fault_order
        self.cage_order = bench.cage_order
        self.meta = _motion_meta(bench)

    @property
    def t(self) -> float:
        """Time reached so far (s)."""
        return self._stepper.t

    def advance(self, t_end: float) -> Motion:
        """Motion samples up to at least ``t_end`` (s); the first sample repeats the previous
        chunk's last one (none before the first chunk)."""
        k_last = int(math.ceil(t_end * self.rate - 1e-9))
        k0 = self._stepper.k_next
        new = self._stepper.run_to(k_last) if k_last >= k0 else np.zeros((0, 6))
        if self._last is not None:
            new = np.vstack([self._last, new])
            k0 -= 1
        if new.shape[0]:
            self._last = new[-1:].copy()
        t, theta, x, y, omega, vx, vy = _to_motion(self.bench, k0, new, 1.0 / self.rate)
        return Motion(t, theta, x, y, omega, dict(self.meta, vx=vx, vy=vy, k0=k0))


def motion_source(rig: Rig, defect: dict | None = None, physics: dict | None = None, *,
                  speed_rpm: float | None = None,
                  speed_profile: tuple[tuple[float, ...], tuple[float, ...]] | None = None,
                  duration_s: float | None = None, seed: int | None = None,
                  source: str | None = None) -> PhysicsMotionSource:
    """Build the bench and return its chunked motion source; the scenario parser calls this for
    ``[motion] model = "beam"`` with the raw ``[defect]`` and ``[physics]`` tables.

    The speed is ``speed_rpm`` or a ``speed_profile`` (times s, speeds rad/s) that must be
    constant: the beam model runs at a set speed. ``duration_s`` and ``seed`` are accepted for
    the common interface (the physics is deterministic and has no length limit)."""
    src = source or rig.source
    if speed_profile is not None:
        speeds = np.asarray(speed_profile[1], float)
        if speeds.size == 0 or np.ptp(speeds) > 1e-9 * max(1.0, float(np.abs(speeds).max())):
            raise PhysicsConfigError(f"{src}: [run].speed_profile: the beam model runs at a "
                                     "constant speed; give [run].speed_rpm")
        rpm = float(speeds[0]) * 30.0 / math.pi
    elif speed_rpm is not None:
        rpm = float(speed_rpm)
    else:
        raise PhysicsConfigError(f"{src}: the beam model needs [run].speed_rpm")
    bench = build_bench(rig, rpm, defect, physics, src)
    return bench.motion_source()

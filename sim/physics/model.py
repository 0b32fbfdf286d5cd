"""The physics model of the paper's test rig (Bruand et al. 2020, section 2.5, Fig. 5)
assembled from a rig file and the ``[physics]`` and ``[defect]`` tables: the shaft's finite
elements, the bearings at their positions, the drive, the static loads, the static equilibrium
and the modes linearised there (the assumptions are described in the package docstring,
:mod:`orbitrig.sim.physics`)."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np
from scipy import linalg

from orbitrig.fpga.rig import Rig
from orbitrig.sim.errors import PhysicsConfigError
from orbitrig.sim.physics.beam import RZ, Beam, Disk, Material
from orbitrig.sim.physics.bearing import Defect, RollingBearing
from orbitrig.sim.physics.params import PhysicsParams, check_defect_table
from orbitrig.sim.physics.site import BearingSite, loaded_zone_deg, shaft_force, static_loads
from orbitrig.sim.physics.statics import solve_housing, static_solve

if TYPE_CHECKING:
    from orbitrig.sim.physics.simulation import PhysicsMotion, PhysicsMotionSource

#: SKF's constant coefficients of friction μ for the simplified friction torque M = ½ μ P d
#: (SKF rolling bearings catalogue, "Estimating the frictional moment"): double-row angular
#: contact ball 0.0024, single-row angular contact 0.0020, spherical/cylindrical roller 0.0018.
FRICTION_MU = {("ball", 1): 0.0020, ("ball", 2): 0.0024, ("roller", 1): 0.0018,
               ("roller", 2): 0.0018}


@dataclass
class PhysicsModel:
    """The assembled model: matrices (M, K, C, G: mass, stiffness, damping, gyroscopic per
    unit spin speed), static equilibrium ``u0`` (m, rad) and linearised modes, which
    :mod:`orbitrig.sim.physics.reduction` reduces for the integrators. Build it with
    :func:`build_model`."""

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
    source: str = "<model>"
    # one-off results per model the integrators reuse (the ETD coefficients)
    cache: dict[tuple[object, ...], Any] = field(default_factory=dict, repr=False)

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
        return None if s is None or s.defect is None else s.bearing.spec.fault_order(s.defect.ring)

    @property
    def cage_order(self) -> float | None:
        """Cage order of the defective bearing (or the first test bearing)."""
        s = self.defect_site or next((x for x in self.sites if x.role == "test"), None)
        return None if s is None else s.bearing.cage_order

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

    def encoder_rows(self) -> np.ndarray:
        """(3, n_dof) interpolation rows (x, y, θz) at the encoder plane."""
        return self.rows_at(self.encoder_z)[[0, 1, RZ]]

    def summary(self) -> dict[str, Any]:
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
                "name": s.name, "position_m": s.z_m, "role": s.role, "k_b": s.bearing.k_b,
                "exponent": s.bearing.exponent,
                "static_force_n": [round(float(x), 3) for x in s.static_force[:3]],
                "friction_torque_nm": s.friction_nm,
                "housing_offset_m": [float(x) for x in s.housing],
                "max_element_load_n": float(static_loads(s).max()),
                "loaded_zone_deg": loaded_zone_deg(s),
            } for s in self.sites],
        }

    # -- running -------------------------------------------------------------------------
    # orbitrig.sim.physics.simulation imports this module: its names are imported on use
    def simulate(self, duration_s: float, **kw: Any) -> PhysicsMotion:
        """See :func:`orbitrig.sim.physics.simulation.simulate`."""
        from orbitrig.sim.physics.simulation import simulate
        return simulate(self, duration_s, **kw)

    def motion_source(self, **kw: Any) -> PhysicsMotionSource:
        """A chunked :class:`orbitrig.sim.motion.MotionSource` of this model (see
        :class:`orbitrig.sim.physics.simulation.PhysicsMotionSource`)."""
        from orbitrig.sim.physics.simulation import PhysicsMotionSource
        return PhysicsMotionSource(self, **kw)


def build_model(rig: Rig, speed_rpm: float, defect: dict[str, Any] | None = None,
                physics: dict[str, Any] | PhysicsParams | None = None, source: str = "<scenario>",
                defect_profile: Callable[[np.ndarray], np.ndarray] | None = None) -> PhysicsModel:
    """Build the physics model from a rig, a set speed (rpm), a ``[defect]`` table (None or {}
    for a healthy bearing) and a ``[physics]`` table (keys in ``docs/reference/scenario-file.md``).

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
        bearing = RollingBearing.from_spec(b, p.k_b.get(b.name), p.groove_conformity, mat.E,
                                           mat.nu)
        sites.append(BearingSite(bearing, b.position_m, 1.0 if b.rotating_ring == "inner" else -1.0,
                                 b.role))
    for s in sites:
        s.phase_t0 = math.radians(p.cage_phase_deg)

    # defect
    dsite = None
    if defect:
        dtab = check_defect_table(defect, f"{source}: [defect]")
        test_bearing = rig.test_bearing()
        name = dtab.get("bearing") or (test_bearing.name if test_bearing else None)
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
        f_ext += rows.T @ (s.prescribed_load if p.loading == "displacement" else -s.prescribed_load)
    if p.loading == "displacement":
        net_axial = sum(float(s.prescribed_load[2]) for s in tests)
        carries_axial = any(s.bearing.spec.contact_angle_deg > 0 for s in active)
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

    site_rows = {id(s): _rows(beam, n, s.z_m) for s in sites}
    reg = None
    if not any(s.bearing.spec.contact_angle_deg > 0 for s in active):
        # nothing in the residual holds the shaft axially (the balanced test-bearing loads do):
        # pin the mean axial position so the static problem is regular; the pin carries no load
        reg = np.zeros(n)
        reg[2:nb:6] = 1.0 / math.sqrt(beam.n_nodes)      # unit vector of the mean z

    # static equilibrium: first without friction (loads), then with the friction torques
    u0 = static_solve(K, f_ext, active, site_rows, reg, source)
    for s in sites:
        mu = p.friction_coefficient if p.friction_coefficient is not None else FRICTION_MU[
            (s.bearing.spec.kind, min(s.bearing.rows, 2))]
        if s in prescribed:
            load = float(np.linalg.norm(s.prescribed_load))
        else:
            load = float(np.linalg.norm(shaft_force(s, site_rows[id(s)] @ u0)[:3]))
        bore = s.bearing.spec.pitch_diameter_m - s.bearing.spec.element_diameter_m
        s.friction_nm = 0.5 * mu * load * bore
        f_ext -= s.friction_nm * _rows(beam, n, s.z_m, fields=(RZ,))[0]
    u0 = static_solve(K, f_ext, active, site_rows, reg, source, u_init=u0)
    for s in prescribed:
        s.housing = solve_housing(s, site_rows[id(s)] @ u0, source)
    for s in sites:
        ub = site_rows[id(s)] @ u0
        s.static_u = ub
        s.static_force = np.append(shaft_force(s, ub)[:3], 0.0)
        s.tangent = s.bearing.stiffness(s.sign * (ub - s.housing), 0.0, s.phase_t0)
    # the cage phase in the kernel is relative to the total rotation Ω t + θz(t)
    for s in sites:
        th_static = float(_rows(beam, n, s.z_m, fields=(RZ,))[0] @ u0)
        s.phase = s.phase_t0 - s.bearing.cage_order * th_static
    if dsite is not None:
        ring = dtab.get("ring", "inner")
        angle = dtab.get("angle_deg")
        if angle is None:
            angle = loaded_zone_deg(dsite)
            if angle is None:
                raise PhysicsConfigError(f"{source}: [defect].angle_deg is needed: bearing "
                                         f"'{dsite.name}' carries no load at equilibrium")
        profile = defect_profile if defect_profile is not None else dtab.get("profile",
                                                                             "rectangular")
        table = (p.defect_table_u_m, p.defect_table_depth_m) if p.defect_table_u_m else None
        if ring not in ("inner", "outer"):
            raise PhysicsConfigError(f"{source}: [defect].ring must be inner or outer, "
                                     f"got {ring!r}")
        radius = dsite.bearing.rolling_radius(ring) if p.defect_envelope else None
        dsite.defect = Defect.build(ring, float(angle), dtab["width_m"], dtab.get("depth_m", 0.0),
                                    profile, p.defect_edge_m, table,
                                    where=f"{source}: [defect]", element_radius_m=radius)
        dsite.bearing.defect_args(dsite.defect)      # validates the width on that raceway

    # linearised model: tangent bearing stiffness at u0 (with support_model = "linear" this is
    # the support bearings' whole model); viscous damping of the support bearings
    K_lin = K.copy()
    for s in sites:
        R = site_rows[id(s)]
        K_lin += R.T @ s.tangent @ R
        if s.role == "support" and p.support_damping_ns_m > 0:
            C += p.support_damping_ns_m * R[:2].T @ R[:2]
    if reg is not None and not any(s.bearing.spec.contact_angle_deg > 0 for s in sites):
        raise PhysicsConfigError(f"{source}: no bearing holds the shaft axially (all contact "
                                 "angles are 0): give a bearing a contact angle")
    lam, Phi = linalg.eigh(K_lin, M)
    if lam[0] <= 1e-12 * lam[-1]:
        raise PhysicsConfigError(f"{source}: the model has a free rigid-body motion at "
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
    return PhysicsModel(p, rig, beam, sites, omega_ref, n, M, K, C, G, u0, omega, Phi, C_total,
                        float(enc_z), kp, ki, source)


def _check_z(z: float, beam: Beam, where: str) -> None:
    if not 0.0 <= z <= beam.length_m:
        raise PhysicsConfigError(f"{where} = {z:g} m is outside the shaft [0, {beam.length_m:g}] m")


def _rows(beam: Beam, n: int, z: float, fields: tuple[int, ...] = (0, 1, 2)) -> np.ndarray:
    r = np.zeros((len(fields), n))
    r[:, :beam.n_dof] = beam.interpolation(z)[list(fields)]
    return r

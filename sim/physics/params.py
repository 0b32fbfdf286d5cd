"""The ``[physics]`` and ``[defect]`` keys of a scenario for the beam model (``[motion] model =
"beam"``), with defaults and validation. Every error names the table and the key.
``docs/reference/scenario-file.md`` is the reference for operators."""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields
from typing import Any

from orbitrig.sim.errors import PhysicsConfigError

LOADINGS = ("displacement", "force")
DAMPINGS = ("modal", "rayleigh")
DRIVES = ("controller", "imposed")
ORBIT_REFERENCES = ("equilibrium", "housing")
INTEGRATORS = ("etd4", "dopri5")
SUPPORT_MODELS = ("hertz", "linear")


@dataclass(frozen=True)
class DiskSpec:
    """A rigid disk on the shaft (``[[physics.disk]]``)."""

    z_m: float
    mass_kg: float
    polar_kg_m2: float
    diametral_kg_m2: float


@dataclass(frozen=True)
class PhysicsParams:
    """Physics parameters of the model (SI; ``*_deg`` in degrees). Defaults are the paper's
    values where it gives them (section 2.5, Table 1) and documented assumptions otherwise."""

    # shaft (paper section 2.5)
    n_nodes: int = 10
    shaft_length_m: float = 0.76
    shaft_diameter_m: float = 0.08
    diameters_m: tuple[float, ...] = ()          # per element, for a stepped shaft
    youngs_modulus_pa: float = 210e9
    poisson_ratio: float = 0.3
    density_kg_m3: float = 7850.0
    disks: tuple[DiskSpec, ...] = ()
    # loads (paper section 2.5): per test bearing; direction of the radial load on the shaft
    radial_load_n: float = 8800.0
    axial_load_n: float = 4000.0
    radial_load_deg: float = 90.0
    loading: str = "displacement"
    gravity_m_s2: float = 9.81
    gravity_deg: float = 270.0
    # bearings
    groove_conformity: float = 0.52
    k_b: dict = field(default_factory=dict)      # bearing name -> k_b (N/m^α)
    friction_coefficient: float | None = None    # SKF μ; None = per kind
    cage_phase_deg: float = 0.0
    support_model: str = "hertz"                 # or "linear": tangent stiffness at u0
    support_damping_ns_m: float = 0.0            # viscous, per support bearing, x and y
    # defect shape details (the [defect] table holds bearing, ring, angle, width, depth, profile)
    defect_edge_m: float | None = None
    defect_envelope: bool = False
    defect_table_u_m: tuple[float, ...] = ()
    defect_table_depth_m: tuple[float, ...] = ()
    # damping
    damping: str = "modal"
    damping_ratio: float = 0.02
    rayleigh_alpha: float = 0.0
    rayleigh_beta: float = 0.0
    # drive
    drive: str = "controller"
    drive_position_m: float = 0.0
    motor_inertia_kg_m2: float = 0.01
    coupling_stiffness_nm_rad: float = 5.0e3
    coupling_damping_nms_rad: float = 0.5
    speed_loop_bandwidth_hz: float = 10.0
    # output and integration
    encoder_position_m: float | None = None
    orbit_reference: str = "equilibrium"
    output_rate_hz: float = 20e3
    mode_cutoff_hz: float | None = None          # None: every mode (the full FE model)
    integrator: str = "etd4"
    step_s: float = 5e-5
    rtol: float = 1e-5
    atol_m: float = 1e-10

    @classmethod
    def from_table(cls, table: dict | None, where: str = "[physics]") -> PhysicsParams:
        """Validate a ``[physics]`` table (plain dict from TOML); unknown keys are errors."""
        table = dict(table or {})
        known = {f.name: f for f in fields(cls)}
        vals: dict[str, Any] = {}
        for key, val in table.items():
            if key == "disk":
                key = "disks"
            if key not in known:
                names = sorted(k if k != "disks" else "disk" for k in known)
                raise PhysicsConfigError(f"{where}: unknown key '{key}' (known keys: "
                                         f"{', '.join(names)})")
            vals[key] = _convert(key, val, where)
        p = cls(**vals)
        p.check(where)
        return p

    def check(self, where: str = "[physics]") -> None:
        """Range checks; raises PhysicsConfigError naming the key."""
        def need(ok: bool, key: str, what: str) -> None:
            if not ok:
                raise PhysicsConfigError(f"{where}.{key} {what}, got {getattr(self, key)!r}")
        need(self.n_nodes >= 3, "n_nodes", "must be >= 3")
        need(self.shaft_length_m > 0, "shaft_length_m", "must be > 0")
        need(self.shaft_diameter_m > 0, "shaft_diameter_m", "must be > 0")
        need(not self.diameters_m or (len(self.diameters_m) == self.n_nodes - 1
                                      and min(self.diameters_m) > 0),
             "diameters_m", f"must hold n_nodes - 1 = {self.n_nodes - 1} positive diameters")
        need(self.youngs_modulus_pa > 0, "youngs_modulus_pa", "must be > 0")
        need(-1 < self.poisson_ratio < 0.5, "poisson_ratio", "must be in (-1, 0.5)")
        need(self.density_kg_m3 > 0, "density_kg_m3", "must be > 0")
        need(self.radial_load_n >= 0, "radial_load_n", "must be >= 0")
        need(self.axial_load_n >= 0, "axial_load_n", "must be >= 0")
        need(self.loading in LOADINGS, "loading", f"must be one of {', '.join(LOADINGS)}")
        need(self.gravity_m_s2 >= 0, "gravity_m_s2", "must be >= 0")
        need(self.groove_conformity > 0.5, "groove_conformity", "must be > 0.5")
        for name, kb in self.k_b.items():
            if not (isinstance(kb, (int, float)) and not isinstance(kb, bool) and kb > 0):
                raise PhysicsConfigError(f"{where}.k_b.{name} must be a number > 0, got {kb!r}")
        need(self.friction_coefficient is None or 0 <= self.friction_coefficient < 0.1,
             "friction_coefficient", "must be in [0, 0.1)")
        need(self.support_model in SUPPORT_MODELS, "support_model",
             f"must be one of {', '.join(SUPPORT_MODELS)}")
        need(self.support_damping_ns_m >= 0, "support_damping_ns_m", "must be >= 0")
        need(self.damping in DAMPINGS, "damping", f"must be one of {', '.join(DAMPINGS)}")
        need(0 <= self.damping_ratio < 1, "damping_ratio", "must be in [0, 1)")
        need(self.rayleigh_alpha >= 0, "rayleigh_alpha", "must be >= 0")
        need(self.rayleigh_beta >= 0, "rayleigh_beta", "must be >= 0")
        need(self.drive in DRIVES, "drive", f"must be one of {', '.join(DRIVES)}")
        need(self.motor_inertia_kg_m2 > 0, "motor_inertia_kg_m2", "must be > 0")
        need(self.coupling_stiffness_nm_rad > 0, "coupling_stiffness_nm_rad", "must be > 0")
        need(self.coupling_damping_nms_rad >= 0, "coupling_damping_nms_rad", "must be >= 0")
        need(self.speed_loop_bandwidth_hz > 0, "speed_loop_bandwidth_hz", "must be > 0")
        need(self.orbit_reference in ORBIT_REFERENCES, "orbit_reference",
             f"must be one of {', '.join(ORBIT_REFERENCES)}")
        need(self.output_rate_hz > 0, "output_rate_hz", "must be > 0")
        need(self.mode_cutoff_hz is None or self.mode_cutoff_hz > 0, "mode_cutoff_hz",
             "must be > 0")
        need(self.integrator in INTEGRATORS, "integrator",
             f"must be one of {', '.join(INTEGRATORS)}")
        need(0 < self.step_s <= 1e-3, "step_s", "must be in (0, 1e-3] s")
        need(0 < self.rtol < 1, "rtol", "must be in (0, 1)")
        need(self.atol_m > 0, "atol_m", "must be > 0")
        for i, d in enumerate(self.disks):
            if not (d.mass_kg >= 0 and d.polar_kg_m2 >= 0 and d.diametral_kg_m2 >= 0):
                raise PhysicsConfigError(f"{where}: [[physics.disk]] #{i + 1} needs mass and "
                                         "inertias >= 0")
        need(self.defect_edge_m is None or self.defect_edge_m > 0, "defect_edge_m", "must be > 0")
        need(len(self.defect_table_u_m) == len(self.defect_table_depth_m), "defect_table_depth_m",
             "must have as many values as defect_table_u_m")
        for key in ("radial_load_deg", "gravity_deg", "cage_phase_deg", "drive_position_m"):
            need(math.isfinite(getattr(self, key)), key, "must be finite")


_FLOAT = ("a number",)


def _is_num(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _convert(key: str, val: Any, where: str) -> Any:
    ann = {f.name: f.type for f in fields(PhysicsParams)}[key]
    loc = f"{where}.{key}"
    if key == "disks":
        items = val if isinstance(val, list) else [val]
        out = []
        for i, d in enumerate(items):
            if not isinstance(d, dict):
                raise PhysicsConfigError(f"{loc}: expected [[physics.disk]] tables")
            req = ("z_m", "mass_kg", "polar_kg_m2", "diametral_kg_m2")
            for k in d:
                if k not in req:
                    raise PhysicsConfigError(f"{where}: [[physics.disk]] #{i + 1}: unknown key "
                                             f"'{k}' (known keys: {', '.join(req)})")
            for k in req:
                if k not in d or not _is_num(d[k]):
                    raise PhysicsConfigError(f"{where}: [[physics.disk]] #{i + 1}.{k} must be "
                                             "a number")
            out.append(DiskSpec(*(float(d[k]) for k in req)))
        return tuple(out)
    if key == "k_b":
        if not isinstance(val, dict):
            raise PhysicsConfigError(f"{loc}: expected a table of bearing name = k_b (N/m^alpha)")
        return dict(val)
    if key in ("diameters_m", "defect_table_u_m", "defect_table_depth_m"):
        if not isinstance(val, list) or not all(_is_num(x) for x in val):
            raise PhysicsConfigError(f"{loc}: expected an array of numbers (m)")
        return tuple(float(x) for x in val)
    if ann == "bool":
        if not isinstance(val, bool):
            raise PhysicsConfigError(f"{loc}: expected true or false, got {val!r}")
        return val
    if ann == "int":
        if not (isinstance(val, int) and not isinstance(val, bool)):
            raise PhysicsConfigError(f"{loc}: expected an integer, got {val!r}")
        return val
    if ann == "str":
        if not isinstance(val, str):
            raise PhysicsConfigError(f"{loc}: expected a string, got {val!r}")
        return val
    if not _is_num(val):
        raise PhysicsConfigError(f"{loc}: expected a number, got {val!r}")
    return float(val)


DEFECT_KEYS = {
    "bearing": "name of the [[bearing]] with the defect (default: the rig's test bearing)",
    "ring": "inner|outer (default inner)",
    "angle_deg": "centre of the defect on its ring, sensors' frame (default: loaded zone)",
    "width_m": "width 2a along the raceway (m)",
    "depth_m": "depth (m)",
    "profile": "rectangular|smooth_entry|smooth_exit|table (default rectangular; table: "
               "[physics] defect_table_u_m and defect_table_depth_m)",
}


def check_defect_table(table: dict, where: str = "[defect]") -> dict:
    """Validate a ``[defect]`` table for the beam model; returns the cleaned values."""
    out: dict[str, Any] = {}
    for key, val in table.items():
        if key not in DEFECT_KEYS:
            raise PhysicsConfigError(f"{where}: unknown key '{key}' for the beam model (known "
                                     f"keys: {', '.join(DEFECT_KEYS)})")
        if key in ("bearing", "ring", "profile"):
            if not isinstance(val, str):
                raise PhysicsConfigError(f"{where}.{key}: expected a string, got {val!r}")
        elif not _is_num(val):
            raise PhysicsConfigError(f"{where}.{key}: expected a number, got {val!r}")
        else:
            val = float(val)
        out[key] = val
    for key in ("width_m", "depth_m"):
        if key not in out and not (key == "depth_m" and out.get("profile") == "table"):
            raise PhysicsConfigError(f"{where}: missing required key '{key}'")
    return out

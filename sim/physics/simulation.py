"""Running the physics model: :func:`simulate` over a whole duration (the motion at the encoder
plane, optionally every node's state and the bearings' element loads), and
:class:`PhysicsMotionSource`, the chunked motion source the emulator streams from.

Both integrate from the static equilibrium with the integrator of ``[physics].integrator``; the
outputs are on the uniform grid k / output_rate_hz.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from orbitrig.common import progress as progress_bar
from orbitrig.fpga.rig import Rig
from orbitrig.sim.errors import PhysicsConfigError
from orbitrig.sim.motion import Motion
from orbitrig.sim.physics.beam import RZ
from orbitrig.sim.physics.integrators import make_stepper
from orbitrig.sim.physics.kernels import loads_series
from orbitrig.sim.physics.model import PhysicsModel, build_model
from orbitrig.sim.physics.reduction import reduce


@dataclass
class PhysicsMotion(Motion):
    """Motion at the encoder plane plus, when stored, node displacements ``nodes`` (n_t ×
    n_dof, m and rad, absolute: static equilibrium included, torsion relative to Ω t) and
    per-element normal loads ``contact_loads`` (bearing name → n_t × rows × N, N)."""

    nodes: np.ndarray | None = None
    contact_loads: dict[str, np.ndarray] | None = None
    model: PhysicsModel | None = field(default=None, repr=False)

    def displacement_at(self, z_m: float) -> tuple[np.ndarray, np.ndarray]:
        """Radial displacements X, Y (m) of the shaft centre at axial position z (m), from the
        stored node states and the element shape functions, in the same reference as x, y."""
        if self.nodes is None or self.model is None:
            raise PhysicsConfigError("displacement_at needs simulate(..., store_nodes=True)")
        r = self.model.rows_at(z_m)[:2]
        xy = self.nodes @ r.T
        if self.model.params.orbit_reference == "equilibrium":
            xy = xy - r @ self.model.u0
        return xy[:, 0], xy[:, 1]


def _motion_meta(model: PhysicsModel) -> dict[str, Any]:
    d = model.defect_site
    meta: dict[str, Any] = {"model": "beam", "speed_rpm": model.speed_rad_s * 30 / math.pi,
                            "fault_order": model.fault_order, "cage_order": model.cage_order,
                            "encoder_position_m": model.encoder_z,
                            "orbit_reference": model.params.orbit_reference}
    if d is not None and d.defect is not None:
        meta["defect"] = {"bearing": d.name, "ring": d.defect.ring,
                          "angle_deg": math.degrees(d.defect.angle_rad),
                          "width_m": d.defect.width_m, "depth_m": d.defect.depth_m,
                          "profile": d.defect.profile}
    return meta


def _to_motion(model: PhysicsModel, k0: int, out: np.ndarray, dt: float
               ) -> tuple[np.ndarray, ...]:
    """Encoder-plane samples from output columns [x, y, θz, ẋ, ẏ, θ̇z] (relative to u0, Ω t)."""
    enc = model.encoder_rows()
    static = enc @ model.u0
    t = (k0 + np.arange(out.shape[0])) * dt
    x, y = out[:, 0], out[:, 1]
    if model.params.orbit_reference == "housing":
        x, y = x + static[0], y + static[1]
    theta = model.speed_rad_s * t + out[:, 2]
    omega = model.speed_rad_s + out[:, 5]
    return t, theta, x, y, omega, out[:, 3].copy(), out[:, 4].copy()


def simulate(model: PhysicsModel, duration_s: float, *, output_rate_hz: float | None = None,
             store_nodes: bool = False, store_contacts: bool = False, progress: bool = False,
             n_modes: int | None = None, chunk_s: float = 0.05) -> PhysicsMotion:
    """Simulate the model for ``duration_s`` (s) from its static equilibrium.

    Returns the motion at the encoder plane on a uniform grid (``output_rate_hz``, default
    [physics].output_rate_hz): t (s), theta = Ω t + torsion (rad, 0 at t = 0), x, y (m, the
    shaft centre in the sensors' frame, relative to the static equilibrium unless
    orbit_reference = "housing"), omega (rad/s); optionally every node's state and the
    elements' loads. ``n_modes`` overrides the modal truncation (``model.Phi.shape[1]`` keeps
    all: the full model). A rich progress bar shows on long runs when ``progress``."""
    if not duration_s > 0:
        raise PhysicsConfigError(f"duration_s must be > 0, got {duration_s}")
    rate = model.params.output_rate_hz if output_rate_hz is None else float(output_rate_hz)
    if not rate > 0:
        raise PhysicsConfigError(f"output_rate_hz must be > 0, got {rate}")
    red = reduce(model, n_modes)
    enc = model.encoder_rows()
    blocks = [enc]
    if store_contacts:
        blocks.append(np.vstack([model.rows_at(s.z_m)[[0, 1, 2, RZ]]
                                 for s in model.contact_sites]))
    if store_nodes:
        blocks.append(np.eye(model.n_dof))
    Rq = np.vstack(blocks)
    stepper = make_stepper(model, red, Rq, enc, rate)
    k_end = int(math.ceil(duration_s * rate - 1e-9))
    chunk = max(1, int(round(chunk_s * rate)))
    out = np.empty((k_end + 1, Rq.shape[0] + enc.shape[0]))
    k = 0
    with progress_bar("simulating", duration_s, "s", enabled=progress) as bar:
        while k <= k_end:
            k_last = min(k + chunk - 1, k_end)
            out[k:k_last + 1] = stepper.run_to(k_last)
            k = k_last + 1
            bar.update(k_last / rate)
    nq = Rq.shape[0]
    t, theta, x, y, omega, vx, vy = _to_motion(
        model, 0, out[:, [0, 1, 2, nq, nq + 1, nq + 2]], 1.0 / rate)
    meta = _motion_meta(model)
    meta.update(steps=stepper.steps, rejected=stepper.rejected, n_modes=red.m,
                output_rate_hz=rate, vx=vx, vy=vy)
    col = 3
    loads = None
    if store_contacts:
        cs = model.contact_sites
        ub = out[:, col:col + 4 * len(cs)] + np.concatenate(
            [model.rows_at(s.z_m)[[0, 1, 2, RZ]] @ model.u0 for s in cs])
        col += 4 * len(cs)
        loads = _contact_series(model, t, ub)
    nodes = None
    if store_nodes:
        nodes = out[:, col:col + model.n_dof] + model.u0
    return PhysicsMotion(t, theta, x, y, omega, meta, nodes, loads, model)


def _contact_series(model: PhysicsModel, t: np.ndarray, ub: np.ndarray
                    ) -> dict[str, np.ndarray]:
    loads = {}
    for i, s in enumerate(model.contact_sites):
        g, tc, ts = s.bearing.defect_args(s.defect)
        n_el, n_rows, cphi, sphi, k_b, alpha, clr, ftf = s.bearing.kernel_args()
        arr = np.zeros((t.size, n_rows * n_el))
        loads_series(t, np.ascontiguousarray(ub[:, 4 * i:4 * i + 4]), s.sign, s.housing,
                     model.speed_rad_s, n_el, n_rows, cphi, sphi, k_b, alpha, clr, ftf, s.phase, g,
                     tc, ts, arr)
        loads[s.name] = arr.reshape(t.size, n_rows, n_el)
    return loads




class PhysicsMotionSource:
    """The model as a :class:`orbitrig.sim.motion.MotionSource`: the integrator state is
    carried from chunk to chunk, so a long recording streams with bounded memory.

    ``advance(t_end)`` returns the samples from the previous chunk's last one (shared) to the
    first sample at or after ``t_end``, on the grid k·``dt``; ``meta`` carries the velocities
    ``vx``, ``vy`` (m/s) of the same samples and ``k0``, the index of the first one."""

    def __init__(self, model: PhysicsModel, output_rate_hz: float | None = None,
                 n_modes: int | None = None) -> None:
        self.model = model
        self.rate = model.params.output_rate_hz if output_rate_hz is None else float(output_rate_hz)
        if not self.rate > 0:
            raise PhysicsConfigError(f"output_rate_hz must be > 0, got {self.rate}")
        self.dt = 1.0 / self.rate
        red = reduce(model, n_modes)
        enc = model.encoder_rows()
        self._stepper = make_stepper(model, red, enc, enc, self.rate)
        self._last: np.ndarray | None = None
        self.fault_order = model.fault_order
        self.cage_order = model.cage_order
        self.meta = _motion_meta(model)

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
        t, theta, x, y, omega, vx, vy = _to_motion(self.model, k0, new, 1.0 / self.rate)
        return Motion(t, theta, x, y, omega, dict(self.meta, vx=vx, vy=vy, k0=k0))


def motion_source(rig: Rig, defect: dict[str, Any] | None = None,
                  physics: dict[str, Any] | None = None, *,
                  speed_rpm: float | None = None,
                  speed_profile: tuple[tuple[float, ...], tuple[float, ...]] | None = None,
                  duration_s: float | None = None, seed: int | None = None,
                  source: str | None = None) -> PhysicsMotionSource:
    """Build the physics model and return its chunked motion source; the scenario parser calls
    this for ``[motion] model = "beam"`` with the raw ``[defect]`` and ``[physics]`` tables.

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
    return PhysicsMotionSource(build_model(rig, rpm, defect, physics, src))

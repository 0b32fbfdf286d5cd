"""Finite-element model of a rotating shaft: 6-dof Timoshenko beam elements, rigid disks,
linear supports, damping.

Node dofs, in this order: ``x, y, z, θx, θy, θz`` (m, m, m, rad, rad, rad); the shaft axis is z
(paper, section 2.1 and Fig. 1). A small rotation θy turns the axis towards +x (dx/dz = θy in the
slender limit) and θx turns it towards −y (dy/dz = −θx).

Each element couples axial extension (linear shape functions), torsion (linear) and bending in
the xz and yz planes with shear deformation and rotary inertia. Bending uses the Timoshenko
"interdependent interpolation" shape functions (Friedman & Kosmatka, Computers & Structures 47,
1993), which are the exact static solutions of the Timoshenko beam, so the element is free of
shear locking and reproduces Euler–Bernoulli in the slender limit. The element matrices are
integrated with 5-point Gauss–Legendre quadrature, exact for these polynomial integrands.

Gyroscopic matrix ``G`` (per unit spin speed, kg·m²): with the spin Ω about +z the equations of
motion are ``M ü + (C + Ω G) u̇ + K u = f``; for a disk of polar inertia Ip the θx row reads
``Id θ̈x + Ip Ω θ̇y`` and the θy row ``Id θ̈y − Ip Ω θ̇x`` (Lagrange's equations for small tilts).

Shear coefficient of a circular (possibly hollow) section: Cowper, J. Appl. Mech. 33 (1966),
κ = 6(1+ν)(1+m²)² / ((7+6ν)(1+m²)² + (20+12ν)m²), m = inner/outer radius.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy import linalg

from orbitrig.sim.errors import PhysicsConfigError

DOF_PER_NODE = 6
X, Y, Z, RX, RY, RZ = range(6)

_GAUSS_XI, _GAUSS_W = np.polynomial.legendre.leggauss(5)
_GAUSS_XI = 0.5 * (_GAUSS_XI + 1.0)   # on [0, 1]
_GAUSS_W = 0.5 * _GAUSS_W


@dataclass(frozen=True)
class Material:
    """Isotropic elastic material: Young's modulus E (Pa), Poisson ratio ν, density ρ (kg/m³)."""

    E: float = 210e9
    nu: float = 0.3
    rho: float = 7850.0

    @property
    def G(self) -> float:
        """Shear modulus E / (2(1+ν)) (Pa)."""
        return self.E / (2.0 * (1.0 + self.nu))


@dataclass(frozen=True)
class Disk:
    """A rigid disk at axial position ``z_m``: mass (kg), polar and diametral inertia (kg·m²)."""

    z_m: float
    mass_kg: float
    polar_kg_m2: float
    diametral_kg_m2: float


@dataclass(frozen=True)
class Section:
    """Circular (hollow when ``inner_m`` > 0) cross-section properties of one element."""

    outer_m: float
    inner_m: float = 0.0

    @property
    def area(self) -> float:
        """Cross-section area (m²)."""
        return math.pi / 4.0 * (self.outer_m ** 2 - self.inner_m ** 2)

    @property
    def inertia(self) -> float:
        """Second moment of area about a diameter (m⁴)."""
        return math.pi / 64.0 * (self.outer_m ** 4 - self.inner_m ** 4)

    @property
    def polar(self) -> float:
        """Polar second moment of area, also the torsion constant of a circle (m⁴)."""
        return 2.0 * self.inertia

    def shear_coefficient(self, nu: float) -> float:
        """Cowper's shear coefficient κ for a circular tube (1966)."""
        m = self.inner_m / self.outer_m
        m2 = (1.0 + m * m) ** 2
        return 6.0 * (1.0 + nu) * m2 / ((7.0 + 6.0 * nu) * m2 + (20.0 + 12.0 * nu) * m * m)


def _bending_shapes(xi: float, L: float, phi: float) -> tuple[np.ndarray, ...]:
    """Timoshenko interdependent shape functions at ξ for (w1, ψ1, w2, ψ2): w, dw/dξ, ψ, dψ/dξ."""
    d = 1.0 + phi
    x2, x3 = xi * xi, xi * xi * xi
    w = np.array([2 * x3 - 3 * x2 - phi * xi + 1 + phi,
                  L * (x3 - (2 + phi / 2) * x2 + (1 + phi / 2) * xi),
                  -2 * x3 + 3 * x2 + phi * xi,
                  L * (x3 - (1 - phi / 2) * x2 - (phi / 2) * xi)]) / d
    dw = np.array([6 * x2 - 6 * xi - phi,
                   L * (3 * x2 - (4 + phi) * xi + (1 + phi / 2)),
                   -6 * x2 + 6 * xi + phi,
                   L * (3 * x2 - (2 - phi) * xi - phi / 2)]) / d
    psi = np.array([6 * (x2 - xi) / L, 3 * x2 - (4 + phi) * xi + 1 + phi,
                    -6 * (x2 - xi) / L, 3 * x2 - (2 - phi) * xi]) / d
    dpsi = np.array([6 * (2 * xi - 1) / L, 6 * xi - (4 + phi),
                     -6 * (2 * xi - 1) / L, 6 * xi - (2 - phi)]) / d
    return w, dw, psi, dpsi


# Element dof indices (0..11) of the two bending planes: (w1, ψ1, w2, ψ2).
_XZ = np.array([X, RY, 6 + X, 6 + RY])          # x and ψ = θy
_YZ = np.array([Y, RX, 6 + Y, 6 + RX])          # y and ψ = −θx
_YZ_SIGN = np.array([1.0, -1.0, 1.0, -1.0])


def element_fields(xi: float, L: float, phi: float) -> tuple[np.ndarray, np.ndarray]:
    """Rows mapping the 12 element dofs to the 6 fields (x, y, z, θx, θy, θz) at ξ and to their
    z-derivatives: two (6, 12) arrays."""
    w, dw, psi, dpsi = _bending_shapes(xi, L, phi)
    N = np.zeros((6, 12))
    dN = np.zeros((6, 12))
    N[X, _XZ] = w
    N[RY, _XZ] = psi
    N[Y, _YZ] = w * _YZ_SIGN
    N[RX, _YZ] = -psi * _YZ_SIGN
    dN[X, _XZ] = dw / L
    dN[RY, _XZ] = dpsi / L
    dN[Y, _YZ] = dw / L * _YZ_SIGN
    dN[RX, _YZ] = -dpsi / L * _YZ_SIGN
    for f in (Z, RZ):
        N[f, f], N[f, 6 + f] = 1.0 - xi, xi
        dN[f, f], dN[f, 6 + f] = -1.0 / L, 1.0 / L
    return N, dN


def element_matrices(L: float, sec: Section, mat: Material) -> tuple[np.ndarray, ...]:
    """Mass, stiffness and gyroscopic (per unit spin) matrices (12×12) of one element."""
    A, I, J = sec.area, sec.inertia, sec.polar
    kGA = sec.shear_coefficient(mat.nu) * mat.G * A
    phi = 12.0 * mat.E * I / (kGA * L * L)
    M = np.zeros((12, 12))
    K = np.zeros((12, 12))
    G = np.zeros((12, 12))
    mass_w = np.array([mat.rho * A] * 3 + [mat.rho * I] * 2 + [mat.rho * J])
    for xi, wg in zip(_GAUSS_XI, _GAUSS_W):
        N, dN = element_fields(xi, L, phi)
        gxz = dN[X] - N[RY]            # shear strains
        gyz = dN[Y] + N[RX]
        M += wg * L * (N.T * mass_w) @ N
        K += wg * L * (mat.E * A * np.outer(dN[Z], dN[Z]) + mat.G * J * np.outer(dN[RZ], dN[RZ])
                       + mat.E * I * (np.outer(dN[RX], dN[RX]) + np.outer(dN[RY], dN[RY]))
                       + kGA * (np.outer(gxz, gxz) + np.outer(gyz, gyz)))
        G += wg * L * mat.rho * J * (np.outer(N[RX], N[RY]) - np.outer(N[RY], N[RX]))
    return M, K, G


@dataclass(frozen=True)
class Modes:
    """Undamped modes: frequencies (Hz, ascending), mass-normalised shapes (n_dof × n) and the
    dominant kind of each mode ("bending", "axial" or "torsion", by strain-energy share)."""

    freq_hz: np.ndarray
    shapes: np.ndarray
    kinds: tuple[str, ...]


@dataclass
class Beam:
    """A shaft discretised into ``len(node_z) - 1`` Timoshenko elements (SI units).

    ``node_z`` (m, increasing), one :class:`Section` per element, a :class:`Material`, and rigid
    disks. Global dof of node i, field f: ``6 i + f``."""

    node_z: np.ndarray
    sections: tuple[Section, ...]
    material: Material = Material()
    disks: list[Disk] = field(default_factory=list)

    def __post_init__(self) -> None:
        self.node_z = np.asarray(self.node_z, dtype=float)
        if self.node_z.ndim != 1 or self.node_z.size < 2:
            raise PhysicsConfigError("beam: need at least 2 nodes (n_nodes >= 2)")
        if np.any(np.diff(self.node_z) <= 0):
            raise PhysicsConfigError("beam: node positions must increase strictly")
        if len(self.sections) != self.node_z.size - 1:
            raise PhysicsConfigError("beam: need one section per element (n_nodes - 1)")
        for s in self.sections:
            if not (s.outer_m > 0 and 0 <= s.inner_m < s.outer_m):
                raise PhysicsConfigError(f"beam: bad section diameters {s.outer_m}, {s.inner_m} "
                                         "(need 0 <= inner < outer)")
        m = self.material
        if not (m.E > 0 and m.rho > 0 and -1 < m.nu < 0.5):
            raise PhysicsConfigError(f"beam: bad material E={m.E}, nu={m.nu}, rho={m.rho}")
        self._cache: dict[str, np.ndarray] = {}

    # -- construction ------------------------------------------------------------------
    @classmethod
    def uniform(cls, length_m: float = 0.76, diameter_m: float = 0.08, n_nodes: int = 10,
                E: float = 210e9, nu: float = 0.3, rho: float = 7850.0,
                inner_diameter_m: float = 0.0) -> Beam:
        """A uniform shaft of ``n_nodes`` equally spaced nodes (defaults: the paper's shaft)."""
        if not length_m > 0:
            raise PhysicsConfigError(f"beam: length_m must be > 0, got {length_m}")
        if int(n_nodes) != n_nodes or n_nodes < 2:
            raise PhysicsConfigError(f"beam: n_nodes must be an integer >= 2, got {n_nodes}")
        z = np.linspace(0.0, length_m, int(n_nodes))
        sec = Section(diameter_m, inner_diameter_m)
        return cls(z, tuple([sec] * (int(n_nodes) - 1)), Material(E, nu, rho))

    @classmethod
    def stepped(cls, node_z: np.ndarray, diameters_m: list[float], material: Material = Material(),
                inner_diameters_m: list[float] | None = None) -> Beam:
        """A stepped shaft: node positions (m) and one outer (and inner) diameter per element."""
        inner = inner_diameters_m or [0.0] * len(diameters_m)
        return cls(np.asarray(node_z, float),
                   tuple(Section(o, i) for o, i in zip(diameters_m, inner)), material)

    def add_disk(self, disk: Disk) -> None:
        """Attach a rigid disk (assembled through the shape functions, so any z on the shaft)."""
        self._element_at(disk.z_m)
        self.disks.append(disk)
        self._cache.clear()

    # -- sizes -------------------------------------------------------------------------
    @property
    def n_nodes(self) -> int:
        """Number of nodes P."""
        return int(self.node_z.size)

    @property
    def n_dof(self) -> int:
        """6 P."""
        return DOF_PER_NODE * self.n_nodes

    @property
    def length_m(self) -> float:
        """Shaft length (m)."""
        return float(self.node_z[-1] - self.node_z[0])

    @property
    def mass_kg(self) -> float:
        """Shaft mass without disks (kg)."""
        return float(sum(s.area * L for s, L in zip(self.sections, np.diff(self.node_z)))
                     * self.material.rho)

    # -- global matrices ---------------------------------------------------------------
    def _assemble(self) -> None:
        n = self.n_dof
        M, K, G = np.zeros((n, n)), np.zeros((n, n)), np.zeros((n, n))
        for e, (L, sec) in enumerate(zip(np.diff(self.node_z), self.sections)):
            me, ke, ge = element_matrices(float(L), sec, self.material)
            sl = slice(6 * e, 6 * e + 12)
            M[sl, sl] += me
            K[sl, sl] += ke
            G[sl, sl] += ge
        for d in self.disks:
            Nz = self.interpolation(d.z_m)
            md = np.diag([d.mass_kg] * 3 + [d.diametral_kg_m2] * 2 + [d.polar_kg_m2])
            gd = np.zeros((6, 6))
            gd[RX, RY], gd[RY, RX] = d.polar_kg_m2, -d.polar_kg_m2
            M += Nz.T @ md @ Nz
            G += Nz.T @ gd @ Nz
        self._cache.update(M=0.5 * (M + M.T), K=0.5 * (K + K.T), G=0.5 * (G - G.T))

    def mass_matrix(self) -> np.ndarray:
        """Consistent mass matrix with rotary inertia (kg, kg·m), n_dof × n_dof."""
        if "M" not in self._cache:
            self._assemble()
        return self._cache["M"].copy()

    def stiffness_matrix(self) -> np.ndarray:
        """Stiffness matrix (N/m, N, N·m/rad), n_dof × n_dof; free-free (6 rigid-body modes)."""
        if "K" not in self._cache:
            self._assemble()
        return self._cache["K"].copy()

    def gyroscopic_matrix(self) -> np.ndarray:
        """Skew-symmetric gyroscopic matrix per unit spin speed (multiply by Ω in rad/s)."""
        if "G" not in self._cache:
            self._assemble()
        return self._cache["G"].copy()

    def rayleigh_damping(self, alpha: float, beta: float) -> np.ndarray:
        """C = α M + β K (α in 1/s, β in s)."""
        return alpha * self.mass_matrix() + beta * self.stiffness_matrix()

    # -- interpolation -----------------------------------------------------------------
    def _element_at(self, z: float) -> tuple[int, float]:
        z0, z1 = self.node_z[0], self.node_z[-1]
        tol = 1e-12 * (z1 - z0)
        if not z0 - tol <= z <= z1 + tol:
            raise PhysicsConfigError(f"beam: position {z} m is outside the shaft [{z0}, {z1}] m")
        e = int(np.clip(np.searchsorted(self.node_z, z, side="right") - 1, 0, self.n_nodes - 2))
        L = self.node_z[e + 1] - self.node_z[e]
        return e, float(np.clip((z - self.node_z[e]) / L, 0.0, 1.0))

    def interpolation(self, z_m: float) -> np.ndarray:
        """(6, n_dof) matrix giving (x, y, z, θx, θy, θz) at axial position ``z_m`` from the
        nodal dofs, with the element's own shape functions (the point need not be a node)."""
        e, xi = self._element_at(z_m)
        L = float(self.node_z[e + 1] - self.node_z[e])
        sec = self.sections[e]
        phi = 12.0 * self.material.E * sec.inertia / (
            sec.shear_coefficient(self.material.nu) * self.material.G * sec.area * L * L)
        N, _ = element_fields(xi, L, phi)
        out = np.zeros((6, self.n_dof))
        out[:, 6 * e:6 * e + 12] = N
        return out

    def distributed_load(self, accel: tuple[float, float, float]) -> np.ndarray:
        """Consistent nodal loads of a uniform acceleration field on the shaft and disks, e.g.
        gravity ``(0, -9.81, 0)`` m/s² (N, N·m)."""
        a = np.zeros(self.n_dof)
        for i in range(3):
            a[i::6] = accel[i]
        # The consistent load of a body force ρA a is M·(rigid translation field a).
        return self.mass_matrix() @ a

    # -- modal analysis ----------------------------------------------------------------
    def support_stiffness(self, springs: dict[int, float | tuple[float, ...]] | None
                          ) -> np.ndarray:
        """Stiffness of linear springs at nodes: ``{node: k}`` (lateral x and y, N/m) or
        ``{node: (kx, ky, kz, kθx, kθy, kθz)}`` (N/m and N·m/rad)."""
        Ks = np.zeros((self.n_dof, self.n_dof))
        for node, k in (springs or {}).items():
            if not 0 <= int(node) < self.n_nodes:
                raise PhysicsConfigError(f"beam: spring at node {node}, but nodes are "
                                         f"0..{self.n_nodes - 1}")
            value: Any = k          # one number or six
            single = bool(np.isscalar(value))
            ks = ((float(value), float(value), 0.0, 0.0, 0.0, 0.0) if single
                  else tuple(map(float, value)))
            if len(ks) != 6:
                raise PhysicsConfigError(f"beam: spring at node {node} needs 1 or 6 values")
            for f, kv in enumerate(ks):
                Ks[6 * int(node) + f, 6 * int(node) + f] += kv
        return Ks

    def support_damping(self, dampers: dict[int, float | tuple[float, ...]] | None) -> np.ndarray:
        """Damping of linear dampers at nodes, same layout as :meth:`support_stiffness`
        (N·s/m, N·m·s/rad)."""
        return self.support_stiffness(dampers)

    def modes(self, springs: dict[int, float | tuple[float, ...]] | None = None,
              rigid_tol: float = 1e-6) -> Modes:
        """Undamped, non-spinning modes of the shaft on optional linear springs, rigid-body
        modes (ω < ``rigid_tol`` · ω_max) left out."""
        M = self.mass_matrix()
        K = self.stiffness_matrix() + self.support_stiffness(springs)
        lam, vec = linalg.eigh(K, M)
        lam = np.clip(lam, 0.0, None)
        w = np.sqrt(lam)
        keep = w > rigid_tol * w.max()
        w, vec = w[keep], vec[:, keep]
        return Modes(w / (2 * np.pi), vec, tuple(self._kind(vec[:, i]) for i in range(w.size)))

    def _kind(self, shape: np.ndarray) -> str:
        K = self.stiffness_matrix()
        parts = {}
        for kind, fields in (("axial", (Z,)), ("torsion", (RZ,)), ("bending", (X, Y, RX, RY))):
            sel = np.zeros(self.n_dof, bool)
            for f in fields:
                sel[f::6] = True
            v = np.where(sel, shape, 0.0)
            parts[kind] = float(v @ K @ v)
        return max(parts, key=parts.__getitem__)

    def natural_frequencies(self, count: int = 12,
                            springs: dict[int, float | tuple[float, ...]] | None = None
                            ) -> np.ndarray:
        """The ``count`` lowest natural frequencies (Hz), free-free unless ``springs`` are given
        (``{node: k}`` lateral N/m), rigid-body modes left out. Bending modes come in pairs
        (xz and yz planes)."""
        return self.modes(springs).freq_hz[:count].copy()

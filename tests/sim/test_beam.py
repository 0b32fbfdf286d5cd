"""Timoshenko shaft element and assembly against closed-form beam, bar and torsion results."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import linalg

from orbitrig.sim.errors import PhysicsConfigError
from orbitrig.sim.physics.beam import (RX, RY, RZ, Beam, Disk, Material, Section, X, Y, Z,
                                       element_matrices)

E, NU, RHO = 210e9, 0.3, 7850.0
G = E / (2 * (1 + NU))
KAPPA = 6 * (1 + NU) / (7 + 6 * NU)        # Cowper, solid circle


def _props(d: float) -> tuple[float, float]:
    return math.pi * d * d / 4, math.pi * d ** 4 / 64


def _pairs(freqs: np.ndarray, kinds: tuple[str, ...], kind: str, planes: int) -> np.ndarray:
    f = np.array([x for x, k in zip(freqs, kinds) if k == kind])
    return f[::planes]


def test_element_matrices_are_symmetric_mass_positive_definite_gyro_skew():
    M, K, Gm = element_matrices(0.0844, Section(0.08), Material())
    assert np.allclose(M, M.T, rtol=0, atol=1e-15 * np.abs(M).max())
    assert np.allclose(K, K.T, rtol=0, atol=1e-15 * np.abs(K).max())
    assert np.allclose(Gm, -Gm.T, atol=0)
    assert np.linalg.eigvalsh(M).min() > 0
    # element mass: translation rows integrate to ρ A L
    A, _ = _props(0.08)
    for f in (X, Y, Z):
        sel = [f, 6 + f]
        assert M[np.ix_(sel, sel)].sum() == pytest.approx(RHO * A * 0.0844, rel=1e-12)


def test_free_free_stiffness_has_exactly_six_rigid_body_modes():
    beam = Beam.uniform()
    lam = linalg.eigh(beam.stiffness_matrix(), beam.mass_matrix(), eigvals_only=True)
    w = np.sqrt(np.clip(lam, 0, None))
    rigid = w < 1e-6 * w.max()
    assert rigid.sum() == 6
    assert w[6] > 1e3 * max(w[:6].max(), 1e-9)          # a clear gap to the first flexible mode
    assert beam.mass_kg == pytest.approx(30.0, rel=0.01)  # the paper's ≈ 30 kg shaft
    f = beam.natural_frequencies(12)
    assert f.size == 12 and np.all(np.diff(f) >= 0) and f[0] > 100


def test_slender_bending_matches_euler_bernoulli_within_half_percent():
    L, d = 1.0, 0.01                                   # L/d = 100
    A, I = _props(d)
    beam = Beam.uniform(L, d, 41)
    m = beam.modes()
    fe = _pairs(m.freq_hz, m.kinds, "bending", 2)[:4]
    beta_l = np.array([4.7300408, 7.8532046, 10.9956078, 14.1371655])   # free-free roots
    eb = beta_l ** 2 / (2 * math.pi * L * L) * math.sqrt(E * I / (RHO * A))
    assert np.abs(fe / eb - 1).max() < 0.005


def _timoshenko_ss(L: float, d: float, n: int) -> float:
    """Lowest root of the simply supported Timoshenko beam (w = sin kz, ψ = cos kz), Hz."""
    A, I = _props(d)
    k = n * math.pi / L
    kga = KAPPA * G * A
    a = RHO * A * RHO * I
    b = -(kga * k * k * RHO * I + RHO * A * (E * I * k * k + kga))
    c = kga * k * k * E * I * k * k
    w2 = (-b - math.sqrt(b * b - 4 * a * c)) / (2 * a)
    return math.sqrt(w2) / (2 * math.pi)


def test_thick_simply_supported_beam_matches_timoshenko_within_half_percent():
    L, d = 0.3, 0.1                                    # L/d = 3: shear and rotary inertia matter
    A, I = _props(d)
    beam = Beam.uniform(L, d, 41)
    m = beam.modes(springs={0: 1e14, 40: 1e14})
    fe = _pairs(m.freq_hz, m.kinds, "bending", 2)[:4]
    exact = np.array([_timoshenko_ss(L, d, n) for n in range(1, 5)])
    eb = np.array([(n * math.pi / L) ** 2 / (2 * math.pi) * math.sqrt(E * I / (RHO * A))
                   for n in range(1, 5)])
    assert np.abs(fe / exact - 1).max() < 0.005
    assert np.all(eb / exact > 1.10)                    # Euler–Bernoulli would be 11–110 % high


def test_paper_shaft_on_pinned_ends_with_ten_nodes():
    beam = Beam.uniform(length_m=0.76, diameter_m=0.08, n_nodes=10, E=E, nu=NU, rho=RHO)
    f = beam.natural_frequencies(count=12, springs={0: 1e12, 9: 1e12})
    assert f[0] == pytest.approx(f[1], rel=1e-9)        # x and y planes
    assert f[0] == pytest.approx(_timoshenko_ss(0.76, 0.08, 1), rel=0.005)
    assert f[2] == pytest.approx(_timoshenko_ss(0.76, 0.08, 2), rel=0.01)


def test_axial_and_torsion_modes_match_bar_formulas_within_half_percent():
    L, d = 0.76, 0.08
    beam = Beam.uniform(L, d, 41)
    m = beam.modes()
    ax = _pairs(m.freq_hz, m.kinds, "axial", 1)[:3]
    to = _pairs(m.freq_hz, m.kinds, "torsion", 1)[:3]
    n = np.arange(1, 4)
    assert np.abs(ax / (n * math.sqrt(E / RHO) / (2 * L)) - 1).max() < 0.005
    assert np.abs(to / (n * math.sqrt(G / RHO) / (2 * L)) - 1).max() < 0.005


def _static(beam: Beam, springs: dict, loads: dict[int, tuple[int, float]]) -> np.ndarray:
    K = beam.stiffness_matrix() + beam.support_stiffness(springs)
    f = np.zeros(beam.n_dof)
    for node, (field, val) in loads.items():
        f[6 * node + field] += val
    # the axial and torsional rigid modes are unloaded: pin them
    K[Z, Z] += 1e12
    K[RZ, RZ] += 1e12
    return linalg.solve(K, f, assume_a="sym")


def test_static_deflection_simply_supported_central_load_with_shear():
    L, d, P = 0.76, 0.08, 8800.0
    A, I = _props(d)
    beam = Beam.uniform(L, d, 11)
    u = _static(beam, {0: 1e15, 10: 1e15}, {5: (Y, -P)})
    hand = P * L ** 3 / (48 * E * I) + P * L / (4 * KAPPA * G * A)
    assert -u[6 * 5 + Y] == pytest.approx(hand, rel=2e-4)


def test_static_deflection_of_the_overhung_bench_shaft_against_hand_calculation():
    # supports at 1/3 and 2/3 of the shaft, the radial load at both ends (the paper's bench)
    L, d, F = 0.76, 0.08, 8800.0
    A, I = _props(d)
    beam = Beam.uniform(L, d, 10)
    u = _static(beam, {3: 1e15, 6: 1e15}, {0: (Y, -F), 9: (Y, -F)})
    a = L / 3
    span = L / 3
    tip = F * a * a * span / (2 * E * I) + F * a ** 3 / (3 * E * I) + F * a / (KAPPA * G * A)
    rel_tip = -(u[Y] - u[6 * 3 + Y])
    assert rel_tip == pytest.approx(tip, rel=2e-3)
    # between the supports the moment is constant: the beam bends up by F a l²/(8 E I)
    mid = beam.interpolation(L / 2)[Y] @ u - u[6 * 3 + Y]
    assert mid == pytest.approx(F * a * span ** 2 / (8 * E * I), rel=2e-3)


def test_shape_functions_interpolate_the_exact_cantilever_deflection_between_nodes():
    L, d, P = 0.5, 0.05, 1000.0
    A, I = _props(d)
    beam = Beam.uniform(L, d, 4)
    springs = {0: (1e16, 1e16, 1e16, 1e16, 1e16, 1e16)}
    u = _static(beam, springs, {3: (X, P)})
    for z in (0.07, 0.2, 0.31, 0.45):
        exact = P * z * z * (3 * L - z) / (6 * E * I) + P * z / (KAPPA * G * A)
        assert beam.interpolation(z)[X] @ u == pytest.approx(exact, rel=1e-6)
        slope = P * z * (2 * L - z) / (2 * E * I)       # θy is the bending rotation dx/dz
        assert beam.interpolation(z)[RY] @ u == pytest.approx(slope, rel=1e-6)


def test_gyroscopic_matrix_splits_whirl_of_a_disk_as_in_closed_form():
    # a rigid disk on tilting springs kθ (translations held): Id ω² ∓ Ip Ω ω − kθ = 0
    beam = Beam(np.array([0.0, 0.01]), (Section(0.01),), Material(E=1.0, rho=1e-9))  # inert
    Id, Ip, kth, Om = 0.02, 0.035, 4e4, 300.0
    beam.add_disk(Disk(0.0, 5.0, Ip, Id))
    sel = [RX, RY]                                      # the disk's tilts (node 0)
    M = beam.mass_matrix()[np.ix_(sel, sel)]
    K = beam.stiffness_matrix()[np.ix_(sel, sel)] + kth * np.eye(2)
    Gm = beam.gyroscopic_matrix()[np.ix_(sel, sel)]
    assert Gm[0, 1] == pytest.approx(Ip) and Gm[1, 0] == pytest.approx(-Ip)
    A = np.block([[np.zeros((2, 2)), np.eye(2)],
                  [-linalg.solve(M, K), -linalg.solve(M, Om * Gm)]])
    w = np.sort(np.abs(np.linalg.eigvals(A).imag))
    backward = (-Ip * Om + math.sqrt((Ip * Om) ** 2 + 4 * Id * kth)) / (2 * Id)
    forward = (Ip * Om + math.sqrt((Ip * Om) ** 2 + 4 * Id * kth)) / (2 * Id)
    assert w[0] == pytest.approx(backward, rel=1e-6)
    assert w[-1] == pytest.approx(forward, rel=1e-6)


def test_stepped_shaft_and_disk_add_mass():
    z = np.linspace(0, 0.76, 10)
    stepped = Beam.stepped(z, [0.06] + [0.08] * 7 + [0.06])
    assert stepped.mass_kg < Beam.uniform().mass_kg
    b = Beam.uniform()
    m0 = b.mass_matrix()
    b.add_disk(Disk(0.4, 3.0, 0.01, 0.005))
    a = np.zeros(b.n_dof)
    a[Y::6] = 1.0
    assert a @ b.mass_matrix() @ a - a @ m0 @ a == pytest.approx(3.0, rel=1e-12)


def test_bad_inputs_name_the_parameter():
    with pytest.raises(PhysicsConfigError, match="n_nodes"):
        Beam.uniform(n_nodes=1)
    with pytest.raises(PhysicsConfigError, match="outside the shaft"):
        Beam.uniform().interpolation(0.9)
    with pytest.raises(PhysicsConfigError, match="nodes are 0..9"):
        Beam.uniform().natural_frequencies(springs={12: 1e9})

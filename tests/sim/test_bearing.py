"""Rolling-element contact: orders, Hertz law, clearance, contact angle, defect profiles and the
raceway-normal force of Eq. 9."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from scipy import optimize, special

from orbitrig.fpga.rig import Bearing as Spec
from orbitrig.fpga.rig import Rig
from orbitrig.sim.errors import PhysicsConfigError
from orbitrig.sim.physics.bearing import (Defect, RollingBearing, ball_contact_stiffness,
                                          roller_contact_stiffness)

TEST = Spec("test", kind="ball", n_elements=11, rows=2, pitch_diameter_m=0.052,
            element_diameter_m=0.01349, contact_angle_deg=36.0, clearance_m=20e-6,
            rotating_ring="outer")


def test_orders_of_the_paper_test_bearing_come_from_the_rig_formula(examples_dir):
    rig = Rig.from_toml(examples_dir / "paper-bench-rig.toml")
    b = RollingBearing.from_spec(rig.test_bearing())
    assert b.spec.fault_order("inner") == pytest.approx(6.65, abs=0.005)
    assert b.cage_order == pytest.approx(0.605, abs=0.0005)
    assert b.orders() == rig.test_bearing().orders()
    # the element angles advance with the cage: one element passes a fixed point BPFI times
    # per revolution of the outer ring
    th = b.element_angles(2 * math.pi) - b.element_angles(0.0)
    assert th[0] * b.n_elements / (2 * math.pi) == pytest.approx(b.orders()["bpfi"])


def _exact_hertz_stiffness(rx: float, ry: float, E: float, nu: float) -> float:
    """Load/deflection^1.5 of one elliptical contact from Hertz's exact solution (Johnson,
    Contact Mechanics, §4.2: complete elliptic integrals), independent of Hamrock–Brewe."""
    A, B = 1 / (2 * ry), 1 / (2 * rx)       # gap = A x² + B y², A < B: a (along x) > b
    Es = E / (2 * (1 - nu * nu))

    def ratio(e2: float) -> float:
        K, Ee = special.ellipk(e2), special.ellipe(e2)
        return ((Ee / (1 - e2) - K) / (K - Ee)) - B / A
    e2 = optimize.brentq(ratio, 1e-9, 1 - 1e-12)
    K, Ee = special.ellipk(e2), special.ellipe(e2)
    P = 1000.0
    a = (3 * P * (K - Ee) / (2 * math.pi * Es * e2 * A)) ** (1 / 3)
    delta = 3 * P * K / (2 * math.pi * a * Es)
    return P / delta ** 1.5


def test_ball_contact_stiffness_matches_exact_hertz_within_three_percent():
    d, D, phi, f = 0.01349, 0.052, math.radians(36), 0.52
    ks = []
    for sign in (1, -1):
        rx = 1 / (2 / d + sign * 2 * math.cos(phi) / (D - sign * d * math.cos(phi)))
        ry = 1 / (2 / d - 1 / (f * d))
        ks.append(_exact_hertz_stiffness(rx, ry, 210e9, 0.3))
    exact = (ks[0] ** (-2 / 3) + ks[1] ** (-2 / 3)) ** -1.5
    kb = ball_contact_stiffness(d, D, 36.0, f, f)
    assert kb == pytest.approx(exact, rel=0.03)
    assert 1e10 < kb < 1.5e10


def test_roller_stiffness_is_palmgren_in_si_units():
    kb = roller_contact_stiffness(0.0112)
    Q = 3000.0
    delta_mm = 2 * 3.84e-5 * Q ** 0.9 / 11.2 ** 0.8      # both contacts, Palmgren (mm, N)
    assert kb * (delta_mm * 1e-3) ** (10 / 9) == pytest.approx(Q, rel=1e-12)


def _single_row(kind: str = "ball", n: int = 6, angle: float = 0.0, clearance: float = 20e-6):
    spec = Spec("b", kind=kind, n_elements=n, rows=1, pitch_diameter_m=0.05,
                element_diameter_m=0.01, element_length_m=0.01, contact_angle_deg=angle,
                clearance_m=clearance, rotating_ring="inner")
    return RollingBearing.from_spec(spec, k_b=1e10 if kind == "ball" else 1e9)


@pytest.mark.parametrize("kind, alpha", [("ball", 1.5), ("roller", 10 / 9)])
def test_hertz_law_for_the_one_loaded_element(kind, alpha):
    b = _single_row(kind, n=3)
    assert b.exponent == pytest.approx(alpha)
    for excess in (5e-6, 10e-6, 40e-6):
        # element 0 sits at θ = 0; a displacement along x loads only it (the others, at
        # ±120°, move away from their raceway)
        c = b.contact([20e-6 + excess, 0.0, 0.0])
        assert c.loads[0, 0] == pytest.approx(b.k_b * excess ** alpha, rel=1e-12)
        assert np.count_nonzero(c.loads) == 1
        assert c.force == pytest.approx([-b.k_b * excess ** alpha, 0, 0], rel=1e-12)
        assert c.torque == 0.0


def test_no_force_inside_the_clearance():
    b = RollingBearing.from_spec(TEST)
    rng = np.random.default_rng(3)
    for _ in range(50):
        w = rng.normal(size=3)
        w *= rng.uniform(0, 0.999 * 20e-6) / np.linalg.norm(w)
        c = b.contact(w, rng.uniform(0, 10))
        assert not c.loads.any() and not c.force.any()


def test_contact_angle_makes_axial_load_matter():
    b = RollingBearing.from_spec(TEST)
    c = b.contact([0.0, 0.0, 60e-6])               # inner ring pushed along +z
    assert np.all(c.loads[0] > 0) and not c.loads[1].any()   # only the +φ row carries it
    phi = math.radians(36)
    q = b.k_b * (60e-6 * math.sin(phi) - 20e-6) ** 1.5
    assert c.loads[0] == pytest.approx(np.full(11, q), rel=1e-12)
    assert c.force == pytest.approx([0, 0, -11 * q * math.sin(phi)], rel=1e-9, abs=1e-6)
    # an axial preload stiffens the radial response
    radial = b.contact([0.0, -40e-6, 0.0]).force[1]
    combined = b.contact([0.0, -40e-6, 40e-6]).force[1]
    assert combined > radial > 0


def test_tangent_stiffness_matches_finite_differences():
    b = RollingBearing.from_spec(TEST)
    w = np.array([3e-6, -45e-6, 25e-6])
    Kt = b.stiffness(w, 0.3)
    h = 1e-9
    num = np.column_stack([-(b.contact(w + h * e, 0.3).force - b.contact(w - h * e, 0.3).force)
                           / (2 * h) for e in np.eye(3)])
    assert Kt == pytest.approx(num, rel=1e-5, abs=1e-3 * np.abs(num).max())


def test_profiles_have_their_shape_and_c1_slopes():
    a = 1.4e-3
    u = np.linspace(-1.6e-3, 1.6e-3, 3201)
    rect = Defect.build("inner", 90, 2 * a, 50e-6, "rectangular")
    c = rect.clearance(u)
    assert c.max() == pytest.approx(50e-6) and np.all(c[np.abs(u) >= a] == 0)
    assert rect.clearance(np.array([0.0]))[0] == pytest.approx(50e-6)
    s = rect.slope(u)
    assert np.abs(np.diff(s)).max() < 0.05 * np.abs(s).max()       # continuous slope
    entry = Defect.build("inner", 90, 2 * a, 50e-6, "smooth_entry")
    exit_ = Defect.build("inner", 90, 2 * a, 50e-6, "smooth_exit")
    steep = np.abs(rect.slope(u)).max()
    assert np.abs(entry.slope(u[u < 0.5 * a])).max() < 0.2 * steep
    assert np.abs(entry.slope(u[u > a - 2e-4])).max() > 0.9 * steep
    assert np.abs(exit_.slope(u[u > -0.5 * a])).max() < 0.2 * steep
    assert exit_.clearance(u) == pytest.approx(entry.clearance(-u), abs=1e-12)
    # a user function and a point table
    bowl = Defect.build("outer", 0, 2 * a, 0.0, lambda x: 30e-6 * (1 - (x / a) ** 2))
    assert bowl.clearance(np.array([0.0]))[0] == pytest.approx(30e-6)
    assert bowl.depth_m == pytest.approx(30e-6)
    tab = Defect.build("inner", 0, 2 * a, 0.0, "table",
                       table=([-a, -a / 2, a / 2, a], [0, 40e-6, 40e-6, 0]))
    assert tab.clearance(np.array([0.0]))[0] == pytest.approx(40e-6)


def test_rolled_envelope_limits_the_drop_into_a_narrow_defect():
    b = RollingBearing.from_spec(TEST)
    R = b.rolling_radius("inner")
    assert R == pytest.approx(1 / (2 / 0.01349 + 2 * math.cos(math.radians(36)) /
                                   (0.052 - 0.01349 * math.cos(math.radians(36)))))
    for width, depth in ((1e-3, 200e-6), (3e-3, 50e-6)):
        d = Defect.build("inner", 0, width, depth, edge_m=1e-5, element_radius_m=R)
        bridge = R - math.sqrt(R * R - (width / 2) ** 2)
        assert d.table_c.max() == pytest.approx(min(depth, bridge), rel=0.03)


def test_force_on_a_sloped_edge_follows_the_raceway_normal_eq9():
    b = RollingBearing.from_spec(dataclasses.replace(TEST, rows=1, contact_angle_deg=0.0))
    d = Defect.build("inner", 0.0, 2.8e-3, 200e-6, "rectangular", edge_m=4e-4)
    r = b.raceway_radius("inner")
    for u in (-1.25e-3, 1.25e-3):                  # on the entry edge, on the exit edge
        phase = u / r                              # element 0 at the defect's travel coordinate u
        slope = float(d.slope(np.array([u]))[0])
        cd = float(d.clearance(np.array([u]))[0])
        w = np.array([20e-6 + cd + 30e-6, 0.0, 0.0])    # load element 0 through its deflection
        c = b.contact(w, 0.0, d, phase)
        th = phase
        er = np.array([math.cos(th), math.sin(th), 0.0])
        et = np.array([-math.sin(th), math.cos(th), 0.0])
        q = c.loads[0, 0]
        delta = w @ er - 20e-6 - cd
        assert q == pytest.approx(b.k_b * delta ** 1.5, rel=1e-3)
        normal = (er + slope * et) / math.sqrt(1 + slope * slope)
        others = b.contact(w, 0.0, None, phase)      # the other elements see no defect here
        others_f = others.force + others.loads[0, 0] * er
        f0 = c.force - others_f                      # element 0's force on the inner ring
        assert f0 == pytest.approx(-q * normal, rel=1e-6, abs=1e-9 * q)
        assert abs(slope) > 0.3
        assert c.torque == pytest.approx(-q * r * slope / math.sqrt(1 + slope * slope), rel=1e-6)
    # the shaft of the bench carries the outer ring: torque +T at the entry (drives), −T at
    # the exit (brakes); the inner ring gets the opposite
    entry = b.contact(np.array([300e-6, 0, 0]), 0.0, d, -1.25e-3 / r).torque
    exit_ = b.contact(np.array([300e-6, 0, 0]), 0.0, d, 1.25e-3 / r).torque
    assert entry < 0 < exit_


def test_deep_defect_unloads_the_element_in_it():
    b = RollingBearing.from_spec(TEST)
    d = Defect.build("inner", 90.0, 2.8e-3, 200e-6)
    phase = math.radians(90.0)                      # element 0 at the defect centre
    w = np.array([0.0, 60e-6, 0.0])
    assert b.contact(w, 0.0, None, phase).loads[:, 0].min() > 100
    c = b.contact(w, 0.0, d, phase)
    assert not c.loads[:, 0].any()
    assert c.loads[:, 1:].sum() > 0


def test_defect_errors_name_the_key():
    with pytest.raises(PhysicsConfigError, match="ring must be inner or outer"):
        Defect.build("middle", 0, 1e-3, 1e-5)
    with pytest.raises(PhysicsConfigError, match="width_m must be > 0"):
        Defect.build("inner", 0, 0.0, 1e-5)
    with pytest.raises(PhysicsConfigError, match="profile must be one of"):
        Defect.build("inner", 0, 1e-3, 1e-5, "triangle")
    with pytest.raises(PhysicsConfigError, match="edge_m"):
        Defect.build("inner", 0, 1e-3, 1e-5, edge_m=2e-3)
    with pytest.raises(PhysicsConfigError, match="element_length_m"):
        RollingBearing.from_spec(Spec("r", kind="roller"))

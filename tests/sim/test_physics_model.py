"""The physics model of the paper's test rig (section 2.5): static equilibrium, accuracy of
the fast integrator, the motion source, and the section's findings as assertions (Fig. 7, 9,
10)."""

from __future__ import annotations

import functools
import math

import numpy as np
import pytest
from scipy.signal import butter, sosfiltfilt

from orbitrig.fpga.rig import Rig
from orbitrig.sim.physics.beam import RZ
from orbitrig.sim.errors import PhysicsConfigError
from orbitrig.sim.physics.model import build_model
from orbitrig.sim.physics.simulation import motion_source, simulate

RATE = 50e3
E, NU = 210e9, 0.3


@functools.lru_cache(maxsize=1)
def _rig() -> Rig:
    from pathlib import Path
    return Rig.from_toml(Path(__file__).resolve().parents[2] / "examples" / "paper-bench-rig.toml")


def _defect(width=2.8e-3, depth=50e-6, profile="rectangular", angle=90.0) -> dict:
    return {"bearing": "test", "ring": "inner", "angle_deg": angle, "width_m": width,
            "depth_m": depth, "profile": profile}


@functools.cache
def _case(width: float | None, depth: float = 50e-6, profile: str = "rectangular",
          rpm: float = 500.0, duration: float = 0.06, envelope: bool = False) -> dict:
    """Simulate one case and reduce it to the quantities the paper discusses."""
    d = None if width is None else _defect(width, depth, profile)
    b = build_model(_rig(), rpm, d, {"output_rate_hz": RATE, "defect_envelope": envelope})
    m = simulate(b, duration)
    out = {"m": m, "model": b}
    s = b.defect_site or b.sites[0]
    th = math.radians(90.0)
    # towards the defect = the direction in which the rings close on its extra clearance
    into = s.sign * (m.x * math.cos(th) + m.y * math.sin(th))
    hp = sosfiltfilt(butter(4, 2000, "hp", fs=RATE, output="sos"), into)
    out.update(into=into, hp=hp)
    if s.defect is not None:
        mdl = s.bearing
        a = s.defect.half_width_m / mdl.raceway_radius("inner")
        cage = s.phase_t0 + mdl.cage_order * m.theta
        past = np.mod(cage - (s.defect.angle_rad - a), 2 * math.pi / mdl.n_elements)
        inside = past < 2 * a
        edges = np.diff(inside.astype(int))
        n = int(0.0015 * RATE)
        ent = [i for i in np.flatnonzero(edges == 1) if i + n < into.size]
        ext = [i for i in np.flatnonzero(edges == -1) if i + n < into.size]
        period = 2 * math.pi / mdl.n_elements / (mdl.cage_order * b.speed_rad_s)
        whole = int(math.floor((m.t[-1] - 0.005) / period))
        sel = (m.t >= 0.005) & (m.t < 0.005 + whole * period)
        out.update(entries=ent, exits=ext,
                   shock_in=np.mean([np.abs(hp[i:i + n]).max() for i in ent]),
                   shock_out=np.mean([np.abs(hp[i:i + n]).max() for i in ext]),
                   peak=float(into.max()), mean=float(into[sel].mean()), period=period)
    return out


# -- static equilibrium -------------------------------------------------------------------------
def test_static_equilibrium_carries_the_paper_loads():
    b = build_model(_rig(), 500.0, None, {})
    total = np.zeros(3)
    for s in b.sites:
        total += s.static_force[:3]
        if s.role == "test":
            assert s.static_force[:3] == pytest.approx(s.load, abs=1e-3)
    assert s.load[0] == pytest.approx(0.0, abs=1e-9) and s.load[1] == pytest.approx(8800.0)
    weight = b.beam.mass_kg * 9.81
    assert total == pytest.approx([0.0, weight, 0.0], abs=1e-3)     # bearings hold the weight
    # the load goes through the rolling elements: clearance taken up, a loaded zone facing the
    # load on the fixed inner ring (the outer ring turns with the shaft)
    summ = b.summary()
    test = next(x for x in summ["bearings"] if x["name"] == "test")
    assert test["loaded_zone_deg"] == pytest.approx(90.0, abs=0.5)
    assert 2000 < test["max_element_load_n"] < 5000


def test_static_shaft_bending_matches_the_hand_calculation():
    b = build_model(_rig(), 500.0, None, {"gravity_m_s2": 0.0})
    A = math.pi * 0.08 ** 2 / 4
    I = math.pi * 0.08 ** 4 / 64
    G = E / (2 * (1 + NU))
    kappa = 6 * (1 + NU) / (7 + 6 * NU)
    F = 8800.0
    z1, z2 = 0.25, 0.51                        # main bearings of the example rig
    a, span = z1, z2 - z1

    def y(z: float) -> float:
        return float(b.rows_at(z)[1] @ b.u0)
    chord = y(z1) + (y(z2) - y(z1)) * (0.0 - z1) / span
    tip = F * a * a * span / (2 * E * I) + F * a ** 3 / (3 * E * I) + F * a / (kappa * G * A)
    assert y(0.0) - chord == pytest.approx(tip, rel=0.02)     # the test bearing's load is +y


# -- accuracy of the fast integrator ----------------------------------------------------------
def test_fast_integrator_matches_a_tight_reference_within_half_a_percent():
    fast = _case(2.8e-3, 50e-6, duration=0.03)["m"]
    b = build_model(_rig(), 500.0, _defect(), {"output_rate_hz": RATE, "integrator": "dopri5",
                                               "rtol": 1e-9, "atol_m": 1e-14})
    ref = simulate(b, 0.03)
    ptp = max(np.ptp(ref.x), np.ptp(ref.y))
    err = max(np.abs(fast.x - ref.x).max(), np.abs(fast.y - ref.y).max()) / ptp
    assert err < 0.005
    # the rotation: within 1 % of its dynamic part (θ − Ω t, the drive's response)
    dyn = np.ptp(ref.theta - b.speed_rad_s * ref.t)
    assert np.abs(fast.theta - ref.theta).max() < 0.01 * dyn


def test_motion_source_streams_the_same_motion_in_chunks():
    d = _defect()
    whole = simulate(build_model(_rig(), 500.0, d, {}), 0.03)
    src = motion_source(_rig(), d, {}, speed_rpm=500.0)
    assert src.fault_order == pytest.approx(6.654, abs=1e-3)
    parts = [src.advance(t) for t in (0.004, 0.0111, 0.02, 0.03)]
    assert parts[0].t[0] == 0.0
    for p, q in zip(parts, parts[1:]):
        assert q.t[0] == p.t[-1] and q.x[0] == p.x[-1]         # shared boundary sample
    t = np.concatenate([parts[0].t] + [p.t[1:] for p in parts[1:]])
    x = np.concatenate([parts[0].x] + [p.x[1:] for p in parts[1:]])
    th = np.concatenate([parts[0].theta] + [p.theta[1:] for p in parts[1:]])
    assert t == pytest.approx(whole.t, abs=1e-12)
    assert np.array_equal(x, whole.x) and np.array_equal(th, whole.theta)
    assert parts[-1].t[-1] >= 0.03
    # velocities come with the samples (the emulator interpolates with them)
    vx = np.concatenate([parts[0].meta["vx"]] + [p.meta["vx"][1:] for p in parts[1:]])
    assert np.array_equal(vx, whole.meta["vx"])
    fine = simulate(build_model(_rig(), 500.0, d, {}), 0.01, output_rate_hz=400e3)
    fd = np.gradient(fine.x, fine.t)
    assert np.abs(fine.meta["vx"] - fd)[2:-2].max() < 0.01 * np.abs(fd).max()
    assert src.dt == pytest.approx(1 / 20e3) and parts[2].meta["k0"] == round(0.0111 * 20e3)
    prof = motion_source(_rig(), d, {}, speed_profile=((0.0,), (500 * math.pi / 30,)))
    assert prof.advance(0.001).x.size == 21
    with pytest.raises(PhysicsConfigError, match="constant speed"):
        motion_source(_rig(), d, {}, speed_profile=((0.0, 1.0), (20.0, 50.0)))


def test_node_states_contact_loads_and_any_axial_position():
    b = build_model(_rig(), 500.0, _defect(), {"output_rate_hz": RATE})
    m = simulate(b, 0.02, store_nodes=True, store_contacts=True)
    x, y = m.displacement_at(b.encoder_z)
    assert x == pytest.approx(m.x, abs=1e-15) and y == pytest.approx(m.y, abs=1e-15)
    assert m.nodes.shape == (m.t.size, b.n_dof)
    x_mid, _ = m.displacement_at(0.38)
    assert np.ptp(x_mid) > 0 and not np.allclose(x_mid, m.x)
    loads = m.contact_loads["test"]
    assert loads.shape == (m.t.size, 2, 11)
    static_max = b.summary()["bearings"][0]["max_element_load_n"]
    assert loads.max() == pytest.approx(static_max, rel=0.5)
    # while an element crosses the deep part of the defect it carries nothing
    assert (loads[:, 0, :] < 1.0).any(axis=1).sum() > 0
    assert m.theta[0] == 0.0 and np.all(np.diff(m.theta) > 0)


# -- section 2.5 -----------------------------------------------------------------------------
def test_healthy_orbit_is_micrometre_sized_without_speed_variation():
    h = _case(None)["m"].slice(0.01, 0.06)
    assert 0.2e-6 < max(np.ptp(h.x), np.ptp(h.y)) < 3e-6        # paper, Fig. 20: about 1 µm
    assert np.ptp(h.omega) < 1e-9                               # normal forces: no torque


def test_defect_orbit_is_larger_and_mainly_in_the_defect_direction():
    c = _case(2.8e-3, 50e-6)
    m = c["m"].slice(0.005, 0.06)
    h = _case(None)["m"].slice(0.005, 0.06)
    assert np.ptp(m.y) > 5 * max(np.ptp(h.x), np.ptp(h.y))
    xy = np.column_stack([m.x - m.x.mean(), m.y - m.y.mean()])
    w, v = np.linalg.eigh(xy.T @ xy)
    major = math.degrees(math.atan2(abs(v[1, 1]), abs(v[0, 1])))
    assert major > 70                                           # within 20° of the defect axis
    assert np.ptp(m.omega) > 0.1                                # Eq. 9's torque: speed varies


def test_displacement_toward_the_defect_grows_with_depth():
    cases = [_case(3e-3, d) for d in (10e-6, 50e-6, 200e-6)]
    peaks = [c["peak"] for c in cases]
    means = [c["mean"] for c in cases]
    assert peaks[0] < peaks[1] < peaks[2] and means[0] < means[1] < means[2]
    assert peaks[0] > 1e-6 and peaks[1] > 2 * peaks[0]


def test_displacement_toward_the_defect_grows_with_width():
    means = [_case(w, 50e-6)["mean"] for w in (1e-3, 2e-3, 3e-3)]
    assert means[0] < means[1] < means[2]
    assert means[2] > 2 * means[0]
    # with the element's radius (defect_envelope), a narrow defect is not felt to its depth
    peaks = [_case(w, 200e-6, envelope=True)["peak"] for w in (1e-3, 2e-3, 3e-3)]
    assert peaks[0] < 0.7 * peaks[1] and peaks[2] > 0.95 * peaks[1]


def test_rectangular_defect_shocks_at_entry_and_exit():
    rect = _case(3e-3, 50e-6)
    healthy = np.abs(_case(None)["hp"][500:-500]).max()
    assert rect["shock_in"] > 100 * healthy and rect["shock_out"] > 100 * healthy
    assert len(rect["entries"]) >= 3 and len(rect["exits"]) >= 3


def test_smoothed_entry_or_exit_removes_that_shock():
    rect = _case(3e-3, 50e-6)
    entry = _case(3e-3, 50e-6, "smooth_entry")
    exit_ = _case(3e-3, 50e-6, "smooth_exit")
    assert entry["shock_in"] < 0.1 * rect["shock_in"]
    assert entry["shock_out"] > 0.5 * rect["shock_out"]
    assert exit_["shock_out"] < 0.15 * rect["shock_out"]
    assert exit_["shock_in"] > 0.5 * rect["shock_in"]


def test_speed_changes_the_shock_spacing_not_the_amplitude():
    cases = {rpm: _case(2e-3, 200e-6, rpm=rpm, duration=0.1) for rpm in (200, 350, 500)}
    peaks = np.array([c["peak"] for c in cases.values()])
    assert np.ptp(peaks) < 0.1 * peaks.mean()                   # Fig. 10: no clear effect
    for rpm, c in cases.items():
        # the pulses of the displacement itself come at the inner-ring fault order
        up = np.flatnonzero(np.diff((c["into"] > 0.5 * c["peak"]).astype(int)) == 1)
        starts = [up[0]] + [i for j, i in zip(up, up[1:]) if i - j > 0.5 * c["period"] * RATE]
        gaps = np.diff(c["m"].t[starts])
        bpfi = c["model"].fault_order * rpm / 60
        assert gaps.size >= 1
        assert gaps == pytest.approx(np.full(gaps.size, 1 / bpfi), rel=0.01)


# -- options and errors ------------------------------------------------------------------------
@pytest.mark.parametrize("physics", [
    {"drive": "imposed"}, {"loading": "force"}, {"damping": "rayleigh", "rayleigh_alpha": 5.0,
                                                 "rayleigh_beta": 2e-6},
    {"mode_cutoff_hz": 8000.0}, {"n_nodes": 12},
    {"support_model": "linear", "support_damping_ns_m": 2000.0}])
def test_model_options_build_and_run(physics):
    b = build_model(_rig(), 400.0, _defect(), physics)
    m = simulate(b, 0.02)
    assert np.all(np.isfinite(m.x)) and 2e-6 < np.ptp(m.y) < 1e-4
    assert np.ptp(m.omega) > 0.01
    lz = b.summary()["bearings"][0]["loaded_zone_deg"]
    assert lz == pytest.approx(90.0, abs=1.0)              # same loaded zone in every mode


def test_linearised_support_bearings_follow_the_hertz_ones():
    hertz = _case(2.8e-3, 50e-6, duration=0.03)["m"]
    b = build_model(_rig(), 500.0, _defect(), {"output_rate_hz": RATE, "support_model": "linear"})
    assert [s.name for s in b.contact_sites] == ["test", "test2"]
    lin = simulate(b, 0.03, store_contacts=True)
    assert set(lin.contact_loads) == {"test", "test2"}
    # the main bearings barely leave their linear range: same orbit within 5 %
    ptp = np.ptp(hertz.y)
    assert np.abs(lin.y - hertz.y).max() < 0.05 * ptp


def test_defect_profile_from_a_point_table_or_a_function():
    a = 1.4e-3
    table = {"defect_table_u_m": [-a, -a / 2, a / 2, a],
             "defect_table_depth_m": [0.0, 40e-6, 40e-6, 0.0]}
    b = build_model(_rig(), 500.0, _defect(profile="table"), table)
    assert b.defect_site.defect.depth_m == pytest.approx(40e-6)
    f = build_model(_rig(), 500.0, _defect(), {},
                    defect_profile=lambda u: 30e-6 * (1 - (u / a) ** 2))
    assert f.defect_site.defect.depth_m == pytest.approx(30e-6, rel=1e-6)
    for model in (b, f):
        m = simulate(model, 0.02)
        assert 2e-6 < np.ptp(m.y) < 1e-4


@pytest.mark.parametrize("physics, defect, match", [
    ({"bogus": 1}, None, r"\[physics\]: unknown key 'bogus'"),
    ({"n_nodes": 2.5}, None, r"\[physics\]\.n_nodes: expected an integer"),
    ({"loading": "magic"}, None, r"\[physics\]\.loading must be one of"),
    ({"k_b": {"nope": 1e9}}, None, r"\[physics\.k_b\] names unknown bearing"),
    ({"encoder_position_m": 2.0}, None, r"encoder_position_m = 2 m is outside the shaft"),
    ({}, {"width_m": 1e-3, "depth_m": 1e-5, "colour": "red"}, r"\[defect\]: unknown key 'colour'"),
    ({}, {"width_m": 1e-3}, r"\[defect\]: missing required key 'depth_m'"),
    ({}, {"bearing": "nope", "width_m": 1e-3, "depth_m": 1e-5}, r"\[defect\]\.bearing 'nope'"),
    ({}, {"width_m": 1e-3, "depth_m": 1e-5, "profile": "star"}, r"profile must be one of"),
])
def test_bad_parameters_name_the_key(physics, defect, match):
    with pytest.raises(PhysicsConfigError, match=match):
        build_model(_rig(), 500.0, defect, physics, source="s.toml")


def test_unbalanced_axial_load_is_explained():
    text = _rig().text
    one = Rig.from_text(text[:text.index('name = "test2"') - len("[[bearing]]\n")] +
                        text[text.index("[drive]"):], "one.toml")
    assert [b.name for b in one.bearings] == ["test", "main1", "main2"]
    with pytest.raises(PhysicsConfigError, match="axial_load_n = 4000 N cannot be reacted"):
        build_model(one, 500.0, None, {})
    b = build_model(one, 500.0, None, {"axial_load_n": 0.0})
    assert b.sites[0].static_force[1] == pytest.approx(8800.0)
    with pytest.raises(PhysicsConfigError, match="speed_rpm must be > 0"):
        build_model(one, 0.0, None, {"axial_load_n": 0.0})
    assert RZ == 5

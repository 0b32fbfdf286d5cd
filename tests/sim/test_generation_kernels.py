"""The generation kernels' fast paths give exactly what their general paths give: the crossing
tracker's n_sub = 1 specialisation and its restart when the output arrays must grow, the
resonant noise buffer, and the probes' block passes (orbitrig.sim.crossing_kernels,
orbitrig.sim.kinematic, orbitrig.sim.probes)."""

from __future__ import annotations

import math

import numpy as np

from orbitrig.sim.encoder import Ring
from orbitrig.sim.icmq_model import Interpolator
from orbitrig.sim.kinematic import KinematicMotion, KinematicParams, ResonantNoise
from orbitrig.sim.probes import ProbeBank, ProbeModel
from orbitrig.sim.crossing_kernels import _at_node, _walk_many, material_angles, track
from orbitrig.sim.sensor import AngleSensor, SensorErrors

CLOCK = 80e6


def _sensor() -> AngleSensor:
    ring = Ring.build(48, 0.04, signature_rms_rad=3e-4, distortion_rad=(1.5e-4, 5e-5),
                      eccentricity_m=5e-6, seed=3)
    return AngleSensor("s", 0.0, ring, Interpolator(8), SensorErrors(0.004, -0.003, 0.005, 0.3))


def _window(s: AngleSensor, states_per_interval: float, n: int = 1500, dt: float = 1e-4):
    """Material angle and rate of a wobbling shaft at ``states_per_interval`` on average."""
    t = np.arange(n + 1) * dt
    w = states_per_interval / (s.K * dt)
    th = 0.3 + w * t + 2e-3 * np.sin(2 * np.pi * 9 * t)
    om = w + 2e-3 * 2 * np.pi * 9 * np.cos(2 * np.pi * 9 * t)
    x = 20e-6 * np.cos(3 * th)
    vx = -60e-6 * np.sin(3 * th) * om
    y = np.zeros_like(t)
    al, dal = material_angles(th, om, x, vx, y, y, s.geometry()[None, :].copy())
    return al[0], dal[0], dt


def _track(s, al, dal, dt, n_sub, nz, exact=1):
    q0 = int(math.floor(s.K * (al[0] + s.table_error(al[:1])[0][0]) + nz[0] * s.K))
    st = np.array([q0, 0])
    out = track(0, al.size - 1, n_sub, dt, al, dal, s.K, s.h / 2, s.table_v, s.table_d,
                s.table_inv_h, s.s2max, nz, exact, st)
    return out, int(st[0]), q0


def test_the_single_sub_step_path_is_the_general_one() -> None:
    s = _sensor()
    al, dal, dt = _window(s, 1.3)
    nz = 2e-6 * np.random.default_rng(4).standard_normal(al.size)
    (tt, qq, xx), q_end, q0 = _track(s, al, dal, dt, 1, nz)
    n = al.size - 1
    cap = 64 + 4 * n
    out = (np.empty(cap), np.empty(cap, np.int64), np.empty(cap, np.bool_))
    c0 = np.empty(n + 1)
    d0 = np.empty(n + 1)
    for G in range(n + 1):                       # the general walker on the same node values
        c0[G], d0[G] = _at_node(G, al, dal, dt, s.K, s.table_v, s.table_d, s.table_inv_h)
    st = np.array([q0, 0])
    m, g = _walk_many(0, 0, 0, n, 1, dt, al, dal, s.K, s.h / 2, s.table_v, s.table_d,
                      s.table_inv_h, s.s2max, nz, 1, st, c0, d0, *out)
    assert g == n and int(st[0]) == q_end and tt.size == m > 1000
    assert np.array_equal(out[0][:m], tt) and np.array_equal(out[1][:m], qq)
    assert np.array_equal(out[2][:m], xx)


def test_growing_the_output_restarts_exactly_where_the_walk_stopped() -> None:
    """Far more transitions per interval than the first allocation holds: the result is the
    same as the window tracked in short pieces (state carried), which never grow."""
    s = _sensor()
    for states, n_sub in ((25.0, 1), (40.0, 3)):
        al, dal, dt = _window(s, states, n=600)
        nz = 1e-5 * np.random.default_rng(5).standard_normal((al.size - 1) * n_sub + 1)
        (tt, qq, xx), q_end, q0 = _track(s, al, dal, dt, n_sub, nz, exact=3)
        assert tt.size > 64 + 4 * (al.size - 1)              # the arrays had to grow
        st = np.array([q0, 0])
        parts = []
        for a in range(0, al.size - 1, 4):                   # 4 intervals: fits at once
            b = min(a + 4, al.size - 1)
            parts.append(track(a, b - a, n_sub, dt, al[a:b + 1], dal[a:b + 1], s.K, s.h / 2,
                               s.table_v, s.table_d, s.table_inv_h, s.s2max,
                               nz[a * n_sub:b * n_sub + 1], 3, st))
        assert int(st[0]) == q_end
        assert np.array_equal(np.concatenate([p[1] for p in parts]), qq)
        assert np.array_equal(np.concatenate([p[0] for p in parts]), tt)
        assert np.all(np.abs(np.diff(qq)) == 1) and np.all(np.diff(tt) > 0)


def test_resonant_noise_is_the_same_whatever_the_requests_and_views_stay_valid() -> None:
    ref = ResonantNoise(420.0, 15.0, 0.5e-6, 1e-4, 7)
    pos, vel = ref.window(0, 5000)
    pos, vel = pos.copy(), vel.copy()
    rn = ResonantNoise(420.0, 15.0, 0.5e-6, 1e-4, 7)
    held = []
    k = 0
    for size in (2, 7, 1000, 3, 2500, 1480):      # requests overlap by one sample, as a step's
        a, b = rn.window(k, k + size)             # motion window does; the buffer is replaced
        held.append((k, a, b))                    # when full
        rn.release(k)
        k += size - 1
    for k0, a, b in held:                         # the same samples, never overwritten later
        assert np.array_equal(a, pos[k0:k0 + a.size]) and np.array_equal(b, vel[k0:k0 + b.size])
    assert k == 4986 and np.std(pos) > 0.3e-6


def test_probe_codes_across_block_boundaries() -> None:
    km = KinematicMotion(KinematicParams(vibration_rms_m=0.3e-6, runout_m=3e-6))
    m = km.samples(0, 800)
    cols = (m.theta, m.omega, m.x, m.meta["vx"], m.y, m.meta["vy"])
    cyc = np.arange(1, 3900) * 1600

    def bank() -> ProbeBank:
        return ProbeBank([ProbeModel(n, math.radians(a), k, 7.6e-8, noise_m=0.1e-6, seed=k + 1)
                          for k, (n, a) in enumerate((("px", 0.0), ("py", 90.0)))])

    whole = [bank().codes(k, cyc, CLOCK, 0, km.dt, cols) for k in (0, 1)]
    for cuts in ((1, 255, 256, 257), (511, 1024, 2000)):
        b = bank()
        edges = [0, *cuts, cyc.size]
        parts: list[list[np.ndarray]] = [[], []]
        for e0, e1 in zip(edges[:-1], edges[1:]):
            for k in (0, 1):
                parts[k].append(b.codes(k, cyc[e0:e1], CLOCK, 0, km.dt, cols))
        for k in (0, 1):
            assert np.array_equal(np.concatenate(parts[k]), whole[k])


def test_close_unsolved_finds_the_placed_transitions_near_a_neighbour() -> None:
    from orbitrig.sim.crossing_kernels import close_unsolved

    rng = np.random.default_rng(6)
    for n in (0, 1, 2, 7, 300):
        tt = np.cumsum(rng.exponential(1e-5, n))
        solved = rng.random(n) < 0.5
        gap = 8e-6
        close = np.zeros(n, bool)
        near = np.diff(tt) < gap
        close[1:] |= near
        close[:-1] |= near
        want = np.flatnonzero(close & ~solved)
        got = close_unsolved(tt, solved, gap)
        assert np.array_equal(got, want) and got.dtype == np.int64
        if n > 2:
            assert 0 < want.size < n                 # the case is not trivial

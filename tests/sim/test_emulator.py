"""The emulated sbRIO: exact edge ticks, determinism, the nifpga Session surface, pacing,
faults, truth (orbitrig.sim.emulation, orbitrig.sim.emulated_session)."""

from __future__ import annotations

import hashlib
import json
import math
import time
from importlib.metadata import entry_points
from pathlib import Path

import numpy as np
import pytest
from nifpga import status

from orbitrig.fpga import words as W
from orbitrig.fpga.board import EmulatedBoard
from orbitrig.fpga.errors import RegisterError
from orbitrig.fpga.registers import DMA_FIFO_NAME, FIRMWARE_ID
from orbitrig.sim.emulated_session import EmulatedSession, open_session
from orbitrig.sim.emulation import Emulation, generate_words
from orbitrig.sim.errors import EmulatorError, ScenarioError
from orbitrig.sim.scenario import Scenario
from tests.sim.test_scenario import EXAMPLES, quiet_scenario, scenario_text

PAPER = EXAMPLES / "paper-bench.toml"


@pytest.fixture(scope="module")
def paper() -> Scenario:
    return Scenario.load(PAPER)


def _digest(words: np.ndarray) -> str:
    return hashlib.sha256(np.ascontiguousarray(words, dtype="<u8").tobytes()).hexdigest()


def _read_all(s: EmulatedSession, rng: np.random.Generator) -> np.ndarray:
    fifo = s.fifos[DMA_FIFO_NAME]
    got = []
    while True:
        rem = fifo.read(0, 0).elements_remaining
        if rem == 0 and not s.registers["Armed"].read():
            break
        n = int(min(rem, rng.integers(1, 40_000))) if rem else 1
        try:
            got.append(np.asarray(fifo.read(n, 50).data))
        except status.FifoTimeoutError:
            break
    return np.concatenate(got)


def _start(s: EmulatedSession, depth: int = 1 << 20) -> None:
    for k, v in s.rig.core_registers().items():
        s.registers[k].write(v)
    f = s.fifos[DMA_FIFO_NAME]
    f.stop()
    f.configure(depth)
    f.start()
    s.registers["Arm"].write(1)


# --- exactness ------------------------------------------------------------------------------
def test_decoded_edge_ticks_are_the_model_edge_times_quantised_per_the_spec(paper) -> None:
    em = Emulation(paper, record_edges=True, truth=False)
    em.arm(paper.rig.core_registers())
    words = [em.advance(int(k * 0.1 * em.clock)) for k in range(1, 6)]
    words.append(em.finish())
    dec = W.decode(np.concatenate(words))
    assert dec.n_invalid == 0 and dec.dropped_events == 0 and len(dec.anomalies) == 0
    for s in paper.rig.sensors:
        tau, cyc = em.edges_seen(s.channel)
        e = dec.edges[s.channel]
        assert np.array_equal(cyc, np.ceil(tau * 80e6).astype(np.int64))
        assert np.array_equal(e.tick, cyc)                       # preload 0: tick = cycle
        assert np.all(np.diff(e.level.astype(int)) != 0)         # both edges, alternating
        assert len(e) == pytest.approx(0.5 * 500 / 60 * 768, abs=3)
    for p in paper.rig.probes:
        a = dec.analog[p.channel]
        assert len(a) == 25_000 and np.all(a.tick % 1600 == 0)
        assert np.std(a.code) > 5                                # pattern + resonance visible


def test_the_stream_is_deterministic_and_independent_of_the_chunking(paper) -> None:
    a = generate_words(paper, 0.5)
    b = generate_words(paper, 0.5, step_s=0.0173)
    assert _digest(a) == _digest(b)
    em = Emulation(paper, truth=False, threads=1)                 # no worker threads
    em.arm(paper.rig.core_registers())
    c = np.concatenate([em.advance(int(k * 0.125 * em.clock)) for k in range(1, 5)]
                       + [em.finish()])
    assert _digest(c) == _digest(a)
    other = Scenario.from_text(PAPER.read_text().replace("seed = 1\n", "seed = 2\n"), "x")
    assert _digest(generate_words(other, 0.5)) != _digest(a)
    # through the Session, in fast pacing, whatever the host's read sizes
    for seed in (0, 1):
        with open_session(str(PAPER), pace="fast", duration_s=0.5) as s:
            _start(s)
            got = _read_all(s, np.random.default_rng(seed))
        assert _digest(got) == _digest(a)


def test_a_live_register_write_takes_effect_in_the_stream() -> None:
    sc = quiet_scenario()
    with EmulatedSession(sc, pace="fast", duration_s=0.2) as s:
        _start(s, depth=8192)        # fast pacing runs ahead by half the host buffer at most
        fifo = s.fifos[DMA_FIFO_NAME]
        first = np.asarray(fifo.read(5000, 100).data)
        s.registers["ChannelEnable"].write(0b101)                 # channel 1 off from now
        switch = s.registers["Timestamp"].read()
        rest = _read_all(s, np.random.default_rng(3))
    dec = W.decode(np.concatenate([first, rest]))
    ch1 = dec.edges[1].tick
    assert ch1.size > 0 and ch1.max() < switch
    assert dec.edges[0].tick.max() > switch + 0.05 * 80e6


# --- the Session surface --------------------------------------------------------------------
def test_session_registers_and_fifo_behave_like_nifpga(paper) -> None:
    s = EmulatedSession(paper, pace="fast")
    r = s.registers
    assert r["FirmwareId"].read() == FIRMWARE_ID and r["NumDigital"].read() == 3
    assert r["ClockHz"].read() == 80_000_000 and r["Armed"].read() == 0
    assert len(s.bitfile_signature) == 32 and s.bitfile_signature == s.bitfile_signature.upper()
    assert s.fpga_vi_state.name == "Running"
    assert isinstance(s, EmulatedBoard) and s.truth is not None
    with pytest.raises(KeyError):
        r["NoSuchControl"]
    with pytest.raises(EmulatorError, match="FifoLevel is an indicator"):
        r["FifoLevel"].write(3)
    with pytest.raises(RegisterError, match="GlitchFilterTicks"):
        r["GlitchFilterTicks"].write(1 << 20)
    fifo = s.fifos[DMA_FIFO_NAME]
    fifo.start()
    with pytest.raises(status.OperationNotSupportedWhileStartedError):
        fifo.configure(4096)
    fifo.stop()
    assert fifo.configure(4096) == 4096
    with pytest.raises(status.FifoTimeoutError) as info:
        fifo.read(10, 5)                                          # not armed: nothing comes
    assert info.value.get_code() == -50400
    r["Arm"].write(1)
    rv = fifo.read(100, 100)
    assert isinstance(rv.data, np.ndarray) and rv.data.dtype == np.uint64 and rv.data.size == 100
    assert W.tags(rv.data[:2]).tolist() == [W.TAG_HEADER, W.TAG_HEARTBEAT]
    assert 0 <= rv.elements_remaining <= fifo.read(0, 0).elements_remaining  # fast: fills on reads
    r["Arm"].write(0)                                             # disarm: the core drains
    assert r["Armed"].read() == 0 and r["FifoLevel"].read() == 0
    s.close()
    with pytest.raises(status.InvalidSessionError):
        fifo.read(1, 0)


def test_the_board_stops_by_itself_at_the_duration_and_then_times_out() -> None:
    sc = quiet_scenario()
    with EmulatedSession(sc, pace="fast", duration_s=0.05) as s:
        _start(s)
        got = _read_all(s, np.random.default_rng(0))
        assert s.registers["Armed"].read() == 0
        with pytest.raises(status.FifoTimeoutError):
            s.fifos[DMA_FIFO_NAME].read(1, 10)
    assert np.array_equal(got, generate_words(sc, 0.05))


def test_realtime_pacing_never_delivers_words_from_the_future() -> None:
    sc = quiet_scenario()
    pace = 4.0
    with EmulatedSession(sc, pace=pace, duration_s=0.2) as s:
        _start(s)
        t0 = time.monotonic()
        fifo = s.fifos[DMA_FIFO_NAME]
        got = []
        while s.registers["Armed"].read() or fifo.read(0, 0).elements_remaining:
            rem = fifo.read(0, 0).elements_remaining
            try:
                rv = fifo.read(max(rem, 1), 20)
            except status.FifoTimeoutError:
                continue
            limit = (time.monotonic() - t0) * pace * 80e6
            dec = W.decode(np.concatenate(got + [rv.data]))
            assert dec.heartbeats.tick.max() <= limit + 1
            got.append(rv.data)
    assert np.array_equal(np.concatenate(got), generate_words(sc, 0.2))


def test_open_session_is_the_sim_resource_and_checks_its_options(tmp_path: Path,
                                                                 monkeypatch) -> None:
    ep = {e.name: e for e in entry_points(group="orbitrig.resources")}["sim"]
    assert ep.load() is open_session
    monkeypatch.chdir(tmp_path)                                   # shipped examples still found
    with open_session("examples/paper-bench-healthy.toml", pace="fast") as s:
        assert s.rig.encoder.pole_pairs == 48 and s.truth.attrs()["fault_order"] is None
    with pytest.raises(EmulatorError, match="unknown option"):
        open_session(str(PAPER), speed=2)
    with pytest.raises(EmulatorError, match="pace"):
        open_session(str(PAPER), pace="slow")
    with pytest.raises(ScenarioError, match="not found"):
        open_session("no-such.toml")


# --- faults ---------------------------------------------------------------------------------
def test_host_stall_overflows_the_core_exactly_when_the_dma_stops() -> None:
    tail = "[faults.host_stall]\nat_s = 0.1\nduration_s = 0.02\n"
    stalled = quiet_scenario(tail=tail)
    clean = quiet_scenario()
    a, b = generate_words(clean, 0.2), generate_words(stalled, 0.2)
    dec = W.decode(b, heartbeat_period_ticks=800_000)
    assert dec.dropped_events > 0 and len(dec.overflows) == 1
    first = dec.overflows.first_tick[0]
    assert 0.1 * 80e6 < first < 0.12 * 80e6
    # identical up to the stall; the core's FIFO (1024 words) fills during it
    n = min(a.size, b.size)
    k = int(np.flatnonzero(a[:n] != b[:n])[0])
    assert 0.1 * 80e6 - 800_000 < W.decode(a[:k]).heartbeats.tick.max() < 0.1 * 80e6 + 800_000
    assert b.size < a.size                                        # the dropped events


# --- channels B and Z -----------------------------------------------------------------------
def test_b_and_index_channels_when_wired() -> None:
    t = scenario_text().replace("channel = 0\n", "channel = 0\nb_channel = 3\nz_channel = 4\n", 1)
    sc = Scenario.from_text(t, "<bz>")
    assert sc.core_config().n_digital == 5
    regs = dict(sc.rig.core_registers(), ChannelEnable=0b11111, EdgeMode=(1 << 10) - 1)
    dec = W.decode(generate_words(sc, 0.25, registers=regs))
    a, b, z = dec.edges[0].tick, dec.edges[3].tick, dec.edges[4].tick
    assert abs(a.size - b.size) <= 1
    # A and B alternate: every B edge lies between two A edges
    idx = np.searchsorted(a, b)
    assert np.all(np.diff(idx) == 1)
    rev = 60 / 500 * 80e6
    rises = z[dec.edges[4].level == 1]
    assert rises.size == 2 and np.diff(rises)[0] == pytest.approx(rev, rel=1e-6)  # once a turn
    # the index is one quadrature state wide: it falls 1/4 of an A/B cycle after it rises
    assert np.allclose(z[dec.edges[4].level == 0][1:] - rises, rev / 1536, rtol=1e-3)


# --- truth ----------------------------------------------------------------------------------
def test_truth_samples_signature_and_attrs(paper) -> None:
    with EmulatedSession(paper, pace="fast", duration_s=0.3) as s:
        sig = s.truth.signature()
        attrs = s.truth.attrs()
        _start(s)
        _read_all(s, np.random.default_rng(5))
        tr = s.truth.drain()
        assert s.truth.drain()["t"].size == 0                     # drained
    assert set(sig) == {"s0", "s120", "s240"} and all(v.size == 768 for v in sig.values())
    json.dumps(attrs)
    assert attrs["fault_order"] == pytest.approx(6.654, abs=1e-3)
    assert attrs["cage_order"] == pytest.approx(0.605, abs=1e-3)
    assert attrs["defect_width_m"] == 2.8e-3 and attrs["defect_ring"] == "inner"
    t = tr["t"]
    assert t.size == 3000 and np.allclose(np.diff(t), 1e-4)
    w = 500 * math.pi / 30
    assert np.allclose(tr["theta0"], w * t, atol=0.05)            # 0.2 % speed fluctuation
    r = np.hypot(tr["x"], tr["y"])
    assert 1e-6 < r.max() < 20e-6                                 # µm orbit with the defect
    # the defect pulls the shaft towards +y (90°) 6.65 times per revolution
    yd = tr["y"] - np.mean(tr["y"])
    spec = np.abs(np.fft.rfft(yd))
    f = np.fft.rfftfreq(t.size, 1e-4)
    fault_hz = attrs["fault_order"] * 500 / 60
    assert spec[np.argmin(abs(f - fault_hz))] > 5 * np.median(spec[(f > 20) & (f < 400)])


def test_memory_stays_bounded_over_many_steps(paper) -> None:
    em = Emulation(paper, truth=True)
    em.arm(paper.rig.core_registers())
    for k in range(1, 31):
        em.advance(int(k * 0.1 * em.clock))
        assert em.window.cols[0].size < 2_500                     # ≈ one step of motion
        assert all(sum(p.size for p in v) < 100 for v in em.pending.values())
        if k % 10 == 0:
            assert em.drain_truth()["t"].size == 10_000


def test_beam_motion_plays_through_the_emulator() -> None:
    sc = quiet_scenario(base={"run": "duration_s = 0.03\nspeed_rpm = 500.0\nseed = 1\n",
                              "motion": "model = \"beam\"\n"})
    dec = W.decode(generate_words(sc))
    assert len(dec.edges[0]) == pytest.approx(0.03 * 6400, abs=3) and dec.n_invalid == 0


def test_a_motion_source_without_velocities_gets_central_differences() -> None:
    """A MotionSource that gives only θ0, X, Y (no ω, no velocities): the window derives the
    rates by central differences, the same whatever the source's chunk sizes."""
    from orbitrig.sim.kinematic import KinematicMotion, KinematicParams
    from orbitrig.sim.motion import Motion
    from orbitrig.sim.motion_window import MotionWindow

    class Bare:
        def __init__(self, chunk_s: float) -> None:
            self.src = KinematicMotion(KinematicParams(runout_m=5e-6, speed_fluctuation=0.01))
            self.dt = self.src.dt
            self.chunk_s = chunk_s
            self.fault_order = None

        def advance(self, t_end: float) -> Motion:
            m = self.src.advance(max(t_end, self.src._next * self.dt + self.chunk_s))
            return Motion(m.t, m.theta, m.x, m.y, None, {"k0": m.meta["k0"]})

    ref = KinematicMotion(KinematicParams(runout_m=5e-6, speed_fluctuation=0.01)).samples(0, 4001)
    got = []
    for chunk in (0.013, 0.1):
        w = MotionWindow(Bare(chunk))
        w.ensure(4000)
        got.append(w.view(0, 4000))
    assert all(np.array_equal(a, b) for a, b in zip(*got))
    th, om, x, vx, y, vy = got[0]
    assert np.array_equal(th, ref.theta) and np.array_equal(x, ref.x)
    assert np.allclose(om[1:], ref.omega[1:], rtol=1e-6)
    assert np.allclose(vx[1:], ref.meta["vx"][1:], atol=1e-3 * np.abs(ref.meta["vx"]).max())

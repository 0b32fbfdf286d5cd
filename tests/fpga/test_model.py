"""The reference model: the event-driven form against the literal per-cycle form, and the
properties the spec promises."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from orbitrig.fpga import words as W
from orbitrig.fpga.errors import StimulusError
from orbitrig.fpga.model import AnalogInput, CaptureModel, CoreConfig, Stimulus, simulate_cycles
from tests.fpga.conftest import random_stimulus

VECTOR = Path(__file__).resolve().parents[2] / "fpga" / "vectors" / "worked_example.json"


def load_vector(path: Path) -> tuple[CoreConfig, Stimulus, np.ndarray]:
    v = json.loads(path.read_text())
    s = v["stimulus"]
    cfg = CoreConfig(**v["config"])
    stim = Stimulus(
        n_cycles=s["n_cycles"], digital=[np.asarray(c, np.int64) for c in s["digital"]],
        initial_levels=s["initial_levels"],
        analog=[AnalogInput(np.asarray(a["ticks"]), np.asarray(a["codes"])) for a in s["analog"]],
        ready=np.asarray(s["blocked"], np.int64).reshape(-1, 2), registers=s["registers"],
        writes=[tuple(w) for w in s["writes"]])
    return cfg, stim, np.asarray([int(x, 16) for x in v["words"]], np.uint64)


def test_worked_example_is_reproduced_by_both_forms():
    cfg, stim, expected = load_vector(VECTOR)
    assert np.array_equal(CaptureModel(cfg).run(stim), expected)
    assert np.array_equal(simulate_cycles(cfg, stim), expected)


def test_worked_example_decodes_as_the_spec_says():
    cfg, stim, words = load_vector(VECTOR)
    d = W.decode(words)
    pre = (1 << 40) - 16
    assert d.edges[0].tick.tolist() == [pre + 5, pre + 60]
    assert d.edges[1].seq.tolist() == [0, 1, 2, 3, 4]
    assert d.overflows.count.tolist() == [2]
    assert d.overflows.first_tick.tolist() == [pre + 52]
    assert d.overflows.end_tick.tolist() == [pre + 69]
    assert d.analog[0].tick.tolist() == [pre + 16 * k for k in range(6)]
    assert d.n_invalid == 0


@pytest.mark.parametrize("seed", range(40))
def test_event_driven_model_equals_per_cycle_model(seed):
    cfg, stim = random_stimulus(np.random.default_rng(seed), n_cycles=2500)
    assert np.array_equal(CaptureModel(cfg).run(stim), simulate_cycles(cfg, stim))


@pytest.mark.parametrize("seed", range(10))
def test_chunked_advance_equals_one_shot(seed):
    rng = np.random.default_rng(100 + seed)
    cfg, stim = random_stimulus(rng, n_cycles=4000, writes=False)
    whole = CaptureModel(cfg).run(stim)
    m = CaptureModel(cfg)
    m.arm(stim.registers, stim.initial_levels)
    cuts = np.unique(np.concatenate(([0], rng.integers(1, stim.n_cycles, 6), [stim.n_cycles])))
    from orbitrig.fpga.model import blocked_intervals
    blocked = blocked_intervals(stim.ready)
    parts = []
    for a, b in zip(cuts[:-1], cuts[1:]):
        dig = [c[(c >= a) & (c < b)] for c in stim.digital]
        parts.append(m.advance(int(b), dig, stim.analog, blocked))
    parts.append(m.drain(blocked))
    assert np.array_equal(np.concatenate(parts), whole)


@settings(max_examples=60, deadline=None)
@given(gaps=st.lists(st.integers(1, 400), min_size=1, max_size=40), g=st.integers(1, 12),
       preload=st.sampled_from([0, (1 << 40) - 3000, (1 << 60) - 3000]))
def test_edge_gets_the_cycle_the_pin_changed(gaps, g, preload):
    changes = np.cumsum(np.maximum(np.asarray(gaps), g))   # every level lasts >= G cycles
    cfg = CoreConfig(n_digital=1, n_analog=0)
    stim = Stimulus(int(changes[-1]) + 50, [changes], [0],
                    registers={"GlitchFilterTicks": g, "TimestampPreload": preload})
    d = W.decode(CaptureModel(cfg).run(stim))
    assert np.array_equal(d.edges[0].tick, preload + changes)
    assert np.array_equal(d.edges[0].level, (np.arange(changes.size) + 1) % 2)
    assert np.array_equal(d.edges[0].seq, np.arange(changes.size) & W.SEQ_MASK)


@pytest.mark.parametrize("g", [1, 2, 5, 16])
def test_glitch_filter_threshold(g):
    cfg = CoreConfig(n_digital=2, n_analog=0)
    # channel 0: a pulse of G-1 cycles (dropped); channel 1: a pulse of exactly G (kept)
    stim = Stimulus(200, [np.array([50, 50 + g - 1]) if g > 1 else np.array([], np.int64),
                          np.array([50, 50 + g])], [0, 0], registers={"GlitchFilterTicks": g})
    d = W.decode(CaptureModel(cfg).run(stim))
    assert len(d.edges[0]) == 0
    assert d.edges[1].tick.tolist() == [50, 50 + g]


def _stalled(seed: int, blocked: np.ndarray | None):
    rng = np.random.default_rng(seed)
    cfg = CoreConfig(n_digital=3, n_analog=2, fifo_depth=16)
    n = 20_000
    # levels last >= 10 cycles, so without back-pressure nothing is ever dropped
    dig = [c[c < n] for c in (np.cumsum(rng.integers(10, 40, 900)) for _ in range(3))]
    stim = Stimulus(n, dig, [0, 0, 0], [AnalogInput(np.array([0]), np.array([7]))] * 2,
                    blocked, {"GlitchFilterTicks": 4, "AnalogPeriodTicks": 50,
                              "HeartbeatPeriodTicks": 1000})
    return cfg, stim


def test_events_in_equal_events_out_plus_dropped():
    cfg, free = _stalled(3, None)
    cfg, stalled = _stalled(3, np.array([[2000, 9000], [12000, 12500]]))
    ref = W.decode(CaptureModel(cfg).run(free))
    m = CaptureModel(cfg)
    got = W.decode(m.run(stalled))
    n_ref = sum(len(e) for e in ref.edges.values()) + sum(len(a) for a in ref.analog.values())
    n_got = sum(len(e) for e in got.edges.values()) + sum(len(a) for a in got.analog.values())
    assert ref.dropped_events == 0 and got.dropped_events > 0
    assert n_got + got.dropped_events == n_ref
    assert m.read("DroppedEvents") == got.dropped_events
    assert m.read("OverflowSticky") == 1


def test_overflow_record_precedes_every_later_event_and_names_the_first_drop():
    cfg, stalled = _stalled(4, np.array([[2000, 9000]]))
    cfg, free = _stalled(4, None)
    words = CaptureModel(cfg).run(stalled)
    tags = W.tags(words)
    ovf = np.flatnonzero(tags == W.TAG_OVERFLOW)
    assert ovf.size >= 1
    assert np.all(tags[ovf + 1] == W.TAG_HEARTBEAT)     # the record's heartbeat follows
    d = W.decode(words)
    ref = W.decode(CaptureModel(cfg).run(free))
    # the first dropped event is the earliest reference event missing from the stalled stream
    missing = []
    for ch, e in ref.edges.items():
        missing.extend(sorted(set(e.tick.tolist()) - set(d.edges[ch].tick.tolist())))
    for ch, a in ref.analog.items():
        missing.extend(sorted(set(a.tick.tolist()) - set(d.analog[ch].tick.tolist())))
    assert d.overflows.first_tick[0] == min(missing)
    assert d.overflows.end_tick[0] >= max(t for t in missing if t < d.overflows.end_tick[0])


def test_credit_limits_delivery_and_the_rest_follows():
    cfg, stim = _stalled(5, None)
    whole = CaptureModel(cfg).run(stim)
    m = CaptureModel(cfg)
    m.arm(stim.registers, stim.initial_levels)
    part = m.advance(5000, [c[c < 5000] for c in stim.digital], stim.analog, credit=40)
    assert part.size == 40
    rest = m.advance(stim.n_cycles, [c[c >= 5000] for c in stim.digital], stim.analog)
    tail = m.drain()
    got = np.concatenate([part, rest, tail])
    # with the output held back, the 16-word FIFO overflowed: the stream differs but decodes
    d = W.decode(got)
    assert d.dropped_events == m.read("DroppedEvents") > 0
    assert whole.size > got.size


def test_bad_stimulus_errors_name_the_field():
    cfg = CoreConfig()
    with pytest.raises(StimulusError, match="NoSuchRegister"):
        CaptureModel(cfg).run(Stimulus(10, registers={"NoSuchRegister": 1}))
    with pytest.raises(StimulusError, match="digital\\[1\\]"):
        CaptureModel(cfg).run(Stimulus(10, [np.array([1]), np.array([5, 3])]))
    with pytest.raises(StimulusError, match="n_digital"):
        CoreConfig(n_digital=17)
    with pytest.raises(StimulusError, match="TimestampPreload"):
        CaptureModel(cfg).run(Stimulus(10, writes=[(3, "TimestampPreload", 5)]))

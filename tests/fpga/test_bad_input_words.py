"""Damaged capture streams: a real stream (overflow records, wraps, live register writes) with
random bit flips and random chunk splits decodes in chunks exactly as in one piece, raises
nothing, and locates every word whose tag the damage made invalid. (``bench/fuzz.py`` runs the
same checks on 3 × 10⁶ words.)"""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from orbitrig.fpga import words as W
from orbitrig.fpga.model import CaptureModel
from tests.fpga.conftest import random_stimulus
from tests.fpga.test_words import _same


@settings(max_examples=60, deadline=None)
@given(st.integers(0, 2**31 - 1),
       st.lists(st.tuples(st.integers(0, 10**9), st.integers(0, 63)), max_size=40),
       st.lists(st.integers(1, 10**9), max_size=12))
def test_damaged_streams_decode_the_same_in_any_chunks(seed, flips, cuts):
    cfg, stim = random_stimulus(np.random.default_rng(seed), n_cycles=4000)
    words = CaptureModel(cfg).run(stim)
    if words.size == 0:
        return
    for pos, bit in flips:
        words[pos % words.size] ^= np.uint64(1) << np.uint64(bit)
    whole = W.decode(words)
    tags = W.tags(words)
    assert set(np.flatnonzero((tags == 0) | (tags > 5)).tolist()) <= set(whole.invalid.tolist())
    dec = W.StreamDecoder()
    bounds = [0, *sorted({c % words.size for c in cuts} - {0}), words.size]
    parts = [dec.feed(words[a:b]) for a, b in zip(bounds[:-1], bounds[1:])]
    last = dec.finish()
    _same(W.merge(parts + ([last] if last else [])), whole)
    # every anomaly names a word of the stream and a known kind
    an = whole.anomalies
    assert np.all((an.pos >= 0) & (an.pos < words.size))
    assert np.all((an.kind >= 1) & (an.kind < len(W.ANOMALY_KINDS)))


def _stalled_stream() -> np.ndarray:
    from orbitrig.fpga.model import CoreConfig, Stimulus
    n = 400
    ready = np.ones(n + 200, bool)
    ready[36:236] = False     # a host stall of 3 heartbeat periods: the FIFO (4 words) overflows
    dig = [np.array([5, 40, 43, 46, 49, 52, 55, 200]), np.array([5]), np.array([5])]
    stim = Stimulus(n, dig, [0, 0, 0], [], ready,
                    {"GlitchFilterTicks": 2, "HeartbeatPeriodTicks": 64, "AnalogPeriodTicks": 0})
    return CaptureModel(CoreConfig(3, 0, 80_000_000, 4)).run(stim)


def test_an_overflow_is_not_reported_as_a_stall_but_a_missing_heartbeat_is():
    words = _stalled_stream()
    d = W.decode(words, heartbeat_period_ticks=64)
    assert len(d.overflows) == 1
    tags = W.tags(words)
    rec = int(np.flatnonzero(tags == W.TAG_OVERFLOW)[0])
    # the periodic heartbeat that waited during the stall comes right after the record's
    assert tags[rec + 1] == tags[rec + 2] == W.TAG_HEARTBEAT
    assert len(d.anomalies_of("stall")) == 0
    later = np.flatnonzero(tags == W.TAG_HEARTBEAT)
    later = later[later > rec + 2]
    gone = np.delete(words, later[:2])         # two heartbeats lost: that is a stall
    assert len(W.decode(gone, heartbeat_period_ticks=64).anomalies_of("stall")) == 1

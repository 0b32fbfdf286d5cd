"""The word codec: round trips, chunk splitting, invalid words, timestamp extension."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from orbitrig.fpga import words as W
from orbitrig.fpga.errors import DecodeError
from orbitrig.fpga.model import CaptureModel
from tests.fpga.conftest import random_stimulus


def _stream(seed: int = 7, n: int = 6000) -> np.ndarray:
    cfg, stim = random_stimulus(np.random.default_rng(seed), n_cycles=n, fifo_depth=3)
    return CaptureModel(cfg).run(stim)


def _same(a: W.Decoded, b: W.Decoded) -> None:
    assert a.n_words == b.n_words
    assert a.edges.keys() == b.edges.keys() and a.analog.keys() == b.analog.keys()
    for c in a.edges:
        for f in ("tick", "level", "seq"):
            assert np.array_equal(getattr(a.edges[c], f), getattr(b.edges[c], f))
    for c in a.analog:
        assert np.array_equal(a.analog[c].tick, b.analog[c].tick)
        assert np.array_equal(a.analog[c].code, b.analog[c].code)
    for t in ("heartbeats", "overflows", "headers", "anomalies"):
        ta, tb = getattr(a, t), getattr(b, t)
        for k in ta.columns:
            assert np.array_equal(ta.columns[k], tb.columns[k]), (t, k)
    assert np.array_equal(a.invalid, b.invalid)


@settings(max_examples=80, deadline=None)
@given(st.lists(st.tuples(st.integers(0, 2), st.integers(0, 1), st.integers(1, 1 << 38)),
                min_size=1, max_size=200),
       st.integers(0, (1 << 60) - 1))
def test_edge_round_trip(events, start):
    ch = np.asarray([e[0] for e in events])
    lv = np.asarray([e[1] for e in events])
    ticks = start + np.cumsum([e[2] for e in events])
    seq = np.zeros(len(events), np.int64)
    for c in range(3):
        seq[ch == c] = np.arange(np.sum(ch == c))
    words = np.concatenate(([W.encode_header(3, 0, 80_000_000)], W.encode_heartbeat([start]),
                            W.encode_edges(ch, lv, seq, ticks)))
    d = W.decode(words)
    for c in range(3):
        assert np.array_equal(d.edges[c].tick, ticks[ch == c])
        assert np.array_equal(d.edges[c].level, lv[ch == c])
    assert d.n_invalid == 0 and len(d.anomalies) == 0


@settings(max_examples=40, deadline=None)
@given(st.lists(st.integers(-32768, 32767), min_size=1, max_size=50), st.integers(0, 3))
def test_analog_round_trip(codes, ch):
    ticks = 1000 + 7 * np.arange(len(codes))
    words = np.concatenate(([W.encode_header(1, 4, 80_000_000)], W.encode_heartbeat([1000]),
                            W.encode_analog(ch, codes, ticks)))
    d = W.decode(words)
    assert d.analog[ch].code.tolist() == codes
    assert np.array_equal(d.analog[ch].tick, ticks)


@settings(max_examples=40, deadline=None)
@given(st.lists(st.integers(1, 5999), max_size=12))
def test_streaming_chunks_split_anywhere_equal_whole(cuts):
    words = _stream()
    whole = W.decode(words)
    dec = W.StreamDecoder()
    bounds = [0, *sorted(set(cuts)), words.size]
    parts = [dec.feed(words[a:b]) for a, b in zip(bounds[:-1], bounds[1:])]
    last = dec.finish()
    _same(W.merge(parts + ([last] if last else [])), whole)


@settings(max_examples=25, deadline=None)
@given(st.lists(st.integers(1, 8 * 4000 - 1), max_size=10))
def test_byte_chunks_split_inside_words(cuts):
    words = _stream(n=4000)
    raw = words.astype("<u8").tobytes()
    dec = W.StreamDecoder()
    bounds = [0, *sorted(set(cuts)), len(raw)]
    parts = [dec.feed(raw[a:b]) for a, b in zip(bounds[:-1], bounds[1:])]
    last = dec.finish()
    _same(W.merge(parts + ([last] if last else [])), W.decode(words))


@settings(max_examples=100, deadline=None)
@given(st.lists(st.integers(0, (1 << 64) - 1), max_size=300), st.integers(0, 300))
def test_random_words_never_raise_and_invalids_are_located(values, cut):
    words = np.asarray(values, dtype=np.uint64)
    d = W.decode(words)
    tags = W.tags(words)
    bad_tag = np.flatnonzero((tags == 0) | (tags > 5))
    assert set(bad_tag.tolist()) <= set(d.invalid.tolist())
    assert np.all((d.invalid >= 0) & (d.invalid < max(words.size, 1)))
    n_ok = sum(len(e) for e in d.edges.values()) + sum(len(a) for a in d.analog.values()) \
        + len(d.heartbeats) + len(d.headers) + int(np.sum(tags == W.TAG_OVERFLOW))
    assert n_ok + d.n_invalid == words.size
    dec = W.StreamDecoder()
    parts = [dec.feed(words[:cut]), dec.feed(words[cut:])]
    last = dec.finish()
    assert W.merge(parts + ([last] if last else [])).invalid.tolist() == d.invalid.tolist()


def test_specific_invalid_words():
    words = np.concatenate(([W.encode_header(2, 1, 80_000_000)], W.encode_heartbeat([10]), [
        np.uint64(0),                                        # all zero
        np.uint64(0x7 << 60),                                # unknown tag
        W.encode_header(2, 1, 80_000_000) | np.uint64(1),    # reserved header bit
        W.encode_edges(3, 1, 0, 20)[()],                     # channel >= N = 2
        W.encode_analog(1, 5, 30)[()],                       # analog channel >= M = 1
    ], np.atleast_1d(W.encode_edges(1, 1, 0, 40))))
    d = W.decode(words)
    assert d.invalid.tolist() == [2, 3, 4, 5, 6]
    assert d.edges[1].tick.tolist() == [40]


def test_timestamps_extend_across_both_wraps():
    for start in ((1 << 40) - 100, (1 << 60) - 100):
        ticks = start + np.arange(0, 1000, 10)
        words = np.concatenate(([W.encode_header(1, 0, 80_000_000)], W.encode_heartbeat([start]),
                                W.encode_edges(0, np.arange(100) % 2, np.arange(100), ticks)))
        assert np.array_equal(W.decode(words).edges[0].tick, ticks)


def test_anomalies_missing_edges_backwards_stall_and_unanchored():
    words = np.concatenate((
        [W.encode_header(1, 0, 80_000_000)], W.encode_heartbeat([0]),
        W.encode_edges(0, [1, 0], [0, 1], [100, 200]),
        W.encode_edges(0, [1], [5], [300]),                 # seq 2..4 missing
        W.encode_edges(0, [0], [6], [250]),                 # earlier than 300
        W.encode_heartbeat([100_000]),                      # 100 000 ticks after 0
        W.encode_overflow([3], [1000]),                     # no heartbeat follows
        W.encode_edges(0, [1], [7], [100_500]),
    ))
    d = W.decode(words, heartbeat_period_ticks=10_000)
    miss = d.anomalies_of("missing_edges")
    assert miss.count.tolist() == [3] and miss.tick_start.tolist() == [200]
    assert d.anomalies_of("edge_backwards").tick_end.tolist() == [250]
    assert d.anomalies_of("stall").tick_end.tolist() == [100_000]
    assert len(d.anomalies_of("overflow_unanchored")) == 1
    assert d.overflows.count.tolist() == [3]


def test_words_before_any_heartbeat_are_flagged():
    d = W.decode(W.encode_edges(0, [1], [0], [77]))
    assert len(d.anomalies_of("no_anchor")) == 1
    assert d.edges[0].tick.tolist() == [77]


def test_not_words_is_a_decode_error():
    with pytest.raises(DecodeError, match="uint64"):
        W.decode(np.zeros(3, np.float32))
    with pytest.raises(DecodeError):
        W.decode("hello")


@pytest.mark.parametrize("seed", range(12))
def test_two_segment_parallel_decode_equals_sequential(seed, monkeypatch):
    rng = np.random.default_rng(seed)
    cfg, stim = random_stimulus(rng, n_cycles=8000, fifo_depth=int(rng.choice([3, 64])))
    stim.registers["HeartbeatPeriodTicks"] = int(rng.integers(20, 200))
    words = CaptureModel(cfg).run(stim)
    if seed % 3 == 0:   # corrupt a few words: invalid tags, flipped timestamp and seq bits
        idx = rng.integers(0, words.size, 6)
        words[idx] ^= (np.uint64(1) << rng.integers(0, 64, 6).astype(np.uint64))
    dec = W.StreamDecoder(stim.registers["HeartbeatPeriodTicks"])
    serial = W.merge([dec.feed(words[a:a + 500]) for a in range(0, words.size, 500)])
    monkeypatch.setattr(W, "_PARALLEL_MIN_WORDS", 0)
    par_dec = W.StreamDecoder(stim.registers["HeartbeatPeriodTicks"])
    par = par_dec.feed(words)
    assert W._split_point(words) > 0
    _same(par, serial)
    assert np.array_equal(par_dec.state, dec.state)

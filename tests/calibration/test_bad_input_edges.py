"""Damaged edge arrays (what a corrupted stream decodes to): the cleaning never raises, always
returns edges in strict time order with sequence numbers in range, and with them the numbering
of the edges either works or says what is wrong (``EdgeDataError``); real edges survive damage
to their neighbours."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from orbitrig.calibration.errors import EdgeDataError
from orbitrig.calibration.sequence import SEQ_MOD, clean_edges, count_edges, time_order


@settings(max_examples=150, deadline=None)
@given(st.lists(st.integers(-(1 << 62), 1 << 62), max_size=300))
def test_time_order_is_a_longest_increasing_subsequence(values):
    t = np.asarray(values, dtype=np.int64)
    keep = time_order(t)
    kept = t[keep]
    assert np.all(np.diff(kept) > 0)
    # maximal: the quadratic longest-increasing-subsequence length agrees
    best = [1] * t.size
    for i in range(t.size):
        for j in range(i):
            if t[j] < t[i]:
                best[i] = max(best[i], best[j] + 1)
    assert kept.size == (max(best) if best else 0)


@settings(max_examples=150, deadline=None)
@given(st.integers(0, 2**31 - 1), st.integers(20, 400),
       st.lists(st.tuples(st.integers(0, 10**6), st.sampled_from(["tick", "seq", "level"]),
                          st.integers(0, 62)), max_size=12))
def test_damaged_edges_are_cleaned_and_numbered_or_refused(seed, n, damage):
    rng = np.random.default_rng(seed)
    tick = np.cumsum(rng.integers(9_000, 11_000, n)).astype(np.int64)
    level = (np.arange(n) % 2).astype(np.uint8)
    seq = (np.arange(n) % SEQ_MOD).astype(np.int64)
    for pos, field, bit in damage:
        i = pos % n
        if field == "tick":
            tick[i] ^= np.int64(1) << np.int64(bit)
        elif field == "seq":
            seq[i] ^= 1 << (bit % 15)
        else:
            level[i] ^= 1
    c = clean_edges(tick, level, seq)
    assert np.all(np.diff(c.tick) > 0)
    assert c.tick.size == c.level.size == c.seq.size == int(c.keep.sum())
    assert np.all((c.seq >= 0) & (c.seq < SEQ_MOD))
    # real edges away from the damage survive where the damage is sparse (at most one field
    # in ten edges): a run of damaged timestamps that outnumbers the real edges around it
    # (possible in a 20-edge channel) can win the time-order choice, as it would by any rule
    hit = {pos % n for pos, _, _ in damage}
    near = hit | {h + 1 for h in hit} | {h - 1 for h in hit}
    untouched = np.setdiff1d(np.arange(n), sorted(near))
    if untouched.size and len(damage) <= n // 10:
        assert np.isin(tick[untouched], c.tick).mean() > 0.9
    try:
        ec = count_edges(c.tick, c.level, c.seq)
    except EdgeDataError:
        return
    assert np.all(np.diff(ec.count) >= 1)


def test_nothing_to_clean_is_returned_unchanged():
    t = np.arange(0, 10_000 * 50, 10_000, dtype=np.int64)
    c = clean_edges(t, (np.arange(50) % 2).astype(np.uint8), np.arange(50))
    assert c.keep.all() and c.glitch_pulses == c.out_of_order == c.repaired == 0
    assert np.array_equal(c.tick, t)


def test_too_few_edges_is_an_edge_data_error():
    with pytest.raises(EdgeDataError, match="1 edges"):
        count_edges(np.array([5], np.int64))

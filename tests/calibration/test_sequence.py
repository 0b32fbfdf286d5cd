"""Edge numbering: missing edges from sequence numbers, timing and level parity."""

from __future__ import annotations

import numpy as np
import pytest

from orbitrig.calibration.errors import EdgeDataError
from orbitrig.calibration.sequence import (
    GLITCH_FRACTION,
    JUMP_FACTOR,
    LocalPeriod,
    clean_edges,
    count_edges,
    local_period,
)


def _stream(n=5000, seed=3):
    rng = np.random.default_rng(seed)
    dt = 13000 * (1 + 0.1 * np.sin(np.arange(n) * 2 * np.pi / 16)) + rng.normal(0, 50, n)
    tick = np.cumsum(dt).astype(np.int64)
    level = (np.arange(n) % 2).astype(np.uint8)
    seq = (np.arange(n) % (1 << 15)).astype(np.uint16)
    return tick, level, seq


def test_no_gap_counts_every_edge():
    tick, level, seq = _stream()
    ec = count_edges(tick, level, seq)
    assert np.array_equal(ec.count, np.arange(tick.size))
    assert ec.n_missing == 0 and len(ec.runs()) == 1


@pytest.mark.parametrize("use_seq", [True, False])
@pytest.mark.parametrize("lost", [1, 2, 7, 300])
def test_missing_edges_are_counted(use_seq, lost):
    tick, level, seq = _stream()
    keep = np.ones(tick.size, bool)
    keep[2000:2000 + lost] = False
    ec = count_edges(tick[keep], level[keep], seq[keep] if use_seq else None)
    assert np.array_equal(ec.count, np.flatnonzero(keep))
    assert ec.n_missing == lost and len(ec.runs()) == 2
    assert ec.exact[1] or not use_seq


def test_sequence_numbers_resolve_a_gap_longer_than_their_wrap():
    tick, level, seq = _stream(n=80000)
    keep = np.ones(tick.size, bool)
    keep[10000:10000 + 40000] = False          # 40 000 edges: more than 2^15
    ec = count_edges(tick[keep], level[keep], seq[keep])
    assert np.array_equal(ec.count, np.flatnonzero(keep))
    assert ec.exact[1]


def test_count_starts_at_the_first_sequence_number():
    tick, level, seq = _stream()
    ec = count_edges(tick[5:], level[5:], seq[5:])
    assert ec.count[0] == 5


def test_non_increasing_ticks_are_refused():
    tick, level, seq = _stream()
    tick[100] = tick[99]
    with pytest.raises(EdgeDataError, match="edge 100"):
        count_edges(tick, level, seq)


def _intervals(n, seed, kind):
    """Edge intervals (ticks): steady with a signature-like wobble, with gaps, with glitches, or
    a run-up (the period halving over the recording)."""
    rng = np.random.default_rng(seed)
    dt = (13000 * (1 + 0.04 * np.sin(np.arange(n) * 2 * np.pi / 48))
          + rng.normal(0, 60, n)).astype(np.int64)
    if kind == "gaps":
        dt[rng.integers(0, n, n // 300)] *= rng.integers(2, 6, n // 300)
    elif kind == "glitches":
        dt[rng.integers(0, n, n // 200)] //= 25
    elif kind == "run-up":
        dt = (dt * np.linspace(2.0, 1.0, n)).astype(np.int64)
    return dt


@pytest.mark.parametrize("kind", ["steady", "gaps", "glitches", "run-up"])
@pytest.mark.parametrize("n", [40, 700, 20000])
def test_local_period_decisions_equal_the_running_median(kind, n):
    """LocalPeriod decides threshold tests from running bounds and computes medians only where
    they cannot decide: every decision and every value asked for equals local_period's."""
    dt = _intervals(n, n, kind)
    ref = local_period(dt)
    lp = LocalPeriod(dt)
    assert np.all(lp.lo <= ref) and np.all(ref <= lp.hi)
    for factor in (JUMP_FACTOR, 1.5, GLITCH_FRACTION):
        assert np.array_equal(lp.exceeds(dt, factor), dt > factor * ref)
        assert np.array_equal(lp.below(dt, factor), dt < factor * ref)
    # a value exactly at the threshold: the exact median decides
    at = factor * ref
    assert np.array_equal(lp.exceeds(at, factor), at > factor * ref)
    i = np.random.default_rng(0).integers(0, n, 200)
    assert np.array_equal(lp.at(i), ref[i])


def test_the_period_measured_while_cleaning_is_the_one_counting_uses():
    tick, level, seq = _stream(n=20000)
    c = clean_edges(tick, level, seq)
    assert c.period is not None and c.period.size == tick.size - 1
    assert np.array_equal(count_edges(c.tick, c.level, c.seq, period=c.period).count,
                          count_edges(c.tick, c.level, c.seq).count)

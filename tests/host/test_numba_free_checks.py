"""The acquisition's live edge checks without numba: the numpy interval scan and the
bisect search of the time order give what the compiled ones give."""

from __future__ import annotations

import numpy as np
import pytest

from orbitrig.calibration import sequence as S
from orbitrig.host import edge_checks as E

pytestmark = pytest.mark.skipif(E.numba is None, reason="compares with numba's compiled passes")


@pytest.mark.parametrize("seed", range(40))
def test_interval_scan(seed):
    rng = np.random.default_rng(seed)
    n = int(rng.integers(2, 400))
    ticks = np.cumsum(rng.integers(1, 120, n)).astype(np.int64)
    seq = (np.cumsum(rng.integers(0, 3, n)) & 0x7FFF).astype(np.int64)
    if seed % 3 == 0:
        seq[-n // 2:] += 0x7FF0            # wraps of the 15-bit sequence number
        seq &= 0x7FFF
    short, long_ = float(rng.uniform(2, 20)), float(rng.uniform(60, 150))
    a = E._scan(ticks, seq, short, long_, 16)
    b = E._scan_numpy(ticks, seq, short, long_, 16)
    assert a[0].tolist() == b[0].tolist() and a[1].tolist() == b[1].tolist()
    assert a[2] == b[2]


@pytest.mark.parametrize("seed", range(40))
def test_longest_increasing(seed):
    rng = np.random.default_rng(seed)
    t = np.cumsum(rng.integers(-2, 10, int(rng.integers(1, 500)))).astype(np.int64)
    k = int(rng.integers(0, 5))
    t[rng.integers(0, t.size, k)] += rng.integers(-10_000, 10_000, k)
    assert S._longest_increasing(t).tolist() == S._longest_increasing_bisect(t).tolist()

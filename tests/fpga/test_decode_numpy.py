"""The decoder's numpy passes (used where numba is missing) give exactly what the compiled passes
give: every array, table, counter and anomaly, in order, whole or fed in chunks, on healthy,
faulty, damaged and random streams."""

from __future__ import annotations

import types
from functools import partial
from pathlib import Path

import numpy as np
import pytest

from orbitrig.fpga import decode_kernels as K
from orbitrig.fpga import decode_numpy as DN
from orbitrig.fpga import words as W
from orbitrig.sim.emulation import generate_words
from orbitrig.sim.scenario import Scenario

PAPER = (Path(__file__).resolve().parents[2] / "examples" / "paper-bench.toml").read_text()

pytestmark = pytest.mark.skipif(not K.COMPILED, reason="compares with numba's compiled passes")

NUMPY = types.SimpleNamespace(histogram=DN.histogram, extend=K.extend,
                              decode=partial(DN.decode, scalar=getattr(K.decode, "py_func",
                                                                       K.decode)))


def _flat(d: W.Decoded) -> dict:
    out: dict = {"n": d.n_words, "invalid": d.invalid.tolist()}
    for c, e in d.edges.items():
        out[f"edge{c}"] = (e.tick.tolist(), e.level.tolist(), e.seq.tolist())
    for c, a in d.analog.items():
        out[f"analog{c}"] = (a.tick.tolist(), a.code.tolist())
    for name in ("heartbeats", "overflows", "headers", "anomalies"):
        out[name] = {k: v.tolist() for k, v in getattr(d, name).columns.items()}
    return out


def _decode(monkeypatch, kernels, words, hb, chunks):
    monkeypatch.setattr(W, "_kernels", lambda: kernels)
    if not chunks:
        return _flat(W.decode(words, hb))
    dec = W.StreamDecoder(hb)
    parts = [dec.feed(c) for c in np.array_split(words, chunks)]
    last = dec.finish()
    return _flat(W.merge(parts + ([last] if last is not None else [])))


def _same(monkeypatch, words, hb=800_000, chunks=0):
    a = _decode(monkeypatch, K, words, hb, chunks)
    b = _decode(monkeypatch, NUMPY, words, hb, chunks)
    assert a.keys() == b.keys()
    for k in a:
        assert a[k] == b[k], k


FAULTS = {
    "healthy": "",
    "host_stall": "[faults.host_stall]\nat_s = 0.05\nduration_s = 0.03\n",
    "corrupt_flip": '[faults.corrupt_words]\nfirst_word = 500\ncount = 200\nspacing = 53\n'
                    'mode = "flip"\nseed = 3\n',
    "corrupt_zero": "[faults.corrupt_words]\nfirst_word = 10\ncount = 50\nspacing = 7\n",
    "preload_2_40": "[faults.counter_preload]\nstart_tick = 1099511527776\n",
    "preload_2_60": "[faults.counter_preload]\nstart_tick = 1152921504506846976\n",
    "dropout": '[faults.sensor_dropout]\nsensor = "s0"\nat_s = 0.05\nduration_s = 0.03\n',
}


@pytest.fixture(scope="module")
def streams() -> dict[str, np.ndarray]:
    return {name: generate_words(Scenario.from_text(PAPER.replace("[run]", f"{extra}\n[run]", 1),
                                                    f"<{name}>"), 0.15)
            for name, extra in FAULTS.items()}


@pytest.mark.parametrize("name", list(FAULTS))
@pytest.mark.parametrize("hb, chunks", [(0, 0), (800_000, 0), (800_000, 7)])
def test_scenario_streams(monkeypatch, streams, name, hb, chunks):
    _same(monkeypatch, streams[name], hb, chunks)


@pytest.mark.parametrize("seed", range(12))
def test_damaged_and_random_streams(monkeypatch, streams, seed):
    rng = np.random.default_rng(seed)
    w = streams["healthy"].copy()
    k = int(rng.integers(1, 300))
    idx = rng.integers(0, w.size, k)
    w[idx] = rng.integers(0, 1 << 63, k, dtype=np.uint64) * np.uint64(1 + seed % 2)
    if seed % 3 == 0:                    # a second run (re-armed: a header in the middle)
        w = np.concatenate([w, w[: int(rng.integers(10, 5000))]])
    if seed % 4 == 0:                    # nothing but noise: almost every word is special
        w = rng.integers(0, np.iinfo(np.uint64).max, 3000, dtype=np.uint64, endpoint=True)
    _same(monkeypatch, w, 800_000 if seed % 2 else 0, 0 if seed % 5 else 5)


def test_more_anomalies_than_the_buffer_holds(monkeypatch, streams):
    # every edge's sequence number broken: thousands of anomalies, drained 1024 at a time
    w = streams["healthy"].copy()
    edge = (w >> np.uint64(60)) == 2
    w[edge] ^= np.uint64(1 << 41)
    w[edge.nonzero()[0][::2]] ^= np.uint64(1 << 42)
    _same(monkeypatch, w)
    d = W.decode(w, 800_000)
    assert len(d.anomalies) > 2000


def test_histogram_and_last_header(streams):
    w = np.concatenate([streams["healthy"], streams["healthy"][:100]])
    for lo, hi in [(0, w.size), (5, w.size - 3), (0, 0), (w.size - 50, w.size)]:
        h1, h2 = np.zeros(256, np.int64), np.zeros(256, np.int64)
        assert K.histogram(w, lo, hi, h1) == DN.histogram(w, lo, hi, h2)
        assert (h1 == h2).all()

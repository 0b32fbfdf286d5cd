"""Decoding speed of a realistic capture stream, as a ratio to a memory copy of the same buffer.

The stream is the paper's bench at 500 rpm (3 sensors, 768 edges per revolution each, both
edges of channel A; 2 probes at 50 kHz; heartbeats every 10 ms), made by the capture-core model
from ideal edge times with 1 % speed ripple: about 119 200 words per second of capture, so the
default 20.5 M words is ~172 s of capture. Both the decode and the copy allocate their outputs;
each figure is the best of --repeat runs in this process.

    python bench/decode.py [--words N] [--repeat K] [--json]
"""

from __future__ import annotations

import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from bench._common import best_of, parser, report  # noqa: E402
from orbitrig.fpga import words as W  # noqa: E402
from orbitrig.fpga.model import CaptureModel, CoreConfig  # noqa: E402

CLOCK = 80_000_000
EDGES_PER_REV = 768
WORDS_PER_S = 3 * EDGES_PER_REV * 500 / 60 + 2 * 50_000 + 100


def realistic_stream(n_words: int, seed: int = 1) -> np.ndarray:
    """Words of the paper-rate bench lasting long enough to give about n_words."""
    duration = n_words / WORDS_PER_S
    rng = np.random.default_rng(seed)
    model = CaptureModel(CoreConfig(n_digital=3, n_analog=2, clock_hz=CLOCK))
    model.arm()
    parts = []
    step = 1.0
    phase = rng.uniform(0, 2 * np.pi)
    t_end = 0.0
    while t_end < duration:
        t0, t_end = t_end, min(t_end + step, duration)
        n = int(t_end * CLOCK)
        changes = []
        for k in range(3):
            # angle of the shaft: 500 rpm with a 1 % once-per-revolution speed ripple
            rev = np.arange(np.ceil(t0 * 500 / 60 * EDGES_PER_REV),
                            np.ceil(t_end * 500 / 60 * EDGES_PER_REV) + 1) / EDGES_PER_REV
            rev = rev + k / 3
            t = rev * 60 / 500 + 0.01 / (2 * np.pi * 500 / 60) * np.sin(2 * np.pi * rev + phase)
            c = np.ceil(t * CLOCK).astype(np.int64)
            changes.append(np.unique(c[(c >= model.now) & (c < n)]))
        parts.append(model.advance(n, changes, [lambda tk: (tk // 1600 % 2000 - 1000)] * 2))
    parts.append(model.drain())
    return np.concatenate(parts)


def main() -> None:
    p = parser(__doc__.splitlines()[0])
    p.add_argument("--words", type=int, default=20_500_000, help="stream length (default 20.5 M)")
    p.add_argument("--repeat", type=int, default=5, help="runs of each (default 5)")
    args = p.parse_args()
    t0 = time.perf_counter()
    words = realistic_stream(args.words)
    t_gen = time.perf_counter() - t0
    W.decode(words[:100_000])                     # compile and warm up
    t_dec = best_of(lambda: W.decode(words), args.repeat)
    t_copy = best_of(lambda: words.copy(), args.repeat)
    d = W.decode(words)
    ok = d.n_invalid == 0 and d.dropped_events == 0 and len(d.anomalies) == 0
    results = {"words": int(words.size), "decode_s": round(t_dec, 4), "memcpy_s": round(t_copy, 4),
           "decode_vs_memcpy": round(t_dec / t_copy, 2),
           "mwords_per_s": round(words.size / t_dec / 1e6, 1),
           "edges": int(sum(len(e) for e in d.edges.values())),
           "analog": int(sum(len(a) for a in d.analog.values())), "clean_stream": ok}
    report(results, args.json, [
        f"stream: {words.size} words ({words.size / WORDS_PER_S:.0f} s at the paper's rate), "
        f"generated in {t_gen:.1f} s",
        f"decode {t_dec * 1e3:.1f} ms, memcpy {t_copy * 1e3:.1f} ms: ratio {t_dec / t_copy:.2f} "
        f"(target <= 3), {words.size / t_dec / 1e6:.0f} M words/s"])


if __name__ == "__main__":
    main()

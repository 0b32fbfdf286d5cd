"""Fuzz the stream decoder with at least 10^6 random words in random chunk splits.

Three corpora: uniformly random 64-bit words; a real capture stream with random bit flips; and
words with valid tags but random fields. Each is fed to `StreamDecoder` in random chunks (word
arrays and raw bytes split inside words). Checked for every corpus: nothing but the codec's
documented errors is raised (none is expected for word input), every word is accounted for
(decoded or invalid), every bad-tag word is located, and the chunked result equals the whole
decode.

    python bench/fuzz.py [--words N] [--seed S] [--json]
"""

from __future__ import annotations

import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from bench._common import parser, report  # noqa: E402
from bench.decode import realistic_stream  # noqa: E402
from orbitrig.fpga import words as W  # noqa: E402
from orbitrig.fpga.errors import FpgaError  # noqa: E402


def corpora(n: int, rng: np.random.Generator) -> dict[str, np.ndarray]:
    rand = rng.integers(0, 2**63, n, dtype=np.int64).view(np.uint64) ^ \
        (rng.integers(0, 2, n).astype(np.uint64) << np.uint64(63))
    real = realistic_stream(int(n * 1.05))[:n].copy()
    flips = rng.integers(0, n, n // 50)
    real[flips] ^= np.uint64(1) << rng.integers(0, 64, flips.size).astype(np.uint64)
    tagged = rng.integers(0, 2**60, n, dtype=np.int64).view(np.uint64) | (
        rng.integers(1, 6, n).astype(np.uint64) << np.uint64(60))
    return {"random": rand, "flipped_stream": real, "valid_tags": tagged}


def accounted(d: W.Decoded, words: np.ndarray) -> bool:
    tags = W.tags(words)
    n_ok = sum(len(e) for e in d.edges.values()) + sum(len(a) for a in d.analog.values()) \
        + len(d.heartbeats) + len(d.headers) + int(np.sum(tags == W.TAG_OVERFLOW))
    bad = np.flatnonzero((tags == 0) | (tags > 5))
    return n_ok + d.n_invalid == words.size and bool(np.isin(bad, d.invalid).all())


def same(a: W.Decoded, b: W.Decoded) -> bool:
    if a.edges.keys() != b.edges.keys() or a.analog.keys() != b.analog.keys():
        return False
    ok = all(np.array_equal(a.edges[c].tick, b.edges[c].tick) for c in a.edges)
    ok &= all(np.array_equal(a.analog[c].code, b.analog[c].code) for c in a.analog)
    ok &= np.array_equal(a.invalid, b.invalid)
    ok &= all(np.array_equal(a.anomalies.columns[k], b.anomalies.columns[k])
              for k in a.anomalies.columns)
    return bool(ok)


def main() -> None:
    p = parser(__doc__.splitlines()[0])
    p.add_argument("--words", type=int, default=1_000_000, help="words per corpus (default 10^6)")
    p.add_argument("--seed", type=int, default=2026)
    args = p.parse_args()
    rng = np.random.default_rng(args.seed)
    results: dict = {"words_per_corpus": args.words, "unexpected_exceptions": 0, "corpora": {}}
    lines = []
    for name, words in corpora(args.words, rng).items():
        t0 = time.perf_counter()
        errors = unexpected = 0
        try:
            whole = W.decode(words)
            dec = W.StreamDecoder()
            parts, i = [], 0
            while i < words.size:
                k = int(rng.integers(1, 50_000))
                parts.append(dec.feed(words[i:i + k]))
                i += k
            tail = dec.finish()
            chunked = W.merge(parts + ([tail] if tail else []))
            raw = words.astype("<u8").tobytes()
            bdec = W.StreamDecoder()
            bparts, j = [], 0
            while j < len(raw):
                k = int(rng.integers(1, 400_000))
                bparts.append(bdec.feed(raw[j:j + k]))
                j += k
            btail = bdec.finish()
            bytewise = W.merge(bparts + ([btail] if btail else []))
            ok = accounted(whole, words) and same(whole, chunked) and same(whole, bytewise)
        except FpgaError:
            errors += 1
            ok = False
        except Exception:  # noqa: BLE001 - counting what must never happen
            unexpected += 1
            ok = False
        dt = time.perf_counter() - t0
        results["unexpected_exceptions"] += unexpected
        results["corpora"][name] = {"ok": ok, "invalid_words": whole.n_invalid if ok else None,
                                    "anomalies": len(whole.anomalies) if ok else None,
                                    "documented_errors": errors, "seconds": round(dt, 2)}
        lines.append(f"{name:15s} {'ok ' if ok else 'FAIL'} invalid {whole.n_invalid:8d} "
                     f"anomalies {len(whole.anomalies):8d}  ({dt:.1f} s, 3 decodes)")
    results["all_ok"] = all(c["ok"] for c in results["corpora"].values())
    report(results, args.json, lines)
    sys.exit(0 if results["all_ok"] else 1)


if __name__ == "__main__":
    main()

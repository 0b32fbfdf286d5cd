"""Shared by the bench scripts: argument parsing, timing, the JSON last line, peak RSS."""

from __future__ import annotations

import argparse
import json
import os
import re
import resource
import sys
import time
from collections.abc import Callable, Iterable
from pathlib import Path

# as the orbitrig command does (host/cli/__init__.py): one BLAS thread, set before numpy loads
for _var in ("OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import numpy  # noqa: E402,F401
import scipy.linalg  # noqa: E402,F401
from threadpoolctl import threadpool_limits  # noqa: E402

# and for a bench that loaded numpy before importing this module
threadpool_limits(limits=1, user_api="blas")


def parser(description: str) -> argparse.ArgumentParser:
    """An argument parser with the common --json flag."""
    p = argparse.ArgumentParser(description=description)
    p.add_argument("--json", action="store_true",
                   help="print one JSON object of the results as the last line")
    return p


def best_of(fn: Callable[[], object], repeat: int) -> float:
    """Smallest wall time of `repeat` calls (s); the result of each call is dropped first."""
    best = float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        dt = time.perf_counter() - t0
        del out
        best = min(best, dt)
    return best


def peak_rss_mb() -> float:
    """Peak resident set size of this process so far (MiB)."""
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def report(results: dict, as_json: bool, lines: list[str]) -> None:
    """Print the human lines, then (with --json) the results as one JSON object."""
    for line in lines:
        print(line)
    if as_json:
        print(json.dumps(results))
    sys.stdout.flush()


#: the paper's bench as a scenario, and its word rate (3 sensors × 768 edges/rev at 500 rpm +
#: 2 probes at 50 kHz): 119 200 words/s
SCENARIO = Path(__file__).resolve().parents[1] / "examples" / "paper-bench.toml"
PAPER_RATE = 3 * 768 * 500 / 60 + 2 * 50_000


def scaled(k: float, where: Path) -> Path:
    """The paper scenario with k times its word rate (speed and analog rate × k)."""
    text = SCENARIO.read_text(encoding="utf-8")
    text = re.sub(r"^speed_rpm = .*$", f"speed_rpm = {500.0 * k}", text, count=1, flags=re.M)
    text = re.sub(r"^analog_rate_hz = .*$", f"analog_rate_hz = {50e3 * k}", text, count=1,
                  flags=re.M)
    p = where / f"paper-x{k:g}.toml"
    p.write_text(text, encoding="utf-8")
    return p


def kept_up(r: dict, seconds: float) -> bool:
    """A real-time step passed: nothing overflowed or was dropped, and the capture kept pace
    with the wall clock (at least 95 % of ``seconds`` captured, in at most 1.5 × ``seconds``
    + 1 s of wall time)."""
    kept_pace = r["capture_s"] >= 0.95 * seconds and r["wall_s"] <= seconds * 1.5 + 1.0
    return bool(r["overflow"] == 0 and r["dropped"] == 0 and kept_pace)


def real_time_steps(scales: Iterable[float], seconds: float, run_one: Callable[[float], dict],
                    label: Callable[[float], str], lines: list[str],
                    extra: Callable[[dict], str] = lambda r: "") -> tuple[float, dict | None]:
    """The real-time steps: ``run_one(k)`` for each scale k in order until one does not keep
    up (:func:`kept_up`), a report line for each (``label(k)``, the stream figures, then
    ``extra(r)``); the highest k passed and its results."""
    best_k, best = 0.0, None
    for k in scales:
        r = run_one(k)
        ok = kept_up(r, seconds)
        lines.append(f"{label(k)}: {r['stream_words_per_s'] / 1e6:.3f} M words/s "
                     f"({r['stream_words_per_s'] / PAPER_RATE:.1f}x paper), overflow "
                     f"{r['overflow']} (dropped {r['dropped']}), host FIFO peak "
                     f"{100 * r['fifo_peak']:.1f} %, capture {r['capture_s']:.2f} s in "
                     f"{r['wall_s']:.2f} s wall{extra(r)}: " + ("ok" if ok else "FAILED"))
        if not ok:
            break
        best_k, best = k, r
    return best_k, best


def rss_mb() -> float:
    """Current resident set size (MiB)."""
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024.0
    return float("nan")

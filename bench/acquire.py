"""bench/acquire.py [--json]: the highest word rate the host records through the emulated Session
with zero overflow, as a multiple of the paper's rate.

The paper's bench produces 3 sensors × 768 edges/rev × 500 rpm / 60 + 2 probes × 50 kHz
= 119 200 words/s (plus 100 heartbeats/s). The scenario ``examples/paper-bench.toml`` is scaled by
k (speed × k, analog rate × k: k times the words per second of capture) and recorded through the
operator's code path (``orbitrig.host.acquire.record`` on ``sim:``):

* fast pacing — the board runs as fast as the host reads: the throughput of emulator + host,
  against the emulator alone read by a bare loop (the baseline, measured in the same run);
* real-time pacing, k = 1, 5, 10, 20, 30, 40, …: the board runs on the wall clock like
  hardware and its core drops events when the host falls behind; the highest k recorded with
  zero overflow, while the capture kept pace with the wall clock, is the sustained rate
  (``rate_vs_paper``; target ≥ 20).

RSS growth is measured over a longer fast run: from a quarter of the run (once the caches, the
queue and the allocator's pools have filled) to its end; bounded memory means it stays near 0
however long the run.
"""

from __future__ import annotations

import sys
import tempfile
import threading
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from bench._common import PAPER_RATE, parser, report, rss_mb, scaled  # noqa: E402
from orbitrig.fpga.registers import DMA_FIFO_NAME  # noqa: E402
from orbitrig.host.acquire import configure, record  # noqa: E402
from orbitrig.host.rio import open_session  # noqa: E402



def emulator_only(scn: Path, seconds: float) -> float:
    """Words/s of the emulated board read by a bare loop (no decoding, no file)."""
    with open_session(f"sim:{scn}", pace="fast", duration_s=seconds) as b:
        configure(b, b.rig)
        f = b.fifos[DMA_FIFO_NAME]
        f.stop()
        f.configure(b.rig.capture.host_fifo_depth)
        f.start()
        b.write("Arm", 1)
        n = 0
        t0 = time.perf_counter()
        while True:
            rem = f.read(0, 0).elements_remaining
            if rem:
                n += len(f.read(min(rem, 1 << 17), 0).data)
            elif not b.read("Armed"):
                break
        return n / (time.perf_counter() - t0)


def recorded(scn: Path, out: Path, seconds: float, pace: str) -> dict:
    """One acquisition through the operator's code path; results of its summary."""
    s = record(f"sim:{scn}", out, resource_options={"pace": pace, "duration_s": seconds},
               duration_s=seconds, quiet=True, overwrite=True, handle_signals=False)
    out.unlink()
    return {"words": s.words, "wall_s": s.wall_s, "capture_s": s.duration_s,
            "words_per_s": s.words / s.wall_s, "stream_words_per_s": s.words / s.duration_s,
            "reader_cpu_s": s.cpu_s["reader"], "recorder_cpu_s": s.cpu_s["recorder"],
            "overflow": s.overflow_events,
            "dropped": s.dropped_events, "fifo_peak": s.max_fifo_fill,
            "timeouts": s.events.get("read_timeout", 0)}


def main() -> None:
    p = parser(__doc__.splitlines()[0])
    p.add_argument("--seconds", type=float, default=3.0,
                   help="capture seconds of each real-time step (default 3)")
    p.add_argument("--scales", default="1,5,10,20,30,40,60,80",
                   help="real-time scale factors to try in order (default 1,5,…,80)")
    p.add_argument("--fast-scale", type=float, default=20.0,
                   help="scale of the fast-pacing and RSS runs (default 20)")
    p.add_argument("--rss-seconds", type=float, default=40.0,
                   help="capture seconds of the RSS run at --fast-scale (default 40)")
    args = p.parse_args()
    lines = []
    with tempfile.TemporaryDirectory(prefix="orbitrig-bench-") as tmp:
        tmp = Path(tmp)
        fast_scn = scaled(args.fast_scale, tmp)
        recorded(scaled(1, tmp), tmp / "warm.h5", 0.2, "fast")        # compile and cache
        base = emulator_only(fast_scn, 4.0)
        fast = recorded(fast_scn, tmp / "fast.h5", 4.0, "fast")
        lines.append(f"fast pacing x{args.fast_scale:g}: emulator alone {base / 1e6:.2f} M words/s,"
                     f" through the host {fast['words_per_s'] / 1e6:.2f} M words/s "
                     f"({fast['words_per_s'] / base:.2f} of the emulator alone), overflow "
                     f"{fast['overflow']}")
        best_k, best = 0.0, None
        for k in (float(x) for x in args.scales.split(",")):
            r = recorded(scaled(k, tmp), tmp / f"rt{k:g}.h5", args.seconds, "realtime")
            kept_pace = r["capture_s"] >= 0.95 * args.seconds and \
                r["wall_s"] <= args.seconds * 1.5 + 1.0
            ok = r["overflow"] == 0 and r["dropped"] == 0 and kept_pace
            lines.append(f"real time x{k:g}: {r['stream_words_per_s'] / 1e6:.3f} M words/s "
                         f"({r['stream_words_per_s'] / PAPER_RATE:.1f}x paper), overflow "
                         f"{r['overflow']} (dropped {r['dropped']}), host FIFO peak "
                         f"{100 * r['fifo_peak']:.1f} %, capture {r['capture_s']:.2f} s in "
                         f"{r['wall_s']:.2f} s wall, CPU board thread {r['reader_cpu_s']:.2f} s "
                         f"(emulator inside), recorder {r['recorder_cpu_s']:.2f} s: "
                         + ("ok" if ok else "FAILED"))
            if not ok:
                break
            best_k, best = k, r
        # RSS over a long run: sampled while recording, growth from a quarter of the run
        samples: list[tuple[float, float]] = []
        stop = threading.Event()

        def sample() -> None:
            t0 = time.monotonic()
            while not stop.is_set():
                samples.append((time.monotonic() - t0, rss_mb()))
                stop.wait(0.05)
        th = threading.Thread(target=sample)
        th.start()
        long = recorded(fast_scn, tmp / "long.h5", args.rss_seconds, "fast")
        stop.set()
        th.join()
        quarter = samples[len(samples) // 4][1]
        rss_growth = samples[-1][1] - quarter
        rss_peak = max(m for _, m in samples)
        lines.append(f"RSS over {long['words'] / 1e6:.1f} M words ({args.rss_seconds:g} s at "
                     f"x{args.fast_scale:g}, {long['wall_s']:.1f} s wall): {samples[0][1]:.0f} MiB "
                     f"at start, {quarter:.0f} MiB at a quarter, {samples[-1][1]:.0f} MiB at the "
                     f"end (peak {rss_peak:.0f} MiB): growth {rss_growth:+.1f} MiB")
    # the stream rate the host kept up with: words per second of capture (which kept pace
    # with the wall clock), not counting opening and draining
    sustained = best["stream_words_per_s"] if best else 0.0
    lines.insert(0, f"paper rate {PAPER_RATE:.0f} words/s; sustained in real time with zero "
                    f"overflow: {sustained / 1e6:.3f} M words/s = {sustained / PAPER_RATE:.1f}x "
                    f"(scale x{best_k:g})")
    results = {
        "rate_vs_paper": round(sustained / PAPER_RATE, 2),
        "sustained_words_per_s": round(sustained),
        "scale_passed": best_k,
        "paper_words_per_s": PAPER_RATE,
        "fast_words_per_s": round(fast["words_per_s"]),
        "fast_rate_vs_paper": round(fast["words_per_s"] / PAPER_RATE, 2),
        "emulator_only_words_per_s": round(base),
        "host_vs_emulator_only": round(fast["words_per_s"] / base, 3),
        "overflow_events": int(best["overflow"]) if best else None,
        "recorder_cpu_ns_per_word": round(1e9 * best["recorder_cpu_s"] / best["words"], 1)
        if best else None,
        "rss_growth_mb": round(rss_growth, 1),
        "rss_peak_mb": round(rss_peak, 1),
    }
    report(results, args.json, lines)


if __name__ == "__main__":
    main()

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

The same real-time steps run through the real nifpga layer (``RIO0``: nifpga's ``Session``,
``Bitfile``, registers and FIFO on the generated bitfile, with the NI-RIO C library replaced by
the emulated one, :mod:`orbitrig.sim.nifpga_library`); the highest k with zero overflow is
``rate_vs_paper_nifpga`` (target ≥ 20). The DMA read itself is timed on words already in the
host buffer: the host's numpy read (``nifpga_read_ns_per_word``), nifpga's own list-building
``_FIFO.read`` (``nifpga_list_read_ns_per_word``), and the emulated library's own part of either
(taking the words out of its buffer, ``stand_in_ns_per_word``), per word. The acquisition's
decoder is timed over 2 s of the paper's stream in 65 536-word chunks, compiled
(``decode_numba_ns_per_word``) and with the numpy passes used where numba is missing
(``decode_numpy_ns_per_word``).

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

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from bench._common import PAPER_RATE, parser, real_time_steps, report, rss_mb, scaled  # noqa: E402
from orbitrig.fpga.registers import DMA_FIFO_NAME  # noqa: E402
from orbitrig.host.acquire import configure, record  # noqa: E402
from orbitrig.fpga.bitfile import write_bitfile  # noqa: E402
from orbitrig.host.rio import open_session  # noqa: E402
from orbitrig.sim import nifpga_library  # noqa: E402
from orbitrig.sim.emulation import generate_words  # noqa: E402
from orbitrig.sim.scenario import Scenario  # noqa: E402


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


def recorded_nifpga(scn: Path, out: Path, bitfile: Path, seconds: float) -> dict:
    """One real-time acquisition of ``RIO0`` through nifpga and the emulated C library."""
    with nifpga_library.installed(f"{scn}?duration_s={seconds}"):
        s = record("RIO0", out, rig=Scenario.load(scn).rig, bitfile=bitfile,
                   duration_s=seconds, quiet=True, overwrite=True, handle_signals=False)
    out.unlink()
    return {"words": s.words, "wall_s": s.wall_s, "capture_s": s.duration_s,
            "stream_words_per_s": s.words / s.duration_s, "overflow": s.overflow_events,
            "dropped": s.dropped_events, "fifo_peak": s.max_fifo_fill}


def read_ns_per_word(bitfile: Path, chunk: int = 1 << 16, chunks: int = 32) -> dict[str, float]:
    """ns per word of a DMA read of ``chunk`` words already in the host buffer: the host's
    numpy read, nifpga's list read, and the emulated library's own part (its buffer's pop)."""
    words = np.resize(generate_words(scaled(1, bitfile.parent), 1.0), chunk * chunks)
    with nifpga_library.installed(f"{scaled(1, bitfile.parent)}?pace=fast") as lib:
        with open_session("RIO0", bitfile, no_run=True) as b:
            mem = next(iter(lib._sessions.values())).board.words_fifo
            fast, listed = b.fifos[DMA_FIFO_NAME], b.session.fifos[DMA_FIFO_NAME]
            fast.configure(len(words) + 1)
            out = {}
            for key, read in (("nifpga_read_ns_per_word", lambda: fast.read(chunk, 0)),
                              ("nifpga_list_read_ns_per_word", lambda: listed.read(chunk, 0)),
                              ("stand_in_ns_per_word", lambda: mem.read(chunk, 0))):
                best = float("inf")
                for _ in range(3):
                    mem.clear()
                    mem.push(words)
                    t0 = time.perf_counter()
                    for _ in range(chunks):
                        read()
                    best = min(best, time.perf_counter() - t0)
                out[key] = 1e9 * best / (chunk * chunks)
    return out


def decode_ns_per_word(chunk: int = 1 << 16) -> dict[str, float]:
    """ns per word of the streaming decoder, with numba's passes and with the numpy ones."""
    from functools import partial
    from types import SimpleNamespace

    from orbitrig.fpga import decode_kernels, decode_numpy
    from orbitrig.fpga import words as W

    words = generate_words(scaled(1, Path(tempfile.gettempdir())), 2.0)
    py = getattr(decode_kernels.decode, "py_func", decode_kernels.decode)
    numpy_passes = SimpleNamespace(histogram=decode_numpy.histogram, extend=decode_kernels.extend,
                                   decode=partial(decode_numpy.decode, scalar=py))
    original = W._kernels
    out = {}
    try:
        for key, kernels in (("decode_numba_ns_per_word", decode_kernels),
                             ("decode_numpy_ns_per_word", numpy_passes)):
            W._kernels = lambda k=kernels: k   # type: ignore[assignment]
            best = float("inf")
            for _ in range(3):
                dec = W.StreamDecoder(800_000)
                t0 = time.perf_counter()
                for part in np.array_split(words, words.size // chunk + 1):
                    dec.feed(part)
                best = min(best, time.perf_counter() - t0)
            out[key] = 1e9 * best / words.size
    finally:
        W._kernels = original
    return out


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
        scales = [float(x) for x in args.scales.split(",")]
        best_k, best = real_time_steps(
            scales, args.seconds,
            lambda k: recorded(scaled(k, tmp), tmp / f"rt{k:g}.h5", args.seconds, "realtime"),
            lambda k: f"real time x{k:g}", lines,
            lambda r: f", CPU board thread {r['reader_cpu_s']:.2f} s (emulator inside), recorder "
                      f"{r['recorder_cpu_s']:.2f} s")
        bitfile = write_bitfile(tmp / "core.lvbitx")
        ni_k, ni_best = real_time_steps(
            scales, args.seconds,
            lambda k: recorded_nifpga(scaled(k, tmp), tmp / f"ni{k:g}.h5", bitfile, args.seconds),
            lambda k: f"real time through nifpga (RIO0) x{k:g}", lines)
        reads = read_ns_per_word(bitfile)
        reads.update(decode_ns_per_word())
        np_ns, list_ns = reads["nifpga_read_ns_per_word"], reads["nifpga_list_read_ns_per_word"]
        lines.append(f"DMA read of 65536 buffered words: numpy {np_ns:.2f} ns/word, nifpga's "
                     f"list read {list_ns:.1f} ns/word ({list_ns / np_ns:.0f}x), of which the "
                     f"emulated library {reads['stand_in_ns_per_word']:.2f} ns/word")
        lines.append(f"decoder, 65536-word chunks: numba {reads['decode_numba_ns_per_word']:.1f} "
                     f"ns/word, numpy passes (no numba) {reads['decode_numpy_ns_per_word']:.1f} "
                     "ns/word")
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
    ni_sustained = ni_best["stream_words_per_s"] if ni_best else 0.0
    lines.insert(1, f"through nifpga (RIO0, emulated C library): {ni_sustained / 1e6:.3f} M "
                    f"words/s = {ni_sustained / PAPER_RATE:.1f}x (scale x{ni_k:g})")
    results = {
        "rate_vs_paper": round(sustained / PAPER_RATE, 2),
        "rate_vs_paper_nifpga": round(ni_sustained / PAPER_RATE, 2),
        "scale_passed_nifpga": ni_k,
        "overflow_events_nifpga": int(ni_best["overflow"]) if ni_best else None,
        "nifpga_read_ns_per_word": round(reads["nifpga_read_ns_per_word"], 2),
        "nifpga_list_read_ns_per_word": round(reads["nifpga_list_read_ns_per_word"], 1),
        "stand_in_ns_per_word": round(reads["stand_in_ns_per_word"], 2),
        "decode_numba_ns_per_word": round(reads["decode_numba_ns_per_word"], 1),
        "decode_numpy_ns_per_word": round(reads["decode_numpy_ns_per_word"], 1),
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

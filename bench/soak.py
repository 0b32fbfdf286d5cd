"""bench/soak.py [--minutes N] [--json]: a long acquisition through the emulated board at 20×
the paper's word rate, checking that nothing is lost and that memory stays flat.

The paper's bench makes 3 sensors × 768 edges/rev × 500 rpm / 60 + 2 probes × 50 kHz =
119 200 words/s; the scenario ``examples/paper-bench.toml`` is scaled by ``--scale`` (speed and
analog rate, default 20: ≈ 2.4 M words/s) and recorded in real time (the board runs on the
wall clock, as hardware does, and its core drops events if the host falls behind) through the
operator's code path (``orbitrig.host.acquire.acquire`` on ``sim:``) for ``--minutes`` (default 60).

Between the board and the host a tee counts every word the board delivers (per word type and
channel) and hashes them (SHA-256). Figures (JSON keys):

* ``words_lost``: words the board delivered that are not in the recording (must be 0);
* ``overflow_events`` / ``dropped_events``: the core's overflow records and the events it
  dropped (must be 0 without injected faults);
* ``rss_mb``: resident memory at 25, 50, 75 % of the run and at its end (sampled while
  recording, not during the checks), ``rss_growth_mb`` from 25 % to the end (bounded memory:
  near 0 however long the run; a host that falls behind fills its buffers meanwhile),
  ``rss_peak_mb``;
* ``integrity_ok``: the recording reopened, ``Recording.verify()`` finds nothing, its words'
  SHA-256 equals the tee's, and its decoded edge and sample counts equal the words of each
  channel the board delivered;
* ``rate_vs_paper``: recorded words per second of capture over the paper's rate (the
  baseline, 119 200 words/s) and ``kept_pace`` (the capture kept up with the wall clock).

At 20× the recording grows by about 45 MB/s (2.6 GB a minute): ``--segment-minutes M``
records consecutive files of M minutes instead, each checked and then deleted, so a 60-minute
soak fits on a small disk (RSS is measured over the whole process). The script refuses to start
when the disk cannot hold what it would write.

    python bench/soak.py [--minutes N] [--scale K] [--segment-minutes M] [--dir DIR] [--json]
"""

from __future__ import annotations

import hashlib
import os
import shutil
import sys
import tempfile
import threading
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from bench._common import PAPER_RATE, parser, report, rss_mb, scaled  # noqa: E402
from orbitrig.fpga import words as W  # noqa: E402
from orbitrig.fpga.registers import DMA_FIFO_NAME  # noqa: E402
from orbitrig.host.acquire import acquire  # noqa: E402
from orbitrig.host.recording import Recording  # noqa: E402
from orbitrig.host.rio import open_session  # noqa: E402

BYTES_PER_WORD = 18.5     # measured at 20x: 1311 MB for 71.5 M words (raw, decoded views, truth)


class TeeFifo:
    """The board's DMA FIFO with every word read counted (per top byte: type and channel) and
    hashed on its way to the host."""

    def __init__(self, fifo: Any) -> None:
        self._fifo = fifo
        self.sha = hashlib.sha256()
        self.words = 0
        self.hist = np.zeros(256, np.int64)

    def configure(self, depth: int) -> int:
        return self._fifo.configure(depth)

    def start(self) -> None:
        self._fifo.start()

    def stop(self) -> None:
        self._fifo.stop()

    def read(self, n: int, timeout_ms: int = 0) -> Any:
        rv = self._fifo.read(n, timeout_ms)
        w = np.ascontiguousarray(rv.data, dtype=np.uint64)
        if w.size:
            self.sha.update(w.data)
            self.words += int(w.size)
            self.hist += np.bincount((w >> np.uint64(56)).astype(np.intp), minlength=256)
        return rv

    def channel_words(self, tag: int) -> np.ndarray:
        """Words of one type per channel (16 channels)."""
        return self.hist[tag << 4:(tag + 1) << 4]


class RssSampler(threading.Thread):
    """RSS every ``every_s`` seconds while ``recording`` is set (the acquisitions, not the
    checks after them), with the recording time since start."""

    def __init__(self, every_s: float = 1.0) -> None:
        super().__init__(daemon=True)
        self.every = every_s
        self.samples: list[tuple[float, float]] = []
        self.stop = threading.Event()
        self.recording = threading.Event()
        self.elapsed = 0.0

    def run(self) -> None:
        while not self.stop.is_set():
            if self.recording.is_set():
                self.samples.append((self.elapsed, rss_mb()))
                self.elapsed += self.every
            self.stop.wait(self.every)

    def at(self, fraction: float) -> float:
        """RSS at this fraction of the samples' time span."""
        t_end = self.samples[-1][0]
        return next(r for t, r in self.samples if t >= fraction * t_end)


def segment(scn: Path, out: Path, seconds: float, rss: RssSampler,
            host_fifo_words: int) -> dict:
    """One acquisition of ``seconds`` in real time, then the integrity checks of its file."""
    with open_session(f"sim:{scn}", pace="realtime", duration_s=seconds) as board:
        tee = TeeFifo(board.session.fifos[DMA_FIFO_NAME])
        board.session.fifos[DMA_FIFO_NAME] = tee
        rig = replace(board.rig, capture=replace(board.rig.capture,
                                                 host_fifo_depth=host_fifo_words))
        t0 = time.monotonic()
        rss.recording.set()
        try:
            s = acquire(board, out, rig=rig, duration_s=seconds, quiet=True, overwrite=True,
                        handle_signals=False)
        finally:
            rss.recording.clear()
        wall = time.monotonic() - t0
    t1 = time.monotonic()
    with Recording.open(out) as rec:
        problems = rec.verify()
        sha_equal = rec.attrs.get("raw_sha256") == tee.sha.hexdigest()
        counts = all(rec.n_edges(x.name) == tee.channel_words(W.TAG_EDGE)[x.channel]
                     for x in rig.sensors) and \
            all(rec.n_analog(p.name) == tee.channel_words(W.TAG_ANALOG)[p.channel]
                for p in rig.probes)
        lost = tee.words - rec.n_words
    size = out.stat().st_size
    return {"words": s.words, "board_words": tee.words, "words_lost": int(lost),
            "overflow_events": s.overflow_events, "dropped_events": s.dropped_events,
            "read_timeouts": s.events.get("read_timeout", 0), "capture_s": s.duration_s,
            "wall_s": wall, "stop_reason": s.stop_reason, "verify_problems": problems,
            "sha_equal": bool(sha_equal), "counts_equal": bool(counts),
            "file_mb": size / 1e6, "check_s": time.monotonic() - t1,
            "cpu_s": s.cpu_s, "max_fifo_fill": s.max_fifo_fill}


def main() -> None:
    p = parser(__doc__.splitlines()[0])
    p.add_argument("--minutes", type=float, default=60.0, help="capture minutes (default 60)")
    p.add_argument("--scale", type=float, default=20.0,
                   help="word rate over the paper's (default 20: about 2.4 M words/s)")
    p.add_argument("--segment-minutes", type=float, default=0.0,
                   help="record files of this many minutes, each checked and deleted "
                        "(default 0: one file for the whole run)")
    p.add_argument("--host-fifo-words", type=int, default=1 << 22,
                   help="host-side DMA buffer (words; default 4 194 304 = 32 MiB, 1.8 s at "
                        "20x: docs/how-to/acquire.md advises a larger buffer at such rates)")
    p.add_argument("--dir", type=Path, default=None,
                   help="where the recordings go (default: a temporary folder)")
    args = p.parse_args()
    total_s = args.minutes * 60.0
    seg_s = args.segment_minutes * 60.0 if args.segment_minutes > 0 else total_s
    base = args.dir or Path(tempfile.gettempdir())
    base.mkdir(parents=True, exist_ok=True)
    need = PAPER_RATE * args.scale * seg_s * BYTES_PER_WORD * 1.1
    free = shutil.disk_usage(base).free
    if need > free:
        sys.exit(f"bench/soak.py: {base} has {free / 1e9:.1f} GB free, one recording of "
                 f"{seg_s / 60:g} min at {args.scale:g}x needs about {need / 1e9:.1f} GB: pass "
                 "--segment-minutes, fewer --minutes or another --dir")
    rss = RssSampler()
    segments = []
    with tempfile.TemporaryDirectory(prefix="orbitrig-soak-", dir=base) as tmp:
        tmp = Path(tmp)
        scn = scaled(args.scale, tmp)
        rss.start()
        done = 0.0
        k = 0
        while done < total_s - 1e-9:
            seconds = min(seg_s, total_s - done)
            out = tmp / f"soak-{k:03d}.h5"
            segments.append(segment(scn, out, seconds, rss, args.host_fifo_words))
            os.unlink(out)
            done += seconds
            k += 1
        rss.stop.set()
        rss.join()
    capture = sum(s["capture_s"] for s in segments)
    wall = sum(s["wall_s"] for s in segments)
    words = sum(s["words"] for s in segments)
    results = {
        "minutes": args.minutes, "scale": args.scale, "segments": len(segments),
        "words": words, "words_lost": sum(s["words_lost"] for s in segments),
        "overflow_events": sum(s["overflow_events"] for s in segments),
        "dropped_events": sum(s["dropped_events"] for s in segments),
        "read_timeouts": sum(s["read_timeouts"] for s in segments),
        "capture_s": capture, "wall_s": wall,
        "words_per_s": words / capture if capture > 0 else 0.0,
        "rate_vs_paper": words / capture / PAPER_RATE if capture > 0 else 0.0,
        "kept_pace": all(s["capture_s"] >= 0.99 * (s["wall_s"] - 2.0) for s in segments),
        "rss_mb": {"quarter": rss.at(0.25), "half": rss.at(0.5), "three_quarters": rss.at(0.75),
                   "end": rss.samples[-1][1]},
        "rss_growth_mb": rss.samples[-1][1] - rss.at(0.25),
        "rss_peak_mb": max(r for _, r in rss.samples),
        "integrity_ok": all(not s["verify_problems"] and s["sha_equal"] and s["counts_equal"]
                            for s in segments),
        "file_mb": [round(s["file_mb"], 1) for s in segments],
        "recorder_cpu_s_per_capture_s": sum(s["cpu_s"]["recorder"] for s in segments) / capture,
        "max_fifo_fill": max(s["max_fifo_fill"] for s in segments),
    }
    lines = [
        f"soak: {capture / 60:.1f} min of capture at {args.scale:g}x the paper's rate "
        f"({results['words_per_s'] / 1e6:.2f} M words/s = {results['rate_vs_paper']:.1f}x "
        f"{PAPER_RATE:.0f} words/s) in {len(segments)} file(s), {words} words",
        f"  words lost {results['words_lost']}, overflow records {results['overflow_events']} "
        f"(dropped events {results['dropped_events']}), read timeouts "
        f"{results['read_timeouts']}, host FIFO peak {100 * results['max_fifo_fill']:.1f} %",
        f"  RSS {results['rss_mb']['quarter']:.1f} / {results['rss_mb']['half']:.1f} / "
        f"{results['rss_mb']['three_quarters']:.1f} / {results['rss_mb']['end']:.1f} MiB at "
        f"25 / 50 / 75 / 100 % (growth {results['rss_growth_mb']:+.1f} MiB, peak "
        f"{results['rss_peak_mb']:.1f} MiB)",
        f"  integrity: verify, SHA-256 and decoded counts "
        f"{'all equal the board' if results['integrity_ok'] else 'DIFFER'}",
    ]
    report(results, args.json, lines)
    ok = results["words_lost"] == 0 and results["overflow_events"] == 0 and \
        results["integrity_ok"]
    sys.exit(0 if ok else 1)


if __name__ == "__main__":
    main()

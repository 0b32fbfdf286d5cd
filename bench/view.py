"""bench/view.py [--json]: acquisition with the live view attached — the sustained word rate
with zero overflow, the view's update rate, and the viewer's memory after following a long
capture.

* ``acquire_rate_vs_paper_with_view``: as ``bench/acquire.py`` measures ``rate_vs_paper`` (the
  paper's scenario scaled by k, real-time pacing, the operator's code path
  ``orbitrig.host.acquire.record``; the highest k recorded with zero overflow while the capture
  kept pace with the wall clock), but with ``orbitrig view`` following the recording in its own
  process and a WebSocket client taking every update, as a browser would. The viewer is
  started by an acquisition hook once the file exists and the core is armed only after its
  first update arrived, so it is attached for the whole capture. The same steps without a
  viewer are measured in the same run (``acquire_rate_vs_paper_without_view``).
* ``view_update_hz``: updates (snapshots) the client received per second during the capture
  at the highest k passed.
* ``view_rss_mb``: the viewer's resident memory after following ``--rss-minutes`` (default 10)
  minutes of capture of the paper's scenario, emulated at fast pace (as fast as the host
  reads), and its peak (``view_rss_peak_mb``); against ``view_rss_mb_after_1min``, the same
  after one minute: bounded however long the recording.
"""

from __future__ import annotations

import re
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from bench._common import PAPER_RATE, SCENARIO, parser, real_time_steps, report, scaled  # noqa: E402
from orbitrig.host.acquire import record  # noqa: E402

VIEW = [sys.executable, "-c", "import sys; from orbitrig.host.cli import main; sys.exit(main())",
        "view", "--no-browser", "--wait", "120"]


def _rss(pid: int) -> tuple[float, float]:
    """(VmRSS, VmHWM) of a process (MiB)."""
    vals = {}
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith(("VmRSS:", "VmHWM:")):
            vals[line.split(":")[0]] = int(line.split()[1]) / 1024.0
    return vals.get("VmRSS", float("nan")), vals.get("VmHWM", float("nan"))


class ViewerHook:
    """Acquisition hook: starts ``orbitrig view`` on the recording before arm, connects a
    WebSocket client that counts the snapshots, and waits for the first one."""

    def __init__(self, out: Path) -> None:
        self.out = out
        self.proc: subprocess.Popen[str] | None = None
        self.times: list[float] = []
        self.stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.ready_at = 0.0

    def on_start(self, writer: object, board: object) -> None:
        self.proc = subprocess.Popen([*VIEW, str(self.out)], stdout=subprocess.PIPE,
                                     stderr=subprocess.STDOUT, text=True)
        assert self.proc.stdout is not None
        url = None
        while url is None:
            line = self.proc.stdout.readline()
            if not line:
                raise RuntimeError("the viewer ended before printing its URL")
            m = re.search(r"http://(\S+?)/", line)
            url = m.group(1) if m else None
        self._thread = threading.Thread(target=self._client, args=(url,), daemon=True)
        self._thread.start()
        deadline = time.monotonic() + 120
        while not self.times:
            if time.monotonic() > deadline:
                raise RuntimeError("no update from the viewer in 120 s")
            time.sleep(0.05)
        self.ready_at = time.monotonic()

    def _client(self, hostport: str) -> None:
        from websockets.sync.client import connect

        with connect(f"ws://{hostport}/ws", open_timeout=120, max_size=None) as ws:
            while not self.stop.is_set():
                try:
                    msg = ws.recv(timeout=0.5)
                except TimeoutError:
                    continue
                if '"type":"snapshot"' in str(msg)[:40]:
                    self.times.append(time.monotonic())

    def on_stop(self, writer: object, board: object) -> None:
        """Nothing: the viewer follows the file to its end."""

    def close(self) -> tuple[float, float]:
        """Stop the client and the viewer; the viewer's (RSS, peak RSS) just before (MiB)."""
        rss = _rss(self.proc.pid) if self.proc is not None else (float("nan"),) * 2
        self.stop.set()
        if self._thread is not None:
            self._thread.join(timeout=10)
        if self.proc is not None:
            self.proc.send_signal(2)
            try:
                self.proc.communicate(timeout=30)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.communicate()
        return rss


def run(scn: Path, out: Path, seconds: float, pace: str, view: bool) -> dict:
    """One acquisition (with the viewer attached when ``view``)."""
    hook = ViewerHook(out) if view else None
    try:
        s = record(f"sim:{scn}", out, resource_options={"pace": pace, "duration_s": seconds},
                   duration_s=seconds, quiet=True, overwrite=True, handle_signals=False,
                   hooks=[hook] if hook else [])
        # updates while capturing: from the first after arm to the end of the capture
        capture_end = time.monotonic()
        rss = (float("nan"), float("nan"))
        hz = 0.0
        wall = s.wall_s
        if hook is not None:
            wall = capture_end - hook.ready_at      # from arm: the viewer's start excluded
            times = [t for t in hook.times if t <= capture_end]
            if len(times) > 2:
                hz = (len(times) - 1) / (times[-1] - times[0])
            rss = hook.close()
            hook = None
    finally:
        if hook is not None:
            hook.close()
    out.unlink()
    return {"words": s.words, "wall_s": wall, "capture_s": s.duration_s,
            "stream_words_per_s": s.words / s.duration_s if s.duration_s else 0.0,
            "overflow": s.overflow_events, "dropped": s.dropped_events,
            "fifo_peak": s.max_fifo_fill, "update_hz": hz, "rss_mb": rss[0], "rss_peak_mb": rss[1]}


def steps(tmp: Path, scales: list[float], seconds: float, view: bool, lines: list[str]
          ) -> tuple[float, dict | None]:
    """The real-time steps; the highest k passed and its results."""
    return real_time_steps(
        scales, seconds, lambda k: run(scaled(k, tmp), tmp / f"rt{k:g}.h5", seconds, "realtime",
                                       view),
        lambda k: f"real time x{k:g} {'with' if view else 'without'} the viewer", lines,
        lambda r: f", {r['update_hz']:.2f} view updates/s" if view else "")


def main() -> None:
    p = parser(__doc__.splitlines()[0])
    p.add_argument("--seconds", type=float, default=4.0,
                   help="capture seconds of each real-time step (default 4)")
    p.add_argument("--scales", default="1,10,20,30",
                   help="real-time scale factors to try in order (default 1,10,20,30)")
    p.add_argument("--rss-minutes", type=float, default=10.0,
                   help="minutes of capture the viewer follows for the RSS figure (default 10)")
    args = p.parse_args()
    scales = [float(x) for x in args.scales.split(",")]
    lines: list[str] = []
    with tempfile.TemporaryDirectory(prefix="orbitrig-bench-view-") as tmp_s:
        tmp = Path(tmp_s)
        run(scaled(1, tmp), tmp / "warm.h5", 0.2, "fast", False)      # compile and cache
        k0, best0 = steps(tmp, scales, args.seconds, False, lines)
        k1, best = steps(tmp, scales, args.seconds, True, lines)
        short = run(SCENARIO, tmp / "short.h5", 60.0, "fast", True)
        long = run(SCENARIO, tmp / "long.h5", 60.0 * args.rss_minutes, "fast", True)
        lines.append(f"viewer following {args.rss_minutes:g} min of capture "
                     f"({long['words'] / 1e6:.1f} M words, fast pace, {long['wall_s']:.0f} s "
                     f"wall): RSS {long['rss_mb']:.0f} MiB at the end, peak "
                     f"{long['rss_peak_mb']:.0f} MiB, {long['update_hz']:.2f} updates/s; after "
                     f"1 min of capture: RSS {short['rss_mb']:.0f} MiB")
    sustained = best["stream_words_per_s"] if best else 0.0
    lines.insert(0, f"paper rate {PAPER_RATE:.0f} words/s; with the viewer attached, sustained in "
                    f"real time with zero overflow: {sustained / PAPER_RATE:.1f}x (scale x{k1:g}; "
                    f"without the viewer x{k0:g})")
    results = {
        "acquire_rate_vs_paper_with_view": round(sustained / PAPER_RATE, 2),
        "acquire_rate_vs_paper_without_view":
            round(best0["stream_words_per_s"] / PAPER_RATE, 2) if best0 else 0.0,
        "scale_passed_with_view": k1,
        "overflow_events_with_view": int(best["overflow"]) if best else None,
        "view_update_hz": round(best["update_hz"], 2) if best else 0.0,
        "view_rss_mb": round(long["rss_mb"], 1),
        "view_rss_peak_mb": round(long["rss_peak_mb"], 1),
        "view_rss_mb_after_1min": round(short["rss_mb"], 1),
        "view_followed_minutes": args.rss_minutes,
        "view_followed_words": long["words"],
    }
    report(results, args.json, lines)


if __name__ == "__main__":
    main()

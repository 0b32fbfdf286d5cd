"""The trend of a long emulated run with a growing defect: speed, memory, and how well the
trend and its alarm follow the true defect.

The run is the paper's bench (examples/paper-bench.toml, kinematic motion, 500 rpm, 3 sensors
and 2 probes at 50 kHz) with a defect on the test bearing's inner ring growing linearly from
0.3 mm to 1.5 mm wide over ``--minutes`` (50 µm deep: the sagitta of the element over the
defect, hence the shaft's pulse, grows with the width over that whole range). It is emulated
once through ``orbitrig acquire --pace fast`` and cached under ``--cache`` (default
``$XDG_CACHE_HOME/orbitrig/bench``), so reruns skip it. The threshold of the alarm ``I>X`` is
taken from the truth: X is the I that ``orbitrig diagnose`` measures on a short run of the same
scenario whose defect stays at ``--alarm-width`` (default 1.0 mm), so the alarm should be
raised about when the growing defect reaches that width, a persistence (3 windows) later.

Then ``orbitrig trend REC -o … --workers N --alarm I>X`` runs as a subprocess (its time index
removed first, so the whole trend is timed: cluster start, index, every window) while the
resident memory of its process tree (the command, the Dask scheduler and workers) is sampled
every 0.1 s.

``--json`` keys: ``real_time_factor`` (run seconds / trend wall seconds; target ≥ 100 on 2
workers), ``peak_rss_mb`` (peak summed RSS of the trend's process tree, MiB; target ≤ 1024),
``spearman_I_vs_truth`` (rank correlation of the windows' I with the true defect width; target
≥ 0.9), ``alarm_threshold_I``, ``alarm_width_m``, ``truth_crossing_s`` (when the true width
reached ``alarm_width_m``), ``alarm_time_s`` (start of the window that raised the alarm),
``alarm_delay_s``, ``windows``, ``failed_windows``, ``run_s``, ``trend_wall_s``,
``index_build_s`` (building the time index alone, in this process), ``workers``,
``recording_gb``, ``emulate_s`` (0 when the recording came from the cache),
``load_average_before_after``.

    python bench/trend.py [--minutes M] [--window S] [--workers N] [--cache DIR] [--json]
"""

from __future__ import annotations

import hashlib
import json
import os
import re
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from bench._common import SCENARIO, parser, report  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
ORBITRIG = [str(Path(sys.executable).with_name("orbitrig"))]
WIDTH0, WIDTH1, DEPTH = 0.3e-3, 1.5e-3, 50e-6


def scenario_text(duration_s: float, width_m: float, growth_m_per_h: float) -> str:
    """The paper's bench for ``duration_s`` with the defect ``width_m`` wide growing at
    ``growth_m_per_h``."""
    text = SCENARIO.read_text(encoding="utf-8")
    text = re.sub(r"^duration_s = .*$", f"duration_s = {duration_s}", text, count=1, flags=re.M)
    text = re.sub(r"^width_m = .*$", f"width_m = {width_m!r}\nwidth_growth_m_per_h = "
                  f"{growth_m_per_h!r}", text, count=1, flags=re.M)
    text = re.sub(r"^depth_m = .*$", f"depth_m = {DEPTH!r}", text, count=1, flags=re.M)
    # the truth at 1 kHz: it is compared window by window, and 10 kHz would make it a third
    # of an hour's recording
    return text.replace("[run]\n", "[run]\ntruth_rate_hz = 1000.0\n", 1)


def emulate(text: str, out: Path) -> float:
    """Record the scenario (fast pacing) into ``out``; returns the wall time (s)."""
    scen = out.with_suffix(".toml")
    scen.write_text(text, encoding="utf-8")
    part = out.with_name(out.stem + ".part.h5")
    t0 = time.perf_counter()
    subprocess.run(ORBITRIG + ["acquire", "--scenario", str(scen), "-o", str(part), "--pace",
                               "fast", "-q", "-f"], check=True, stdout=subprocess.DEVNULL)
    os.replace(part, out)
    return time.perf_counter() - t0


def tree_rss_mb(pid: int) -> float:
    """Summed RSS of a process and its descendants (MiB)."""
    import psutil

    try:
        p = psutil.Process(pid)
        procs = [p] + p.children(recursive=True)
    except psutil.Error:
        return 0.0
    total = 0
    for q in procs:
        try:
            total += q.memory_info().rss
        except psutil.Error:
            pass
    return total / 2**20


def run_trend(rec: Path, out: Path, window: float, workers: int, alarm: str
              ) -> tuple[dict, float, float]:
    """``orbitrig trend`` as a subprocess: (its JSON summary, wall s, peak tree RSS MiB)."""
    cmd = ORBITRIG + ["trend", str(rec), "-o", str(out), "--window", str(window), "--workers",
                      str(workers), "--alarm", alarm, "--json"]
    peak = [0.0]
    t0 = time.perf_counter()
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, text=True)
    done = threading.Event()

    def sample() -> None:
        while not done.is_set():
            peak[0] = max(peak[0], tree_rss_mb(proc.pid))
            time.sleep(0.1)

    th = threading.Thread(target=sample, daemon=True)
    th.start()
    stdout, _ = proc.communicate()
    wall = time.perf_counter() - t0
    done.set()
    th.join()
    if proc.returncode != 0:
        raise SystemExit(f"orbitrig trend failed (status {proc.returncode})")
    return json.loads(stdout.strip().splitlines()[-1]), wall, peak[0]


def main() -> None:
    p = parser(__doc__.split("\n\n")[0])
    p.add_argument("--minutes", type=float, default=60.0, help="run length (default 60)")
    p.add_argument("--window", type=float, default=10.0, help="window, s (default 10)")
    p.add_argument("--workers", type=int, default=2, help="Dask workers (default 2)")
    p.add_argument("--alarm-width", type=float, default=1.0e-3,
                   help="defect width the alarm stands for, m (default 1e-3)")
    p.add_argument("--cache", type=Path, default=Path(os.environ.get("XDG_CACHE_HOME") or
                                                     Path.home() / ".cache") / "orbitrig" / "bench",
                   help="folder of the cached recordings")
    a = p.parse_args()
    from scipy.stats import spearmanr

    from orbitrig.host import pipeline
    from orbitrig.host.trend import index as X
    from orbitrig.host.trend import read_trend
    from orbitrig.host.trend.source import open_h5

    load0 = os.getloadavg()
    run_s = a.minutes * 60.0
    growth = (WIDTH1 - WIDTH0) / run_s * 3600.0
    text = scenario_text(run_s, WIDTH0, growth)
    key = hashlib.sha256(text.encode()).hexdigest()[:12]
    a.cache.mkdir(parents=True, exist_ok=True)
    rec = a.cache / f"trend-{a.minutes:g}min-{key}.h5"
    emulate_s = 0.0 if rec.exists() else emulate(text, rec)
    # the alarm's threshold: I measured on a short run whose defect stays at --alarm-width
    ref = a.cache / f"trend-ref-{a.alarm_width:g}-{key}.h5"
    if not ref.exists():
        emulate(scenario_text(20.0, a.alarm_width, 0.0), ref)
    thr = float(pipeline.diagnose(ref).summary["spectral_indicator"])
    alarm = f"I>{thr:.6g}"
    with tempfile.TemporaryDirectory() as tmp:
        cache = X.cache_path(rec)
        cache.unlink(missing_ok=True)
        t0 = time.perf_counter()
        with open_h5(rec) as f:
            X.update(None, f)
        index_s = time.perf_counter() - t0
        out = Path(tmp) / "trend.parquet"
        summary, wall, peak = run_trend(rec, out, a.window, a.workers, alarm)
        table, _ = read_trend(out)
        df = table.to_pandas()
    ok = df[df["status"] == "ok"]
    rho = float(spearmanr(ok["spectral_indicator"], ok["truth_defect_width_m"]).statistic)
    crossing = (a.alarm_width - WIDTH0) / (growth / 3600.0)
    raised = [e for e in summary["alarms"] if e["raised"]]
    alarm_t = raised[0]["t_start_s"] if raised else None
    results = {
        "real_time_factor": run_s / wall, "peak_rss_mb": peak, "spearman_I_vs_truth": rho,
        "alarm_threshold_I": thr, "alarm_width_m": a.alarm_width,
        "truth_crossing_s": crossing, "alarm_time_s": alarm_t,
        "alarm_delay_s": None if alarm_t is None else alarm_t - crossing,
        "windows": int(len(df)), "failed_windows": int(len(df) - len(ok)), "run_s": run_s,
        "trend_wall_s": wall, "index_build_s": index_s, "workers": summary["workers"],
        "recording_gb": rec.stat().st_size / 1e9, "emulate_s": emulate_s,
        "load_average_before_after": [round(load0[0], 2), round(os.getloadavg()[0], 2)],
    }
    lines = [
        f"{a.minutes:g} min emulated run ({results['recording_gb']:.1f} GB), defect "
        f"{WIDTH0 * 1e3:.1f} -> {WIDTH1 * 1e3:.1f} mm; {len(df)} windows of {a.window:g} s",
        f"trend on {summary['workers']} workers: {wall:.1f} s = {results['real_time_factor']:.0f}x "
        f"real time; peak RSS of the process tree {peak:.0f} MiB (index alone {index_s:.2f} s)",
        f"Spearman(I, true width) = {rho:.4f}; alarm {alarm} (I at {a.alarm_width * 1e3:.2f} mm) "
        f"raised at {alarm_t} s, the truth crossed at {crossing:.0f} s",
        f"load average {results['load_average_before_after']}",
    ]
    report(results, a.json, lines)


if __name__ == "__main__":
    main()

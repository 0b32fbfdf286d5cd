"""Campaign throughput on a local Dask cluster: the same campaign on 1 and on 2 workers.

The campaign is a few short items of the paper's study (examples/paper-study/bench.toml: the
physics model on the emulated bench, 2.8 mm defect and healthy, several speeds), each emulated,
acquired through the host path, calibrated with one table (made first from a healthy run, as a
calibration engineer does once per encoder) and diagnosed as one task — CPU-bound and
independent. Each configuration starts its cluster and warms its workers (imports, numba
caches) first; the time measured is the campaign itself (submit → every result stored), best
of ``--repeat`` runs into fresh output folders, the two configurations alternating so a change
in the machine's load affects both alike.

``speedup_2_workers`` = time on 1 worker / time on 2 workers (target ≥ 1.8 on a 2-core
machine). ``cpu_parallelism_2_workers``: the tasks' summed wall time over the campaign's wall
time on 2 workers (2.0 = both workers busy all the time; lower: the scheduler held them back).
The speedup needs the two cores to be free: other jobs running at the same time take their
share from the workers (``load_average_before_after`` tells how busy the machine was).

    python bench/campaign.py [--items N] [--duration S] [--repeat K] [--json]
"""

from __future__ import annotations

import os
import sys
import tempfile
import tomllib
import time
from pathlib import Path

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from bench._common import parser, report  # noqa: E402
from orbitrig.host.campaign import dask_client, plan_campaign, run_campaign  # noqa: E402
from orbitrig.host.campaign_manifest import apply_overrides, to_toml  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
TEMPLATE = ROOT / "examples" / "paper-study" / "bench.toml"


def make_table(tmp: Path, duration_s: float) -> Path:
    """A calibration table from a healthy emulated run of the template (500 rpm)."""
    from orbitrig.host.acquire import acquire
    from orbitrig.host.pipeline import calibrate
    from orbitrig.host.rio import open_session
    rec, cal = tmp / "healthy.h5", tmp / "calibration.json"
    scen = tmp / "healthy.toml"
    doc = apply_overrides(tomllib.loads(TEMPLATE.read_text()), {}, ["defect"], str(TEMPLATE))
    scen.write_text(to_toml(doc))
    with open_session(f"sim:{scen}", pace="fast") as board:
        acquire(board, rec, duration_s=duration_s, quiet=True, handle_signals=False)
    calibrate(rec).table.save(cal)
    return cal


def manifest_text(n_items: int, duration_s: float, table: Path) -> str:
    """A manifest of ``n_items`` items: healthy and 2.8 mm alternately, speeds 200..500 rpm."""
    speeds = [200, 300, 400, 500]
    out = [f'[campaign]\nname = "bench"\nduration_s = {duration_s}\nkeep_recordings = false\n'
           f'outputs = ["csv"]\ncalibration = "{table}"\n']
    for i in range(n_items):
        rpm = speeds[i % len(speeds)]
        healthy = i % 2 == 0
        out.append(f'[[item]]\nscenario = "{TEMPLATE}"\nid = "item{i + 1}"\n'
                   f'labels = {{ bearing = "{"healthy" if healthy else "2.8 mm"}", '
                   f'speed_rpm = {rpm}, repeat = {i + 1} }}\n'
                   f'set = {{ "run.speed_rpm" = {rpm}, "run.seed" = {i + 1} }}\n'
                   + ('unset = ["defect"]\n' if healthy else ""))
    return "\n".join(out)


def timed_run(manifest: Path, client, tmp: Path, tag: str) -> tuple[float, float, int]:
    """One campaign run into a fresh folder: (wall s, summed task s, failures)."""
    out = tmp / f"out-{tag}-{time.monotonic_ns()}"
    plan = plan_campaign(manifest, out, force=True)
    run = run_campaign(plan, client=client)
    busy = sum(float(r.get("wall_s") or 0.0) for r in run.ran)
    return run.wall_s, busy, len(run.failed)


def main() -> None:
    p = parser(__doc__.splitlines()[0])
    p.add_argument("--items", type=int, default=6, help="items in the campaign (6)")
    p.add_argument("--duration", type=float, default=4.0,
                   help="emulated seconds per item (4)")
    p.add_argument("--repeat", type=int, default=2, help="runs per configuration, best kept (2)")
    args = p.parse_args()
    load0 = os.getloadavg()[0]
    with tempfile.TemporaryDirectory() as tmpdir:
        tmp = Path(tmpdir)
        man = tmp / "bench.toml"
        man.write_text(manifest_text(args.items, args.duration, make_table(tmp, 4.0)))
        best = {1: (float("inf"), 0.0), 2: (float("inf"), 0.0)}
        startup = {}
        failures = 0
        with dask_client(workers=1) as c1, dask_client(workers=2) as c2:
            for n, c in ((1, c1), (2, c2)):
                t0 = time.perf_counter()
                # a first, untimed run warms every worker (numba caches, imports, the bench's
                # static equilibrium code paths)
                timed_run(man, c, tmp, f"warm{n}")
                startup[n] = time.perf_counter() - t0
            for _ in range(args.repeat):
                for n, c in ((1, c1), (2, c2)):
                    wall, busy, bad = timed_run(man, c, tmp, f"w{n}")
                    failures += bad
                    if wall < best[n][0]:
                        best[n] = (wall, busy)
    t1, busy1 = best[1]
    t2, busy2 = best[2]
    results = {
        "items": args.items, "duration_s_per_item": args.duration,
        "wall_s_1_worker": round(t1, 3), "wall_s_2_workers": round(t2, 3),
        "speedup_2_workers": round(t1 / t2, 3),
        "cpu_parallelism_2_workers": round(busy2 / t2, 3),
        "task_s_per_item": round(busy1 / args.items, 3),
        "warm_run_s": {str(k): round(v, 2) for k, v in startup.items()},
        "failures": failures, "cpus": os.cpu_count(),
        # other jobs on the machine take their share of the cores from the workers
        "load_average_before_after": [round(load0, 2), round(os.getloadavg()[0], 2)],
    }
    lines = [f"campaign of {args.items} items × {args.duration:g} s (physics model, emulated, "
             "calibrated with one table, diagnosed)",
             f"  1 worker : {t1:7.2f} s  ({busy1 / args.items:.2f} s per task)",
             f"  2 workers: {t2:7.2f} s  ({busy2 / t2:.2f} tasks running on average)",
             f"  speedup on 2 workers: {t1 / t2:.2f}x (target >= 1.8x)"]
    if failures:
        lines.append(f"  {failures} item runs FAILED (see the campaign's results.csv)")
    report(results, args.json, lines)


if __name__ == "__main__":
    main()

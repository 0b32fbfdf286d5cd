"""Processing speed of a recording: calibrate + orbit + diagnose, as a multiple of real time.

A recording of the paper's bench with the 2.8 mm defect (examples/paper-bench.toml: 500 rpm,
3 sensors × 768 edges per revolution, 2 probes at 50 kHz) is emulated and acquired through the
host path (fast pacing) into a temporary folder; then, best of --repeat runs each:

* ``read``: loading the recording's arrays (edges, gaps, probe samples) from HDF5 — the
  baseline every ratio is taken against, measured in this run;
* ``estimate``: the encoder's signature estimated from the recording (joint method) — done
  once per encoder, not per recording;
* ``apply``: the calibration table applied to every sensor's edges (calibrated angles);
* ``orbit``: the orbit on the common time base (Eq. 17); ``probes``: the probe orbit;
* ``diagnose``: order domain, fault order, cage average, indicators (angle sensors and probes,
  automatic probe notch).

``real_time_factor`` = recording duration / (estimate + apply + orbit + probes + diagnose):
the whole chain, calibrate + orbit + diagnose, as ``orbitrig diagnose`` runs it without
``--calibration``. Target: ≥ 50×. ``real_time_factor_with_table`` leaves the estimate out:
the per-recording chain on a rig whose encoder has a table already. ``estimate_share`` =
estimate / (estimate + apply + orbit + probes + diagnose); target: ≤ 0.5.

    python bench/analyze.py [--duration S] [--repeat K] [--json]
"""

from __future__ import annotations

import os
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from bench._common import best_of, parser, peak_rss_mb, report  # noqa: E402
from orbitrig.calibration.procedure import angles_from_edges, estimate_from_edges, make_table  # noqa: E402
from orbitrig.host.acquire import acquire  # noqa: E402
from orbitrig.host.pipeline import orbit_with_table, probe_orbit_of, read_recording  # noqa: E402
from orbitrig.host.rio import open_session  # noqa: E402
from orbitrig.analysis.diagnosis import Settings, diagnose  # noqa: E402
from orbitrig.analysis.orbit import reconstruct  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


def main() -> None:
    p = parser(__doc__.splitlines()[0])
    p.add_argument("--duration", type=float, default=10.0, help="seconds of recording (10)")
    p.add_argument("--repeat", type=int, default=5, help="runs per stage, best kept (5)")
    args = p.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        rec = Path(tmp) / "bench.h5"
        t0 = time.perf_counter()
        with open_session(f"sim:{ROOT / 'examples' / 'paper-bench.toml'}", pace="fast") as board:
            acquire(board, rec, duration_s=args.duration, quiet=True, overwrite=True,
                    handle_signals=False)
        t_acq = time.perf_counter() - t0
        arrays = read_recording(rec)
        t_read = best_of(lambda: read_recording(rec), args.repeat)
    rig = arrays.rig
    est_holder = {}

    def _estimate():
        est_holder["est"] = estimate_from_edges(rig, arrays.edges, arrays.start_tick,
                                                arrays.clock_hz, method="joint", gaps=arrays.gaps)

    t_est = best_of(_estimate, args.repeat)
    table = make_table(est_holder["est"], rig)
    ang = {}

    def _apply():
        ang["a"] = angles_from_edges(rig, arrays.edges, arrays.start_tick, arrays.clock_hz,
                                     table=table, gaps=arrays.gaps)

    t_apply = best_of(_apply, args.repeat)
    names = list(ang["a"])
    th = [rig.sensor(n).angle_rad for n in names]

    def _orbit():
        return reconstruct([ang["a"][n].t for n in names], [ang["a"][n].angle for n in names], th,
                           rig.encoder.radius_m, names=names)

    t_orbit = best_of(_orbit, args.repeat)
    orbit_ = orbit_with_table(arrays, table)
    t_probes = best_of(lambda: probe_orbit_of(arrays), args.repeat)
    po = probe_orbit_of(arrays)
    b = rig.test_bearing()
    settings = Settings(fault_order=b.fault_order("inner"), n_elements=b.n_elements)
    t_diag = best_of(lambda: diagnose(orbit_, settings, po), args.repeat)
    d = diagnose(orbit_, settings, po)
    dur = orbit_.duration_s
    chain = t_apply + t_orbit + t_probes + t_diag
    cpu0 = time.process_time()
    _apply(), _orbit(), probe_orbit_of(arrays), diagnose(orbit_, settings, po)
    cpu_chain = time.process_time() - cpu0
    results = {
        "recording_s": dur,
        "real_time_factor": dur / (chain + t_est),
        "real_time_factor_with_table": dur / chain,
        "estimate_share": t_est / (chain + t_est),
        "chain_s": chain,
        "chain_cpu_s": cpu_chain,
        "stages_s": {"read": t_read, "estimate": t_est, "apply": t_apply, "orbit": t_orbit,
                     "probes": t_probes, "diagnose": t_diag},
        "ratio_to_read": {"chain": chain / t_read, "estimate": t_est / t_read},
        "acquire_s": t_acq,
        "fault_order_estimated": d.fault.estimated,
        "semi_major_axis_m": d.angle.ellipse.semi_major_axis_m,
        "spectral_indicator": d.angle.indicator.value,
        "peak_rss_mb": peak_rss_mb(),
        "load_average_1min": os.getloadavg()[0],
    }
    st = results["stages_s"]
    lines = [f"analysis of a {dur:.2f} s recording of the paper's bench (defect 2.8 mm), best of "
             f"{args.repeat}; baseline = reading it from HDF5: {1e3 * t_read:.1f} ms",
             *(f"  {k:9s} {1e3 * v:8.1f} ms  ({v / t_read:6.2f} × read)" for k, v in st.items()
               if k != "read"),
             f"  calibrate + orbit + diagnose (estimate+apply+orbit+probes+diagnose): "
             f"{1e3 * (chain + t_est):.1f} ms -> {results['real_time_factor']:.1f}× real time "
             f"(target >= 50×); the estimate is {100 * results['estimate_share']:.0f} % of it "
             f"(target <= 50 %)",
             f"  with a table already made (apply+orbit+probes+diagnose): {1e3 * chain:.1f} ms "
             f"-> {results['real_time_factor_with_table']:.1f}× real time",
             f"  (load average {results['load_average_1min']:.1f} on {os.cpu_count()} cores; "
             f"peak RSS {results['peak_rss_mb']:.0f} MiB)"]
    report(results, args.json, lines)


if __name__ == "__main__":
    main()

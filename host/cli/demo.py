"""``orbitrig demo``: the whole chain on the built-in emulator, healthy and with a defect.

1. emulate the paper's bench twice, healthy (``examples/paper-bench-healthy.toml``) and with a
   2.8 mm inner-ring defect (``examples/paper-bench.toml``), and acquire each through the host
   path exactly as from a board (resource ``sim:<scenario>``, fast pacing) into HDF5 recordings;
2. calibrate the encoder on the healthy run (joint method) and keep the table, as a calibration
   engineer would, then apply it to both runs;
3. reconstruct the orbits, diagnose both (fault order, cage order, L, direction, I; angle sensors
   and probes), compare with the emulator's truth;
4. write ``report.html`` (self-contained) and the figures as PNG files into the output folder
   (default ``./orbitrig-demo``) and print a summary table (``--json``: one JSON object).
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

from orbitrig.host.cli import COMMANDS
from orbitrig.host.cli._common import emit_json, examples_dir
from orbitrig.host.cli.diagnose import add_diagnosis_args, diagnosis_options
from orbitrig.host.errors import HostError

if TYPE_CHECKING:
    from rich.console import Console

    from orbitrig.calibration.table import CalibrationTable

SCENARIOS = (("healthy", "paper-bench-healthy.toml"), ("defect", "paper-bench.toml"))


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("demo", help=COMMANDS["demo"],
                       description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("-o", "--output", default="orbitrig-demo", metavar="DIR",
                   help="folder for the recordings, calibration table and report "
                        "(default ./orbitrig-demo)")
    p.add_argument("--duration", type=float, metavar="SECONDS",
                   help="seconds to acquire per run (default: the scenario's, 10 s)")
    p.add_argument("--json", action="store_true", help="print one JSON object of the results")
    add_diagnosis_args(p)
    p.set_defaults(func=run)


class _Steps:
    """Numbered progress lines with the time each step took (silent with --json)."""

    def __init__(self, console: Console | None, total: int) -> None:
        self.console, self.total, self.n = console, total, 0
        self.t0 = time.perf_counter()
        self.times: dict[str, float] = {}

    def run(self, key: str, text: str, fn: Any, *a: Any, **kw: Any) -> Any:
        self.n += 1
        t = time.perf_counter()
        if self.console is not None:
            with self.console.status(f"[{self.n}/{self.total}] {text}..."):
                out = fn(*a, **kw)
        else:
            out = fn(*a, **kw)
        dt = time.perf_counter() - t
        self.times[key] = dt
        if self.console is not None:
            self.console.print(f"[green]✓[/green] [{self.n}/{self.total}] {text} "
                               f"[dim]({dt:.1f} s)[/dim]")
        return out


def _acquire(scenario: Path, out: Path, duration: float | None) -> dict[str, Any]:
    from orbitrig.host.acquire import acquire
    from orbitrig.host.rio import open_session

    with open_session(f"sim:{scenario}", pace="fast") as board:
        summary = acquire(board, out, duration_s=duration, quiet=True, overwrite=True)
    return summary.to_dict()


def _calibrate(recording: Path, out: Path) -> tuple[CalibrationTable, str]:
    from orbitrig.host import pipeline

    cal = pipeline.calibrate(recording, pipeline.CalibrationOptions(method="joint"))
    cal.table.save(out)
    return cal.table, (f"{out.name} (joint method, from the healthy run, "
                       f"{cal.estimate.revolutions} revolutions)")


def run(args: argparse.Namespace) -> int:
    from rich.console import Console

    from orbitrig.host import pipeline
    from orbitrig.host.report import Run, diagnosis_report

    options = diagnosis_options(args)
    console = None if args.json else Console(highlight=False)
    outdir = Path(args.output)
    try:
        outdir.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise HostError(f"{outdir}: cannot create the output folder ({exc.strerror})") from None
    scen = {name: examples_dir() / f for name, f in SCENARIOS}
    for name, p in scen.items():
        if not p.is_file():
            raise HostError(f"{p}: the demo's {name} scenario is missing (set ORBITRIG_EXAMPLES "
                            "to the folder of the shipped examples)")
    steps = _Steps(console, 6)
    if console is not None:
        console.print(f"[bold]orbitrig demo[/bold]: the paper's bench on the emulator, healthy "
                      f"and with a 2.8 mm defect -> {outdir}/", soft_wrap=True)
    recs: dict[str, Path] = {}
    acq: dict[str, dict] = {}
    for name, p in scen.items():
        recs[name] = outdir / f"{name}.h5"
        acq[name] = steps.run(f"acquire_{name}", f"emulate and acquire the {name} bench "
                              f"(sim:{p.name})", _acquire, p, recs[name], args.duration)
    cal_path = outdir / "calibration.json"
    table, cal_text = steps.run("calibrate", "calibrate the encoder on the healthy run",
                                _calibrate, recs["healthy"], cal_path)
    results: dict[str, pipeline.DiagnosisRun] = {}

    def _diagnose_both() -> None:
        for name in recs:
            results[name] = pipeline.diagnose(recs[name], str(cal_path), options)

    steps.run("diagnose", "reconstruct the orbits and diagnose both runs", _diagnose_both)
    report = outdir / "report.html"
    runs = [Run(name, results[name].diagnosis, results[name].facts, results[name].envelope)
            for name in recs]
    written = steps.run("report", "write the report and figures", diagnosis_report, report,
                        "orbitrig demo: the paper's bench, healthy and 2.8 mm defect", runs,
                        source="orbitrig emulator", png_dir=outdir)
    steps.n += 1
    summary = {name: results[name].summary for name in recs}
    h, d = summary["healthy"], summary["defect"]
    verdict = {
        "ordered_by_L": d["semi_major_axis_m"] > h["semi_major_axis_m"],
        "ordered_by_I": d["spectral_indicator"] > h["spectral_indicator"],
        "fault_detected": {"healthy": h["fault_detected"], "defect": d["fault_detected"]},
    }
    if args.json:
        emit_json({"output_dir": str(outdir), "report": str(report), "calibration": str(cal_path),
                   "recordings": {k: str(v) for k, v in recs.items()},
                   "acquisition": acq, "runs": summary, **verdict,
                   "timings_s": steps.times,
                   "total_s": time.perf_counter() - steps.t0, "files": [str(p) for p in written]})
        return 0
    assert console is not None      # set unless --json, which returned above
    _print_summary(console, summary, verdict, written, steps)
    return 0


def _um(v: float) -> str:
    return f"{v * 1e6:.3f} µm"


def _print_summary(console: Console, s: dict[str, Any], verdict: dict[str, Any],
                   written: list[Path], steps: _Steps) -> None:
    from rich.table import Table

    t = Table(title=f"[{steps.n}/{steps.total}] summary")
    t.add_column("figure", justify="left")
    for col in ("healthy", "defect 2.8 mm", "truth"):
        t.add_column(col, justify="right")
    h, d = s["healthy"], s["defect"]
    tr = d.get("truth") or {}
    t.add_row(f"fault order, theory {d['fault_order_theoretical']:.3f}",
              f"{h['fault_order_estimated']:.4f}" + ("" if h["fault_detected"] else " no peak"),
              f"{d['fault_order_estimated']:.4f}",
              f"{tr['fault_order']:.4f}" if tr.get("fault_order") else "-")
    t.add_row("cage order FTF", f"{h['cage_order']:.4f}", f"{d['cage_order']:.4f}",
              f"{(d['truth'] or {}).get('fault_order', 0) / d['n_elements']:.4f}"
              if tr.get("fault_order") else "-")
    rows = (("L", "semi_major_axis_m", _um), ("direction", "direction_deg", lambda v: f"{v:.1f}°"),
            ("I", "spectral_indicator", lambda v: f"{v:.4f}"))
    for label, key, fmt in rows:
        for src, tag in (("angle_sensors", "angle"), ("probes", "probes")):
            if src not in d:
                continue
            truth = "-"
            if key == "direction_deg" and tr.get("defect_angle_deg") is not None:
                truth = f"{tr['defect_angle_deg']:.1f}°"
            healthy = "-" if key == "direction_deg" else fmt(h[src][key])
            t.add_row(f"{label} ({tag})", healthy, fmt(d[src][key]), truth)
    for x in (h, d):
        if x.get("truth"):
            a = x["truth"]["angle_sensors"]
            x["_vs"] = f"{a['correlation']:.4f} / {100 * a['rms_error_rel']:.1f} %"
    t.add_row("orbit vs truth (corr/err)", h.get("_vs", "-"), d.get("_vs", "-"), "-")
    console.print(t)
    ok = verdict["ordered_by_L"] and verdict["ordered_by_I"]
    console.print("[green]healthy and defect ordered correctly by L and I[/green]" if ok else
                  "[red]healthy and defect NOT ordered by both L and I[/red]")
    console.print(f"report: {written[0]} ({len(written) - 1} figures beside it); "
                  f"total {time.perf_counter() - steps.t0:.1f} s", soft_wrap=True)

"""The figures and numbers of docs/explanation/paper-reproduction.md, from the results of the study.

    orbitrig campaign examples/paper-study/study.toml -o study-results
    orbitrig campaign examples/paper-study/study-noisy.toml -o study-noisy-results
    python examples/paper-study/figures.py study-results study-noisy-results [--img docs/img]

Fig. 20–21 need orbits, which a campaign does not keep (``keep_recordings = false``): the
healthy and the 6 mm items at 500 rpm, repeat 1, are emulated again from the study's own
scenario files (the same words: the emulator is deterministic) and diagnosed with the study's
calibration table for that speed. Fig. 22–25 are drawn from the results tables. The numbers the
page quotes are printed as one JSON object.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import tempfile
from pathlib import Path

import numpy as np
import pandas as pd

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

from orbitrig.analysis import plots  # noqa: E402
from orbitrig.host.acquire import acquire  # noqa: E402
from orbitrig.host.campaign_report import group, harmonics_figure, indicator_figure, separation  # noqa: E402
from orbitrig.host.pipeline import diagnose  # noqa: E402
from orbitrig.host.rio import open_session  # noqa: E402

BEARINGS = ["healthy", "1.8 mm", "2.8 mm", "6 mm"]
UM = 1e6


def rediagnose(results: Path, df: pd.DataFrame, item: str, tmp: Path):
    """Emulate one item again from its scenario file and diagnose it as the campaign did."""
    row = df.set_index("id").loc[item]
    ref = df[(df["speed_rpm"] == row["speed_rpm"]) & df["calibration_table"].notna()
             & (df["calibration_table"] != "")].iloc[0]
    rec = tmp / f"{item}.h5"
    with open_session(f"sim:{results / 'scenarios' / f'{item}.toml'}", pace="fast") as board:
        acquire(board, rec, quiet=True, handle_signals=False)
    run = diagnose(rec, ref["calibration_table"])
    d, out = run.diagnosis, run.summary
    if not math.isclose(out["semi_major_axis_m"], row["angle_L_m"], rel_tol=1e-6):
        print(f"{item}: L = {out['semi_major_axis_m']:.6g} m now, {row['angle_L_m']:.6g} m in "
              "the study (the code changed since it ran)", file=sys.stderr)
    return d


def peak_to_peak(src) -> float:
    """Extent of the cage-synchronous orbit along its major axis (m)."""
    pat = src.cage.pattern - src.cage.pattern.mean()
    e = src.ellipse
    z = pat.real * math.cos(e.direction_rad) + pat.imag * math.sin(e.direction_rad)
    return float(z.max() - z.min())


def fig20(runs: dict) -> object:
    """Cage-synchronous orbits, healthy and largest defect (columns), probes and angle sensors
    (rows), as the paper's Fig. 20."""
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(2, 2, figsize=(8, 8))
    for j, (name, d) in enumerate(runs.items()):
        # one scale per column (probes and angle sensors compare directly), as in Fig. 20
        lim = 1.15 * max(float(np.abs(s.cage.pattern - s.cage.pattern.mean()).max())
                         for s in (d.probes, d.angle)) * UM
        for i, src in enumerate((d.probes, d.angle)):
            ax = axes[i, j]
            pat = src.cage.pattern - src.cage.pattern.mean()
            closed = np.concatenate([pat, pat[:1]]) * UM
            ax.plot(closed.real, closed.imag, color=plots.COLORS[src.label], lw=1.2)
            ax.set_xlim(-lim, lim)
            ax.set_ylim(-lim, lim)
            ax.set_aspect("equal")
            ax.axhline(0, color="0.85", lw=0.6)
            ax.axvline(0, color="0.85", lw=0.6)
            ax.set_title(f"{name}, {src.label}\nL = {src.ellipse.semi_major_axis_m * UM:.2f} µm, "
                         f"peak to peak {peak_to_peak(src) * UM:.2f} µm", fontsize=9)
            ax.set_xlabel("X (µm)")
            ax.set_ylabel("Y (µm)")
    fig.tight_layout()
    return fig


def table_numbers(df: pd.DataFrame) -> dict:
    """Means, standard deviations and separations per indicator, source, speed and bearing."""
    out: dict = {}
    for col in ("angle_L_m", "angle_I", "probe_L_m", "probe_I", "angle_E1_m2", "probe_E1_m2"):
        g = group(df, "bearing", "speed_rpm", col)
        scale = UM if col.endswith("_L_m") else (UM ** 2 if col.endswith("_m2") else 1.0)
        out[col] = {str(s): {str(b): [round(float(g.mean[i, j] * scale), 4),
                                      round(float(g.std[i, j] * scale), 4)]
                             for j, b in enumerate(g.x_levels)}
                    for i, s in enumerate(g.series_levels)}
        out[col + "_separated"] = {str(s): sep for s, sep in zip(g.series_levels, separation(g))}
    ok = df[df["status"] == "ok"]
    out["axis_deg"] = {b: [round(float(ok[ok.bearing == b].angle_axis_deg.mean()), 1),
                           round(float(ok[ok.bearing == b].angle_axis_deg.std()), 1)]
                       for b in BEARINGS}
    out["direction_deg"] = {b: round(float(ok[ok.bearing == b].angle_direction_deg.mean()), 1)
                            for b in BEARINGS}
    out["fault_order_error_max"] = float((ok.fault_order_estimated
                                          - ok.truth_fault_order).abs().max())
    out["items_ok"] = int(len(ok))
    out["task_s_mean"] = round(float(ok.wall_s.mean()), 2)
    return out


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("study", type=Path)
    p.add_argument("noisy", type=Path, nargs="?")
    p.add_argument("--img", type=Path, default=ROOT / "docs" / "img")
    a = p.parse_args()
    a.img.mkdir(parents=True, exist_ok=True)
    df = pd.read_parquet(a.study / "results.parquet")
    numbers: dict = {"study": table_numbers(df)}
    with tempfile.TemporaryDirectory() as tmp:
        runs = {"healthy": rediagnose(a.study, df, "healthy-500rpm-r1", Path(tmp)),
                "6 mm": rediagnose(a.study, df, "6-mm-500rpm-r1", Path(tmp))}
    numbers["fig20"] = {name: {src.label: {"L_um": src.ellipse.semi_major_axis_m * UM,
                                           "pp_um": peak_to_peak(src) * UM,
                                           "direction_deg": src.ellipse.direction_deg}
                               for src in (d.probes, d.angle)}
                        for name, d in runs.items()}
    png = {"fig20-orbits.png": fig20(runs),
           "fig21-projection.png": plots.projection_figure(runs["6 mm"],
                                                           "6 mm defect, 500 rpm"),
           "fig22-L.png": indicator_figure(df, "bearing", "speed_rpm", "L"),
           "fig25-I.png": indicator_figure(df, "bearing", "speed_rpm", "I"),
           "fig24-harmonics-angle.png": harmonics_figure(df, "bearing", "speed_rpm", "angle",
                                                         "angle sensors")}
    if a.noisy is not None:
        dn = pd.read_parquet(a.noisy / "results.parquet")
        numbers["noisy"] = table_numbers(dn)
        with tempfile.TemporaryDirectory() as tmp:
            for item in ("healthy-500rpm-r1", "healthy-200rpm-r1"):
                d = rediagnose(a.noisy, dn, item, Path(tmp))
                numbers["noisy"][f"{item}_pp_um"] = {src.label: peak_to_peak(src) * UM
                                                     for src in (d.probes, d.angle)}
        png["noisy-fig22-L.png"] = indicator_figure(dn, "bearing", "speed_rpm", "L")
        png["noisy-fig25-I.png"] = indicator_figure(dn, "bearing", "speed_rpm", "I")
        png["noisy-fig24-harmonics-angle.png"] = harmonics_figure(dn, "bearing", "speed_rpm",
                                                                  "angle", "angle sensors")
    for name, fig in png.items():
        (a.img / name).write_bytes(plots.png_bytes(fig, dpi=72))
    print(json.dumps(numbers))


if __name__ == "__main__":
    main()

"""Import throughput and the toothed-wheel figures of a real capture.

* ``csv_edges_per_s``: a logic analyser's CSV export (``Time[s], Channel 0, Channel 1``, one
  row per transition, 0.25 µs steps) of --rows rows made into a recording by
  ``orbitrig.host.importing.base.import_recording`` (edges of both channels); baseline measured
  in the same run: pandas' C parser reading the same file (``csv_vs_parse``: import time over
  parse time);
* ``tdms_mb_per_s``: a TDMS file written by npTDMS (two sensors' edge timestamps in seconds and
  two 50 kHz waveforms, --tdms-mb in all) imported with ``--map``; baseline: npTDMS reading it
  (``tdms_vs_read``);
* ``wheel_edges_per_s``: a 60-2 toothed wheel's edges (--wheel-revs revolutions with a 1 %
  speed ripple, made by ``orbitrig.sim.encoder.ToothedWheel``) numbered through its gaps by
  ``number_edges``; baseline: ``np.sort`` of the same times (``wheel_vs_sort``);
  ``wheel_estimate_s``: numbering plus the tooth angles (``estimate_wheel``);
* the real 36-2-1 crank wheel of the rusEFI capture ``4b11-running.csv`` (when present):
  ``gap_deg``, ``pitch_deg``, ``pattern_rms_deg`` (orders above 4), ``split_half_rms_deg``
  (first against second half of the revolutions), ``uncertainty_rms_deg`` and
  ``calibrate_s`` (import + numbering + tooth angles).

    python bench/import.py [--rows N] [--tdms-mb M] [--wheel-revs R] [--repeat K] [--json]
"""

from __future__ import annotations

import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from bench._common import best_of, parser, report  # noqa: E402
from orbitrig.host.importing.base import ImportOptions, import_recording  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
REAL = ROOT / ".." / "shared" / "realdata" / "rusefi_trigger" / "4b11-running.csv"

RIG = """
[encoder]
pole_pairs = 48
[[sensor]]
name = "a"
angle_deg = 0
channel = 0
[[sensor]]
name = "b"
angle_deg = 120
channel = 1
[[probe]]
name = "px"
angle_deg = 0
channel = 0
[[probe]]
name = "py"
angle_deg = 90
channel = 1
"""


def make_csv(path: Path, rows: int) -> int:
    """A two-channel transition list of ``rows`` rows; returns the edges it holds."""
    rng = np.random.default_rng(1)
    step = 0.25e-6
    ticks = np.cumsum(rng.integers(40, 400, rows))
    ch = rng.integers(0, 2, rows)
    lv = np.zeros((rows, 2), np.int64)
    for c in (0, 1):
        lv[:, c] = np.cumsum(ch == c) % 2
    t = ticks * step
    text = "\n".join(f"{x:.8f}, {a}, {b}" for x, a, b in zip(t, lv[:, 0], lv[:, 1]))
    path.write_text("Time[s], Channel 0, Channel 1\n" + text + "\n")
    return rows - 1


def make_tdms(path: Path, mb: float) -> None:
    """Edge timestamps (s) of two sensors and two 50 kHz waveforms, about ``mb`` MB."""
    from nptdms import ChannelObject, GroupObject, RootObject, TdmsWriter

    n_wave = int(mb * 1e6 / 8 / 3)
    n_edge = n_wave // 2
    rng = np.random.default_rng(2)
    ta = np.cumsum(rng.uniform(5e-6, 2e-5, n_edge))
    tb = np.cumsum(rng.uniform(5e-6, 2e-5, n_edge))
    x = 1e-5 * np.sin(np.arange(n_wave) * 0.01)
    with TdmsWriter(str(path)) as w:
        w.write_segment([RootObject(properties={"test": "bench"}), GroupObject("enc"),
                         ChannelObject("enc", "A", ta), ChannelObject("enc", "B", tb),
                         ChannelObject("vib", "X", x, properties={"wf_increment": 2e-5,
                                                                 "unit_string": "m"}),
                         ChannelObject("vib", "Y", x, properties={"wf_increment": 2e-5,
                                                                 "unit_string": "m"})])


def wheel_speed(revs: int, repeat: int) -> dict:
    """Numbering and tooth angles of a 60-2 wheel's ``revs`` revolutions, against a sort."""
    from orbitrig.calibration.toothed_wheel import estimate_wheel, number_edges, wheel_pattern
    from orbitrig.fpga.rig import Encoder
    from orbitrig.sim.encoder import ToothedWheel

    w = ToothedWheel.build(60, [58, 59], seed=1)
    ang, _ = w.edge_angles("rising")
    allang = (np.arange(revs)[:, None] * 2 * np.pi + ang[None, :]).ravel() + 0.01
    omega = 2 * np.pi * 50 * (1 + 0.01 * np.sin(allang / 40))
    t = np.cumsum(np.diff(allang, prepend=0.0) / omega)
    enc = Encoder(teeth=60, missing_teeth=(58, 59))
    pat = wheel_pattern(enc, "rising")
    t_num = best_of(lambda: number_edges(t, pat), repeat)
    t_sort = best_of(lambda: np.sort(t), repeat)
    t_est = best_of(lambda: estimate_wheel("crank", t, enc, "rising"), repeat)
    return {"wheel_edges": int(t.size), "wheel_edges_per_s": t.size / t_num,
            "wheel_number_s": t_num, "wheel_sort_s": t_sort, "wheel_vs_sort": t_num / t_sort,
            "wheel_estimate_s": t_est}


def real_wheel(tmp: Path) -> dict:
    from orbitrig.host import pipeline

    if not REAL.is_file():
        return {"real_capture": f"absent ({REAL})"}
    t0 = time.perf_counter()
    rec = tmp / "4b11.h5"
    import_recording(REAL, rec, ROOT / "examples" / "wheel-36-2-1.toml", overwrite=True)
    w = pipeline.calibrate_wheel(rec)["crank"]
    dt = time.perf_counter() - t0
    return {"gap_deg": [round(float(g), 4) for g in w.gap_deg],
            "pitch_deg": round(w.pitch_deg, 5), "pattern_rms_deg": w.pattern_rms_deg,
            "split_half_rms_deg": w.split_half_rms_deg,
            "uncertainty_rms_deg": w.uncertainty_rms_deg, "revolutions": w.revolutions,
            "calibrate_s": dt}


def main() -> None:
    p = parser(__doc__.splitlines()[0])
    p.add_argument("--rows", type=int, default=1_000_000, help="CSV rows (default 10⁶)")
    p.add_argument("--tdms-mb", type=float, default=100.0, help="TDMS size (default 100 MB)")
    p.add_argument("--wheel-revs", type=int, default=20_000,
                   help="revolutions of the 60-2 wheel (default 20 000: 1.16 M edges)")
    p.add_argument("--repeat", type=int, default=3, help="best of K runs (default 3)")
    a = p.parse_args()
    import pandas as pd
    from nptdms import TdmsFile

    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        rig = tmp / "rig.toml"
        rig.write_text(RIG)
        csv = tmp / "la.csv"
        edges = make_csv(csv, a.rows)
        out = tmp / "csv.h5"
        t_csv = best_of(lambda: import_recording(csv, out, rig, overwrite=True), a.repeat)
        t_parse = best_of(lambda: pd.read_csv(csv, skipinitialspace=True, dtype=np.float64),
                          a.repeat)
        tdms = tmp / "lab.tdms"
        make_tdms(tdms, a.tdms_mb)
        mb = tdms.stat().st_size / 1e6
        opts = ImportOptions(mapping={"a": "enc/A", "b": "enc/B", "px": "vib/X",
                                      "py": "vib/Y"})
        t_tdms = best_of(lambda: import_recording(tdms, tmp / "tdms.h5", rig, options=opts,
                                                  overwrite=True), a.repeat)
        t_read = best_of(lambda: TdmsFile.read(str(tdms)), a.repeat)
        wheel = real_wheel(tmp)
    speed = wheel_speed(a.wheel_revs, a.repeat)
    res = {"csv_rows": a.rows, "csv_edges": edges, "csv_edges_per_s": edges / t_csv,
           "csv_import_s": t_csv, "csv_parse_s": t_parse, "csv_vs_parse": t_csv / t_parse,
           "tdms_mb": mb, "tdms_mb_per_s": mb / t_tdms, "tdms_import_s": t_tdms,
           "tdms_read_s": t_read, "tdms_vs_read": t_tdms / t_read, **speed, **wheel}
    lines = [f"CSV: {edges} edges in {t_csv:.3f} s = {edges / t_csv / 1e6:.2f} M edges/s "
             f"({t_csv / t_parse:.2f}x pandas' parse alone, {t_parse:.3f} s)",
             f"TDMS: {mb:.1f} MB in {t_tdms:.3f} s = {mb / t_tdms:.0f} MB/s "
             f"({t_tdms / t_read:.2f}x npTDMS's read alone, {t_read:.3f} s)",
             f"60-2 wheel: {speed['wheel_edges']} edges numbered in "
             f"{speed['wheel_number_s']:.3f} s = {speed['wheel_edges_per_s'] / 1e6:.2f} M "
             f"edges/s ({speed['wheel_vs_sort']:.1f}x a sort of the times); with the tooth "
             f"angles {speed['wheel_estimate_s']:.3f} s"]
    if "gap_deg" in wheel:
        lines.append(f"4B11 36-2-1 wheel: gaps {wheel['gap_deg']} deg, pitch "
                     f"{wheel['pitch_deg']} deg, pattern {wheel['pattern_rms_deg']:.4f} deg RMS, "
                     f"halves differ by {wheel['split_half_rms_deg']:.4f} deg RMS, uncertainty "
                     f"{wheel['uncertainty_rms_deg']:.4f} deg RMS ({wheel['revolutions']} revs)")
    else:
        lines.append(f"4B11 capture: {wheel['real_capture']}")
    report(res, a.json, lines)


if __name__ == "__main__":
    main()

"""Write the envelope-diagnosis figures of docs/explanation/envelope-diagnosis.md into docs/img/:
the four CWRU records (imported from the real-data folder beside the project, as ``orbitrig
import`` does) and the emulated bench with an accelerometer (examples/paper-bench-vibration.toml),
and print each record's decisions as a Markdown table row.

    python docs/make_envelope_figures.py [--data DIR]
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

from orbitrig.analysis import envelope_plots, plots
from orbitrig.host import pipeline
from orbitrig.host.importing.base import ImportOptions, import_recording

ROOT = Path(__file__).resolve().parents[1]
IMG = ROOT / "docs" / "img"
RECORDS = [("IR007", "12k_Drive_End_IR007_0_105.mat", "X105_DE_time", 12000, 1797),
           ("OR007@6", "12k_Drive_End_OR007@6_0_130.mat", "X130_DE_time", 12000, 1796),
           ("B007", "12k_Drive_End_B007_0_118.mat", "X118_DE_time", 12000, 1796),
           ("normal", "normal_0_97.mat", "X097_DE_time", 48000, 1796)]


def row(name: str, r: object) -> str:
    from orbitrig.analysis.bearing_faults import EnvelopeResult

    assert isinstance(r, EnvelopeResult)
    ev = {e.fault: e for e in r.evidence}
    cells = [f"{ev[k].harmonics} / {ev[k].snr_db:.1f} dB" for k in ("inner", "outer", "element",
                                                                   "cage")]
    called = ", ".join(e.fault for e in r.faults) or "none"
    kurt = f" (kurtosis {r.kurtogram.kurtosis_max:.2f})" if r.kurtogram is not None else ""
    return (f"| {name}{kurt} | {r.band_hz[0]:.0f}-{r.band_hz[1]:.0f} Hz | {60 * r.speed_hz:.1f} | "
            + " | ".join(cells) + f" | **{called}** |")


def save(stem: str, r: object) -> None:
    from orbitrig.analysis.bearing_faults import EnvelopeResult

    assert isinstance(r, EnvelopeResult)
    (IMG / f"{stem}-envelope.png").write_bytes(
        plots.png_bytes(envelope_plots.envelope_spectrum_figure(r), dpi=90))
    if r.kurtogram is not None:
        (IMG / f"{stem}-kurtogram.png").write_bytes(
            plots.png_bytes(envelope_plots.kurtogram_figure(r.kurtogram), dpi=90))


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--data", type=Path, default=ROOT / ".." / "shared" / "realdata" / "cwru")
    args = p.parse_args()
    rig = ROOT / "examples" / "cwru-drive-end-rig.toml"
    print("| record | band | rpm | inner | outer | element | cage | called |")
    print("|---|---|---|---|---|---|---|---|")
    with tempfile.TemporaryDirectory() as tmp:
        for name, file, var, fs, rpm in RECORDS:
            out = Path(tmp) / f"{name.replace('@', '_')}.h5"
            import_recording(args.data / file, out, rig, "mat", ImportOptions(
                mapping={"DE": var}, fs=float(fs), unit="g", speed_rpm=float(rpm)))
            (r,) = pipeline.diagnose_envelope(out).envelope
            save(f"cwru-{name.replace('@', '_').lower()}", r)
            print(row(name, r))
        from orbitrig.host.acquire import acquire
        from orbitrig.host.rio import open_session

        rec = Path(tmp) / "bench.h5"
        with open_session(f"sim:{ROOT / 'examples' / 'paper-bench-vibration.toml'}",
                          pace="fast") as board:
            acquire(board, rec, duration_s=6.0, quiet=True, overwrite=True)
        run = pipeline.diagnose(rec)
        (r,) = run.envelope
        save("bench-vibration", r)
        print(row("emulated bench", r))
        print("envelope: " + "; ".join(f"{e.fault} at {e.order:.4f}" for e in r.faults))
        f = run.diagnosis.fault
        print(f"angle sensors: fault order {f.estimated:.4f} (peak ratio {f.peak_ratio:.3g}), "
              f"L {run.diagnosis.angle.ellipse.semi_major_axis_m * 1e6:.3f} um, "
              f"I {run.diagnosis.angle.indicator.value:.3f}")
        if run.diagnosis.probes is not None:
            pr = run.diagnosis.probes
            print(f"probes: fault order {pr.fault.estimated:.4f}, "
                  f"L {pr.ellipse.semi_major_axis_m * 1e6:.3f} um, I {pr.indicator.value:.3f}")


if __name__ == "__main__":
    main()

"""Self-contained HTML reports of a diagnosis: one file, images inlined as base64 PNG, no
external style sheet or script, so it can be mailed or archived with the recording.

``diagnosis_figures`` renders the figures of one or more diagnosed runs
(``orbitrig.analysis.plots``); ``render_html`` assembles sections of text, tables and figures;
``write_report`` writes the file and, on request, the PNGs beside it.
"""

from __future__ import annotations

import base64
import html
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from orbitrig.analysis import envelope_plots, plots
from orbitrig.analysis.bearing_faults import EnvelopeResult
from orbitrig.analysis.diagnosis import Diagnosis
from orbitrig.common import version
from orbitrig.host.errors import ReportError


@dataclass
class Image:
    """One figure: a file-name stem, a title, a caption (how to read it) and PNG bytes."""

    name: str
    title: str
    caption: str
    png: bytes


@dataclass
class Section:
    """A report section: paragraphs, an optional table (first row = header) and figures."""

    title: str
    paragraphs: list[str] = field(default_factory=list)
    table: list[list[str]] = field(default_factory=list)
    images: list[Image] = field(default_factory=list)


_CSS = """
body{font-family:-apple-system,Segoe UI,Helvetica,Arial,sans-serif;margin:2em auto;max-width:72em;
color:#222;line-height:1.45;padding:0 1em}
h1{font-size:1.6em;margin-bottom:.2em}h2{font-size:1.25em;border-bottom:1px solid #ddd;
padding-bottom:.2em;margin-top:2em}.meta{color:#666;font-size:.9em}
table{border-collapse:collapse;margin:1em 0;font-size:.92em}
th,td{border:1px solid #ccc;padding:.3em .7em;text-align:right}
th:first-child,td:first-child{text-align:left}th{background:#f3f5f8}
figure{margin:1.2em 0}figure img{max-width:100%;border:1px solid #eee}
figcaption{color:#444;font-size:.9em;margin-top:.3em}
.note{background:#fff7e0;border-left:4px solid #e6a700;padding:.4em .8em;margin:.5em 0}
"""


def render_html(title: str, sections: Sequence[Section], meta: dict[str, str] | None = None,
                notes: Sequence[str] = ()) -> str:
    """The report as one HTML document (str)."""
    e = html.escape
    out = ["<!DOCTYPE html>", "<html lang=\"en\"><head><meta charset=\"utf-8\">",
           f"<title>{e(title)}</title><style>{_CSS}</style></head><body>", f"<h1>{e(title)}</h1>"]
    if meta:
        out.append("<p class=\"meta\">" + " · ".join(f"{e(k)}: {e(v)}" for k, v in meta.items())
                   + "</p>")
    for n in notes:
        out.append(f"<div class=\"note\">{e(n)}</div>")
    for s in sections:
        out.append(f"<h2>{e(s.title)}</h2>")
        out.extend(f"<p>{e(p)}</p>" for p in s.paragraphs)
        if s.table:
            head, *rows = s.table
            out.append("<table><tr>" + "".join(f"<th>{e(c)}</th>" for c in head) + "</tr>")
            out.extend("<tr>" + "".join(f"<td>{e(c)}</td>" for c in r) + "</tr>" for r in rows)
            out.append("</table>")
        for im in s.images:
            b64 = base64.b64encode(im.png).decode("ascii")
            out.append(f"<figure><img alt=\"{e(im.title)}\" src=\"data:image/png;base64,{b64}\">"
                       f"<figcaption><b>{e(im.title)}.</b> {e(im.caption)}</figcaption></figure>")
    out.append("</body></html>")
    return "\n".join(out)


def write_report(path: str | Path, title: str, sections: Sequence[Section],
                 meta: dict[str, str] | None = None, notes: Sequence[str] = (),
                 png_dir: str | Path | None = None) -> list[Path]:
    """Write the HTML report (and each figure as ``<png_dir>/<name>.png`` when ``png_dir`` is
    given). Returns the paths written."""
    p = Path(path)
    written = []
    try:
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text(render_html(title, sections, meta, notes), encoding="utf-8")
        written.append(p)
    except OSError as exc:
        raise ReportError(f"{exc.filename or p}: cannot write the report ({exc.strerror})") \
            from None
    if png_dir is not None:
        written += save_images(png_dir, [im for s in sections for im in s.images])
    return written


def default_meta(source: str) -> dict[str, str]:
    """Generated time, orbitrig version and source line of a report."""
    return {"generated": time.strftime("%Y-%m-%d %H:%M:%S"), "orbitrig": version(),
            "source": source}


def _um(v: float) -> str:
    return f"{v * 1e6:.3f}"


def summary_table(runs: Sequence[tuple[str, Diagnosis | None]]) -> list[list[str]]:
    """The key figures of each run and source as table rows (header first)."""
    rows = [["run", "source", "fault order f̂0", "cage order", "L (µm)", "defect axis (°)",
             "larger excursions (°)", "I", "residual RMS (µm)"]]
    for name, d in runs:
        if d is None:
            continue
        for src in [d.angle] + ([d.probes] if d.probes is not None else []):
            e = src.ellipse
            rows.append([name, src.label, f"{src.fault.estimated:.4f}", f"{d.cage_order:.4f}",
                         _um(e.semi_major_axis_m), f"{e.axis_deg:.1f}",
                         f"{e.direction_deg:.1f}" if e.sided else "either way",
                         f"{src.indicator.value:.3f}",
                         _um(float(np.sqrt(np.mean(np.abs(src.residual) ** 2))))])
    return rows


def _called(r: EnvelopeResult) -> str:
    return "; ".join(f"{e.fault} at {e.order:.3f} ({e.harmonics} harmonics, {e.snr_db:.1f} dB)"
                     for e in r.faults) or "no fault stands out"


def side_by_side_table(runs: Sequence[Run]) -> list[list[str]]:
    """What each method sees, one row per run and method (header first): the angle sensors'
    and the probes' orbit indicators (fault order found, L, I) and each accelerometer's
    envelope diagnosis (band, faults called)."""
    rows = [["run", "method", "what it sees"]]
    for r in runs:
        d = r.diagnosis
        if d is not None:
            for src in [d.angle] + ([d.probes] if d.probes is not None else []):
                f = src.fault
                rows.append([r.name, f"orbit, {src.label}",
                             f"fault order {f.estimated:.4f} ("
                             f"{'a line stands out' if f.detected else 'no line stands out'}),"
                             f" L {_um(src.ellipse.semi_major_axis_m)} µm, "
                             f"I {src.indicator.value:.3f}"])
        for e in r.envelope:
            rows.append([r.name, f"envelope, accelerometer {e.channel}",
                         f"band {e.band_hz[0]:.0f}-{e.band_hz[1]:.0f} Hz: {_called(e)}"])
    return rows


def envelope_images(name: str, results: Sequence[EnvelopeResult]) -> list[Image]:
    """The envelope diagnosis's figures of one run: per accelerometer, the kurtogram (when it
    chose the band) and the envelope spectrum with the fault bands."""
    stem = "".join(c if c.isalnum() or c in "-_" else "_" for c in name)
    out = []
    for r in results:
        ch = "".join(c if c.isalnum() or c in "-_" else "_" for c in r.channel)
        if r.kurtogram is not None:
            out.append(Image(f"{stem}-{ch}-kurtogram", f"{name}: fast kurtogram of {r.channel}", (
                "Spectral kurtosis of the accelerometer signal in the bands of the 1/3-binary "
                "tree (level k: 2^k bands; top row: the whole band). Impulsive bearing shocks "
                "raise it in the bands their resonance excites; the outlined band, the largest "
                "kurtosis among the bands wide enough for the fault harmonics, is demodulated."),
                plots.png_bytes(envelope_plots.kurtogram_figure(r.kurtogram))))
        out.append(Image(f"{stem}-{ch}-envelope", f"{name}: envelope spectrum of {r.channel}", (
            "Welch PSD of the squared envelope of the band, order-tracked on the shaft angle "
            f"({r.speed_source}), in dB above its running median. Shaded: "
            f"±{100 * r.settings.search:.0f} % around the first "
            "harmonics of each fault order of the test bearing (inner BPFI, outer BPFO, element "
            "2·BSF, cage FTF); dashed: the harmonics of a fault called (dotted: the rotating "
            f"ring's ±1 shaft-order sidebands). Result: {_called(r)}."),
            plots.png_bytes(envelope_plots.envelope_spectrum_figure(r))))
    return out


def diagnosis_images(name: str, d: Diagnosis | None,
                     envelope: Sequence[EnvelopeResult] = ()) -> list[Image]:
    """The per-run figures: orbits, principal-direction projection, order spectra, then the
    envelope diagnosis's (kurtogram, envelope spectrum)."""
    if d is None:
        return envelope_images(name, envelope)
    return _orbit_images(name, d) + envelope_images(name, envelope)


def _orbit_images(name: str, d: Diagnosis) -> list[Image]:
    stem = "".join(c if c.isalnum() or c in "-_" else "_" for c in name)
    f0 = d.fault_order_used
    return [
        Image(f"{stem}-orbit", f"{name}: orbits", (
            "Left: the orbit as reconstructed over three revolutions (revolution-periodic "
            "runout included). Middle: the non-synchronous part (revolution average removed) "
            f"band-limited to {d.settings.band_harmonics} fault harmonics. Right: its "
            f"cage-synchronous average over {d.angle.cage.n_periods} cage periods with the PCA "
            "ellipse (dashed) and its major axis, the defect's axis (arrow, length L, towards "
            "the side of the larger excursions). Compare with the paper's Fig. 20."),
            plots.png_bytes(plots.orbit_figure(d, name))),
        Image(f"{stem}-projection", f"{name}: displacement on the principal direction", (
            f"One cage period ({d.settings.n_elements} element passes at order {f0:.3f}) of the "
            "cage-synchronous average projected on the direction of largest variance, positive "
            "towards the larger excursions: each pulse is an element entering and leaving the "
            "defect zone (paper's Fig. 21)."),
            plots.png_bytes(plots.projection_figure(d, f"{name}: defect-linked displacement"))),
        Image(f"{stem}-spectrum", f"{name}: order spectra", (
            "Welch PSD of the complex orbit X + iY against order (negative orders: whirl "
            "against the rotation) before (grey) and after the cage-synchronous average "
            "(colour). The average is a comb at multiples of the cage order; the fault "
            "harmonics ±k·f̂0 are marked, orange for those summed in I (paper's Fig. 18)."),
            plots.png_bytes(plots.spectrum_figure(d, name))),
    ]


def comparison_images(runs: Sequence[tuple[str, Diagnosis]]) -> list[Image]:
    """Figures comparing runs: per-harmonic energies and the two indicators."""
    return [
        Image("harmonics", "Energy per fault harmonic", (
            "Mean of the positive- and negative-order energies at each harmonic of the fault "
            "order, µm² (paper's Fig. 23 for probes, Fig. 24 for angle sensors)."),
            plots.png_bytes(plots.harmonics_figure(runs))),
        Image("indicators", "Indicators", (
            "Left: semi-major axis L = √(2λ) of the cage-synchronous orbit (paper's Fig. 22). "
            "Right: I = Σ_{k=2..10} log(1 + (S_k⁺ + S_k⁻)/2), S in µm² (paper's Fig. 25). A "
            "defect raises both; I also separates small defects."),
            plots.png_bytes(plots.indicators_figure(runs))),
    ]


@dataclass
class Run:
    """One diagnosed recording in a report: a short name, the diagnosis and facts about it
    (label, value) such as the recording, the calibration used and the truth comparison."""

    name: str
    diagnosis: Diagnosis | None
    facts: list[tuple[str, str]] = field(default_factory=list)
    envelope: list[EnvelopeResult] = field(default_factory=list)


_READING = (
    "How to read it: the orbit is reconstructed from the three angle sensors (paper Eq. 17) and, "
    "for comparison, measured by the proximity probes. Everything fixed to the shaft (encoder "
    "residue, runout, the probes' conductivity pattern) is removed by the revolution-synchronous "
    "average; what is left is averaged again at the cage period to isolate the defect. L is the "
    "semi-major axis of that orbit's PCA ellipse, whose axis passes through the defect; the "
    "larger excursions lie on one side of it, towards the defect or away from it depending on "
    "which ring carries the defect and which turns with the shaft (away from a defect on a "
    "stationary inner ring whose outer ring turns, as on the paper's bench; 'either way' when "
    "pulses and gaps are alike). I sums the energies at harmonics 2-10 of the fault order. "
    "docs/explanation/diagnosis-chain.md explains each step.")


_SIDE_BY_SIDE = (
    "Each method on the same recording: the orbit from the angle sensors and from the probes "
    "(the fault order found in the non-synchronous orbit, L and I) and the classical envelope "
    "analysis of each accelerometer (a fault is called when three of its first four harmonics "
    "stand 10 dB above the envelope spectrum's running median, or two by 15 dB on average). "
    "docs/explanation/envelope-diagnosis.md explains the envelope chain.")


def diagnosis_report(path: str | Path, title: str, runs: Sequence[Run],
                     notes: Sequence[str] = (), source: str = "",
                     png_dir: str | Path | None = None) -> list[Path]:
    """Write the report of one or more diagnosed runs (summary table, per-run facts and
    figures, comparison figures); returns the files written (HTML first, then PNGs)."""
    named = [(r.name, r.diagnosis) for r in runs]
    orbit_runs = [(n, d) for n, d in named if d is not None]
    sections = []
    if orbit_runs:
        sections.append(Section("Summary", [_READING], summary_table(named)))
    if any(r.envelope for r in runs):
        sections.append(Section("Side by side", [_SIDE_BY_SIDE], side_by_side_table(runs)))
    for r in runs:
        d = r.diagnosis
        facts = [["item", "value"]] + [[k, v] for k, v in r.facts]
        if d is not None:
            facts.append(["settings", f"fault order f0 {d.settings.fault_order:.4f}, "
                                      f"{d.settings.n_elements} elements, "
                                      f"{d.angle.order.samples_per_rev} samples/rev, "
                                      f"{d.angle.order.n_revs} rev"])
        for n in (d.notes if d is not None else []) + [x for e in r.envelope for x in e.notes]:
            facts.append(["note", n])
        sections.append(Section(r.name, [], facts, diagnosis_images(r.name, d, r.envelope)))
    if orbit_runs:
        sections.append(Section("Indicators", [], [], comparison_images(orbit_runs)))
    return write_report(path, title, sections, default_meta(source or ", ".join(
        r.name for r in runs)), notes, png_dir)


def save_images(directory: str | Path, images: Sequence[Image]) -> list[Path]:
    """Write figures as ``<directory>/<name>.png``; returns the paths."""
    d = Path(directory)
    out = []
    try:
        d.mkdir(parents=True, exist_ok=True)
        for im in images:
            q = d / f"{im.name}.png"
            q.write_bytes(im.png)
            out.append(q)
    except OSError as exc:
        raise ReportError(f"{exc.filename or d}: cannot write the figures ({exc.strerror})") \
            from None
    return out

"""Figures render and the HTML report is self-contained (images inlined, text escaped)."""

from __future__ import annotations

import base64
import re

import numpy as np
import pytest

from orbitrig.analysis import plots
from orbitrig.analysis.diagnosis import Settings, diagnose
from orbitrig.analysis.orbit import reconstruct
from orbitrig.analysis.probes import probe_orbit
from orbitrig.host.report import (
    Image,
    Section,
    comparison_images,
    diagnosis_images,
    summary_table,
    render_html,
    write_report,
)
from tests.analysis.analysis_synthetic import SynthMotion, SynthRig, edges, probe_codes

PNG = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
def runs():
    out = []
    rig = SynthRig()
    for name, pulse in (("healthy", 0.0), ("defect", 2e-6)):
        motion = SynthMotion(pulse_m=pulse, defect_deg=120.0)
        times, angles = edges(motion, rig, 3.0)
        orbit = reconstruct(times, angles, rig.angles_rad, rig.radius_m)
        pt, pc = probe_codes(motion, (0.0, 90.0), 3.1, rate_hz=20e3)
        mpc = 10 / 32768 * 2.5e-4
        po = probe_orbit(pt, pc, np.radians([0.0, 90.0]), [mpc, mpc])
        out.append((name, orbit, diagnose(orbit, Settings(6.654, 11, segment_revs=8), po)))
    return out


def test_every_figure_renders(runs):
    named = [(n, d) for n, _, d in runs]
    figs = [plots.orbit_figure(runs[1][2]), plots.projection_figure(runs[1][2]),
            plots.spectrum_figure(runs[1][2]), plots.harmonics_figure(named),
            plots.indicators_figure(named), plots.orbit_time_figure(runs[1][1])]
    for f in figs:
        png = plots.png_bytes(f)
        assert png.startswith(PNG) and len(png) > 10_000


def test_report_is_self_contained_and_escaped(runs, tmp_path):
    named = [(n, d) for n, _, d in runs]
    imgs = diagnosis_images("defect <2.8 mm>", runs[1][2]) + comparison_images(named)
    table = summary_table(named)
    assert table[0][0] == "run" and len(table) == 1 + 2 * 2
    sec = [Section("Summary", ["a < b & c"], table, imgs)]
    out = write_report(tmp_path / "r" / "report.html", "Test <report>", sec,
                       meta={"source": "x.h5"}, notes=["careful"], png_dir=tmp_path / "png")
    html = out[0].read_text(encoding="utf-8")
    assert "Test &lt;report&gt;" in html and "a &lt; b &amp; c" in html
    assert "<script" not in html and "http" not in html.replace("http-equiv", "")
    blobs = re.findall(r'src="data:image/png;base64,([A-Za-z0-9+/=]+)"', html)
    assert len(blobs) == len(imgs) == 5
    assert all(base64.b64decode(b).startswith(PNG) for b in blobs)
    assert sorted(p.name for p in out[1:]) == sorted(f"{i.name}.png" for i in imgs)
    assert "defect__2_8_mm_-orbit.png" in [p.name for p in out[1:]]


def test_render_html_without_figures():
    html = render_html("t", [Section("s", table=[["a", "b"], ["1", "2"]],
                                     images=[Image("n", "title", "cap", PNG + b"x")])])
    assert html.count("<tr>") == 2 and "title" in html

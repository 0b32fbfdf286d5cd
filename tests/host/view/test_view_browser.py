"""The view in a real browser (headless Chromium driven by Playwright): a finished recording's
page, a rig whose names hold HTML and script, the token, and a recording followed while an
emulated acquisition writes it — capture time and words advance, an injected fault appears in the
event log within 2 s — with screenshots as artefacts (see conftest). The acquisitions run at half
and a third of real time (``--pace 0.5``, ``0.3``): the page needs some seconds to load on a
busy 2-core machine, and the viewer's latency does not depend on the pace."""

from __future__ import annotations

import re
import signal
import subprocess
import time
from pathlib import Path

import pytest

from tests.host.view.conftest import (SCENARIO, XSS_NOTE, XSS_SENSOR, save_screenshot, serving)
from tests.orbitrig_command import ORBITRIG

VIEWPORT = {"width": 1400, "height": 1000}
#: the fault the live test injects: s120's line holds its level for 0.6 s from t = 5 s
FAULT = """
[faults.sensor_dropout]
sensor = "s120"
at_s = 5.0
duration_s = 0.6
"""


def _page(browser, errors: list[str]):
    page = browser.new_page()
    page.set_viewport_size(VIEWPORT)
    page.on("pageerror", lambda e: errors.append(str(e)))
    return page


def _plot_points(page, div: str) -> int:
    return int(page.evaluate(f"""() => {{
        const gd = document.getElementById({div!r});
        return gd && gd.data && gd.data.length ? gd.data[0].x.length : 0; }}"""))


def test_a_finished_recording_shows_its_orbit_and_analysis(browser, finished, artifacts):
    errors: list[str] = []
    with serving(finished) as url:
        page = _page(browser, errors)
        page.goto(url)
        page.wait_for_function("() => document.getElementById('state').textContent"
                               ".startsWith('complete')", timeout=30_000)
        page.wait_for_function("() => { const g = document.getElementById('orbit');"
                               " return g.data && g.data.length && g.data[0].x.length > 100; }",
                               timeout=30_000)
        assert _plot_points(page, "orbit") > 100
        assert page.text_content("#tcap") == "4.000 s"
        page.wait_for_function("() => document.getElementById('an-status').textContent"
                               ".startsWith('window')", timeout=60_000)
        cells = page.locator("#an-summary tbody tr").first.locator("td").all_text_contents()
        assert cells[0] == "angle sensors" and 0.1 < float(cells[1]) < 10   # L in µm
        assert page.locator("#an-figures .plot").count() >= 12
        # zoom the speed chart: the instantaneous speed follows the range
        page.evaluate("Plotly.relayout('speed', {'xaxis.range': [1.0, 1.5]})")
        page.wait_for_function("() => document.getElementById('omega').layout.title.text"
                               ".includes('1.000')", timeout=30_000)
        save_screenshot(page, artifacts, "view-finished", doc_at="#analysis")
        page.close()
    assert errors == []


def test_html_in_names_and_notes_is_shown_as_text_and_never_runs(browser, xss_recording):
    errors: list[str] = []
    with serving(xss_recording) as url:
        page = _page(browser, errors)
        page.goto(url)
        page.wait_for_function("() => document.getElementById('an-status').textContent.length > 0",
                               timeout=60_000)
        page.wait_for_timeout(500)
        assert page.evaluate("typeof window.__pwned") == "undefined"
        assert page.text_content("#note") == XSS_NOTE
        assert XSS_SENSOR in page.text_content("#sensors")
        assert page.text_content("#rig").count("__pwned") == 2
        assert XSS_SENSOR in page.locator("#speed .legendtext").all_text_contents()
        assert page.locator("#sensors img, #note b, #note script").count() == 0
        page.close()
    assert errors == []


def test_a_request_without_the_token_is_refused(browser, finished):
    with serving(finished, token="tok-123") as url:
        page = browser.new_page()
        r = page.goto(url)
        assert r is not None and r.status == 401
        r = page.goto(url + "?token=tok-123")
        assert r is not None and r.status == 200
        page.wait_for_function("() => document.getElementById('state').textContent"
                               ".startsWith('complete')", timeout=30_000)
        page.close()


def test_live_acquisition_advances_and_shows_an_injected_fault(browser, tmp_path, artifacts):
    scn = tmp_path / "fault.toml"
    scn.write_text(SCENARIO.read_text(encoding="utf-8") + FAULT, encoding="utf-8")
    out = tmp_path / "live.h5"
    errors: list[str] = []
    proc = None
    with serving(out, wait=True) as url:
        # the page is open before the acquisition starts: it waits for the recording
        page = _page(browser, errors)
        page.goto(url)
        page.wait_for_function("() => document.getElementById('state').textContent"
                               ".startsWith('waiting')", timeout=60_000)
        proc = subprocess.Popen([*ORBITRIG, "acquire", "--scenario", str(scn), "-o", str(out),
                                 "--duration", "8", "--pace", "0.5", "-q"],
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        try:
            page.wait_for_function("() => document.getElementById('state').textContent "
                                   "=== 'LIVE' && document.getElementById('tcap').textContent "
                                   "!== '0.000 s'", timeout=60_000)
            t1, w1 = page.text_content("#tcap"), page.text_content("#words")
            page.wait_for_timeout(1500)
            t2, w2 = page.text_content("#tcap"), page.text_content("#words")
            assert float(t2.split()[0]) > float(t1.split()[0])          # type: ignore[union-attr]
            assert int(w2.replace(",", "")) > int(w1.replace(",", ""))  # type: ignore[union-attr]
            # the fault: the first highlighted event, at most 2 s after it was recorded
            seen = None
            deadline = time.monotonic() + 60
            while time.monotonic() < deadline:
                wall = page.evaluate("() => { const li = document.querySelector("
                                     "'#events li.fault'); return li ? li.dataset.wall : null; }")
                if wall is not None:
                    seen = time.time() - float(wall)
                    break
                page.wait_for_timeout(50)
            assert seen is not None, "no fault in the event log"
            assert seen <= 2.0
            text = page.locator("#events li.fault").first.text_content() or ""
            assert "s120" in text
            page.wait_for_timeout(1000)
            save_screenshot(page, artifacts, "view-live")
            page.wait_for_function("() => document.getElementById('state').textContent"
                                   ".startsWith('complete')", timeout=60_000)
            page.close()
        finally:
            try:
                proc.communicate(timeout=60)       # an 8 s acquisition ends by itself
            except subprocess.TimeoutExpired:
                proc.send_signal(signal.SIGINT)
                proc.communicate(timeout=60)
    assert proc.returncode == 0
    assert errors == []


def test_acquire_view_serves_the_recording_it_writes(browser, tmp_path):
    out = tmp_path / "r.h5"
    proc = subprocess.Popen([*ORBITRIG, "acquire", "--scenario", str(SCENARIO), "-o", str(out),
                             "--duration", "6", "--pace", "0.3", "-q", "--view",
                             "--view-no-browser"], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    try:
        url = None
        deadline = time.monotonic() + 60
        while url is None and time.monotonic() < deadline:
            line = proc.stdout.readline()                             # type: ignore[union-attr]
            m = re.search(r"(http://\S+)", line)
            url = m.group(1) if m else None
        assert url is not None
        page = browser.new_page()
        page.goto(url)
        page.wait_for_function("() => document.getElementById('state').textContent === 'LIVE'",
                               timeout=30_000)
        assert Path(str(out) + ".live.json").exists()
        page.wait_for_function("() => document.getElementById('fifo').textContent.includes('%')",
                               timeout=30_000)
        page.wait_for_function("() => document.getElementById('state').textContent"
                               ".startsWith('complete')", timeout=60_000)
        page.close()
        assert proc.poll() is None          # the viewer keeps serving after the end
    finally:
        proc.send_signal(signal.SIGINT)
        stdout, stderr = proc.communicate(timeout=60)
    assert proc.returncode == 0, stderr
    assert not Path(str(out) + ".live.json").exists()


@pytest.fixture(autouse=True)
def _quiet_numba_threads(monkeypatch):
    monkeypatch.setenv("OPENBLAS_NUM_THREADS", "1")

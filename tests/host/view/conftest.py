"""Fixtures of the view's tests: recordings made on the emulator, a viewer served in a thread,
and a headless Chromium driven by Playwright.

The browser tests need Debian's Chromium (``apt-get install chromium``; another binary with
``ORBITRIG_CHROMIUM=/path``) and the ``playwright`` package; without them they skip, unless
``ORBITRIG_REQUIRE_BROWSER=1`` (set by ``.ci/run``), where they fail instead. Screenshots go to
``ORBITRIG_ARTIFACTS`` (default: the test's temporary folder); with ``ORBITRIG_WRITE_DOC_IMAGES=1``
the documentation's screenshots (``docs/img/view-*.png``) are written too.
"""

from __future__ import annotations

import os
import shutil
import socket
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[3]
SCENARIO = ROOT / "examples" / "paper-bench.toml"
REQUIRE_BROWSER = os.environ.get("ORBITRIG_REQUIRE_BROWSER", "") not in ("", "0")
WRITE_DOC_IMAGES = os.environ.get("ORBITRIG_WRITE_DOC_IMAGES", "") not in ("", "0")
DOC_IMG = ROOT / "docs" / "img"

#: a rig whose names and note hold HTML and script: the page must show them as text
XSS_SENSOR = "<img src=x onerror=window.__pwned=1>"
XSS_PROBE = "<script>window.__pwned=2</script>px"
XSS_NOTE = "<b onmouseover=window.__pwned=3>note</b><script>window.__pwned=4</script>&amp;"


def record_scenario(scenario: Path, out: Path, seconds: float, note: str = "") -> Path:
    """Record ``seconds`` of an emulated scenario as fast as the host reads."""
    from orbitrig.host.acquire import record

    record(f"sim:{scenario}", out, resource_options={"pace": "fast", "duration_s": seconds},
           duration_s=seconds, quiet=True, overwrite=True, handle_signals=False, note=note)
    return out


def xss_scenario(where: Path) -> Path:
    """The paper's bench with a sensor and a probe named with HTML and script."""
    text = SCENARIO.read_text(encoding="utf-8")
    text = text.replace('name = "s0"', f'name = "{XSS_SENSOR}"', 1)
    text = text.replace('name = "px"', f'name = "{XSS_PROBE.replace("/", "")}"', 1)
    p = where / "xss.toml"
    p.write_text(text, encoding="utf-8")
    return p


@pytest.fixture(scope="session")
def finished(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A finished 4 s recording of the paper's bench."""
    d = tmp_path_factory.mktemp("view-rec")
    return record_scenario(SCENARIO, d / "bench.h5", 4.0, note="bench run for the viewer")


@pytest.fixture(scope="session")
def xss_recording(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A finished 3 s recording whose rig names and note hold HTML and script."""
    d = tmp_path_factory.mktemp("view-xss")
    return record_scenario(xss_scenario(d), d / "xss.h5", 3.0, note=XSS_NOTE)


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@contextmanager
def serving(recording: Path, token: str | None = None, wait: bool = False,
            **kw: object) -> Iterator[str]:
    """Serve the view of ``recording`` in a thread; yields the base URL. ``wait``: the
    recording need not exist yet (the viewer opens it once it does)."""
    import uvicorn

    from orbitrig.host.view.app import create_app
    from orbitrig.host.view.follow import Follower
    from orbitrig.host.view.server import bind

    def source() -> Follower:
        return Follower(recording, **kw)  # type: ignore[arg-type]
    app = create_app(source if wait else source(), token=token)
    sock = bind("127.0.0.1", 0)
    port = sock.getsockname()[1]
    server = uvicorn.Server(uvicorn.Config(app, log_level="warning", lifespan="on"))
    th = threading.Thread(target=server.run, kwargs={"sockets": [sock]}, daemon=True)
    th.start()
    deadline = time.monotonic() + 30
    while not server.started:
        if time.monotonic() > deadline or not th.is_alive():
            raise RuntimeError("the viewer did not start")
        time.sleep(0.05)
    try:
        yield f"http://127.0.0.1:{port}/"
    finally:
        server.should_exit = True
        th.join(timeout=15)
        sock.close()


def _chromium() -> str | None:
    env = os.environ.get("ORBITRIG_CHROMIUM")
    if env:
        return env if Path(env).exists() else None
    for name in ("chromium", "chromium-browser"):
        p = shutil.which(name)
        if p:
            return p
    return None


@pytest.fixture(scope="session")
def browser(tmp_path_factory: pytest.TempPathFactory, finished: Path) -> Iterator[object]:
    """A headless Chromium's browser context (Playwright); skips (fails with
    ORBITRIG_REQUIRE_BROWSER=1) when Chromium or playwright is missing. The context keeps a
    profile for the session, and the page is loaded twice first, so that Chromium caches
    Plotly.js compiled (a few seconds on a loaded machine) before the tests time anything."""
    exe = _chromium()
    problem = None
    try:
        from playwright.sync_api import sync_playwright
    except ImportError:
        problem = "the playwright package is not installed (pip install -e '.[test]')"
    if problem is None and exe is None:
        problem = "Chromium is not installed (Debian: apt-get install chromium)"
    if problem is not None:
        if REQUIRE_BROWSER:
            pytest.fail(f"ORBITRIG_REQUIRE_BROWSER is set but {problem}")
        pytest.skip(f"browser tests need Chromium and playwright: {problem}")
    with sync_playwright() as pw:
        ctx = pw.chromium.launch_persistent_context(
            str(tmp_path_factory.mktemp("chromium-profile")), executable_path=exe,
            headless=True, args=["--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage"])
        try:
            with serving(finished) as url:
                for _ in range(2):
                    page = ctx.new_page()
                    page.goto(url)
                    page.wait_for_function("() => document.getElementById('tcap')"
                                           ".textContent !== '–'", timeout=120_000)
                    page.close()
            yield ctx
        finally:
            ctx.close()


@pytest.fixture
def artifacts(tmp_path: Path) -> Path:
    """Where a test writes its screenshots (ORBITRIG_ARTIFACTS or the test's tmp folder)."""
    env = os.environ.get("ORBITRIG_ARTIFACTS")
    d = Path(env) if env else tmp_path / "artifacts"
    d.mkdir(parents=True, exist_ok=True)
    return d


def save_screenshot(page: object, artifacts: Path, name: str, doc_at: str | None = None) -> Path:
    """A full-page screenshot in ``artifacts``; with ORBITRIG_WRITE_DOC_IMAGES also the window's
    view (scrolled to the element ``doc_at`` when given) as docs/img/NAME.png."""
    out = artifacts / f"{name}.png"
    page.screenshot(path=str(out), full_page=True)  # type: ignore[attr-defined]
    if WRITE_DOC_IMAGES:
        DOC_IMG.mkdir(parents=True, exist_ok=True)
        if doc_at is not None:
            page.evaluate(f"document.querySelector({doc_at!r})"  # type: ignore[attr-defined]
                          ".scrollIntoView({block: 'start'})")
            page.wait_for_timeout(300)  # type: ignore[attr-defined]
        page.screenshot(path=str(DOC_IMG / f"{name}.png"))  # type: ignore[attr-defined]
    return out

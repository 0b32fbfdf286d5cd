"""The view's web application at the HTTP level (Starlette's TestClient, no browser): the token
on every request and on the WebSocket, the origin and host checks, read-only access, the
page's escaping rules, the JSON endpoints and the trend table."""

from __future__ import annotations

import hashlib
import json
import os
import re
import subprocess
import time
from pathlib import Path

import pytest
from starlette.testclient import TestClient
from starlette.websockets import WebSocketDisconnect

from orbitrig.host.errors import RecordingError, ViewError
from orbitrig.host.view.app import STATIC, create_app
from orbitrig.host.view.follow import Follower, live_status_path, read_live_status
from orbitrig.host.view.server import bind, is_loopback, url_of
from orbitrig.host.view.trend import TrendFile, default_trend
from tests.host.view.conftest import XSS_NOTE, XSS_SENSOR
from tests.orbitrig_command import ORBITRIG

TOKEN = "s3cret-T0ken"
#: the TestClient's WebSocket requests name "testserver" unless told
HOST = {"host": "127.0.0.1:8000"}


def _client(rec: Path, token: str | None = None, **kw: object) -> TestClient:
    app = create_app(Follower(rec), token=token, **kw)  # type: ignore[arg-type]
    return TestClient(app, base_url="http://127.0.0.1:8000")


def _sha(p: Path) -> str:
    return hashlib.sha256(p.read_bytes()).hexdigest()


@pytest.mark.parametrize("path", ["/", "/static/view.js", "/static/plotly.min.js", "/api/meta",
                                  "/api/snapshot", "/api/analysis", "/api/range"])
def test_every_request_without_the_token_is_refused(finished, path):
    with _client(finished, TOKEN) as c:
        r = c.get(path)
        assert r.status_code == 401
        assert "token" in r.text
        assert c.get(path, params={"token": "wrong"}).status_code == 401
        c.cookies.set("orbitrig_view_token", "wrong")
        assert c.get(path).status_code == 401


def test_the_token_in_the_url_sets_a_cookie_that_then_suffices(finished):
    with _client(finished, TOKEN) as c:
        r = c.get("/", params={"token": TOKEN})
        assert r.status_code == 200
        cookie = r.headers["set-cookie"]
        assert f"orbitrig_view_token={TOKEN}" in cookie and "HttpOnly" in cookie
        # the client keeps the cookie: the page's own requests need no token
        assert c.get("/api/meta").status_code == 200
        assert c.get("/static/view.js").status_code == 200


def test_the_websocket_needs_the_token_too(finished):
    with _client(finished, TOKEN) as c:
        with pytest.raises(WebSocketDisconnect) as exc:
            with c.websocket_connect("/ws", headers=HOST) as ws:
                ws.receive_text()
        assert exc.value.code == 1008
        with c.websocket_connect(f"/ws?token={TOKEN}", headers=HOST) as ws:
            msg = json.loads(ws.receive_text())
            assert msg["type"] in ("snapshot", "cage")


def test_a_websocket_from_another_origin_is_refused(finished):
    with _client(finished) as c:
        evil = {**HOST, "origin": "http://evil.example"}
        with pytest.raises(WebSocketDisconnect):
            with c.websocket_connect("/ws", headers=evil) as ws:
                ws.receive_text()
        with c.websocket_connect("/ws", headers={**HOST, "origin": "http://127.0.0.1:8000"}) as ws:
            assert json.loads(ws.receive_text())["type"] in ("snapshot", "cage")


def test_on_loopback_a_foreign_host_name_is_refused(finished):
    with _client(finished) as c:
        assert c.get("/api/meta").status_code == 200
        assert c.get("/api/meta", headers={"host": "rebound.example:8000"}).status_code == 403


def test_the_viewer_reads_only_and_offers_no_way_to_write(finished):
    before = (_sha(finished), finished.stat().st_mtime_ns)
    with _client(finished) as c:
        f = c.app.app.state.poller.follower  # type: ignore[attr-defined]
        assert f.file.mode == "r"
        for path in ("/", "/api/meta", "/api/snapshot", "/api/analysis", "/api/range"):
            assert c.get(path).status_code == 200
            for method in ("post", "put", "delete", "patch"):
                assert getattr(c, method)(path).status_code == 405
    assert (_sha(finished), finished.stat().st_mtime_ns) == before


def test_the_page_holds_no_text_of_the_file_and_writes_text_as_text(xss_recording):
    with _client(xss_recording) as c:
        page = c.get("/")
        assert "Content-Security-Policy" in page.headers
        assert "script-src 'self'" in page.headers["Content-Security-Policy"]
        assert "__pwned" not in page.text            # the page is static: data comes as JSON
        meta = c.get("/api/meta").json()
        assert meta["note"] == XSS_NOTE                 # as stored, for textContent
        assert XSS_SENSOR in [s["name"] for s in meta["sensors"]]
        assert meta["rig"].count("__pwned") == 2
    js = (STATIC / "view.js").read_text(encoding="utf-8")
    # the script never turns data into markup: no innerHTML, insertAdjacentHTML or eval
    assert not re.search(r"innerHTML|outerHTML|insertAdjacentHTML|document\.write|eval\(", js)


def test_the_snapshot_of_a_finished_recording(finished):
    with _client(finished) as c:
        s = c.get("/api/snapshot").json()
    assert s["complete"] and not s["live"]
    assert s["t_s"] == pytest.approx(4.0, abs=0.02)
    assert s["words"] > 400_000
    assert [r["name"] for r in s["sensors"]] == ["s0", "s120", "s240"]
    for r in s["sensors"]:
        assert r["rpm"] == pytest.approx(500, rel=0.02)
        assert r["missing_edges"] == r["glitches"] == 0
    assert len(s["orbit"]["x"]) > 500 and 1 < s["orbit"]["x_rms_um"] < 50
    assert s["overflow_events"] == s["dropped_events"] == 0
    assert [e["kind"] for e in s["events"]] == ["start", "stop"]
    assert set(s["speed"]["rpm"]) == {"s0", "s120", "s240"}
    assert all(len(v) <= 1200 for v in s["probes"]["um"].values())


def test_analysis_of_a_window_gives_L_and_I_and_the_spectra(finished):
    with _client(finished) as c:
        a = c.get("/api/analysis", params={"t0": 0, "t1": 4}).json()
        bad = c.get("/api/analysis", params={"t0": "x"})
        assert bad.status_code == 400 and "t0" in bad.json()["error"]
        short = c.get("/api/analysis", params={"t0": 1.0, "t1": 1.05}).json()
    assert "error" not in a, a.get("error")
    labels = [s["label"] for s in a["sources"]]
    assert labels == ["angle sensors", "probes"]
    L = a["summary"]["semi_major_axis_m"]
    assert 0.1e-6 < L < 10e-6
    assert a["sources"][0]["semi_major_axis_um"] == pytest.approx(L * 1e6)
    assert len(a["sources"][0]["spectrum"]["orders"]) > 100
    assert "error" in short


def test_a_time_range_is_read_as_slices(finished):
    with _client(finished) as c:
        r = c.get("/api/range", params={"t0": 1.0, "t1": 2.0}).json()
    for s in ("s0", "s120", "s240"):
        t = r["omega"]["t"][s]
        assert 1.0 <= t[0] and t[-1] <= 2.0
        w = r["omega"]["w"][s]
        assert sum(w) / len(w) == pytest.approx(500 * 3.14159265 / 30, rel=0.02)
    for p in ("px", "py"):
        assert 0 < len(r["probes"]["t"][p]) <= 1200


def test_a_trend_table_is_plotted_and_read_again_when_it_changes(finished, tmp_path):
    import pandas as pd

    p = tmp_path / "bench.trend.parquet"
    pd.DataFrame({"t_start_s": [0.0, 10.0], "t_end_s": [10.0, 20.0], "speed_rpm": [500.0, 501.0],
                  "spectral_indicator": [0.2, 0.4], "status": ["ok", "ok"],
                  "alarm": [False, True], "alarms": ["", "I>0.3"]}).to_parquet(p)
    t = TrendFile(p)
    assert t.poll() and not t.poll()
    assert set(t.data["columns"]) == {"speed_rpm", "spectral_indicator"}
    assert t.data["alarm"] == [False, True] and t.data["alarms"][1] == "I>0.3"
    time.sleep(0.01)
    pd.DataFrame({"t_start_s": [0.0, 10.0, 20.0], "speed_rpm": [500.0, 501.0, 499.0],
                  "alarm": [False, True, False]}).to_parquet(p)
    assert t.poll() and t.data["t"] == [0.0, 10.0, 20.0]
    p.write_bytes(b"not parquet")
    assert t.poll() and "not readable as Parquet" in t.data["error"]
    assert t.data["t"] == [0.0, 10.0, 20.0]          # the previous data is kept meanwhile
    assert default_trend(tmp_path / "bench.h5") == p
    with TestClient(create_app(Follower(finished), trend=TrendFile(p)),
                    base_url="http://127.0.0.1:8000") as c:
        assert "error" in c.get("/api/trend").json()


def test_the_live_status_file_is_read_only_while_fresh(finished, tmp_path):
    rec = tmp_path / "r.h5"
    live = live_status_path(rec)
    assert live.name == "r.h5.live.json"
    assert read_live_status(rec) is None
    live.write_text(json.dumps({"fifo_fill": 0.25, "fifo_words": 100}), encoding="utf-8")
    assert read_live_status(rec) == {"fifo_fill": 0.25, "fifo_words": 100}
    os.utime(live, (time.time() - 60, time.time() - 60))
    assert read_live_status(rec) is None
    live.write_text("[1, 2", encoding="utf-8")
    assert read_live_status(rec) is None


def test_bad_input_is_one_clear_line(tmp_path, finished):
    with pytest.raises(RecordingError, match="no such file"):
        Follower(tmp_path / "missing.h5")
    (tmp_path / "text.h5").write_text("hello")
    with pytest.raises(RecordingError, match="text.h5"):
        Follower(tmp_path / "text.h5")
    with pytest.raises(ViewError, match="--calibration .*missing.json"):
        Follower(finished, calibration=tmp_path / "missing.json")
    s = bind("127.0.0.1", 0)
    try:
        with pytest.raises(ViewError, match="--port"):
            bind("127.0.0.1", s.getsockname()[1])
    finally:
        s.close()


def test_addresses_and_urls():
    assert is_loopback("127.0.0.1") and is_loopback("localhost") and is_loopback("::1")
    assert not is_loopback("0.0.0.0") and not is_loopback("192.168.1.5")
    assert url_of("127.0.0.1", 8123, None) == "http://127.0.0.1:8123/"
    assert url_of("127.0.0.1", 8123, "abc") == "http://127.0.0.1:8123/?token=abc"


def test_cli_refuses_a_bad_token_and_port(finished):
    for args in (["--token", ""], ["--token", "a b"], ["--port", "70000"]):
        r = subprocess.run([*ORBITRIG, "view", str(finished), "--no-browser", *args],
                           capture_output=True, text=True, timeout=60)
        assert r.returncode == 2
        assert "--token" in r.stderr or "--port" in r.stderr


def test_cli_on_another_address_generates_a_token_and_prints_the_url(finished):
    proc = subprocess.Popen([*ORBITRIG, "view", str(finished), "--no-browser", "--host",
                             "0.0.0.0"], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)
    try:
        line = proc.stdout.readline()            # type: ignore[union-attr]
        m = re.search(r"http://[^:]+:(\d+)/\?token=(\S+)", line)
        assert m, line
        import httpx

        base = f"http://127.0.0.1:{m.group(1)}"
        assert httpx.get(base + "/api/meta", timeout=30).status_code == 401
        r = httpx.get(base + "/api/meta", params={"token": m.group(2)}, timeout=30)
        assert r.status_code == 200 and r.json()["file"] == finished.name
    finally:
        proc.send_signal(2)
        proc.communicate(timeout=30)


def test_the_drive_set_point_is_shown_against_capture_time(tmp_path):
    from tests.host.view.conftest import SCENARIO

    out = tmp_path / "drive.h5"
    r = subprocess.run([*ORBITRIG, "acquire", "--scenario", str(SCENARIO), "-o", str(out),
                        "--duration", "2", "--speed", "500", "-q"],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    with _client(out) as c:
        d = c.get("/api/snapshot").json()["drive"]
    assert d["present"]
    assert d["setpoint_rpm"][-1] == pytest.approx(500.0)
    assert d["speed_rpm"][-1] == pytest.approx(500.0, rel=0.02)
    assert -0.5 < d["t"][0] < d["t"][-1] < 2.5          # s since arm, like the edges

"""The view's web application (Starlette, served by uvicorn): one page, its script and Plotly.js
(from the installed ``plotly`` package, which ships it with its licence), a WebSocket that pushes
the live snapshot a few times a second, and JSON endpoints for a time range, the analysis of a
window and the trend table.

A :class:`Poller` thread reads the recording (:class:`~orbitrig.host.view.follow.Follower`):
the snapshot every :data:`POLL_S`, the cage-synchronous orbit every :data:`CAGE_S` while the
recording grows, the trend table when it changes. Every client gets the latest of each.

Security (:class:`TokenGuard`): with a token, every request — page, script, API and WebSocket —
must carry it, as ``?token=T`` (the answer then sets a cookie, so the page's own requests need not
repeat it) or as that cookie; without it the answer is 401 (HTTP) or 403 (WebSocket). A
WebSocket from another origin is refused (a page elsewhere in the browser cannot read the data),
and on a loopback address a request whose ``Host`` is not a loopback name is refused (DNS
rebinding). The page sets a Content-Security-Policy that allows only its own scripts, and it
writes every text from the file with ``textContent`` (never as HTML).
"""

from __future__ import annotations

import asyncio
import hmac
import json
import math
import threading
import time
from collections.abc import Awaitable, Callable, MutableMapping
from contextlib import asynccontextmanager
from http.cookies import SimpleCookie
from importlib import resources
from pathlib import Path
from typing import Any
from urllib.parse import parse_qs

from starlette.applications import Starlette
from starlette.requests import Request
from starlette.responses import FileResponse, Response
from starlette.routing import Route, WebSocketRoute
from starlette.websockets import WebSocket, WebSocketDisconnect

from orbitrig.fpga.errors import OrbitrigError
from orbitrig.host.view import figures
from orbitrig.host.view.follow import Follower
from orbitrig.host.view.trend import TrendFile

Scope = MutableMapping[str, Any]
Message = MutableMapping[str, Any]
Receive = Callable[[], Awaitable[Message]]
Send = Callable[[Message], Awaitable[None]]
ASGIApp = Callable[[Scope, Receive, Send], Awaitable[None]]

#: seconds between two snapshots while the recording grows (the page updates at this rate)
POLL_S = 0.2
#: seconds between two snapshots with the curves (the others: counters and events only)
CURVES_S = 0.5
#: seconds between two cage-synchronous orbits while the recording grows
CAGE_S = 5.0
#: seconds between two checks of a finished recording or of the trend table
IDLE_S = 1.0
COOKIE = "orbitrig_view_token"
STATIC = resources.files("orbitrig.host.view") / "static"
LOOPBACK_NAMES = frozenset({"127.0.0.1", "localhost", "::1", "[::1]"})


def plotly_js() -> Path:
    """Path of ``plotly.min.js`` in the installed ``plotly`` package."""
    import plotly

    p = Path(plotly.__file__).parent / "package_data" / "plotly.min.js"
    if not p.is_file():
        from orbitrig.host.errors import ViewError

        raise ViewError(f"{p}: missing; reinstall the plotly package (pip install plotly)")
    return p


def clean(obj: Any) -> Any:
    """``obj`` with every non-finite float replaced by None (JSON has no NaN)."""
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: clean(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [clean(v) for v in obj]
    return obj


def dumps(obj: Any) -> str:
    """JSON text of ``obj`` (non-finite floats as null)."""
    return json.dumps(clean(obj), separators=(",", ":"))


class Poller:
    """The thread that reads the recording and keeps the latest snapshot, cage orbit and trend
    (each with a version number that grows when it changes)."""

    def __init__(self, follower: Follower | Callable[[], Follower],
                 trend: TrendFile | None = None) -> None:
        self.follower: Follower | None = follower if isinstance(follower, Follower) else None
        self._open = follower if not isinstance(follower, Follower) else None
        self.ready = threading.Event()
        if self.follower is not None:
            self.ready.set()
        self.trend = trend
        self.snapshot: str = ""
        self.cage: str = ""
        self.trend_text: str = ""
        self.versions = {"snapshot": 0, "cage": 0, "trend": 0}
        self.updates = 0
        self.error: str | None = None
        self._stop = threading.Event()
        self._changed = threading.Condition()
        self._thread = threading.Thread(target=self._run, name="orbitrig-view-poller",
                                        daemon=True)
        self._cage_thread = threading.Thread(target=self._run_cage, name="orbitrig-view-cage",
                                             daemon=True)
        self._t_s = 0.0
        self._complete = False

    def start(self) -> None:
        """Start reading."""
        self._thread.start()
        self._cage_thread.start()

    def stop(self) -> None:
        """Stop reading (waits for the threads)."""
        self._stop.set()
        with self._changed:
            self._changed.notify_all()
        for th in (self._thread, self._cage_thread):
            if th.is_alive():
                th.join(timeout=10)

    def _bump(self, what: str) -> None:
        with self._changed:
            self.versions[what] += 1
            self._changed.notify_all()

    def wait_change(self, seen: dict[str, int], timeout: float) -> dict[str, int]:
        """Block until a version differs from ``seen`` (or ``timeout`` s); the versions now."""
        with self._changed:
            self._changed.wait_for(lambda: self.versions != seen or self._stop.is_set(),
                                   timeout)
            return dict(self.versions)

    def _wait_for_recording(self) -> bool:
        """Open the recording once it exists (a viewer started before the acquisition)."""
        assert self._open is not None
        while not self._stop.is_set():
            try:
                self.follower = self._open()
                self.ready.set()
                return True
            except OrbitrigError as exc:
                self.error = f"waiting for the recording: {exc}"
            self._stop.wait(0.2)
        return False

    def _run(self) -> None:
        if self.follower is None and not self._wait_for_recording():
            return
        assert self.follower is not None
        self.error = None
        last_words: Any = None
        last_trend, last_curves = 0.0, 0.0
        while not self._stop.is_set():
            t0 = time.monotonic()
            curves = t0 - last_curves >= CURVES_S
            try:
                snap = self.follower.snapshot(curves)
                if curves:
                    last_curves = t0
                self.error = None
            except OrbitrigError as exc:
                snap = None
                self.error = str(exc)
            except Exception as exc:  # noqa: BLE001 - shown on the page; the thread goes on
                snap = None
                self.error = f"{self.follower.path}: {type(exc).__name__}: {exc}"
            if snap is not None:
                self._t_s = float(snap["t_s"])
                self._complete = bool(snap["complete"])
                key = (snap["words"], snap["complete"], snap["fifo"].get("live"),
                       snap["fifo"].get("fill"))
                if key != last_words or snap["live"] or curves and last_words is None:
                    last_words = key
                    self.snapshot = dumps({"type": "snapshot", **snap})
                    self.updates += 1
                    self._bump("snapshot")
            if self.trend is not None and time.monotonic() - last_trend >= IDLE_S:
                last_trend = time.monotonic()
                if self.trend.poll():
                    self.trend_text = dumps({"type": "trend", **self.trend.data})
                    self._bump("trend")
            live = snap is not None and snap["live"]
            wait = (POLL_S if live else IDLE_S) - (time.monotonic() - t0)
            self._stop.wait(max(0.02, wait))

    def _run_cage(self) -> None:
        done_at = -1.0
        while not self.ready.is_set():
            if self._stop.wait(0.2):
                return
        assert self.follower is not None
        while not self._stop.is_set():
            t_end = self._t_s
            if t_end > 0 and t_end != done_at:
                try:
                    cage = figures.cage_orbit(self.follower, t_end)
                except Exception as exc:  # noqa: BLE001 - shown on the page; the thread goes on
                    cage = {"error": f"{type(exc).__name__}: {exc}", "t_end": t_end}
                done_at = t_end
                self.cage = dumps({"type": "cage", **cage})
                self._bump("cage")
            self._stop.wait(CAGE_S if not self._complete else IDLE_S)


def _cookie_token(scope: Scope) -> str | None:
    for k, v in scope.get("headers", []):
        if k == b"cookie":
            c: SimpleCookie = SimpleCookie()
            try:
                c.load(v.decode("latin-1"))
            except Exception:  # noqa: BLE001 - a malformed cookie is simply no token
                continue
            if COOKIE in c:
                return c[COOKIE].value
    return None


def _header(scope: Scope, name: bytes) -> str | None:
    for k, v in scope.get("headers", []):
        if k == name:
            return str(v.decode("latin-1"))
    return None


def _hostname(hostport: str) -> str:
    if hostport.startswith("["):
        return hostport.split("]")[0] + "]"
    return hostport.rsplit(":", 1)[0] if ":" in hostport else hostport


class TokenGuard:
    """ASGI middleware: the token (see the module docstring), the WebSocket's origin, and the
    ``Host`` header on a loopback address."""

    def __init__(self, app: ASGIApp, token: str | None, loopback: bool) -> None:
        self.app = app
        self.token = token
        self.loopback = loopback

    def _token_ok(self, scope: Scope) -> tuple[bool, bool]:
        """(allowed, token came in the query string)."""
        if not self.token:
            return True, False
        q = parse_qs(scope.get("query_string", b"").decode("latin-1"))
        given = q.get("token", [None])[0]
        if given is not None and hmac.compare_digest(given.encode(), self.token.encode()):
            return True, True
        c = _cookie_token(scope)
        return c is not None and hmac.compare_digest(c.encode(), self.token.encode()), False

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] not in ("http", "websocket"):
            await self.app(scope, receive, send)
            return
        host = _header(scope, b"host") or ""
        bad_host = self.loopback and _hostname(host) not in LOOPBACK_NAMES
        ok, from_query = self._token_ok(scope)
        if scope["type"] == "websocket":
            origin = _header(scope, b"origin")
            cross = origin is not None and origin.split("://", 1)[-1] != host
            if bad_host or not ok or cross:
                await send({"type": "websocket.close", "code": 1008})
                return
            await self.app(scope, receive, send)
            return
        if bad_host:
            await Response("this viewer answers on its loopback address only", 403,
                           media_type="text/plain")(scope, receive, send)
            return
        if not ok:
            await Response("401: this viewer needs its token: open the URL it printed "
                           "(…/?token=…)", 401, media_type="text/plain",
                           headers={"WWW-Authenticate": "Token"})(scope, receive, send)
            return
        if not from_query:
            await self.app(scope, receive, send)
            return
        token = self.token or ""

        async def send_with_cookie(message: Message) -> None:
            if message["type"] == "http.response.start":
                headers = list(message.get("headers", []))
                headers.append((b"set-cookie", f"{COOKIE}={token}; Path=/; HttpOnly; "
                                              "SameSite=Strict".encode("latin-1")))
                message["headers"] = headers
            await send(message)
        await self.app(scope, receive, send_with_cookie)


_CSP = ("default-src 'none'; script-src 'self'; style-src 'self' 'unsafe-inline'; "
        "img-src 'self' data: blob:; connect-src 'self'; font-src 'self' data:; "
        "base-uri 'none'; form-action 'none'; frame-ancestors 'none'")
_SECURITY_HEADERS = {"Content-Security-Policy": _CSP, "X-Content-Type-Options": "nosniff",
                     "Referrer-Policy": "no-referrer", "Cache-Control": "no-store"}


def _float_arg(request: Request, name: str, default: float) -> float:
    v = request.query_params.get(name)
    if v is None:
        return default
    try:
        f = float(v)
    except ValueError:
        raise _BadArg(f"{name}={v!r}: give a number of seconds") from None
    if not math.isfinite(f):
        raise _BadArg(f"{name}={v!r}: give a finite number of seconds")
    return f


class _BadArg(ValueError):
    pass


class _NotYet(LookupError):
    pass


def create_app(follower: Follower | Callable[[], Follower], *, token: str | None = None,
               loopback: bool = True, trend: TrendFile | None = None,
               start_poller: bool = True) -> Any:
    """The ASGI application serving ``follower``'s recording (see the module docstring).

    ``follower``: the recording's :class:`Follower`, or a function that opens it, called again
    until it succeeds (the page is served meanwhile and shows that it waits: a viewer started
    before the acquisition creates the file).

    ``token``: required on every request when given; ``loopback``: the server listens on a
    loopback address (then the ``Host`` header must name one); ``trend``: a trend table to plot;
    ``start_poller``: start the reading threads with the application (tests of single
    endpoints may leave them off)."""
    poller = Poller(follower, trend)

    async def page(request: Request) -> Response:
        return Response((STATIC / "index.html").read_bytes(), media_type="text/html",
                        headers=_SECURITY_HEADERS)

    async def favicon(request: Request) -> Response:
        return Response(b"", 204)

    async def static(request: Request) -> Response:
        name = request.path_params["name"]
        if name == "plotly.min.js":
            return FileResponse(plotly_js(), media_type="text/javascript",
                                headers={"Cache-Control": "max-age=86400",
                                         "X-Content-Type-Options": "nosniff"})
        kinds = {"view.js": "text/javascript", "view.css": "text/css"}
        if name not in kinds:
            return Response("not found", 404, media_type="text/plain")
        return Response((STATIC / name).read_bytes(), media_type=kinds[name],
                        headers=_SECURITY_HEADERS)

    def _json(obj: Any, status: int = 200) -> Response:
        return Response(dumps(obj), status, media_type="application/json",
                        headers=_SECURITY_HEADERS)

    def _follower() -> Follower:
        if poller.follower is None:
            raise _NotYet(poller.error or "waiting for the recording")
        return poller.follower

    def _waiting() -> Response:
        return _json({"error": poller.error or "waiting for the recording", "waiting": True},
                     503)

    async def meta(request: Request) -> Response:
        try:
            m = _follower().meta()
        except _NotYet:
            return _waiting()
        m["trend"] = None if trend is None else str(trend.path.name)
        return _json(m)

    async def snapshot(request: Request) -> Response:
        try:
            return _json(await asyncio.to_thread(_follower().snapshot))
        except _NotYet:
            return _waiting()

    async def _range(request: Request) -> tuple[Follower, float, float] | Response:
        """The follower and the request's ``t0``/``t1`` range (s), or the response refusing it."""
        try:
            follower = _follower()
            t1 = _float_arg(request, "t1", await asyncio.to_thread(follower.duration_s))
            t0 = _float_arg(request, "t0", 0.0)
        except _BadArg as exc:
            return _json({"error": str(exc)}, 400)
        except _NotYet:
            return _waiting()
        return follower, t0, max(t0, t1)

    async def span(request: Request) -> Response:
        got = await _range(request)
        if isinstance(got, Response):
            return got
        return _json(await asyncio.to_thread(got[0].range_curves, got[1], got[2]))

    async def analysis(request: Request) -> Response:
        got = await _range(request)
        if isinstance(got, Response):
            return got
        follower, t0, t1 = got
        try:
            out = await asyncio.to_thread(figures.analysis, follower, t0, t1)
        except OrbitrigError as exc:
            out = {"error": str(exc)}
        return _json(out)

    async def trend_data(request: Request) -> Response:
        if trend is None:
            return _json({"error": "no trend table (orbitrig view REC.h5 --trend T.parquet)"},
                         404)
        await asyncio.to_thread(trend.poll)
        return _json(trend.data)

    async def ws(websocket: WebSocket) -> None:
        await websocket.accept()
        seen = {"snapshot": 0, "cage": 0, "trend": 0}
        texts = {"snapshot": lambda: poller.snapshot, "cage": lambda: poller.cage,
                 "trend": lambda: poller.trend_text}
        try:
            while True:
                now = await asyncio.to_thread(poller.wait_change, seen, 1.0)
                for k, v in now.items():
                    if v != seen[k] and texts[k]():
                        await websocket.send_text(texts[k]())
                seen = now
                if poller.error:
                    kind = "waiting" if poller.follower is None else "error"
                    await websocket.send_text(dumps({"type": kind, "error": poller.error}))
        except (WebSocketDisconnect, RuntimeError, OSError):
            return

    @asynccontextmanager
    async def lifespan(app: Starlette) -> Any:
        if start_poller:
            poller.start()
        try:
            yield
        finally:
            poller.stop()
            if poller.follower is not None:
                poller.follower.close()

    app = Starlette(routes=[
        Route("/", page), Route("/favicon.ico", favicon), Route("/static/{name}", static),
        Route("/api/meta", meta),
        Route("/api/snapshot", snapshot), Route("/api/range", span),
        Route("/api/analysis", analysis), Route("/api/trend", trend_data),
        WebSocketRoute("/ws", ws)], lifespan=lifespan)
    app.state.poller = poller
    return TokenGuard(app, token, loopback)

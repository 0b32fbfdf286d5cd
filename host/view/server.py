"""Serving the view: bind the address (a free port by default), make the URL (with the token),
optionally open the browser, run uvicorn until Ctrl-C.
"""

from __future__ import annotations

import ipaddress
import secrets
import socket
import threading
import webbrowser
from collections.abc import Callable
from pathlib import Path

from orbitrig.host.errors import ViewError


def is_loopback(host: str) -> bool:
    """True for a loopback address or ``localhost``."""
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host.strip("[]")).is_loopback
    except ValueError:
        return False


def bind(host: str, port: int) -> socket.socket:
    """A listening socket on ``host:port`` (port 0: a free one)."""
    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    sock = socket.socket(family, socket.SOCK_STREAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    try:
        sock.bind((host.strip("[]"), port))
    except OSError as exc:
        sock.close()
        raise ViewError(f"--host {host} --port {port}: cannot listen there "
                        f"({exc.strerror or exc}); choose another port or leave --port out") \
            from None
    sock.listen(64)
    sock.set_inheritable(True)
    return sock


def url_of(host: str, port: int, token: str | None) -> str:
    """The page's URL (with ``?token=`` when there is one)."""
    h = f"[{host}]" if ":" in host and not host.startswith("[") else host
    if h in ("0.0.0.0", "[::]"):
        h = socket.gethostname()
    return f"http://{h}:{port}/" + (f"?token={token}" if token else "")


def serve(recording: str | Path, *, host: str = "127.0.0.1", port: int = 0,
          token: str | None = None, open_browser: bool = True,
          calibration: str | Path | None = None, ignore_serial: bool = False,
          trend: str | Path | None = None, wait_s: float = 0.0,
          announce: Callable[[str], None] = print) -> None:
    """Serve the view of ``recording`` until interrupted.

    A non-loopback ``host`` needs a token: one is generated when none is given. ``wait_s``:
    wait that long for the recording to appear (a viewer started with the acquisition).
    ``announce`` receives the lines to print (the URL first)."""
    import uvicorn

    from orbitrig.host.view.app import create_app
    from orbitrig.host.view.follow import Follower
    from orbitrig.host.view.trend import TrendFile, default_trend

    path = Path(recording)
    loopback = is_loopback(host)
    if not loopback and not token:
        token = secrets.token_urlsafe(16)
    source: Follower | Callable[[], Follower]
    if wait_s > 0:
        # serve at once; the page waits for the recording (an acquisition creating it)
        def source() -> Follower:
            return Follower(path, calibration, ignore_serial)
    else:
        source = Follower(path, calibration, ignore_serial)
    trend_path = Path(trend) if trend is not None else default_trend(path)
    trend_file = TrendFile(trend_path) if trend_path is not None else None
    if trend is not None and not Path(trend).exists():
        announce(f"trend table {trend} does not exist yet: the panel shows it once it does")
    app = create_app(source, token=token, loopback=loopback, trend=trend_file)
    sock = bind(host, port)
    actual = sock.getsockname()[1]
    url = url_of(host, actual, token)
    announce(f"orbitrig view: {path} at {url}")
    announce("press Ctrl-C to stop the viewer")
    config = uvicorn.Config(app, log_level="warning", lifespan="on", access_log=False,
                            ws_ping_interval=20.0)
    server = uvicorn.Server(config)
    if open_browser:
        threading.Timer(0.5, webbrowser.open, args=(url,)).start()
    failed: list[str] = []
    if wait_s > 0:
        poller = app.app.state.poller

        def watchdog() -> None:
            if not poller.ready.wait(wait_s):
                failed.append(poller.error or f"{path}: no recording after {wait_s:g} s")
                server.should_exit = True
        threading.Thread(target=watchdog, daemon=True).start()
    try:
        server.run(sockets=[sock])
    finally:
        sock.close()
    if failed:
        raise ViewError(f"{failed[0]} (waited {wait_s:g} s)")

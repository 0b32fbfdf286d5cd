"""The live view in the browser (``orbitrig view``): a recording followed while it is written,
or browsed once finished.

:mod:`~orbitrig.host.view.follow` reads the recording (read-only, slices only);
:mod:`~orbitrig.host.view.figures` makes the analysis figures' data with the pipeline;
:mod:`~orbitrig.host.view.trend` follows a trend table; :mod:`~orbitrig.host.view.app` is the
web application (Starlette, a WebSocket, Plotly.js from the ``plotly`` package);
:mod:`~orbitrig.host.view.server` serves it; :mod:`~orbitrig.host.view.live_file` is the
acquisition's side, the live-status file of ``orbitrig acquire --view``.

Why these libraries: an ASGI application (Starlette on uvicorn) is small, serves the page, its
JSON and a WebSocket from one thread-light process, and pushes each update as it is made;
Plotly.js draws interactive charts (zoom, pan, log axes, bars) from plain arrays and comes
inside the ``plotly`` package with its licence, so nothing is copied by hand. A Bokeh or Panel
server would bring its own server and document model for what a few arrays per update do here.
"""

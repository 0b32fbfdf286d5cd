"""``orbitrig view REC.h5``: the live view in a browser — the orbit, the speed, the sensors, the
host DMA buffer and the event log of a recording, followed while ``orbitrig acquire`` writes it
(another process; the viewer only reads the file), or browsed once it is finished (zoom on any
time range, the analysis figures of a window: L, I and the order spectra).

The page is served on 127.0.0.1 on a free port (printed) and opened in the browser unless
``--no-browser``. ``--host`` binds elsewhere; it then needs a token (``--token T``, or one is
generated): the URL printed carries it as ``?token=T``, and every request without it is refused.
``--calibration CAL.json`` calibrates the orbit (without it the orbit is raw, and labelled so).
``--trend T.parquet`` (default: ``REC.trend.parquet`` beside the recording, when it exists)
adds the panel of a trend table, read again when it changes.
"""

from __future__ import annotations

import argparse

from orbitrig.host.cli import COMMANDS


def _port(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"'{text}' is not a port number") from None
    if not 0 <= v <= 65535:
        raise argparse.ArgumentTypeError(f"{text}: a port is 0-65535 (0: a free one)")
    return v


def _token(text: str) -> str:
    if not text or not text.isprintable() or any(c in text for c in " ;,&#?%\"'"):
        raise argparse.ArgumentTypeError("the token must be non-empty, printable, without "
                                         "spaces or any of ;,&#?%\"'")
    return text


def _seconds(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"'{text}' is not a number of seconds") from None
    if not v >= 0:
        raise argparse.ArgumentTypeError(f"{text}: give 0 or more seconds")
    return v


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("view", help=COMMANDS["view"],
                       description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("recording", metavar="REC.h5", help="the recording (being written or not)")
    p.add_argument("--calibration", metavar="CAL.json",
                   help="calibration table for the orbit (default: none, the raw orbit)")
    p.add_argument("--ignore-serial", action="store_true",
                   help="apply a table although its encoder serial differs from the rig's")
    p.add_argument("--trend", metavar="T.parquet",
                   help="trend table to plot (default: REC.trend.parquet when it exists)")
    p.add_argument("--port", type=_port, default=0, metavar="N",
                   help="port to listen on (default: a free one, printed)")
    p.add_argument("--host", default="127.0.0.1", metavar="ADDRESS",
                   help="address to listen on (default 127.0.0.1; any other needs a token)")
    p.add_argument("--token", type=_token, metavar="T",
                   help="require this token on every request (?token=T; generated for a "
                        "non-loopback --host when not given)")
    p.add_argument("--no-browser", action="store_true", help="do not open a browser")
    p.add_argument("--wait", type=_seconds, default=0.0, metavar="SECONDS",
                   help="wait this long for the recording to appear (default 0)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from orbitrig.host.view.server import serve

    def announce(line: str) -> None:
        print(line, flush=True)

    serve(args.recording, host=args.host, port=args.port, token=args.token,
          open_browser=not args.no_browser, calibration=args.calibration,
          ignore_serial=args.ignore_serial, trend=args.trend, wait_s=args.wait,
          announce=announce)
    return 0

"""``orbitrig acquire``: record a test into an HDF5 file, from the emulator or a real board.

    orbitrig acquire --scenario S.toml -o REC.h5 [--duration SECONDS]          (emulator)
    orbitrig acquire --rig R.toml [--resource RIO0] -o REC.h5 --duration SECONDS (hardware)

The live status shows elapsed/remaining time, words/s, edges/s and speed per sensor, the host
DMA buffer fill, overflow and invalid-word counts, with warnings as they happen. ``--view`` also
starts ``orbitrig view`` on the recording in a separate process (the page's URL is printed) and
keeps it serving after the recording ends, until Ctrl-C. Ctrl-C stops
cleanly (the file is completed and closed, exit 0). A fatal error is recorded in the file, the
file is closed, and the command exits with status 2.
"""

from __future__ import annotations

import argparse
import signal
import subprocess
import sys
import tomllib
from pathlib import Path
from typing import TYPE_CHECKING

from orbitrig.host.cli import _devices
from orbitrig.host.cli import COMMANDS
from orbitrig.host.cli._common import emit_json
from orbitrig.host.errors import AcquisitionError

if TYPE_CHECKING:
    from orbitrig.host.acquire import AcquisitionSummary


def _positive(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"'{text}' is not a number of seconds") from None
    if not v > 0:
        raise argparse.ArgumentTypeError(f"{text}: the duration must be > 0 s")
    return v


def _pace(text: str) -> str | float:
    low = text.strip().lower()
    if low in ("realtime", "fast"):
        return low
    try:
        v = float(low)
    except ValueError:
        raise argparse.ArgumentTypeError(f"'{text}': use realtime, fast or a factor such as 10") \
            from None
    if not v > 0:
        raise argparse.ArgumentTypeError(f"{text}: the pace factor must be > 0")
    return v


def _option(text: str) -> tuple[str, object]:
    key, sep, val = text.partition("=")
    if not sep or not key:
        raise argparse.ArgumentTypeError(f"'{text}': resource options are KEY=VALUE")
    for conv in (int, float):
        try:
            return key, conv(val)
        except ValueError:
            pass
    low = val.lower()
    if low in ("true", "false"):
        return key, low == "true"
    return key, val


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("acquire", help=COMMANDS["acquire"],
                       description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--scenario", metavar="S.toml",
                     help="emulate this scenario (resource sim:S.toml; the rig comes from it)")
    src.add_argument("--rig", metavar="R.toml", help="the rig file of the real rig")
    p.add_argument("--resource", metavar="NAME",
                   help="board to read with --rig: RIO0, rio://HOST/RIO0 or sim:S.toml "
                        "(default: the rig's [capture] resource)")
    p.add_argument("--bitfile", metavar="F.lvbitx",
                   help="FPGA bitfile (default: the rig's [capture] bitfile)")
    p.add_argument("-o", "--output", required=True, metavar="REC.h5", help="recording to write")
    p.add_argument("--duration", type=_positive, metavar="SECONDS",
                   help="capture seconds (default: the scenario's; with --rig: until Ctrl-C)")
    p.add_argument("--pace", type=_pace, metavar="PACE",
                   help="emulator pacing: realtime (like a board, default), fast (as fast as "
                        "the host reads) or a factor over real time (e.g. 10)")
    p.add_argument("-O", "--resource-option", type=_option, action="append", default=[],
                   metavar="KEY=VALUE", help="extra option for the resource backend (repeatable)")
    p.add_argument("--note", default="", help="operator note stored in the recording")
    p.add_argument("--compression", choices=("none", "lzf", "gzip"), default="none",
                   help="HDF5 compression of the data sets (default none)")
    p.add_argument("-f", "--force", action="store_true", help="overwrite an existing recording")
    p.add_argument("-q", "--quiet", action="store_true", help="no live status")
    p.add_argument("--json", action="store_true", help="print one JSON object of the summary")
    p.add_argument("--view", action="store_true",
                   help="watch the recording live in the browser (orbitrig view, in its own "
                        "process; it keeps serving after the end until Ctrl-C)")
    p.add_argument("--view-port", type=int, default=0, metavar="N",
                   help="with --view: the viewer's port (default: a free one, printed)")
    p.add_argument("--view-no-browser", action="store_true",
                   help="with --view: print the viewer's URL but do not open a browser")
    _devices.add_arguments(p)       # rig drive (--speed …) and the sensors' iC-MQ read-back
    p.set_defaults(func=run)


def _scenario_duration(path: Path) -> float | None:
    """``[run] duration_s`` of a scenario file (None if it is not readable here: the emulator
    then reports what is wrong with the file)."""
    try:
        doc = tomllib.loads(path.read_text(encoding="utf-8"))
        v = doc.get("run", {}).get("duration_s")
        return float(v) if isinstance(v, (int, float)) and v > 0 else None
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError, AttributeError):
        return None


def run(args: argparse.Namespace) -> int:
    from orbitrig.fpga.rig import Rig
    from orbitrig.host.acquire import record

    options = dict(args.resource_option)
    rig = None
    duration = args.duration
    if args.scenario:
        if args.resource:
            raise AcquisitionError("--resource goes with --rig; --scenario already names the "
                                   "emulator (sim:SCENARIO)")
        resource = f"sim:{args.scenario}"
        if duration is None:
            duration = _scenario_duration(Path(args.scenario))
        elif "duration_s" not in options:
            # the emulated board then stops by itself exactly there, as generate_words does
            options["duration_s"] = duration
    else:
        rig = Rig.from_toml(args.rig)
        resource = args.resource or rig.capture.resource
    if args.pace:
        options["pace"] = args.pace
    hooks = _devices.hooks(args, emulated=bool(args.scenario))
    extra = {}
    viewer = None
    if args.view:
        from orbitrig.host.status import QuietStatus, StatusDisplay
        from orbitrig.host.view.live_file import LiveStatusFile

        viewer = _Viewer(args)
        hooks = [*hooks, viewer]
        inner = QuietStatus() if args.quiet or args.json else StatusDisplay(resource,
                                                                            str(args.output))
        extra["status"] = LiveStatusFile(inner, args.output)
    try:
        summary = record(resource, args.output, rig=rig, bitfile=args.bitfile, hooks=hooks,
                         resource_options=options, duration_s=duration,
                         quiet=args.quiet or args.json, overwrite=args.force, note=args.note,
                         compression=None if args.compression == "none" else args.compression,
                         **extra)
        if args.json:
            emit_json(summary.to_dict())
        else:
            _print(summary)
        if viewer is not None:
            viewer.keep_serving()
    finally:
        if viewer is not None:
            viewer.stop()
    return 0


class _Viewer:
    """Acquisition hook that starts ``orbitrig view`` on the recording once the file exists
    (before arm), in its own process and session: it only reads the file, and Ctrl-C stopping
    the recording does not stop it."""

    def __init__(self, args: argparse.Namespace) -> None:
        self.args = args
        self.proc: subprocess.Popen[bytes] | None = None

    def on_start(self, writer: object, board: object) -> None:
        a = self.args
        cmd = [sys.executable, "-c", "import sys; from orbitrig.host.cli import main; "
               "sys.exit(main())", "view", str(a.output), "--wait", "30",
               "--port", str(a.view_port)]
        if a.view_no_browser:
            cmd.append("--no-browser")
        self.proc = subprocess.Popen(cmd, start_new_session=True)

    def on_stop(self, writer: object, board: object) -> None:
        """Nothing: the viewer follows the file to its end."""

    def keep_serving(self) -> None:
        """Wait for the viewer (it ends on Ctrl-C here, or by itself)."""
        if self.proc is None or self.proc.poll() is not None:
            return
        # on stderr: with --json the summary stays the last line of stdout
        print("the viewer keeps serving the recording; press Ctrl-C to stop it",
              file=sys.stderr, flush=True)

        def terminated(signum: int, frame: object) -> None:
            raise KeyboardInterrupt
        saved = signal.signal(signal.SIGTERM, terminated)
        try:
            self.proc.wait()
        except KeyboardInterrupt:
            pass
        finally:
            signal.signal(signal.SIGTERM, saved)

    def stop(self) -> None:
        """Stop the viewer process."""
        if self.proc is not None and self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
            try:
                self.proc.wait(timeout=5)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()


def _print(s: AcquisitionSummary) -> None:
    why = {"duration": "duration reached", "source_end": "the board ended its run",
           "interrupted": "stopped by Ctrl-C", "terminated": "stopped by SIGTERM",
           "stop_requested": "stop requested",
           "drain_timeout": "drain timed out (the tail may be missing)"}.get(s.stop_reason,
                                                                             s.stop_reason)
    print(f"recorded {s.duration_s:.3f} s ({s.words} words, {s.words_per_s:,.0f} words/s) from "
          f"{s.resource} to {s.path}: {why}")
    print("  edges: " + ", ".join(f"{k} {v}" for k, v in s.edges.items())
          + ("; analog: " + ", ".join(f"{k} {v}" for k, v in s.analog.items()) if s.analog else ""))
    print(f"  overflow records {s.overflow_events} (dropped {s.dropped_events}); invalid words "
          f"{s.invalid_words}; host FIFO peak {100 * s.max_fifo_fill:.1f} %")
    other = {k: v for k, v in s.events.items() if k not in ("start", "stop")}
    if other:
        print("  events: " + ", ".join(f"{k} {v}" for k, v in sorted(other.items())))

"""``orbitrig drive``: the rig drive over CAN.

  status      the drive's state, speed, torque and fault (--watch S: keep printing for S s)
  set-speed   command a speed in rpm (--accel rpm/s ramp; --wait: until it has settled;
              --hold S: then keep it S s under the watchdog, ramp to rest and disable)
  stop        ramp to rest (--quick: quick stop; --wait: until at rest, then disable)
  reset       clear a drive fault

The bus is --interface/--channel (python-can names: virtual, socketcan can0, pcan …) and the
drive's protocol --protocol (cia402: a CANopen CiA 402 drive; dbc: the project's DBC drive), or
the [drive] section of --rig FILE. --sim starts the simulated drive on that bus inside this
command, to try things without a drive (virtual interface). Ctrl-C stops waiting, not the drive.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

from orbitrig.host.cli import COMMANDS
from orbitrig.host.cli._common import emit_json
from orbitrig.host.drive_defaults import RAD_S_PER_RPM, SIMULATED_DRIVE_TIMEOUT_S
from orbitrig.host.errors import DriveError

if TYPE_CHECKING:
    from orbitrig.host.drive_can import Drive, DriveSample


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("drive", help=COMMANDS["drive"],
                       description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    actions = p.add_subparsers(dest="action", required=True, metavar="ACTION")

    def common(a: argparse.ArgumentParser) -> None:
        a.add_argument("--interface", help="python-can interface (default: rig file, else virtual)")
        a.add_argument("--channel", help="CAN channel (default: rig file, else orbitrig-drive)")
        a.add_argument("--node-id", type=int,
                       help="drive node id 1..127 (default: rig file, else 1)")
        a.add_argument("--bitrate", type=int, help="bit rate, b/s (default: rig file)")
        a.add_argument("--protocol", choices=("cia402", "dbc"),
                       help="drive protocol (default: rig file, else cia402)")
        a.add_argument("--rig", type=Path, help="take the bus from this rig file's [drive]")
        a.add_argument("--heartbeat-timeout", type=float, metavar="S",
                       help="declare the drive lost after S s without heartbeat (default 5 "
                            f"cycles; with --sim {SIMULATED_DRIVE_TIMEOUT_S:g} s)")
        a.add_argument("--online-timeout", type=float, metavar="S",
                       help="wait this long for the drive to answer (default 1 s; with --sim "
                            f"{SIMULATED_DRIVE_TIMEOUT_S:g} s)")
        a.add_argument("--sim", action="store_true",
                       help="run the simulated drive on this bus for the command's duration")
        a.add_argument("--json", action="store_true", help="print one JSON object")

    s = actions.add_parser("status", help="show state, speed, torque, fault")
    common(s)
    s.add_argument("--watch", type=float, default=0.0, metavar="S",
                   help="print telemetry for S seconds (0.2 s apart)")
    s.set_defaults(func=run_status)

    v = actions.add_parser("set-speed", help="command a speed (rpm)")
    common(v)
    v.add_argument("rpm", type=float, help="speed setpoint, rpm")
    v.add_argument("--accel", type=float, metavar="RPM_S",
                   help="ramp slope, rpm/s (default: the drive's own limit)")
    v.add_argument("--wait", action="store_true", help="wait until the speed has settled")
    v.add_argument("--tolerance", type=float, default=2.0, metavar="RPM",
                   help="settled within this many rpm (default 2)")
    v.add_argument("--settle-s", type=float, default=0.5, metavar="S",
                   help="for this long (default 0.5 s)")
    v.add_argument("--timeout", type=float, default=60.0, metavar="S",
                   help="give up waiting (for the settling, or without --wait for the drive "
                        "to report Running) after S s (default 60)")
    v.add_argument("--hold", type=float, metavar="S",
                   help="then hold the speed S s (commands refreshed under the drive's "
                        "watchdog), ramp to rest (--accel) and disable")
    v.set_defaults(func=run_set_speed)

    t = actions.add_parser("stop", help="bring the shaft to rest")
    common(t)
    t.add_argument("--decel", type=float, metavar="RPM_S", help="ramp slope, rpm/s")
    t.add_argument("--quick", action="store_true", help="quick stop (maximum deceleration)")
    t.add_argument("--wait", action="store_true", help="wait until at rest, then disable")
    t.add_argument("--timeout", type=float, default=60.0, metavar="S", help="(default 60 s)")
    t.set_defaults(func=run_stop)

    r = actions.add_parser("reset", help="clear a drive fault")
    common(r)
    r.add_argument("--timeout", type=float, default=10.0, metavar="S",
                   help="give up if the drive still reports a fault after S s (default 10)")
    r.set_defaults(func=run_reset)


def _bus(args: argparse.Namespace) -> dict[str, Any]:
    from orbitrig.fpga.rig import Rig

    rig_drive = None
    if args.rig is not None:
        rig = Rig.from_toml(args.rig)
        if rig.drive is None:
            raise DriveError(f"{args.rig}: no [drive] section; add one or give --interface "
                             "and --channel")
        rig_drive = rig.drive

    def pick(opt: object, key: str, default: object) -> object:
        if opt is not None:
            return opt
        return getattr(rig_drive, key) if rig_drive is not None else default

    return {"protocol": pick(args.protocol, "protocol", "cia402"),
            "interface": pick(args.interface, "can_interface", "virtual"),
            "channel": pick(args.channel, "can_channel", "orbitrig-drive"),
            "node_id": pick(args.node_id, "node_id", 1),
            "bitrate": pick(args.bitrate, "bitrate", None),
            **({"velocity_unit_rpm": rig_drive.velocity_unit_rpm,
                "watchdog_s": rig_drive.watchdog_s} if rig_drive is not None else {})}


class _Session:
    """The drive (and the simulated one, with --sim) for one command."""

    def __init__(self, args: argparse.Namespace) -> None:
        from orbitrig.host.drive_select import make_drive, start_simulated

        self.bus = _bus(args)
        # a drive simulated in this process waits for its CPU (see orbitrig.host.drive_can)
        sim_default = SIMULATED_DRIVE_TIMEOUT_S if args.sim else None
        online = args.online_timeout if args.online_timeout is not None else sim_default or 1.0
        if online <= 0:
            raise DriveError("--online-timeout must be > 0")
        self.sim = None
        if args.sim:
            unit = self.bus.get("velocity_unit_rpm")
            self.sim = start_simulated(self.bus["protocol"], self.bus["interface"],
                                       self.bus["channel"], self.bus["node_id"],
                                       **({"velocity_unit_rpm": unit} if unit and
                                          self.bus["protocol"] == "cia402" else {}))
        try:
            self.drive = make_drive(**self.bus, online_timeout_s=online,
                                    heartbeat_timeout_s=args.heartbeat_timeout or sim_default
                                    ).open()
        except BaseException:
            if self.sim is not None:
                self.sim.close()
            raise

    def __enter__(self) -> Drive:
        return self.drive

    def __exit__(self, *exc: object) -> None:
        self.drive.close()
        if self.sim is not None:
            self.sim.close()


def _line(s: DriveSample) -> str:
    fault = f"  fault {s.fault_code:#06x} {s.fault}" if s.fault_code and s.profile_state else \
        (f"  fault {s.fault_code} {s.fault}" if s.fault_code else "")
    state = f"{s.state} ({s.profile_state})" if s.profile_state else s.state
    return (f"{state:9s} speed {s.speed_rpm:9.2f} rpm  setpoint "
            f"{s.setpoint_rad_s / RAD_S_PER_RPM:9.2f} rpm  torque {s.torque_nm:7.2f} N·m"
            f"{'  at setpoint' if s.setpoint_reached else ''}{fault}")


def _report(args: argparse.Namespace, d: Drive, s: DriveSample, **extra: object) -> None:
    print(f"{d.where}: {_line(s)}")
    if args.json:
        emit_json({"drive": d.where, **s.as_dict(), **extra})


def run_status(args: argparse.Namespace) -> int:
    with _Session(args) as d:
        if args.watch > 0:
            end = time.monotonic() + args.watch
            while time.monotonic() < end:
                print(_line(d.status()), flush=True)
                time.sleep(0.2)
        _report(args, d, d.status(), error=str(d.error) if d.error else None)
    return 0


def run_set_speed(args: argparse.Namespace) -> int:
    if args.accel is not None and args.accel <= 0:
        raise DriveError("--accel must be > 0 rpm/s")
    if args.hold is not None and not args.hold >= 0:
        raise DriveError("--hold must be >= 0 s")
    with _Session(args) as d:
        target = args.rpm * RAD_S_PER_RPM
        accel = args.accel * RAD_S_PER_RPM if args.accel is not None else None
        d.set_speed(target, accel)
        if args.wait:
            s = d.wait_settled(target, tolerance_rad_s=args.tolerance * RAD_S_PER_RPM,
                               settle_s=args.settle_s, timeout_s=args.timeout)
        else:
            # the drive's own status says it took the command (or the latched error is raised)
            s = d.wait_for(lambda x: x.state == "Running", timeout_s=args.timeout,
                           what="state Running after the command")
        if args.hold is None:
            _report(args, d, s, target_rpm=args.rpm, settled=bool(args.wait))
            return 0
        print(f"{d.where}: {_line(s)}", flush=True)
        end = time.monotonic() + args.hold
        while (left := end - time.monotonic()) > 0:
            time.sleep(min(0.5, left))
            d.check()                    # a fault or a lost heartbeat ends the hold
            print(f"  {_line(d.status())}", flush=True)
        held = d.status()
        d.stop(accel, wait=True, timeout_s=args.timeout)
        s = d.wait_for(lambda x: x.state in ("Disabled", "Ready"), timeout_s=args.timeout,
                       what="the power stage off after the stop")
        _report(args, d, s, target_rpm=args.rpm, settled=bool(args.wait),
                held_s=args.hold, held_rpm=held.speed_rpm, stopped=True)
    return 0


def run_stop(args: argparse.Namespace) -> int:
    with _Session(args) as d:
        if args.quick:
            d.quick_stop()
            s = (d.wait_settled(0.0, tolerance_rad_s=RAD_S_PER_RPM, settle_s=0.1,
                                timeout_s=args.timeout, allow_error=True)
                 if args.wait else d.status())
        else:
            decel = args.decel * RAD_S_PER_RPM if args.decel is not None else None
            s = d.stop(decel, wait=args.wait, timeout_s=args.timeout) or d.status()
        _report(args, d, s, stopped=bool(args.wait))
    return 0


def run_reset(args: argparse.Namespace) -> int:
    with _Session(args) as d:
        s = d.reset_fault(timeout_s=args.timeout)
        _report(args, d, s)
    return 0

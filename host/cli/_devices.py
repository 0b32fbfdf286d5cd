"""The rig devices beside an acquisition: options of ``orbitrig acquire`` for the drive (CAN)
and the sensors' iC-MQ read-back (serial), turned into acquisition hooks."""

from __future__ import annotations

import argparse

from typing import Any


def add_arguments(p: argparse.ArgumentParser) -> None:
    """Add the drive and sensor options to ``orbitrig acquire``."""
    g = p.add_argument_group("rig drive and sensors")
    g.add_argument("--speed", type=float, metavar="RPM",
                   help="ramp the [drive] to this speed and wait until it settles before recording")
    g.add_argument("--accel", type=float, metavar="RPM_S",
                   help="ramp slope for --speed, rpm/s (default: the drive's own limit)")
    g.add_argument("--settle-s", type=float, default=2.0, metavar="S",
                   help="the speed must stay within --speed-tolerance this long (default 2 s)")
    g.add_argument("--speed-tolerance", type=float, default=2.0, metavar="RPM",
                   help="settling window, rpm (default 2)")
    g.add_argument("--settle-timeout", type=float, default=120.0, metavar="S",
                   help="give up if not settled after S s (default 120)")
    g.add_argument("--drive", dest="drive", action="store_const", const=True, default=None,
                   help="record the [drive]'s telemetry also in emulated runs (--scenario)")
    g.add_argument("--no-drive", dest="drive", action="store_const", const=False,
                   help="leave the drive alone (no telemetry, no speed)")
    g.add_argument("--no-sensor-config", action="store_true",
                   help="do not read back the sensors' iC-MQ configuration ([[sensor]] port)")


def hooks(args: argparse.Namespace, emulated: bool) -> list[Any]:
    """The acquisition hooks the options ask for. The drive is recorded when the rig file has a
    [drive] (with --scenario only when --drive or --speed asks: the emulator's shaft does not
    follow the simulated drive); sensors are read when they name a port."""
    from orbitrig.host.drive_can import RAD_S_PER_RPM
    from orbitrig.host.drive_telemetry import DriveHook
    from orbitrig.host.errors import DriveError
    from orbitrig.host.icmq import SensorConfigHook

    out: list[Any] = []
    if not args.no_sensor_config:
        out.append(SensorConfigHook())
    if args.speed is not None and args.drive is False:
        raise DriveError("--speed needs the drive; drop --no-drive")
    for name in ("settle_s", "speed_tolerance", "settle_timeout"):
        if not getattr(args, name) > 0:
            raise DriveError(f"--{name.replace('_', '-')} must be > 0")
    if args.accel is not None and not args.accel > 0:
        raise DriveError("--accel must be > 0 rpm/s")
    wanted = args.drive if args.drive is not None else (not emulated or args.speed is not None)
    if wanted:
        out.append(DriveHook(
            speed_rad_s=None if args.speed is None else args.speed * RAD_S_PER_RPM,
            accel_rad_s2=None if args.accel is None else args.accel * RAD_S_PER_RPM,
            tolerance_rad_s=args.speed_tolerance * RAD_S_PER_RPM, settle_s=args.settle_s,
            settle_timeout_s=args.settle_timeout))
    return out

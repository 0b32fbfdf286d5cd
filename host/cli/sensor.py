"""``orbitrig sensor``: read, change, dump and program a sensor's iC-MQ through its bridge.

  read     chip release, named fields, error registers; with --file, the differences (exit 1)
  write    change fields or registers in the chip (not stored): INVA=1 0x19=0x80 …
  dump     the chip's configuration (or the EEPROM's) as a configuration file
  program  write a configuration file with the END sequence, verify, store in the EEPROM

PORT is a serial device (/dev/ttyUSB0, COM3) or a pyserial URL; icmqsim://NAME is a simulated
sensor (options in docs/reference/icmq-bridge.md).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from orbitrig.host import icmq_registers as R
from orbitrig.host.cli import COMMANDS
from orbitrig.host.cli._common import emit_json
from orbitrig.host.errors import SensorConfigError, SensorError
from orbitrig.host.icmq import ICMQ, Difference
from orbitrig.host.icmq_bridge import DEFAULT_BAUD, DEFAULT_READY_TIMEOUT_S, open_bridge
from orbitrig.host.icmq_config import SensorConfig


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("sensor", help=COMMANDS["sensor"],
                       description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    actions = p.add_subparsers(dest="action", required=True, metavar="ACTION")

    def common(a: argparse.ArgumentParser) -> None:
        a.add_argument("--port", required=True, metavar="URL",
                       help="bridge port: /dev/ttyUSB0, COM3, icmqsim://NAME[?options]")
        a.add_argument("--baud", type=int, default=DEFAULT_BAUD,
                       help=f"baud rate (default {DEFAULT_BAUD})")
        a.add_argument("--timeout", type=float, default=0.25, metavar="S",
                       help="answer timeout per attempt, s (default 0.25)")
        a.add_argument("--retries", type=int, default=3, help="retries per request (default 3)")
        a.add_argument("--ready-timeout", type=float, default=DEFAULT_READY_TIMEOUT_S,
                       metavar="S", help="on opening, keep asking a bridge that is still "
                       "booting (one that resets on open) for S s (default "
                       f"{DEFAULT_READY_TIMEOUT_S:g})")
        a.add_argument("--json", action="store_true", help="print one JSON object")

    r = actions.add_parser("read", help="show release, fields, errors; diff against --file")
    common(r)
    r.add_argument("--file", type=Path, help="configuration file to compare with")
    r.add_argument("--eeprom", action="store_true", help="compare the EEPROM, not the registers")
    r.set_defaults(func=run_read)

    w = actions.add_parser("write", help="change fields/registers in the chip (not the EEPROM)")
    common(w)
    w.add_argument("settings", nargs="+", metavar="NAME=VALUE",
                   help="a field (INVA, ZGATE, …) or an address (0x19) and a value")
    w.add_argument("--standby", action="store_true", help="leave the chip in standby (END = 0)")
    w.set_defaults(func=run_write)

    d = actions.add_parser("dump", help="write the configuration as a file")
    common(d)
    d.add_argument("-o", "--output", type=Path, help="file to write (default: standard output)")
    d.add_argument("--eeprom", action="store_true", help="dump the EEPROM instead of the registers")
    d.add_argument("--sensor", default="", help="rig sensor name to record in the file")
    d.set_defaults(func=run_dump)

    g = actions.add_parser("program",
                           help="program a configuration file (END sequence, verify, EEPROM)")
    common(g)
    g.add_argument("file", type=Path, help="configuration file")
    g.add_argument("--no-store", action="store_true",
                   help="configure the chip but leave the EEPROM")
    g.set_defaults(func=run_program)


def _open(args: argparse.Namespace) -> ICMQ:
    if args.timeout <= 0 or args.retries < 0 or not args.ready_timeout >= 0:
        raise SensorError("--timeout must be > 0, --retries >= 0 and --ready-timeout >= 0")
    return ICMQ(open_bridge(args.port, baudrate=args.baud, timeout_s=args.timeout,
                            retries=args.retries, ready_timeout_s=args.ready_timeout))


def _stats(chip: ICMQ) -> dict:
    stats = getattr(chip.bridge, "stats", None)
    return stats.as_dict() if stats is not None else {}


def _diff_json(d: list[Difference]) -> list[dict]:
    return [{"address": x.address, "name": x.name, "file": x.want, "chip": x.have,
             "fields": {k: {"file": w, "chip": h} for k, (w, h) in x.fields.items()}} for x in d]


def run_read(args: argparse.Namespace) -> int:
    cfg = SensorConfig.from_toml(args.file) if args.file else None
    chip = _open(args)
    try:
        code = chip.chip_release()
        image = chip.read_config()
        errors = chip.read_errors()
        diffs = None
        if cfg is not None:
            diffs = chip.diff_eeprom(cfg) if args.eeprom else chip.diff(cfg)
        stats = _stats(chip)
    finally:
        chip.bridge.close()
    fields = R.decode_fields(image)
    print(f"{args.port}: {R.release_name(code)} (CHPREL 0x{code:02X})")
    print("  " + "  ".join(f"{k}={v:#x}" if R.FIELD_BY_NAME[k].width >= 4 else f"{k}={v}"
                           for k, v in fields.items()))
    print(f"  errors: RAM 0x30..0x33 = {errors.ram.hex(' ')}   buffer 0x40..0x43 = "
          f"{errors.buffer.hex(' ')}" + ("   (error bits set)" if errors.any else ""))
    if diffs is not None:
        what = "EEPROM" if args.eeprom else "chip"
        if diffs:
            plural = "s" if len(diffs) > 1 else ""
            print(f"  {len(diffs)} difference{plural} {args.file} vs {what}:")
            for x in diffs:
                print(f"    {x}")
        else:
            print(f"  {what} matches {args.file}")
    if args.json:
        emit_json({"port": args.port, "chprel": code, "release": R.release_name(code),
                   "registers": image.hex(), "fields": fields, "errors": errors.as_dict(),
                   "differences": None if diffs is None else _diff_json(diffs), "bridge": stats})
    return 1 if diffs else 0


def _parse_settings(items: list[str]) -> dict[str, int]:
    out = {}
    for item in items:
        name, eq, value = item.partition("=")
        if not eq or not name:
            raise SensorConfigError(f"setting '{item}': expected NAME=VALUE "
                                    "(e.g. INVA=1, 0x19=0x80)")
        try:
            out[name.strip()] = int(value.strip(), 0)
        except ValueError:
            low = value.strip().lower()
            if low not in ("true", "false"):
                raise SensorConfigError(f"setting '{item}': {value!r} is not an integer") from None
            out[name.strip()] = int(low == "true")
    return out


def run_write(args: argparse.Namespace) -> int:
    settings = _parse_settings(args.settings)
    chip = _open(args)
    try:
        before = chip.read_config()
        after = chip.write_settings(settings, enable=not args.standby)
    finally:
        chip.bridge.close()
    changed = [a for a in range(R.CONFIG_SIZE) if before[a] != after[a]]
    for a in changed:
        print(f"0x{a:02X}: 0x{before[a]:02X} → 0x{after[a]:02X}   {R.describe(a, after[a])}")
    print(f"{len(changed)} register{'s' if len(changed) != 1 else ''} written and verified; "
          f"chip {'in standby' if args.standby else 'enabled'}; EEPROM unchanged "
          "(use `orbitrig sensor program` to store)")
    if args.json:
        emit_json({"port": args.port, "changed": {f"0x{a:02X}": after[a] for a in changed},
                   "enabled": not args.standby, "stored": False})
    return 0


def run_dump(args: argparse.Namespace) -> int:
    chip = _open(args)
    try:
        code = chip.chip_release()
        if args.eeprom:
            data, crc = chip.read_eeprom()
            crc_ok = crc == R.eeprom_crc(data)
        else:
            data, crc_ok = chip.read_config(), None
    finally:
        chip.bridge.close()
    note = "" if crc_ok in (None, True) else "EEPROM CRC invalid: the chip ignores this content"
    cfg = SensorConfig(data, chip=code, sensor=args.sensor, note=note, source=args.port)
    text = cfg.to_toml()
    if args.output:
        try:
            args.output.write_text(text, encoding="utf-8")
        except OSError as exc:
            raise SensorError(f"{args.output}: cannot write ({exc.strerror})") from None
        print(f"wrote {args.output} ({'EEPROM' if args.eeprom else 'registers'} of {args.port})",
              file=sys.stderr if not args.json else sys.stdout)
    elif not args.json:
        sys.stdout.write(text)
    if args.json:
        emit_json({"port": args.port, "chprel": code, "source": "eeprom" if args.eeprom else "chip",
                   "registers": cfg.image.hex(), "eeprom_crc_ok": crc_ok,
                   "output": str(args.output) if args.output else None,
                   **({} if args.output else {"toml": text})})
    return 0


def run_program(args: argparse.Namespace) -> int:
    cfg = SensorConfig.from_toml(args.file)
    chip = _open(args)
    try:
        rep = chip.program(cfg, store=not args.no_store)
        stats = _stats(chip)
    finally:
        chip.bridge.close()
    for s in rep.steps:
        print(f"  {s}")
    print(f"{args.port}: {rep.chip} programmed from {args.file}"
          + ("; stored in EEPROM" if rep.stored else "; EEPROM unchanged (--no-store)"))
    if rep.errors_after is not None and rep.errors_after.any:
        print(f"  note: error registers after enable: {rep.errors_after.as_dict()}")
    if args.json:
        emit_json({"port": args.port, "file": str(args.file), "chip": rep.chip,
                   "written": rep.written, "stored": rep.stored, "steps": rep.steps,
                   "errors": rep.errors_after.as_dict() if rep.errors_after else None,
                   "bridge": stats})
    return 0

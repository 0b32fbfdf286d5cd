"""``orbitrig info REC.h5``: what a recording holds (also one still being written, or one left
by a crash). ``--json`` prints one JSON object; ``--verify`` re-decodes the raw words and checks
the decoded views and the checksum against them; ``--events`` lists the events."""

from __future__ import annotations

import argparse

from orbitrig.host.cli import COMMANDS
from orbitrig.host.cli._common import emit_json
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from orbitrig.host.recording import Recording


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("info", help=COMMANDS["info"], description=__doc__)
    p.add_argument("recording", metavar="REC.h5", help="the recording")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--verify", action="store_true",
                   help="re-decode /raw/words and compare with the decoded views and checksum")
    p.add_argument("--events", action="store_true", help="list every event")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from orbitrig.host.recording import Recording

    with Recording.open(args.recording) as rec:
        info = rec.summary()
        problems = rec.verify() if args.verify else None
        if problems is not None:
            info["verified"] = not problems
            info["problems"] = problems
        if args.json:
            emit_json(info)
        else:
            _print(rec, info, args.events)
    return 1 if problems else 0


def _print(rec: Recording, info: dict[str, Any], list_events: bool) -> None:
    state = "complete" if info["complete"] else "INCOMPLETE (still being written, or the " \
        "acquisition was killed: data up to its last flush)"
    print(f"{info['path']}: orbitrig recording {info['format_version']}, {state}")
    print(f"  source    {info['source']}  (started {info['start_time']}"
          + (f", stopped: {info['stop_reason']})" if info["stop_reason"] else ")"))
    if info.get("imported"):
        a = rec.attrs
        print(f"  imported  from {info['source']} ({a.get('source_format', '?')}, SHA-256 "
              f"{str(a.get('source_sha256', '?'))[:16]}…): no raw words")
    fw = info["firmware"]
    if not info.get("imported"):
        print(f"  firmware  id 0x{int(fw.get('firmware_id', 0)):08X} v{fw.get('version', '?')}, "
              f"clock {info['clock_hz'] / 1e6:g} MHz, signature {fw.get('signature') or '-'}")
    r = rec.rig
    wheel = (f"{r.encoder.teeth}-tooth wheel without {list(r.encoder.missing_teeth)}"
             if r.encoder.toothed else f"{r.encoder.pole_pairs} pole pairs")
    print(f"  rig       {rec.attrs.get('rig_source', '?')} (encoder {r.encoder.serial or '-'}, "
          f"{wheel}; {len(r.sensors)} sensors, {len(r.probes)} probes"
          + (f", {len(r.accelerometers)} accelerometers" if r.accelerometers else "") + ")")
    print(f"  duration  {info['duration_s']:.6f} s, {info['words']} words, "
          f"{info['invalid_words']} invalid")
    dur = info["duration_s"]
    for s in rec.rig.sensors:
        n = info["edges"][s.name]
        rpm = 60.0 * n / rec.rig.edges_per_rev(s) / dur if dur > 0 else 0.0
        print(f"  edges     {s.name:8s} channel {s.channel}: {n} (mean {rpm:.2f} rpm)")
    for p in rec.rig.probes:
        print(f"  analog    {p.name:8s} channel {p.channel}: {info['analog'][p.name]}")
    for acc in rec.rig.accelerometers:
        print(f"  analog    {acc.name:8s} channel {acc.channel}: {info['analog'][acc.name]} "
              "(accelerometer)")
    print(f"  overflow  {info['overflow_events']} records, {info['dropped_events']} events "
          f"dropped; {info['gaps']} gap ranges")
    ev = {k: v for k, v in info["events"].items() if k not in ("start", "stop")}
    print("  events    " + (", ".join(f"{k} {v}" for k, v in sorted(ev.items())) or "none"))
    if info["drive_samples"]:
        print(f"  drive     {info['drive_samples']} telemetry samples")
    if info["has_truth"]:
        fo = info.get("fault_order")
        print("  truth     emulated run" + (f", fault order {fo:.4f}" if fo is not None else ""))
    if "verified" in info:
        print("  verify    " + ("raw words and decoded views agree" if info["verified"]
                               else "; ".join(info["problems"])))
    if list_events:
        for e in rec.events:
            t0 = float(rec.seconds(e["tick_start"])) if e["tick_start"] >= 0 else float("nan")
            print(f"    {e['kind'].decode():20s} t={t0:12.6f} s  ch={int(e['channel']):3d}  "
                  f"count={int(e['count']):8d}  {e['message'].decode('utf-8', 'replace')}")

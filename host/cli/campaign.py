"""``orbitrig campaign MANIFEST.toml -o DIR``: run a study — every recording or emulated
scenario of the manifest calibrated and diagnosed as a Dask task — into one results table
(CSV/Parquet), figures as in the paper's Fig. 22–25 and an HTML report
(docs/how-to/run-a-campaign.md).

Items already finished (same content key) are skipped, so an interrupted or extended campaign
picks up where it stopped; a failing item is reported and the others go on. The local cluster
(default: one single-threaded worker process per core) listens on 127.0.0.1 only;
``--scheduler tcp://HOST:8786`` uses an existing Dask cluster instead, whose workers must see
the manifest's files and the output folder at the same paths.
"""

from __future__ import annotations

import argparse
import sys
import time

from typing import TYPE_CHECKING, Any

from orbitrig.host.cli import COMMANDS
from orbitrig.host.cli._common import emit_json
from orbitrig.host.errors import CampaignError

if TYPE_CHECKING:
    from orbitrig.host.campaign import Plan


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("campaign", help=COMMANDS["campaign"],
                       description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("manifest", metavar="MANIFEST.toml", help="the campaign manifest")
    p.add_argument("-o", "--output", required=True, metavar="DIR",
                   help="results folder (table, report, figures, scenarios, recordings)")
    p.add_argument("--scheduler", metavar="tcp://HOST:8786",
                   help="use this Dask scheduler instead of a local cluster")
    p.add_argument("--workers", type=int, metavar="N",
                   help="local worker processes (default: one per CPU core, at most one per "
                        "item to run)")
    p.add_argument("--dashboard", type=int, metavar="PORT",
                   help="serve the local cluster's Dask dashboard on 127.0.0.1:PORT "
                        "(default: off; needs bokeh)")
    p.add_argument("--force", action="store_true",
                   help="recompute every item, finished or not")
    p.add_argument("--list", action="store_true",
                   help="list the items, their keys and whether they are done; run nothing")
    p.add_argument("--no-report", action="store_true",
                   help="write the table only (no figures, no HTML report)")
    p.add_argument("--json", action="store_true", help="print one JSON object of the results")
    p.set_defaults(func=run)


def _list(plan: Plan) -> None:
    done = {it.id for it in plan.done}
    width = max(len(it.id) for it in plan.manifest.items)
    for it in plan.manifest.items:
        labels = ", ".join(f"{k}={v}" for k, v in it.labels.items())
        state = "done" if it.id in done else "to run"
        ref = f" (calibrated on {it.reference})" if it.reference else ""
        print(f"{it.id:{width}s}  {it.key}  {state:6s}  {it.kind:9s}  {labels}{ref}")
    print(f"{len(plan.manifest.items)} items: {len(plan.done)} done, {len(plan.todo)} to run")


def run(args: argparse.Namespace) -> int:
    from rich.console import Console
    from rich.markup import escape
    from rich.progress import (BarColumn, MofNCompleteColumn, Progress, TextColumn,
                               TimeElapsedColumn, TimeRemainingColumn)

    from orbitrig.host.campaign import finish, plan_campaign, run_campaign

    if args.workers is not None and args.workers < 1:
        raise CampaignError(f"--workers {args.workers}: give 1 or more")
    console = Console(stderr=True, highlight=False)
    plan = plan_campaign(args.manifest, args.output, force=args.force)
    if args.list:
        if args.json:
            emit_json({"items": [{"id": it.id, "key": it.key, "kind": it.kind,
                                  "labels": it.labels, "reference": it.reference,
                                  "done": it in plan.done} for it in plan.manifest.items]})
        else:
            _list(plan)
        return 0
    quiet = args.json
    progress = Progress(TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(),
                        TimeElapsedColumn(), TextColumn("eta"), TimeRemainingColumn(),
                        console=console, disable=quiet, transient=False)
    task = None

    def on_start(n: int, workers: int, address: str) -> None:
        nonlocal task
        if quiet:
            return
        if plan.done:
            console.print(f"{len(plan.done)} of {len(plan.manifest.items)} items already done "
                          "(skipped)")
        if n:
            where = f"{workers} workers at {address}" if address else f"{workers} workers"
            console.print(f"running {n} items on {where}")
            task = progress.add_task(plan.manifest.name, total=n)
            progress.start()

    def on_row(row: dict[str, Any]) -> None:
        if quiet:
            return
        if row.get("status") != "ok":
            progress.console.print(f"[red]✗ {escape(row['id'])}[/red]: "
                                   f"{escape(str(row.get('error')))}")
        if task is not None:
            progress.advance(task)

    t0 = time.perf_counter()
    try:
        try:
            result = run_campaign(plan, args.scheduler, args.workers, args.dashboard,
                                  on_start=on_start, on_row=on_row)
        finally:
            progress.stop()
    except KeyboardInterrupt:
        summary = finish(plan, None, report=not args.no_report)
        print(f"orbitrig campaign: interrupted; {summary['ok']} items have results (kept); run "
              "the same command again to continue", file=sys.stderr)
        return 130
    summary = finish(plan, result, report=not args.no_report)
    summary["total_s"] = time.perf_counter() - t0
    if args.json:
        emit_json(summary)
        return 0 if not summary["failed"] else 1
    out = Console(highlight=False)
    out.print(f"[bold]{escape(plan.manifest.name)}[/bold]: {summary['ok']} ok, {summary['failed']} "
              f"failed, {summary['skipped']} skipped (already done), {summary['ran']} run in "
              f"{summary['wall_s']:.1f} s on {summary['workers']} workers")
    for f in summary["failures"]:
        out.print(f"  [red]failed[/red] {escape(f['id'])}: {escape(str(f['error']))}")
    for p in summary["table"]:
        out.print(f"  table   {escape(p)}")
    if summary["report"]:
        out.print(f"  report  {escape(summary['report'])} "
                  f"({len(summary['figures'])} figures beside it)")
    return 0 if not summary["failed"] else 1

"""Campaigns: a matrix of recordings (e.g. bearings × speeds × repeats), each item emulated if
it is a scenario, calibrated and diagnosed as one Dask task; results in one table, figures and
an HTML report (docs/how-to/run-a-campaign.md).

Orchestration only: the numerical work is done by ``calibration`` and ``analysis`` through the
same functions as ``orbitrig diagnose`` (:mod:`orbitrig.host.campaign_task`), emulation goes
through the host path (resource ``sim:<scenario>``, fast pacing), the manifest is parsed by
:mod:`orbitrig.host.campaign_manifest` and the figures are drawn by
:mod:`orbitrig.host.campaign_report`.

The output folder holds ``scenarios/<id>.toml`` (what each emulated item ran), ``recordings/``,
``calibration/`` (reference tables), ``items/<key>.json`` (one result row per finished item,
named by its content key: re-running the manifest skips every item whose key has a result),
``results.csv`` / ``results.parquet``, ``report.html`` with ``figures/*.png`` and
``campaign.json`` (the summary).

Dask: a local cluster by default — one single-threaded worker process per core (numba, numpy
and BLAS inside a task use one thread, so the workers do not compete), scheduler and workers
bound to 127.0.0.1, dashboard off unless asked for (then on 127.0.0.1 only) — or an existing
cluster (``scheduler="tcp://HOST:8786"``) whose workers see the manifest's files and the
output folder at the same paths.
"""

from __future__ import annotations

import contextlib
import json
import os
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from orbitrig.host.campaign_manifest import Item, Manifest, assign_keys, load_manifest
from orbitrig.host.campaign_task import check_diagnosis_options, one_line, run_item, warm_up
from orbitrig.host.dask_cluster import LOOPBACK as LOOPBACK
from orbitrig.host.dask_cluster import THREAD_ENV as THREAD_ENV
from orbitrig.host.dask_cluster import dask_client as dask_client
from orbitrig.common import version
from orbitrig.host.errors import CampaignError



# -- stored results ----------------------------------------------------------------------------
class ResultStore:
    """One JSON file per finished item, ``<root>/items/<key>.json``, written atomically (a
    killed campaign never leaves half a result). Only ``json`` reads them back."""

    def __init__(self, root: Path) -> None:
        self.root = root
        self.dir = root / "items"

    def get(self, key: str) -> dict | None:
        """The stored row of that key, or None (missing or unreadable: recomputed)."""
        p = self.dir / f"{key}.json"
        try:
            row = json.loads(p.read_text(encoding="utf-8"))
        except (OSError, ValueError):
            return None
        return row if isinstance(row, dict) and row.get("key") == key else None

    def put(self, row: dict) -> Path:
        """Store a row (atomic replace)."""
        p = self.dir / f"{row['key']}.json"
        tmp = p.with_suffix(f".tmp{os.getpid()}")
        try:
            self.dir.mkdir(parents=True, exist_ok=True)
            tmp.write_text(json.dumps(row, indent=1, default=str), encoding="utf-8")
            os.replace(tmp, p)
        except OSError as exc:
            raise CampaignError(f"{p}: cannot store the result ({exc.strerror})") from None
        return p


# -- planning ----------------------------------------------------------------------------------
@dataclass
class Plan:
    """What a run of a manifest will do: the items to run and those already done."""

    manifest: Manifest
    outdir: Path
    store: ResultStore
    todo: list[Item]
    done: list[Item]
    rows: dict[str, dict] = field(default_factory=dict)   # key -> stored or new row


def item_spec(item: Item, plan: Plan) -> dict[str, Any]:
    """The plain-data description of one item's task (absolute paths: any worker can run it)."""
    man, out = plan.manifest, plan.outdir.resolve()
    cal = man.calibration.describe()
    spec: dict[str, Any] = {
        "id": item.id, "key": item.key, "kind": item.kind, "pace": man.pace,
        "diagnosis": man.diagnosis, "calibration": cal,
        "keep_recordings": man.keep_recordings,
        "table_file": str(out / "calibration" / f"{item.key}.json"),
    }
    if item.kind == "scenario":
        spec["scenario_file"] = str(out / "scenarios" / f"{item.id}.toml")
        spec["recording"] = str(out / "recordings" / f"{item.id}.h5")
    else:
        spec["recording"] = str(Path(item.recording).resolve())  # type: ignore[arg-type]
    return spec


def plan_campaign(manifest: str | Path | Manifest, outdir: str | Path,
                  force: bool = False) -> Plan:
    """Read the manifest, key every item by content and sort out what is already done
    (``force``: recompute everything). Writes each emulated item's scenario file."""
    man = manifest if isinstance(manifest, Manifest) else load_manifest(manifest)
    check_diagnosis_options(man.diagnosis, str(man.path))
    assign_keys(man, version())
    out = Path(outdir)
    if out.exists() and not out.is_dir():
        raise CampaignError(f"-o {out}: is a file; give a folder for the results")
    try:
        (out / "scenarios").mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise CampaignError(f"-o {out}: cannot create the results folder ({exc.strerror})") \
            from None
    store = ResultStore(out)
    plan = Plan(man, out, store, [], [])
    for it in man.items:
        row = None if force else store.get(it.key)
        if row is not None and row.get("status") == "ok" and _still_valid(row):
            plan.done.append(it)
            plan.rows[it.key] = row
        else:
            plan.todo.append(it)
    for it in plan.todo:
        if it.kind == "scenario":
            p = out / "scenarios" / f"{it.id}.toml"
            try:
                p.write_text(it.scenario_text, encoding="utf-8")
            except OSError as exc:
                raise CampaignError(f"{p}: cannot write the item's scenario ({exc.strerror})") \
                    from None
    return plan


def _still_valid(row: dict) -> bool:
    # a reference item's result is only of use with its table: without it the reference runs
    # again (same content, same table) for the items still to run
    table = row.get("calibration_table")
    return not table or Path(table).is_file()


# -- running -----------------------------------------------------------------------------------
@dataclass
class CampaignRun:
    """What :func:`run_campaign` did."""

    plan: Plan
    ran: list[dict]
    wall_s: float
    workers: int
    scheduler: str

    @property
    def failed(self) -> list[dict]:
        """Rows of the items that failed in this run."""
        return [r for r in self.ran if r.get("status") != "ok"]


def _killed_row(it: Item, exc: BaseException) -> dict:
    return {"id": it.id, "key": it.key, "kind": it.kind, "status": "failed",
            "error": f"task lost: {one_line(exc)}", "worker": ""}


def run_campaign(plan: Plan, scheduler: str | None = None, workers: int | None = None,
                 dashboard: int | None = None,
                 on_start: Callable[[int, int, str], None] | None = None,
                 on_row: Callable[[dict], None] | None = None,
                 client: Any = None) -> CampaignRun:
    """Run the plan's items on Dask (see the module docstring). ``on_start(n_todo, n_workers,
    scheduler)`` and ``on_row(row)`` report progress; ``client``: an existing Dask client to
    use instead (for tests and benches). A failed item gives a row with ``status = "failed"``
    and the others go on."""
    t0 = time.perf_counter()
    if not plan.todo:
        if on_start:
            on_start(0, 0, "")
        return CampaignRun(plan, [], 0.0, 0, "")
    with contextlib.ExitStack() as stack:
        if client is None:
            n = workers if scheduler else min(workers or os.cpu_count() or 1, len(plan.todo))
            client = stack.enter_context(dask_client(scheduler, n, dashboard))
        info = client.scheduler_info()
        n_workers = len(info.get("workers", {}))
        address = str(info.get("address", ""))
        try:
            client.run(warm_up)
        except Exception as exc:  # noqa: BLE001 - whatever the workers raise, say it in one line
            raise CampaignError(f"the Dask workers at {address} cannot run orbitrig tasks "
                                f"({one_line(exc)}); install orbitrig in every worker's "
                                "environment") from None
        if on_start:
            on_start(len(plan.todo), n_workers, address)
        ran = _submit_and_collect(client, plan, on_row)
    return CampaignRun(plan, ran, time.perf_counter() - t0, n_workers, address)


def _submit_and_collect(client: Any, plan: Plan, on_row: Callable[[dict], None] | None
                        ) -> list[dict]:
    from distributed import as_completed
    by_id = {it.id: it for it in plan.manifest.items}
    futures: dict[str, Any] = {}
    owner: dict[Any, Item] = {}
    # references first, so the items that wait for their table can start as soon as possible
    order = sorted(plan.todo, key=lambda it: (it.reference is not None, it.index))
    for it in order:
        ref: Any = None
        if it.reference:
            ref = futures.get(it.reference)
            if ref is None:
                ref = plan.rows.get(by_id[it.reference].key)
        fut = client.submit(run_item, item_spec(it, plan), ref, key=f"orbitrig-{it.id}-{it.key}",
                            pure=False, priority=1 if it.reference is None else 0)
        futures[it.id] = fut
        owner[fut] = it
    ran: list[dict] = []
    try:
        for fut in as_completed(list(futures.values())):
            it = owner[fut]
            try:
                row = fut.result()
            except Exception as exc:  # noqa: BLE001 - a lost worker fails its item only
                row = _killed_row(it, exc)
            plan.store.put(row)
            plan.rows[it.key] = row
            ran.append(row)
            if on_row:
                on_row(row)
    except BaseException:
        for fut in futures.values():
            fut.cancel()
        raise
    return ran


# -- the table ---------------------------------------------------------------------------------
def results_table(plan: Plan) -> Any:
    """One row per manifest item, in manifest order: id, the labels as they are now, status,
    error, then the stored figures (``pending`` for items without a result yet)."""
    import pandas as pd
    man = plan.manifest
    label_names: list[str] = []
    for it in man.items:
        for k in it.labels:
            if k not in label_names:
                label_names.append(k)
    rows = []
    for it in man.items:
        stored = plan.rows.get(it.key) or plan.store.get(it.key) or {}
        row: dict[str, Any] = {"id": it.id}
        row.update({k: it.labels.get(k) for k in label_names})
        row["status"] = stored.get("status", "pending")
        row["error"] = stored.get("error", "")
        row["kind"] = it.kind
        row["scenario"] = str(it.scenario) if it.scenario else ""
        row["overrides"] = json.dumps(it.overrides, sort_keys=True) if it.overrides else ""
        for k, v in stored.items():
            if k not in row and k not in ("id",):
                row[k] = v
        row["key"] = it.key
        rows.append(row)
    return pd.DataFrame(rows)


def write_table(df: Any, outdir: Path, formats: tuple[str, ...]) -> list[Path]:
    """Write the table as ``results.csv`` and/or ``results.parquet``."""
    written = []
    for fmt in formats:
        p = outdir / f"results.{fmt}"
        try:
            if fmt == "csv":
                df.to_csv(p, index=False)
            else:
                df.to_parquet(p, index=False)
        except (OSError, ValueError, ImportError) as exc:
            raise CampaignError(f"{p}: cannot write the table ({exc})") from None
        written.append(p)
    return written


def finish(plan: Plan, run: CampaignRun | None = None, report: bool = True) -> dict[str, Any]:
    """Write the table, the report and ``campaign.json``; returns the summary."""
    df = results_table(plan)
    written = write_table(df, plan.outdir, plan.manifest.outputs)
    rep: list[Path] = []
    if report:
        from orbitrig.host.campaign_report import campaign_report
        rep = campaign_report(plan.manifest, df, plan.outdir)
    status = df["status"].value_counts().to_dict() if len(df) else {}
    failures = [{"id": r["id"], "error": r["error"]} for _, r in df.iterrows()
                if r["status"] == "failed"]
    summary = {
        "manifest": str(plan.manifest.path), "name": plan.manifest.name,
        "output_dir": str(plan.outdir), "items": len(plan.manifest.items),
        "ran": len(run.ran) if run else 0, "skipped": len(plan.done),
        "ok": int(status.get("ok", 0)), "failed": int(status.get("failed", 0)),
        "pending": int(status.get("pending", 0)), "failures": failures,
        "workers": run.workers if run else 0, "scheduler": run.scheduler if run else "",
        "wall_s": run.wall_s if run else 0.0,
        "task_cpu_s": sum(float(r.get("wall_s") or 0.0) for r in (run.ran if run else [])),
        "table": [str(p) for p in written],
        "report": str(rep[0]) if rep else "", "figures": [str(p) for p in rep[1:]],
    }
    try:
        (plan.outdir / "campaign.json").write_text(json.dumps(summary, indent=1) + "\n",
                                                   encoding="utf-8")
    except OSError as exc:
        raise CampaignError(f"{plan.outdir}/campaign.json: cannot write ({exc.strerror})") \
            from None
    return summary


__all__ = ["Plan", "ResultStore", "plan_campaign",
           "run_campaign", "results_table", "finish", "dask_client", "item_spec"]

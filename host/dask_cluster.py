"""The Dask client of the commands that run tasks (``orbitrig campaign``, ``orbitrig trend``): a
local cluster — one single-threaded worker process per core (numba, numpy and BLAS inside a
task use one thread, so the workers do not compete), scheduler and workers bound to 127.0.0.1,
dashboard off unless asked for (then on 127.0.0.1 only) — or an existing cluster
(``scheduler="tcp://HOST:8786"``). Only the standard library and ``distributed`` are imported
here, so the command's own process stays small."""

from __future__ import annotations

import contextlib
import importlib.util
import logging
import os
from collections.abc import Iterator
from typing import Any

from orbitrig.host.errors import CampaignError

#: environment of the local workers: one thread per worker process for every library that
#: would otherwise start its own pool (the tasks are independent and CPU-bound)
THREAD_ENV = {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1",
              "NUMEXPR_NUM_THREADS": "1", "NUMBA_NUM_THREADS": "1"}
#: glibc malloc settings of the local workers, in the environment the worker process starts
#: with (glibc reads them once, at start): one arena (the task thread and the worker's own
#: threads share one heap), and Dask's default ``MALLOC_TRIM_THRESHOLD_`` left unset. Any
#: explicit trim threshold switches glibc's sliding mmap threshold off, so every array over
#: 128 KiB is then mapped and unmapped afresh: about 65 000 page faults and 0.18 s of kernel
#: time per 10 s window of the paper's bench, more than the window's own computation. With
#: the sliding threshold the arrays are reused from the heap; the heap a task frees is given
#: back by the task itself (``malloc_trim``).
MALLOC_ENV: dict[str, str | None] = {"MALLOC_ARENA_MAX": "1", "MALLOC_TRIM_THRESHOLD_": None}
LOOPBACK = "127.0.0.1"


@contextlib.contextmanager
def dask_client(scheduler: str | None = None, workers: int | None = None,
                dashboard: int | None = None) -> Iterator[Any]:
    """A Dask client: of the cluster at ``scheduler``, or of a local cluster of ``workers``
    single-threaded processes on 127.0.0.1 (dashboard on 127.0.0.1:``dashboard`` if given,
    else off)."""
    from distributed import Client, LocalCluster
    if scheduler:
        if workers is not None or dashboard is not None:
            raise CampaignError("--workers and --dashboard are for the local cluster; an "
                                "existing cluster (--scheduler) has its own")
        try:
            client = Client(scheduler, timeout="15s")
        except (OSError, TimeoutError, ValueError) as exc:
            raise CampaignError(f"--scheduler {scheduler}: cannot connect ({exc}); check the "
                                "address, or leave --scheduler out for a local cluster") from None
        try:
            try:
                client.wait_for_workers(1, timeout=60)
            except (TimeoutError, OSError):
                raise CampaignError(f"--scheduler {scheduler}: no worker joined within 60 s; "
                                    "start workers with `dask worker " + scheduler + "`") from None
            yield client
        finally:
            client.close()
        return
    n = int(workers) if workers is not None else (os.cpu_count() or 1)
    if n < 1:
        raise CampaignError(f"--workers {workers}: give 1 or more")
    address = None if dashboard is None else f"{LOOPBACK}:{int(dashboard)}"
    if address is not None and importlib.util.find_spec("bokeh") is None:
        raise CampaignError("--dashboard: the Dask dashboard needs bokeh "
                            "(pip install 'bokeh>=3.1')")
    # without the dashboard the scheduler still serves /health and /metrics over HTTP: on a
    # free loopback port, so that several clusters on one machine do not compete for 8787
    sched = {} if address is not None else {"dashboard_address": f"{LOOPBACK}:0"}
    import dask

    with dask.config.set({f"distributed.nanny.pre-spawn-environ.{k}": v
                          for k, v in MALLOC_ENV.items()}):
        cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                               host=LOOPBACK, dashboard_address=address,
                               worker_dashboard_address=None, scheduler_kwargs=sched,
                               silence_logs=logging.ERROR, env=dict(THREAD_ENV))
    try:
        client = Client(cluster)
        try:
            yield client
        finally:
            client.close()
    finally:
        with _quiet_shutdown():
            cluster.close()


@contextlib.contextmanager
def _quiet_shutdown() -> Iterator[None]:
    """Workers' last heartbeats race the scheduler's shutdown and log closed-stream errors that
    mean nothing once the results are in: hold distributed's log back while the cluster stops."""
    log = logging.getLogger("distributed")
    level = log.level
    log.setLevel(logging.CRITICAL)
    try:
        yield
    finally:
        log.setLevel(level)

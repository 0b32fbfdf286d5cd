"""The work of one window, run on a Dask worker: read the window's slice of the recording and
diagnose it with the pipeline as ``orbitrig diagnose`` does
(:func:`orbitrig.host.pipeline.diagnose_any`: the orbit's indicators, and the accelerometers'
envelope diagnosis where the rig has them), the result flattened into one table row."""

from __future__ import annotations

import math
import time
from typing import Any

from orbitrig.fpga.errors import OrbitrigError
from orbitrig.host.options import DiagnosisOptions, OrbitOptions
from orbitrig.host.trend.flatten import flatten
from orbitrig.host.trend.source import WindowJob, read_window


def one_line(exc: BaseException) -> str:
    """An exception as one line (its first line, or its type)."""
    text = str(exc).strip()
    return text.splitlines()[0] if text else type(exc).__name__


def diagnose_window(job: WindowJob, table: Any, options: DiagnosisOptions,
                    orbit_options: OrbitOptions) -> dict[str, Any]:
    """One row of the trend: ``t_start_s``, ``t_end_s`` (run time, s), then ``orbitrig
    diagnose --json``'s keys flattened (:mod:`orbitrig.host.trend.flatten`), then the window's
    own columns: ``gap`` (it overlaps a gap in the edges: overflow, missing edges, a
    dropout), ``overflow``, ``segment``, ``window``, ``status`` (``ok`` or ``failed``),
    ``error``, the truth's defect size (emulated runs) and ``compute_s``. ``table``: a
    calibration table, or ``"none"`` (nominal edge angles)."""
    from orbitrig.host import pipeline

    t_cpu = time.perf_counter()
    row: dict[str, Any] = {"t_start_s": job.offset_s + job.t0, "t_end_s": job.offset_s + job.t1}
    extra: dict[str, Any] = {}
    status, error = "ok", ""
    try:
        arrays, extra = read_window(job)
        run = pipeline.diagnose_any(arrays, table, options, orbit_options)
        row.update(flatten(run.summary))
    except (OrbitrigError, ValueError, FloatingPointError, ZeroDivisionError) as exc:
        status, error = "failed", one_line(exc)
    ev = job.gap_summary.get("events", {})
    row.update({"gap": bool(job.gap_summary.get("count", 0)),
                "overflow": bool(ev.get("overflow", 0)),
                "segment": job.segment, "window": job.number, "status": status, "error": error})
    row.update(extra)
    row["compute_s"] = round(time.perf_counter() - t_cpu, 6)
    _release_freed_memory()
    for k, v in list(row.items()):
        if isinstance(v, float) and not math.isfinite(v):
            row[k] = None
    return row


def _release_freed_memory() -> None:
    """Give the heap freed by the window back to the system (glibc ``malloc_trim``), so a
    worker's resident memory stays that of one window over thousands of them."""
    global _TRIM
    if _TRIM is None:
        import ctypes
        import ctypes.util

        try:
            _TRIM = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6").malloc_trim
        except (OSError, AttributeError):
            _TRIM = False
    if _TRIM:
        _TRIM(0)


_TRIM: Any = None


def warm_up() -> str:
    """Import what a window needs on a worker (numba kernels from their cache), so the first
    window of each worker is not slower than the others; returns the worker's pid."""
    import os

    import orbitrig.analysis.diagnosis  # noqa: F401
    import orbitrig.calibration.procedure  # noqa: F401
    import orbitrig.host.pipeline  # noqa: F401
    return str(os.getpid())

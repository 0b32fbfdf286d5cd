"""One campaign item as a task: emulate (if it is a scenario), calibrate, diagnose, return one
flat result row. This is what a Dask worker runs; it takes and returns plain data so it can
travel to any worker, and it never raises for a failure of its item: the row then says
``status = "failed"`` with a one-line ``error``, and the other items carry on.

The steps are those of ``orbitrig acquire`` (resource ``sim:<scenario>``, fast pacing) and
``orbitrig diagnose`` (the same functions, the same options), so a campaign's results equal
what the commands give for the same recording and options.
"""

from __future__ import annotations

import json
import math
import os
import socket
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

from orbitrig.analysis.indicators import spectral_indicator
from orbitrig.fpga.errors import OrbitrigError
from orbitrig.host.errors import ManifestError

if TYPE_CHECKING:
    from orbitrig.host.options import DiagnosisOptions, OrbitOptions

#: harmonics of the fault order whose energies go in the table (Fig. 23–24 show 1..10)
TABLE_HARMONICS = tuple(range(1, 11))


def manifest_options(options: dict[str, Any]) -> tuple[DiagnosisOptions, OrbitOptions]:
    """The diagnosis and orbit options of a manifest's ``[diagnosis]`` values (the options of
    ``orbitrig diagnose`` by their key names; ``probe_notch``/``orbit_notch`` lists of
    ``LO:HI`` strings, ``fault_method`` "comb" or a harmonic number)."""
    from orbitrig.host.options import DiagnosisOptions, OrbitOptions

    return (DiagnosisOptions.from_mapping(options, names="keys"),
            OrbitOptions.from_mapping(options))


def check_diagnosis_options(options: dict[str, Any], where: str) -> None:
    """Fail early (on the client) on malformed ``[diagnosis]`` values."""
    try:
        manifest_options(options)
    except OrbitrigError as exc:
        raise ManifestError(f"{where}: [diagnosis]: {exc}") from None


def one_line(exc: BaseException) -> str:
    """An exception as one line: orbitrig's own errors as they are, others with their type."""
    text = str(exc).strip().splitlines()
    msg = text[0] if text else ""
    return msg if isinstance(exc, OrbitrigError) else f"{type(exc).__name__}: {msg}"


def _source_columns(prefix: str, src: Any, f0: float) -> dict[str, Any]:
    e = src.ellipse
    energies = spectral_indicator(src.spectrum, f0, TABLE_HARMONICS,
                                  energy_unit_m2=src.indicator.energy_unit_m2)
    out = {f"{prefix}_L_m": e.semi_major_axis_m, f"{prefix}_minor_m": e.semi_minor_axis_m,
           f"{prefix}_direction_deg": e.direction_deg,
           f"{prefix}_axis_deg": math.degrees(e.axis_rad) % 180.0,
           f"{prefix}_I": src.indicator.value,
           f"{prefix}_fault_order": src.fault.estimated}
    for k, sp, sm in energies.harmonics:
        out[f"{prefix}_E{k}_m2"] = (sp + sm) / 2
    return out


def _envelope_columns(summary: dict[str, Any]) -> dict[str, Any]:
    """The envelope diagnosis's columns: ``bearing_faults`` (``channel:fault`` joined by
    commas, empty when none), ``envelope_fault_called`` (1 or 0), ``envelope_snr_db`` (the
    strongest fault called, else the strongest evidence) and ``envelope_band_hz``."""
    env = summary.get("envelope") or []
    if not env:
        return {}
    faults = summary.get("bearing_faults") or []
    snr = max((f["snr_db"] for f in faults), default=max(
        (e["snr_db"] for ch in env for e in ch["evidence"]), default=float("nan")))
    return {"bearing_faults": ",".join(f"{f['channel']}:{f['fault']}" for f in faults),
            "envelope_fault_called": float(bool(faults)), "envelope_snr_db": snr,
            "envelope_band_hz": ";".join(f"{c['band_hz'][0]:.0f}-{c['band_hz'][1]:.0f}"
                                         for c in env)}


def _emulate(spec: dict, rec: Path) -> dict:
    from orbitrig.host.acquire import acquire
    from orbitrig.host.rio import open_session
    rec.parent.mkdir(parents=True, exist_ok=True)
    opts = dict(spec.get("resource_options") or {})
    # one thread per worker: the parallelism of a campaign is its workers
    opts.setdefault("threads", 1)
    with open_session(f"sim:{spec['scenario_file']}", pace=spec["pace"], **opts) as board:
        summary = acquire(board, rec, quiet=True, overwrite=True, handle_signals=False,
                          note=f"orbitrig campaign item {spec['id']}")
    s = summary.to_dict()
    if s.get("overflow_events") or s.get("dropped_events"):
        # a campaign result must come from a complete stream
        raise OrbitrigError(f"{rec}: the emulated acquisition lost data "
                            f"({s['overflow_events']} overflow events)")
    return s


def run_item(spec: dict, reference: dict | None = None) -> dict:
    """Run one item (``spec`` from :func:`orbitrig.host.campaign.item_spec`); ``reference`` is the
    result row of the item whose calibration table this one uses. Returns the result row."""
    t0 = time.perf_counter()
    row: dict[str, Any] = {"id": spec["id"], "key": spec["key"], "kind": spec["kind"],
                           "status": "failed", "error": "",
                           "worker": f"{socket.gethostname()}:{os.getpid()}",
                           "started_at": time.strftime("%Y-%m-%dT%H:%M:%S")}
    try:
        row.update(_run(spec, reference))
        row["status"] = "ok"
    except Exception as exc:  # noqa: BLE001 - one item's failure must not stop the campaign
        row["error"] = one_line(exc)
    row["wall_s"] = time.perf_counter() - t0
    return row


def _run(spec: dict, reference: dict | None) -> dict[str, Any]:
    from orbitrig.host import pipeline

    out: dict[str, Any] = {}
    rec = Path(spec["recording"])
    if spec["kind"] == "scenario":
        t = time.perf_counter()
        acq = _emulate(spec, rec)
        out["emulate_s"] = time.perf_counter() - t
        out["words"] = acq["words"]
    out["recording"] = str(rec)
    t = time.perf_counter()
    arrays = pipeline.read_recording(rec)
    d_options, o_options = manifest_options(spec["diagnosis"])
    cal = spec["calibration"]
    calibration: str | None = None
    if cal["mode"] == "none":
        calibration = "none"
    elif cal["mode"] == "table":
        calibration = cal["path"]
    elif cal["mode"] == "reference" and reference is not None:
        if reference.get("status") != "ok" or not reference.get("calibration_table"):
            raise OrbitrigError(f"calibration reference item '{reference.get('id')}' failed: "
                                f"{reference.get('error') or 'no table'}")
        calibration = reference["calibration_table"]
    elif cal["mode"] == "reference":
        # this item is the reference: calibrate on it and keep the table for the others
        table = pipeline.calibrate(arrays, pipeline.CalibrationOptions(method=None)).table
        path = Path(spec["table_file"])
        path.parent.mkdir(parents=True, exist_ok=True)
        table.save(path)
        out["calibration_table"] = str(path)
        calibration = str(path)
    run = pipeline.diagnose(arrays, calibration, d_options, o_options)
    d, summary = run.diagnosis, run.summary
    out["analyse_s"] = time.perf_counter() - t
    out.update(_envelope_columns(summary))
    f0 = d.fault_order_used
    out.update({
        "calibration": summary["calibration"], "duration_s": summary["duration_s"],
        "speed_rpm": summary["speed_rpm"], "n_revs": summary["n_revs"],
        "samples_per_rev": summary["samples_per_rev"],
        "condition_number": summary["condition_number"],
        "fault_order_theoretical": d.fault.theoretical,
        "fault_order_estimated": d.fault.estimated, "fault_detected": bool(d.fault.detected),
        "fault_peak_ratio": d.fault.peak_ratio, "fault_order_used": f0,
        "cage_order": d.cage_order, "n_elements": d.settings.n_elements,
        "harmonics_in_I": ",".join(str(k) for k in d.settings.indicator_harmonics),
        "energy_unit_m2": d.settings.energy_unit_m2,
    })
    out.update(_source_columns("angle", d.angle, f0))
    if d.probes is not None:
        out.update(_source_columns("probe", d.probes, f0))
    tr = summary.get("truth")
    if tr:
        out["truth_fault_order"] = tr.get("fault_order")
        out["truth_defect_angle_deg"] = tr.get("defect_angle_deg")
        out["truth_correlation"] = tr["angle_sensors"]["correlation"]
        out["truth_rms_error_rel"] = tr["angle_sensors"]["rms_error_rel"]
        out["truth_rms_m"] = tr["angle_sensors"]["truth_rms_m"]
        if "direction_error_deg" in tr:
            out["truth_direction_error_deg"] = tr["direction_error_deg"]
    out["notes"] = "; ".join(d.notes)
    if spec["kind"] == "scenario" and not spec.get("keep_recordings", True):
        rec.unlink(missing_ok=True)
        out["recording"] = ""
    return json.loads(json.dumps(out, default=float))


def warm_up() -> str:
    """Import what a task needs (numba kernels from their cache, the emulator through its
    entry point) so the first item of each worker is not slower than the others; returns the
    worker's host:pid."""
    import orbitrig.analysis.diagnosis  # noqa: F401
    import orbitrig.host.acquire  # noqa: F401
    import orbitrig.host.pipeline  # noqa: F401
    from orbitrig.host.rio import backends
    ep = backends().get("sim")
    try:
        if ep is not None:
            ep.load()
    except Exception:  # noqa: BLE001 - only a head start: an emulated item reports the cause
        pass
    return f"{socket.gethostname()}:{os.getpid()}"

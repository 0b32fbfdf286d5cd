"""The public functions of :mod:`orbitrig` that are not one of the pipeline's steps as they
stand: opening files and running a campaign from a manifest in one call."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from orbitrig.calibration.angle import SensorAngles
    from orbitrig.calibration.table import CalibrationTable
    from orbitrig.fpga.rig import Rig
    from orbitrig.host.pipeline import RecordingArrays
    from orbitrig.host.recording import Recording


def open_recording(path: str | Path) -> Recording:
    """Open an orbitrig recording (HDF5) for reading, also one still being written; use it as a
    context manager. ``rec.edges(name)``, ``rec.analog(name)`` and ``rec.events`` give its
    arrays (ticks, codes); ``rec.seconds(ticks)`` converts to seconds since arm."""
    from orbitrig.host.recording import Recording

    return Recording.open(path)


def load_rig(path: str | Path) -> Rig:
    """Read and check a rig file (TOML); a scenario file's rig part is read the same way."""
    from orbitrig.fpga.rig import Rig

    return Rig.from_toml(path)


def load_table(path: str | Path, rig: Rig | None = None,
               allow_serial_mismatch: bool = False) -> CalibrationTable:
    """Read and validate a calibration table (JSON); with ``rig``, also check that it belongs to
    that rig's encoder (serial, pole pairs, sensors, fingerprint)."""
    from orbitrig.calibration.table import load

    return load(path, rig=rig, allow_serial_mismatch=allow_serial_mismatch)


def save_table(table: CalibrationTable, path: str | Path) -> Path:
    """Write a calibration table (JSON) atomically; returns the path written."""
    return table.save(path)


def apply_table(recording: RecordingArrays | str | Path, table: CalibrationTable | None,
                allow_serial_mismatch: bool = False) -> Mapping[str, SensorAngles]:
    """Every sensor's calibrated angle samples (``.t`` in s, ``.angle`` in rad, unwrapped) of a
    recording; ``table`` None gives the nominal edge angles."""
    from orbitrig.calibration.procedure import angles_from_edges
    from orbitrig.host.pipeline import arrays_of

    arrays = arrays_of(recording)
    return angles_from_edges(arrays.rig, arrays.edges, arrays.start_tick, arrays.clock_hz,
                             table=table, gaps=arrays.gaps,
                             allow_mismatch=allow_serial_mismatch)


def run_campaign(manifest: str | Path, output: str | Path, *, scheduler: str | None = None,
                 workers: int | None = None, force: bool = False, report: bool = True
                 ) -> dict[str, Any]:
    """Run a campaign manifest (TOML) on Dask into the folder ``output`` and return its summary
    (what ``orbitrig campaign --json`` prints): items already done with the same content are
    taken from the store unless ``force``; ``scheduler``: a Dask scheduler address (default: a
    local cluster of ``workers`` processes)."""
    from orbitrig.host.campaign import finish, plan_campaign
    from orbitrig.host.campaign import run_campaign as run_plan

    plan = plan_campaign(manifest, output, force=force)
    run = run_plan(plan, scheduler=scheduler, workers=workers)
    return finish(plan, run, report=report)

"""The motion file ``orbitrig simulate`` writes (HDF5, ``format = "orbitrig-motion"``, version 1).

Datasets ``/t`` (s), ``/theta`` (rad), ``/x``, ``/y`` (m, encoder plane, sensors' frame),
``/omega`` (rad/s); with the node states also ``/nodes`` (n_t × n_dof, node dofs x y z θx θy θz
per node, m and rad, then the motor angle) and ``/contacts/<bearing>`` (n_t × rows × elements,
N). Root attributes: the scenario text and file, the model summary (JSON), fault and cage orders
(NaN when there is none), speed (rpm), units and the orbit reference.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from orbitrig.common import progress as progress_bar
from orbitrig.sim.physics.model import PhysicsModel
from orbitrig.sim.physics.simulation import simulate

FORMAT = "orbitrig-motion"
VERSION = 1

_SERIES = ("t", "theta", "x", "y", "omega")


def write_motion_file(path: Path, model: PhysicsModel, duration_s: float, *, scenario_text: str,
                      source: str, summary: dict[str, Any], nodes: bool = False,
                      progress: bool = False) -> dict[str, Any]:
    """Simulate ``model`` for ``duration_s`` (s) and write the motion file at ``path``.

    Without ``nodes`` the run is chunked through the motion source, so memory stays bounded on
    long runs; with it every node's state and the elements' loads are held for the whole run.
    Returns the number of samples and the motion's spreads: ``samples``, ``x_ptp_m``,
    ``y_ptp_m``, ``omega_ptp_rad_s`` and ``omega_mean_rad_s``. Raises OSError when the file
    cannot be written."""
    import h5py
    path.parent.mkdir(parents=True, exist_ok=True)
    with h5py.File(path, "w") as f:
        _attrs(f, model, scenario_text, source, summary)
        if nodes:
            m = simulate(model, duration_s, store_nodes=True, store_contacts=True,
                         progress=progress)
            for name in _SERIES:
                f.create_dataset(name, data=getattr(m, name))
            f.create_dataset("nodes", data=m.nodes)
            g = f.create_group("contacts")
            for name, arr in (m.contact_loads or {}).items():
                g.create_dataset(name, data=arr)
        else:
            _stream(f, model, duration_s, progress)
        return {"samples": f["t"].shape[0], **_stats(f)}


def _attrs(f: Any, model: PhysicsModel, scenario_text: str, source: str,
           summary: dict[str, Any]) -> None:
    f.attrs["format"] = FORMAT
    f.attrs["version"] = VERSION
    f.attrs["scenario"] = scenario_text
    f.attrs["source"] = source
    f.attrs["summary"] = json.dumps(summary)
    f.attrs["speed_rpm"] = model.speed_rad_s * 30 / math.pi
    f.attrs["fault_order"] = np.nan if model.fault_order is None else model.fault_order
    f.attrs["cage_order"] = np.nan if model.cage_order is None else model.cage_order
    f.attrs["units"] = "t s, theta rad, x m, y m, omega rad/s; nodes m and rad; contacts N"
    f.attrs["orbit_reference"] = model.params.orbit_reference


def _stream(f: Any, model: PhysicsModel, duration: float, progress: bool) -> None:
    """Chunked run through the motion source, appended to resizable datasets."""
    src = model.motion_source()
    dsets = {name: f.create_dataset(name, shape=(0,), maxshape=(None,), dtype="f8",
                                    chunks=(65536,)) for name in _SERIES}
    chunk = 0.25
    t = 0.0
    first = True
    with progress_bar("simulating", duration, "s", enabled=progress) as bar:
        while t < duration - 1e-12:
            t = min(duration, t + chunk)
            m = src.advance(t)
            sl = slice(0 if first else 1, None)       # chunks share their boundary sample
            first = False
            for name, ds in dsets.items():
                data = getattr(m, name)[sl]
                ds.resize(ds.shape[0] + data.size, axis=0)
                ds[-data.size:] = data
            bar.update(t)


def _stats(f: Any) -> dict[str, float]:
    x, y, om = f["x"][:], f["y"][:], f["omega"][:]
    return {"x_ptp_m": float(np.ptp(x)), "y_ptp_m": float(np.ptp(y)),
            "omega_ptp_rad_s": float(np.ptp(om)), "omega_mean_rad_s": float(om.mean())}

"""Signals from a MATLAB MAT file (v4–v7 through ``scipy.io.loadmat``; v7.3, an HDF5 file,
through h5py).

``--map NAME=VARIABLE`` maps a rig channel to a variable (``STRUCT.FIELD`` for a struct's field,
nested as deep as needed); without ``--map`` a rig channel takes the variable of its own name.

- An analog channel (``[[probe]]`` or ``[[accelerometer]]``) takes a numeric vector sampled at
  a constant rate: ``--fs HZ``, or ``--fs VARIABLE`` naming a scalar that holds the rate (Hz) or a
  time vector (s, uniformly spaced: its first value is the first sample's time). Its unit is
  ``--unit`` (``g``, ``m/s2``, ``m`` or ``V``; default ``V``, to which the rig channel's scale
  applies).
- A sensor (``[[sensor]]``) takes a vector of its line's levels sampled at the same rate (a
  level is high above half the vector's range); its edges are the level changes, at the sample
  where the new level is first seen (``--edges`` chooses which are kept).
- ``--tach VARIABLE``: a tachometer signal sampled at the same rate (a pulse is a rising
  crossing of the middle of its range, its time interpolated between the samples), or a vector
  of increasing pulse times (s); ``--tach-ppr`` pulses per revolution.
- ``--speed-rpm``: a nominal speed (rev/min); only nominal (the diagnosis searches around it).

Times become ticks of ``--clock-hz`` (default: the rig's ``[capture] clock_hz``). The file's
scalar numeric variables (such as a speed noted by hand) are kept as the recording's
``source_properties``. Nothing in the file is executed or unpickled: MATLAB objects and
function handles are skipped (``scipy.io.loadmat`` and h5py read data only).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from orbitrig.fpga.rig import Rig
from orbitrig.host.errors import ImportFormatError
from orbitrig.host.importing.base import AnalogTrack, EdgeTrack, ImportedData, ImportOptions

__all__ = ["load_variables", "read_source"]

#: how far the steps of a time vector may differ from their mean (relative)
TIME_STEP_TOLERANCE = 1e-3


def _is_hdf5(path: Path) -> bool:
    try:
        with open(path, "rb") as f:
            head = f.read(520)
    except OSError as exc:
        raise ImportFormatError(f"{path}: cannot read ({exc.strerror})") from None
    return head[512:520] == b"\x89HDF\r\n\x1a\n" or head[:8] == b"\x89HDF\r\n\x1a\n"


def _from_hdf5(path: Path) -> tuple[dict[str, Any], str]:
    import h5py

    def convert(obj: Any) -> Any:
        if isinstance(obj, h5py.Group):
            return {k: convert(obj[k]) for k in obj if not k.startswith("#")}
        cls = obj.attrs.get("MATLAB_class", b"")
        cls = cls.decode() if isinstance(cls, bytes) else str(cls)
        if obj.dtype.kind not in "biuf" and cls != "logical":
            return None                           # cell arrays, strings, objects: skipped
        a = np.asarray(obj[()])
        return a.T                                # MATLAB is column-major: h5py sees it transposed

    try:
        with h5py.File(path, "r") as f:
            out = {k: convert(f[k]) for k in f if not k.startswith("#")}
    except OSError as exc:
        raise ImportFormatError(f"{path}: not a readable MAT v7.3 (HDF5) file ({exc})") from None
    return out, "7.3"


def load_variables(path: Path) -> tuple[dict[str, Any], str]:
    """The file's variables (structs as dicts of their fields) and its MAT version."""
    if _is_hdf5(path):
        return _from_hdf5(path)
    import scipy.io as sio

    try:
        version = {0: "4", 1: "5", 2: "7.3"}.get(sio.matlab.matfile_version(str(path))[0], "5")
        data = sio.loadmat(str(path), simplify_cells=True)
    except (ValueError, TypeError, OSError, NotImplementedError) as exc:
        raise ImportFormatError(f"{path}: not a readable MAT file ({exc})") from None
    return {k: v for k, v in data.items() if not k.startswith("__")}, version


def _lookup(variables: dict[str, Any], name: str, path: Path, what: str) -> Any:
    obj: Any = variables
    parts = name.split(".")
    for i, part in enumerate(parts):
        if not isinstance(obj, dict) or part not in obj:
            where = ".".join(parts[:i]) or "the file"
            have = ", ".join(sorted(obj)) if isinstance(obj, dict) else "no fields"
            raise ImportFormatError(f"{path}: {what}: no variable '{name}' ({where} has: "
                                    f"{have[:300]})")
        obj = obj[part]
    return obj


def _vector(obj: Any, name: str, path: Path) -> np.ndarray:
    a = np.asarray(obj)
    if a.dtype == bool:
        a = a.astype(np.float64)
    if a.dtype.kind not in "iuf":
        raise ImportFormatError(f"{path}: variable '{name}' is not numeric ({a.dtype})")
    a = np.squeeze(a)
    if a.ndim != 1 or a.size < 2:
        raise ImportFormatError(f"{path}: variable '{name}' has shape {np.shape(obj)}: a "
                                "vector (N×1 or 1×N) is needed")
    v = a.astype(np.float64)
    if not np.all(np.isfinite(v)):
        raise ImportFormatError(f"{path}: variable '{name}' holds NaN or infinite values")
    return v


def _rate(variables: dict[str, Any], options: ImportOptions, path: Path) -> tuple[float, float]:
    """(sampling rate Hz, time of the first sample s)."""
    fs = options.fs
    if fs is None:
        raise ImportFormatError(f"{path}: the sampling rate is not in the file's signals: give "
                                "--fs HZ, or --fs VARIABLE naming the rate or a time vector")
    if isinstance(fs, (int, float)):
        return float(fs), 0.0
    obj = np.asarray(_lookup(variables, fs, path, "--fs"))
    if obj.size == 1:
        rate = float(obj.ravel()[0]) if obj.dtype.kind in "iuf" else math.nan
        if not (math.isfinite(rate) and rate > 0):
            raise ImportFormatError(f"{path}: --fs {fs}: the variable holds {obj.ravel()[0]!r}, "
                                    "not a positive rate in Hz")
        return rate, 0.0
    t = _vector(obj, fs, path)
    d = np.diff(t)
    step = float(d.mean())
    if not step > 0 or np.max(np.abs(d - step)) > TIME_STEP_TOLERANCE * step:
        raise ImportFormatError(f"{path}: --fs {fs}: the time vector is not uniformly spaced "
                                "(steps differ by more than 0.1 %)")
    return 1.0 / step, float(t[0])


def _levels_to_edges(v: np.ndarray, rate: float, t0: float, clock_hz: float, mode: str
                     ) -> EdgeTrack:
    lo, hi = float(v.min()), float(v.max())
    level = (v > 0.5 * (lo + hi)).astype(np.uint8)
    ch = np.flatnonzero(np.diff(level)) + 1
    new = level[ch]
    keep = {"rising": new == 1, "falling": new == 0, "both": np.ones(ch.size, bool)}[mode]
    t = t0 + ch[keep] / rate
    return EdgeTrack(np.rint(t * clock_hz).astype(np.int64), new[keep].astype(np.uint8))


def _tach_pulses(v: np.ndarray, rate: float, t0: float, name: str, path: Path) -> np.ndarray:
    if np.all(np.diff(v) > 0):
        return v                                 # already pulse times (s): a signal is never
    #                                              increasing from its first sample to its last
    lo, hi = float(v.min()), float(v.max())
    if not hi > lo:
        raise ImportFormatError(f"{path}: --tach {name}: the signal is constant: no pulses")
    mid = 0.5 * (lo + hi)
    i = np.flatnonzero((v[:-1] <= mid) & (v[1:] > mid))
    if i.size < 3:
        raise ImportFormatError(f"{path}: --tach {name}: {i.size} pulses found; a tachometer "
                                "signal has one per revolution or more")
    frac = (mid - v[i]) / (v[i + 1] - v[i])
    return t0 + (i + frac) / rate


def read_source(path: Path, rig: Rig, options: ImportOptions) -> ImportedData:
    """Read ``path``'s variables for the rig's channels (see the module docstring)."""
    variables, version = load_variables(path)
    clock = float(options.clock_hz or rig.capture.clock_hz)
    unit = options.unit or "V"
    attrs: dict[str, Any] = {"mat_version": version}
    for k, v in variables.items():
        a = np.asarray(v) if not isinstance(v, dict) else None
        if a is not None and a.size == 1 and a.dtype.kind in "iuf":
            attrs[k] = a.ravel()[0].item()
    mapping = dict(options.mapping)
    analog_names = [n for n, _ in rig.analog_channels]
    sensor_names = [s.name for s in rig.sensors]
    known = set(analog_names) | set(sensor_names)
    for name in mapping:
        if name not in known:
            raise ImportFormatError(f"{path}: --map {name}=…: the rig file has no sensor, probe "
                                    f"or accelerometer '{name}' (has: "
                                    f"{', '.join(sorted(known)) or 'none'})")
    chosen = {n: mapping.get(n, n) for n in [*sensor_names, *analog_names]
              if n in mapping or n in variables}
    if not chosen:
        raise ImportFormatError(f"{path}: no variable is named after a rig channel and no --map "
                                f"was given: map them with --map NAME=VARIABLE (the file has: "
                                f"{', '.join(sorted(variables))[:300]})")
    need_rate = bool(chosen) or options.tach is not None
    rate, t0 = _rate(variables, options, path) if need_rate else (math.nan, 0.0)
    data = ImportedData(clock_hz=clock, attrs=attrs)
    notes = [f"MAT v{version}; {rate:g} Hz sampling" + (f" (from --fs {options.fs})"
                                                        if isinstance(options.fs, str) else "")]
    n_samples = None
    for name, var in chosen.items():
        v = _vector(_lookup(variables, var, path, f"channel '{name}'"), var, path)
        if n_samples is not None and v.size != n_samples:
            notes.append(f"'{var}' has {v.size} samples, the first signal {n_samples}")
        n_samples = v.size if n_samples is None else n_samples
        if name in sensor_names:
            data.edges[name] = _levels_to_edges(v, rate, t0, clock, options.edge_mode(rig))
        else:
            data.analog[name] = AnalogTrack(values=v, rate_hz=rate, unit=unit, t0_s=t0)
        notes.append(f"{name} ← {var} ({v.size} samples, {v.size / rate:.3f} s)")
    if options.tach is not None:
        tv = _vector(_lookup(variables, options.tach, path, "--tach"), options.tach, path)
        data.tach_t = _tach_pulses(tv, rate, t0, options.tach, path)
        data.tach_ppr = options.tach_ppr
        notes.append(f"tach ← {options.tach}: {data.tach_t.size} pulses, {options.tach_ppr} per "
                     "revolution")
    if options.speed_rpm is not None:
        data.nominal_speed_rpm = float(options.speed_rpm)
    data.notes = notes
    return data

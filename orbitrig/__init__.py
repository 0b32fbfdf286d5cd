"""orbitrig: acquisition, calibration and orbit analysis for angle-sensor bearing rigs.

The curated Python API of the toolkit; the ``orbitrig`` command line is a thin layer over it.
A session in a notebook::

    import orbitrig

    rec = orbitrig.read_recording("run.h5")          # edges, probe samples, truth, notes
    cal = orbitrig.calibrate(rec)                    # encoder signature → calibration table
    cal.table.save("cal.json")
    orbit = orbitrig.orbit(rec, "cal.json")          # θ0(t), X(t), Y(t) in s, rad, m
    run = orbitrig.diagnose(rec, "cal.json")         # fault order, L, I, … (run.summary)

Units are SI (s, rad, m); raw edge times are integer ticks of the capture clock. Names are
loaded on first use, so ``import orbitrig`` stays quick. The packages behind the API are
``orbitrig.fpga`` (capture core: spec, model, word codec, rig file), ``orbitrig.sim``
(physics and the emulated board), ``orbitrig.calibration``, ``orbitrig.analysis`` and
``orbitrig.host`` (boards, recordings, devices, campaigns, the CLI).
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from orbitrig._api import (apply_table, load_rig, load_table, open_recording, run_campaign,
                               save_table)
    from orbitrig.analysis.diagnosis import Diagnosis
    from orbitrig.analysis.orbit import Orbit
    from orbitrig.calibration.table import CalibrationTable
    from orbitrig.fpga.board import EmulatedBoard, FpgaSession
    from orbitrig.fpga.errors import OrbitrigError
    from orbitrig.fpga.rig import Rig
    from orbitrig.fpga.words import Edges, Samples
    from orbitrig.host.acquire import AcquisitionSummary, acquire, record
    from orbitrig.host.options import CalibrationOptions, DiagnosisOptions, OrbitOptions
    from orbitrig.host.pipeline import (CalibrationRun, DiagnosisRun, RecordingArrays, calibrate,
                                        diagnose, orbit, read_recording)
    from orbitrig.host.recording import Recording
    from orbitrig.host.rio import BoardSession, open_session

#: public name → the module that defines it
_WHERE = {
    "open_recording": "orbitrig._api", "load_table": "orbitrig._api",
    "save_table": "orbitrig._api", "apply_table": "orbitrig._api", "load_rig": "orbitrig._api",
    "run_campaign": "orbitrig._api",
    "read_recording": "orbitrig.host.pipeline", "calibrate": "orbitrig.host.pipeline",
    "orbit": "orbitrig.host.pipeline", "diagnose": "orbitrig.host.pipeline",
    "RecordingArrays": "orbitrig.host.pipeline", "CalibrationRun": "orbitrig.host.pipeline",
    "DiagnosisRun": "orbitrig.host.pipeline", "CalibrationOptions": "orbitrig.host.options",
    "OrbitOptions": "orbitrig.host.options", "DiagnosisOptions": "orbitrig.host.options",
    "open_session": "orbitrig.host.rio", "BoardSession": "orbitrig.host.rio",
    "acquire": "orbitrig.host.acquire", "record": "orbitrig.host.acquire",
    "AcquisitionSummary": "orbitrig.host.acquire",
    "Recording": "orbitrig.host.recording",
    "CalibrationTable": "orbitrig.calibration.table",
    "Orbit": "orbitrig.analysis.orbit", "Diagnosis": "orbitrig.analysis.diagnosis",
    "FpgaSession": "orbitrig.fpga.board", "EmulatedBoard": "orbitrig.fpga.board",
    "Rig": "orbitrig.fpga.rig", "Edges": "orbitrig.fpga.words", "Samples": "orbitrig.fpga.words",
    "OrbitrigError": "orbitrig.fpga.errors",
}

__all__ = ["AcquisitionSummary", "BoardSession", "CalibrationOptions", "CalibrationRun",
           "CalibrationTable", "Diagnosis", "DiagnosisOptions", "DiagnosisRun", "Edges",
           "EmulatedBoard", "FpgaSession", "Orbit",
           "OrbitOptions", "OrbitrigError", "Recording", "RecordingArrays", "Rig", "Samples",
           "__version__", "acquire", "apply_table", "calibrate", "diagnose", "load_rig",
           "load_table", "open_recording", "open_session", "orbit", "read_recording", "record",
           "run_campaign", "save_table"]

__version__: str


def __getattr__(name: str) -> Any:
    if name == "__version__":
        from orbitrig.common import version

        return version()
    where = _WHERE.get(name)
    if where is None:
        raise AttributeError(f"module 'orbitrig' has no attribute {name!r}")
    value = getattr(importlib.import_module(where), name)
    globals()[name] = value        # later look-ups skip this function
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))

"""The calibration routine (``orbitrig calibrate --auto``): at each calibration speed, ramp the
drive there and let it settle, acquire until the running uncertainty reaches the target (or a
maximum duration), verify on a second, independent acquisition, then write and store the table.

Acquisition at one speed is a series of recordings (``<out>.<rpm>rpm.<i>.h5`` beside the
table), each calibrated on its own; the running estimate is their inverse-variance mean
(:func:`orbitrig.calibration.table.combine`), whose uncertainty falls as 1/√revolutions, so the
next recording is sized to reach the target from what the last one showed. The verification is
one more recording of the same length, calibrated alone and compared with the running table
(:func:`orbitrig.host.calibration_store.compare`): a change beyond the combined uncertainty, or
a sensor whose measured angle moved, refuses the calibration (:class:`CalibrationRefused`).
The drive is reached only through the acquisition's :class:`orbitrig.host.drive_telemetry.
DriveHook` (ramp, settling, telemetry in ``/drive``); Ctrl-C ends the recording in progress (the
acquisition keeps what it recorded), stops the drive and keeps every recording on disk.
"""

from __future__ import annotations

import math
import signal
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from orbitrig.host.errors import CalibrationRefused, UsageError

#: seconds between the live figures while recording
TICK_S = 0.5
#: the first recording at a speed (revolutions): enough for a first uncertainty
FIRST_REVOLUTIONS = 30
#: a later recording is sized for the target with this margin
SIZE_MARGIN = 1.2
#: the shortest recording (s) and, at a speed, (revolutions)
MIN_RECORDING_S = 1.0
MIN_REVOLUTIONS = 10


@dataclass
class SpeedResult:
    """What the routine did at one speed."""

    speed_rpm: float
    recordings: list[str] = field(default_factory=list)
    revolutions: int = 0
    uncertainty_rms_rad: dict[str, float] = field(default_factory=dict)
    crlb_rms_rad: dict[str, float | None] = field(default_factory=dict)
    target_met: bool = False
    verification: dict[str, Any] = field(default_factory=dict)
    table: str = ""


@dataclass
class RoutineResult:
    """The routine's outcome: per speed, the table written, where it was stored, the
    comparison with the ring's previous table in the store."""

    output: str
    speeds: list[SpeedResult]
    stored: str = ""
    previous: dict[str, Any] | None = None
    interrupted: bool = False

    def to_dict(self) -> dict[str, Any]:
        """Plain form for JSON output."""
        return {"output": self.output, "stored": self.stored, "previous": self.previous,
                "interrupted": self.interrupted,
                "speeds": [dict(s.__dict__) for s in self.speeds]}


Progress = Callable[[dict[str, Any]], None]


class Routine:
    """One run of the calibration routine (see the module docstring).

    ``resource``: the board (``sim:SCENARIO`` for the emulator); ``rig`` the rig file's
    :class:`orbitrig.fpga.rig.Rig` (None: the emulator's); ``verify_resource``: the board of the
    verification recordings (default ``resource``); ``resource_options``: options of the board
    (the emulator's ``pace``); ``progress`` receives a dict after every step."""

    def __init__(self, resource: str, output: str | Path, speeds_rpm: Sequence[float],
                 target_rad: float, *, rig: Any = None, max_duration_s: float = 120.0,
                 verify_resource: str | None = None, resource_options: dict | None = None,
                 store: str | Path | None = None, rig_name: str = "",
                 progress: Progress | None = None, settle_s: float = 2.0,
                 tolerance_rpm: float = 2.0, settle_timeout_s: float = 120.0,
                 overwrite: bool = False) -> None:
        if not speeds_rpm or any(not s > 0 for s in speeds_rpm):
            raise UsageError("--speeds: give one or more positive speeds in rpm (e.g. 300,600)")
        if not target_rad > 0:
            raise UsageError("--target-urad must be > 0")
        if not max_duration_s > MIN_RECORDING_S:
            raise UsageError(f"--max-duration must be > {MIN_RECORDING_S} s")
        self.resource = resource
        self.verify_resource = verify_resource or resource
        self.output = Path(output)
        self.speeds = [float(s) for s in speeds_rpm]
        self.target = float(target_rad)
        self.rig = rig
        self.max_duration = float(max_duration_s)
        self.options = dict(resource_options or {})
        self.store = store
        self.rig_name = rig_name
        self.progress = progress or (lambda _: None)
        self.settle_s, self.tolerance_rpm = settle_s, tolerance_rpm
        self.settle_timeout_s = settle_timeout_s
        self.overwrite = overwrite
        self.stop = threading.Event()
        self._runs = 0

    # -- one recording -------------------------------------------------------------------------
    def _record(self, resource: str, path: Path, speed_rpm: float, seconds: float) -> Any:
        from orbitrig.host.acquire import record
        from orbitrig.host.drive_can import RAD_S_PER_RPM
        from orbitrig.host.drive_telemetry import DriveHook

        options = dict(self.options)
        if resource.startswith("sim:"):
            # the emulated shaft turns at the speed the drive was set to; every recording is
            # an independent run (its own seed)
            options.update(speed_rpm=speed_rpm, seed=1000 + self._runs, duration_s=seconds)
        self._runs += 1
        hook = DriveHook(speed_rad_s=speed_rpm * RAD_S_PER_RPM,
                         tolerance_rad_s=self.tolerance_rpm * RAD_S_PER_RPM,
                         settle_s=self.settle_s, settle_timeout_s=self.settle_timeout_s)
        done = threading.Event()

        def ticks() -> None:
            # live figures while recording: the drive's measured speed and the time so far
            t0 = time.monotonic()
            while not done.wait(TICK_S):
                d = hook.drive
                speed = None
                if d is not None and hook.settled is not None:
                    try:
                        speed = d.status().speed_rpm
                    except Exception:   # noqa: BLE001 - a figure for the display only
                        speed = None
                self.progress({"event": "tick", "speed_rpm": speed_rpm,
                               "drive_rpm": speed, "settled": hook.settled is not None,
                               "elapsed_s": time.monotonic() - t0, "seconds": seconds})

        ticker = threading.Thread(target=ticks, name="calibration-progress", daemon=True)
        ticker.start()
        try:
            return record(resource, path, rig=self.rig, hooks=[hook], resource_options=options,
                          duration_s=seconds, quiet=True, overwrite=self.overwrite,
                          stop_event=self.stop, handle_signals=False,
                          note=f"calibration routine, {speed_rpm:g} rpm")
        finally:
            done.set()
            ticker.join()

    def _calibrate(self, path: Path) -> Any:
        from orbitrig.host import pipeline

        return pipeline.calibrate(path).table

    # -- the routine ---------------------------------------------------------------------------
    def run(self) -> RoutineResult:
        """Every speed in turn, then the output table and the store (see the module docstring).
        Raises :class:`CalibrationRefused` when a verification fails (nothing written)."""
        from orbitrig.calibration.table import combine

        previous_handler = None
        if threading.current_thread() is threading.main_thread():
            previous_handler = signal.signal(signal.SIGINT, self._interrupt)
        results: list[SpeedResult] = []
        tables = []
        try:
            for rpm in self.speeds:
                res, table = self._one_speed(rpm)
                results.append(res)
                if table is None:
                    break
                tables.append(table)
        finally:
            if previous_handler is not None:
                signal.signal(signal.SIGINT, previous_handler)
            self._stop_drive()
        out = RoutineResult(str(self.output), results, interrupted=self.stop.is_set())
        if self.stop.is_set() or len(tables) < len(self.speeds):
            return out
        final = combine(tables, source_file=", ".join(r.table for r in results))
        final.save(self.output)
        if self.store is not None:
            from orbitrig.host import calibration_store as cs

            prev = cs.latest(self.store, final.encoder_serial)
            if prev is not None:
                out.previous = cs.compare(prev, self.output).to_dict()
            out.stored = str(cs.store_table(
                self.store, final, rig=self.rig_name, speeds_rpm=self.speeds,
                verification={f"{r.speed_rpm:g}": r.verification for r in results}))
        return out

    def _interrupt(self, signum: int, frame: Any) -> None:
        self.stop.set()

    def _stop_drive(self) -> None:
        """Bring the drive to rest (it is left running between speeds, never after the
        routine); on the emulator's virtual bus there is nothing left to stop."""
        rig = self.rig
        cfg = getattr(rig, "drive", None) if rig is not None else None
        if cfg is None or self.resource.startswith("sim:") or cfg.can_interface == "virtual":
            # the simulated drive lives in each recording's hook and stops with it
            return
        from orbitrig.host.drive_can import Drive

        try:
            with Drive.from_rig(cfg).open() as d:
                d.stop(wait=True, timeout_s=30.0)
        except Exception as exc:   # noqa: BLE001 - reported, the recordings are kept anyway
            self.progress({"event": "warning", "text": f"could not stop the drive: {exc}"})

    def _one_speed(self, rpm: float) -> tuple[SpeedResult, Any]:
        from orbitrig.calibration.table import CalibrationTable, combine
        from orbitrig.host.calibration_store import compare

        res = SpeedResult(rpm)
        rev_s = 60.0 / rpm
        parts: list[CalibrationTable] = []
        total = 0.0
        seconds = max(MIN_RECORDING_S, FIRST_REVOLUTIONS * rev_s)
        running = None
        while not self.stop.is_set():
            seconds = min(seconds, self.max_duration - total)
            if seconds < MIN_RECORDING_S:
                break
            path = self.output.with_name(
                f"{self.output.stem}.{rpm:g}rpm.{len(parts) + 1}.h5")
            self.progress({"event": "acquire", "speed_rpm": rpm, "seconds": seconds,
                           "file": str(path)})
            summary = self._record(self.resource, path, rpm, seconds)
            res.recordings.append(str(path))
            if self.stop.is_set() and getattr(summary, "duration_s", seconds) < 2 * rev_s * 3:
                break
            parts.append(self._calibrate(path))
            total += seconds
            running = combine(parts)
            res.revolutions = running.revolutions
            res.uncertainty_rms_rad = {n: s.uncertainty_rms_rad for n, s in running.sensors.items()}
            res.crlb_rms_rad = {n: s.crlb_rms_rad for n, s in running.sensors.items()}
            worst = max(res.uncertainty_rms_rad.values())
            self.progress({"event": "estimate", "speed_rpm": rpm, "revolutions": res.revolutions,
                           "uncertainty_rms_rad": worst, "target_rad": self.target,
                           "seconds": total, "speed_measured_rpm": list(running.speed_rpm)})
            if worst <= self.target:
                res.target_met = True
                break
            # the uncertainty falls as 1/√revolutions: the revolutions still missing
            need = res.revolutions * ((worst / self.target) ** 2 - 1.0) * SIZE_MARGIN
            seconds = max(MIN_RECORDING_S, MIN_REVOLUTIONS * rev_s, need * rev_s)
        if running is None or self.stop.is_set():
            return res, None
        # the verification: an independent recording as long as the running table's
        vpath = self.output.with_name(f"{self.output.stem}.{rpm:g}rpm.verify.h5")
        vsec = max(MIN_RECORDING_S, min(total, self.max_duration))
        self.progress({"event": "verify", "speed_rpm": rpm, "seconds": vsec, "file": str(vpath)})
        self._record(self.verify_resource, vpath, rpm, vsec)
        res.recordings.append(str(vpath))
        if self.stop.is_set():
            return res, None
        check = compare(running, self._calibrate(vpath))
        res.verification = {"passed": not check.flagged, **check.to_dict()}
        table_path = self.output.with_name(f"{self.output.stem}.{rpm:g}rpm.json")
        self.progress({"event": "verified", "speed_rpm": rpm, "passed": not check.flagged,
                       "comparison": check.to_dict()})
        if check.flagged:
            why = "; ".join(f"sensor '{n}': {check.sensors[n].reason}" for n in check.flagged)
            raise CalibrationRefused(
                f"{vpath}: the verification at {rpm:g} rpm disagrees with the calibration "
                f"({why}); nothing was written: check the sensors' mounting and the ring, then "
                "run the routine again (the recordings are kept)")
        running.save(table_path)
        res.table = table_path.name
        return res, running


def revolutions_for(target_rad: float, bound_rad: float, revolutions: float) -> float:
    """Revolutions a recording needs for the bound ``target_rad`` when ``revolutions`` gave
    ``bound_rad`` (the bound falls as 1/√revolutions)."""
    if not (target_rad > 0 and bound_rad > 0 and revolutions > 0):
        raise UsageError("the target, the bound and the revolutions must be > 0")
    return float(revolutions * (bound_rad / target_rad) ** 2)


def seconds_for(revolutions: float, speed_rpm: float) -> float:
    """Seconds of recording for ``revolutions`` at ``speed_rpm``."""
    return float(math.ceil(revolutions) * 60.0 / speed_rpm)

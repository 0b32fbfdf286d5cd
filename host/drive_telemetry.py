"""The rig drive's telemetry in a recording: :class:`TelemetryRecorder` collects
:data:`TELEMETRY_DTYPE` rows from a :class:`~orbitrig.host.drive_can.Drive` in a thread and hands
batches to a callback; :class:`DriveHook` is the acquisition hook that ramps the drive before
arm and writes those rows to ``/drive`` (with the drive's state packed by :func:`status_word`).
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from orbitrig.host.drive_can import (RAD_S_PER_RPM, SIMULATED_DRIVE_TIMEOUT_S, Drive, DriveSample,
                                     rpm)
from orbitrig.host.drive_select import drive_from_rig, start_simulated
from orbitrig.host.errors import DriveError, DriveHeartbeatLost, DriveTimeout

#: One telemetry row per Feedback frame (CiA 402: per TPDO1), with the latest Status (TPDO2)
#: merged in (the drive sends a cycle's Status just before its Feedback). ``time_s`` is the
#: frame's timestamp on the host's clock (UNIX s; see :mod:`orbitrig.host.drive_can`);
#: ``state`` is the DBC's State code (CiA 402 states mapped onto it), ``fault_code`` the DBC's
#: FaultCode or the CiA 402 error code 0x603F.
TELEMETRY_DTYPE = np.dtype([
    ("time_s", "<f8"), ("speed_rad_s", "<f8"), ("setpoint_rad_s", "<f8"), ("torque_nm", "<f8"),
    ("state", "u1"), ("fault_code", "<u2"), ("setpoint_reached", "u1")])


class TelemetryRecorder:
    """Collects a drive's telemetry rows (:data:`TELEMETRY_DTYPE`) and hands them in batches to
    ``sink(rows)`` from its own thread every ``flush_s`` seconds, and once more on :meth:`stop`.
    Without a sink the rows are kept (:meth:`array`). An exception in the sink stops the
    recorder; :meth:`stop` re-raises it.

    The rows cover the recorder's whole life: every sample the drive published from :meth:`start`
    on, up to and including the first one stamped at or after the call to :meth:`stop` (which
    waits up to ``cover_s`` for it, e.g. while this process catches up on queued frames)."""

    def __init__(self, drive: Drive, sink: Callable[[np.ndarray], None] | None = None,
                 flush_s: float = 0.2, cover_s: float = 1.0) -> None:
        if flush_s <= 0:
            raise ValueError("flush_s must be > 0")
        self.drive = drive
        self.sink = sink
        self.flush_s = flush_s
        self.cover_s = cover_s
        self._rows: list[tuple] = []
        self._kept: list[np.ndarray] = []
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._unsubscribe: Callable[[], None] | None = None
        self.error: BaseException | None = None
        self.count = 0

    def _on_sample(self, s: DriveSample) -> None:
        with self._lock:
            self._rows.append((s.time_s, s.speed_rad_s, s.setpoint_rad_s, s.torque_nm,
                               s.state_code, s.fault_code, int(s.setpoint_reached)))

    def start(self) -> TelemetryRecorder:
        """Subscribe to the drive and start the flushing thread."""
        self._unsubscribe = self.drive.subscribe(self._on_sample)
        self._thread = threading.Thread(target=self._run, name="drive-telemetry", daemon=True)
        self._thread.start()
        return self

    def _run(self) -> None:
        while not self._stop.wait(self.flush_s):
            if not self.flush():
                return

    def flush(self) -> bool:
        """Hand the rows collected so far to the sink; False if the sink failed."""
        with self._lock:
            rows, self._rows = self._rows, []
        if not rows:
            return self.error is None
        arr = np.array(rows, dtype=TELEMETRY_DTYPE)
        self.count += len(arr)
        if self.sink is None:
            self._kept.append(arr)
            return True
        try:
            self.sink(arr)
        except BaseException as exc:   # noqa: BLE001 - reported by stop()
            self.error = exc
            if self._unsubscribe:
                self._unsubscribe()
            return False
        return True

    def stop(self) -> None:
        """Wait for the rows up to now (see the class docstring), unsubscribe, flush the rest
        and stop the thread; re-raises a sink failure."""
        t_end = time.time()
        if self._unsubscribe and self.error is None and self.cover_s > 0 \
                and not isinstance(self.drive.error, DriveHeartbeatLost):
            try:
                self.drive.wait_for(lambda s: s.time_s >= t_end, timeout_s=self.cover_s,
                                    what="telemetry up to the end of the recording",
                                    allow_error=True)
            except DriveTimeout:
                pass            # a drive gone silent: the rows end where its telemetry ended
        if self._unsubscribe:
            self._unsubscribe()
            self._unsubscribe = None
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
            self._thread = None
        if self.error is None:
            self.flush()
        if self.error is not None:
            raise self.error

    def array(self) -> np.ndarray:
        """Rows kept so far (without a sink)."""
        with self._lock:
            parts = self._kept + ([np.array(self._rows, dtype=TELEMETRY_DTYPE)]
                                  if self._rows else [])
        return np.concatenate(parts) if parts else np.zeros(0, TELEMETRY_DTYPE)

    def __enter__(self) -> TelemetryRecorder:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()



# -- the recording's /drive status word ----------------------------------------------------------

def status_word(state: Any, setpoint_reached: Any, fault_code: Any) -> np.ndarray:
    """The uint32 ``status`` of ``/drive`` rows (scalars or arrays): bits 0–3 the DBC State,
    bit 4 SetpointReached, bit 5 fault active (fault_code ≠ 0), bits 16–31 the DBC FaultCode."""
    st = np.asarray(state, np.uint32) & 0xF
    ok = (np.asarray(setpoint_reached) != 0).astype(np.uint32)
    fc = np.asarray(fault_code, np.uint32) & 0xFFFF
    return st | (ok << 4) | ((fc != 0).astype(np.uint32) << 5) | (fc << 16)


def decode_status_word(word: int) -> dict[str, int]:
    """Inverse of :func:`status_word`."""
    w = int(word)
    return {"state": w & 0xF, "setpoint_reached": (w >> 4) & 1, "fault_active": (w >> 5) & 1,
            "fault_code": (w >> 16) & 0xFFFF}


class DriveHook:
    """Acquisition hook (``orbitrig.host.acquire.AcquisitionHook`` protocol): records the rig
    drive's telemetry in ``/drive`` and, with ``speed_rad_s``, ramps to that speed and waits
    until it has settled before the core is armed.

    ``config`` is a rig file's ``[drive]`` (default: the recording's rig's); its ``protocol``
    picks the drive class (:func:`orbitrig.host.drive_select.drive_from_rig`) and the simulated
    drive. ``simulate`` (None:
    when the interface is ``virtual``, a bus that only this process can reach) starts the
    simulated drive on that bus first; the heartbeat and online timeouts are then
    :data:`SIMULATED_DRIVE_TIMEOUT_S` unless ``heartbeat_timeout_s`` says otherwise. A drive
    fault or heartbeat loss during the recording does not stop it (the drive's own stop request
    is sent by :class:`Drive`); it is written as a mark in ``/events`` and a warning."""

    def __init__(self, config: Any = None, *, speed_rad_s: float | None = None,
                 accel_rad_s2: float | None = None, tolerance_rad_s: float = rpm(2.0),
                 settle_s: float = 2.0, settle_timeout_s: float = 120.0,
                 simulate: bool | None = None, simulator_options: dict | None = None,
                 heartbeat_timeout_s: float | None = None, flush_s: float = 0.2) -> None:
        self.config = config
        self.speed_rad_s = speed_rad_s
        self.accel_rad_s2 = accel_rad_s2
        self.tolerance_rad_s = tolerance_rad_s
        self.settle_s = settle_s
        self.settle_timeout_s = settle_timeout_s
        self.simulate = simulate
        self.simulator_options = dict(simulator_options or {})
        self.heartbeat_timeout_s = heartbeat_timeout_s
        self.flush_s = flush_s
        self.drive: Drive | None = None
        self.sim: Any = None
        self.recorder: TelemetryRecorder | None = None
        self.errors: list[tuple[float, str]] = []
        self.settled: DriveSample | None = None

    def on_start(self, writer: Any, board: Any) -> None:
        """Open the drive, ramp and settle if asked, start recording telemetry."""
        cfg = self.config if self.config is not None else getattr(writer.rig, "drive", None)
        if cfg is None:
            if self.speed_rad_s is not None:
                raise DriveError(f"{getattr(writer.rig, 'source', 'rig')}: a speed was asked but"
                                 " the rig file has no [drive] section")
            return
        simulate = self.simulate if self.simulate is not None else cfg.can_interface == "virtual"
        try:
            if simulate:
                opts = dict(self.simulator_options)
                if cfg.protocol == "cia402":      # the simulated node works in the rig's units
                    opts.setdefault("velocity_unit_rpm", cfg.velocity_unit_rpm)
                self.sim = start_simulated(cfg.protocol, cfg.can_interface, cfg.can_channel,
                                           cfg.node_id, **opts)
            hb_timeout = self.heartbeat_timeout_s or \
                (SIMULATED_DRIVE_TIMEOUT_S if simulate else None)
            self.drive = drive_from_rig(cfg, heartbeat_timeout_s=hb_timeout, online_timeout_s=(
                SIMULATED_DRIVE_TIMEOUT_S if simulate else 1.0)).open()
            self.drive.on_error(lambda e: self.errors.append((time.time(), str(e))))
            if self.speed_rad_s is not None:
                self.drive.set_speed(self.speed_rad_s, self.accel_rad_s2)
                self.settled = self.drive.wait_settled(
                    self.speed_rad_s, tolerance_rad_s=self.tolerance_rad_s,
                    settle_s=self.settle_s, timeout_s=self.settle_timeout_s)
                writer.mark(f"drive settled at {self.settled.speed_rpm:.2f} rpm "
                            f"(asked {self.speed_rad_s / RAD_S_PER_RPM:.2f} rpm)")

            def sink(rows: np.ndarray) -> None:
                now_t, now_wall = writer.seconds_since_start(), time.time()
                writer.append_drive(now_t - (now_wall - rows["time_s"]), rows["setpoint_rad_s"],
                                    rows["speed_rad_s"], rows["torque_nm"],
                                    status_word(rows["state"], rows["setpoint_reached"],
                                                rows["fault_code"]),
                                    wall_time=rows["time_s"])
            self.recorder = TelemetryRecorder(self.drive, sink, self.flush_s).start()
        except BaseException:
            self._close()
            raise

    def on_stop(self, writer: Any, board: Any) -> None:
        """Flush the telemetry, note drive errors, release the bus (the drive keeps running)."""
        try:
            if self.recorder is not None:
                self.recorder.stop()
            for wall, msg in self.errors:
                writer.mark(f"drive error at {wall:.3f}: {msg}")
        finally:
            self._close()
        if self.errors:
            raise DriveError(self.errors[0][1])

    def _close(self) -> None:
        if self.drive is not None:
            self.drive.close()
            self.drive = None
        if self.sim is not None:
            self.sim.close()
            self.sim = None

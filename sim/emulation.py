"""The emulation engine: a scenario played through the bit-exact capture-core model, step by step.

The chain of one emulation step (emulated cycles [now, until)):

1. the motion source (kinematic or beam) extends the motion window to the step's end;
2. every angle sensor's material angle is computed exactly at the motion samples (Eq. 11) and
   its quadrature transitions are found at the exact crossing times of its reading
   (``orbitrig.sim.sensor``), then spaced by the iC-MQ's minimum transition distance and mapped
   to A/B/Z pin changes at cycle ``ceil(τ·clock_hz)`` (``orbitrig.sim.icmq_model``);
3. ``orbitrig.fpga.model.CaptureModel.advance`` runs the core over the step with those pin
   changes, the probes' and accelerometers' ADC codes at the cycles the core samples them
   (``orbitrig.sim.probes``, ``orbitrig.sim.accelerometer``),
   the scenario's blocked output intervals (faults) and, paced in real time, the free room of
   the host-side DMA buffer as credit, so back-pressure from a slow host is exact;
4. ground truth (the shaft's angle and centre) is sampled on its own grid.

Every stage is independent of how time is cut into steps (absolute grids, hashed noise, carried
state), so the word stream depends only on the scenario and its seed — never on how the host
chunks its reads — as long as the host keeps up (fast pacing never applies back-pressure).

The nifpga-shaped board around it is :mod:`orbitrig.sim.emulated_session`; how fast it runs
against the wall clock is :mod:`orbitrig.sim.pacing`.
"""

from __future__ import annotations

import math
import os
from collections import deque
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from orbitrig.fpga.board import WordArray
from orbitrig.fpga.model import CaptureModel
from orbitrig.fpga.rig import Rig
from orbitrig.sim import crossing_kernels as CK
from orbitrig.sim import hashed_noise as HN
from orbitrig.sim import icmq_model as I
from orbitrig.sim import sensor as S
from orbitrig.sim.errors import EmulatorError
from orbitrig.sim.motion_window import MotionWindow, motion_at_times
from orbitrig.sim.accelerometer import AccelerometerModel
from orbitrig.sim.probes import ProbeBank
from orbitrig.sim.scenario import Scenario

MARGIN_S = 1e-6           # transitions closer than t_min + this are solved exactly
MAX_STEP_S = 0.5          # longest emulation step (bounds the memory of one step)
_TRUTH_BUFFER_S = 120.0   # truth kept for a host that does not drain it (then dropped, counted)

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]
CodesAt = Callable[[IntArray], npt.NDArray[np.int16]]


@dataclass
class _SensorRun:
    sensor: S.AngleSensor
    state: IntArray
    last_out: float
    exact: int
    n_sub: int
    noise_seed: int


class Emulation:
    """A scenario played through the capture model, step by step (no Session around it).

    ``arm(registers)`` starts a run at cycle 0 (motion time 0); ``advance(until, credit)``
    returns the words delivered over cycles [now, until); ``finish()`` disarms and drains.
    ``record_edges=True`` keeps every pin change (channel → list of (τ s, cycle)) for tests.
    ``threads``: the sensors of a step are computed on a pool of this many threads while this
    thread computes the probes (the compiled kernels release the GIL); the default,
    min(4, CPUs − 1), keeps one CPU for this thread — on 2 CPUs the pool costs more than it
    gives. The words do not depend on it."""

    def __init__(self, scenario: Scenario, *, record_edges: bool = False,
                 truth: bool = True, threads: int | None = None) -> None:
        self.scenario = scenario
        n_cpu = os.cpu_count() or 1
        self.threads = max(1, min(4, n_cpu - 1) if threads is None else int(threads))
        self._pool = ThreadPoolExecutor(self.threads, thread_name_prefix="orbitrig-emu") \
            if self.threads > 1 else None
        self.rig: Rig = scenario.rig
        self.config = scenario.core_config()
        self.clock = float(self.config.clock_hz)
        self.record_edges = record_edges
        self.want_truth = truth
        ring = scenario.ring()
        self.sensors = scenario.angle_sensors(ring)
        self.geo = np.ascontiguousarray(np.stack([s.geometry() for s in self.sensors]))
        self.blocked = scenario.faults.blocked(self.clock)
        self.model: CaptureModel | None = None
        self.edge_log: dict[int, list[tuple[FloatArray, IntArray]]] = {}
        self.truth_dropped = 0
        self.truth_parts: deque[tuple[FloatArray, FloatArray, FloatArray, FloatArray]] = deque()
        self.truth_count = 0
        self._initial = self._initial_states()

    # -- set-up --------------------------------------------------------------------------
    def _grid(self, dt: float) -> list[tuple[int, int]]:
        """(sub-steps, exact mask) per sensor for a motion grid of step dt."""
        w_max = self.scenario.max_speed_rad_s()
        out = []
        for s, _ in zip(self.sensors, self.scenario.sensors):
            n_speed = math.ceil(s.K * w_max * dt / 4.0)          # at most 4 states per step
            n_noise = math.ceil(2 * s.errors.noise_bandwidth_hz * dt - 1e-9)
            n_sub = max(1, n_speed, n_noise)
            exact = 1
            fast = s.K * w_max * (s.interpolator.min_transition_s + MARGIN_S) >= 0.5
            chatter = s.h < 6 * s.K * s.errors.noise_rad
            if s.b_channel >= 0 or fast or chatter or s.interpolator.mode == "sampling":
                exact = 3
            out.append((n_sub, exact))
        return out

    def _initial_states(self) -> list[int]:
        """Each sensor's output state at arm (deterministic: from the motion at t = 0). The
        motion source built for it is kept for the first run."""
        src = self.scenario.motion_source()
        self.source_orders = (getattr(src, "fault_order", None), getattr(src, "cage_order", None))
        win = MotionWindow(src)
        win.ensure(2)
        self._fresh_window: MotionWindow | None = win
        cols = win.view(win.k0, win.k0 + 2)
        al, dal = CK.material_angles(*cols, self.geo)
        grid = self._grid(win.dt)
        out = []
        for r, s in enumerate(self.sensors):
            c0 = CK.count_at(0, 0.0, al[r], dal[r], win.dt, s.K, s.table_v, s.table_d,
                             s.table_inv_h)
            if s.interpolator.mode == "tracking" and s.errors.noise_rad > 0:
                n_sub = grid[r][0]
                c0 += s.K * s.errors.noise_rad * HN.hashed_normal(
                    s.noise_seed, win.k0 * n_sub, HN.normal_table())
            out.append(int(math.floor(c0)))
        return out

    def initial_levels(self) -> list[int]:
        """Pin levels at arm for every digital channel of the core."""
        lv = [0] * self.config.n_digital
        for s, q in zip(self.sensors, self._initial):
            a, b, z = I.pin_levels(q, s.states_per_rev)
            for ch, v in ((s.channel, a), (s.b_channel, b), (s.z_channel, z)):
                if ch >= 0:
                    lv[ch] = int(v)
        return lv

    def signature(self) -> dict[str, FloatArray]:
        """Truth signature per sensor (rad per edge of one revolution, see
        :meth:`orbitrig.sim.sensor.AngleSensor.signature`)."""
        mode = self.rig.capture.edge_mode
        return {s.name: s.signature(q, mode) for s, q in zip(self.sensors, self._initial)}

    def first_edge_boundary(self) -> dict[str, int]:
        """Per sensor, the interpolator boundary of the first captured edge (its ring edge
        index is this // 2 for both edges)."""
        out = {}
        for s, q in zip(self.sensors, self._initial):
            b = q + 1
            while b & 1:
                b += 1
            out[s.name] = b
        return out

    # -- a run ---------------------------------------------------------------------------
    def arm(self, registers: dict[str, int]) -> None:
        """Start a run: motion time 0 is cycle 0."""
        if self._fresh_window is not None:
            self.window, self._fresh_window = self._fresh_window, None
        else:
            self.window = MotionWindow(self.scenario.motion_source())
        self.window.ensure(2)
        self.dt = self.window.dt
        self.probes = self.scenario.probe_models()
        self.probe_bank = ProbeBank(self.probes)
        self.accelerometers = self.scenario.accelerometer_models()
        grid = self._grid(self.dt)
        self.runs = [
            _SensorRun(s, np.array([q, 0], np.int64), -math.inf, ex, n_sub,
                       s.noise_seed & 0x7FFFFFFFFFFFFFFF)
            for s, q, (n_sub, ex) in zip(self.sensors, self._initial, grid)]
        self.g_done = self.window.k0
        channels = range(self.config.n_digital)
        self.pending: dict[int, list[IntArray]] = {ch: [] for ch in channels}
        self.pending_t: dict[int, list[FloatArray]] = {ch: [] for ch in channels}
        self.model = CaptureModel(self.config)
        self.model.arm(registers, self.initial_levels())
        self.scenario.faults.reset()
        self.truth_next = 0
        self.truth_parts = deque()
        self.truth_count = 0
        self.edge_log = {}

    @property
    def now(self) -> int:
        """The core's current cycle."""
        return self.model.now if self.model is not None else 0

    def _track_to(self, g_need: int, also: Callable[[], None] | None = None) -> None:
        """Sensor transitions for the grid intervals [g_done, g_need); ``also`` runs on the
        pool at the same time (the probes of the step)."""
        if g_need <= self.g_done:
            if also is not None:
                also()
            return
        g0, n_int = self.g_done, g_need - self.g_done
        self.window.ensure(g_need + 1)
        cols = self.window.view(g0, g_need)
        al, dal = CK.material_angles(*cols, self.geo)
        jobs = [(r, run, al[r], dal[r], g0, n_int) for r, run in enumerate(self.runs)]
        if self._pool is not None:
            futs = [self._pool.submit(self._track_sensor, *j) for j in jobs]
            if also is not None:
                also()
            results = [f.result() for f in futs]
        else:
            results = [self._track_sensor(*j) for j in jobs]
            if also is not None:
                also()
        for run, (q_before, tt, qq) in zip(self.runs, results):
            s = run.sensor
            if tt.size == 0:
                continue
            wired = (1 if s.channel >= 0 else 0) | (2 if s.b_channel >= 0 else 0) | \
                (4 if s.z_channel >= 0 else 0)
            taus, cycs, run.last_out = I.emit(tt, qq, q_before, run.last_out,
                                              s.interpolator.min_transition_s, s.states_per_rev,
                                              self.clock, wired)
            for k, ch in enumerate((s.channel, s.b_channel, s.z_channel)):
                if ch < 0 or cycs[k].size == 0:
                    continue
                self.pending[ch].append(cycs[k])
                if self.record_edges:
                    self.pending_t[ch].append(taus[k])
        self.g_done = g_need

    def _track_sensor(self, r: int, run: _SensorRun, a_r: FloatArray, d_r: FloatArray, g0: int,
                      n_int: int) -> tuple[int, FloatArray, IntArray]:
        """One sensor's transitions over the intervals (state before, times, states)."""
        s = run.sensor
        K, h2 = s.K, 0.5 * s.h
        q_before = int(run.state[0])
        if s.interpolator.mode == "tracking":
            n_sub = run.n_sub
            nz = HN.hashed_normals(run.noise_seed, g0 * n_sub, n_int * n_sub + 1,
                                   HN.normal_table()) \
                * s.errors.noise_rad if s.errors.noise_rad > 0 else np.zeros(n_int * n_sub + 1)
            tt, qq, xx = CK.track(g0, n_int, n_sub, self.dt, a_r, d_r, K, h2, s.table_v,
                                  s.table_d, s.table_inv_h, s.s2max, nz, run.exact, run.state)
            t_min = s.interpolator.min_transition_s
            if tt.size and not xx.all() and t_min > 0:
                which = CK.close_unsolved(tt, xx, t_min + MARGIN_S)
                if which.size:
                    CK.refine(tt, qq, q_before, g0, n_int, n_sub, self.dt, a_r, d_r, K, h2,
                              s.table_v, s.table_d, s.table_inv_h, nz, which)
        else:
            ip = s.interpolator
            tt, qq = CK.track_sampled(g0, n_int, self.dt, a_r, d_r, K, h2, s.table_v,
                                      s.table_d, s.table_inv_h, s.errors.noise_rad,
                                      run.noise_seed, HN.normal_table(), run.state,
                                      ip.sample_rate_hz, s.sample_phase_s, ip.latency_s)
        return q_before, tt, qq

    def _take_changes(self, until: int) -> list[IntArray]:
        faults = self.scenario.faults
        now = self._armed_model().now
        out = []
        for ch in range(self.config.n_digital):
            parts = self.pending[ch]
            c = np.concatenate(parts) if len(parts) > 1 else (parts[0] if parts else
                                                              np.empty(0, np.int64))
            k = int(np.searchsorted(c, until, side="left"))
            take, keep = c[:k], c[k:]
            self.pending[ch] = [keep] if keep.size else []
            if self.record_edges:
                tp = self.pending_t[ch]
                tau = np.concatenate(tp) if tp else np.empty(0)
                self.pending_t[ch] = [tau[k:]] if tau[k:].size else []
                if k:
                    self.edge_log.setdefault(ch, []).append((tau[:k], take))
            take = I.cancel_same_cycle(take)
            out.append(faults.pin_changes(ch, take, now, until, keep))
        return out

    def _analog(self, g_lo: int, g_hi: int) -> list[CodesAt | None]:
        cols = self.window.view(g_lo, g_hi)
        out: list[CodesAt | None] = [None] * self.config.n_analog
        for k, p in enumerate(self.probes):
            def codes(cycles: IntArray, k: int = k) -> npt.NDArray[np.int16]:
                return self.probe_bank.codes(k, cycles, self.clock, g_lo, self.dt, cols)
            out[p.channel] = codes
        for a in self.accelerometers:
            def acc_codes(cycles: IntArray, a: AccelerometerModel = a) -> npt.NDArray[np.int16]:
                return a.codes(cycles, self.clock, g_lo, self.dt, *cols)
            out[a.channel] = acc_codes
        return out

    def _armed_model(self) -> CaptureModel:
        if self.model is None:
            raise EmulatorError("the emulation is not armed: call arm(registers) first")
        return self.model

    def advance(self, until: int, credit: int | None = None) -> WordArray:
        """Run the core over cycles [now, until); returns the delivered words."""
        m = self._armed_model()
        until = int(until)
        if until <= m.now:
            return np.empty(0, np.uint64)
        t_until = until / self.clock
        g_need = int(math.ceil(t_until / self.dt)) + 1
        g_lo = max(int(math.floor(m.now / self.clock / self.dt)) - 1, self.window.k0)
        prefetch = None
        if self.probes and self._pool is not None:
            fires = m.fire_ticks(until)

            def prefetch() -> None:
                self.window.ensure(g_need + 1)
                self.probe_bank.prefetch(fires, self.clock, g_lo, self.dt,
                                         self.window.view(g_lo, g_need))
            self.window.ensure(g_need + 1)
        self._track_to(g_need, prefetch)
        digital = self._take_changes(until)
        analog = self._analog(g_lo, g_need)
        words = m.advance(until, digital, analog, self.blocked, credit)
        if self.want_truth:
            self._truth_to(t_until, g_lo, g_need)
        self.window.release(min(g_lo, self.g_done) - 2)
        return words

    def close(self) -> None:
        """Stop the worker threads (the emulation can still step, on one thread)."""
        if self._pool is not None:
            self._pool.shutdown(wait=False)
            self._pool = None

    def finish(self) -> WordArray:
        """Disarm and let the core drain (pending events, overflow record, FIFO)."""
        if self.model is None or not self.model.armed:
            return np.empty(0, np.uint64)
        return self.model.drain(self.blocked)

    # -- truth ---------------------------------------------------------------------------
    def _truth_to(self, t_until: float, g_lo: int, g_hi: int) -> None:
        rate = float(self.scenario.run["truth_rate_hz"])
        j1 = int(math.ceil(t_until * rate - 1e-9))
        if j1 <= self.truth_next:
            return
        j = np.arange(self.truth_next, j1, dtype=np.float64)
        t = j / rate
        cols = self.window.view(g_lo, g_hi)
        th, x, y = motion_at_times(t, g_lo, self.dt, *cols)
        self.truth_parts.append((t, th, x, y))
        self.truth_count += t.size
        self.truth_next = j1
        cap = int(_TRUTH_BUFFER_S * rate)
        while self.truth_count > cap and len(self.truth_parts) > 1:
            old = self.truth_parts.popleft()
            self.truth_count -= old[0].size
            self.truth_dropped += old[0].size

    def drain_truth(self) -> dict[str, FloatArray]:
        """Truth samples since the last call (t s, theta0 rad, x m, y m; with a defect its
        width and depth, m)."""
        parts = list(self.truth_parts)
        self.truth_parts.clear()
        self.truth_count = 0
        if not parts:
            e = np.empty(0)
            out = {"t": e, "theta0": e, "x": e, "y": e}
        else:
            cat = [np.concatenate([p[k] for p in parts]) for k in range(4)]
            out = dict(zip(("t", "theta0", "x", "y"), cat))
        if self.scenario.defect is not None:
            out["defect_width_m"], out["defect_depth_m"] = self.scenario.defect_size(out["t"])
        return out

    def truth_columns(self) -> dict[str, str]:
        """The truth's columns beside t, theta0, x, y (name → unit): the defect's size against
        time when the scenario has a defect."""
        if self.scenario.defect is None:
            return {}
        return {"defect_width_m": "m", "defect_depth_m": "m"}

    def edges_seen(self, channel: int) -> tuple[FloatArray, IntArray]:
        """(τ s, cycle) of every pin change fed to the core on ``channel`` (record_edges)."""
        parts = self.edge_log.get(channel, [])
        if not parts:
            return np.empty(0), np.empty(0, np.int64)
        return (np.concatenate([p[0] for p in parts]), np.concatenate([p[1] for p in parts]))

    def truth_attrs(self) -> dict[str, Any]:
        """Attributes of ``/truth``: defect, orders, seeds, models."""
        sc = self.scenario
        fo, nominal, cage = sc.fault_orders()
        if sc.motion["model"] == "beam" and sc.defect is not None:
            fo = self.source_orders[0] if self.source_orders[0] is not None else fo
            cage = self.source_orders[1] if self.source_orders[1] is not None else cage
        d = sc.defect
        attrs: dict[str, Any] = {
            "source": "orbitrig emulator", "scenario": sc.source,
            "motion_model": sc.motion["model"], "seed": sc.run["seed"],
            "encoder_seed": sc.encoder["seed"], "healthy": d is None,
            "fault_order": fo, "nominal_fault_order": nominal, "cage_order": cage,
            "truth_rate_hz": float(sc.run["truth_rate_hz"]),
            "frame": "sensors' frame at the encoder plane (x along the sensor at 0 deg)",
            "signature_convention": "true angle of edge n minus its nominal angle; entry i for "
                                    "edges n = i mod edges_per_rev, n = 0 the first captured edge",
            "truth_dropped_samples": int(self.truth_dropped),
            "faults": [f for f in sc.faults.describe()],
        }
        if d is not None:
            attrs.update({"defect_bearing": sc.defect_bearing().name, "defect_ring": d["ring"],
                          "defect_angle_deg": d["angle_deg"], "defect_width_m": d["width_m"],
                          "defect_depth_m": d["depth_m"], "defect_profile": d["profile"],
                          "defect_width_growth_m_per_h": d["width_growth_m_per_h"],
                          "defect_depth_growth_m_per_h": d["depth_growth_m_per_h"]})
            kp = sc.kinematic_params().defect if sc.motion["model"] == "kinematic" else None
            if kp is not None:
                attrs.update({"defect_amplitude_m": kp.amplitude_m, "defect_duty": kp.duty})
        for s, b in self.first_edge_boundary().items():
            attrs[f"first_edge_boundary_{s}"] = int(b)
        attrs["encoder"] = self.sensors[0].ring.describe()
        return attrs


def generate_words(scenario: Scenario | str | Path, duration_s: float | None = None, *,
                   step_s: float = MAX_STEP_S, registers: dict[str, int] | None = None
                   ) -> WordArray:
    """The full word stream of a scenario, as a host that configures the core from the rig file
    (``Rig.core_registers``), arms it and reads until the board stops at ``duration_s`` (default:
    the scenario's ``[run] duration_s``) would record it. ``step_s``: emulated seconds per step
    (the stream does not depend on it)."""
    sc = scenario if isinstance(scenario, Scenario) else Scenario.load(scenario)
    em = Emulation(sc, truth=False)
    regs = dict(sc.rig.core_registers()) if registers is None else dict(registers)
    em.arm(sc.faults.arm_registers(regs))
    end = int(round((sc.duration_s if duration_s is None else duration_s) * em.clock))
    step = max(int(step_s * em.clock), 1)
    parts: list[WordArray] = []
    pos = 0
    while em.now < end:
        w = em.advance(min(em.now + step, end))
        parts.append(sc.faults.words(w, pos))
        pos += w.size
    parts.append(sc.faults.words(em.finish(), pos))
    em.close()
    return np.concatenate(parts) if parts else np.empty(0, np.uint64)

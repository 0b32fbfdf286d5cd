"""The emulated sbRIO: a scenario played through the bit-exact capture-core model, served through
the surface of ``nifpga.Session`` (docs/architecture.md, "The Session interface").

The chain of one emulation step (emulated cycles [now, until)):

1. the motion source (kinematic or beam) extends the motion window to the step's end;
2. every angle sensor's material angle is computed exactly at the motion samples (Eq. 11) and
   its quadrature transitions are found at the exact crossing times of its reading
   (``orbitrig.sim.sensor``), then spaced by the iC-MQ's minimum transition distance and mapped to A/B/Z
   pin changes at cycle ``ceil(τ·clock_hz)`` (``orbitrig.sim.icmq_model``);
3. ``orbitrig.fpga.model.CaptureModel.advance`` runs the core over the step with those pin changes, the
   probes' ADC codes at the cycles the core samples them (``orbitrig.sim.probes``), the scenario's blocked
   output intervals (faults) and, paced in real time, the free room of the host-side DMA buffer
   as credit, so back-pressure from a slow host is exact;
4. the delivered words go into the host-side buffer that ``fifos["Words"].read`` serves; ground
   truth (``session.truth``) is sampled on its own grid.

Every stage is independent of how time is cut into steps (absolute grids, hashed noise, carried
state), so the word stream depends only on the scenario and its seed — never on how the host
chunks its reads — as long as the host keeps up (fast pacing never applies back-pressure).
"""

from __future__ import annotations

import hashlib
import math
import os
import threading
import time
from collections import deque
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numba
import numpy as np

from orbitrig.fpga import words as W
from orbitrig.fpga.model import CaptureModel
from orbitrig.fpga.registers import DMA_FIFO_NAME, LIVE_REGISTERS
from orbitrig.fpga.rig import Rig
from orbitrig.sim import icmq_model as I
from orbitrig.sim import sensor as S
from orbitrig.sim.errors import EmulatorError, ScenarioError
from orbitrig.sim.probes import ProbeBank
from orbitrig.sim.motion import Motion
from orbitrig.sim.scenario import Scenario

try:  # the nifpga status classes need no NI driver; the emulator raises the same ones
    from nifpga import status as _ni_status
    from nifpga.nifpga import FpgaViState
except ImportError:  # pragma: no cover - nifpga is a dependency of orbitrig
    _ni_status = None
    FpgaViState = None

try:
    from nifpga.session import _FIFO as _NiFifo
    ReadValues = _NiFifo.ReadValues
except (ImportError, AttributeError):  # pragma: no cover
    from collections import namedtuple
    ReadValues = namedtuple("ReadValues", ["data", "elements_remaining"])

_MARGIN_S = 1e-6          # transitions closer than t_min + this are solved exactly
_MAX_STEP_S = 0.5         # longest emulation step (bounds the memory of one step)
_TRUTH_BUFFER_S = 120.0   # truth kept for a host that does not drain it (then dropped, counted)


# --- the motion window -------------------------------------------------------------------
class MotionWindow:
    """Samples of a :class:`orbitrig.sim.motion.MotionSource` on its uniform grid k·dt, kept from a
    movable start index: θ0, ω, X, vX, Y, vY (velocities by central differences when the source
    does not give them, so a sample is usable once its successor has arrived)."""

    def __init__(self, source: Any) -> None:
        self.source = source
        self.k0 = 0                      # absolute index of the first kept sample
        self.cols = [np.empty(0) for _ in range(6)]
        self.raw_end = 0                 # samples received: [k0, raw_end)
        self.dt = float(getattr(source, "dt", 0.0) or 0.0)
        self._raw = [np.empty(0) for _ in range(3)]
        self._have_deriv: bool | None = None

    @property
    def usable_end(self) -> int:
        """Samples [k0, usable_end) have values and derivatives."""
        return self.k0 + self.cols[0].size

    def ensure(self, k_end: int) -> None:
        """Have samples up to index ``k_end`` inclusive."""
        while self.usable_end <= k_end:
            t_need = (k_end + 2) * self.dt if self.dt else None
            m = self.source.advance(t_need if t_need is not None else 0.0)
            self._take(m)

    def _take(self, m: Motion) -> None:
        if m.t.size == 0:
            raise EmulatorError("motion source returned an empty chunk")
        if not self.dt:
            if m.t.size < 2:
                raise EmulatorError("motion source: cannot tell its time step from one sample")
            self.dt = float(m.t[1] - m.t[0])
        k_first = int(m.meta.get("k0", round(float(m.t[0]) / self.dt)))
        if abs(k_first * self.dt - float(m.t[0])) > 1e-9 * max(1.0, abs(float(m.t[0]))):
            raise EmulatorError(f"motion source: samples must lie on the grid k·dt "
                                f"(dt {self.dt} s; got t = {float(m.t[0])} s)")
        have = "vx" in m.meta and "vy" in m.meta and m.omega is not None
        if self._have_deriv is None:
            self._have_deriv = have
        skip = self.raw_end - k_first if self.raw_end else 0
        if skip < 0:
            raise EmulatorError("motion source: a gap between chunks")
        sl = slice(skip, None)
        if self._have_deriv:
            new = [m.theta[sl], m.omega[sl], m.x[sl], m.meta["vx"][sl], m.y[sl], m.meta["vy"][sl]]
            if not self.raw_end:
                self.k0 = k_first
            self.cols = [np.concatenate((c, n)) for c, n in zip(self.cols, new)]
            self.raw_end = k_first + m.t.size
            return
        raw_new = [m.theta[sl], m.x[sl], m.y[sl]]
        if not self.raw_end:
            self.k0 = k_first
            self._raw_k0 = k_first
        self._raw = [np.concatenate((r, n)) for r, n in zip(self._raw, raw_new)]
        self.raw_end = k_first + m.t.size
        # derivatives for the samples that have both neighbours (and the first sample: forward)
        th, x, y = self._raw
        done = self.usable_end - self._raw_k0
        hi = th.size - 1
        if hi <= done:
            return
        idx = np.arange(done, hi)
        lo_i = np.maximum(idx - 1, 0)
        span = (idx + 1 - lo_i) * self.dt
        vals = []
        for r in (th, x, y):
            vals.append(r[idx])
            vals.append((r[idx + 1] - r[lo_i]) / span)
        order = [0, 1, 2, 3, 4, 5]
        self.cols = [np.concatenate((c, vals[o])) for c, o in zip(self.cols, order)]

    def view(self, k_start: int, k_end: int) -> tuple[np.ndarray, ...]:
        """Contiguous arrays of samples [k_start, k_end] (inclusive)."""
        a, b = k_start - self.k0, k_end - self.k0 + 1
        if a < 0 or b > self.cols[0].size:
            raise EmulatorError(f"motion window: samples {k_start}..{k_end} are not held "
                                f"({self.k0}..{self.usable_end - 1})")
        return tuple(np.ascontiguousarray(c[a:b]) for c in self.cols)

    def release(self, k: int) -> None:
        """Forget samples before index k."""
        cut = min(k, self.usable_end) - self.k0
        if cut <= 0:
            return
        self.cols = [c[cut:] for c in self.cols]
        self.k0 += cut
        if not self._have_deriv:
            rcut = self.k0 - 1 - self._raw_k0     # keep one raw sample before k0 for derivatives
            if rcut > 0:
                self._raw = [r[rcut:] for r in self._raw]
                self._raw_k0 += rcut


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _motion_many(times, g0, dt, th, om, x, vx, y, vy):
    n = times.size
    a = np.empty(n)
    b = np.empty(n)
    c = np.empty(n)
    for k in range(n):
        u = times[k] / dt - g0
        i = int(math.floor(u))
        if i > th.size - 2:
            i = th.size - 2
        if i < 0:
            i = 0
        t0, _, x0, _, y0, _ = S.motion_at(i, u - i, th, om, x, vx, y, vy, dt)
        a[k], b[k], c[k] = t0, x0, y0
    return a, b, c


# --- one emulated run --------------------------------------------------------------------
@dataclass
class _SensorRun:
    sensor: S.AngleSensor
    state: np.ndarray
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
    gives (measured: 132–142× real time on one thread against 111–121× with two workers). The
    words do not depend on it."""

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
        self.edge_log: dict[int, list[tuple[np.ndarray, np.ndarray]]] = {}
        self.truth_dropped = 0
        self._initial = self._initial_states()

    # -- set-up --------------------------------------------------------------------------
    def _grid(self, dt: float) -> list[tuple[int, int]]:
        """(sub-steps, exact mask) per sensor for a motion grid of step dt."""
        w_max = self.scenario.max_speed_rad_s()
        out = []
        for s, ex in zip(self.sensors, self.scenario.sensors):
            n_speed = math.ceil(s.K * w_max * dt / 4.0)          # at most 4 states per step
            n_noise = math.ceil(2 * s.errors.noise_bandwidth_hz * dt - 1e-9)
            n_sub = max(1, n_speed, n_noise)
            exact = 1
            fast = s.K * w_max * (s.interpolator.min_transition_s + _MARGIN_S) >= 0.5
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
        al, dal = S.material_angles(*cols, self.geo)
        grid = self._grid(win.dt)
        out = []
        for r, s in enumerate(self.sensors):
            c0 = S.count_at(0, 0.0, al[r], dal[r], win.dt, s.K, s.table_v, s.table_d,
                            s.table_inv_h)
            if s.interpolator.mode == "tracking" and s.errors.noise_rad > 0:
                n_sub = grid[r][0]
                c0 += s.K * s.errors.noise_rad * S.hashed_normal(
                    s.noise_seed, win.k0 * n_sub, S.normal_table())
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

    def signature(self) -> dict[str, np.ndarray]:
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
        grid = self._grid(self.dt)
        self.runs = [
            _SensorRun(s, np.array([q, 0], np.int64), -math.inf, ex, n_sub,
                       s.noise_seed & 0x7FFFFFFFFFFFFFFF)
            for s, q, (n_sub, ex) in zip(self.sensors, self._initial, grid)]
        self.g_done = self.window.k0
        self.pending: dict[int, list[np.ndarray]] = {ch: [] for ch in range(self.config.n_digital)}
        self.pending_t: dict[int, list[np.ndarray]] = {ch: [] for ch in range(self.config.n_digital)}
        self.model = CaptureModel(self.config)
        self.model.arm(registers, self.initial_levels())
        self.scenario.faults.reset()
        self.truth_next = 0
        self.truth_parts: deque = deque()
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
        al, dal = S.material_angles(*cols, self.geo)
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

    def _track_sensor(self, r: int, run: _SensorRun, a_r: np.ndarray, d_r: np.ndarray, g0: int,
                      n_int: int) -> tuple[int, np.ndarray, np.ndarray]:
        """One sensor's transitions over the intervals (state before, times, states)."""
        s = run.sensor
        K, h2 = s.K, 0.5 * s.h
        q_before = int(run.state[0])
        if s.interpolator.mode == "tracking":
            n_sub = run.n_sub
            nz = S.hashed_normals(run.noise_seed, g0 * n_sub, n_int * n_sub + 1, S.normal_table()) \
                * s.errors.noise_rad if s.errors.noise_rad > 0 else np.zeros(n_int * n_sub + 1)
            tt, qq, xx = S.track(g0, n_int, n_sub, self.dt, a_r, d_r, K, h2, s.table_v,
                                 s.table_d, s.table_inv_h, s.s2max, nz, run.exact, run.state)
            t_min = s.interpolator.min_transition_s
            if tt.size and not xx.all() and t_min > 0:
                which = S.close_unsolved(tt, xx, t_min + _MARGIN_S)
                if which.size:
                    S.refine(tt, qq, q_before, g0, n_int, n_sub, self.dt, a_r, d_r, K, h2,
                             s.table_v, s.table_d, s.table_inv_h, nz, which)
        else:
            ip = s.interpolator
            tt, qq = S.track_sampled(g0, n_int, self.dt, a_r, d_r, K, h2, s.table_v, s.table_d,
                                     s.table_inv_h, s.errors.noise_rad, run.noise_seed,
                                     S.normal_table(), run.state, ip.sample_rate_hz,
                                     s.sample_phase_s, ip.latency_s)
        return q_before, tt, qq

    def _take_changes(self, until: int) -> list[np.ndarray]:
        faults = self.scenario.faults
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
            out.append(faults.pin_changes(ch, take, self.model.now, until, keep))
        return out

    def _analog(self, g_lo: int, g_hi: int) -> list[Callable | None]:
        cols = self.window.view(g_lo, g_hi)
        out: list[Callable | None] = [None] * self.config.n_analog
        for k, p in enumerate(self.probes):
            def codes(cycles: np.ndarray, k=k) -> np.ndarray:
                return self.probe_bank.codes(k, cycles, self.clock, g_lo, self.dt, cols)
            out[p.channel] = codes
        return out

    def advance(self, until: int, credit: int | None = None) -> np.ndarray:
        """Run the core over cycles [now, until); returns the delivered words."""
        m = self.model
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

    def finish(self) -> np.ndarray:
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
        th, x, y = _motion_many(t, g_lo, self.dt, *cols)
        self.truth_parts.append((t, th, x, y))
        self.truth_count += t.size
        self.truth_next = j1
        cap = int(_TRUTH_BUFFER_S * rate)
        while self.truth_count > cap and len(self.truth_parts) > 1:
            old = self.truth_parts.popleft()
            self.truth_count -= old[0].size
            self.truth_dropped += old[0].size

    def drain_truth(self) -> dict[str, np.ndarray]:
        """Truth samples since the last call (t s, theta0 rad, x m, y m)."""
        parts = list(self.truth_parts) if getattr(self, "truth_parts", None) else []
        if getattr(self, "truth_parts", None) is not None:
            self.truth_parts.clear()
            self.truth_count = 0
        if not parts:
            e = np.empty(0)
            return {"t": e, "theta0": e, "x": e, "y": e}
        cat = [np.concatenate([p[k] for p in parts]) for k in range(4)]
        return dict(zip(("t", "theta0", "x", "y"), cat))

    def edges_seen(self, channel: int) -> tuple[np.ndarray, np.ndarray]:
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
                          "defect_depth_m": d["depth_m"], "defect_profile": d["profile"]})
            if sc.motion["model"] == "kinematic":
                kp = sc.kinematic_params().defect
                attrs.update({"defect_amplitude_m": kp.amplitude_m, "defect_duty": kp.duty})
        for s, b in self.first_edge_boundary().items():
            attrs[f"first_edge_boundary_{s}"] = int(b)
        attrs["encoder"] = self.sensors[0].ring.describe()
        return attrs


def generate_words(scenario: Scenario | str | Path, duration_s: float | None = None, *,
                   step_s: float = _MAX_STEP_S, registers: dict[str, int] | None = None
                   ) -> np.ndarray:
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
    parts = []
    pos = 0
    while em.now < end:
        w = em.advance(min(em.now + step, end))
        parts.append(sc.faults.words(w, pos))
        pos += w.size
    parts.append(sc.faults.words(em.finish(), pos))
    em.close()
    return np.concatenate(parts) if parts else np.empty(0, np.uint64)


# --- the nifpga-like Session ---------------------------------------------------------------
def _ni_error(name: str, function: str, argnames: list[str], args: tuple) -> BaseException:
    cls = getattr(_ni_status, name + "Error")
    return cls(function, argnames, args)


class _Register:
    """``session.registers[name]``: ``read()`` / ``write(value)``."""

    def __init__(self, session: EmulatedSession, name: str) -> None:
        self._session = session
        self.name = name

    def read(self) -> int:
        """The register's value (int; Bool registers read 0/1)."""
        return self._session._read_register(self.name)

    def write(self, value: int) -> None:
        """Write a control."""
        self._session._write_register(self.name, value)

    def __repr__(self) -> str:
        return f"<emulated register {self.name}>"


class _Fifo:
    """``session.fifos["Words"]``: the target-to-host DMA FIFO (element type U64)."""

    def __init__(self, session: EmulatedSession, name: str) -> None:
        self._session = session
        self.name = name

    def configure(self, requested_depth: int) -> int:
        """Depth of the host-side buffer (elements); returns the actual depth."""
        return self._session._fifo_configure(int(requested_depth))

    def start(self) -> None:
        """Start the DMA transfer."""
        self._session._fifo_start()

    def stop(self) -> None:
        """Stop the DMA transfer (the board's FIFO then fills)."""
        self._session._fifo_stop()

    def read(self, number_of_elements: int, timeout_ms: int = 0) -> Any:
        """``ReadValues(data, elements_remaining)`` with ``data`` a uint64 array of exactly
        ``number_of_elements`` words; ``nifpga.status.FifoTimeoutError`` (−50400) when they do
        not arrive within ``timeout_ms`` (−1: wait forever)."""
        return self._session._fifo_read(int(number_of_elements), int(timeout_ms))

    @property
    def buffer_size(self) -> int:
        """The host-side buffer depth (elements)."""
        return self._session._depth

    def __repr__(self) -> str:
        return f"<emulated DMA FIFO {self.name}>"


class EmulatedSession:
    """An emulated sbRIO running the orbitrig capture core, with the ``nifpga.Session``
    surface the host uses (see the module docstring and docs/emulator.md).

    ``pace``: ``"realtime"`` (the board runs on the wall clock, like hardware), ``"fast"`` (the
    board runs as far as the host's reads need) or a number (times real time). ``duration_s``:
    the board stops by itself (disarms and drains) after this much capture time — default the
    scenario's ``[run] duration_s``; 0 runs until disarmed."""

    def __init__(self, scenario: Scenario, *, pace: str | float = "realtime",
                 duration_s: float | None = None, no_run: bool = False,
                 bitfile: str | None = None, threads: int | None = None) -> None:
        self.scenario = scenario
        self.rig = scenario.rig
        if threads is not None and (not isinstance(threads, int) or threads < 1):
            raise EmulatorError(f"threads {threads!r}: give a whole number >= 1")
        self._em = Emulation(scenario, threads=threads)
        cfg = self._em.config
        self._pace = _parse_pace(pace)
        d = scenario.duration_s if duration_s is None else float(duration_s)
        if d < 0 or not math.isfinite(d):
            raise EmulatorError(f"duration_s {duration_s}: give seconds >= 0 (0: until disarmed)")
        self._end_cycle = int(round(d * cfg.clock_hz)) if d > 0 else None
        self._regmap = cfg.registers()
        ident = {n: self._regmap[n].reset for n in _IDENTITY}
        ident["signature"] = _signature(cfg)
        self._ident = scenario.faults.identity(ident)
        self.bitfile_signature: str = str(self._ident["signature"])
        self.bitfile = bitfile
        self._controls = self._power_up()
        self.registers = {n: _Register(self, n) for n in self._regmap}
        self.fifos = {DMA_FIFO_NAME: _Fifo(self, DMA_FIFO_NAME)}
        self._lock = threading.RLock()
        self._depth = max(10_000, 2 * cfg.fifo_depth)   # NI's default host-side depth
        self._started = False
        self._buf: deque = deque()
        self._buffered = 0
        self._delivered = 0
        self._delivered_at_arm = 0
        self._armed = False
        self._closed = False
        self._wall0 = 0.0
        self._rate = 0.0            # recent words per cycle, for sizing fast steps
        self._running = not no_run
        self.truth = _Truth(self)

    def _power_up(self) -> dict[str, int]:
        """The controls' values when the session opens (a fault may have left one set)."""
        values = {n: r.reset for n, r in self._regmap.items() if r.access != "R"}
        return self.scenario.faults.power_up(values)

    # -- nifpga Session surface ----------------------------------------------------------
    def __enter__(self) -> EmulatedSession:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def run(self, wait_until_done: bool = False) -> None:
        """Start the FPGA VI (it starts on open unless ``no_run``)."""
        self._check_open("Run")
        self._running = True

    def abort(self) -> None:
        """Stop the FPGA VI at once: capture stops, nothing more is delivered."""
        self._check_open("Abort")
        with self._lock:
            self._armed = False
            self._running = False

    def reset(self) -> None:
        """Reset the VI: controls back to their defaults, capture stopped, buffers emptied."""
        self._check_open("Reset")
        with self._lock:
            self._armed = False
            self._running = False
            self._controls = {n: r.reset for n, r in self._regmap.items() if r.access != "R"}
            self._buf.clear()
            self._buffered = 0

    def close(self, reset_if_last_session: bool = False) -> None:
        """Close the session (further use raises nifpga's InvalidSessionError)."""
        with self._lock:
            self._closed = True
            self._armed = False
            self._em.close()

    @property
    def fpga_vi_state(self) -> Any:
        """``nifpga.FpgaViState``: Running while the VI runs."""
        return FpgaViState.Running if self._running else FpgaViState.NotRunning

    # -- registers -----------------------------------------------------------------------
    def _check_open(self, what: str) -> None:
        if self._closed:
            raise _ni_error("InvalidSession", f"NiFpga_{what}", ["session"], (0,))

    def _read_register(self, name: str) -> int:
        self._check_open("ReadU32")
        with self._lock:
            if self._armed:
                self._catch_up()
            if name in self._ident and name != "signature":
                return int(self._ident[name])
            m = self._em.model
            if name == "Armed":
                return int(self._armed)
            if name in ("DroppedEvents", "OverflowSticky", "FifoLevel"):
                return m.read(name) if m is not None else 0
            if name == "Timestamp":
                pre = self._controls["TimestampPreload"] & W.TIMESTAMP_MASK
                return (pre + self._em.now) & W.TIMESTAMP_MASK if m is not None else pre
            if name in ("Arm", "ClearOverflow"):
                return int(self._armed) if name == "Arm" else 0
            return int(self._controls[name])

    def _write_register(self, name: str, value: int) -> None:
        self._check_open("WriteU32")
        reg = self._regmap.get(name)
        if reg is None:
            raise KeyError(name)
        if reg.access == "R":
            raise EmulatorError(f"register {name} is an indicator (read-only); write a control "
                                "of the register map instead")
        v = reg.check(value)
        with self._lock:
            if self._armed:
                self._catch_up()
            if name == "Arm":
                if v and not self._armed:
                    self._arm()
                elif not v and self._armed:
                    self._disarm()
                return
            if name == "ClearOverflow":
                if v and self._em.model is not None:
                    self._em.model.write(self._em.now, name, 1)
                return
            self._controls[name] = v
            if self._armed and name in LIVE_REGISTERS:
                self._em.model.write(self._em.now, name, v)

    def _arm(self) -> None:
        if not self._running:
            return
        regs = {n: v for n, v in self._controls.items() if n not in ("Arm", "ClearOverflow")}
        self._em.arm(self.scenario.faults.arm_registers(regs))
        self._armed = True
        self._wall0 = time.monotonic()
        self._delivered_at_arm = self._delivered

    def _disarm(self) -> None:
        words = self._em.finish()
        self._push(words)
        self._armed = False

    # -- the DMA FIFO --------------------------------------------------------------------
    def _fifo_configure(self, depth: int) -> int:
        self._check_open("ConfigureFifo2")
        if depth < 1:
            raise _ni_error("InvalidParameter", "NiFpga_ConfigureFifo2",
                            ["session", "fifo", "requested depth"], (0, 0, depth))
        with self._lock:
            if self._started:
                raise _ni_error("OperationNotSupportedWhileStarted", "NiFpga_ConfigureFifo2",
                                ["session", "fifo", "requested depth"], (0, 0, depth))
            self._depth = int(depth)
            return self._depth

    def _fifo_start(self) -> None:
        self._check_open("StartFifo")
        with self._lock:
            if self._armed:
                self._catch_up()
            self._started = True

    def _fifo_stop(self) -> None:
        self._check_open("StopFifo")
        with self._lock:
            if self._armed:
                self._catch_up()
            self._started = False

    def _push(self, words: np.ndarray) -> None:
        if words.size:
            # positions count from the arm: a re-armed board repeats its faults
            words = self.scenario.faults.words(words, self._delivered - self._delivered_at_arm)
            self._buf.append(words)
            self._buffered += words.size
            self._delivered += words.size

    def _pop(self, n: int) -> np.ndarray:
        out = np.empty(n, np.uint64)
        k = 0
        while k < n:
            head = self._buf[0]
            take = min(n - k, head.size)
            out[k:k + take] = head[:take]
            if take == head.size:
                self._buf.popleft()
            else:
                self._buf[0] = head[take:]
            k += take
        self._buffered -= n
        return out

    def _step(self, until: int, credit: int | None) -> None:
        em = self._em
        end = self._end_cycle
        if end is not None and until >= end:
            until = end
        before = em.now
        words = em.advance(until, credit)
        if em.now > before:
            r = words.size / (em.now - before)
            self._rate = r if self._rate == 0 else 0.5 * (self._rate + r)
        self._push(words)
        if end is not None and em.now >= end:
            self._disarm()

    def _catch_up(self) -> None:
        """Real-time pacing: run the board up to the wall clock (credit = free host room)."""
        if self._pace is None or not self._armed:
            return
        target = int((time.monotonic() - self._wall0) * self._pace * self._em.clock)
        max_step = int(_MAX_STEP_S * self._em.clock)
        while self._armed and self._em.now < target:
            room = max(self._depth - self._buffered, 0) if self._started else 0
            self._step(min(target, self._em.now + max_step), room)

    def _fill(self, want: int, wait_s: float) -> None:
        """Fast pacing: run the board until ``want`` words are buffered, at most ``wait_s``
        emulated seconds."""
        em = self._em
        limit = em.now + int(max(wait_s, 0.0) * em.clock)
        max_step = int(_MAX_STEP_S * em.clock)
        min_step = int(1e-3 * em.clock)
        while self._armed and self._buffered < want and em.now < limit:
            room = max(self._depth - self._buffered, 1)
            step = int(0.5 * room / self._rate) if self._rate > 0 else min_step
            step = min(max(step, min_step), max_step, limit - em.now)
            self._step(em.now + max(step, 1), None)

    def _fifo_read(self, n: int, timeout_ms: int) -> Any:
        self._check_open("ReadFifoU64")
        if n < 0:
            raise _ni_error("InvalidParameter", "NiFpga_ReadFifoU64",
                            ["session", "fifo", "number of elements"], (0, 0, n))
        deadline = math.inf if timeout_ms < 0 else time.monotonic() + timeout_ms / 1000.0
        failing: bool | None = None     # an injected read timeout fails the whole read
        while True:
            with self._lock:
                self._started = True            # a read starts a stopped FIFO (nifpga)
                if self._armed:
                    if self._pace is None:
                        want = max(n, min(self._depth // 2, 1 << 18))
                        self._fill(want, max(timeout_ms / 1000.0, 1.0) if timeout_ms >= 0
                                   else 10.0)
                    else:
                        self._catch_up()
                if failing is None:
                    failing = n > 0 and self.scenario.faults.read_fails(
                        max(self._delivered - self._delivered_at_arm - self._buffered, 0))
                    if failing and timeout_ms < 0:
                        deadline = time.monotonic() + 1.0
                if self._buffered >= n and not failing:
                    data = self._pop(n)
                    return ReadValues(data=data, elements_remaining=self._buffered)
                remaining = self._buffered
                fast = self._pace is None
            if fast or time.monotonic() >= deadline:
                raise _ni_error("FifoTimeout", "NiFpga_ReadFifoU64",
                                ["session", "fifo", "data", "number of elements", "timeout ms",
                                 "elements remaining"], (0, 0, 0, n, timeout_ms, remaining))
            time.sleep(min(0.002, max(deadline - time.monotonic(), 0.0)))


class _Truth:
    """``session.truth``: ground truth of the emulated run for ``/truth`` in the recording."""

    def __init__(self, session: EmulatedSession) -> None:
        self._s = session

    def drain(self) -> dict[str, np.ndarray]:
        """New samples since the last call: ``t`` (s since arm), ``theta0`` (rad), ``x``, ``y``
        (m; the shaft centre at the encoder plane in the sensors' frame)."""
        with self._s._lock:
            if self._s._armed:
                self._s._catch_up()
            return self._s._em.drain_truth()

    def signature(self) -> dict[str, np.ndarray]:
        """Per sensor, rad per edge of one revolution (true angle of edge i minus its nominal)."""
        return self._s._em.signature()

    def attrs(self) -> dict[str, Any]:
        """Plain attributes for ``/truth``: defect, fault_order, cage_order, seeds, …"""
        return self._s._em.truth_attrs()


def _parse_pace(pace: str | float) -> float | None:
    """None for fast pacing, else the factor over real time."""
    if isinstance(pace, str):
        p = pace.strip().lower()
        if p == "fast":
            return None
        if p in ("realtime", "real-time", "real_time"):
            return 1.0
        try:
            pace = float(p)
        except ValueError:
            raise EmulatorError(f"pace '{pace}': use \"realtime\", \"fast\" or a speed-up "
                                "factor (e.g. 10)") from None
    f = float(pace)
    if not f > 0 or not math.isfinite(f):
        raise EmulatorError(f"pace {pace}: a speed-up factor must be a positive number")
    return f


def _signature(cfg: Any) -> str:
    """The emulated bitfile's signature: 32 upper-case hex digits derived from the firmware
    identity and build generics (what ``nifpga.Bitfile(...).signature`` looks like)."""
    from orbitrig.fpga.registers import FIRMWARE_ID, FIRMWARE_VERSION
    text = f"orbitrig-emulated {FIRMWARE_ID:08X} {FIRMWARE_VERSION} {cfg.n_digital} " \
           f"{cfg.n_analog} {cfg.clock_hz} {cfg.fifo_depth}"
    return hashlib.sha256(text.encode()).hexdigest()[:32].upper()


_IDENTITY = ("FirmwareId", "FirmwareVersion", "ClockHz", "NumDigital", "NumAnalog", "FifoDepth")
_OPTIONS = {"pace", "duration_s", "no_run", "threads", "reset_if_last_session_on_exit"}


def open_session(target: str, bitfile: str | None = None, **options: Any) -> EmulatedSession:
    """The ``orbitrig.resources`` factory ``sim``: ``target`` is the scenario file (resource
    ``sim:<scenario.toml>``); options ``pace`` ("realtime" | "fast" | factor), ``duration_s``
    (the board stops by itself after it; default the scenario's, 0: never), ``no_run``,
    ``threads``.
    ``bitfile`` is accepted and ignored (the emulator carries its own firmware)."""
    unknown = set(options) - _OPTIONS
    if unknown:
        raise EmulatorError(f"sim:{target}: unknown option(s) {', '.join(sorted(unknown))} "
                            f"(known: {', '.join(sorted(_OPTIONS))})")
    path = _resolve(target)
    sc = Scenario.load(path)
    return EmulatedSession(sc, pace=options.get("pace", "realtime"),
                           duration_s=options.get("duration_s"),
                           no_run=bool(options.get("no_run", False)), bitfile=bitfile,
                           threads=options.get("threads"))


def _resolve(target: str) -> Path:
    p = Path(str(target)).expanduser()
    if p.is_file():
        return p
    # the shipped examples, also when run from another directory
    repo = Path(__file__).resolve().parents[1]
    if not p.is_absolute() and (repo / p).is_file():
        return repo / p
    if not p.is_absolute() and (repo / "examples" / p).is_file():
        return repo / "examples" / p
    raise ScenarioError(f"{target}: scenario file not found (resource sim:<scenario.toml>; "
                        "e.g. sim:examples/paper-bench.toml)")

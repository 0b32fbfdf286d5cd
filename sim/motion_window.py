"""The motion window of an emulation: samples of a motion source kept from a movable start.

The emulator computes every sensor reading and the ground truth from these samples (θ0, ω,
X, vX, Y, vY on the source's grid k·dt); a step asks for the samples it needs
(:meth:`MotionWindow.ensure`), reads them as contiguous arrays (:meth:`MotionWindow.view`) and
forgets those no later step needs (:meth:`MotionWindow.release`), so memory stays bounded over
long runs.
"""

from __future__ import annotations

import math

import numba
import numpy as np
import numpy.typing as npt

from orbitrig.sim import hermite_kernels as H
from orbitrig.sim.errors import EmulatorError
from orbitrig.sim.motion import Motion, MotionSource

FloatArray = npt.NDArray[np.float64]
# θ0 (rad), ω (rad/s), X (m), vX (m/s), Y (m), vY (m/s)
MotionColumns = tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray, FloatArray]


class MotionWindow:
    """Samples of a :class:`orbitrig.sim.motion.MotionSource` on its uniform grid k·dt, kept from a
    movable start index: θ0, ω, X, vX, Y, vY (velocities by central differences when the source
    does not give them, so a sample is usable once its successor has arrived)."""

    def __init__(self, source: MotionSource) -> None:
        self.source = source
        self.k0 = 0                      # absolute index of the first kept sample
        self.cols: list[FloatArray] = [np.empty(0) for _ in range(6)]
        self.raw_end = 0                 # samples received: [k0, raw_end)
        self.dt = float(getattr(source, "dt", 0.0) or 0.0)
        self._raw: list[FloatArray] = [np.empty(0) for _ in range(3)]
        self._raw_k0 = 0                 # absolute index of the first raw sample kept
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
            assert m.omega is not None   # a source gives velocities with ω or not at all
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

    def view(self, k_start: int, k_end: int) -> MotionColumns:
        """Contiguous arrays of samples [k_start, k_end] (inclusive): θ0, ω, X, vX, Y, vY."""
        a, b = k_start - self.k0, k_end - self.k0 + 1
        if a < 0 or b > self.cols[0].size:
            raise EmulatorError(f"motion window: samples {k_start}..{k_end} are not held "
                                f"({self.k0}..{self.usable_end - 1})")
        th, om, x, vx, y, vy = (np.ascontiguousarray(c[a:b]) for c in self.cols)
        return th, om, x, vx, y, vy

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
def motion_at_times(times: FloatArray, g0: int, dt: float, th: FloatArray, om: FloatArray,
                    x: FloatArray, vx: FloatArray, y: FloatArray, vy: FloatArray
                    ) -> tuple[FloatArray, FloatArray, FloatArray]:
    """θ0 (rad), X and Y (m) at ``times`` (s), interpolated in the window's samples that start
    at grid index ``g0`` (columns as :meth:`MotionWindow.view` gives them)."""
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
        t0, _, x0, _, y0, _ = H.motion_at(i, u - i, th, om, x, vx, y, vy, dt)
        a[k], b[k], c[k] = t0, x0, y0
    return a, b, c

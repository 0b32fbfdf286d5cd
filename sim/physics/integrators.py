"""Integrators of the reduced physics model whose state is carried from chunk to chunk: the
fixed-step ETDRK4 (``[physics].integrator = "etd4"``) and the adaptive Dormand–Prince 5(4)
(``"dopri5"``), both running in the numba kernels of :mod:`orbitrig.sim.physics.kernels`."""

from __future__ import annotations

from typing import Protocol

import numpy as np
from scipy import linalg

from orbitrig.sim.errors import IntegrationError
from orbitrig.sim.physics.kernels import dopri5, etdrk4
from orbitrig.sim.physics.model import PhysicsModel
from orbitrig.sim.physics.reduction import ReducedModel


class Stepper(Protocol):
    """What :func:`make_stepper` returns: the next output sample ``k_next``, the time reached
    ``t`` (s), accepted and rejected step counts, and ``run_to``."""

    k_next: int
    steps: int
    rejected: int

    @property
    def t(self) -> float: ...

    def run_to(self, k_last: int) -> np.ndarray: ...


class DopriStepper:
    """Integrator state carried across chunks (adaptive Dormand–Prince 5(4)): time, modal
    state, step size."""

    def __init__(self, model: PhysicsModel, red: ReducedModel, Rq: np.ndarray, Sv: np.ndarray,
                 rate_hz: float) -> None:
        self.model, self.red = model, red
        self.Rq = np.ascontiguousarray(Rq @ red.Phi)
        self.Sv = np.ascontiguousarray(Sv @ red.Phi)
        self.dt = 1.0 / rate_hz
        self.t = 0.0
        self.q = np.zeros(red.m)
        self.v = np.zeros(red.m)
        self.h = min(1e-6, red.hmax)
        self.facold = 1e-4
        self.k_next = 0            # next output sample index
        self.steps = 0
        self.rejected = 0

    def _fail(self, t: float, what: str) -> IntegrationError:
        return IntegrationError(
            f"{self.model.source}: integration failed at t = {t:.6g} s ({what}); check loads, "
            "k_b and clearances, or lower [physics].step_s / rtol")

    def run_to(self, k_last: int) -> np.ndarray:
        """Integrate up to output sample ``k_last``; returns samples k_next..k_last as rows
        [Rq·q, Sv·v]."""
        n_out = k_last - self.k_next + 1
        out = np.zeros((max(n_out, 0), self.Rq.shape[0] + self.Sv.shape[0]))
        if n_out <= 0:
            return out
        t_end = 0.0 + k_last * self.dt
        p = self.model.params
        t, h, facold, written, acc, rej, status = dopri5(
            self.t, t_end, self.q, self.v, self.h, self.facold, p.rtol, self.red.atol_q,
            self.red.atol_v, self.red.hmax, 0.0, self.dt, self.k_next, k_last, self.Rq,
            self.Sv, out, *self.red.args)
        self.steps += acc
        self.rejected += rej
        if status != 0 or written != n_out:
            raise self._fail(t, "non-finite state" if status == 1 else
                             "step size underflow" if status == 2 else "output gap")
        self.t, self.h, self.facold = t, h, facold
        self.k_next = k_last + 1
        return out


def etd_coefficients(lam: np.ndarray, dd: np.ndarray, h: float) -> tuple[np.ndarray, ...]:
    """Per-mode ETDRK4 matrices for modal equations q̈ + d q̇ + λ q = N and step h (s):
    E = e^{Lh}, E2 = e^{Lh/2} (m×2×2) and the forcing vectors Qv = (h/2)φ1(Lh/2)e2,
    F1 = h(φ1 − 3φ2 + 4φ3)e2, F2 = h(φ2 − 2φ3)e2, F3 = h(−φ2 + 4φ3)e2 (m×2), with the
    φ-functions from one exponential of an augmented matrix (Sidje, ACM TOMS 24, 1998), which
    avoids the cancellation of their closed forms for small λh."""
    m = lam.size
    E = np.zeros((m, 2, 2))
    E2 = np.zeros((m, 2, 2))
    Qv = np.zeros((m, 2))
    F = np.zeros((3, m, 2))
    for i in range(m):
        L = np.array([[0.0, 1.0], [-lam[i], -dd[i]]])
        for scale, full in ((h, True), (0.5 * h, False)):
            W = np.zeros((5, 5))
            W[:2, :2] = L * scale
            W[1, 2] = 1.0
            W[2, 3] = 1.0
            W[3, 4] = 1.0
            X = linalg.expm(W)
            phi1, phi2, phi3 = X[:2, 2], X[:2, 3], X[:2, 4]
            if full:
                E[i] = X[:2, :2]
                F[0, i] = scale * (phi1 - 3 * phi2 + 4 * phi3)
                F[1, i] = scale * (phi2 - 2 * phi3)
                F[2, i] = scale * (-phi2 + 4 * phi3)
            else:
                E2[i] = X[:2, :2]
                Qv[i] = scale * phi1
    return E, E2, Qv, F[0].copy(), F[1].copy(), F[2].copy()


class EtdStepper:
    """Integrator state carried across chunks (fixed-step ETDRK4 on the grid t_n = n h)."""

    def __init__(self, model: PhysicsModel, red: ReducedModel, Rq: np.ndarray, Sv: np.ndarray,
                 rate_hz: float) -> None:
        self.model, self.red = model, red
        self.Rq = np.ascontiguousarray(Rq @ red.Phi)
        self.Sv = np.ascontiguousarray(Sv @ red.Phi)
        self.dt = 1.0 / rate_hz
        self.h = red.step
        m = red.m
        self.q, self.v = np.zeros(m), np.zeros(m)
        self.qp, self.vp, self.ap = np.zeros(m), np.zeros(m), np.zeros(m)
        self.have_prev = False
        self.n = 0
        self.k_next = 0
        dd = np.ascontiguousarray(np.diag(red.D).copy())
        key = ("etd", red.m, self.h)
        if key not in model.cache:        # a one-off per model, like its matrices
            model.cache[key] = etd_coefficients(red.lam, dd, self.h) + (
                np.ascontiguousarray(red.D - np.diag(dd)),)
        self._args = (red.lam, dd) + model.cache[key] + red.args[2:]
        self.steps = 0
        self.rejected = 0

    @property
    def t(self) -> float:
        """Time of the integrator state (s)."""
        return self.n * self.h

    def run_to(self, k_last: int) -> np.ndarray:
        """Integrate until output sample ``k_last`` is covered; returns samples k_next..k_last
        as rows [Rq·q, Sv·v]."""
        n_out = k_last - self.k_next + 1
        out = np.zeros((max(n_out, 0), self.Rq.shape[0] + self.Sv.shape[0]))
        if n_out <= 0:
            return out
        n0 = self.n
        n, written, status = etdrk4(self.n, self.h, self.q, self.v, self.qp, self.vp, self.ap,
                                    self.have_prev, 0.0, self.dt, self.k_next, k_last, self.Rq,
                                    self.Sv, out, *self._args)
        self.steps += n - n0
        if status != 0 or written != n_out:
            raise IntegrationError(
                f"{self.model.source}: integration failed at t = {n * self.h:.6g} s "
                f"({'non-finite state' if status else 'output gap'}); lower [physics].step_s "
                "or check loads, k_b and clearances")
        self.n = n
        self.have_prev = True
        self.k_next = k_last + 1
        return out


def make_stepper(model: PhysicsModel, red: ReducedModel, Rq: np.ndarray, Sv: np.ndarray,
                 rate_hz: float) -> Stepper:
    """The integrator [physics].integrator names, from rest at the static equilibrium, writing
    the outputs Rq·q and Sv·v (physical rows) at ``rate_hz``."""
    cls = EtdStepper if model.params.integrator == "etd4" else DopriStepper
    return cls(model, red, Rq, Sv, rate_hz)

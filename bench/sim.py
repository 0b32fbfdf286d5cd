"""Speed of the shaft–bearing physics: the paper's bench at 500 rpm with a 2.8 mm inner-ring defect.

Measured in this run, on one core (BLAS and numba threads pinned to 1):

* real-time factor: simulated seconds per wall second of the default model (full finite-element
  model in modal form, ETDRK4 steps of at most 50 µs) over --duration seconds;
* speed ratio against scipy ``solve_ivp(method="RK45")`` (what the paper's ode45 does) on the
  same equations over the same --window, both at matched accuracy: the largest orbit deviation
  (x, y at the encoder plane) is at most 1 % of the orbit's peak-to-peak against a tight
  reference (scipy DOP853, rtol 1e-10). The RK45 tolerance is the loosest of a ladder that meets
  1 %; its right-hand side is the same compiled function the fast integrator uses;
* ``max_err_rel``: the default model's deviation from the reference, as that fraction.

Model building (matrices, static equilibrium, modes, the ETD coefficients) is timed apart.

    python bench/sim.py [--duration S] [--window S] [--repeat K] [--json]
"""

from __future__ import annotations

import os
import sys

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS"):
    os.environ[_var] = "1"

import time  # noqa: E402

import numpy as np  # noqa: E402
from scipy.integrate import solve_ivp  # noqa: E402

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from bench._common import best_of, parser, report  # noqa: E402
from orbitrig.fpga.rig import Rig  # noqa: E402
from orbitrig.sim.physics.kernels import modal_rhs  # noqa: E402
from orbitrig.sim.physics.model import build_model  # noqa: E402
from orbitrig.sim.physics.reduction import reduce  # noqa: E402
from orbitrig.sim.physics.simulation import simulate  # noqa: E402

RIG = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "examples",
                   "paper-bench-rig.toml")
DEFECT = {"bearing": "test", "ring": "inner", "angle_deg": 90.0, "width_m": 2.8e-3,
          "depth_m": 50e-6, "profile": "rectangular"}
RATE = 50e3
RK45_RTOLS = (1e-2, 1e-3, 1e-4, 1e-5, 1e-6, 1e-7)


def _scipy_solve(model, window: float, method: str, rtol: float, atol_scale: float):
    """Integrate the full model with scipy; returns (x, y on the output grid, nfev, wall s)."""
    red = reduce(model, model.Phi.shape[1])
    m = red.m
    a = red.args
    ub = np.zeros(red.P.shape[0])
    rb = np.zeros_like(ub)
    dummy = np.zeros(1)
    nodef = np.zeros(7)
    acc = np.zeros(m)

    def rhs(t: float, y: np.ndarray) -> np.ndarray:
        modal_rhs(t, y[:m], y[m:], acc, *a[:19], a[19], nodef, a[20], a[21], ub, rb, dummy)
        return np.concatenate((y[m:], acc))

    atol = np.concatenate((red.atol_q, red.atol_v)) * atol_scale
    t0 = time.perf_counter()
    sol = solve_ivp(rhs, (0.0, window), np.zeros(2 * m), method=method, rtol=rtol, atol=atol,
                    dense_output=True)
    wall = time.perf_counter() - t0
    if not sol.success:
        raise RuntimeError(f"{method} failed: {sol.message}")
    grid = np.arange(int(round(window * RATE)) + 1) / RATE
    xy = model.encoder_rows()[:2] @ red.Phi @ sol.sol(grid)[:m]
    return xy[0], xy[1], sol.nfev, wall


def main() -> None:
    p = parser(__doc__.splitlines()[0])
    p.add_argument("--duration", type=float, default=2.0,
                   help="simulated seconds for the real-time factor (default 2)")
    p.add_argument("--window", type=float, default=0.05,
                   help="window of the accuracy and RK45 comparison (default 0.05 s: three "
                        "passages of the defect)")
    p.add_argument("--repeat", type=int, default=3, help="best of K timed runs (default 3)")
    args = p.parse_args()
    rig = Rig.from_toml(RIG)

    t0 = time.perf_counter()
    model = build_model(rig, 500.0, DEFECT, {"output_rate_hz": RATE})
    simulate(model, 0.001)                      # compiles (or loads) the kernels, ETD setup
    build_s = time.perf_counter() - t0

    # real-time factor of the default model
    wall = best_of(lambda: simulate(model, args.duration), args.repeat)
    rtf = args.duration / wall

    # accuracy against the tight reference, and the RK45 baseline on the same equations
    xr, yr, nfev_ref, wall_ref = _scipy_solve(model, args.window, "DOP853", 1e-10, 1e-4)
    ptp = max(np.ptp(xr), np.ptp(yr))

    def err(x: np.ndarray, y: np.ndarray) -> float:
        return float(max(np.abs(x - xr).max(), np.abs(y - yr).max()) / ptp)

    fast = simulate(model, args.window)
    fast_err = err(fast.x, fast.y)
    fast_wall = best_of(lambda: simulate(model, args.window), max(5, args.repeat))
    rk = None
    for rtol in RK45_RTOLS:
        x, y, nfev, w = _scipy_solve(model, args.window, "RK45", rtol, rtol * 1e2)
        e = err(x, y)
        if e <= 0.01:
            walls = [w] + [_scipy_solve(model, args.window, "RK45", rtol, rtol * 1e2)[3]
                           for _ in range(max(0, args.repeat - 2))]
            rk = {"rtol": rtol, "err": e, "nfev": nfev, "wall": min(walls)}
            break
    if rk is None:
        raise SystemExit("RK45 did not reach 1 % on this window with rtol >= 1e-7")
    speedup = rk["wall"] / fast_wall
    results = {
        "real_time_factor": round(rtf, 3),
        "speedup_vs_rk45": round(speedup, 2),
        "max_err_rel": round(fast_err, 6),
        "rk45_err_rel": round(rk["err"], 6),
        "rk45_rtol": rk["rtol"],
        "rk45_nfev": rk["nfev"],
        "rk45_real_time_factor": round(args.window / rk["wall"], 4),
        "window_s": args.window,
        "duration_s": args.duration,
        "fast_window_wall_s": round(fast_wall, 5),
        "rk45_window_wall_s": round(rk["wall"], 4),
        "reference_nfev": nfev_ref,
        "reference_wall_s": round(wall_ref, 3),
        "build_s": round(build_s, 3),
        "n_modes": fast.meta["n_modes"],
        "steps_per_s": round(fast.meta["steps"] / args.window),
        "orbit_ptp_m": ptp,
    }
    lines = [
        f"paper bench, 500 rpm, 2.8 mm x 50 um inner-ring defect; full model, "
        f"{fast.meta['n_modes']} modes, {results['steps_per_s']} ETDRK4 steps per second",
        f"real-time factor (one core):           {rtf:8.2f}  ({args.duration:g} s in {wall:.3f} s)",
        f"speed ratio vs scipy RK45 (rtol {rk['rtol']:g}):  {speedup:8.1f}  "
        f"({args.window:g} s window: {fast_wall * 1e3:.1f} ms vs {rk['wall'] * 1e3:.0f} ms)",
        f"orbit error vs DOP853 rtol 1e-10:       {fast_err * 100:8.3f} % of peak-to-peak "
        f"(RK45: {rk['err'] * 100:.3f} %)",
        f"model build and kernel load:            {build_s:8.2f} s",
    ]
    report(results, args.json, lines)


if __name__ == "__main__":
    main()

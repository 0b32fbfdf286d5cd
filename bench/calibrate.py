"""Encoder-signature calibration against the emulator's ground truth.

The paper's bench (examples/paper-bench-healthy.toml and its defect twin paper-bench.toml: 48
pole pairs, 3 sensors at 0/120/240°, 768 edges per revolution, 500 rpm, 80 MHz capture) with the
speed fluctuation raised to 1 % RMS, emulated for --duration seconds (default 10) by the
emulator's ``generate_words`` and decoded with ``orbitrig.fpga.words.decode``; the estimates are
compared with ``/truth/signature`` after removing the mean and the once-per-revolution component
(unobservable). Figures:

* ``residual_rms_rad``: RMS over the sensors of the joint estimate's error, healthy recording;
  ``residual_rms_rad_single``, ``residual_rms_rad_defect``, ``residual_rms_rad_defect_single``;
* baseline measured in the same run: the plain synchronous average of each sensor's angle
  against a straight line in time (the "difference from a linearly increasing angle" of the
  paper's Fig. 17a), and the ratio ``improvement_vs_baseline`` of its error to the joint one;
* ``convergence``: the joint error and its stated uncertainty for the first 5 … all revolutions;
* ``runtime_s`` (joint), ``runtime_single_s``, ``baseline_runtime_s`` for the whole recording
  (best of --repeat), ``realtime_factor`` = recorded seconds / joint calibration seconds (one
  process); ``first_runtime_s``: the first joint estimate of the process (what one
  ``orbitrig calibrate`` pays: the compiled kernels loaded from numba's cache);
  ``apply_runtime_s``: the joint table applied to the healthy recording's edges
  (``angles_from_edges``, best of --repeat);
* ``physics``: the joint error on the physics model (examples/paper-study/bench.toml, the
  Timoshenko shaft on Hertz bearings) at 300 rpm, healthy and with the 2.8 mm × 20 µm
  inner-ring defect whose orbit is as large as the signature (``--no-physics`` skips it).

``--sweep`` instead measures the estimate against its Cramér–Rao bound
(:mod:`orbitrig.calibration.bound`) over rings, speeds, speed fluctuations, durations, sensor
layouts and motions, one parameter at a time around the 44-pole-pair ring of
examples/ring44.toml (``--quick``: a subset for development). Per point: ``error_rms_rad`` (the
joint error, RMS over the sensors and over ``--seeds`` emulated runs), ``crlb_rms_rad`` (the
bound, likewise), ``uncertainty_rms_rad``, their ratio ``efficiency_ratio`` (error / bound) and
``runtime_s`` (emulation and estimate); over the sweep ``worst_efficiency_ratio`` and
``sweep_runtime_s``. ``--seeds`` is 2 by default: the bound is of the mean square, and at a
point whose error sits in a few orders one run's ratio scatters by ±25 %.

    python bench/calibrate.py [--duration S] [--repeat K] [--no-physics] [--json]
    python bench/calibrate.py --sweep [--quick] [--seeds K] [--json]
"""

from __future__ import annotations

import math
import os
import re
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from bench._common import best_of, parser, report  # noqa: E402
from orbitrig.fpga.words import Edges
from orbitrig.calibration.procedure import (angles_from_edges, compare_with_truth,  # noqa: E402
                                   estimate_from_edges, make_table, signature_error)
from orbitrig.calibration.sequence import count_edges  # noqa: E402
from orbitrig.fpga import words as W  # noqa: E402
from orbitrig.sim.emulation import Emulation, generate_words  # noqa: E402
from orbitrig.sim.scenario import Scenario  # noqa: E402

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
FLUCTUATION = 0.01
#: the physics-model recordings' speed: the slowest case reported failing the period check
PHYSICS_RPM = 300.0


def scenario(name: str, duration: float) -> Scenario:
    """An example scenario with 1 % speed fluctuation and the given duration."""
    text = (EXAMPLES / name).read_text()
    text = re.sub(r"speed_fluctuation = [0-9.e-]+", f"speed_fluctuation = {FLUCTUATION}", text)
    text = re.sub(r"duration_s = [0-9.e-]+", f"duration_s = {duration}", text)
    return Scenario.from_text(text, str(EXAMPLES / name))


def beam_scenario(rpm: float, defect: tuple[float, float] | None, duration: float,
                  seed: int = 1) -> Scenario:
    """The paper study's physics-model bench at ``rpm``, healthy or with a (width, depth)
    defect on the stationary inner ring."""
    path = EXAMPLES / "paper-study" / "bench.toml"
    text = path.read_text()
    text = text.replace("speed_rpm = 500.0", f"speed_rpm = {rpm:.1f}")
    text = re.sub(r"duration_s = [0-9.e-]+", f"duration_s = {duration}", text)
    text = text.replace("\nseed = 1 ", f"\nseed = {seed} ")
    if defect is None:
        text = text[:text.index("\n[defect]")]
    else:
        text = text.replace("width_m = 2.8e-3", f"width_m = {defect[0]!r}").replace(
            "depth_m = 20e-6", f"depth_m = {defect[1]!r}")
    return Scenario.from_text(text, str(path))


def record(sc: Scenario) -> dict:
    """Words → decoded edges per sensor, the time base and the true signatures."""
    words = generate_words(sc)
    dec = W.decode(words)
    edges = {s.name: dec.edges[s.channel] for s in sc.rig.sensors}
    return {"edges": {k: Edges(v.tick, v.level, v.seq) for k, v in edges.items()},
            "start_tick": int(dec.heartbeats.tick[0]), "clock_hz": float(sc.rig.capture.clock_hz),
            "truth": Emulation(sc, truth=False).signature(), "rig": sc.rig}


def rms_over_sensors(errors: dict) -> float:
    return float(math.sqrt(np.mean([e["rms_rad"] ** 2 for e in errors.values()])))


def baseline(rec: dict) -> tuple[float, float]:
    """Plain synchronous average against a straight line in time; (error RMS, seconds)."""
    t0 = time.perf_counter()
    errs = []
    for name, e in rec["edges"].items():
        N = rec["rig"].edges_per_rev(name)
        count = count_edges(e.tick, e.level, e.seq).count
        t = (e.tick - rec["start_tick"]) / rec["clock_hz"]
        nominal = 2 * np.pi * count / N
        slope, icpt = np.polyfit(t, nominal, 1)
        resid = slope * t + icpt - nominal
        pos = np.mod(count, N)
        sa = np.bincount(pos, resid, N) / np.maximum(np.bincount(pos, minlength=N), 1)
        errs.append(signature_error(sa, rec["truth"][name]))
    dt = time.perf_counter() - t0
    return float(math.sqrt(np.mean([x["rms_rad"] ** 2 for x in errs]))), dt


def calibrate(rec: dict, method: str, t_max: float | None = None) -> tuple[object, dict, float]:
    edges = rec["edges"]
    if t_max is not None:
        limit = rec["start_tick"] + int(t_max * rec["clock_hz"])
        edges = {k: Edges(v.tick[v.tick < limit], v.level[v.tick < limit],
                               v.seq[v.tick < limit]) for k, v in edges.items()}
    t0 = time.perf_counter()
    est = estimate_from_edges(rec["rig"], edges, rec["start_tick"], rec["clock_hz"], method)
    dt = time.perf_counter() - t0
    return est, compare_with_truth(est, rec["truth"]), dt


def sweep_text(pole_pairs: int = 44, interpolation: int = 8, rpm: float = 500.0,
               fluctuation: float = 0.01, band_hz: tuple[float, float] = (0.2, 3.0),
               duration: float = 10.0, angles: tuple[float, ...] = (0.0, 120.0, 240.0),
               seed: int = 0) -> str:
    """The scenario of one sweep point (the keys of examples/ring44.toml, varied)."""
    sensors = "".join(f"[[sensor]]\nname = \"s{i}\"\nangle_deg = {a}\nchannel = {i}\n"
                      f"interpolation = {interpolation}\n"
                      + ("sensing_periods = 1\n" if interpolation % 2 else "") + "\n"
                      for i, a in enumerate(angles))
    motion = "[motion]\nmodel = \"kinematic\"\n"
    return (f"[encoder]\npole_pairs = {pole_pairs}\nradius_m = 0.040\nserial = \"SWEEP\"\n\n"
            f"{sensors}[capture]\nclock_hz = 80e6\nedge_mode = \"both\"\n\n"
            f"[run]\nduration_s = {duration}\nspeed_rpm = {rpm}\n"
            f"speed_fluctuation = {fluctuation}\nfluctuation_band_hz = [{band_hz[0]}, "
            f"{band_hz[1]}]\nseed = {seed}\n\n{motion}")


#: the sweep: (name, keywords of sweep_text or "beam" with (rpm, defect)), one parameter at a
#: time around the 44-pole-pair ring
SWEEP: list[tuple[str, dict]] = [
    ("ring44", {}),
    ("pole_pairs=24", {"pole_pairs": 24}),
    ("pole_pairs=64", {"pole_pairs": 64}),
    ("interpolation=1", {"interpolation": 1}),
    ("interpolation=16", {"interpolation": 16}),
    ("rpm=100", {"rpm": 100.0, "duration": 30.0}),
    ("rpm=1500", {"rpm": 1500.0}),
    ("fluctuation=0", {"fluctuation": 0.0}),
    ("fluctuation=5%", {"fluctuation": 0.05}),
    ("fluctuation=1% at 2-12 Hz (orders 0.24-1.4)", {"band_hz": (2.0, 12.0)}),
    ("fluctuation=1% at 14-20 Hz (orders 1.7-2.4)", {"band_hz": (14.0, 20.0)}),
    ("duration=2s", {"duration": 2.0}),
    ("duration=60s", {"duration": 60.0}),
    ("3 sensors 0/100/215", {"angles": (0.0, 100.0, 215.0)}),
    ("4 sensors 0/80/190/275", {"angles": (0.0, 80.0, 190.0, 275.0)}),
    ("5 sensors 0/60/150/200/290", {"angles": (0.0, 60.0, 150.0, 200.0, 290.0)}),
    ("paper bench, 48 pole pairs, 2.8 mm x 50 um defect", {"paper_defect": True}),
    ("beam, healthy, 300 rpm", {"beam": (300.0, None)}),
    ("beam, 2.8 mm x 20 um defect, 300 rpm", {"beam": (300.0, (2.8e-3, 20e-6))}),
]
QUICK = ("ring44", "interpolation=1", "fluctuation=5%", "3 sensors 0/100/215",
         "4 sensors 0/80/190/275", "paper bench, 48 pole pairs, 2.8 mm x 50 um defect")


def sweep_point(kw: dict, seeds: int) -> dict:
    """Error, bound and uncertainty of the joint estimate at one sweep point (RMS over the
    sensors and ``seeds`` runs)."""
    err2, crlb2, unc2 = [], [], []
    t0 = time.perf_counter()
    for seed in range(seeds):
        if "beam" in kw:
            sc = beam_scenario(kw["beam"][0], kw["beam"][1], 10.0, seed + 1)
        elif "paper_defect" in kw:
            sc = Scenario.from_text((EXAMPLES / "paper-bench.toml").read_text().replace(
                "speed_fluctuation = 0.002", f"speed_fluctuation = {FLUCTUATION}").replace(
                "\nseed = 1\n", f"\nseed = {seed + 1}\n"), str(EXAMPLES / "paper-bench.toml"))
        else:
            sc = Scenario.from_text(sweep_text(**kw, seed=seed), "sweep.toml")
        rec = record(sc)
        est, err, _ = calibrate(rec, "joint")
        err2 += [e["rms_rad"] ** 2 for e in err.values()]
        crlb2 += [float(s.crlb_rms_rad or 0.0) ** 2 for s in est.sensors.values()]
        unc2 += [float(np.mean(s.uncertainty ** 2)) for s in est.sensors.values()]
    e, b, u = (float(math.sqrt(np.mean(x))) for x in (err2, crlb2, unc2))
    return {"error_rms_rad": e, "crlb_rms_rad": b, "uncertainty_rms_rad": u,
            "efficiency_ratio": e / b if b > 0 else math.inf,
            "revolutions": est.revolutions, "runtime_s": time.perf_counter() - t0}


def run_sweep(quick: bool, seeds: int, as_json: bool) -> None:
    t0 = time.perf_counter()
    points = {}
    for name, kw in SWEEP:
        if quick and name not in QUICK:
            continue
        try:
            points[name] = sweep_point(kw, seeds)
        except Exception as exc:  # noqa: BLE001 - a point that fails is reported, not hidden
            points[name] = {"failed": f"{type(exc).__name__}: {exc}",
                            "efficiency_ratio": math.inf, "error_rms_rad": math.nan,
                            "crlb_rms_rad": math.nan, "uncertainty_rms_rad": math.nan,
                            "revolutions": 0}
    worst = max(points, key=lambda k: points[k]["efficiency_ratio"])
    results = {"points": points, "worst_efficiency_ratio": points[worst]["efficiency_ratio"],
               "worst_point": worst, "seeds": seeds, "quick": quick,
               "sweep_runtime_s": time.perf_counter() - t0}
    u = 1e6
    lines = [f"joint estimate against its Cramér–Rao bound ({seeds} run(s) per point; µrad RMS "
             "per edge, mean and order 1 removed)",
             f"  {'point':46s} {'error':>7s} {'bound':>7s} {'unc.':>7s} {'ratio':>6s} {'revs':>5s}"]
    for name, pt in points.items():
        lines.append(f"  {name:46s} {pt['error_rms_rad'] * u:7.3f} {pt['crlb_rms_rad'] * u:7.3f} "
                     f"{pt['uncertainty_rms_rad'] * u:7.3f} {pt['efficiency_ratio']:6.2f} "
                     f"{pt['revolutions']:5d}")
    lines.append(f"  worst efficiency ratio {results['worst_efficiency_ratio']:.2f} ({worst}); "
                 f"sweep {results['sweep_runtime_s']:.0f} s")
    report(results, as_json, lines)


def main() -> None:
    p = parser(__doc__.splitlines()[0])
    p.add_argument("--sweep", action="store_true",
                   help="the estimate against its bound over the sweep (see the docstring)")
    p.add_argument("--quick", action="store_true", help="with --sweep: a subset of the points")
    p.add_argument("--seeds", type=int, default=2,
                   help="with --sweep: runs per point (2; one run's ratio scatters by ±25 %%)")
    p.add_argument("--duration", type=float, default=10.0, help="emulated seconds (default 10)")
    p.add_argument("--no-physics", action="store_true", help="skip the physics-model recordings")
    p.add_argument("--repeat", type=int, default=3, help="runs per timing, best kept (3)")
    args = p.parse_args()
    if args.sweep:
        run_sweep(args.quick, max(1, args.seeds), args.json)
        return
    healthy = record(scenario("paper-bench-healthy.toml", args.duration))
    defect = record(scenario("paper-bench.toml", args.duration))
    rpm = 500.0
    est, joint, t_first = calibrate(healthy, "joint")
    _, single, _ = calibrate(healthy, "single")
    t_joint = best_of(lambda: calibrate(healthy, "joint"), args.repeat)
    t_single = best_of(lambda: calibrate(healthy, "single"), args.repeat)
    table = make_table(est, healthy["rig"])
    t_apply = best_of(lambda: angles_from_edges(healthy["rig"], healthy["edges"],
                                                healthy["start_tick"], healthy["clock_hz"],
                                                table=table), args.repeat)
    _, joint_d, _ = calibrate(defect, "joint")
    _, single_d, _ = calibrate(defect, "single")
    base, t_base = baseline(healthy)
    revs_total = int(args.duration * rpm / 60)
    conv_revs, conv_err, conv_unc = [], [], []
    for m in (5, 10, 20, 40, 80, 160, 320):
        if m > revs_total:
            break
        t_max = None if m == revs_total else (m + 1.0) * 60 / rpm
        e, err, _ = calibrate(healthy, "joint", t_max)
        conv_revs.append(e.revolutions)
        conv_err.append(rms_over_sensors(err))
        conv_unc.append(float(math.sqrt(np.mean([np.mean(s.uncertainty ** 2)
                                                 for s in e.sensors.values()]))))
    if conv_revs[-1] != est.revolutions:
        conv_revs.append(est.revolutions)
        conv_err.append(rms_over_sensors(joint))
        conv_unc.append(float(math.sqrt(np.mean([np.mean(s.uncertainty ** 2)
                                                 for s in est.sensors.values()]))))
    results = {
        "residual_rms_rad": rms_over_sensors(joint),
        "residual_rms_rad_single": rms_over_sensors(single),
        "residual_rms_rad_defect": rms_over_sensors(joint_d),
        "residual_rms_rad_defect_single": rms_over_sensors(single_d),
        "residual_rms_rad_max": max(e["rms_rad"] for e in joint.values()),
        "signature_rms_rad": float(np.mean([e["truth_rms_rad"] for e in joint.values()])),
        "baseline_residual_rms_rad": base,
        "improvement_vs_baseline": base / rms_over_sensors(joint),
        "convergence": {"revolutions": conv_revs, "residual_rms_rad": conv_err,
                        "uncertainty_rms_rad": conv_unc},
        "runtime_s": t_joint, "runtime_single_s": t_single, "baseline_runtime_s": t_base,
        "first_runtime_s": t_first, "apply_runtime_s": t_apply,
        "realtime_factor": args.duration / t_joint,
        "duration_s": args.duration, "revolutions": est.revolutions,
        "speed_fluctuation": FLUCTUATION,
    }
    if not args.no_physics:
        phys = {"speed_rpm": PHYSICS_RPM, "defect": "2.8 mm x 20 um, inner ring"}
        for key, defect in (("healthy", None), ("defect", (2.8e-3, 20e-6))):
            e, err, dt = calibrate(record(beam_scenario(PHYSICS_RPM, defect, args.duration)),
                                   "joint")
            phys[f"residual_rms_rad_{key}"] = rms_over_sensors(err)
            phys[f"residual_rms_rad_{key}_max"] = max(x["rms_rad"] for x in err.values())
            phys[f"revolutions_{key}"] = e.revolutions
            phys[f"runtime_{key}_s"] = dt
        results["physics"] = phys
    u = 1e6
    lines = [
        f"calibration on the emulator: {args.duration:g} s at 500 rpm, {FLUCTUATION:.0%} speed "
        f"fluctuation, 80 MHz, {est.revolutions} revolutions; true signature "
        f"{results['signature_rms_rad'] * u:.0f} µrad RMS",
        "  error vs truth (µrad RMS, mean and order 1 removed):",
        f"    healthy  joint {results['residual_rms_rad'] * u:.3f}   single "
        f"{results['residual_rms_rad_single'] * u:.3f}   baseline (plain average vs straight line) "
        f"{base * u:.1f}  -> {results['improvement_vs_baseline']:.0f}x better",
        f"    defect   joint {results['residual_rms_rad_defect'] * u:.3f}   single "
        f"{results['residual_rms_rad_defect_single'] * u:.3f}",
        "  convergence (joint): " + ", ".join(
            f"{r} rev {e * u:.2f} (unc {s * u:.2f})" for r, e, s in zip(conv_revs, conv_err,
                                                                         conv_unc)),
        f"  runtime: joint {t_joint:.3f} s (first of the process {t_first:.3f} s), single "
        f"{t_single:.3f} s, baseline {t_base:.3f} s, table applied {t_apply:.3f} s "
        f"({results['realtime_factor']:.1f}x real time, joint)",
    ]
    if "physics" in results:
        ph = results["physics"]
        lines.append(f"  physics model, {PHYSICS_RPM:g} rpm, {ph['revolutions_healthy']} "
                     f"revolutions: joint healthy {ph['residual_rms_rad_healthy'] * u:.3f}, "
                     f"2.8 mm x 20 µm defect {ph['residual_rms_rad_defect'] * u:.3f} µrad")
    report(results, args.json, lines)


if __name__ == "__main__":
    main()

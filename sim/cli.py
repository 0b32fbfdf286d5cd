"""``orbitrig simulate SCENARIO.toml -o motion.h5 [--plot PNG]``: the shaft–bearing physics of a
scenario (``orbitrig.sim.physics``), written to HDF5.

Registered in the ``orbitrig.commands`` entry-point group (host's CLI loads it without
importing ``sim``). The scenario is read by ``orbitrig.sim.scenario``; its ``[physics]`` table
holds the beam model's keys (``docs/reference/scenario-file.md``). The command always runs the beam
model, whatever ``[motion].model`` says.

Output file (``format = "orbitrig-motion"``, version 1, :mod:`orbitrig.sim.physics.motion_file`):
datasets ``/t`` (s), ``/theta`` (rad), ``/x``, ``/y`` (m, encoder plane, sensors' frame),
``/omega`` (rad/s); with ``--nodes`` also ``/nodes`` (n_t × n_dof, node dofs x y z θx θy θz per
node, m and rad, then the motor angle) and ``/contacts/<bearing>`` (n_t × rows × elements, N).
Root attributes: the scenario text, the model summary (JSON), fault and cage orders, speed.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

from orbitrig.sim.errors import SimError

if TYPE_CHECKING:
    from orbitrig.sim.physics.model import PhysicsModel


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add the ``simulate`` subcommand to the ``orbitrig`` parser."""
    p = sub.add_parser("simulate", help="simulate the shaft-bearing physics of a scenario",
                       description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("scenario", type=Path, help="scenario TOML (rig file + [run], [defect], "
                   "[physics], ...)")
    p.add_argument("-o", "--output", type=Path, required=True, help="HDF5 file to write")
    p.add_argument("--plot", type=Path, help="PNG with displacement, orbit and speed plots")
    p.add_argument("--duration", type=float, help="simulated seconds (default [run].duration_s)")
    p.add_argument("--speed-rpm", type=float, help="set speed (default [run].speed_rpm)")
    p.add_argument("--rate", type=float, help="output rate in Hz (default [physics]."
                   "output_rate_hz)")
    p.add_argument("--nodes", action="store_true",
                   help="also store every node's state and the elements' loads (held in "
                        "memory for the whole run)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--json", action="store_true", help="print one JSON object of the results")
    p.set_defaults(func=run)


def _emit(obj: dict[str, Any]) -> None:
    import numpy as np

    print(json.dumps(obj, default=lambda o: o.tolist() if isinstance(o, np.ndarray) else
                     o.item() if isinstance(o, np.generic) else str(o)), flush=True)


def run(args: argparse.Namespace) -> int:
    """Run the subcommand (errors are SimError subclasses, printed by the CLI as one line)."""
    import numpy as np

    from orbitrig.sim.physics.model import build_model
    from orbitrig.sim.physics.motion_file import write_motion_file
    try:
        from orbitrig.sim.scenario import Scenario
    except ImportError as exc:      # the scenario parser ships with the emulator
        raise SimError(f"orbitrig simulate needs orbitrig.sim.scenario to read {args.scenario} "
                       f"({exc})") from None

    sc = Scenario.load(args.scenario)
    if args.speed_rpm is not None:
        rpm = args.speed_rpm
    else:
        _, speeds = sc.speed_profile()
        if np.ptp(speeds) > 1e-9 * max(speeds):
            raise SimError(f"{args.scenario}: [run].speed_profile: the beam model runs at a "
                           "constant speed; give [run].speed_rpm or --speed-rpm")
        rpm = speeds[0] * 30 / math.pi
    duration = sc.duration_s if args.duration is None else args.duration
    if not (duration > 0 and math.isfinite(duration)):
        raise SimError(f"--duration must be > 0, got {duration}")
    if args.rate is not None and not args.rate > 0:
        raise SimError(f"--rate must be > 0 Hz, got {args.rate}")
    physics = dict(sc.physics or {})
    if args.rate is not None:
        physics["output_rate_hz"] = float(args.rate)
    model = build_model(sc.rig, rpm, sc.raw_defect, physics, str(args.scenario))
    summary = model.summary()
    progress = not args.no_progress and not args.json and sys.stderr.isatty()
    t0 = time.perf_counter()
    try:
        written = write_motion_file(args.output, model, duration, scenario_text=sc.rig.text,
                                    source=str(sc.source), summary=summary, nodes=args.nodes,
                                    progress=progress)
    except OSError as exc:
        raise SimError(f"{args.output}: cannot write the motion file ({exc})") from None
    wall = time.perf_counter() - t0
    result = {"output": str(args.output), "samples": written.pop("samples"),
              "duration_s": duration, "speed_rpm": rpm, "wall_s": round(wall, 3),
              "real_time_factor": round(duration / wall, 3) if wall > 0 else None,
              **written, "model": summary}
    if args.plot is not None:
        _plot(args.output, args.plot, model)
        result["plot"] = str(args.plot)
    if args.json:
        _emit(result)
    else:
        _report(result, summary)
    return 0


def _report(result: dict[str, Any], summary: dict[str, Any]) -> None:
    from rich.console import Console
    from rich.table import Table
    con = Console()
    con.print(f"[bold]orbitrig simulate[/]: {result['samples']} samples, "
              f"{result['duration_s']:g} s at {result['speed_rpm']:g} rpm in {result['wall_s']} s "
              f"(real-time factor {result['real_time_factor']}) -> {result['output']}")
    con.print(f"orbit at the encoder plane (z = {summary['encoder_position_m']:g} m): "
              f"x {result['x_ptp_m'] * 1e6:.2f} um, y {result['y_ptp_m'] * 1e6:.2f} um peak to "
              f"peak; speed {result['omega_mean_rad_s']:.3f} rad/s ± "
              f"{result['omega_ptp_rad_s'] / 2:.3f}")
    if summary["fault_order"] is not None:
        con.print(f"defect: fault order {summary['fault_order']:.4f}, cage order "
                  f"{summary['cage_order']:.4f}")
    tab = Table(title="bearings at static equilibrium")
    for col in ("bearing", "z (m)", "k_b", "force on shaft (N)", "max element load (N)",
                "loaded zone (deg)"):
        tab.add_column(col)
    for b in summary["bearings"]:
        lz = b["loaded_zone_deg"]
        tab.add_row(b["name"], f"{b['position_m']:g}", f"{b['k_b']:.3g}",
                    ", ".join(f"{v:.0f}" for v in b["static_force_n"]),
                    f"{b['max_element_load_n']:.0f}", "-" if lz is None else f"{lz:.0f}")
    con.print(tab)
    con.print("lowest linearised frequencies (Hz): "
              + ", ".join(f"{v:g}" for v in summary["lowest_frequencies_hz"]))
    if "plot" in result:
        con.print(f"plot: {result['plot']}")


def _plot(h5: Path, png: Path, model: PhysicsModel) -> None:
    import h5py
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    with h5py.File(h5, "r") as f:
        t = f["t"][:]
        sel = t >= max(0.0, t[-1] - 0.25)            # the last quarter second
        t, x, y, om = t[sel], f["x"][sel], f["y"][sel], f["omega"][sel]
    fig, ax = plt.subplots(2, 2, figsize=(11, 7))
    ax[0, 0].plot(t, x * 1e6, lw=0.8, label="x")
    ax[0, 0].plot(t, y * 1e6, lw=0.8, label="y")
    ax[0, 0].set(xlabel="t (s)", ylabel="displacement (µm)", title="encoder plane")
    ax[0, 0].legend()
    ax[0, 1].plot(x * 1e6, y * 1e6, lw=0.6)
    ax[0, 1].set(xlabel="x (µm)", ylabel="y (µm)", title="orbit")
    ax[0, 1].set_aspect("equal", adjustable="datalim")
    ax[1, 0].plot(t, om * 30 / math.pi, lw=0.8)
    ax[1, 0].set(xlabel="t (s)", ylabel="speed (rpm)", title="instantaneous speed")
    freq = model.omega / (2 * math.pi)
    ax[1, 1].bar(range(min(12, freq.size)), freq[:12])
    ax[1, 1].set(xlabel="mode", ylabel="Hz", title="linearised natural frequencies")
    fig.tight_layout()
    try:
        png.parent.mkdir(parents=True, exist_ok=True)
        fig.savefig(png, dpi=100)
    except OSError as exc:
        raise SimError(f"{png}: cannot write the plot ({exc})") from None
    finally:
        plt.close(fig)

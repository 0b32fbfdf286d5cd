"""Speed of the envelope diagnosis (fast kurtogram + squared-envelope spectrum + decisions) as
a multiple of real time.

The signal: --duration seconds (10) of one accelerometer at 50 kHz on the paper's bench
(examples/paper-bench-rig.toml's test bearing, 500 rpm): shocks at the inner-ring fault order
(6.654 per revolution) ringing a 3.5 kHz mode (Q = 20) in white noise, the shaft angle from a
constant speed. Best of --repeat runs each:

* ``fft``: one real FFT of the whole signal (scipy.fft, float64) — the baseline every ratio
  is taken against, measured in this run;
* ``kurtogram``: the fast kurtogram down to the deepest level the fault needs;
* ``envelope``: the squared envelope of the band chosen and its order spectrum;
* ``decisions``: the fault decisions on that spectrum;
* ``chain``: :func:`orbitrig.analysis.bearing_faults.envelope_diagnosis`, all of the above as
  ``orbitrig diagnose`` runs it per accelerometer.

``real_time_factor`` = duration / chain. Target: ≥ 100×.

    python bench/envelope.py [--duration S] [--repeat K] [--json]
"""

from __future__ import annotations

import math
import os
import sys
from pathlib import Path

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from bench._common import best_of, parser, peak_rss_mb, report  # noqa: E402
import numpy as np  # noqa: E402
from scipy import fft as sfft  # noqa: E402

from orbitrig.analysis.bearing_faults import (EnvelopeSettings, assess,  # noqa: E402
                                              envelope_diagnosis, fault_orders)
from orbitrig.analysis.envelope import (ShaftAngle, envelope_order_spectrum,  # noqa: E402
                                        squared_envelope)
from orbitrig.analysis.kurtogram import fast_kurtogram  # noqa: E402
from orbitrig.fpga.rig import Rig  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
FS = 50_000.0
RPM = 500.0


def signal(seconds: float, order: float, seed: int = 0) -> np.ndarray:
    """Shocks at ``order`` per revolution ringing 3.5 kHz (Q = 20) in white noise (g)."""
    n = int(seconds * FS)
    rng = np.random.default_rng(seed)
    x = 0.05 * rng.standard_normal(n)
    rate = order * RPM / 60.0
    tau = np.arange(int(0.004 * FS)) / FS
    ring = np.exp(-math.pi * 3500.0 / 20 * tau) * np.sin(2 * math.pi * 3500.0 * tau)
    for k in range(1, int(seconds * rate)):
        i0 = int(k / rate * FS)
        x[i0:i0 + tau.size] += 0.5 * (1 + 0.1 * rng.standard_normal()) * ring[: n - i0]
    return x


def main() -> None:
    p = parser(__doc__.splitlines()[0])
    p.add_argument("--duration", type=float, default=10.0, help="seconds of signal (10)")
    p.add_argument("--repeat", type=int, default=5, help="runs per stage, best kept (5)")
    args = p.parse_args()
    bearing = Rig.from_toml(ROOT / "examples" / "paper-bench-rig.toml").test_bearing()
    assert bearing is not None
    orders = fault_orders(bearing)
    x = signal(args.duration, orders["inner"])
    angle = ShaftAngle.constant(RPM / 60.0, 0.0, args.duration)
    settings = EnvelopeSettings()
    min_bw = settings.min_band_factor * max(orders.values()) * RPM / 60.0

    fft_s = best_of(lambda: sfft.rfft(x), args.repeat)
    kurt_s = best_of(lambda: fast_kurtogram(x, FS, settings.max_level, min_bandwidth_hz=min_bw),
                     args.repeat)
    k = fast_kurtogram(x, FS, settings.max_level, min_bandwidth_hz=min_bw)
    max_order = (settings.n_harmonics + 0.5) * max(orders.values()) + 2.0

    def envelope() -> object:
        env = squared_envelope(x, FS, k.band_hz)
        return envelope_order_spectrum(env, angle, max_order, settings.segment_revs)

    env_s = best_of(envelope, args.repeat)
    spec = envelope_order_spectrum(squared_envelope(x, FS, k.band_hz), angle, max_order)
    dec_s = best_of(lambda: assess(spec, orders, settings), args.repeat)
    chain_s = best_of(lambda: envelope_diagnosis(x, FS, angle, bearing, "acc"), args.repeat)
    r = envelope_diagnosis(x, FS, angle, bearing, "acc")
    called = [e.fault for e in r.faults]
    res = {"duration_s": args.duration, "rate_hz": FS, "samples": int(x.size),
           "fft_s": fft_s, "kurtogram_s": kurt_s, "envelope_s": env_s, "decisions_s": dec_s,
           "chain_s": chain_s, "chain_over_fft": chain_s / fft_s,
           "real_time_factor": args.duration / chain_s,
           "band_hz": list(r.band_hz), "faults": called, "peak_rss_mb": peak_rss_mb(),
           "load_average_1min": os.getloadavg()[0]}
    report(res, args.json, [
        f"{args.duration:g} s of one accelerometer at {FS / 1e3:g} kHz ({x.size} samples), "
        f"inner-ring shocks at order {orders['inner']:.3f}, {RPM:g} rpm",
        f"  fft (baseline)   {fft_s * 1e3:8.1f} ms",
        f"  kurtogram        {kurt_s * 1e3:8.1f} ms",
        f"  envelope         {env_s * 1e3:8.1f} ms",
        f"  decisions        {dec_s * 1e3:8.1f} ms",
        f"  chain            {chain_s * 1e3:8.1f} ms  = {chain_s / fft_s:.1f} x the FFT",
        f"  real time factor {args.duration / chain_s:8.0f} x  (target >= 100)",
        f"  band {r.band_hz[0]:.0f}-{r.band_hz[1]:.0f} Hz; called: {', '.join(called) or 'none'}"
        f"; load average {os.getloadavg()[0]:.1f}",
    ])


if __name__ == "__main__":
    main()

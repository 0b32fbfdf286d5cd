"""Real-time factor of the emulated sbRIO's word-stream generation, where the time goes, the
capture model alone as the baseline, and memory over a one-hour stream.

    .venv/bin/python bench/emulate.py [--json] [--seconds 30] [--hour-s 3600]

Scenario: ``examples/paper-bench.toml`` (kinematic motion, 500 rpm, 3 angle sensors with 768
edges per revolution each, 2 probes at 50 kHz: about 119 000 words/s). Figures:

* ``real_time_factor``: emulated seconds per CPU second of the whole chain (motion, sensor
  models, exact crossing times, pins, probes, the capture model), best of ``--repeat`` runs;
  ``real_time_factor_wall`` the same against wall time (the machine may be shared);
* ``stage_ms_per_s``: CPU milliseconds per emulated second in each stage (measured on one
  thread; the emulator computes the sensors and probes of a step on a small thread pool);
* ``model_only_real_time_factor``: the capture model fed the very same pin changes and ADC codes,
  precomputed (the baseline); ``vs_model_only`` = real_time_factor / that;
* ``peak_rss_mb_1h``, ``rss_mb``: resident memory over a ``--hour-s`` stream read through the
  emulated Session in fast pacing (the host's way), with ``rss_growth_mb`` from the first to the
  last sample;
* ``stream_sha256_2s``: SHA-256 of the first two seconds of words, and ``stream_matches_pinned``
  whether it is the digest recorded before the generation kernels were optimised (the same one
  ``tests/sim/test_stream_pinned.py`` checks; recorded on x86-64 Linux, another platform's libm
  may differ in the last bit of a sine).

With ``--json`` the last line is one JSON object of these results.
"""

from __future__ import annotations

import hashlib
import sys
import time
from collections import defaultdict
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from bench._common import parser, peak_rss_mb, report  # noqa: E402
from orbitrig.fpga.model import AnalogInput, CaptureModel  # noqa: E402
from orbitrig.fpga.registers import DMA_FIFO_NAME  # noqa: E402
from orbitrig.sim import crossing_kernels as S  # noqa: E402
from orbitrig.sim import emulation as EM  # noqa: E402
from orbitrig.sim import kinematic as KM  # noqa: E402
from orbitrig.sim import probes as PR  # noqa: E402
from orbitrig.sim.emulated_session import EmulatedSession  # noqa: E402
from orbitrig.sim.scenario import Scenario  # noqa: E402

SCENARIO = ROOT / "examples" / "paper-bench.toml"
STEP_S = 0.5
# SHA-256 of generate_words(paper bench, 2 s), recorded before the kernels were optimised
PINNED_SHA256_2S = "8d6699ab18fe14251cbde685ab578e91266de93264dcd201c95910c079f8584b"


def _rss_mb() -> float:
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0
    return float("nan")


def _run(sc: Scenario, seconds: float, record: bool = False, threads: int | None = None
         ) -> tuple[float, float, int, list]:
    """One generation run; returns (cpu s of every thread, wall s, words, recorded stimulus)."""
    em = EM.Emulation(sc, truth=False, threads=threads)
    em.arm(sc.rig.core_registers())
    end = int(seconds * em.clock)
    step = int(STEP_S * em.clock)
    stim: list = []
    if record:
        orig = em.model.advance

        def spy(until, digital=(), analog=(), blocked=None, credit=None):
            fires = em.model.fire_ticks(until)
            codes = [a(fires) if a is not None else None for a in analog]
            stim.append((until, [np.array(d) for d in digital], fires, codes))
            return orig(until, digital, analog, blocked, credit)
        em.model.advance = spy
    c0, w0 = time.process_time(), time.perf_counter()
    n = 0
    while em.now < end:
        n += em.advance(min(em.now + step, end)).size
    n += em.finish().size
    return time.process_time() - c0, time.perf_counter() - w0, n, stim


def _stages(sc: Scenario, seconds: float) -> dict[str, float]:
    """CPU ms per emulated second in each stage (wrapping the stage functions)."""
    acc: dict[str, float] = defaultdict(float)

    def wrap(owner, name, label):
        fn = getattr(owner, name)

        def timed(*a, **k):
            t = time.process_time()
            try:
                return fn(*a, **k)
            finally:
                acc[label] += time.process_time() - t
        setattr(owner, name, timed)
        return fn

    saved = [(S, "track", wrap(S, "track", "sensor tracking (exact crossings)")),
             (S, "material_angles", wrap(S, "material_angles", "sensor geometry (Eq. 11)")),
             (KM.KinematicMotion, "samples",
              wrap(KM.KinematicMotion, "samples", "kinematic motion")),
             (PR.ProbeBank, "_compute", wrap(PR.ProbeBank, "_compute", "probes (ADC codes)")),
             (CaptureModel, "advance", wrap(CaptureModel, "advance", "capture model + probes"))]
    try:
        cpu, _, _, _ = _run(sc, seconds, threads=1)      # one thread: stages add up
    finally:
        for owner, name, fn in saved:
            setattr(owner, name, fn)
    out = {k: 1e3 * v / seconds for k, v in acc.items()}
    out["capture model"] = out.pop("capture model + probes") - out["probes (ADC codes)"]
    out["emulator glue (pins, buffers, numpy)"] = 1e3 * cpu / seconds - sum(out.values())
    return {k: round(v, 3) for k, v in out.items()}


def _model_only(sc: Scenario, stim: list, seconds: float) -> float:
    """CPU seconds of the capture model alone on the recorded stimulus."""
    cfg = sc.core_config()
    prepared = []
    for until, digital, fires, codes in stim:
        analog = [AnalogInput(fires, c.astype(np.int16)) if c is not None else None for c in codes]
        prepared.append((until, digital, analog))
    best = float("inf")
    for _ in range(2):
        m = CaptureModel(cfg)
        m.arm(sc.rig.core_registers(), EM.Emulation(sc, truth=False).initial_levels())
        c0 = time.process_time()
        for until, digital, analog in prepared:
            m.advance(until, digital, analog)
        m.drain()
        best = min(best, time.process_time() - c0)
    return best


def _hour(sc: Scenario, seconds: float) -> dict:
    """A long stream through the Session (fast pacing) with RSS samples."""
    s = EmulatedSession(sc, pace="fast", duration_s=seconds)
    for k, v in sc.rig.core_registers().items():
        s.registers[k].write(v)
    fifo = s.fifos[DMA_FIFO_NAME]
    fifo.stop()
    fifo.configure(sc.rig.capture.host_fifo_depth)
    fifo.start()
    s.registers["Arm"].write(1)
    rss: dict[str, float] = {}
    marks = sorted({60.0, 600.0, 1800.0, seconds} | {m for m in (10.0,) if m < seconds})
    words = 0
    c0, w0 = time.process_time(), time.perf_counter()
    clock = s.emulation.clock
    while True:
        rem = fifo.read(0, 0).elements_remaining
        if rem == 0:
            if not s.registers["Armed"].read():
                break
            rem = 1
        words += fifo.read(min(rem, 1 << 17), 1000).data.size
        s.truth.drain()
        t_emu = s.emulation.now / clock
        while marks and t_emu >= marks[0] - 1e-9:
            rss[f"{marks.pop(0):g}s"] = round(_rss_mb(), 1)
    s.close()
    cpu, wall = time.process_time() - c0, time.perf_counter() - w0
    vals = list(rss.values())
    return {"seconds": seconds, "words": words, "cpu_s": round(cpu, 2), "wall_s": round(wall, 2),
            "rss_mb": rss, "rss_growth_mb": round(vals[-1] - vals[0], 1) if vals else 0.0,
            "peak_rss_mb": round(peak_rss_mb(), 1)}


def _digest(sc: Scenario, seconds: float) -> str:
    """SHA-256 of the little-endian words of the first ``seconds`` of the stream."""
    words = EM.generate_words(sc, seconds)
    return hashlib.sha256(np.ascontiguousarray(words, dtype="<u8").tobytes()).hexdigest()


def main() -> int:
    ap = parser(__doc__.split("\n\n")[0])
    ap.add_argument("--seconds", type=float, default=30.0, help="emulated seconds per run")
    ap.add_argument("--repeat", type=int, default=2, help="runs; the best counts")
    ap.add_argument("--hour-s", type=float, default=3600.0,
                    help="length of the memory run (emulated s; 0 skips it)")
    args = ap.parse_args()
    sc = Scenario.load(SCENARIO)
    _run(sc, 0.3)                                  # compile / load the numba caches
    runs = [_run(sc, args.seconds, record=(k == 0)) for k in range(max(args.repeat, 1))]
    cpu = min(r[0] for r in runs)
    wall = min(r[1] for r in runs)
    words = runs[0][2]
    stages = _stages(sc, min(args.seconds, 10.0))
    model_cpu = _model_only(sc, runs[0][3], args.seconds)
    runs[0][3].clear()
    out = {
        "scenario": str(SCENARIO.relative_to(ROOT)), "emulated_s": args.seconds,
        "words_per_s": round(words / args.seconds),
        "real_time_factor": round(args.seconds / cpu, 1),
        "real_time_factor_wall": round(args.seconds / wall, 1),
        "model_only_real_time_factor": round(args.seconds / model_cpu, 1),
        "vs_model_only": round(model_cpu / cpu, 3),
        "stage_ms_per_s": stages,
    }
    out["stream_sha256_2s"] = _digest(sc, 2.0)
    out["stream_matches_pinned"] = out["stream_sha256_2s"] == PINNED_SHA256_2S
    lines = [f"paper bench, {args.seconds:g} s emulated, {out['words_per_s']} words/s",
             f"  real-time factor  {out['real_time_factor']:8.1f}x CPU   "
             f"{out['real_time_factor_wall']:8.1f}x wall   (target >= 100x)",
             f"  capture model alone on the same stimulus: {out['model_only_real_time_factor']}x "
             f"(the whole chain runs at {out['vs_model_only']:.2f} of it)",
             "  CPU ms per emulated second:"]
    lines += [f"    {k:40s} {v:7.3f}" for k, v in sorted(stages.items(), key=lambda kv: -kv[1])]
    lines.append(f"  first 2 s of words: SHA-256 {out['stream_sha256_2s'][:16]}… "
                 + ("= the pinned digest" if out["stream_matches_pinned"]
                    else "DIFFERS from the pinned digest"))
    if args.hour_s > 0:
        h = _hour(sc, args.hour_s)
        out.update({"hour_run": h, "peak_rss_mb_1h": h["peak_rss_mb"]})
        lines.append(f"  {h['seconds']:g} s stream through the Session (fast): {h['words']} words "
                     f"in {h['wall_s']} s wall ({h['cpu_s']} s CPU); RSS {h['rss_mb']} MB, peak "
                     f"{h['peak_rss_mb']} MB, growth {h['rss_growth_mb']} MB")
    report(out, args.json, lines)
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""Stimuli for the HDL equivalence tests: directed scenarios and seeded random ones.

Every scenario is a function ``(config, rng) -> list[Stimulus]``; the stimuli of one scenario
run back to back on the same simulated core (each one arms it afresh, so re-arming is exercised
too). Pure numpy and ``orbitrig.fpga.model``: the pytest side imports this module without a
simulator to check that each scenario really provokes what its name promises.
"""

from __future__ import annotations

import json
import zlib
from collections.abc import Callable
from pathlib import Path

import numpy as np

import orbitrig.fpga
from orbitrig.fpga.model import AnalogInput, CoreConfig, Stimulus

VECTOR = Path(orbitrig.fpga.__file__).resolve().parent / "vectors" / "worked_example.json"

Scenario = Callable[[CoreConfig, np.random.Generator], list[Stimulus]]


def worked_example() -> tuple[CoreConfig, Stimulus, np.ndarray]:
    """The conformance vector of fpga/SPEC.md section 10: config, stimulus and its words."""
    v = json.loads(VECTOR.read_text())
    s = v["stimulus"]
    stim = Stimulus(
        n_cycles=s["n_cycles"], digital=[np.asarray(c, np.int64) for c in s["digital"]],
        initial_levels=s["initial_levels"],
        analog=[AnalogInput(np.asarray(a["ticks"], np.int64), np.asarray(a["codes"], np.int64))
                for a in s["analog"]],
        ready=np.asarray(s["blocked"], np.int64).reshape(-1, 2), registers=s["registers"],
        writes=[tuple(w) for w in s["writes"]])
    return CoreConfig(**v["config"]), stim, np.asarray([int(x, 16) for x in v["words"]], np.uint64)


# --- building blocks -------------------------------------------------------------------------
def _random_analog(rng: np.random.Generator, cfg: CoreConfig, n_cycles: int,
                   every: int = 5) -> list[AnalogInput]:
    """Port values that change every few cycles, over the whole int16 range."""
    out = []
    for _ in range(cfg.n_analog):
        ticks = np.unique(rng.integers(0, n_cycles, max(1, n_cycles // every)))
        out.append(AnalogInput(ticks, rng.integers(-32768, 32768, ticks.size)))
    return out


def _random_changes(rng: np.random.Generator, n_cycles: int, count: int,
                    start: int = 0) -> np.ndarray:
    return np.unique(rng.integers(start, n_cycles, count)).astype(np.int64)


def _all_on(cfg: CoreConfig) -> dict:
    return {"ChannelEnable": (1 << cfg.n_digital) - 1, "EdgeMode": (1 << (2 * cfg.n_digital)) - 1,
            "AnalogEnable": (1 << cfg.n_analog) - 1}


def _levels(rng: np.random.Generator, cfg: CoreConfig) -> list[int]:
    return [int(x) for x in rng.integers(0, 2, cfg.n_digital)]


def pulse_train(lengths: list[int], start: int, gap: int) -> np.ndarray:
    """Change cycles of pulses of the given lengths (cycles), `gap` cycles apart."""
    t = start
    out = []
    for n in lengths:
        out += [t, t + n]
        t += n + gap
    return np.asarray(out, np.int64)


# --- directed scenarios ----------------------------------------------------------------------
def simultaneous_edges(cfg: CoreConfig, rng: np.random.Generator) -> list[Stimulus]:
    """Every channel changes in the same cycles, with mixed polarities: same-cycle arbitration in
    channel order, and (with a small FIFO or back-pressure) several drops in one cycle."""
    out = []
    for g, spacing, p_ready in ((2, 7, 1.0), (1, 3, 0.6), (4, 4, 0.35)):
        n = 900
        chg = np.arange(11, n - 20, spacing, dtype=np.int64)
        regs = {"GlitchFilterTicks": g, "AnalogPeriodTicks": 40, "HeartbeatPeriodTicks": 150,
                "TimestampPreload": int(rng.integers(0, 1 << 20)), **_all_on(cfg)}
        ready = None if p_ready >= 1 else rng.random(n + 400) < p_ready
        out.append(Stimulus(n, [chg.copy() for _ in range(cfg.n_digital)], _levels(rng, cfg),
                            _random_analog(rng, cfg, n), ready, regs))
    return out


def glitch_threshold(cfg: CoreConfig, rng: np.random.Generator) -> list[Stimulus]:
    """Pulses of G-1, G and G+1 cycles, high and low, for several G (0 acts as 1); then random
    pulses around G while G itself changes, also in the middle of a qualification."""
    out = []
    for g in (0, 1, 2, 3, 5, 9):
        ge = max(1, g)
        lengths = [n for n in (ge - 1, ge, ge + 1) if n > 0] * 3
        # gaps long enough that the output keeps up (no drops): the filter alone decides
        chg = pulse_train(lengths, 10, max(ge + 3, 4 * cfg.n_digital))
        n = int(chg[-1]) + 3 * cfg.n_digital + 3 * ge + 20
        # channels staggered by 3 cycles: two edges of one channel in consecutive cycles (G = 1)
        # are written before the next channel's arrive
        digital = [chg + 3 * k for k in range(cfg.n_digital)]
        levels = [k % 2 for k in range(cfg.n_digital)]
        regs = {"GlitchFilterTicks": g, "AnalogPeriodTicks": 0, "HeartbeatPeriodTicks": 0,
                **_all_on(cfg)}
        out.append(Stimulus(n, digital, levels, [None] * cfg.n_analog, None, regs))
    n = 1500
    digital = []
    for _ in range(cfg.n_digital):
        # levels lasting 1..8 cycles: around every G the writes below choose
        chg = 5 + np.cumsum(rng.integers(1, 9, n // 4))
        digital.append(chg[chg < n].astype(np.int64))
    writes = [(int(c), "GlitchFilterTicks", int(rng.integers(0, 8)))
              for c in np.sort(rng.integers(1, n, 60))]
    regs = {"GlitchFilterTicks": 3, "AnalogPeriodTicks": 97, "HeartbeatPeriodTicks": 400,
            **_all_on(cfg)}
    out.append(Stimulus(n, digital, _levels(rng, cfg), _random_analog(rng, cfg, n), None, regs,
                        writes))
    return out


def _burst_digital(cfg: CoreConfig, n: int, windows: list[tuple[int, int]], step: int):
    out = []
    for k in range(cfg.n_digital):
        chg = np.concatenate([np.arange(a + k % step, b, step) for a, b in windows])
        out.append(np.unique(chg[chg < n]).astype(np.int64))
    return out


def fifo_bursts(cfg: CoreConfig, rng: np.random.Generator) -> list[Stimulus]:
    """Bursts that fill the FIFO under several back-pressure patterns: a long stall, one ready
    cycle in four, sparse random ready, one ready block of D cycles in four, a host that reads
    nothing until the run ends, and every source firing every cycle."""
    d = cfg.fifo_depth
    stall = 2 * d + 150                       # long enough to fill any FIFO depth
    n = 3 * d + 900
    windows = [(50, 50 + stall + 200), (n - 300, n - 100)]
    patterns = {
        "stall": np.asarray([[100, 100 + stall]], np.int64),
        "one_in_four": np.arange(n + 6 * d + 400) % 4 == 0,
        "sparse": rng.random(n + 6 * d + 400) < 0.25,
        "blocks": (np.arange(n + 6 * d + 400) // max(2, d)) % 4 == 0,
        "late": np.asarray([[0, n + 40]], np.int64),
    }
    out = []
    for name, ready in patterns.items():
        # a stalled or absent host meets bursts beyond the output's one word per cycle; the
        # other patterns (a quarter of the cycles ready) meet about 0.75 words per
        # cycle, so words keep flowing between the drops
        dense = name in ("stall", "late")
        step = 2 if dense else 2 * cfg.n_digital
        period = 3 if dense else 4 * cfg.n_analog + 1
        regs = {"GlitchFilterTicks": 1, "AnalogPeriodTicks": period, "HeartbeatPeriodTicks": 64,
                "TimestampPreload": int(rng.integers(0, 1 << 36)), **_all_on(cfg)}
        writes = [(n // 2, "ClearOverflow", 1)] if name == "sparse" else []
        out.append(Stimulus(n, _burst_digital(cfg, n, windows, step), _levels(rng, cfg),
                            _random_analog(rng, cfg, n, 2), ready, regs, writes))
    # every source at its highest rate: a sample and a heartbeat every cycle, edges every
    # cycle G allows; most heartbeats then meet a full pending register and are discarded
    n = 1200
    regs = {"GlitchFilterTicks": 1, "AnalogPeriodTicks": 1, "HeartbeatPeriodTicks": 1,
            **_all_on(cfg)}
    writes = [(400, "HeartbeatPeriodTicks", 2), (800, "AnalogPeriodTicks", 2)]
    out.append(Stimulus(n, _burst_digital(cfg, n, [(20, n - 50)], 1), _levels(rng, cfg),
                        _random_analog(rng, cfg, n, 1), rng.random(n + 6 * d + 400) < 0.7,
                        regs, writes))
    return out


def counter_wrap(cfg: CoreConfig, rng: np.random.Generator) -> list[Stimulus]:
    """T preloaded just below 2^36 (the overflow word's short time), 2^40 (event words) and
    2^60 (the counter itself): edges, samples, heartbeats and drops across each wrap."""
    out = []
    d = cfg.fifo_depth
    for bits in (36, 40, 60):
        n = 1200 + 3 * d
        # a stall that fills the FIFO, with the wrap inside the dropped range that follows
        # (at about half a word per cycle the FIFO is full some 2 D cycles into the stall)
        blocked = np.asarray([[150, 150 + 3 * d + 500]], np.int64)
        pre = (1 << bits) - (150 + 5 * d // 2 + 300 + int(rng.integers(0, 50)))
        # about half a word per cycle offered: the FIFO drains again after the stall
        digital = [_random_changes(rng, n, n // (10 * cfg.n_digital)) for _ in range(cfg.n_digital)]
        regs = {"GlitchFilterTicks": 2, "AnalogPeriodTicks": 2 * cfg.n_analog + 2,
                "HeartbeatPeriodTicks": 90,
                "TimestampPreload": pre, **_all_on(cfg)}
        out.append(Stimulus(n, digital, _levels(rng, cfg), _random_analog(rng, cfg, n), blocked,
                            regs))
    return out


def register_changes(cfg: CoreConfig, rng: np.random.Generator) -> list[Stimulus]:
    """Every live register changes while running: G, channel enables, edge modes, analog
    enables, analog and heartbeat periods (to and from 0), and ClearOverflow pulses."""
    out = []
    for _ in range(2):
        n = 2500
        digital = [_random_changes(rng, n, 150) for _ in range(cfg.n_digital)]
        limits = {"GlitchFilterTicks": 7, "ChannelEnable": 1 << 16, "EdgeMode": 1 << 32,
                  "AnalogEnable": 1 << 16, "AnalogPeriodTicks": 25, "HeartbeatPeriodTicks": 120}
        writes = []
        for c in np.sort(rng.integers(0, n, 70)):
            name = str(rng.choice(list(limits)))
            v = int(rng.integers(0, limits[name]))
            if name.endswith("PeriodTicks") and rng.random() < 0.25:
                v = 0
            writes.append((int(c), name, v))
        writes += [(int(c), "ClearOverflow", 1) for c in rng.integers(0, n, 4)]
        regs = {"GlitchFilterTicks": 2, "AnalogPeriodTicks": 0, "HeartbeatPeriodTicks": 0,
                "TimestampPreload": int(rng.integers(0, 1 << 60))}
        ready = rng.random(n + 2000) < 0.5
        out.append(Stimulus(n, digital, _levels(rng, cfg), _random_analog(rng, cfg, n), ready,
                            regs, writes))
    return out


def random_stimulus(cfg: CoreConfig, rng: np.random.Generator, n_cycles: int = 2500) -> Stimulus:
    """Everything random: pins, analog codes, back-pressure, registers at arm and live writes."""
    n = n_cycles
    digital = [_random_changes(rng, n, int(rng.integers(0, 160))) for _ in range(cfg.n_digital)]
    p = float(rng.choice([0.15, 0.5, 0.9, 1.0]))
    ready = rng.random(n + 4 * cfg.fifo_depth + 1000) < p
    regs = {"GlitchFilterTicks": int(rng.integers(0, 6)),
            "AnalogPeriodTicks": int(rng.integers(0, 40)),
            "HeartbeatPeriodTicks": int(rng.integers(0, 300)),
            # mostly everything on, sometimes any bit pattern (bits beyond N and M included)
            "ChannelEnable": int(rng.integers(0, 1 << 16)) if rng.random() < 0.3 else 0xFFFF,
            "EdgeMode": int(rng.integers(0, 1 << 32)) if rng.random() < 0.3 else 0xFFFFFFFF,
            "AnalogEnable": int(rng.integers(0, 1 << 16)) if rng.random() < 0.3 else 0xFFFF,
            "TimestampPreload": int(rng.choice([0, int(rng.integers(0, 1 << 60)),
                                                (1 << 40) - 700, (1 << 60) - 900]))}
    limits = {"GlitchFilterTicks": 8, "ChannelEnable": 1 << 16, "EdgeMode": 1 << 32,
              "AnalogEnable": 1 << 16, "AnalogPeriodTicks": 30, "HeartbeatPeriodTicks": 200}
    writes = []
    for _ in range(int(rng.integers(0, 8))):
        name = str(rng.choice(list(limits)))
        writes.append((int(rng.integers(0, n)), name, int(rng.integers(0, limits[name]))))
    if rng.random() < 0.4:
        writes.append((int(rng.integers(0, n)), "ClearOverflow", 1))
    return Stimulus(n, digital, _levels(rng, cfg), _random_analog(rng, cfg, n), ready, regs,
                    writes)


def random_runs(cfg: CoreConfig, rng: np.random.Generator) -> list[Stimulus]:
    """Two random runs (the second also checks that arming resets everything)."""
    return [random_stimulus(cfg, rng), random_stimulus(cfg, rng, 1500)]


def rearm_over_a_full_fifo(cfg: CoreConfig, rng: np.random.Generator) -> list[Stimulus]:
    """A run that ends with the host stalled (FIFO, pending registers and drops full), then a
    second run armed over it with the host ready from cycle 0: arming must empty everything,
    and no stale word may leave in the arming cycle."""
    n = 400 + 2 * cfg.fifo_depth
    first = Stimulus(n, [_random_changes(rng, n, 40) for _ in range(cfg.n_digital)],
                     _levels(rng, cfg), _random_analog(rng, cfg, n),
                     np.asarray([[60, n + 1000]], np.int64),
                     {"GlitchFilterTicks": 1, "AnalogPeriodTicks": 3, "HeartbeatPeriodTicks": 50,
                      **_all_on(cfg)})
    m = 600
    second = Stimulus(m, [_random_changes(rng, m, 30) for _ in range(cfg.n_digital)],
                      _levels(rng, cfg), _random_analog(rng, cfg, m), None,
                      {"GlitchFilterTicks": 2, "AnalogPeriodTicks": 20, "HeartbeatPeriodTicks": 100,
                       "TimestampPreload": int(rng.integers(0, 1 << 60)), **_all_on(cfg)})
    return [first, second]


SCENARIOS: dict[str, Scenario] = {
    "simultaneous_edges": simultaneous_edges,
    "glitch_threshold": glitch_threshold,
    "fifo_bursts": fifo_bursts,
    "counter_wrap": counter_wrap,
    "register_changes": register_changes,
    "random_runs": random_runs,
}


def scenario_rng(name: str, seed: int) -> np.random.Generator:
    """The generator of one scenario and seed: the same stimuli in pytest and in the simulator."""
    return np.random.default_rng([seed, zlib.crc32(name.encode())])

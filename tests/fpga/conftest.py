"""Stimulus builders shared by the capture-core tests."""

from __future__ import annotations

import numpy as np

from orbitrig.fpga.model import AnalogInput, CoreConfig, Stimulus

LIVE = ("GlitchFilterTicks", "ChannelEnable", "EdgeMode", "AnalogPeriodTicks",
        "HeartbeatPeriodTicks", "AnalogEnable")


def random_stimulus(rng: np.random.Generator, n_cycles: int = 3000, n_digital: int = 3,
                    n_analog: int = 2, fifo_depth: int | None = None,
                    writes: bool = True) -> tuple[CoreConfig, Stimulus]:
    """A random but valid stimulus exercising filter, arbitration, back-pressure and overflow."""
    d = int(fifo_depth or rng.choice([2, 3, 8, 64]))
    cfg = CoreConfig(n_digital, n_analog, 80_000_000, d)
    dig = [np.unique(rng.integers(0, n_cycles, rng.integers(0, 80))) for _ in range(n_digital)]
    an = [AnalogInput(np.arange(0, n_cycles, 7),
                      rng.integers(-32768, 32768, len(range(0, n_cycles, 7))))
          for _ in range(n_analog)]
    ready = rng.random(n_cycles + 200) < rng.choice([0.2, 0.5, 0.9, 1.0])
    regs = {"GlitchFilterTicks": int(rng.integers(0, 6)),
            "AnalogPeriodTicks": int(rng.integers(0, 40)),
            "HeartbeatPeriodTicks": int(rng.integers(0, 300)),
            "TimestampPreload": int(rng.choice([0, (1 << 40) - 500, (1 << 60) - 1000]))}
    wr = []
    if writes:
        limits = {"GlitchFilterTicks": 8, "ChannelEnable": 1 << n_digital,
                  "EdgeMode": 1 << (2 * n_digital), "AnalogPeriodTicks": 30,
                  "HeartbeatPeriodTicks": 200, "AnalogEnable": 1 << n_analog}
        for _ in range(int(rng.integers(0, 5))):
            name = str(rng.choice(LIVE))
            wr.append((int(rng.integers(0, n_cycles)), name, int(rng.integers(0, limits[name]))))
        if rng.random() < 0.3:
            wr.append((int(rng.integers(0, n_cycles)), "ClearOverflow", 1))
    levels = [int(x) for x in rng.integers(0, 2, n_digital)]
    return cfg, Stimulus(n_cycles, dig, levels, an, ready, regs, wr)

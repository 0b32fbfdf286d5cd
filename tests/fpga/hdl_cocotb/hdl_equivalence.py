"""cocotb tests: the VHDL capture core delivers, bit for bit, the words of
``orbitrig.fpga.model.CaptureModel(config).run(stimulus)`` for the same stimulus.

Run by ``tests/fpga/test_hdl.py`` (which builds the core with GHDL and picks the tests and the
seeds per build); the build's generics are read back from the core's indicators.
Environment: ``ORBITRIG_HDL_SEEDS`` (comma-separated seeds of the seeded scenarios, default 0).
"""

from __future__ import annotations

import os

import cocotb
import numpy as np
from hdl_bench import CoreBench, compare, port_name
from hdl_scenarios import SCENARIOS, rearm_over_a_full_fifo, scenario_rng, worked_example

from orbitrig.fpga.model import CaptureModel
from orbitrig.fpga.registers import register_map

SEEDS = [int(s) for s in os.environ.get("ORBITRIG_HDL_SEEDS", "0").split(",") if s.strip()]


async def _run_scenario(dut, name: str) -> None:
    bench = CoreBench(dut)
    await bench.start()
    cfg = bench.config()
    problems: list[str] = []
    runs = 0
    for seed in SEEDS:
        for i, stim in enumerate(SCENARIOS[name](cfg, scenario_rng(name, seed))):
            got = await bench.run(cfg, stim)
            problems += compare(f"{name} seed {seed} run {i}", cfg, stim, got)
            runs += 1
            dut._log.info("%s seed %d run %d: %d words over %d cycles", name, seed, i,
                          got.words.size, got.cycles)
    bench.stop()
    assert runs > 0, f"{name}: no stimulus ran (ORBITRIG_HDL_SEEDS is empty)"
    assert not problems, "\n".join(problems)


@cocotb.test()
async def identity_registers(dut) -> None:
    """The read-only registers hold the register map's values for this build."""
    bench = CoreBench(dut)
    await bench.start()
    cfg = bench.config()
    regs = register_map(cfg.n_digital, cfg.n_analog, cfg.clock_hz, cfg.fifo_depth)
    for name in ("FirmwareId", "FirmwareVersion", "ClockHz", "NumDigital", "NumAnalog",
                 "FifoDepth"):
        value = getattr(dut, port_name(name)).value
        assert value.is_resolvable, f"{name} reads {value}"
        got = value.to_unsigned()
        assert got == regs[name].reset, f"{name} reads {got:#x}, expected {regs[name].reset:#x}"
    for name in ("Armed", "OverflowSticky", "DroppedEvents", "FifoLevel"):
        got = int(getattr(dut, port_name(name)).value)
        assert got == regs[name].reset, f"{name} reads {got} after reset, expected 0"
    bench.stop()


@cocotb.test()
async def worked_example_vector(dut) -> None:
    """fpga/SPEC.md section 10: the conformance vector's 19 words, exactly."""
    cfg, stim, expected = worked_example()
    bench = CoreBench(dut)
    await bench.start()
    built = bench.config()
    assert built == cfg, f"the worked example needs a core built as {cfg}, this one is {built}"
    got = await bench.run(cfg, stim)
    bench.stop()
    assert np.array_equal(got.words, expected), (
        "worked example: HDL words " + " ".join(f"{int(w):016X}" for w in got.words))
    problems = compare("worked example", cfg, stim, got)
    assert not problems, "\n".join(problems)


@cocotb.test()
async def simultaneous_edges(dut) -> None:
    """Every channel changes in the same cycles (mixed polarities, with drops)."""
    await _run_scenario(dut, "simultaneous_edges")


@cocotb.test()
async def glitch_threshold(dut) -> None:
    """Pulses of G-1 (dropped), G (kept) and G+1 cycles; G changing while qualifying."""
    await _run_scenario(dut, "glitch_threshold")


@cocotb.test()
async def fifo_bursts(dut) -> None:
    """Bursts that fill the FIFO under several back-pressure patterns."""
    await _run_scenario(dut, "fifo_bursts")


@cocotb.test()
async def counter_wrap(dut) -> None:
    """Preload just below 2^36, 2^40 and 2^60."""
    await _run_scenario(dut, "counter_wrap")


@cocotb.test()
async def register_changes(dut) -> None:
    """Every live register changes while running."""
    await _run_scenario(dut, "register_changes")


@cocotb.test()
async def random_runs(dut) -> None:
    """Seeded random stimuli."""
    await _run_scenario(dut, "random_runs")


@cocotb.test()
async def rearm_mid_drain(dut) -> None:
    """Arming over words left in the core: the first run delivers a prefix of its words, the
    second exactly its own."""
    bench = CoreBench(dut)
    await bench.start()
    cfg = bench.config()
    problems: list[str] = []
    for seed in SEEDS:
        first, second = rearm_over_a_full_fifo(cfg, scenario_rng("rearm", seed))
        got = await bench.run(cfg, first, drain=False)
        want = CaptureModel(cfg).run(first)
        if got.left_in_fifo == 0:
            problems.append(f"seed {seed}: the FIFO was empty at re-arm; the test proves nothing")
        if not np.array_equal(got.words, want[:got.words.size]):
            problems.append(f"seed {seed}: the first run's words are not a prefix of the model's")
        got2 = await bench.run(cfg, second)
        problems += compare(f"rearm seed {seed} second run", cfg, second, got2)
    bench.stop()
    assert not problems, "\n".join(problems)

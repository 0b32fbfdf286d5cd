"""The VHDL capture core (``fpga/hdl``) against the reference model, simulated in GHDL through
cocotb, plus a synthesis check of the top levels.

Each build below is simulated with the cocotb tests of
``tests/fpga/hdl_cocotb/hdl_equivalence.py``: the words the core delivers must equal
``orbitrig.fpga.model.CaptureModel(config).run(stimulus)`` bit for bit. Mutated cores (a
deliberate one-token bug each) must fail the same tests, which shows the comparison can fail.
Without GHDL or cocotb these tests skip, unless ``ORBITRIG_REQUIRE_HDL=1`` (set by ``.ci/run``),
where they fail instead. The last test runs the open FPGA flow of ``bench/hdl_timing.py``
(GHDL, yosys and nextpnr for the ECP5, from the ``test`` extra) and requires 80 MHz on the
slowest speed grade.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import sys
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from orbitrig.fpga import words as W
from orbitrig.fpga.model import CaptureModel, CoreConfig
from orbitrig.fpga.registers import LIVE_REGISTERS, register_map

ROOT = Path(__file__).resolve().parents[2]
HDL_DIR = ROOT / "fpga" / "hdl"
COCOTB_DIR = Path(__file__).resolve().parent / "hdl_cocotb"
# analysis order: the package first, then units before the entities that instantiate them
SOURCES = ("orbitrig_capture_pkg.vhd", "orbitrig_edge_channel.vhd", "orbitrig_word_fifo.vhd",
           "orbitrig_capture_core.vhd", "orbitrig_capture_sbrio.vhd")
REQUIRE_HDL = os.environ.get("ORBITRIG_REQUIRE_HDL", "") not in ("", "0")

sys.path.insert(0, str(COCOTB_DIR))
import hdl_scenarios as S  # noqa: E402  (lives beside the cocotb tests, which import it too)


def _toolchain_problem() -> str | None:
    if shutil.which("ghdl") is None:
        return "GHDL is not installed (Debian: apt-get install ghdl)"
    try:
        import cocotb  # noqa: F401
        import cocotb_tools.runner  # noqa: F401
    except ImportError:
        return "cocotb is not installed (pip install -e '.[test]')"
    return None


@pytest.fixture(scope="module")
def toolchain() -> None:
    problem = _toolchain_problem()
    if problem is None:
        return
    if REQUIRE_HDL:
        pytest.fail(f"ORBITRIG_REQUIRE_HDL is set but {problem}")
    pytest.skip(f"HDL tests need GHDL and cocotb: {problem}")


# --- running cocotb --------------------------------------------------------------------------
@dataclass
class CocotbRun:
    tests: int
    failures: list[str]


def run_cocotb(build_dir: Path, sources: list[Path], toplevel: str, generics: dict,
               testcases: list[str], seeds: str = "0") -> CocotbRun:
    """Build ``sources`` with GHDL and run the named cocotb tests on ``toplevel``."""
    from cocotb_tools.runner import get_runner

    build_dir.mkdir(parents=True, exist_ok=True)
    runner = get_runner("ghdl")
    runner.build(sources=sources, hdl_toplevel=toplevel, build_dir=build_dir,
                 build_args=["--std=08"], always=True)
    results = build_dir / "results.xml"
    try:
        runner.test(test_module="hdl_equivalence", hdl_toplevel=toplevel, build_dir=build_dir,
                    test_dir=build_dir, test_args=["--std=08"],
                    # numeric_std warns about the undriven inputs of time 0 only
                    plusargs=["--ieee-asserts=disable-at-0"],
                    parameters=generics, testcase=testcases, results_xml=str(results),
                    extra_env={"ORBITRIG_HDL_SEEDS": seeds})
    except (SystemExit, RuntimeError):
        # the runner exits on failing tests under pytest and raises when the simulator itself
        # fails (a VHDL range error, say); the results file tells which tests failed
        pass
    if not results.exists():
        pytest.fail(f"cocotb wrote no results for {toplevel} (see the simulator output above)")
    tests, failures = 0, []
    for case in ET.parse(results).getroot().iter("testcase"):
        tests += 1
        for bad in list(case.findall("failure")) + list(case.findall("error")):
            failures.append(f"{case.get('name')}: {bad.get('message') or bad.text or ''}".strip())
    return CocotbRun(tests, failures)


def hdl_sources(directory: Path = HDL_DIR) -> list[Path]:
    return [directory / name for name in SOURCES]


ALL_SCENARIOS = [*S.SCENARIOS, "rearm_mid_drain"]


@dataclass(frozen=True)
class Build:
    """One simulated build: top level, generics, which cocotb tests and seeds."""

    name: str
    toplevel: str
    generics: tuple[tuple[str, int], ...]
    testcases: tuple[str, ...]
    seeds: str


BUILDS = [
    # the worked example's core (SPEC section 10): N = 3, M = 1, D = 4
    Build("n3_m1_d4", "orbitrig_capture_core",
          (("G_N_DIGITAL", 3), ("G_N_ANALOG", 1), ("G_FIFO_DEPTH", 4)),
          ("identity_registers", "worked_example_vector", *ALL_SCENARIOS), "0,1,2"),
    # the shipped sbRIO top level (N = 3, M = 2, D = 1024): the file LabVIEW integrates
    Build("sbrio_top", "orbitrig_capture_sbrio", (),
          ("identity_registers", *ALL_SCENARIOS), "0"),
    # widest build: 16 channels, 4 analog inputs (22 sources), a small FIFO
    Build("n16_m4_d8", "orbitrig_capture_core",
          (("G_N_DIGITAL", 16), ("G_N_ANALOG", 4), ("G_FIFO_DEPTH", 8)),
          ("identity_registers", *ALL_SCENARIOS), "0,1"),
    # smallest build: one channel, no analog input, the minimum FIFO of 2 words
    Build("n1_m0_d2", "orbitrig_capture_core",
          (("G_N_DIGITAL", 1), ("G_N_ANALOG", 0), ("G_FIFO_DEPTH", 2)),
          ("identity_registers", *ALL_SCENARIOS), "0,1,2"),
    # a FIFO depth that is not a power of two, another clock
    Build("n5_m3_d5_50mhz", "orbitrig_capture_core",
          (("G_N_DIGITAL", 5), ("G_N_ANALOG", 3), ("G_FIFO_DEPTH", 5), ("G_CLOCK_HZ", 50_000_000)),
          ("identity_registers", *ALL_SCENARIOS), "0,1"),
    # more random seeds on the worked example's build
    Build("n3_m1_d4_random", "orbitrig_capture_core",
          (("G_N_DIGITAL", 3), ("G_N_ANALOG", 1), ("G_FIFO_DEPTH", 4)),
          ("random_runs",), "3,4,5,6,7,8,9,10"),
]


@pytest.mark.hdl
@pytest.mark.parametrize("build", BUILDS, ids=[b.name for b in BUILDS])
def test_hdl_core_matches_the_reference_model(build: Build, toolchain, tmp_path: Path):
    run = run_cocotb(tmp_path / "sim", hdl_sources(), build.toplevel, dict(build.generics),
                     list(build.testcases), build.seeds)
    assert not run.failures, "\n".join(run.failures)
    assert run.tests == len(build.testcases), (
        f"{run.tests} cocotb tests ran, {len(build.testcases)} were asked for")


# --- the comparison can fail: deliberately broken cores ----------------------------------------
MUTANTS = {
    # a pulse of exactly G cycles would be dropped
    "filter_strict": ("orbitrig_edge_channel.vhd", "cnt_inc >= unsigned(glitch_ticks)",
                      "cnt_inc > unsigned(glitch_ticks)"),
    # edges timestamped one tick off (the synchroniser latency not compensated exactly)
    "timestamp_late": ("orbitrig_edge_channel.vhd",
                       "tc_next <= t_prev2_40 when",
                       "tc_next <= t_prev2_40 xor x\"0000000001\" when"),
    # the change detector comparing y(t) with the first flop instead of y(t-1)
    "one_flop_sync": ("orbitrig_edge_channel.vhd", "level_d <= sync2;", "level_d <= sync1;"),
    # the overflow record written with only one free slot
    "overflow_one_slot": ("orbitrig_capture_core.vhd", "room_2 := fifo_almost_full = '0'",
                          "room_2 := fifo_full = '0'"),
    # heartbeats that meet a full pending register counted as dropped events
    "heartbeat_counted": ("orbitrig_capture_core.vhd", "if s /= SRC_HEARTBEAT then",
                          "if true then"),
    # a word written into an empty FIFO read from the RAM before it is there
    "no_bypass": ("orbitrig_word_fifo.vhd",
                  "use_bypass <= '1' when wr_en = '1' and empty_after_pop",
                  "use_bypass <= '0' when wr_en = '1' and empty_after_pop"),
    # a stale word presented in the arming cycle
    "valid_while_arming": ("orbitrig_capture_core.vhd", "fifo_empty = '0' and start = '0'",
                           "fifo_empty = '0'"),
    # arming does not empty the FIFO
    "arm_keeps_fifo": ("orbitrig_capture_core.vhd", "clear => start", "clear => '0'"),
}


@pytest.mark.hdl
@pytest.mark.parametrize("mutant", list(MUTANTS))
def test_a_broken_core_fails_the_equivalence_tests(mutant: str, toolchain, tmp_path: Path):
    unit, original, broken = MUTANTS[mutant]
    src = tmp_path / "hdl"
    src.mkdir()
    for name in SOURCES:
        text = (HDL_DIR / name).read_text()
        if name == unit:
            assert text.count(original) == 1, f"mutant {mutant}: '{original}' not once in {unit}"
            text = text.replace(original, broken)
        (src / name).write_text(text)
    cases = ["worked_example_vector", "glitch_threshold", "fifo_bursts", "random_runs",
             "rearm_mid_drain"]
    run = run_cocotb(tmp_path / "sim", hdl_sources(src), "orbitrig_capture_core",
                     {"G_N_DIGITAL": 3, "G_N_ANALOG": 1, "G_FIFO_DEPTH": 4}, cases)
    assert run.tests == len(cases)
    assert run.failures, f"mutant {mutant} passed every equivalence test"


# --- synthesis ---------------------------------------------------------------------------------
PORT_RE = re.compile(r"^\s*(\w+)\s*:\s*(in|out)\s+([^;]*?)\s*(?:;|$)", re.IGNORECASE | re.MULTILINE)
WIDTH_RE = re.compile(r"std_logic_vector\s*\((\d+)\s+downto\s+0\)", re.IGNORECASE)


def synthesise(toplevel: str, generics: dict, tmp_path: Path) -> str:
    """``ghdl --synth`` of the sources; returns the netlist (VHDL text)."""
    cmd = ["ghdl", "--synth", "--std=08", *[f"-g{k}={v}" for k, v in generics.items()],
           *map(str, hdl_sources()), "-e", toplevel]
    done = subprocess.run(cmd, cwd=tmp_path, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, f"ghdl --synth {toplevel} failed:\n{done.stderr[-3000:]}"
    return done.stdout


def expected_ports(n_digital: int, n_analog: int) -> dict[str, tuple[str, int]]:
    """The top level's ports: direction and width (SPEC section 8 names in snake_case)."""
    sys.path.insert(0, str(COCOTB_DIR))
    from hdl_bench import port_name

    ports = {"clk": ("in", 1), "reset": ("in", 1), "din": ("in", n_digital),
             "ai_data": ("in", max(16 * n_analog, 1)), "out_data": ("out", 64),
             "out_valid": ("out", 1), "out_ready": ("in", 1)}
    for reg in register_map(n_digital, n_analog).values():
        ports[port_name(reg.name)] = ("in" if reg.access != "R" else "out", reg.bits)
    return ports


def netlist_ports(netlist: str, entity: str) -> dict[str, tuple[str, int]]:
    m = re.search(rf"entity {entity} is\s+(?:generic \(.*?\);\s*)?port \((.*?)\);\s*end entity",
                  netlist,
                  re.IGNORECASE | re.DOTALL)
    assert m, f"no entity {entity} in the netlist"
    out = {}
    for name, direction, typ in PORT_RE.findall(m.group(1)):
        width = WIDTH_RE.fullmatch(typ)
        if typ.lower() == "std_logic":
            out[name.lower()] = (direction.lower(), 1)
        else:
            # a generic core keeps its generic-dependent ranges; the width then stays unknown
            assert typ.lower().startswith("std_logic_vector"), f"port {name} has type {typ}"
            out[name.lower()] = (direction.lower(), int(width.group(1)) + 1 if width else None)
    return out


@pytest.mark.hdl
def test_sbrio_top_level_synthesises_with_labview_compatible_ports(toolchain, tmp_path: Path):
    netlist = synthesise("orbitrig_capture_sbrio", {}, tmp_path)
    ports = netlist_ports(netlist, "orbitrig_capture_sbrio")
    assert ports == expected_ports(3, 2)
    assert max(width for _, width in ports.values()) <= 64
    # the design is one clock domain: every flip-flop process in the netlist is clocked by clk
    clocks = set(re.findall(r"rising_edge\s*\((\w+)\)", netlist))
    assert clocks == {"clk"}, clocks


@pytest.mark.hdl
@pytest.mark.parametrize("generics", [
    {"G_N_DIGITAL": 16, "G_N_ANALOG": 4, "G_FIFO_DEPTH": 4096},
    {"G_N_DIGITAL": 1, "G_N_ANALOG": 0, "G_FIFO_DEPTH": 2},
], ids=["widest", "smallest"])
def test_core_synthesises_at_the_generic_limits(generics: dict, toolchain, tmp_path: Path):
    netlist = synthesise("orbitrig_capture_core", generics, tmp_path)
    ports = netlist_ports(netlist, "orbitrig_capture_core")
    want = expected_ports(generics["G_N_DIGITAL"], generics["G_N_ANALOG"])
    assert ports.keys() == want.keys()
    for name, (direction, width) in ports.items():
        assert direction == want[name][0] and width in (None, want[name][1]), name


# --- the scenarios provoke what they are named for (model only, no simulator) ---------------
CONFIGS = [CoreConfig(3, 1, 80_000_000, 4), CoreConfig(3, 2, 80_000_000, 1024),
           CoreConfig(16, 4, 80_000_000, 8), CoreConfig(1, 0, 80_000_000, 2)]
CFG_IDS = ["n3_m1_d4", "n3_m2_d1024", "n16_m4_d8", "n1_m0_d2"]


def _stimuli(name: str, cfg: CoreConfig, seed: int = 0):
    return S.SCENARIOS[name](cfg, S.scenario_rng(name, seed))


@pytest.mark.parametrize("cfg", CONFIGS, ids=CFG_IDS)
def test_glitch_scenario_drops_g_minus_1_pulses_and_keeps_g_pulses(cfg: CoreConfig):
    fixed = [s for s in _stimuli("glitch_threshold", cfg) if not s.writes]
    assert {max(1, s.registers["GlitchFilterTicks"]) for s in fixed} >= {1, 2, 3, 5, 9}
    for stim in fixed:
        g = max(1, stim.registers["GlitchFilterTicks"])
        dec = W.decode(CaptureModel(cfg).run(stim))
        assert len(dec.overflows) == 0
        for k in range(cfg.n_digital):
            chg = np.asarray(stim.digital[k])
            lengths = np.diff(chg)[::2]
            assert (lengths == g).any() and (g == 1 or (lengths == g - 1).any())
            kept = chg.reshape(-1, 2)[lengths >= g].ravel()
            assert dec.edges[k].tick.tolist() == [int(stim.registers.get(
                "TimestampPreload", 0)) + int(c) for c in kept]


@pytest.mark.parametrize("cfg", CONFIGS, ids=CFG_IDS)
def test_burst_scenarios_fill_the_fifo_and_drop(cfg: CoreConfig):
    for stim in _stimuli("fifo_bursts", cfg):
        dec = W.decode(CaptureModel(cfg).run(stim))
        assert len(dec.overflows) > 0 and dec.dropped_events > 0


@pytest.mark.parametrize("cfg", CONFIGS, ids=CFG_IDS)
def test_simultaneous_scenario_has_same_cycle_edges_on_every_channel(cfg: CoreConfig):
    stim = _stimuli("simultaneous_edges", cfg)[0]
    words = CaptureModel(cfg).run(stim)
    edges = words[W.tags(words) == W.TAG_EDGE]
    t40 = edges & np.uint64(W.EVENT_TS_MASK)
    first = t40[0]
    same = edges[t40 == first]
    assert [int(w >> np.uint64(56)) & 0xF for w in same] == list(range(cfg.n_digital))


@pytest.mark.parametrize("cfg", CONFIGS, ids=CFG_IDS)
def test_wrap_scenarios_cross_each_wrap(cfg: CoreConfig):
    for stim, bits in zip(_stimuli("counter_wrap", cfg), (36, 40, 60)):
        dec = W.decode(CaptureModel(cfg).run(stim))
        ticks = np.concatenate([dec.heartbeats.tick] + [e.tick for e in dec.edges.values()])
        assert ticks.min() < (1 << bits) <= ticks.max()
        first, end = dec.overflows.first_tick, dec.overflows.end_tick
        assert ((first < (1 << bits)) & ((1 << bits) <= end)).any(), "no drops across the wrap"


def test_register_scenario_changes_every_live_register():
    for stim in _stimuli("register_changes", CONFIGS[0]):
        changed = {name for _, name, _ in stim.writes}
        assert changed == set(LIVE_REGISTERS) | {"ClearOverflow"}


# --- timing through an open flow (bench/hdl_timing.py) -----------------------------------------
@pytest.mark.slow
def test_core_meets_80_mhz_on_the_slowest_ecp5_speed_grade(tmp_path: Path):
    """GHDL → yosys synth_ecp5 → nextpnr-ecp5 at speed grade 6: the core alone closes 80 MHz,
    its FIFO is block RAM, and the critical path reported is the one fmax comes from."""
    cmd = [sys.executable, str(ROOT / "bench" / "hdl_timing.py"), "--json", "--speeds", "6",
           "--views", "core", "--keep", str(tmp_path / "flow")]
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=1800)
    assert done.returncode == 0, done.stderr[-3000:]
    res = json.loads(done.stdout.strip().splitlines()[-1])
    if "skipped" in res:
        if REQUIRE_HDL:
            pytest.fail(f"ORBITRIG_REQUIRE_HDL is set but {res['skipped']}")
        pytest.skip(f"the open FPGA flow is not installed: {res['skipped']}")
    assert res["speed"] == 6 and res["target_mhz"] == 80
    assert res["meets_target"] and res["fmax_mhz"] >= 80, (
        f"{res['fmax_mhz']} MHz at speed grade 6; critical path {res['critical_path']}")
    assert res["slack_ns"] > 0 and res["margin"] == pytest.approx(res["fmax_mhz"] / 80, abs=1e-2)
    path = res["critical_path"]
    assert path["delay_ns"] == pytest.approx(1e3 / res["fmax_mhz"], rel=0.02)
    assert path["logic_ns"] + path["routing_ns"] == pytest.approx(path["delay_ns"], abs=0.01)
    # the 1024 x 64-bit FIFO is block RAM (four 1024 x 18 DP16KD), not flip-flops
    assert res["block_rams"] == 4 and 0 < res["ffs"] < 4000 and res["luts"] > 0

"""The injected faults themselves: deterministic, independent of the emulator's step sizes and
of a re-arm, and doing exactly what their keys say (checked on the emulated stream)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from orbitrig.fpga import words as W
from orbitrig.sim.emulated_session import open_session
from orbitrig.sim.emulation import Emulation, generate_words
from orbitrig.sim.scenario import Scenario

ROOT = Path(__file__).resolve().parents[2]
BASE = (ROOT / "examples" / "paper-bench-healthy.toml").read_text(encoding="utf-8")
ALL = """
[faults.sensor_dropout]
sensor = "s120"
at_s = 0.1
duration_s = 0.0500071

[faults.glitch_burst]
sensor = "s0"
at_s = 0.05
duration_s = 0.2
pulses = 300

[faults.corrupt_words]
first_word = 1000
count = 5
spacing = 777
mode = "flip"

[faults.counter_preload]
start_tick = 1152921504600000000

[[faults.host_stall]]
at_s = 0.2
duration_s = 0.01
"""


@pytest.fixture(scope="module")
def faulty() -> Scenario:
    return Scenario.from_text(BASE + ALL, "<all faults>")


def test_the_stream_does_not_depend_on_the_step_size(faulty):
    a = generate_words(faulty, 0.3)
    b = generate_words(faulty, 0.3, step_s=0.0137)
    c = generate_words(faulty, 0.3, step_s=0.0021)
    assert np.array_equal(a, b) and np.array_equal(a, c)
    assert np.array_equal(a, generate_words(faulty, 0.3))        # state reset at arm


def test_a_re_armed_session_repeats_its_faults(faulty, tmp_path):
    p = tmp_path / "s.toml"
    p.write_text(BASE + ALL, encoding="utf-8")
    with open_session(str(p), pace="fast", duration_s=0) as s:
        runs = []
        for _ in range(2):
            s.registers["Arm"].write(1)
            words = s.fifos["Words"].read(20000, 1000).data
            s.registers["Arm"].write(0)
            runs.append(words)
            while s.fifos["Words"].read(0, 0).elements_remaining:
                n = s.fifos["Words"].read(0, 0).elements_remaining
                s.fifos["Words"].read(n, 0)
    assert np.array_equal(runs[0], runs[1])


def test_the_dropout_holds_the_line_and_restores_its_level():
    clean = W.decode(generate_words(Scenario.from_text(BASE, "<c>"), 0.3))
    for dur in (0.05, 0.0500071):         # an even and an odd number of edges in the window
        sc = Scenario.from_text(BASE + f'[faults.sensor_dropout]\nsensor = "s120"\nat_s = 0.1\n'
                                       f'duration_s = {dur}\n', "<d>")
        got = W.decode(generate_words(sc, 0.3))
        a, b = int(0.1 * 80e6), int(round((0.1 + dur) * 80e6))
        ref, e = clean.edges[1], got.edges[1]
        inside = (ref.tick >= a) & (ref.tick < b)
        kept = np.isin(e.tick, ref.tick)
        assert np.array_equal(e.tick[kept], ref.tick[~inside])     # nothing else moved
        extra = e.tick[~kept]
        assert extra.tolist() == ([b] if inside.sum() % 2 else [])
        assert np.all(e.level[1:] != e.level[:-1])                 # levels still alternate
        assert np.array_equal(got.edges[0].tick, clean.edges[0].tick)


def test_glitch_pulses_pass_exactly_when_they_last_the_filter():
    sc = Scenario.from_text(BASE + '[faults.glitch_burst]\nsensor = "s0"\nat_s = 0.05\n'
                                   'duration_s = 0.1\npulses = 60\nseed = 9\n', "<g>")
    fault = sc.faults.faults[0]
    em = Emulation(sc, truth=False, threads=1)
    em.arm(dict(sc.rig.core_registers()))
    parts = [em.advance(int(0.2 * 80e6))]
    parts.append(em.finish())
    em.close()
    placed = fault._run["ok"]
    g = sc.rig.capture.glitch_filter_ticks
    clean = W.decode(generate_words(Scenario.from_text(BASE, "<c>"), 0.2)).edges[0].tick
    extra = np.setdiff1d(W.decode(np.concatenate(parts)).edges[0].tick, clean)
    starts = fault.starts[placed & (fault.widths >= g)]
    ends = starts + fault.widths[placed & (fault.widths >= g)]
    assert np.array_equal(extra, np.sort(np.concatenate((starts, ends))))
    assert placed.sum() > 50                    # few fall near a real edge


def test_zeroed_words_are_where_the_keys_say():
    sc = Scenario.from_text(BASE + "[faults.corrupt_words]\nfirst_word = 7\ncount = 4\n"
                                   "spacing = 1000\n", "<z>")
    w = generate_words(sc, 0.1)
    clean = generate_words(Scenario.from_text(BASE, "<c>"), 0.1)
    diff = np.flatnonzero(w != clean)
    assert diff.tolist() == [7, 1007, 2007, 3007] and not w[diff].any()


def test_the_counter_preload_is_what_the_host_reads(tmp_path):
    p = tmp_path / "p.toml"
    p.write_text(BASE + "[faults.counter_preload]\nstart_tick = 1099511000000\n",
                 encoding="utf-8")
    with open_session(str(p), pace="fast") as s:
        assert s.registers["TimestampPreload"].read() == 1099511000000
        s.reset()
        assert s.registers["TimestampPreload"].read() == 0      # a VI reset restores defaults

"""The emulated toothed wheel: its edges per revolution, levels and timing, and bad input."""

from __future__ import annotations

import numpy as np
import pytest

from orbitrig.sim.encoder import ToothedWheel
from orbitrig.sim.errors import ModelError


def test_edges_of_a_36_2_1_wheel():
    w = ToothedWheel.build(36, [16, 17, 35], tooth_error_rms_rad=0.0)
    fall, lv = w.edge_angles("falling")
    assert fall.size == 33 and np.all(lv == 0)
    d = np.round(np.degrees(np.diff(np.append(fall, fall[0] + 2 * np.pi))), 9)
    assert sorted(set(d.tolist())) == [10.0, 20.0, 30.0]
    both, lv2 = w.edge_angles("both")
    assert both.size == 66 and np.array_equal(lv2[:4], [1, 0, 1, 0])


def test_edge_times_follow_the_motion():
    w = ToothedWheel.build(60, [58, 59], tooth_error_rms_rad=1e-4, seed=2)
    t = np.linspace(0.0, 1.0, 10_001)
    te, lv = w.edge_times(t, 2 * np.pi * 5 * t + 0.01, "rising")
    assert te.size == 5 * 58 and np.all(np.diff(te) > 0) and np.all(lv == 1)
    rise, _ = w.edge_angles("rising")
    # tooth 0 of the first revolution lies before the start (0.01 rad)
    assert te[:57] == pytest.approx((rise[1:] - 0.01) / (2 * np.pi * 5), abs=1e-9)


def test_bad_wheels_are_refused():
    with pytest.raises(ModelError, match="distinct missing positions 0..35"):
        ToothedWheel.build(36, [36])
    with pytest.raises(ModelError, match="theta must increase"):
        ToothedWheel.build(36, [35]).edge_times(np.arange(3.0), np.array([0.0, 1.0, 0.5]))


def test_a_scenario_on_a_toothed_wheel_is_refused(examples_dir):
    import re

    from orbitrig.sim.errors import ScenarioError
    from orbitrig.sim.scenario import Scenario

    text = (examples_dir / "paper-bench.toml").read_text()
    text = re.sub(r"pole_pairs = \d+", "teeth = 36\nmissing_teeth = [35]", text)
    text = re.sub(r"interpolation = \d+", "interpolation = 1", text)
    with pytest.raises(ScenarioError, match="the emulated board reads a multipole ring"):
        Scenario.from_text(text, "wheel.toml")

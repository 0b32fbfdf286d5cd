"""The emulated board's speed_rpm and seed options (what calibrate --auto sets per recording)."""

from __future__ import annotations

from pathlib import Path

import pytest

from orbitrig.sim.emulated_session import open_session
from orbitrig.sim.errors import EmulatorError, ScenarioError

EXAMPLE = Path(__file__).resolve().parents[2] / "examples" / "ring44.toml"


def test_speed_and_seed_replace_the_scenarios() -> None:
    s = open_session(str(EXAMPLE), pace="fast", speed_rpm=800.0, seed=5, no_run=True)
    try:
        run = s.emulation.scenario.run
        assert run["speed_rpm"] == 800.0 and run["seed"] == 5 and run["speed_profile"] is None
    finally:
        s.close()


def test_a_bad_speed_is_refused() -> None:
    with pytest.raises(ScenarioError, match="speed_rpm"):
        open_session(str(EXAMPLE), speed_rpm=-1.0, no_run=True)
    with pytest.raises(EmulatorError, match="unknown option"):
        open_session(str(EXAMPLE), speed=100.0)

"""Fixtures of the calibration tests: synthetic recordings with known truth (tests/calibration/
synth.py) and the paper bench's rig."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from orbitrig.fpga.rig import Rig
from orbitrig.fpga.words import Edges
from tests.calibration.synth import SynthConfig, generate

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"


@pytest.fixture(scope="session")
def rig() -> Rig:
    """The paper bench: 48 pole pairs, 3 sensors at 0/120/240°, 768 edges per revolution."""
    return Rig.from_toml(EXAMPLES / "paper-bench-rig.toml")


def rig_for(base: Rig, pole_pairs: int | None = None, serial: str | None = None) -> Rig:
    """The example rig with another pole count or encoder serial."""
    text = base.text
    if pole_pairs is not None:
        text = text.replace("pole_pairs = 48", f"pole_pairs = {pole_pairs}")
    if serial is not None:
        text = text.replace('serial = "PAPER-BENCH-48"', f'serial = "{serial}"')
    return Rig.from_text(text, "<test rig>")


def edges_of(sensors) -> dict[str, Edges]:
    """Synthetic sensors as the procedure takes them."""
    return {s.name: Edges(s.tick, s.level, s.seq) for s in sensors}


def truth_of(sensors) -> dict[str, np.ndarray]:
    """Truth signatures in count order."""
    return {s.name: s.truth_count_order() for s in sensors}


@pytest.fixture(scope="session")
def healthy_4s():
    """4 s at 500 rpm, 1 % speed fluctuation, runout, ellipse, noise, 80 MHz ticks."""
    cfg = SynthConfig(duration_s=4.0)
    return cfg, generate(cfg)


@pytest.fixture(scope="session")
def defect_4s():
    """As healthy_4s with a 2 µm defect pulse train at order 6.654 (non-synchronous)."""
    cfg = SynthConfig(duration_s=4.0, defect_m=2e-6)
    return cfg, generate(cfg)

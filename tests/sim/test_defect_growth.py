"""A growing defect: [defect] width_growth_m_per_h / depth_growth_m_per_h grow the kinematic
pulse from the run's start, and /truth records the defect's size against time."""

from __future__ import annotations

import numpy as np
import pytest

from orbitrig.sim.emulation import Emulation
from orbitrig.sim.errors import ScenarioError
from orbitrig.sim.kinematic import KinematicMotion, defect_pulse
from orbitrig.sim.scenario import Scenario
from tests.sim.test_scenario import scenario_text

DEFECT = ('[defect]\nbearing = "test"\nring = "inner"\nangle_deg = 90.0\nwidth_m = 0.3e-3\n'
          'depth_m = 50e-6\n')


def _scenario(tmp_path, extra: str = "", motion: str = "", run: str = "") -> Scenario:
    p = tmp_path / "s.toml"
    p.write_text(scenario_text(tail=DEFECT + extra, motion=motion, run=run), encoding="utf-8")
    return Scenario.load(p)


def test_growth_keys_default_to_a_defect_that_keeps_its_size(tmp_path) -> None:
    sc = _scenario(tmp_path)
    assert not sc.growing
    assert sc.kinematic_params().defect.growth is None
    w, d = sc.defect_size(np.array([0.0, 3600.0]))
    assert w.tolist() == [0.3e-3, 0.3e-3] and d.tolist() == [50e-6, 50e-6]


def test_the_pulse_follows_the_defect_size_as_it_grows(tmp_path) -> None:
    sc = _scenario(tmp_path, "width_growth_m_per_h = 3.6e-3\ndepth_growth_m_per_h = 36e-6\n")
    assert sc.growing
    w, d = sc.defect_size(np.array([0.0, 1.0, 100.0]))
    assert w == pytest.approx([0.3e-3, 0.301e-3, 0.4e-3])
    assert d == pytest.approx([50e-6, 50.01e-6, 51e-6])
    g = sc.kinematic_params().defect.growth
    b = sc.defect_bearing()
    for t in (0.0, 50.0, 100.0):
        want = defect_pulse(b, "inner", 0.3e-3 + 1e-6 * t, 50e-6 + 1e-8 * t)
        assert g.pulse(t) == pytest.approx(want, rel=1e-12)
    assert g.pulse(100.0)[0] > 1.5 * g.pulse(0.0)[0]


def test_the_kinematic_motion_applies_the_grown_pulse(tmp_path) -> None:
    """The orbit's excursion towards the defect (+y) grows as the sagitta of the wider defect."""
    sc = _scenario(tmp_path, "width_growth_m_per_h = 36e-3\n")
    m = KinematicMotion(sc.kinematic_params())
    dt = sc.kinematic_params().dt_s
    g = sc.kinematic_params().defect.growth
    peaks = []
    for t in (0.0, 60.0):
        k0 = int(round(t / dt))
        s = m.samples(k0, k0 + int(round(0.2 / dt)))
        peaks.append(float(np.max(s.y)))
        # the pulses' height lies between the pulse at the start and at the end of the stretch
        assert g.pulse(t)[0] * (1 - 1e-9) <= peaks[-1] <= g.pulse(t + 0.2)[0] * (1 + 1e-9)
    assert peaks[1] > 1.5 * peaks[0]


def test_truth_has_the_defect_size_against_time(tmp_path) -> None:
    sc = _scenario(tmp_path, "width_growth_m_per_h = 36e-3\n", run="duration_s = 0.3\n")
    em = Emulation(sc)
    assert em.truth_columns() == {"defect_width_m": "m", "defect_depth_m": "m"}
    em.arm(dict(sc.rig.core_registers()))
    em.advance(int(0.25 * em.clock))
    tr = em.drain_truth()
    em.close()
    assert tr["t"].size > 100
    assert np.allclose(tr["defect_width_m"], 0.3e-3 + 1e-5 * tr["t"])
    assert np.all(tr["defect_depth_m"] == 50e-6)
    assert em.truth_attrs()["defect_width_growth_m_per_h"] == 36e-3


@pytest.mark.parametrize("extra, word", [("width_growth_m_per_h = -1e-3\n", "heal"),
                                         ("depth_growth_m_per_h = \"x\"\n", "number")])
def test_bad_growth_values_name_the_key(tmp_path, extra, word) -> None:
    with pytest.raises(ScenarioError, match=word):
        _scenario(tmp_path, extra)


def test_the_beam_model_refuses_a_growing_defect(tmp_path) -> None:
    with pytest.raises(ScenarioError, match="kinematic"):
        _scenario(tmp_path, "width_growth_m_per_h = 1e-3\n", motion='model = "beam"\n')

"""Scenario files: the shipped examples, every section's keys, and errors that name the key."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from orbitrig.fpga.rig import Rig
from orbitrig.sim.errors import OrbitrigError, ScenarioError
from orbitrig.sim.kinematic import defect_pulse
from orbitrig.sim.scenario import Scenario

ROOT = Path(__file__).resolve().parents[2]
EXAMPLES = ROOT / "examples"
RIG_TEXT = (EXAMPLES / "paper-bench-rig.toml").read_text()

# A scenario with every imperfection switched off: ideal ring, ideal sensors, no noise, a shaft
# centred and turning at a constant speed. Tests switch on what they look at.
QUIET = {
    "encoder_extra": "signature_rms_rad = 0.0\ndistortion_rad = []\neccentricity_m = 0.0\n",
    "sensor_extra": ("offset_sin = 0.0\noffset_cos = 0.0\ngain_mismatch = 0.0\n"
                     "phase_mismatch_deg = 0.0\nnoise_rad = 0.0\n"),
    "probe_extra": "runout_m = []\nnoise_m = 0.0\nresonance_rms_m = 0.0\n",
    "run": "duration_s = 0.2\nspeed_rpm = 500.0\nspeed_fluctuation = 0.0\nseed = 1\n",
    "motion": ("model = \"kinematic\"\nrunout_m = 0.0\nellipse_major_m = 0.0\n"
               "ellipse_minor_m = 0.0\nvibration_rms_m = 0.0\n"),
}


def scenario_text(encoder_extra: str = "", sensor_extra: str = "", probe_extra: str = "",
                  run: str = "", motion: str = "", tail: str = "", base: dict | None = None,
                  rig_text: str = RIG_TEXT) -> str:
    """The paper bench's rig text with extra keys in its sections and extra sections."""
    b = dict(QUIET if base is None else base)
    enc = _merge(b.get("encoder_extra", ""), encoder_extra)
    sen = _merge(b.get("sensor_extra", ""), sensor_extra)
    prb = _merge(b.get("probe_extra", ""), probe_extra)
    text = rig_text.replace('serial = "PAPER-BENCH-48"\n', f'serial = "PAPER-BENCH-48"\n{enc}')
    out = []
    for block in text.split("\n\n"):
        if block.lstrip().startswith("[[sensor]]"):
            block = block.rstrip("\n") + "\n" + sen
        if block.lstrip().startswith("[[probe]]"):
            block = block.rstrip("\n") + "\n" + prb
        out.append(block)
    text = "\n\n".join(out)
    return (text + "\n[run]\n" + _merge(b.get("run", ""), run) + "\n[motion]\n"
            + _merge(b.get("motion", ""), motion) + "\n" + tail)


def _merge(base: str, extra: str) -> str:
    """Key lines of ``base`` overridden by those of ``extra`` (same key: extra wins)."""
    lines: dict[str, str] = {}
    for line in (base + extra).splitlines():
        if line.strip():
            lines[line.split("=")[0].strip()] = line
    return "".join(v + "\n" for v in lines.values())


def quiet_scenario(**kw) -> Scenario:
    """A parsed :func:`scenario_text`."""
    return Scenario.from_text(scenario_text(**kw), "<test scenario>")


# --- the shipped examples ------------------------------------------------------------------
def test_paper_bench_is_the_papers_bench() -> None:
    sc = Scenario.load(EXAMPLES / "paper-bench.toml")
    rig = sc.rig
    assert rig.encoder.pole_pairs == 48
    assert [s.angle_deg for s in rig.sensors] == [0.0, 120.0, 240.0]
    assert [p.angle_deg for p in rig.probes] == [0.0, 90.0]
    assert sc.run["speed_rpm"] == 500.0 and sc.motion["model"] == "kinematic"
    assert sc.defect is not None and sc.defect["width_m"] == pytest.approx(2.8e-3)
    assert sc.defect["ring"] == "inner" and sc.defect_bearing().name == "test"
    fo, nominal, cage = sc.fault_orders()
    assert fo == pytest.approx(6.654, abs=1e-3) and cage == pytest.approx(0.605, abs=1e-3)


def test_examples_agree_with_the_rig_file() -> None:
    rig = Rig.from_toml(EXAMPLES / "paper-bench-rig.toml").to_dict()
    for name in ("paper-bench.toml", "paper-bench-healthy.toml"):
        sc = Scenario.load(EXAMPLES / name)
        assert sc.rig.to_dict() == rig, name
    healthy = Scenario.load(EXAMPLES / "paper-bench-healthy.toml")
    assert healthy.defect is None and healthy.fault_orders() == (None, None, None)
    sick = Scenario.load(EXAMPLES / "paper-bench.toml")
    assert healthy.run == sick.run and healthy.motion == sick.motion


def test_defect_pulse_mapping_is_the_documented_one() -> None:
    sc = Scenario.load(EXAMPLES / "paper-bench.toml")
    b = sc.defect_bearing()
    amp, duty = defect_pulse(b, "inner", 2.8e-3, 50e-6)
    r = b.element_diameter_m / 2
    sag = r - math.sqrt(r * r - 1.4e-3 ** 2)
    assert amp == pytest.approx(0.05 * min(50e-6, sag))
    r_in = (b.pitch_diameter_m - b.element_diameter_m * math.cos(math.radians(36))) / 2
    assert duty == pytest.approx(11 * 2.8e-3 / (2 * math.pi * r_in))
    # the paper's largest defect gives ten times the 1 µm healthy orbit (section 4.8)
    assert defect_pulse(b, "inner", 6e-3, 200e-6)[0] == pytest.approx(10e-6)
    kp = sc.kinematic_params()
    assert kp.defect.amplitude_m == pytest.approx(amp) and kp.defect.angle_rad == pytest.approx(
        math.pi / 2)


def test_the_mandatory_keys_exist_with_their_meaning() -> None:
    sc = quiet_scenario(encoder_extra="seed = 5\nsignature_rms_rad = 1e-4\n",
                        run="", tail="[defect]\nwidth_m = 1.8e-3\ndepth_m = 20e-6\n")
    assert sc.encoder["seed"] == 5 and sc.encoder["signature_rms_rad"] == 1e-4
    assert sc.rig.capture.clock_hz == 80e6
    assert sc.run["duration_s"] == 0.2 and sc.run["seed"] == 1
    assert sc.defect["width_m"] == 1.8e-3 and sc.defect["depth_m"] == 20e-6
    assert sc.defect["angle_deg"] == 90.0 and sc.defect["profile"] == "rectangular"


def test_speed_profile_and_faults() -> None:
    sc = quiet_scenario(base={**QUIET, "run": "duration_s = 1.0\nseed = 2\n"},
                        run="speed_profile = [[0.0, 100.0], [0.5, 300.0]]\n",
                        tail="[faults.host_stall]\nat_s = 0.3\nduration_s = 0.01\n")
    t, w = sc.speed_profile()
    assert t == (0.0, 0.5) and w[1] == pytest.approx(300 * math.pi / 30)
    assert sc.faults.blocked(80e6).tolist() == [[24_000_000, 24_800_000]]


# --- errors name the file, the section and the key ------------------------------------------
@pytest.mark.parametrize("kw, match", [
    ({"run": "durration_s = 3.0\n"}, r"\[run\]: unknown key 'durration_s'"),
    ({"run": "seed = \"one\"\n"}, r"\[run\]\.seed: expected an integer"),
    ({"motion": "model = \"fem\"\n"}, r"\[motion\]\.model must be"),
    ({"motion": "runout = 1e-6\n"}, r"\[motion\]: unknown key 'runout'"),
    ({"encoder_extra": "signature_rms = 1e-4\n"}, r"\[encoder\]: unknown key 'signature_rms'"),
    ({"sensor_extra": "hysteresis = 1.0\n"}, r"\[\[sensor\]\] #1: unknown key 'hysteresis'"),
    ({"probe_extra": "noise_m = \"low\"\n"}, r"\[\[probe\]\] 'px'\.noise_m: expected a number"),
    ({"tail": "[defect]\nwidth_m = 1e-3\n"}, r"\[defect\]: missing required key 'depth_m'"),
    ({"tail": "[defect]\nwidth_m = 1e-3\ndepth_m = 1e-5\nring = \"cage\"\n"},
     r"\[defect\]\.ring must be"),
    ({"tail": "[defect]\nwidth_m = 1e-3\ndepth_m = 1e-5\nbearing = \"nope\"\n"},
     r"\[defect\]\.bearing = 'nope'"),
    ({"tail": "[faults.brownout]\nat_s = 1.0\n"}, r"\[faults\.brownout\] is not a fault kind"),
    ({"tail": "[faults.host_stall]\nat_s = 1.0\n"},
     r"\[faults\.host_stall\]: missing required key 'duration_s'"),
    ({"tail": "[runn]\nx = 1\n"}, r"unknown section \[runn\]"),
    ({"run": "speed_profile = [[0.0, 100.0], [1.0]]\n"}, r"\[run\]\.speed_profile: expected"),
])
def test_scenario_errors_name_the_key(kw: dict, match: str) -> None:
    with pytest.raises(ScenarioError, match=match) as info:
        quiet_scenario(**kw)
    msg = str(info.value)
    assert "\n" not in msg and msg.startswith("<test scenario>")


def test_model_errors_become_scenario_errors_naming_the_section() -> None:
    with pytest.raises(ScenarioError, match=r"\[\[sensor\]\].*'s0'.*sensing_periods"):
        quiet_scenario(sensor_extra="sensing_periods = 3\n")
    with pytest.raises(ScenarioError, match=r"\[motion\].*vibration"):
        quiet_scenario(motion="vibration_hz = 5000.0\n")


def test_missing_file_is_one_line() -> None:
    with pytest.raises(OrbitrigError, match="cannot read"):
        Scenario.load(ROOT / "no-such-scenario.toml")


def test_beam_model_dispatches_to_the_physics() -> None:
    sc = quiet_scenario(base={**QUIET, "motion": "model = \"beam\"\n"})
    src = sc.motion_source()
    m = src.advance(2e-3)
    assert m.t.size >= 2 and hasattr(src, "dt") and src.dt > 0

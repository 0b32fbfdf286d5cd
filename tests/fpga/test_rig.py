"""The rig-file schema: parsing, validation messages, derived register values."""

from __future__ import annotations

import pytest

from orbitrig.fpga.errors import RigFileError
from orbitrig.fpga.rig import Rig

MINIMAL = """
[encoder]
pole_pairs = 48
radius_m = 0.04
[[sensor]]
name = "a"
angle_deg = 0
channel = 0
"""


def test_example_rig_parses_and_configures_the_core(examples_dir):
    rig = Rig.from_toml(examples_dir / "paper-bench-rig.toml")
    assert [s.angle_deg for s in rig.sensors] == [0.0, 120.0, 240.0]
    assert rig.edges_per_rev("s0") == 48 * 8 * 2
    regs = rig.core_registers()
    assert regs["ChannelEnable"] == 0b111 and regs["EdgeMode"] == 0b111111
    assert regs["AnalogPeriodTicks"] == 1600 and regs["HeartbeatPeriodTicks"] == 800_000
    tb = rig.test_bearing()
    assert tb.fault_order("inner") == pytest.approx(6.65, abs=0.005)
    assert tb.orders()["ftf"] == pytest.approx(0.605, abs=0.0005)


@pytest.mark.parametrize("text, match", [
    (MINIMAL.replace("pole_pairs", "pole_pairz"),
     r"x\.toml: \[encoder\]: unknown key 'pole_pairz'"),
    (MINIMAL.replace("= 48", '= "48"'), r"\[encoder\]\.pole_pairs: expected an integer"),
    (MINIMAL + "[bogus]\n", r"unknown section \[bogus\]"),
    (MINIMAL.replace('name = "a"\n', ""), r"\[\[sensor\]\] #1: missing required key 'name'"),
    (MINIMAL + '[[sensor]]\nname="b"\nangle_deg=1\nchannel=0\n', "duplicate sensor channel '0'"),
    (MINIMAL + '[capture]\nedge_mode = "up"\n', "edge_mode must be rising, falling or both"),
    (MINIMAL.replace("radius_m = 0.04", "radius_m = -1.0"), r"radius_m must be > 0"),
    ("[encoder\n", "not valid TOML"),
])
def test_errors_name_file_section_and_key(text, match):
    with pytest.raises(RigFileError, match=match):
        Rig.from_text(text, "x.toml")


def test_scenario_keys_pass_only_when_declared_or_lenient():
    text = (MINIMAL.replace("radius_m = 0.04", "radius_m = 0.04\nseed = 3")
            + "[run]\nduration_s = 1.0\n")
    with pytest.raises(RigFileError, match=r"unknown section \[run\]"):
        Rig.from_text(text, "s.toml")
    rig = Rig.from_text(text, "s.toml", extra_keys={"encoder": {"seed"}, "run": {"duration_s"}})
    assert rig.extra["encoder"] == {"seed": 3} and rig.extra["run"] == {"duration_s": 1.0}
    assert Rig.from_text(text, "s.toml", lenient=True).encoder.pole_pairs == 48


def test_missing_file_is_one_line_error(tmp_path):
    with pytest.raises(RigFileError, match="cannot read"):
        Rig.from_toml(tmp_path / "nope.toml")

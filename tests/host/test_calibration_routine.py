"""The calibration routine against the emulator and the simulated drive on the virtual bus:
two speeds, target met, verification passed, stored; a verification whose sensor moved refuses;
the plan and the comparison of tables."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from orbitrig.host.calibration_routine import Routine, revolutions_for
from orbitrig.host.calibration_store import compare, history
from orbitrig.host.errors import CalibrationRefused, UsageError
from orbitrig.host.cli import main

EXAMPLE = Path(__file__).resolve().parents[2] / "examples" / "ring44.toml"
RIG = EXAMPLE.with_name("paper-bench-rig.toml")


def test_two_speeds_target_met_verified_and_stored(tmp_path: Path) -> None:
    events: list[dict] = []
    r = Routine(f"sim:{EXAMPLE}", tmp_path / "cal.json", [400.0, 600.0], 0.9e-6,
                max_duration_s=15.0, resource_options={"pace": "fast"},
                store=tmp_path / "store", progress=events.append)
    out = r.run()
    assert not out.interrupted
    assert [s.target_met for s in out.speeds] == [True, True]
    assert all(s.verification["passed"] for s in out.speeds)
    assert all(max(s.uncertainty_rms_rad.values()) <= 0.9e-6 for s in out.speeds)
    doc = json.loads((tmp_path / "cal.json").read_text())
    for s in doc["sensors"].values():
        assert 0 < s["crlb_rms_rad"] <= s["uncertainty_rms_rad"] * 1.5
    entries = history(tmp_path / "store", "RING-44")
    assert len(entries) == 1 and entries[0]["speeds_rpm"] == [400.0, 600.0]
    assert {e["event"] for e in events} >= {"acquire", "estimate", "verify", "verified"}
    # the two speeds' tables agree within their uncertainties
    c = compare(tmp_path / "cal.400rpm.json", tmp_path / "cal.600rpm.json")
    assert c.flagged == []


def test_a_sensor_moved_before_the_verification_is_refused(tmp_path: Path) -> None:
    moved = tmp_path / "moved.toml"
    moved.write_text(EXAMPLE.read_text().replace("angle_deg = 120.0", "angle_deg = 120.05"))
    r = Routine(f"sim:{EXAMPLE}", tmp_path / "cal.json", [500.0], 1.2e-6,
                max_duration_s=10.0, verify_resource=f"sim:{moved}",
                resource_options={"pace": "fast"}, store=tmp_path / "store")
    with pytest.raises(CalibrationRefused, match=r"sensor 's120': measured angle moved by "
                                                 r"\+0\.05"):
        r.run()
    assert not (tmp_path / "cal.json").exists()
    assert history(tmp_path / "store", "RING-44") == []
    assert (tmp_path / "cal.500rpm.verify.h5").exists()      # the recordings are kept


def test_bad_routine_options_are_refused(tmp_path: Path) -> None:
    with pytest.raises(UsageError, match="--speeds"):
        Routine("sim:x.toml", tmp_path / "c.json", [], 1e-6)
    with pytest.raises(UsageError, match="--target-urad"):
        Routine("sim:x.toml", tmp_path / "c.json", [300.0], 0.0)


def test_plan_scales_with_the_bound(capsys: pytest.CaptureFixture[str]) -> None:
    assert revolutions_for(0.5e-6, 1e-6, 10) == pytest.approx(40.0)
    assert main(["calibrate", "--plan", "--rig", str(RIG), "--speed", "500",
                 "--target-urad", "0.1", "--json"]) == 0
    a = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert main(["calibrate", "--plan", "--rig", str(RIG), "--speed", "500",
                 "--target-urad", "0.05", "--json"]) == 0
    b = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert b["revolutions"] == pytest.approx(4 * a["revolutions"], rel=0.03)
    assert a["seconds"] == pytest.approx(a["revolutions"] * 60 / 500)


def test_a_stop_request_keeps_what_was_recorded(tmp_path: Path) -> None:
    r: Routine

    def progress(ev: dict) -> None:
        if ev["event"] == "tick" and ev["elapsed_s"] > 0.3:
            r.stop.set()            # what Ctrl-C does

    r = Routine(f"sim:{EXAMPLE}", tmp_path / "cal.json", [500.0, 700.0], 0.3e-6,
                max_duration_s=30.0, resource_options={"pace": "realtime"},
                store=tmp_path / "store", progress=progress)
    out = r.run()
    assert out.interrupted and len(out.speeds) == 1
    assert [Path(p).exists() for p in out.speeds[0].recordings] == [True]
    assert not (tmp_path / "cal.json").exists()
    assert history(tmp_path / "store", "RING-44") == []

"""``orbitrig drive status|set-speed|stop|reset`` with the simulated drive (--sim)."""

from __future__ import annotations

import json
import uuid

import pytest

from orbitrig.host.cli import main


@pytest.fixture
def chan():
    return f"cli-{uuid.uuid4().hex[:8]}"


def last_json(out: str) -> dict:
    return json.loads(out.strip().splitlines()[-1])


def test_help(capsys):
    with pytest.raises(SystemExit) as e:
        main(["drive", "--help"])
    assert e.value.code == 0
    out = capsys.readouterr().out
    for a in ("status", "set-speed", "stop", "reset"):
        assert a in out


def test_status(chan, capsys):
    assert main(["drive", "status", "--interface", "virtual", "--channel", chan, "--sim",
                 "--json"]) == 0
    d = last_json(capsys.readouterr().out)
    assert d["state"] == "Disabled" and d["speed_rpm"] == 0 and d["error"] is None


def test_set_speed_wait(chan, capsys):
    assert main(["drive", "set-speed", "250", "--accel", "2500", "--wait", "--tolerance", "2",
                 "--settle-s", "0.1", "--channel", chan, "--sim", "--json"]) == 0
    d = last_json(capsys.readouterr().out)
    assert d["settled"] and d["state"] == "Running"
    assert d["speed_rpm"] == pytest.approx(250, abs=2) and d["target_rpm"] == 250


def test_set_speed_without_wait_and_stops(chan, capsys):
    assert main(["drive", "set-speed", "100", "--channel", chan, "--sim", "--json"]) == 0
    assert last_json(capsys.readouterr().out)["state"] == "Running"
    assert main(["drive", "stop", "--quick", "--wait", "--channel", chan, "--sim", "--json"]) == 0
    assert last_json(capsys.readouterr().out)["stopped"]
    assert main(["drive", "stop", "--decel", "500", "--channel", chan, "--sim"]) == 0
    assert main(["drive", "reset", "--channel", chan, "--sim"]) == 0


def test_rig_file_supplies_the_bus(tmp_path, examples_dir, capsys):
    text = (examples_dir / "paper-bench-rig.toml").read_text()
    rig = tmp_path / "rig.toml"
    rig.write_text(text.replace('can_channel = "orbitrig-drive"', 'can_channel = "cli-rig-bus"')
                   .replace("node_id = 1", "node_id = 9"))
    assert main(["drive", "status", "--rig", str(rig), "--sim", "--json"]) == 0
    assert last_json(capsys.readouterr().out)["drive"] == "drive node 9 on virtual:cli-rig-bus"


@pytest.mark.parametrize("argv, message", [
    (["status", "--channel", "cli-nobody", "--online-timeout", "0.2"], "no heartbeat within 0.2 s"),
    (["status", "--interface", "no-such-bus"], "cannot open the CAN bus"),
    (["set-speed", "1e9", "--sim", "--channel", "cli-range", "--protocol", "dbc"],
     "outside the DBC range"),
    (["set-speed", "1e9", "--sim", "--channel", "cli-range2"],
     "above the drive's max profile velocity (0x607F: 3000 rpm)"),
    (["set-speed", "100", "--hold", "-1", "--sim"], "--hold must be >= 0"),
    (["set-speed", "100", "--accel", "0", "--sim"], "--accel must be > 0"),
    (["status", "--rig", "/nonexistent/rig.toml"], "cannot read"),
    (["status", "--node-id", "0", "--sim"], "node_id must be 1..127"),
])
def test_errors_are_one_line(argv, message, capsys):
    assert main(["drive", *argv]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("orbitrig drive: error: ") and message in err
    assert len(err.splitlines()) == 1


@pytest.mark.parametrize("protocol", ["cia402", "dbc"])
def test_set_speed_ramps_holds_and_stops(chan, protocol, capsys):
    """One command: ramp to 300 rpm, hold it 1 s under the watchdog, ramp to rest, disable."""
    assert main(["drive", "set-speed", "300", "--accel", "3000", "--wait", "--settle-s", "0.1",
                 "--hold", "1", "--channel", chan, "--protocol", protocol, "--sim",
                 "--json"]) == 0
    out = capsys.readouterr().out
    d = last_json(out)
    assert d["held_s"] == 1 and d["held_rpm"] == pytest.approx(300, abs=2)
    assert d["stopped"] and abs(d["speed_rpm"]) <= 1.0
    assert d["state"] in ("Disabled", "Ready")
    assert out.count("Running") >= 3                    # the hold's status lines
    if protocol == "cia402":
        assert "(Operation enabled)" in out and d["profile_state"] != ""

"""``orbitrig sensor read|write|dump|program`` on simulated sensors."""

from __future__ import annotations

import json
import uuid

import pytest

from orbitrig.host.cli import main
from orbitrig.sim import icmq_chip as S


@pytest.fixture
def port():
    name = f"cli{uuid.uuid4().hex[:8]}"
    yield f"icmqsim://{name}"
    S.forget(name)


def last_json(out: str) -> dict:
    return json.loads(out.strip().splitlines()[-1])


def test_help_lists_actions(capsys):
    with pytest.raises(SystemExit) as e:
        main(["sensor", "--help"])
    assert e.value.code == 0
    out = capsys.readouterr().out
    for action in ("read", "write", "dump", "program"):
        assert action in out


def test_dump_edit_program_read(port, tmp_path, capsys):
    f = tmp_path / "s0.toml"
    assert main(["sensor", "dump", "--port", port + "?chprel=0x08", "-o", str(f),
                 "--sensor", "s0"]) == 0
    text = f.read_text()
    assert 'chip = "iC-MQX"' in text and 'sensor = "s0"' in text
    f.write_text(text + "\n[fields]\nSWAPAB = 1\n")
    capsys.readouterr()
    # The chip differs from the edited file: read --file says so and exits 1.
    assert main(["sensor", "read", "--port", port, "--file", str(f), "--json"]) == 1
    d = last_json(capsys.readouterr().out)
    assert d["release"] == "iC-MQX"
    assert d["differences"] == [{"address": 0x19, "name": "CFGABZ", "file": 0x10, "chip": 0,
                                 "fields": {"SWAPAB": {"file": 1, "chip": 0}}}]
    assert main(["sensor", "program", "--port", port, str(f), "--json"]) == 0
    d = last_json(capsys.readouterr().out)
    assert d["stored"] and d["steps"][0] == "END=0"
    assert main(["sensor", "read", "--port", port, "--file", str(f)]) == 0
    assert "chip matches" in capsys.readouterr().out
    assert main(["sensor", "read", "--port", port, "--file", str(f), "--eeprom"]) == 0
    assert "EEPROM matches" in capsys.readouterr().out


def test_write_and_dump_to_stdout(port, capsys):
    assert main(["sensor", "write", "--port", port, "INVB=1", "0x2E=0x3", "--json"]) == 0
    d = last_json(capsys.readouterr().out)
    assert d["changed"] == {"0x19": 0x40, "0x2E": 0x03} and not d["stored"]
    assert main(["sensor", "dump", "--port", port]) == 0
    out = capsys.readouterr().out
    assert "0x19 = 0x40   # CFGABZ: INVA=0 INVB=1" in out


def test_dump_eeprom_flags_a_bad_crc(port, capsys):
    assert main(["sensor", "dump", "--port", port + "?blank=1", "--eeprom", "--json"]) == 0
    d = last_json(capsys.readouterr().out)
    assert d["eeprom_crc_ok"] is False and "EEPROM CRC invalid" in d["toml"]


@pytest.mark.parametrize("argv, message", [
    (["read", "--port", "icmqsim://x?chprel=0"], "not an iC-MQ release"),
    (["read", "--port", "icmqsim://x?drop=99", "--timeout", "0.02", "--retries", "1",
      "--ready-timeout", "0"],
     "no answer within 0.02 s"),
    (["read", "--port", "/dev/orbitrig-none"], "cannot open"),
    (["write", "--port", "icmqsim://x?fresh=1", "INVA"], "expected NAME=VALUE"),
    (["write", "--port", "icmqsim://x?fresh=1", "FOO=1"], "unknown field"),
    (["program", "--port", "icmqsim://x?fresh=1", "/nonexistent/s0.toml"], "cannot read"),
    (["program", "--port", "icmqsim://x?stuck=0x2E", "CFG"], "read-back differs"),
    (["read", "--port", "icmqsim://x", "--timeout", "0"], "--timeout must be > 0"),
])
def test_errors_are_one_line(argv, message, capsys, tmp_path):
    if "CFG" in argv:
        cfg = tmp_path / "c.toml"
        img = bytearray(S.default_config())
        img[0x2E] = 0x77
        from orbitrig.host.icmq_config import SensorConfig
        cfg.write_text(SensorConfig(bytes(img)).to_toml())
        argv = [str(cfg) if a == "CFG" else a for a in argv]
    try:
        assert main(["sensor", *argv]) == 2
        err = capsys.readouterr().err.strip()
        assert err.startswith("orbitrig sensor: error: ") and message in err
        assert len(err.splitlines()) == 1
    finally:
        S.forget("x")

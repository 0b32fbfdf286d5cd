"""The operator's commands ``orbitrig acquire`` and ``orbitrig info`` (in-process)."""

from __future__ import annotations

import json

import h5py
import pytest

from orbitrig.host.cli import main
from tests.host.conftest import RIG_PATH


def _last_json(out: str) -> dict:
    return json.loads(out.strip().splitlines()[-1])


def test_acquire_then_info_json(fake_backend, tmp_path, capsys):
    out = tmp_path / "rec.h5"
    rc = main(["acquire", "--rig", str(RIG_PATH), "--resource", "fake:x", "-o", str(out),
               "-O", "duration_s=0.1", "--json", "--note", "bench run 3"])
    acq = _last_json(capsys.readouterr().out)
    assert rc == 0 and acq["stop_reason"] == "source_end"
    assert main(["info", str(out), "--json"]) == 0
    info = _last_json(capsys.readouterr().out)
    for key in ("format_version", "source", "duration_s", "words", "invalid_words", "edges",
                "analog", "overflow_events", "dropped_events", "has_truth"):
        assert key in info
    assert info["source"] == "fake:x" and info["format_version"] == "1.0"
    assert info["words"] == acq["words"] and info["edges"] == acq["edges"]
    assert info["analog"] == acq["analog"] and info["has_truth"] is True
    assert info["duration_s"] == pytest.approx(0.1, abs=0.011)
    with h5py.File(out) as f:
        assert f.attrs["note"] == "bench run 3"


def test_info_human_and_verify(fake_backend, tmp_path, capsys):
    out = tmp_path / "rec.h5"
    main(["acquire", "--rig", str(RIG_PATH), "--resource", "fake:x", "-o", str(out), "-q",
          "-O", "duration_s=0.05"])
    assert "recorded 0.05" in capsys.readouterr().out
    assert main(["info", str(out), "--verify", "--events"]) == 0
    text = capsys.readouterr().out
    assert "complete" in text and "s120" in text and "raw words and decoded views agree" in text
    with h5py.File(out, "r+") as f:
        f["edges/s0/tick"][3] += 7
    assert main(["info", str(out), "--verify", "--json"]) == 1
    assert _last_json(capsys.readouterr().out)["verified"] is False


@pytest.mark.parametrize("argv, words", [
    (["acquire", "--rig", str(RIG_PATH), "--resource", "nope:x", "-o", "{tmp}/a.h5"],
     "no backend 'nope'"),
    (["acquire", "--rig", "{tmp}/missing.toml", "-o", "{tmp}/a.h5"], "missing.toml: cannot read"),
    (["acquire", "--rig", str(RIG_PATH), "-o", "{tmp}/a.h5", "--duration", "1"],
     "RIO0: a real board needs its bitfile"),
    (["acquire", "--scenario", "s.toml", "--resource", "RIO0", "-o", "{tmp}/a.h5"],
     "--resource goes with --rig"),
    (["info", "{tmp}/none.h5"], "none.h5: no such file"),
])
def test_errors_are_one_line_with_status_2(fake_backend, tmp_path, capsys, argv, words):
    argv = [a.replace("{tmp}", str(tmp_path)) for a in argv]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert words in err and len(err.splitlines()) == 1 and "Traceback" not in err


def test_existing_output_needs_force(fake_backend, tmp_path, capsys):
    out = tmp_path / "rec.h5"
    out.write_bytes(b"old")
    argv = ["acquire", "--rig", str(RIG_PATH), "--resource", "fake:x", "-o", str(out), "-q",
            "-O", "duration_s=0.02"]
    assert main(argv) == 2
    assert "file exists" in capsys.readouterr().err and out.read_bytes() == b"old"
    assert main(argv + ["--force"]) == 0


@pytest.mark.parametrize("cmd", ["acquire", "info"])
def test_help(cmd, capsys):
    with pytest.raises(SystemExit) as exc:
        main([cmd, "--help"])
    assert exc.value.code == 0
    assert "usage: orbitrig " + cmd in capsys.readouterr().out


def test_bad_duration_is_an_argparse_error(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["acquire", "--scenario", "x.toml", "-o", "x.h5", "--duration", "-3"])
    assert exc.value.code == 2 and "must be > 0" in capsys.readouterr().err

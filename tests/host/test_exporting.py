"""orbitrig export: the files it refuses to write, and a TDMS/MAT of an imported recording."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from orbitrig.host.cli import main
from orbitrig.host.errors import OutputError, UsageError
from orbitrig.host.exporting import export_recording, mat_name
from orbitrig.host.importing.base import import_recording
from orbitrig.host.recording import Recording

from tests.host.test_importing import RIG, _csv


@pytest.fixture
def recording(tmp_path: Path) -> Path:
    rig = tmp_path / "rig.toml"
    rig.write_text(RIG)
    src = tmp_path / "capture.csv"
    _csv(src)
    return import_recording(src, tmp_path / "rec.h5", rig).path


def test_refusals(recording, tmp_path):
    with pytest.raises(UsageError, match="--to xls: use tdms or mat"):
        export_recording(recording, tmp_path / "x.xls", "xls")
    (tmp_path / "taken.tdms").write_text("")
    with pytest.raises(OutputError, match="taken.tdms: file exists"):
        export_recording(recording, tmp_path / "taken.tdms", "tdms")
    with pytest.raises(OutputError, match="does not exist; create it first"):
        export_recording(recording, tmp_path / "no" / "x.tdms", "tdms")
    assert not list(tmp_path.glob(".*exporting"))


def test_tdms_and_mat_of_an_imported_recording(recording, tmp_path, capsys):
    from nptdms import TdmsFile
    from scipy.io import loadmat

    assert main(["export", str(recording), "--to", "tdms", "-o", str(tmp_path / "r.tdms")]) == 0
    assert "TDMS of" in capsys.readouterr().out
    f = TdmsFile.read(str(tmp_path / "r.tdms"))
    with Recording.open(recording) as rec:
        a = rec.edges("a")
        assert np.array_equal(f["edges"]["a tick"][:], a.tick)
        assert np.allclose(f["edges"]["a seconds"][:], rec.seconds(a.tick))
        assert f.properties["attr_source_format"] == "csv"
        res = export_recording(recording, tmp_path / "r.mat", "mat")
        m = loadmat(str(res.path), simplify_cells=True)
        assert np.array_equal(m["edges"]["b"]["level"], rec.edges("b").level)
    assert mat_name("s-0") == "s_0" and mat_name("0a") == "x0a"

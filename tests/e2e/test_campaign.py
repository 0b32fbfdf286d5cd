"""``orbitrig campaign`` on a local Dask cluster: short emulated items calibrated on a reference
and diagnosed, a failing item reported without losing the others, a re-run that skips what is
done, results equal to ``orbitrig diagnose``, and a cluster that listens on loopback only."""

from __future__ import annotations

import json
import os

import pandas as pd
import psutil
import pytest

from orbitrig.host.campaign import dask_client
from orbitrig.host.cli import main


def manifest(tmp_path, examples_dir) -> str:
    (tmp_path / "broken.h5").write_text("this is not an HDF5 file")
    text = f"""
[campaign]
name = "e2e"
duration_s = 1.5
keep_recordings = true
calibration = {{ reference = {{ bearing = "healthy" }} }}
id = "{{bearing}}-{{speed_rpm}}"

[[item]]
recording = "broken.h5"
labels = {{ bearing = "broken", speed_rpm = 500 }}

[[matrix]]
scenario = "{examples_dir / 'paper-bench.toml'}"
[[matrix.axis]]
levels = [{{ bearing = "healthy", unset = ["defect"] }}, {{ bearing = "defect" }}]
[[matrix.axis]]
label = "speed_rpm"
key = "run.speed_rpm"
values = [500]
"""
    p = tmp_path / "campaign.toml"
    p.write_text(text)
    return str(p)


def test_campaign_runs_reports_failures_and_skips_on_rerun(tmp_path, examples_dir, capsys):
    man, out = manifest(tmp_path, examples_dir), tmp_path / "results"
    assert main(["campaign", man, "-o", str(out), "--workers", "2", "--json"]) == 1
    doc = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert (doc["ok"], doc["failed"], doc["ran"], doc["skipped"]) == (2, 1, 3, 0)
    assert doc["workers"] == 2 and doc["scheduler"].startswith("tcp://127.0.0.1:")
    assert doc["failures"][0]["id"] == "broken-500"
    assert "broken.h5" in doc["failures"][0]["error"]

    df = pd.read_csv(out / "results.csv")
    assert list(df["id"]) == ["broken-500", "healthy-500", "defect-500"]
    assert list(df["status"]) == ["failed", "ok", "ok"]
    ok = df.set_index("id")
    # the defect raises both indicators; the fault order is the emulator's
    assert ok.loc["defect-500", "angle_L_m"] > 3 * ok.loc["healthy-500", "angle_L_m"]
    assert ok.loc["defect-500", "angle_I"] > ok.loc["healthy-500", "angle_I"] + 0.1
    assert abs(ok.loc["defect-500", "fault_order_estimated"]
               - ok.loc["defect-500", "truth_fault_order"]) < 0.01
    # the defect run used the table made on the healthy run
    assert "calibration" in ok.loc["defect-500", "calibration"]
    assert os.path.isfile(ok.loc["healthy-500", "calibration_table"])
    assert pd.read_parquet(out / "results.parquet").shape == df.shape
    html = (out / "report.html").read_text(encoding="utf-8")
    assert html.count("data:image/png;base64,") == 4 and "broken.h5" in html

    # the same figures as `orbitrig diagnose` with the same table
    rec = ok.loc["defect-500", "recording"]
    assert main(["diagnose", rec, "--calibration", ok.loc["healthy-500", "calibration_table"],
                 "--json"]) == 0
    d = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert d["semi_major_axis_m"] == pytest.approx(ok.loc["defect-500", "angle_L_m"], rel=1e-9)
    assert d["spectral_indicator"] == pytest.approx(ok.loc["defect-500", "angle_I"], rel=1e-9)

    # re-run: the finished items are skipped (their stored rows untouched), the failed one retried
    stamps = {p.name: p.stat().st_mtime_ns for p in (out / "items").iterdir()}
    assert main(["campaign", man, "-o", str(out), "--workers", "1", "--json"]) == 1
    again = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert (again["ran"], again["skipped"], again["ok"], again["failed"]) == (1, 2, 2, 1)
    changed = [n for n, t in stamps.items() if (out / "items" / n).stat().st_mtime_ns != t]
    assert len(changed) == 1
    df2 = pd.read_csv(out / "results.csv")
    assert df2.loc[2, "angle_I"] == df.loc[2, "angle_I"]

    # a recorded item: the defect run's recording as a recording gives the same figures
    with open(man, "a") as f:
        f.write(f'\n[[item]]\nrecording = "{rec}"\n'
                'labels = { bearing = "recorded", speed_rpm = 500 }\n')
    assert main(["campaign", man, "-o", str(out), "--workers", "1", "--json"]) == 1
    third = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert (third["ran"], third["skipped"], third["ok"]) == (2, 2, 3)
    df3 = pd.read_csv(out / "results.csv").set_index("id")
    assert df3.loc["recorded-500", "kind"] == "recording"
    assert df3.loc["recorded-500", "angle_L_m"] == df3.loc["defect-500", "angle_L_m"]
    assert df3.loc["recorded-500", "probe_I"] == df3.loc["defect-500", "probe_I"]


def test_local_cluster_listens_on_loopback_only():
    with dask_client(workers=1) as client:
        info = client.scheduler_info()
        addrs = [info["address"], *info["workers"]]
        assert all(a.startswith("tcp://127.0.0.1:") for a in addrs)
        procs = [psutil.Process()] + psutil.Process().children(recursive=True)
        listening = [c.laddr for p in procs for c in p.net_connections(kind="inet")
                     if c.status == psutil.CONN_LISTEN]
        assert listening and all(a.ip == "127.0.0.1" for a in listening)

"""Campaign manifests, content keys, the result store, the task's failure rows, the table and
the report — without a Dask cluster (tests/e2e/test_campaign.py runs one)."""

from __future__ import annotations

import json
import math
import tomllib
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from orbitrig.host.campaign import ResultStore, plan_campaign, results_table
from orbitrig.host.campaign_manifest import (apply_overrides, assign_keys, flatten_overrides,
                                             load_manifest, to_toml)
from orbitrig.host.campaign_report import campaign_report, group, separation
from orbitrig.host.campaign_task import check_diagnosis_options, manifest_options, run_item
from orbitrig.host.cli import main
from orbitrig.host.errors import ManifestError

ROOT = Path(__file__).resolve().parents[2]
BENCH = ROOT / "examples" / "paper-bench.toml"


def write(tmp: Path, text: str, name: str = "m.toml") -> Path:
    p = tmp / name
    p.write_text(text, encoding="utf-8")
    return p


MATRIX = f"""
[campaign]
name = "t"
duration_s = 1.5
[[matrix]]
scenario = "{BENCH}"
set = {{ "run.seed" = 7 }}
[[matrix.axis]]
levels = [{{ bearing = "healthy", unset = ["defect"] }},
          {{ bearing = "2.8 mm", set = {{ "defect.width_m" = 2.8e-3 }} }},
          {{ bearing = "6 mm", set = {{ defect = {{ width_m = 6e-3, depth_m = 20e-6 }} }} }}]
[[matrix.axis]]
label = "speed_rpm"
key = "run.speed_rpm"
values = [200, 500]
"""


# -- TOML writing ------------------------------------------------------------------------------
@pytest.mark.parametrize("name", ["paper-bench.toml", "paper-bench-healthy.toml",
                                  "paper-bench-rig.toml", "paper-study/bench.toml"])
def test_to_toml_round_trips_the_examples(name):
    doc = tomllib.loads((ROOT / "examples" / name).read_text())
    assert tomllib.loads(to_toml(doc)) == doc


def test_to_toml_nested_tables_arrays_and_awkward_values():
    doc = {"title": 'a "quoted" \\ name\nwith é', "physics": {
        "n_nodes": 10, "k_b": {"test": 1.2e10, "main 1": 3.0},
        "disk": [{"z_m": 0.1, "mass_kg": 2.0}, {"z_m": 0.5, "mass_kg": 1.0}]},
        "run": {"speed_profile": [[0.0, 200.0], [1.0, 500.0]], "flag": False, "big": 1e300,
                "tiny": 5e-324, "neg": -0.0},
        "sensor": [{"name": "s0", "noise_rad": 1e-5}, {"name": "s1"}], "inf": math.inf}
    back = tomllib.loads(to_toml(doc))
    assert back == doc
    nan = tomllib.loads(to_toml({"x": {"v": math.nan}}))
    assert math.isnan(nan["x"]["v"])


# -- overrides ---------------------------------------------------------------------------------
def test_overrides_set_unset_and_array_entries():
    doc = tomllib.loads(BENCH.read_text())
    new = apply_overrides(doc, {"run.speed_rpm": 300, "sensor.*.noise_rad": 1e-4,
                                "sensor.s120.hysteresis_deg": 1.0,
                                "physics.cage_phase_deg": 6.5}, ["defect"], "w")
    assert new["run"]["speed_rpm"] == 300
    assert "defect" not in new and "defect" in doc          # a copy, the template untouched
    assert [s["noise_rad"] for s in new["sensor"]] == [1e-4] * 3
    assert new["sensor"][1]["hysteresis_deg"] == 1.0 and "hysteresis_deg" not in new["sensor"][0]
    assert new["physics"] == {"cage_phase_deg": 6.5}
    assert flatten_overrides({"defect": {"width_m": 1e-3}, "run.seed": 2}, "w") == \
        {"defect.width_m": 1e-3, "run.seed": 2}


@pytest.mark.parametrize("set_, unset, message", [
    ({"sensor.s9.noise_rad": 1.0}, [], "no entry named 's9'"),
    ({"sensor.noise_rad": 1.0}, [], "array of tables"),
    ({"run": 3}, [], "that is a table"),
    ({"run.speed_rpm.x": 3}, [], "is a value, not a table"),
    ({}, ["nothing.here"], "no [nothing]"),
    ({}, ["run.nope"], "no such key"),
])
def test_override_errors_name_the_key(set_, unset, message):
    doc = tomllib.loads(BENCH.read_text())
    with pytest.raises(ManifestError) as e:
        apply_overrides(doc, set_, unset, "M.toml: [[item]] #1")
    assert message in str(e.value) and "M.toml: [[item]] #1" in str(e.value)


# -- manifests ---------------------------------------------------------------------------------
def test_matrix_expands_in_order_with_labels_and_derived_scenarios(tmp_path):
    man = load_manifest(write(tmp_path, MATRIX))
    assert [it.id for it in man.items] == ["healthy_200", "healthy_500", "2.8-mm_200",
                                           "2.8-mm_500", "6-mm_200", "6-mm_500"]
    it = man.item("6-mm_500")
    assert it.labels == {"bearing": "6 mm", "speed_rpm": 500}
    doc = tomllib.loads(it.scenario_text)
    assert doc["run"] == {**tomllib.loads(BENCH.read_text())["run"], "duration_s": 1.5,
                          "speed_rpm": 500, "seed": 7}
    assert doc["defect"]["width_m"] == 6e-3 and doc["defect"]["depth_m"] == 20e-6
    assert "defect" not in tomllib.loads(man.item("healthy_200").scenario_text)
    assert it.scenario_text.startswith("# derived by orbitrig campaign from paper-bench.toml")
    assert man.outputs == ("csv", "parquet") and man.calibration.mode == "self"


def test_items_recordings_ids_and_reference_calibration(tmp_path):
    rec = write(tmp_path, "not really hdf5", "r.h5")
    text = f"""
[campaign]
id = "{{bearing}}-{{speed_rpm}}"
calibration = {{ reference = {{ bearing = "healthy" }}, match = ["speed_rpm"] }}
[[item]]
recording = "r.h5"
labels = {{ bearing = "healthy", speed_rpm = 200 }}
[[item]]
scenario = "{BENCH}"
labels = {{ bearing = "defect", speed_rpm = 200 }}
[[item]]
scenario = "{BENCH}"
labels = {{ bearing = "healthy", speed_rpm = 500 }}
[[item]]
scenario = "{BENCH}"
labels = {{ bearing = "defect", speed_rpm = 500 }}
"""
    man = load_manifest(write(tmp_path, text))
    assert man.items[0].recording == rec and man.items[0].kind == "recording"
    assert [(it.id, it.reference) for it in man.items] == [
        ("healthy-200", None), ("defect-200", "healthy-200"), ("healthy-500", None),
        ("defect-500", "healthy-500")]


@pytest.mark.parametrize("text, message", [
    ("[campaign]\nnmae = 1\n[[item]]\nrecording = 'x'\n", "[campaign]: unknown key 'nmae'"),
    ("[[item]]\nrecording = 'missing.h5'\n", "missing.h5"),
    ("[[item]]\nlabels = { a = 1 }\n", "give either recording"),
    ("[campaign]\nname = 'x'\n", "nothing to do"),
    (f"[[item]]\nscenario = '{BENCH}'\nlabels = {{ status = 1 }}\n", "is a result column"),
    (f"[[item]]\nscenario = '{BENCH}'\nlabels = {{ a = 1 }}\n[[item]]\nscenario = '{BENCH}'\n"
     "labels = { a = 1 }\n", "two items get the id '1'"),
    (f"[[matrix]]\nscenario = '{BENCH}'\n[[matrix.axis]]\nlabel = 'x'\n", "give either values"),
    (f"[campaign]\ncalibration = {{ reference = {{ b = 'h' }} }}\n[[item]]\nscenario = '{BENCH}'\n"
     "labels = { b = 'd' }\n", "no item has the labels"),
    (f"[diagnosis]\nsegment_revs = 'x'\n[[item]]\nscenario = '{BENCH}'\n",
     "[diagnosis].segment_revs"),
    ("not = [toml", "not valid TOML"),
    (f"[report]\nx = 'defect'\n[[item]]\nscenario = '{BENCH}'\nlabels = {{ a = 1 }}\n",
     "[report].x = 'defect': no item has that label"),
])
def test_manifest_errors_are_one_line_naming_file_and_key(tmp_path, text, message):
    p = write(tmp_path, text)
    with pytest.raises(ManifestError) as e:
        load_manifest(p)
    assert message in str(e.value) and "\n" not in str(e.value)
    assert str(p) in str(e.value) or "missing.h5" in message


def test_diagnosis_options_checked_before_running(tmp_path):
    check_diagnosis_options({"harmonics": "2-10", "probe_notch": ["380:460"]}, "m")
    with pytest.raises(ManifestError, match="harmonics"):
        check_diagnosis_options({"harmonics": "ten"}, "m")
    with pytest.raises(ManifestError, match="orbit_notch"):
        check_diagnosis_options({"orbit_notch": ["9:1"]}, "m")
    d, o = manifest_options({"segment_revs": 8.0, "fault_method": 3, "no_probes": True,
                             "exact": True})
    assert d.segment_revs == 8.0 and d.fault_method == 3 and not d.use_probes and o.exact


# -- keys and the store ------------------------------------------------------------------------
def test_keys_follow_content_not_labels(tmp_path):
    m1 = load_manifest(write(tmp_path, MATRIX))
    assign_keys(m1, "v")
    k1 = {it.id: it.key for it in m1.items}
    assert len(set(k1.values())) == len(k1)
    m2 = load_manifest(write(tmp_path, MATRIX.replace('bearing = "healthy"', 'bearing = "ok"'),
                             "m2.toml"))
    assign_keys(m2, "v")
    assert m2.item("ok_200").key == k1["healthy_200"]              # relabelled: same result
    m3 = load_manifest(write(tmp_path, MATRIX.replace("duration_s = 1.5", "duration_s = 2.0"),
                             "m3.toml"))
    assign_keys(m3, "v")
    assert all(m3.item(i).key != k for i, k in k1.items())         # other content: recompute
    m4 = load_manifest(write(tmp_path, MATRIX + "[diagnosis]\nsegment_revs = 8.0\n", "m4.toml"))
    assign_keys(m4, "v")
    assert m4.item("healthy_200").key != k1["healthy_200"]


def test_reference_content_changes_the_dependent_keys(tmp_path):
    def man(depth: str) -> dict:
        t = f"""
[campaign]
calibration = {{ reference = {{ b = "h" }} }}
[[item]]
scenario = "{BENCH}"
labels = {{ b = "h" }}
set = {{ "run.seed" = {depth} }}
[[item]]
scenario = "{BENCH}"
labels = {{ b = "d" }}
"""
        m = load_manifest(write(tmp_path, t, f"r{depth}.toml"))
        assign_keys(m)
        return {it.id: it.key for it in m.items}
    a, b = man("1"), man("2")
    assert a["h"] != b["h"] and a["d"] != b["d"]


def test_result_store_atomic_and_never_trusts_a_bad_file(tmp_path):
    st = ResultStore(tmp_path)
    st.put({"key": "abc", "status": "ok", "x": 1.5})
    assert st.get("abc") == {"key": "abc", "status": "ok", "x": 1.5}
    assert not list((tmp_path / "items").glob("*.tmp*"))
    (tmp_path / "items" / "bad.json").write_text("{half")
    (tmp_path / "items" / "other.json").write_text(json.dumps({"key": "different"}))
    assert st.get("bad") is None and st.get("other") is None and st.get("none") is None


def test_plan_skips_finished_items_and_reruns_failed_ones(tmp_path):
    m = write(tmp_path, MATRIX)
    out = tmp_path / "out"
    plan = plan_campaign(m, out)
    assert len(plan.todo) == 6 and not plan.done
    assert sorted(p.name for p in (out / "scenarios").iterdir()) == sorted(
        f"{it.id}.toml" for it in plan.todo)
    st = ResultStore(out)
    st.put({"key": plan.todo[0].key, "id": plan.todo[0].id, "status": "ok", "angle_I": 1.0})
    st.put({"key": plan.todo[1].key, "id": plan.todo[1].id, "status": "failed", "error": "x"})
    again = plan_campaign(m, out)
    assert [it.id for it in again.done] == [plan.todo[0].id]
    assert len(again.todo) == 5
    assert len(plan_campaign(m, out, force=True).todo) == 6
    df = results_table(again)
    assert list(df["status"]) == ["ok", "failed", "pending", "pending", "pending", "pending"]
    assert list(df.columns[:3]) == ["id", "bearing", "speed_rpm"]
    assert df.loc[0, "angle_I"] == 1.0 and df.loc[1, "error"] == "x"


def test_plan_refuses_a_file_as_output(tmp_path):
    f = write(tmp_path, "x", "out")
    with pytest.raises(Exception, match="is a file"):
        plan_campaign(write(tmp_path, MATRIX), f)


# -- the task ----------------------------------------------------------------------------------
def test_failing_item_gives_a_failed_row_with_one_line(tmp_path):
    bad = write(tmp_path, "not hdf5", "bad.h5")
    spec = {"id": "x", "key": "k", "kind": "recording", "pace": "fast", "diagnosis": {},
            "calibration": {"mode": "self", "path": None}, "recording": str(bad),
            "table_file": str(tmp_path / "t.json")}
    row = run_item(spec)
    assert row["status"] == "failed" and str(bad) in row["error"] and "\n" not in row["error"]
    assert row["id"] == "x" and row["key"] == "k" and row["wall_s"] >= 0
    ref = {"id": "r", "status": "failed", "error": "boom"}
    spec2 = dict(spec, recording=str(ROOT / "nope.h5"), calibration={"mode": "reference"})
    assert run_item(spec2, ref)["status"] == "failed"


# -- figures and the report --------------------------------------------------------------------
def synthetic_table() -> pd.DataFrame:
    rng = np.random.default_rng(1)
    rows = []
    for b, size in (("healthy", 0.0), ("1.8 mm", 1.0), ("6 mm", 5.0)):
        for rpm in (500, 200):
            for r in range(3):
                row = {"id": f"{b}-{rpm}-{r}", "bearing": b, "speed_rpm": rpm, "repeat": r,
                       "status": "ok", "error": "",
                       "angle_L_m": (0.3 + size + 0.01 * r) * 1e-6,
                       "angle_I": 0.01 + size / 5 + 0.001 * r,
                       "probe_L_m": (0.3 + size) * 1e-6 * (1 + 0.01 * rng.standard_normal()),
                       "probe_I": 0.01 + size / 5}
                for k in range(1, 11):
                    row[f"angle_E{k}_m2"] = (size + 0.01) * 1e-13 / k
                    row[f"probe_E{k}_m2"] = (size + 0.02) * 1e-13 / k
                rows.append(row)
    rows.append({"id": "broken", "bearing": "healthy", "speed_rpm": 500, "repeat": 9,
                 "status": "failed", "error": "scenario: bad key"})
    return pd.DataFrame(rows)


def test_grouping_means_std_and_separation():
    df = synthetic_table()
    g = group(df, "bearing", "speed_rpm", "angle_L_m")
    assert g.x_levels == ["healthy", "1.8 mm", "6 mm"] and g.series_levels == [200, 500]
    assert np.all(g.n == 3)                          # the failed row is left out
    assert g.mean[0, 0] == pytest.approx(0.31e-6)
    assert g.std[0, 0] == pytest.approx(0.01e-6)     # sample std (ddof = 1) of 0.30, 0.31, 0.32
    assert separation(g) == [[True, True], [True, True]]
    df.loc[df["bearing"] == "1.8 mm", "angle_L_m"] = 0.31e-6
    assert separation(group(df, "bearing", "speed_rpm", "angle_L_m"))[0] == [False, True]


def test_campaign_report_is_self_contained(tmp_path):
    text = f"[[item]]\nscenario = '{BENCH}'\nlabels = {{ bearing = 'x', speed_rpm = 1 }}\n"
    man = load_manifest(write(tmp_path, text))
    written = campaign_report(man, synthetic_table(), tmp_path / "out")
    html = written[0].read_text(encoding="utf-8")
    assert html.count("data:image/png;base64,") == 4 and "<script" not in html
    assert "scenario: bad key" in html and "healthy &lt; 1.8 mm &lt; 6 mm: all" in html
    assert sorted(p.name for p in written[1:]) == ["harmonics-angle.png", "harmonics-probe.png",
                                                   "indicator-I.png", "indicator-L.png"]


# -- the command line --------------------------------------------------------------------------
def test_cli_bad_manifest_is_one_line(tmp_path, capsys):
    p = write(tmp_path, "[campaign]\nworkers = 3\n[[item]]\nrecording = 'x'\n")
    assert main(["campaign", str(p), "-o", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("orbitrig campaign: error:") and "unknown key 'workers'" in err
    assert len(err.splitlines()) == 1


def test_cli_list_shows_items_without_running(tmp_path, capsys):
    p = write(tmp_path, MATRIX)
    assert main(["campaign", str(p), "-o", str(tmp_path / "o"), "--list", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert [i["id"] for i in doc["items"]][:2] == ["healthy_200", "healthy_500"]
    assert not any(i["done"] for i in doc["items"])
    assert not (tmp_path / "o" / "items").exists()
    assert main(["campaign", str(p), "-o", str(tmp_path / "o"), "--workers", "0"]) == 2


def test_cli_ctrl_c_keeps_what_is_done_and_says_how_to_go_on(tmp_path, capsys, monkeypatch):
    import orbitrig.host.campaign as campaign

    def interrupted(plan, *a, on_row=None, **kw):
        row = {"key": plan.todo[0].key, "id": plan.todo[0].id, "status": "ok", "angle_I": 2.0}
        plan.store.put(row)
        plan.rows[row["key"]] = row
        raise KeyboardInterrupt
    monkeypatch.setattr(campaign, "run_campaign", interrupted)
    out = tmp_path / "o"
    assert main(["campaign", str(write(tmp_path, MATRIX)), "-o", str(out), "--no-report"]) == 130
    assert "run the same command again" in capsys.readouterr().err
    df = pd.read_csv(out / "results.csv")
    assert list(df["status"]) == ["ok"] + ["pending"] * 5 and df.loc[0, "angle_I"] == 2.0


def test_a_reference_without_its_table_runs_again(tmp_path):
    text = f"""
[campaign]
calibration = {{ reference = {{ b = "h" }} }}
[[item]]
scenario = "{BENCH}"
labels = {{ b = "h" }}
[[item]]
scenario = "{BENCH}"
labels = {{ b = "d" }}
"""
    m, out = write(tmp_path, text), tmp_path / "out"
    plan = plan_campaign(m, out)
    table = out / "calibration" / "t.json"
    st = ResultStore(out)
    st.put({"key": plan.todo[0].key, "status": "ok", "calibration_table": str(table)})
    st.put({"key": plan.todo[1].key, "status": "ok"})
    table.parent.mkdir()
    table.write_text("{}")
    assert [it.id for it in plan_campaign(m, out).todo] == []
    table.unlink()
    again = plan_campaign(m, out)
    assert [it.id for it in again.todo] == ["h"] and [it.id for it in again.done] == ["d"]
    assert (out / "scenarios" / "h.toml").is_file()

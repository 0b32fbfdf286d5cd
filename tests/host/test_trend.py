"""orbitrig trend: the time index, the windows and their marks, the flattening of the
diagnosis, the alarms, segments of one run, and the command (windows run in-process)."""

from __future__ import annotations

import datetime
import json
import math
from pathlib import Path

import h5py
import numpy as np
import pytest

from orbitrig.fpga.words import Edges
from orbitrig.host.acquire import acquire
from orbitrig.host.cli import main
from orbitrig.host.errors import TrendError, UsageError
from orbitrig.host.pipeline import RecordingArrays, diagnose, read_recording
from orbitrig.host.recording_format import event_row
from orbitrig.host.rio import open_session
from orbitrig.host.trend import AlarmSet, TrendOptions, flatten, parse_alarm, read_trend, run_trend
from orbitrig.host.trend import index as X
from orbitrig.host.trend import source as S

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"


def _record(scenario_text: str, out: Path, duration: float) -> Path:
    scen = out.with_suffix(".toml")
    assert "\nduration_s = 10.0\n" in scenario_text
    scen.write_text(scenario_text.replace("\nduration_s = 10.0\n", f"\nduration_s = {duration}\n",
                                          1), encoding="utf-8")
    with open_session(f"sim:{scen}", pace="fast") as board:
        acquire(board, out, duration_s=duration, quiet=True, overwrite=True,
                handle_signals=False)
    return out


def _bench(extra: str = "") -> str:
    return (EXAMPLES / "paper-bench.toml").read_text(encoding="utf-8") + extra


@pytest.fixture(scope="module")
def rec(tmp_path_factory) -> Path:
    """12 s of the defect bench, a sensor dropout of s0 at 9.2 s (an edge gap)."""
    tmp = tmp_path_factory.mktemp("trend")
    return _record(_bench('\n[faults.sensor_dropout]\nsensor = "s0"\nat_s = 9.2\n'
                          'duration_s = 0.05\n'), tmp / "rec.h5", 12.0)


# -- the flattening ----------------------------------------------------------------------------
def test_flatten_joins_nested_keys_and_spreads_lists() -> None:
    row = flatten({"a": 1.5, "b": {"c": 2, "d": {"e": True}}, "v": [1.0, 2.0],
                   "harmonic_energy": [[2, 1e-13, 2e-13], [3, 3e-13, 4e-13]],
                   "bearing_faults": [{"name": "bpfo", "order": 3.1, "amp": 0.2},
                                      {"name": "bpfi", "order": 4.9, "amp": 0.1}],
                   "notes": ["x", "y"], "bad": float("nan"), "empty": []})
    assert row["a"] == 1.5 and row["b_c"] == 2 and row["b_d_e"] is True
    assert row["v_0"] == 1.0 and row["v_1"] == 2.0
    assert row["harmonic_energy_2_1"] == 1e-13 and row["harmonic_energy_3_2"] == 4e-13
    assert row["bearing_faults_bpfo_order"] == 3.1 and row["bearing_faults_bpfi_amp"] == 0.1
    assert "bearing_faults_bpfo_name" not in row
    assert json.loads(row["notes"]) == ["x", "y"] and row["empty"] == "[]"
    assert row["bad"] is None


def test_flatten_labels_list_items_by_index_without_a_name() -> None:
    row = flatten({"peaks": [{"hz": 10.0}, {"hz": 20.0}]})
    assert row == {"peaks_0_hz": 10.0, "peaks_1_hz": 20.0}


def test_flatten_joins_the_labels_where_one_repeats() -> None:
    row = flatten({"bearing_faults": [{"channel": "a0", "fault": "inner", "snr_db": 9.0},
                                      {"channel": "a1", "fault": "inner", "snr_db": 7.0}],
                   "envelope": [{"channel": "a0", "speed_hz": 8.3}]})
    assert row == {"bearing_faults_inner_a0_snr_db": 9.0, "bearing_faults_inner_a1_snr_db": 7.0,
                   "envelope_a0_speed_hz": 8.3}
    same = flatten({"x": [{"name": "p", "v": 1}, {"name": "p", "v": 2}]})
    assert same == {"x_0_name": "p", "x_0_v": 1, "x_1_name": "p", "x_1_v": 2}


# -- the alarms --------------------------------------------------------------------------------
def test_alarms_parse_aliases_and_units() -> None:
    a = parse_alarm("L>1um")
    assert (a.column, a.op, a.threshold) == ("semi_major_axis_m", ">", pytest.approx(1e-6))
    assert parse_alarm("I >= 0.05").column == "spectral_indicator"
    assert parse_alarm("speed_rpm<450").threshold == 450.0
    assert parse_alarm("Lp>0.5µm").threshold == pytest.approx(0.5e-6)
    for bad, word in (("I=0.05", "COLUMN>VALUE"), ("I>0.05parsec", "unit 'parsec'"),
                      (">3", "COLUMN>VALUE")):
        with pytest.raises(UsageError, match=word):
            parse_alarm(bad)


def _rows(values: list[float | None]) -> list[dict]:
    return [{"t_start_s": 10.0 * i, "t_end_s": 10.0 * i + 10, "status": "ok",
             "spectral_indicator": v} for i, v in enumerate(values)]


def test_an_alarm_is_raised_after_persist_windows_and_cleared_past_the_hysteresis() -> None:
    s = AlarmSet([parse_alarm("I>0.05")], persist=3, hysteresis=0.1)
    vals = [0.01, 0.06, 0.07, 0.04, 0.06, 0.06, 0.06, 0.049, 0.048, 0.047, 0.044, None, 0.04,
            0.03]
    raised, cleared, active = [], [], []
    for r in _rows(vals):
        for e in s.feed(r):
            (raised if e.raised else cleared).append(r["t_start_s"])
        active.append(r["alarm"])
    # 0.06, 0.07 then a dip: not yet; three in a row from 40 s: raised at 60 s
    assert raised == [60.0]
    # 0.049/0.048/0.047 are inside the band (above 0.045): still active; 0.044, (missing),
    # 0.04, 0.03 are three below it: cleared at the third
    assert cleared == [130.0]
    assert active[5] is False and active[6] is True and active[12] is True and active[13] is False


def test_an_alarm_on_an_unknown_column_names_it() -> None:
    s = AlarmSet([parse_alarm("nonsense_m>1")])
    with pytest.raises(UsageError, match="no column 'nonsense_m'"):
        s.feed(_rows([0.1])[0])


def test_alarm_rule_values_are_checked() -> None:
    with pytest.raises(UsageError, match="--alarm-persist"):
        AlarmSet([], persist=0)
    with pytest.raises(UsageError, match="--alarm-hysteresis"):
        AlarmSet([], hysteresis=1.5)


# -- the time index ----------------------------------------------------------------------------
def _fake_recording(path: Path, ticks: np.ndarray) -> None:
    with h5py.File(path, "w", libver="latest") as f:
        f.attrs.update({"start_tick": 0, "start_time": "2026-01-01T00:00:00+00:00",
                        "clock_hz": 80e6, "rig": "rig text"})
        for k, dt in (("tick", np.int64), ("level", np.uint8), ("seq", np.uint16)):
            data = ticks if k == "tick" else np.zeros(ticks.size, dt)
            f.create_dataset(f"edges/s0/{k}", data=data, maxshape=(None,), chunks=(4096,))


def test_index_spans_hold_every_row_of_a_time_span_also_around_damaged_ticks(tmp_path) -> None:
    rng = np.random.default_rng(1)
    ticks = np.cumsum(rng.integers(1000, 3000, 50_000)).astype(np.int64)
    bad = (2 * X.STRIDE, 3 * X.STRIDE, 12_345)   # damaged timestamps, two on sampled rows
    ticks[bad[0]] = ticks[-1] * 10          # far in the future
    ticks[bad[1]] = 5                       # far in the past
    ticks[bad[2]] = ticks[-1] * 3
    p = tmp_path / "r.h5"
    _fake_recording(p, ticks)
    with h5py.File(p, "r") as f:
        idx = X.update(None, f)
    c = idx.columns["edges/s0"]
    assert c.rows == ticks.size and c.tick.size == math.ceil(ticks.size / X.STRIDE)
    for t0, t1 in ((0, 1e6), (3e7, 3.5e7), (4.5e7, 5.5e7), (6e7 - 7, 6.7e7),
                   (ticks[-3], ticks[-1] + 1)):
        a, b = c.span(t0, t1)
        good = np.flatnonzero((ticks >= t0) & (ticks < t1))
        good = good[~np.isin(good, bad)]
        assert good.size and a <= good[0] and b > good[-1]
        # one stride of margin each side; a damaged sampled tick widens the read by its strides
        assert b - a <= good.size + 4 * X.STRIDE + 2
        kept = ticks[a:b][X.trim(ticks[a:b], t0, t1)]
        assert set(ticks[good].tolist()) <= set(kept.tolist())
        assert kept.min() >= t0 and kept.max() < t1


def test_a_column_works_out_its_ordered_samples_once_per_state() -> None:
    c = X.ColumnIndex(np.array([0, 10, 5, 30], np.int64), rows=4 * X.STRIDE, last=40)
    first = c.kept()
    assert c.kept()[0] is first[0]                       # asked again: the same arrays
    assert c.span(0, 11) == (0, 3 * X.STRIDE + 1)      # the damaged sample (5) left out
    c.last, c.rows = 50, c.rows + 1                       # the column grew: worked out again
    assert c.kept()[1][-1] == 50 and c.span(41, 60)[1] == c.rows


def test_rows_kept_are_a_slice_when_they_are_one_run_else_the_mask() -> None:
    x = np.arange(6)
    for keep in ([0, 1, 1, 1, 0, 0], [1, 1, 1, 1, 1, 1], [0, 0, 0, 0, 0, 0],
                 [1, 0, 1, 1, 0, 0], [0, 1, 0, 0, 0, 1]):
        k = np.array(keep, bool)
        rows = X.rows_of(k)
        assert np.array_equal(x[rows], x[k])
        assert isinstance(rows, slice) == (k.sum() == 0 or np.all(np.diff(np.flatnonzero(k)) == 1))


def test_the_index_is_cached_extended_and_rebuilt(tmp_path) -> None:
    ticks = np.arange(1, 30_001, dtype=np.int64) * 100
    p = tmp_path / "r.h5"
    _fake_recording(p, ticks)
    with h5py.File(p, "r") as f:
        idx = X.update(None, f)
    cache = X.cache_path(p)
    assert cache == tmp_path / "r.index.npz"
    X.save(idx, cache)
    back = X.load(cache)
    assert back is not None and back.identity == idx.identity
    assert np.array_equal(back.columns["edges/s0"].tick, idx.columns["edges/s0"].tick)
    # the recording grows: the index is extended from what it had
    with h5py.File(p, "a") as f:
        for k in ("tick", "level", "seq"):
            ds = f[f"edges/s0/{k}"]
            ds.resize((40_000,))
        f["edges/s0/tick"][30_000:] = np.arange(30_001, 40_001) * 100
    with h5py.File(p, "r") as f:
        grown = X.update(back, f)
    c = grown.columns["edges/s0"]
    assert c.rows == 40_000 and c.last == 4_000_000
    assert np.array_equal(c.tick, ticks.tolist()[::X.STRIDE] + [
        int(t) for t in np.arange(1, 40_001)[::X.STRIDE] * 100][len(ticks[::X.STRIDE]):])
    # rewritten (another run under the same name): built again
    _fake_recording(p, ticks * 3)
    with h5py.File(p, "r") as f:
        again = X.update(grown, f)
    assert again.columns["edges/s0"].tick[1] == ticks[X.STRIDE] * 3
    cache.write_text("not an archive")
    assert X.load(cache) is None


# -- windows of a recording --------------------------------------------------------------------
def test_windows_read_as_slices_diagnose_as_the_same_slice_read_whole(rec, tmp_path) -> None:
    seg = S.refresh(rec, cache=False)
    ws = S.windows_of(seg, 0, 4.0, 4.0)
    assert [(w.t0, w.t1) for w in ws] == [(0.0, 4.0), (4.0, 8.0), (8.0, 12.0)]
    whole = read_recording(rec)
    w = ws[1]
    arrays, _ = S.read_window(S.job_of(seg, 0, w))
    t0, t1 = whole.start_tick + w.t0 * whole.clock_hz, whole.start_tick + w.t1 * whole.clock_hz
    for n, e in whole.edges.items():
        sel = (e.tick >= t0) & (e.tick < t1)
        assert np.array_equal(arrays.edges[n].tick, e.tick[sel])
        assert np.array_equal(arrays.edges[n].seq, e.seq[sel])
    for n, t in whole.analog_t.items():
        sel = (t >= w.t0) & (t < w.t1)
        assert np.array_equal(arrays.analog_code[n], whole.analog_code[n][sel])
    sliced = RecordingArrays(path=rec, rig=whole.rig, start_tick=whole.start_tick,
                             clock_hz=whole.clock_hz,
                             edges={n: Edges(e.tick[(e.tick >= t0) & (e.tick < t1)],
                                             e.level[(e.tick >= t0) & (e.tick < t1)],
                                             e.seq[(e.tick >= t0) & (e.tick < t1)])
                                    for n, e in whole.edges.items()},
                             gaps={n: np.empty((0, 2), np.int64) for n in whole.edges},
                             analog_t={n: t[(t >= w.t0) & (t < w.t1)]
                                       for n, t in whole.analog_t.items()},
                             analog_code={n: whole.analog_code[n][(t >= w.t0) & (t < w.t1)]
                                          for n, t in whole.analog_t.items()})
    a = diagnose(arrays, "none").summary
    b = diagnose(sliced, "none").summary
    assert a["spectral_indicator"] == b["spectral_indicator"]
    assert a["semi_major_axis_m"] == b["semi_major_axis_m"]


def test_window_marks_name_the_gaps_and_overflow_inside(rec) -> None:
    seg = S.refresh(rec, cache=False)
    ws = S.windows_of(seg, 0, 4.0, 4.0)
    marks = [S.window_marks(seg, w)[0] for w in ws]
    assert [m["count"] for m in marks] == [0, 0, 1]
    assert marks[2]["events"] == {"edge_gap": 1}
    lo, hi = marks[2]["ranges_s"][0]
    assert 9.1 < lo < 9.3 and lo < hi < 9.4
    # an overflow record (all channels) marks the window it falls in
    ev = event_row("overflow", tick_start=int(seg.tick(5.0)), tick_end=int(seg.tick(5.01)),
                   count=7)
    seg.events = np.concatenate([seg.events, ev])
    assert S.window_marks(seg, ws[1])[0]["events"] == {"overflow": 1}


# -- the whole trend ---------------------------------------------------------------------------
def test_trend_rows_are_the_diagnosis_keys_with_marks_and_alarms(rec, tmp_path) -> None:
    out = tmp_path / "t.parquet"
    res = run_trend([rec], out, TrendOptions(window_s=4.0),
                    AlarmSet([parse_alarm("I>0.1"), parse_alarm("L>100um")], persist=2),
                    workers=0)
    table, meta = read_trend(out)
    cols = table.column_names
    assert cols[:2] == ["t_start_s", "t_end_s"]
    for k in ("speed_rpm", "spectral_indicator", "semi_major_axis_m", "fault_order_estimated",
              "probes_spectral_indicator", "harmonic_energy_2_1", "gaps_count", "gap",
              "overflow", "status", "alarm", "alarms", "alarm_raised"):
        assert k in cols, k
    df = table.to_pandas()
    assert df["t_start_s"].tolist() == [0.0, 4.0, 8.0]
    assert df["gap"].tolist() == [False, False, True]
    assert (df["status"] == "ok").all()
    assert df["alarm"].tolist() == [False, True, True]
    assert df["alarm_raised"].tolist() == ["", "I>0.1", ""]
    assert [e.alarm.text for e in res.events] == ["I>0.1"]
    assert meta["complete"] and meta["window_s"] == 4.0 and meta["sources"] == [str(rec)]
    assert meta["calibration"].startswith("self-calibrated once on the window 0.0-4.0 s")
    assert (df["calibration"] == meta["calibration"]).all()
    assert X.cache_path(rec).exists()
    # the diagnosis' keys, flattened: every key of one window's diagnose --json
    seg = S.refresh(rec)
    arrays, _ = S.read_window(S.job_of(seg, 0, S.windows_of(seg, 0, 4.0, 4.0)[0]))
    keys = set(flatten(diagnose(arrays, "none").summary))
    assert keys <= set(cols)


def test_exit_on_alarm_stops_at_the_first_alarm_with_status_3(rec, tmp_path, capsys) -> None:
    out = tmp_path / "t.parquet"
    rc = main(["trend", str(rec), "-o", str(out), "--window", "4", "--workers", "0",
               "--alarm", "I>0.01", "--alarm-persist", "1", "--exit-on-alarm", "--json",
               "--calibration", "none"])
    assert rc == 3
    summary = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert summary["stopped_on_alarm"] and summary["windows"] == 1
    table, meta = read_trend(out)
    assert table.num_rows == 1 and meta["stopped_on_alarm"] and not meta["complete"]


def test_segments_are_one_run_in_time_order(rec, tmp_path) -> None:
    second = _record(_bench(), tmp_path / "second.h5", 8.5)
    # emulated in fast pacing: armed 30 s after the first, as a real-time segment would be
    with h5py.File(rec, "r") as f:
        first = datetime.datetime.fromisoformat(f.attrs["start_time"])
    with h5py.File(second, "a") as f:
        f.attrs["start_time"] = (first + datetime.timedelta(seconds=30)).isoformat()
    out = tmp_path / "t.parquet"
    run_trend([rec, second], out, TrendOptions(window_s=4.0, calibration="none"), workers=0)
    df = read_trend(out)[0].to_pandas()
    assert df["segment"].tolist() == [0, 0, 0, 1, 1]
    assert df["t_start_s"].tolist()[3:] == pytest.approx([30.0, 34.0])
    with pytest.raises(TrendError, match="time order"):
        run_trend([second, rec], out, TrendOptions(window_s=4.0, calibration="none"),
                  workers=0)


def test_bad_trend_options_name_the_option(rec, tmp_path) -> None:
    with pytest.raises(UsageError, match="--window"):
        TrendOptions(window_s=0)
    with pytest.raises(UsageError, match="--step"):
        TrendOptions(step_s=-1)
    assert main(["trend", str(rec), "-o", str(tmp_path), "--workers", "0"]) == 2
    assert main(["trend", str(tmp_path / "missing.h5"), "--workers", "0"]) == 2


def test_the_trend_report_draws_each_indicator(rec, tmp_path) -> None:
    out = tmp_path / "t.parquet"
    rc = main(["trend", str(rec), "-o", str(out), "--window", "4", "--workers", "0", "-q",
               "--alarm", "I>0.2", "--report", str(tmp_path / "r.html"), "--plots",
               str(tmp_path / "png"), "--calibration", "none"])
    assert rc == 0
    html = (tmp_path / "r.html").read_text(encoding="utf-8")
    assert "I (angle sensors) against time" in html and html.count("<img") >= 4
    assert (tmp_path / "png" / "trend-spectral_indicator.png").stat().st_size > 1000


def test_follow_gives_up_on_a_recording_that_stops_growing_and_keeps_the_rows(rec, tmp_path):
    stale = tmp_path / "killed.h5"
    stale.write_bytes(rec.read_bytes())
    with h5py.File(stale, "a") as f:       # as an acquisition killed before it closed the file
        f.attrs["complete"] = False
    out = tmp_path / "t.parquet"
    with pytest.raises(TrendError, match="no new data for 1 s"):
        run_trend([stale], out, TrendOptions(window_s=4.0, calibration="none", follow=True,
                                             poll_s=0.1, stall_s=1.0), workers=0)
    table, meta = read_trend(out)
    assert table.num_rows == 2 and not meta["complete"]


def test_the_envelope_keys_of_a_rig_with_an_accelerometer_become_columns(tmp_path) -> None:
    text = (EXAMPLES / "paper-bench-vibration.toml").read_text(encoding="utf-8")
    vib = _record(text, tmp_path / "vib.h5", 8.0)
    out = tmp_path / "t.parquet"
    run_trend([vib], out, TrendOptions(window_s=4.0, calibration="none"), workers=0)
    df = read_trend(out)[0].to_pandas()
    assert (df["status"] == "ok").all(), df["error"].tolist()
    env = [c for c in df.columns if c.startswith("envelope_")]
    assert env and any(c.endswith("_snr_db") for c in env)
    # the same keys as diagnose --json of one window, flattened
    seg = S.refresh(vib)
    arrays, _ = S.read_window(S.job_of(seg, 0, S.windows_of(seg, 0, 4.0, 4.0)[0]))
    from orbitrig.host.pipeline import diagnose_any
    keys = set(flatten(diagnose_any(arrays, "none").summary))
    assert {k for k in keys if k.startswith(("envelope", "bearing_faults"))} <= set(df.columns)


def _malloc_env() -> tuple[str | None, str | None]:
    import os

    return os.environ.get("MALLOC_TRIM_THRESHOLD_"), os.environ.get("MALLOC_ARENA_MAX")


def test_local_workers_start_with_glibcs_sliding_mmap_threshold(monkeypatch) -> None:
    from orbitrig.host.dask_cluster import dask_client

    monkeypatch.delenv("MALLOC_TRIM_THRESHOLD_", raising=False)
    with dask_client(workers=1) as client:
        envs = list(client.run(_malloc_env).values())
    # no explicit trim threshold (it would switch the sliding mmap threshold off), one arena
    assert envs == [(None, "1")]

"""``orbitrig trend --follow`` on an acquisition in progress: ``orbitrig acquire`` records a short
emulated run in real time in one process while the trend follows the file in another (on a
local Dask cluster of one worker); windows are appended while the recording grows, and the trend
ends with the recording."""

from __future__ import annotations

import json
import subprocess
import sys
import time
from pathlib import Path

from orbitrig.host.trend import read_trend

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"
ORBITRIG = str(Path(sys.executable).with_name("orbitrig"))


def test_follow_appends_windows_while_the_acquisition_runs_and_ends_with_it(tmp_path) -> None:
    duration, window = 30.0, 3.0
    text = (EXAMPLES / "paper-bench.toml").read_text(encoding="utf-8")
    scen = tmp_path / "s.toml"
    scen.write_text(text.replace("\nduration_s = 10.0\n", f"\nduration_s = {duration}\n", 1),
                    encoding="utf-8")
    rec, out = tmp_path / "rec.h5", tmp_path / "rec.trend.parquet"
    # the trend first: it starts its cluster and waits for the recording to appear
    trend = subprocess.Popen([ORBITRIG, "trend", str(rec), "--follow", "--window", str(window),
                              "--workers", "1", "--poll", "0.3", "--stall-timeout", "120",
                              "--json"], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                             text=True)
    time.sleep(2.0)
    acq = subprocess.Popen([ORBITRIG, "acquire", "--scenario", str(scen), "-o", str(rec),
                            "--pace", "realtime", "-q"], stdout=subprocess.PIPE,
                           stderr=subprocess.PIPE, text=True)
    seen_while_recording: list[int] = []
    try:
        deadline = time.monotonic() + 240
        while acq.poll() is None and time.monotonic() < deadline:
            if out.exists():
                table, meta = read_trend(out)       # readable at any time while it grows
                if not meta["complete"]:
                    seen_while_recording.append(table.num_rows)
            time.sleep(0.2)
        assert acq.wait(timeout=60) == 0, acq.stderr.read() if acq.stderr else ""
        stdout, stderr = trend.communicate(timeout=180)
    finally:
        for p in (acq, trend):
            if p.poll() is None:
                p.kill()
    assert trend.returncode == 0, stderr
    # windows came in while the acquisition was still running (the last ones may land while
    # it closes the file; on a busy machine the trend lags, so one partial table is enough)
    assert seen_while_recording == sorted(seen_while_recording)
    assert {n for n in seen_while_recording if 0 < n < duration / window}
    summary = json.loads(stdout.strip().splitlines()[-1])
    assert summary["complete"] and summary["windows"] == int(duration / window)
    table, meta = read_trend(out)
    df = table.to_pandas()
    assert meta["complete"] and meta["follow"]
    assert df["t_start_s"].tolist() == [3.0 * k for k in range(10)]
    assert (df["status"] == "ok").all() and not df["gap"].any()
    assert df["speed_rpm"].between(495, 505).all()

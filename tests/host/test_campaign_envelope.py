"""The envelope diagnosis in campaign tables: the result row's columns from a diagnosis
summary, and the campaign report's summary table with the share of items called."""

from __future__ import annotations

import math

import pandas as pd

from orbitrig.host.campaign_report import summary_table
from orbitrig.host.campaign_task import _envelope_columns


def _summary(faults: list[dict], snr: float) -> dict:
    ev = [{"fault": k, "snr_db": snr if k == "inner" else 1.0} for k in
          ("inner", "outer", "element", "cage")]
    return {"bearing_faults": faults,
            "envelope": [{"channel": "acc", "band_hz": [3000.0, 4000.0], "evidence": ev}]}


def test_columns_of_a_summary():
    called = _envelope_columns(_summary([{"channel": "acc", "fault": "inner", "order": 6.65,
                                          "harmonics": 3, "snr_db": 24.0}], 24.0))
    assert called == {"bearing_faults": "acc:inner", "envelope_fault_called": 1.0,
                      "envelope_snr_db": 24.0, "envelope_band_hz": "3000-4000"}
    none = _envelope_columns(_summary([], 4.0))
    assert none["bearing_faults"] == "" and none["envelope_fault_called"] == 0.0
    assert none["envelope_snr_db"] == 4.0
    assert _envelope_columns({"bearing_faults": [], "envelope": []}) == {}


def test_summary_table_adds_the_envelope_columns():
    rows = []
    for bearing, called in (("healthy", 0.0), ("defect", 1.0)):
        for k in range(3):
            rows.append({"status": "ok", "bearing": bearing, "angle_L_m": 1e-6, "angle_I": 0.2,
                         "envelope_fault_called": called, "envelope_snr_db": 20.0 * called + k})
    df = pd.DataFrame(rows)
    table = summary_table(df, "bearing", None)
    head = table[0]
    assert "envelope fault called (share)" in head and "envelope dB" in head
    by = {r[0]: dict(zip(head, r)) for r in table[1:]}
    assert by["defect"]["envelope fault called (share)"] == "1.00"
    assert by["healthy"]["envelope fault called (share)"] == "0.00"
    assert by["defect"]["envelope dB"].startswith("21.0")
    plain = summary_table(df.drop(columns=["envelope_fault_called", "envelope_snr_db"]),
                          "bearing", None)
    assert not any("envelope" in c for c in plain[0])
    assert math.isfinite(float(by["defect"]["n"]))

"""Indicator trends over long runs (``orbitrig trend``; docs/how-to/trend-long-runs.md).

The diagnosis of :mod:`orbitrig.host.pipeline`, window by window over one run (one recording
or its segments), out of core: a time index (:mod:`.index`) turns each window into slices of
the recording's datasets (:mod:`.source`), each window is one Dask task (:mod:`.task`), the
rows are ``orbitrig diagnose --json``'s keys flattened (:mod:`.flatten`), the alarms
(:mod:`.alarms`) are fed in time order and the table is Parquet (:mod:`.table`), rewritten as it
grows; :mod:`.engine` runs it all, also on a recording still being written (follow mode), and
:mod:`.figures` draws the trend plots.
"""

from __future__ import annotations

from orbitrig.host.trend.alarms import Alarm, AlarmEvent, AlarmSet, parse_alarm
from orbitrig.host.trend.engine import EXIT_ALARM, TrendOptions, TrendResult, run_trend
from orbitrig.host.trend.flatten import flatten
from orbitrig.host.trend.table import read as read_trend

__all__ = ["EXIT_ALARM", "Alarm", "AlarmEvent", "AlarmSet", "TrendOptions", "TrendResult",
           "flatten", "parse_alarm", "read_trend", "run_trend"]

"""Alarms on a trend: thresholds on any column, with a persistence and hysteresis rule.

An alarm is written ``COLUMN>VALUE[UNIT]`` (or ``<``, ``>=``, ``<=``), e.g. ``I>0.05``,
``L>1um``, ``speed_rpm<450``. ``COLUMN`` is a trend column or one of the short names of
:data:`ALIASES`; the unit (:data:`UNITS`) scales the value to the column's SI unit.

Rule: an alarm is **raised** when ``persist`` windows in a row are beyond the threshold, and
**cleared** when ``persist`` windows in a row are back on the safe side of the threshold moved
by the hysteresis fraction ``hysteresis`` of its size (for ``I>0.05`` with the defaults 3 and
0.1: raised after 3 windows above 0.05, cleared after 3 windows below 0.045). A window whose
value is missing (a failed diagnosis) counts neither way.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field
from typing import Any

from orbitrig.host.errors import UsageError

#: short names of the columns most alarms watch
ALIASES = {
    "I": "spectral_indicator", "L": "semi_major_axis_m",
    "Ip": "probes_spectral_indicator", "Lp": "probes_semi_major_axis_m",
    "f0": "fault_order_estimated", "rpm": "speed_rpm", "speed": "speed_rpm",
}
#: units accepted after the threshold, as the factor to the column's SI unit
UNITS = {"": 1.0, "m": 1.0, "mm": 1e-3, "um": 1e-6, "µm": 1e-6, "μm": 1e-6, "nm": 1e-9,
         "rpm": 1.0, "%": 0.01, "s": 1.0, "ms": 1e-3, "hz": 1.0, "khz": 1e3, "deg": 1.0}
_OPS = (">=", "<=", ">", "<")
_FORM = re.compile(r"^\s*([A-Za-z_][A-Za-z0-9_]*)\s*(>=|<=|>|<)\s*"
                   r"([-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?)\s*([A-Za-zµμ%]*)\s*$")


@dataclass
class Alarm:
    """One threshold: ``column op threshold`` (SI units), as written (``text``)."""

    text: str
    column: str
    op: str
    threshold: float

    def beyond(self, v: float) -> bool:
        """True when ``v`` is on the alarm side of the threshold."""
        t = self.threshold
        return {">": v > t, ">=": v >= t, "<": v < t, "<=": v <= t}[self.op]

    def safe(self, v: float, hysteresis: float) -> bool:
        """True when ``v`` is back on the safe side, past the hysteresis band."""
        band = hysteresis * abs(self.threshold)
        return v < self.threshold - band if self.op in (">", ">=") else \
            v > self.threshold + band


def parse_alarm(text: str) -> Alarm:
    """An alarm from ``COLUMN>VALUE[UNIT]`` (``UsageError`` naming the form otherwise)."""
    m = _FORM.match(text)
    if not m:
        raise UsageError(f"--alarm {text!r}: write COLUMN>VALUE[UNIT], e.g. I>0.05 or L>1um "
                         f"(operators {', '.join(_OPS)})")
    col, op, num, unit = m.groups()
    factor = UNITS.get(unit) if unit in UNITS else UNITS.get(unit.lower())
    if factor is None:
        raise UsageError(f"--alarm {text!r}: unit '{unit}' is unknown (known: "
                         f"{', '.join(u for u in UNITS if u)})")
    return Alarm(text.strip(), ALIASES.get(col, col), op, float(num) * factor)


@dataclass
class _State:
    active: bool = False
    run_beyond: int = 0
    run_safe: int = 0


@dataclass
class AlarmEvent:
    """An alarm raised or cleared at one window."""

    alarm: Alarm
    raised: bool
    t_start_s: float
    t_end_s: float
    value: float

    def line(self) -> str:
        """One line for the console."""
        what = "raised" if self.raised else "cleared"
        return (f"alarm {self.alarm.text} {what} at t = {self.t_start_s:.1f}-{self.t_end_s:.1f} s "
                f"({self.alarm.column} = {self.value:.6g})")


@dataclass
class AlarmSet:
    """The alarms of a trend and their state, fed one window row at a time in time order."""

    alarms: list[Alarm]
    persist: int = 3
    hysteresis: float = 0.1
    _state: dict[str, _State] = field(default_factory=dict)
    _checked: bool = False

    def __post_init__(self) -> None:
        if self.persist < 1:
            raise UsageError(f"--alarm-persist {self.persist}: give 1 or more windows")
        if not 0 <= self.hysteresis < 1:
            raise UsageError(f"--alarm-hysteresis {self.hysteresis}: give a fraction in [0, 1)")
        self._state = {a.text: _State() for a in self.alarms}

    def check_columns(self, row: dict[str, Any]) -> None:
        """Every alarm's column must be a column of the trend (``UsageError`` naming it)."""
        for a in self.alarms:
            if a.column not in row:
                near = [c for c in row if a.column.lower() in c.lower()][:6]
                hint = f" (columns with that name: {', '.join(near)})" if near else ""
                raise UsageError(f"--alarm {a.text!r}: the trend has no column '{a.column}'"
                                 f"{hint}; short names: "
                                 f"{', '.join(f'{k}={v}' for k, v in ALIASES.items())}")
        self._checked = True

    def feed(self, row: dict[str, Any]) -> list[AlarmEvent]:
        """Update the states with the next window; adds the ``alarm`` (any alarm active),
        ``alarms`` (the active ones, ``; ``-separated) and ``alarm_raised`` (raised at this
        window) columns to ``row``; returns what was raised or cleared."""
        if not self._checked and self.alarms and row.get("status") == "ok":
            self.check_columns(row)
        events = []
        for a in self.alarms:
            st = self._state[a.text]
            v = row.get(a.column)
            ok = isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)
            if ok:
                x = float(v)   # type: ignore[arg-type]
                if a.beyond(x):
                    st.run_beyond, st.run_safe = st.run_beyond + 1, 0
                elif a.safe(x, self.hysteresis):
                    st.run_beyond, st.run_safe = 0, st.run_safe + 1
                else:
                    st.run_beyond = st.run_safe = 0
                if not st.active and st.run_beyond >= self.persist:
                    st.active = True
                    events.append(AlarmEvent(a, True, row["t_start_s"], row["t_end_s"], x))
                elif st.active and st.run_safe >= self.persist:
                    st.active = False
                    events.append(AlarmEvent(a, False, row["t_start_s"], row["t_end_s"], x))
        active = [a.text for a in self.alarms if self._state[a.text].active]
        row["alarm"] = bool(active)
        row["alarms"] = "; ".join(active)
        row["alarm_raised"] = "; ".join(e.alarm.text for e in events if e.raised)
        return events

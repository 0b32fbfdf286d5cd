"""The live status: the rich panel on a terminal, plain lines in a log."""

from __future__ import annotations

import io

from rich.console import Console

from orbitrig.host.status import LiveStatus, StatusDisplay

FIG = LiveStatus(elapsed_s=12.5, duration_s=60.0, words=1_490_000, words_per_s=119_300.0,
                  edges_per_s={"s0": 6400.0, "s120": 6400.0, "s240": 0.0},
                  rpm={"s0": 500.0, "s120": 500.0, "s240": 0.0}, fifo_fill=0.85,
                  fifo_words=891_289, overflow_events=2, dropped_events=340, invalid_words=1,
                  read_timeouts=3, events=9)


def test_terminal_panel_shows_the_figures():
    buf = io.StringIO()
    con = Console(file=buf, force_terminal=True, width=100, color_system=None)
    with StatusDisplay("sim:examples/paper-bench.toml", "REC.h5", console=con) as st:
        st.update(FIG)
        st.warn("s240: no edges since t = 11.900 s")
    text = buf.getvalue()
    for part in ("12.5 s of 60.0 s", "47.5 s left", "119.3 k", "85.0 %", "2 records, 340 dropped",
                 "500.00", "warning: s240: no edges", "REC.h5"):
        assert part in text, part
    assert st.warnings == ["s240: no edges since t = 11.900 s"]


def test_log_gets_plain_lines():
    buf = io.StringIO()
    con = Console(file=buf, force_terminal=False, width=80)
    with StatusDisplay("RIO0", "REC.h5", console=con, plain_every_s=0.0) as st:
        st.update(FIG)
    lines = buf.getvalue().splitlines()
    assert lines[0].startswith("orbitrig acquire  RIO0")
    assert any("t 12.5/60.0 s" in x and "fifo 85.0%" in x and "overflow 2 (dropped 340)" in x
               for x in lines)
    assert all(len(x) > 40 for x in lines[1:])      # one line each, not wrapped

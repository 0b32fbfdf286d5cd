"""The live status an operator watches during an acquisition (rich, on stderr).

On a terminal it is a panel refreshed a few times a second; when stderr is a log file or a pipe
it prints one plain line every few seconds instead, so CI logs stay readable. Warnings appear
above the panel as they happen. ``QuietStatus`` shows nothing (tests, campaigns, ``--quiet``).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

from rich.console import Console, Group, RenderableType
from rich.live import Live
from rich.table import Table
from rich.text import Text


@dataclass
class LiveStatus:
    """What the status shows (rates over the last second or so)."""

    elapsed_s: float = 0.0                 # capture time since arm (s, from the word stream)
    duration_s: float | None = None        # planned duration (None: until stopped)
    words: int = 0
    words_per_s: float = 0.0               # host throughput (words per wall-clock second)
    edges_per_s: dict[str, float] = field(default_factory=dict)   # per sensor, capture time
    rpm: dict[str, float] = field(default_factory=dict)           # from edge rate / edges_per_rev
    fifo_fill: float = 0.0                 # host-side DMA buffer fill (0..1)
    fifo_words: int = 0                    # elements_remaining after the last read
    overflow_events: int = 0
    dropped_events: int = 0
    invalid_words: int = 0
    read_timeouts: int = 0
    events: int = 0
    stopping: str = ""                     # non-empty while stopping: why


class QuietStatus:
    """No display; warnings are only recorded (``warnings`` keeps them for the summary)."""

    def __init__(self) -> None:
        self.warnings: list[str] = []

    def __enter__(self) -> QuietStatus:
        return self

    def __exit__(self, *exc: object) -> None:
        return None

    def update(self, fig: LiveStatus) -> None:
        """Show new status values (nothing here)."""

    def warn(self, message: str) -> None:
        """Show a warning (kept, not shown)."""
        self.warnings.append(message)

    def info(self, message: str) -> None:
        """Show an informational line (not shown)."""


def _fmt_rate(x: float) -> str:
    if x >= 1e6:
        return f"{x / 1e6:.2f} M"
    if x >= 1e3:
        return f"{x / 1e3:.1f} k"
    return f"{x:.0f} "


class StatusDisplay(QuietStatus):
    """The rich live panel on stderr (plain periodic lines when stderr is not a terminal)."""

    def __init__(self, resource: str, output: str, console: Console | None = None,
                 plain_every_s: float = 5.0) -> None:
        super().__init__()
        self.console = console or Console(stderr=True)
        self.title = f"orbitrig acquire  {resource} → {output}"
        self._live: Live | None = None
        self._plain_every = plain_every_s
        self._last_plain = 0.0
        self._fig = LiveStatus()

    def __enter__(self) -> StatusDisplay:
        if self.console.is_terminal:
            self._live = Live(self._render(), console=self.console, refresh_per_second=4,
                              transient=False)
            self._live.__enter__()
        else:
            self.console.print(self.title, highlight=False, soft_wrap=True)
        return self

    def __exit__(self, *exc: object) -> None:
        if self._live is not None:
            self._live.update(self._render())
            self._live.__exit__(None, None, None)
            self._live = None
        else:
            self.console.print(self._line(), highlight=False, soft_wrap=True)

    def update(self, fig: LiveStatus) -> None:
        """Show new status values."""
        self._fig = fig
        if self._live is not None:
            self._live.update(self._render())
        elif time.monotonic() - self._last_plain >= self._plain_every:
            self._last_plain = time.monotonic()
            self.console.print(self._line(), highlight=False, soft_wrap=True)

    def warn(self, message: str) -> None:
        """Print a warning above the panel."""
        super().warn(message)
        self.console.print(Text("warning: ", style="bold yellow") + Text(message),
                           highlight=False, soft_wrap=True)

    def info(self, message: str) -> None:
        """Print an informational line above the panel."""
        self.console.print(message, highlight=False, soft_wrap=True)

    def _line(self) -> str:
        f = self._fig
        rem = "" if f.duration_s is None else f"/{f.duration_s:.1f}"
        rpm = ", ".join(f"{k} {v:.1f}" for k, v in f.rpm.items())
        return (f"t {f.elapsed_s:.1f}{rem} s | {_fmt_rate(f.words_per_s)}words/s | rpm {rpm} | "
                f"fifo {100 * f.fifo_fill:.1f}% | overflow {f.overflow_events} "
                f"(dropped {f.dropped_events}) | invalid {f.invalid_words} | "
                f"timeouts {f.read_timeouts}")

    def _render(self) -> Group:
        f = self._fig
        head = Table.grid(padding=(0, 2))
        for _ in range(4):
            head.add_column()
        if f.duration_s:
            remaining = max(0.0, f.duration_s - f.elapsed_s)
            tline = f"{f.elapsed_s:8.1f} s of {f.duration_s:.1f} s ({remaining:.1f} s left)"
        else:
            tline = f"{f.elapsed_s:8.1f} s (until Ctrl-C)"
        head.add_row("elapsed", tline, "words/s", f"{_fmt_rate(f.words_per_s)}")
        fill_style = "red" if f.fifo_fill >= 0.8 else "yellow" if f.fifo_fill >= 0.5 else "green"
        head.add_row("host FIFO", Text(f"{100 * f.fifo_fill:5.1f} % ({f.fifo_words} words)",
                                       style=fill_style),
                     "words", f"{f.words}")
        bad = "red" if f.overflow_events or f.invalid_words else "green"
        head.add_row("overflow", Text(f"{f.overflow_events} records, {f.dropped_events} dropped",
                                      style=bad),
                     "invalid", Text(str(f.invalid_words), style=bad))
        head.add_row("timeouts", str(f.read_timeouts), "events", str(f.events))
        chans = Table(box=None, padding=(0, 2))
        chans.add_column("sensor")
        chans.add_column("edges/s", justify="right")
        chans.add_column("speed (rpm)", justify="right")
        for name, rate in f.edges_per_s.items():
            chans.add_row(name, _fmt_rate(rate), f"{f.rpm.get(name, 0.0):.2f}")
        parts: list[RenderableType] = [Text(self.title, style="bold"), head, chans]
        if f.stopping:
            parts.append(Text(f"stopping: {f.stopping}", style="bold cyan"))
        return Group(*parts)

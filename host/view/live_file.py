"""The live-status file an acquisition with a viewer keeps beside its recording
(``REC.h5.live.json``, :func:`~orbitrig.host.view.follow.live_status_path`): the values of the
terminal panel — the host DMA buffer's fill, words/s, the core's overflow and dropped counters
as the stream reports them — which are not in the recording itself. :class:`LiveStatusFile`
wraps the acquisition's status display and rewrites the file (atomically: a temporary file then
a rename) at most every :data:`WRITE_EVERY_S`; it removes the file when the acquisition ends.
"""

from __future__ import annotations

import json
import os
import time
from dataclasses import asdict
from pathlib import Path
from typing import Any

from orbitrig.host.status import LiveStatus, QuietStatus
from orbitrig.host.view.follow import live_status_path

WRITE_EVERY_S = 0.2


class LiveStatusFile(QuietStatus):
    """A status display (``inner``) that also keeps the live-status file of ``recording``."""

    def __init__(self, inner: QuietStatus, recording: str | Path) -> None:
        super().__init__()
        self.inner = inner
        self.warnings = inner.warnings
        self.path = live_status_path(recording)
        self._tmp = self.path.with_name(self.path.name + ".tmp")
        self._last = 0.0
        self._max_fill = 0.0
        self._failed = False

    def __enter__(self) -> LiveStatusFile:
        self.inner.__enter__()
        return self

    def __exit__(self, *exc: object) -> None:
        try:
            self.inner.__exit__(*exc)
        finally:
            for p in (self.path, self._tmp):
                try:
                    p.unlink()
                except OSError:
                    pass

    def update(self, fig: LiveStatus) -> None:
        """Show the values, and write them to the file (at most every WRITE_EVERY_S)."""
        self.inner.update(fig)
        self._max_fill = max(self._max_fill, fig.fifo_fill)
        now = time.monotonic()
        if self._failed or now - self._last < WRITE_EVERY_S:
            return
        self._last = now
        doc: dict[str, Any] = asdict(fig)
        doc.update(max_fifo_fill=self._max_fill, wall_time=time.time(), pid=os.getpid())
        try:
            self._tmp.write_text(json.dumps(doc), encoding="utf-8")
            os.replace(self._tmp, self.path)
        except OSError as exc:
            self._failed = True      # the recording matters more than the viewer's extra line
            self.inner.warn(f"{self.path}: cannot write the live status for the viewer "
                            f"({exc.strerror or exc}); the viewer shows the file's counters only")

    def warn(self, message: str) -> None:
        """Show a warning."""
        self.inner.warn(message)

    def info(self, message: str) -> None:
        """Show an informational line."""
        self.inner.info(message)

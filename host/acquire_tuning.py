"""The knobs of an acquisition (:class:`Tuning`): read sizes and timeouts of the board thread,
the thresholds of the stream checks, and how often the recording is flushed and the status drawn.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Tuning:
    """Knobs of the acquisition loop (defaults suit the paper's rates and an sbRIO)."""

    max_chunk_words: int = 1 << 17       # largest single DMA read
    poll_interval_s: float = 0.005       # wait after a small read, so reads batch up
    read_timeout_ms: int = 200           # a blocking read that gets nothing is a read timeout
    queue_chunks: int = 16               # reader → recorder queue bound (chunks)
    stall_timeout_s: float = 10.0        # no word at all for this long while armed: fatal
    drain_timeout_s: float = 5.0         # after disarm, give up draining after this long
    silence_s: float = 0.5               # a channel without edges this long is "silent"
    gap_factor: float = 8.0              # an edge interval this many typical ones: a dropout
    glitch_fraction: float = 1 / 16      # an edge interval shorter than this share of the
    glitch_max_s: float = 2e-6           # typical one and than this: a glitch pulse
    fifo_warn_fill: float = 0.8          # host buffer fill that raises fifo_near_full
    flush_interval_s: float = 0.25       # the recording is flushed at least this often
    status_interval_s: float = 0.25      # live status refresh


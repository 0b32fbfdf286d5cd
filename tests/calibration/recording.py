"""Write a synthetic recording (tests/calibration/synth.py) through the host's recording writer,
words and decoded edges alike, so the CLI reads it as it reads an acquired one (test-only)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from orbitrig.fpga import words as W
from orbitrig.host.recording_writer import RecordingWriter


class _Truth:
    def __init__(self, signature: dict[str, np.ndarray]) -> None:
        self._sig = signature

    def attrs(self) -> dict:
        return {"scenario": "synthetic", "fault_order": None}

    def signature(self) -> dict[str, np.ndarray]:
        return self._sig


def write(path: Path, rig, cfg, sensors, truth: bool = True) -> Path:
    """A recording of the synthetic ``sensors`` (the rig's sensors, same order)."""
    sig = {s.name: s.truth_count_order() for s in sensors} if truth else None
    w = RecordingWriter(path, rig, source="synthetic", start_tick=cfg.start_tick,
                        clock_hz=cfg.clock_hz, truth=_Truth(sig) if truth else None,
                        overwrite=True)
    try:
        ch = np.concatenate([np.full(s.tick.size, rig.sensor(s.name).channel) for s in sensors])
        tick = np.concatenate([s.tick for s in sensors])
        lev = np.concatenate([s.level for s in sensors])
        seq = np.concatenate([s.seq for s in sensors])
        order = np.argsort(tick, kind="stable")
        head = np.array([W.encode_header(rig.n_digital, rig.n_analog, int(cfg.clock_hz)),
                         W.encode_heartbeat(cfg.start_tick)], dtype=np.uint64)
        words = W.encode_edges(ch[order], lev[order], seq[order], tick[order])
        # heartbeats every 10 ms keep the 40-bit timestamps extendable
        hb_ticks = np.arange(cfg.start_tick, int(tick.max()), int(0.01 * cfg.clock_hz))[1:]
        pos = np.searchsorted(tick[order], hb_ticks)
        words = np.insert(words, pos, W.encode_heartbeat(hb_ticks))
        w.append_words(np.concatenate([head, words]))
        for s in sensors:
            w.append_edges(s.name, s.tick, s.level, s.seq)
        w.flush()
    finally:
        w.close()
    return path

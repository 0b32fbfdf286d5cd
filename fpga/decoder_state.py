"""The decoder's state vector, carried from chunk to chunk of a stream (int64 array): where
the compiled passes (:mod:`orbitrig.fpga.decode_kernels`) and the Python seams of
:mod:`orbitrig.fpga.words` keep the time anchor, the header's channel counts, the pending
overflow record and the last edge/sample of each channel."""

from __future__ import annotations

import numpy as np

#: channels of each kind the words can name (their 4-bit channel field)
MAX_CHANNELS = 16

# State vector carried between chunks (int64). Indices:
ANCHOR, HAS_ANCHOR, NDIG, NAN, POVF_COUNT, POVF_TS, POVF_POS, POS, \
    LAST_HB, HB_PERIOD, OVF_SINCE_HB, REC_HB_POS = range(12)
LAST_EDGE = 16
LAST_SEQ = LAST_EDGE + MAX_CHANNELS
LAST_AN = LAST_SEQ + MAX_CHANNELS
SIZE = LAST_AN + MAX_CHANNELS
NONE = np.int64(-(1 << 62))  # "no previous value": below any real tick


def new_state(heartbeat_period_ticks: int = 0) -> np.ndarray:
    """A fresh decoder state (no header, no time anchor yet)."""
    s = np.zeros(SIZE, dtype=np.int64)
    s[NDIG] = MAX_CHANNELS
    s[NAN] = MAX_CHANNELS
    s[POVF_COUNT] = -1
    s[LAST_HB] = NONE
    s[REC_HB_POS] = -2
    s[HB_PERIOD] = heartbeat_period_ticks
    s[LAST_EDGE:LAST_SEQ] = NONE
    s[LAST_SEQ:LAST_AN] = -1
    s[LAST_AN:SIZE] = NONE
    return s

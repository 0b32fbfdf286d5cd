"""The decoder's two compiled (numba) passes over a word stream: a histogram of the words by
channel, then the fill of the per-channel arrays with extended timestamps, invalid words and
anomalies. Called by :mod:`orbitrig.fpga.words`, which imports this module only when it decodes
(so reading a recording's decoded views never loads numba).

Where numba cannot be imported (e.g. the sbRIO's 32-bit ARM, which numba has no wheels for),
``histogram`` and ``decode`` are the numpy passes of :mod:`orbitrig.fpga.decode_numpy`, which
give the same results; ``COMPILED`` tells which ones this process uses."""

from __future__ import annotations

import importlib
from collections.abc import Callable
from typing import Any, TypeVar

import numpy as np
import numpy.typing as npt

from orbitrig.fpga import decoder_state as ST

try:
    numba: Any = importlib.import_module("numba")
except ImportError:             # no numba here: the numpy passes below
    numba = None
#: True when the passes are numba's compiled ones, False for the numpy fallback
COMPILED = numba is not None


def _njit(**options: Any) -> Callable[[F], F]:
    """``numba.njit(**options)``, or no compilation at all without numba."""
    if numba is None:
        return lambda f: f
    jit: Callable[[F], F] = numba.njit(**options)
    return jit


WordArray = npt.NDArray[np.uint64]
IntArray = npt.NDArray[np.int64]
IntLike = int | np.integer[Any]
F = TypeVar("F", bound=Callable[..., Any])


@_njit(cache=True, nogil=True)
def histogram(words: WordArray, lo: int, hi: int, hist: IntArray) -> int:
    """Pass 1: histogram of the top byte (tag << 4 | channel) over words[lo:hi]; four tables
    break the store-to-load dependency of consecutive equal keys. Returns the index of the
    last valid header word in the range (-1: none)."""
    h0 = np.zeros(256, np.int64)
    h1 = np.zeros(256, np.int64)
    h2 = np.zeros(256, np.int64)
    h3 = np.zeros(256, np.int64)
    i = lo
    sh = np.uint64(56)
    while i + 4 <= hi:
        h0[words[i] >> sh] += 1
        h1[words[i + 1] >> sh] += 1
        h2[words[i + 2] >> sh] += 1
        h3[words[i + 3] >> sh] += 1
        i += 4
    while i < hi:
        h0[words[i] >> sh] += 1
        i += 1
    n_hdr = 0
    for k in range(256):
        hist[k] += h0[k] + h1[k] + h2[k] + h3[k]
        if k >> 4 == 1:
            n_hdr += h0[k] + h1[k] + h2[k] + h3[k]
    last = -1
    if n_hdr:
        for j in range(hi - 1, lo - 1, -1):
            w = words[j]
            if w >> np.uint64(60) == np.uint64(1) and (w & np.uint64(0x7FF)) == 0 and \
                    (w >> np.uint64(47)) & np.uint64(0x1F) <= np.uint64(16):
                last = j
                break
    return last


@_njit(cache=True, nogil=True, inline="always")
def extend(anchor: np.int64, short: np.int64, bits: int) -> np.int64:
    """Full tick nearest to `anchor` whose low `bits` bits equal `short`."""
    mod = np.int64(1) << bits
    half = mod >> 1
    d = (short - (anchor & (mod - 1))) & (mod - 1)
    if d >= half:
        d -= mod
    return anchor + d


@_njit(cache=True, nogil=True, inline="always")
def put(buf: IntArray, n: int, kind: int, ch: IntLike, pos: IntLike, t0: IntLike, t1: IntLike,
         count: IntLike) -> int:
    buf[n, 0] = kind
    buf[n, 1] = ch
    buf[n, 2] = pos
    buf[n, 3] = t0
    buf[n, 4] = t1
    buf[n, 5] = count
    return n + 1


@_njit(cache=True, nogil=True)
def decode(words: WordArray, lo: int, hi: int, state: IntArray, e_pos: IntArray,
            e_tick: IntArray, e_level: npt.NDArray[np.uint8], e_seq: npt.NDArray[np.uint16],
            a_pos: IntArray, a_tick: IntArray, a_code: npt.NDArray[np.int16],
            hb_pos: IntArray, hb_tick: IntArray,
            ov: IntArray, hd: IntArray, inv_pos: IntArray, an: IntArray, cnt: IntArray,
            firsts: IntArray) -> int:
    """Pass 2: decode words[lo:hi] into preallocated arrays.

    e_pos/a_pos: next write index per channel (updated). Counters cnt = [heartbeats,
    overflows, headers, invalid, anomalies] persist across calls. Stops early (returning the
    next index) when the anomaly buffer `an` is nearly full, so the caller can empty it and
    resume; returns hi when done. state[ST.POS] is the stream position of words[0].
    firsts[ch] / firsts[16 + ch]: index of the first edge / analog word of each channel that
    had no history (set once, -1 before)."""
    base = state[ST.POS]
    anchor = state[ST.ANCHOR]
    has_anchor = state[ST.HAS_ANCHOR]
    ndig = state[ST.NDIG]
    nan = state[ST.NAN]
    hb_period = state[ST.HB_PERIOD]
    povf = state[ST.POVF_COUNT]
    last_e = state[ST.LAST_EDGE:ST.LAST_SEQ].copy()
    last_q = state[ST.LAST_SEQ:ST.LAST_AN].copy()
    last_a = state[ST.LAST_AN:ST.SIZE].copy()
    n_hb, n_ov, n_hd, n_inv, n_an = cnt[0], cnt[1], cnt[2], cnt[3], cnt[4]
    cap = an.shape[0] - 3
    m36 = (np.int64(1) << 36) - 1
    m40 = np.uint64(0xFFFFFFFFFF)
    i = lo
    while i < hi:
        if n_an >= cap:
            break
        w = words[i]
        tag = np.int64(w >> np.uint64(60))
        pos = base + i
        i += 1
        # an overflow word must be followed by its heartbeat; resolve a pending one first
        if povf >= 0 and tag != 5:
            first = anchor - ((anchor - state[ST.POVF_TS]) & m36)
            n_an = put(an, n_an, 7, -1, state[ST.POVF_POS], first, anchor, povf)
            ov[n_ov, 0] = state[ST.POVF_POS]
            ov[n_ov, 1] = povf
            ov[n_ov, 2] = first
            ov[n_ov, 3] = anchor
            n_ov += 1
            povf = -1
            state[ST.OVF_SINCE_HB] = 1
        if tag == 3 or tag == 2:
            ch = np.int64((w >> np.uint64(56)) & np.uint64(0xF))
            if ch >= (nan if tag == 3 else ndig):
                inv_pos[n_inv] = pos
                n_inv += 1
                continue
            short = np.int64(w & m40)
            if has_anchor == 0:
                n_an = put(an, n_an, 6, ch, pos, short, short, 1)
                anchor = short
                has_anchor = 1
            t = extend(anchor, short, 40)
            anchor = t
            if tag == 3:
                k = a_pos[ch]
                a_pos[ch] = k + 1
                a_tick[k] = t
                a_code[k] = np.int16(((np.int64(w >> np.uint64(40)) & 0xFFFF) ^ 0x8000) - 0x8000)
                if t < last_a[ch]:
                    n_an = put(an, n_an, 2, ch, pos, last_a[ch], t, 1)
                elif last_a[ch] == ST.NONE and firsts[16 + ch] < 0:
                    firsts[16 + ch] = i - 1
                last_a[ch] = t
            else:
                k = e_pos[ch]
                e_pos[ch] = k + 1
                e_tick[k] = t
                e_level[k] = np.uint8((w >> np.uint64(55)) & np.uint64(1))
                sq = np.int64((w >> np.uint64(40)) & np.uint64(0x7FFF))
                e_seq[k] = np.uint16(sq)
                last = last_e[ch]
                if t < last:
                    n_an = put(an, n_an, 1, ch, pos, last, t, 1)
                elif last == ST.NONE and firsts[ch] < 0:
                    firsts[ch] = i - 1
                lseq = last_q[ch]
                if lseq >= 0:
                    miss = (sq - lseq - 1) & 0x7FFF
                    if miss != 0:
                        n_an = put(an, n_an, 3, ch, pos, last, t, miss)
                last_e[ch] = t
                last_q[ch] = sq
        elif tag == 5:
            t = np.int64(w & np.uint64(0x0FFFFFFFFFFFFFFF))
            if has_anchor:
                t = extend(anchor, t, 60)
                if t < anchor - (np.int64(1) << 32) or t > anchor + (np.int64(1) << 32):
                    n_an = put(an, n_an, 5, -1, pos, anchor, t, 1)
            if povf >= 0:
                ov[n_ov, 0] = state[ST.POVF_POS]
                ov[n_ov, 1] = povf
                ov[n_ov, 2] = t - ((t - state[ST.POVF_TS]) & m36)
                ov[n_ov, 3] = t
                n_ov += 1
                povf = -1
                state[ST.OVF_SINCE_HB] = 1
                state[ST.REC_HB_POS] = pos
            lhb = state[ST.LAST_HB]
            if not (pos == state[ST.REC_HB_POS] + 1 and t < lhb):
                if hb_period > 0 and lhb != ST.NONE and state[ST.OVF_SINCE_HB] == 0 \
                        and 2 * (t - lhb) > 3 * hb_period:
                    n_an = put(an, n_an, 4, -1, pos, lhb, t, 0)
                state[ST.OVF_SINCE_HB] = 0
                state[ST.LAST_HB] = t
            # else: the periodic heartbeat that waited in its pending register during the
            # overflow, written right after the record's (newer) heartbeat: not a late one
            anchor = t
            has_anchor = 1
            hb_pos[n_hb] = pos
            hb_tick[n_hb] = t
            n_hb += 1
        elif tag == 4:
            povf = np.int64((w >> np.uint64(36)) & np.uint64(0xFFFFFF))
            state[ST.POVF_TS] = np.int64(w & np.uint64(0xFFFFFFFFF))
            state[ST.POVF_POS] = pos
        elif tag == 1:
            nd = np.int64((w >> np.uint64(47)) & np.uint64(0x1F))
            if (w & np.uint64(0x7FF)) != 0 or nd > 16:
                inv_pos[n_inv] = pos
                n_inv += 1
                continue
            na = np.int64((w >> np.uint64(43)) & np.uint64(0xF))
            hd[n_hd, 0] = pos
            hd[n_hd, 1] = np.int64((w >> np.uint64(56)) & np.uint64(0xF))
            hd[n_hd, 2] = np.int64((w >> np.uint64(52)) & np.uint64(0xF))
            hd[n_hd, 3] = nd
            hd[n_hd, 4] = na
            hd[n_hd, 5] = np.int64((w >> np.uint64(11)) & np.uint64(0xFFFFFFFF))
            n_hd += 1
            # a header starts a new run: channel counts change, per-channel history restarts
            ndig = nd
            nan = na
            has_anchor = 0
            for c in range(16):
                last_e[c] = ST.NONE
                last_q[c] = -1
                last_a[c] = ST.NONE
            state[ST.LAST_HB] = ST.NONE
        else:
            inv_pos[n_inv] = pos
            n_inv += 1
    state[ST.ANCHOR] = anchor
    state[ST.HAS_ANCHOR] = has_anchor
    state[ST.NDIG] = ndig
    state[ST.NAN] = nan
    state[ST.POVF_COUNT] = povf
    state[ST.LAST_EDGE:ST.LAST_SEQ] = last_e
    state[ST.LAST_SEQ:ST.LAST_AN] = last_q
    state[ST.LAST_AN:ST.SIZE] = last_a
    cnt[0], cnt[1], cnt[2], cnt[3], cnt[4] = n_hb, n_ov, n_hd, n_inv, n_an
    return i


if not COMPILED:
    from functools import partial

    from orbitrig.fpga import decode_numpy

    #: the pass-2 source above, run as Python for the words between the numpy runs
    decode_scalar = decode
    histogram = decode_numpy.histogram  # noqa: F811 - the numpy pass replaces the kernel
    decode = partial(decode_numpy.decode, scalar=decode_scalar)  # noqa: F811

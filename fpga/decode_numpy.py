"""The decoder's two passes in numpy, for where numba cannot be installed (e.g. the sbRIO's
32-bit ARM). :mod:`orbitrig.fpga.decode_kernels` chooses them at import when numba is missing;
they give exactly what the compiled passes give (the same arrays, counters, state and anomalies
in the same order).

Pass 2 splits the words into *runs* of plain words — edges, analog samples and heartbeats of
valid channels, with time anchored and no overflow record pending — and the words between them
(headers, overflow records and the word after each, invalid words, words before the first time
anchor). A run is decoded with array operations: the short timestamps extend by the cumulative
sum of their wrapped differences from one heartbeat to the next, then each channel's words are
placed, checked for time order and sequence gaps at once. The words between runs (rare in a
healthy stream) go one by one through the compiled pass's own source, run as Python; so does
the bookkeeping of each heartbeat (one per heartbeat period, not per word).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
import numpy.typing as npt

from orbitrig.fpga import decoder_state as ST

WordArray = npt.NDArray[np.uint64]
IntArray = npt.NDArray[np.int64]
ByteArray = npt.NDArray[np.uint8]
ScalarDecode = Callable[..., int]

_M40 = (1 << 40) - 1
_M60 = (1 << 60) - 1
_TAG_EDGE, _TAG_ANALOG, _TAG_HB = 2, 3, 5


def histogram(words: WordArray, lo: int, hi: int, hist: IntArray) -> int:
    """Pass 1 (see ``decode_kernels.histogram``): add the histogram of the top byte of
    words[lo:hi] to ``hist``; returns the index of the last valid header word (-1: none)."""
    w = words[lo:hi]
    top = (w >> np.uint64(56)).astype(np.intp)
    h = np.bincount(top, minlength=256)
    hist += h
    if not h[16:32].any():
        return -1
    ok = ((w >> np.uint64(60)) == 1) & ((w & np.uint64(0x7FF)) == 0) & \
        (((w >> np.uint64(47)) & np.uint64(0x1F)) <= 16)
    idx = np.flatnonzero(ok)
    return int(lo + idx[-1]) if idx.size else -1


def _i64(x: int) -> int:
    """``x`` wrapped to int64, as the compiled pass's arithmetic wraps."""
    return ((x + (1 << 63)) & ((1 << 64) - 1)) - (1 << 63)


def _extend60(anchor: int, value: int) -> int:
    mod = 1 << 60
    d = (value - (anchor & (mod - 1))) & (mod - 1)
    if d >= mod >> 1:
        d -= mod
    return _i64(anchor + d)


def _plain_mask(tags: ByteArray, chans: ByteArray, ndig: int, nan: int) -> npt.NDArray[np.bool_]:
    plain: npt.NDArray[np.bool_] = ((tags == _TAG_EDGE) & (chans < ndig)) | \
        ((tags == _TAG_ANALOG) & (chans < nan)) | (tags == _TAG_HB)
    return plain


class _Run:
    """What one run decodes to, before it is written into the output arrays."""

    def __init__(self) -> None:
        self.anomalies: list[IntArray] = []      # rows (key, kind, ch, pos, t0, t1, count)
        self.hb_pos: IntArray = np.empty(0, np.int64)
        self.hb_tick: IntArray = np.empty(0, np.int64)
        self.edges: list[tuple[int, Any, Any, Any]] = []
        self.analog: list[tuple[int, Any, Any]] = []
        self.state: dict[int, int] = {}
        self.last: dict[int, int] = {}
        self.firsts: dict[int, int] = {}

    def n_anomalies(self) -> int:
        return int(sum(a.shape[0] for a in self.anomalies))


def _rows(kind: int, sub: int, ch: int, pos: IntArray, t0: IntArray, t1: IntArray,
          count: IntArray | int) -> IntArray:
    n = pos.size
    out = np.empty((n, 7), np.int64)
    out[:, 0] = pos * 4 + sub
    out[:, 1] = kind
    out[:, 2] = ch
    out[:, 3] = pos
    out[:, 4] = t0
    out[:, 5] = t1
    out[:, 6] = count
    return out


def _decode_run(words: WordArray, i: int, j: int, tags: ByteArray, chans: ByteArray,
                state: IntArray) -> _Run:
    """Decode the plain words words[i:j] (nothing is written; see :func:`_commit`)."""
    r = _Run()
    seg = words[i:j]
    tg = tags[i:j]
    base = int(state[ST.POS])
    m = seg.size
    anchor0 = int(state[ST.ANCHOR])
    last_hb = int(state[ST.LAST_HB])
    ovf_since = int(state[ST.OVF_SINCE_HB])
    rec_hb = int(state[ST.REC_HB_POS])
    hb_period = int(state[ST.HB_PERIOD])
    # every word's tick is the previous word's plus the wrapped difference of their low bits:
    # 40 for an edge or sample, 60 for a heartbeat (whose previous low 60 bits are those of the
    # heartbeat before it plus the 40-bit steps since); the ticks are then one cumulative sum
    segi = seg.view(np.int64)
    low = segi & _M40
    d = np.empty(m, np.int64)
    d[0] = low[0] - (anchor0 & _M40)
    d[1:] = low[1:] - low[:-1]
    d &= _M40
    d[d >= 1 << 39] -= 1 << 40
    hbs = np.flatnonzero(tg == _TAG_HB)
    if hbs.size:
        d[hbs] = 0
        csum = np.zeros(m + 1, np.int64)
        np.cumsum(d, out=csum[1:])
        prev = np.concatenate(([-1], hbs[:-1]))
        steps = csum[hbs + 1] - csum[prev + 1]
        v60 = segi[hbs] & _M60
        base60 = np.concatenate(([anchor0 & _M60], v60[:-1]))
        dh = (v60 - ((base60 + steps) & _M60)) & _M60
        dh[dh >= 1 << 59] -= 1 << 60
        d[hbs] = dh
    t = np.cumsum(d)
    t += np.int64(_i64(anchor0))
    anchor = int(t[-1])
    if hbs.size:
        ths = t[hbs]
        hpos = base + i + hbs
        before = np.concatenate(([anchor0], t[:-1]))[hbs]
        with np.errstate(over="ignore"):
            jump = np.flatnonzero((ths < before - (1 << 32)) | (ths > before + (1 << 32)))
        rows = [_rows(5, 0, -1, hpos[jump], before[jump], ths[jump], 1)] if jump.size else []
        keep = np.ones(hbs.size, bool)
        if hpos[0] == rec_hb + 1 and ths[0] < last_hb:
            keep[0] = False     # the periodic heartbeat that waited behind an overflow record
        kth, kpos = ths[keep], hpos[keep]
        if kth.size:
            lasts = np.concatenate(([last_hb], kth[:-1]))
            ovfs = np.zeros(kth.size, np.int64)
            ovfs[0] = ovf_since
            with np.errstate(over="ignore"):
                late = np.flatnonzero((hb_period > 0) & (lasts != ST.NONE) & (ovfs == 0)
                                      & (2 * (kth - lasts) > 3 * hb_period))
            if late.size:
                rows.append(_rows(4, 1, -1, kpos[late], lasts[late], kth[late], 0))
            last_hb, ovf_since = int(kth[-1]), 0
        r.anomalies.extend(rows)
        r.hb_pos, r.hb_tick = hpos, ths
    r.state = {ST.ANCHOR: anchor, ST.LAST_HB: last_hb, ST.OVF_SINCE_HB: ovf_since}
    ch = chans[i:j]
    first_pos = base + i
    for tag, first_slot in ((_TAG_EDGE, ST.LAST_EDGE), (_TAG_ANALOG, ST.LAST_AN)):
        sel = np.flatnonzero(tg == tag)
        if not sel.size:
            continue
        order = sel[np.argsort(ch[sel], kind="stable")]
        cs = ch[order]
        cuts = np.flatnonzero(np.diff(cs)) + 1
        for idx in np.split(order, cuts):
            c = int(ch[idx[0]])
            tt = t[idx]
            wpos = idx + first_pos
            last = int(state[first_slot + c])
            prev_t = np.empty_like(tt)
            prev_t[0] = last
            prev_t[1:] = tt[:-1]
            back = np.flatnonzero(tt < prev_t)
            kind = 1 if tag == _TAG_EDGE else 2
            if back.size:
                r.anomalies.append(_rows(kind, 0, c, wpos[back], prev_t[back], tt[back], 1))
            if last == ST.NONE:
                r.firsts[c if tag == _TAG_EDGE else 16 + c] = i + int(idx[0])
            r.last[first_slot + c] = int(tt[-1])
            w = segi[idx]       # edge and sample words have bit 63 clear
            if tag == _TAG_EDGE:
                level = ((w >> 55) & 1).astype(np.uint8)
                sq = (w >> 40) & 0x7FFF
                lseq = int(state[ST.LAST_SEQ + c])
                prev_q = np.empty_like(sq)
                prev_q[0] = lseq
                prev_q[1:] = sq[:-1]
                miss = (sq - prev_q - 1) & 0x7FFF
                gap = np.flatnonzero((prev_q >= 0) & (miss != 0))
                if gap.size:
                    r.anomalies.append(_rows(3, 1, c, wpos[gap], prev_t[gap], tt[gap], miss[gap]))
                r.last[ST.LAST_SEQ + c] = int(sq[-1])
                r.edges.append((c, tt, level, sq.astype(np.uint16)))
            else:
                code = ((((w >> 40) & 0xFFFF) ^ 0x8000) - 0x8000).astype(np.int16)
                r.analog.append((c, tt, code))
    return r


def _commit(r: _Run, state: IntArray, e_pos: IntArray, e_tick: IntArray,
            e_level: npt.NDArray[np.uint8], e_seq: npt.NDArray[np.uint16], a_pos: IntArray,
            a_tick: IntArray, a_code: npt.NDArray[np.int16], hb_pos: IntArray,
            hb_tick: IntArray, an: IntArray, cnt: IntArray, firsts: IntArray) -> None:
    for c, tt, level, sq in r.edges:
        k = int(e_pos[c])
        e_tick[k:k + tt.size] = tt
        e_level[k:k + tt.size] = level
        e_seq[k:k + tt.size] = sq
        e_pos[c] = k + tt.size
    for c, tt, code in r.analog:
        k = int(a_pos[c])
        a_tick[k:k + tt.size] = tt
        a_code[k:k + tt.size] = code
        a_pos[c] = k + tt.size
    n_hb = int(cnt[0])
    hb_pos[n_hb:n_hb + r.hb_pos.size] = r.hb_pos
    hb_tick[n_hb:n_hb + r.hb_pos.size] = r.hb_tick
    cnt[0] = n_hb + r.hb_pos.size
    for slot, v in {**r.state, **r.last}.items():
        state[slot] = v
    for slot, v in r.firsts.items():
        if firsts[slot] < 0:
            firsts[slot] = v
    if r.anomalies:
        rows = np.concatenate(r.anomalies)
        rows = rows[np.argsort(rows[:, 0], kind="stable")]
        n = int(cnt[4])
        an[n:n + rows.shape[0]] = rows[:, 1:]
        cnt[4] = n + rows.shape[0]


def decode(words: WordArray, lo: int, hi: int, state: IntArray, e_pos: IntArray,
           e_tick: IntArray, e_level: npt.NDArray[np.uint8], e_seq: npt.NDArray[np.uint16],
           a_pos: IntArray, a_tick: IntArray, a_code: npt.NDArray[np.int16],
           hb_pos: IntArray, hb_tick: IntArray, ov: IntArray, hd: IntArray, inv_pos: IntArray,
           an: IntArray, cnt: IntArray, firsts: IntArray, *, scalar: ScalarDecode) -> int:
    """Pass 2 (the arguments and result of ``decode_kernels.decode``); ``scalar`` is the
    compiled pass's source run as Python, used for the words between runs."""
    cap = an.shape[0] - 3
    top = (words >> np.uint64(56)).astype(np.uint8)
    tags = (top >> 4).astype(np.uint8, copy=False)
    chans = (top & 15).astype(np.uint8, copy=False)
    counts = (-1, -1)
    special = np.empty(0, np.int64)
    i = lo
    while i < hi:
        if cnt[4] >= cap:
            return i
        if state[ST.POVF_COUNT] >= 0 or state[ST.HAS_ANCHOR] == 0:
            i = scalar(words, i, i + 1, state, e_pos, e_tick, e_level, e_seq, a_pos, a_tick,
                       a_code, hb_pos, hb_tick, ov, hd, inv_pos, an, cnt, firsts)
            continue
        nd, na = int(state[ST.NDIG]), int(state[ST.NAN])
        if counts != (nd, na):
            counts = (nd, na)
            special = i + np.flatnonzero(~_plain_mask(tags[i:hi], chans[i:hi], nd, na))
        k = int(np.searchsorted(special, i))
        j = int(special[k]) if k < special.size else hi
        if j == i:
            i = scalar(words, i, i + 1, state, e_pos, e_tick, e_level, e_seq, a_pos, a_tick,
                       a_code, hb_pos, hb_tick, ov, hd, inv_pos, an, cnt, firsts)
            continue
        run = _decode_run(words, i, j, tags, chans, state)
        room = an.shape[0] - int(cnt[4])
        if run.n_anomalies() > room:
            keys = np.sort(np.concatenate([a[:, 0] for a in run.anomalies]))
            j = int(keys[room] // 4) - int(state[ST.POS])   # the word that does not fit
            run = _decode_run(words, i, j, tags, chans, state)
            _commit(run, state, e_pos, e_tick, e_level, e_seq, a_pos, a_tick, a_code, hb_pos,
                    hb_tick, an, cnt, firsts)
            return j                    # the anomaly buffer is full: the caller empties it
        _commit(run, state, e_pos, e_tick, e_level, e_seq, a_pos, a_tick, a_code, hb_pos,
                hb_tick, an, cnt, firsts)
        i = j
    return i

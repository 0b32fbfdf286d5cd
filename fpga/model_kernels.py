"""The compiled (numba) kernels of :class:`orbitrig.fpga.model.CaptureModel`.

Each kernel is one pass over a chunk's events or cycles in ``nopython`` mode: the digital
channels' synchroniser and glitch filter, the periodic sources (heartbeat, analog sampling),
word packing and the arbiter with the output FIFO. The arbiter's state lives in one int64
array indexed by the ``ST_*`` constants, so a run can stop and resume at any chunk boundary.
"""

from __future__ import annotations

import numba
import numpy as np

from orbitrig.fpga import words as W

T_MASK = np.int64(W.TIMESTAMP_MASK)


@numba.njit(cache=True, nogil=True)
def seg_at(st, t, k):
    """Advance segment index k so that st[k] <= t < st[k+1]."""
    while k + 1 < st.size and st[k + 1] <= t:
        k += 1
    return k


@numba.njit(cache=True, nogil=True)
def first_accept(c, lo, hi, g_t, g_v):
    """First cycle t in [lo, hi] with t - c >= max(1, G(t)); -1 if none."""
    k = seg_at(g_t, lo, 0)
    t = lo
    while t <= hi:
        g = g_v[k]
        if g < 1:
            g = 1
        seg_end = g_t[k + 1] - 1 if k + 1 < g_t.size else hi
        if seg_end > hi:
            seg_end = hi
        cand = c + g
        if cand < t:
            cand = t
        if cand <= seg_end:
            return cand
        t = seg_end + 1
        k += 1
    return -1


@numba.njit(cache=True, nogil=True)
def digital_events(changes, st, until, t0, ch, g_t, g_v, en_t, en_v, md_t, md_v):
    """Run one channel's synchroniser and glitch filter over cycles [t0, until).

    A pin change at cycle c reaches the filter (after the two synchroniser flops) at c + 2;
    the level is accepted at the first cycle t with t - (c + 1) >= G(t) while it lasts, i.e. up
    to the cycle after the next change. st (int64[6]): accepted level F, current run level y,
    run start c (-1: stable since arm), sequence counter, and a run that closed at the chunk's
    end but may still be accepted in the next chunk's first cycle (start, level; -1: none).
    Returns (accept_cycle, level, timestamp cycle, seq) of generated events."""
    n = changes.size
    cap = n + 2
    acc = np.empty(cap, np.int64)
    lev = np.empty(cap, np.int64)
    tsc = np.empty(cap, np.int64)
    sqs = np.empty(cap, np.int64)
    m = 0
    F, y, c, seq, pc, py = st[0], st[1], st[2], st[3], st[4], st[5]
    ke = 0
    km = 0
    last = until - 1
    for j in range(-1, n + 1):
        if j == -1:
            # the run carried over from the previous chunk: only cycle t0 is left to it
            if pc < 0 or t0 > last:
                continue
            rc, ry, lo, hi = pc, py, t0, t0
            pc = -1
        else:
            rc, ry = c, y
            lo = c + 2
            hi = changes[j] + 1 if j < n else last
            if lo < t0:
                lo = t0
        if rc >= 0 and ry != F:
            top = hi if hi < last else last
            t = first_accept(rc + 1, lo, top, g_t, g_v) if lo <= top else -1
            if t >= 0:
                F = ry
                ke = seg_at(en_t, t, ke)
                km = seg_at(md_t, t, km)
                if (en_v[ke] >> ch) & 1:
                    bit = 2 * ch + (0 if ry == 1 else 1)
                    if (md_v[km] >> bit) & 1:
                        acc[m] = t
                        lev[m] = ry
                        tsc[m] = rc
                        sqs[m] = seq & 0x7FFF
                        seq += 1
                        m += 1
            elif j >= 0 and j < n and hi > last:
                pc, py = rc, ry          # its last chance is cycle `until`, in the next chunk
        if 0 <= j < n:
            c = changes[j]
            y = 1 - y
    st[0], st[1], st[2], st[3], st[4], st[5] = F, y, c, seq, pc, py
    return acc[:m], lev[:m], tsc[:m], sqs[:m]


@numba.njit(cache=True, nogil=True)
def periodic_fires(last, t0, until, p_t, p_v):
    """Cycles in [t0, until) where a source with period register P fires: P(t) != 0 and
    t - last >= P(t). `last` is the previous fire (very negative: never). Returns fires, last."""
    k = seg_at(p_t, t0, 0)
    if k + 1 >= p_t.size and p_v[k] != 0:
        # one period for the whole window (the common case): an arithmetic sequence
        p = p_v[k]
        first = last + p
        if first < t0:
            first = t0
        if first >= until:
            return np.empty(0, np.int64), last
        out = np.arange(first, until, p)
        return out, out[-1]
    out = np.empty(16, np.int64)
    m = 0
    t = t0
    while t < until:
        k = seg_at(p_t, t, k)
        p = p_v[k]
        seg_end = p_t[k + 1] if k + 1 < p_t.size else until
        if seg_end > until:
            seg_end = until
        if p == 0:
            t = seg_end
            continue
        cand = last + p
        if cand < t:
            cand = t
        if cand < seg_end:
            if m >= out.size:
                o2 = np.empty(2 * out.size, np.int64)
                o2[:m] = out[:m]
                out = o2
            out[m] = cand
            m += 1
            last = cand
            t = cand + 1
        else:
            t = seg_end
    return out[:m], last


# arbiter state vector indices
(ST_OCC, ST_HEAD, ST_DROPS, ST_FIRST, ST_NEED_HB, ST_TOTAL, ST_NPEND, ST_T, ST_PRELOAD,
 ST_LAST_DROP, ST_CREDIT) = range(11)
ST_SIZE = 11


@numba.njit(cache=True, nogil=True)
def is_blocked(t, ba, bb, bi):
    while bi < ba.size and bb[bi] <= t:
        bi += 1
    return (bi < ba.size and ba[bi] <= t), bi


@numba.njit(cache=True, nogil=True)
def ready_count(t, tn, ba, bb, bi):
    """Non-blocked cycles in [t, tn)."""
    n = tn - t
    k = bi
    while k < ba.size and ba[k] < tn:
        a = ba[k] if ba[k] > t else t
        b = bb[k] if bb[k] < tn else tn
        if b > a:
            n -= b - a
        k += 1
    return n


@numba.njit(cache=True, nogil=True)
def edge_words(ch, lev, seq, ts):
    out = np.empty(ts.size, np.uint64)
    base = (np.uint64(2) << np.uint64(60)) | (np.uint64(ch) << np.uint64(56))
    for i in range(ts.size):
        out[i] = base | (np.uint64(lev[i]) << np.uint64(55)) | \
            (np.uint64(seq[i] & 0x7FFF) << np.uint64(40)) | np.uint64(ts[i] & 0xFFFFFFFFFF)
    return out


@numba.njit(cache=True, nogil=True)
def analog_words(m, codes, ts):
    out = np.empty(ts.size, np.uint64)
    base = (np.uint64(3) << np.uint64(60)) | (np.uint64(m) << np.uint64(56))
    for i in range(ts.size):
        out[i] = base | (np.uint64(np.int64(codes[i]) & 0xFFFF) << np.uint64(40)) | \
            np.uint64(ts[i] & 0xFFFFFFFFFF)
    return out


@numba.njit(cache=True, nogil=True, inline="always")
def fifo_pop(fifo, head, out, n_out, occ, credit):
    """Deliver the FIFO's head word; returns the updated (head, n_out, occ, credit)."""
    out[n_out] = fifo[head]
    head += 1
    if head == fifo.size:
        head = 0
    return head, n_out + 1, occ - 1, credit - 1 if credit > 0 else credit


@numba.njit(cache=True, nogil=True)
def arbiter(until, src_off, ev_cycle, ev_word, ba, bb, st, fifo, pend_w, pend_v,
             out, hb_src, stop_when_empty):
    """Advance the arbiter, FIFO and output over cycles [st[ST_T], until).

    Events come as one sorted run per source: source s owns ev_*[src_off[s]:src_off[s+1]].
    Returns the number of words popped into `out` (the words the DMA accepted)."""
    D = fifo.size
    occ, head = st[ST_OCC], st[ST_HEAD]
    drops, first, need_hb = st[ST_DROPS], st[ST_FIRST], st[ST_NEED_HB]
    total, npend, t = st[ST_TOTAL], st[ST_NPEND], st[ST_T]
    preload, last_drop, credit = st[ST_PRELOAD], st[ST_LAST_DROP], st[ST_CREDIT]
    nsrc = pend_v.size
    big = np.int64(1) << 62
    heads = src_off[:-1].copy()
    ends = src_off[1:]
    hc = np.empty(nsrc, np.int64)   # cycle of each source's next event (big: none left)
    nxt = big                       # cycle of the next event of any source
    for s in range(nsrc):
        hc[s] = ev_cycle[heads[s]] if heads[s] < ends[s] else big
        if hc[s] < nxt:
            nxt = hc[s]
    n_out = 0
    bi = 0
    while t < until:
        idle = occ == 0 and npend == 0 and drops == 0 and need_hb == 0
        if idle:
            if stop_when_empty:
                break
            if nxt >= until:
                t = until
                break
            t = nxt
            # fast path: the events of cycle t pass one per cycle with nothing else happening:
            # pending at t, written at t+1..t+k, delivered at t+2..t+k+1, idle again at t+k+2
            k = 0
            nxt2 = big
            for s in range(nsrc):
                c = hc[s]
                if c == t:
                    k += 1
                    h = heads[s] + 1
                    if h < ends[s] and ev_cycle[h] < nxt2:
                        nxt2 = ev_cycle[h]
                elif c < nxt2:
                    nxt2 = c
            if nxt2 >= t + k + 2 and t + k + 2 <= until and (credit < 0 or credit >= k):
                # no blocked cycle in [t+2, t+k+2): the next blocked interval starts later
                while bi < ba.size and bb[bi] <= t + 2:
                    bi += 1
                if bi >= ba.size or ba[bi] >= t + k + 2:
                    for s in range(nsrc):
                        if hc[s] == t:
                            h = heads[s]
                            out[n_out] = ev_word[h]
                            n_out += 1
                            h += 1
                            heads[s] = h
                            hc[s] = ev_cycle[h] if h < ends[s] else big
                    if credit > 0:
                        credit -= k
                    nxt = nxt2
                    t = t + k + 2
                    continue
        has_ev = nxt == t
        can_write = need_hb != 0 or (drops > 0 and occ <= D - 2) or \
            (drops == 0 and npend > 0 and occ < D)
        if not has_ev and not can_write:
            tn = nxt if nxt < until else until
            if npend == 0 and drops == 0 and need_hb == 0:
                # nothing to write before tn: only pops happen
                if occ > 0:
                    k = ready_count(t, tn, ba, bb, bi)
                    if credit >= 0 and k > credit:
                        k = credit
                    if k > occ:
                        k = occ
                    for _ in range(k):
                        head, n_out, occ, credit = fifo_pop(fifo, head, out, n_out, occ, credit)
                t = tn
                continue
            # a write waits for room: jump to the next cycle that pops
            blk, bi = is_blocked(t, ba, bb, bi)
            r = bb[bi] if blk else t
            if credit == 0:
                r = until
            if r >= tn:
                t = tn
                continue
            head, n_out, occ, credit = fifo_pop(fifo, head, out, n_out, occ, credit)
            t = r + 1
            continue
        # a full cycle at t: pop, write, new events
        blk, bi = is_blocked(t, ba, bb, bi)
        pop = occ > 0 and not blk and credit != 0
        occ_start = occ
        if pop:
            head, n_out, occ, credit = fifo_pop(fifo, head, out, n_out, occ, credit)
        wrote = False
        w = np.uint64(0)
        if need_hb != 0:
            w = (np.uint64(5) << np.uint64(60)) | np.uint64((preload + t) & T_MASK)
            need_hb = 0
            wrote = True
        elif drops > 0:
            if occ_start <= D - 2:
                cnt = drops if drops < 0xFFFFFF else 0xFFFFFF
                w = (np.uint64(4) << np.uint64(60)) | (np.uint64(cnt) << np.uint64(36)) | \
                    np.uint64(first & 0xFFFFFFFFF)
                drops = 0
                need_hb = 1
                wrote = True
        elif npend > 0 and occ_start < D:
            for s in range(nsrc):
                if pend_v[s]:
                    w = pend_w[s]
                    pend_v[s] = False
                    npend -= 1
                    wrote = True
                    break
        if wrote:
            tail = head + occ
            if tail >= D:
                tail -= D
            fifo[tail] = w
            occ += 1
        if has_ev:
            nxt = big
            for s in range(nsrc):
                if hc[s] == t:
                    h = heads[s]
                    if pend_v[s]:
                        if s != hb_src:
                            if drops == 0:
                                # the record keeps 36 bits of the event's timestamp, and every
                                # dropped word holds at least those in its low bits
                                first = np.int64(ev_word[h] & np.uint64(0xFFFFFFFFF))
                            drops += 1
                            if total < 0xFFFFFFFF:
                                total += 1
                            last_drop = t
                    else:
                        pend_w[s] = ev_word[h]
                        pend_v[s] = True
                        npend += 1
                    h += 1
                    heads[s] = h
                    hc[s] = ev_cycle[h] if h < ends[s] else big
                if hc[s] < nxt:
                    nxt = hc[s]
        t += 1
    st[ST_OCC], st[ST_HEAD], st[ST_DROPS] = occ, head, drops
    st[ST_FIRST], st[ST_NEED_HB], st[ST_TOTAL] = first, need_hb, total
    st[ST_NPEND], st[ST_T], st[ST_LAST_DROP], st[ST_CREDIT] = npend, t, last_drop, credit
    return n_out

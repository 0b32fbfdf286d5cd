"""The one codec of the 64-bit capture words (``fpga/SPEC.md`` §5).

Encoders are vectorised numpy; :func:`decode` and :class:`StreamDecoder` run one compiled
(numba) pass that counts, a second that fills per-channel arrays, extends the short timestamps
to full 64-bit ticks, and locates every invalid word and every anomaly (missing edges,
non-monotonic timestamps, stalls, overflow records). Bad words never raise: they are counted
and their positions returned. Used by the reference model, the emulator, the host and the HDL
tests; there is no second copy of this format anywhere. The compiled passes live in
:mod:`orbitrig.fpga.decode_kernels` and the state they carry between chunks in
:mod:`orbitrig.fpga.decoder_state`; the passes load at the first decode.

Layout (bit 63 is the most significant)::

    [63:60] tag
    HEADER    1  [59:56] major [55:52] minor [51:47] n_digital [46:43] n_analog
                 [42:11] clock_hz [10:0] 0
    EDGE      2  [59:56] channel [55] level [54:40] seq (15 bit) [39:0] t40
    ANALOG    3  [59:56] channel [55:40] code (16 bit, two's complement) [39:0] t40
    OVERFLOW  4  [59:36] dropped count (24 bit, saturating) [35:0] t36 of the first dropped event
    HEARTBEAT 5  [59:0] the full 60-bit timestamp
    tags 0 and 6..15 are invalid; the all-zero word is invalid.
"""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from types import ModuleType
from typing import Any

import numpy as np
import numpy.typing as npt

from orbitrig.fpga import decoder_state as ST
from orbitrig.fpga.decoder_state import MAX_CHANNELS as MAX_CHANNELS
from orbitrig.fpga.decoder_state import new_state as new_state
from orbitrig.fpga.errors import DecodeError

WordArray = npt.NDArray[np.uint64]
IntArray = npt.NDArray[np.int64]
IntLike = int | np.integer[Any]
# decoded edge ticks, levels, sequence numbers; analog ticks, codes (flat, by channel)
Buffers = tuple[IntArray, npt.NDArray[np.uint8], npt.NDArray[np.uint16], IntArray,
                npt.NDArray[np.int16]]
# one segment's view: next edge index per channel, edge buffers, next analog index, analog buffers
SegmentOut = tuple[IntArray, IntArray, npt.NDArray[np.uint8], npt.NDArray[np.uint16], IntArray,
                   IntArray, npt.NDArray[np.int16]]

# --- format constants -------------------------------------------------------------------------
FORMAT_MAJOR = 1
FORMAT_MINOR = 0

TAG_HEADER = 1
TAG_EDGE = 2
TAG_ANALOG = 3
TAG_OVERFLOW = 4
TAG_HEARTBEAT = 5
TAG_NAMES = {TAG_HEADER: "header", TAG_EDGE: "edge", TAG_ANALOG: "analog",
             TAG_OVERFLOW: "overflow", TAG_HEARTBEAT: "heartbeat"}

TIMESTAMP_BITS = 60      # width of the core's free-running counter
EVENT_TS_BITS = 40       # short timestamp carried by edge and analog words
OVERFLOW_TS_BITS = 36    # short timestamp of the first dropped event in an overflow word
SEQ_BITS = 15
COUNT_BITS = 24

TIMESTAMP_MASK = (1 << TIMESTAMP_BITS) - 1
EVENT_TS_MASK = (1 << EVENT_TS_BITS) - 1
OVERFLOW_TS_MASK = (1 << OVERFLOW_TS_BITS) - 1
SEQ_MASK = (1 << SEQ_BITS) - 1
COUNT_MAX = (1 << COUNT_BITS) - 1

# Anomaly kinds reported by the decoder (index = code stored in Anomalies.kind).
ANOMALY_KINDS = (
    "none",
    "edge_backwards",        # an edge earlier than the previous edge of its channel
    "analog_backwards",      # an analog sample earlier than the previous one of its channel
    "missing_edges",         # the edge sequence number jumped: `count` edges never arrived
    "stall",                 # heartbeats further apart than 1.5 periods with no overflow record
    "time_jump",             # a heartbeat far (> 2**32 ticks) from the running time, or backwards
    "no_anchor",             # a timestamped word before any heartbeat: extended from tick 0
    "overflow_unanchored",   # an overflow word not followed by its heartbeat
)
ANOMALY_CODES = {name: i for i, name in enumerate(ANOMALY_KINDS)}
_AN_EDGE_BACK, _AN_ANALOG_BACK, _AN_MISSING, _AN_STALL, _AN_JUMP, _AN_NOANCHOR, _AN_OVF_UNANCH = (
    1, 2, 3, 4, 5, 6, 7)

_U64 = np.uint64


# --- encoders ---------------------------------------------------------------------------------
def _u64(a: object) -> np.ndarray:
    return np.asarray(a).astype(np.uint64)


def encode_header(n_digital: int, n_analog: int, clock_hz: int,
                  major: int = FORMAT_MAJOR, minor: int = FORMAT_MINOR) -> np.uint64:
    """Stream-start header word: format version, channel counts, capture clock (Hz)."""
    if not 0 <= n_digital <= MAX_CHANNELS or not 0 <= n_analog <= 15:
        raise DecodeError(f"header: n_digital {n_digital} must be 0..16, n_analog {n_analog} 0..15")
    if not 0 < clock_hz < 1 << 32:
        raise DecodeError(f"header: clock_hz {clock_hz} must fit 32 bits")
    w = (TAG_HEADER << 60) | ((major & 0xF) << 56) | ((minor & 0xF) << 52) | (n_digital << 47) \
        | (n_analog << 43) | (int(clock_hz) << 11)
    return _U64(w)


def encode_edges(channel: object, level: object, seq: object, tick: object) -> np.ndarray:
    """EDGE words: channel 0..15, level after the edge (0/1), sequence number, tick (full or
    short)."""
    ch, lv, sq, tk = (_u64(x) for x in (channel, level, seq, tick))
    out: WordArray = ((_U64(TAG_EDGE) << _U64(60)) | ((ch & _U64(0xF)) << _U64(56))
                      | ((lv & _U64(1)) << _U64(55)) | ((sq & _U64(SEQ_MASK)) << _U64(40))
                      | (tk & _U64(EVENT_TS_MASK)))
    return out


def encode_analog(channel: object, code: object, tick: object) -> np.ndarray:
    """ANALOG words: channel 0..15, 16-bit code (int16 or uint16), tick (full or short)."""
    ch, tk = _u64(channel), _u64(tick)
    cd = (np.asarray(code).astype(np.int64) & 0xFFFF).astype(np.uint64)
    out: WordArray = ((_U64(TAG_ANALOG) << _U64(60)) | ((ch & _U64(0xF)) << _U64(56))
                      | (cd << _U64(40)) | (tk & _U64(EVENT_TS_MASK)))
    return out


def encode_overflow(count: object, first_tick: object) -> np.ndarray:
    """OVERFLOW words: dropped-event count (saturated to 24 bits) and first dropped tick."""
    c = np.minimum(np.asarray(count).astype(np.int64), COUNT_MAX).astype(np.uint64)
    tk = _u64(first_tick)
    out: WordArray = ((_U64(TAG_OVERFLOW) << _U64(60)) | (c << _U64(36))
                      | (tk & _U64(OVERFLOW_TS_MASK)))
    return out


def encode_heartbeat(tick: object) -> np.ndarray:
    """HEARTBEAT words carrying the full 60-bit timestamp."""
    out: WordArray = (_U64(TAG_HEARTBEAT) << _U64(60)) | (_u64(tick) & _U64(TIMESTAMP_MASK))
    return out


def tags(words: np.ndarray) -> np.ndarray:
    """The 4-bit type tag of each word (uint8)."""
    return (np.asarray(words, dtype=np.uint64) >> _U64(60)).astype(np.uint8)


# --- decoded containers -----------------------------------------------------------------------
@dataclass(frozen=True)
class Edges:
    """Edges of one digital channel: full ticks (int64), the level after each edge (uint8) and
    the channel's sequence number (uint16). Decoded words always carry level and sequence;
    edges from other systems' files may lack them (None)."""

    tick: np.ndarray
    level: np.ndarray | None = None
    seq: np.ndarray | None = None

    def __len__(self) -> int:
        return int(self.tick.size)


@dataclass(frozen=True)
class Samples:
    """Decoded analog samples of one channel: full ticks and raw 16-bit codes (int16)."""

    tick: np.ndarray
    code: np.ndarray

    def __len__(self) -> int:
        return int(self.tick.size)


@dataclass(frozen=True)
class Table:
    """A small column table (every field a numpy array of equal length)."""

    columns: dict[str, np.ndarray]

    def __getattr__(self, name: str) -> np.ndarray:
        columns: dict[str, np.ndarray] = self.__dict__["columns"]
        try:
            return columns[name]
        except KeyError as exc:
            raise AttributeError(name) from exc

    def __len__(self) -> int:
        return int(next(iter(self.columns.values())).size) if self.columns else 0


@dataclass(frozen=True)
class Decoded:
    """Everything one decode (or one streaming chunk) produced. Positions are word indices in
    the whole stream; ticks are full (extended) capture-clock ticks."""

    n_words: int
    edges: dict[int, Edges]
    analog: dict[int, Samples]
    heartbeats: Table          # pos, tick
    overflows: Table           # pos, count, first_tick, end_tick
    headers: Table             # pos, major, minor, n_digital, n_analog, clock_hz
    invalid: np.ndarray        # positions of invalid words (int64)
    anomalies: Table           # kind, channel, pos, tick_start, tick_end, count
    extra: dict[str, Any] = field(default_factory=dict)

    @property
    def n_invalid(self) -> int:
        """Number of invalid words."""
        return int(self.invalid.size)

    @property
    def dropped_events(self) -> int:
        """Events the core reported as dropped (sum of overflow counts)."""
        return int(self.overflows.count.sum()) if len(self.overflows) else 0

    def anomalies_of(self, kind: str) -> Table:
        """The anomalies of one kind (see ``ANOMALY_KINDS``)."""
        sel = self.anomalies.kind == ANOMALY_CODES[kind]
        return Table({k: v[sel] for k, v in self.anomalies.columns.items()})


def _kernels() -> ModuleType:
    """The decoder's compiled passes, imported at the first decode: a program that only reads
    decoded views (``orbitrig info``) never loads numba."""
    from orbitrig.fpga import decode_kernels

    return decode_kernels


def _as_words(data: object) -> np.ndarray:
    if isinstance(data, np.ndarray):
        if data.dtype == np.uint64:
            return np.ascontiguousarray(data).reshape(-1)
        if data.dtype.kind in "iu" and data.dtype.itemsize == 8:
            return np.ascontiguousarray(data).view(np.uint64).reshape(-1)
        raise DecodeError(f"words must be uint64, got an array of {data.dtype}")
    if isinstance(data, (list, tuple)):
        try:
            return np.asarray(data, dtype=np.uint64).reshape(-1)
        except (OverflowError, ValueError, TypeError) as exc:
            raise DecodeError(f"words must be unsigned 64-bit integers: {exc}") from None
    raise DecodeError("words must be a uint64 array, list of ints, or bytes; "
                      f"got {type(data).__name__}")


_ANOMALY_COLS = ("kind", "channel", "pos", "tick_start", "tick_end", "count")
_PARALLEL_MIN_WORDS = 1 << 20
_POOL: ThreadPoolExecutor | None = None


def _pool() -> ThreadPoolExecutor:
    global _POOL
    if _POOL is None:
        _POOL = ThreadPoolExecutor(2, thread_name_prefix="orbitrig-decode")
    return _POOL


class _Segment:
    """Output buffers of one contiguous segment of the input, sized from its histogram."""

    def __init__(self, hist: np.ndarray) -> None:
        h = hist.reshape(16, 16)
        self.n_edge = h[TAG_EDGE].copy()
        self.n_analog = h[TAG_ANALOG].copy()
        self.n_header = int(h[TAG_HEADER].sum())
        self.hb_pos = np.empty(int(h[TAG_HEARTBEAT].sum()), np.int64)
        self.hb_tick = np.empty_like(self.hb_pos)
        self.ov = np.empty((int(h[TAG_OVERFLOW].sum()) + 1, 4), np.int64)  # +1: one pending
        self.hd = np.empty((self.n_header, 6), np.int64)
        # invalid: bad tags, plus headers/edges/analog that fail their checks
        self.inv = np.empty(int(h[0].sum() + h[1:4].sum() + h[6:].sum()), np.int64)
        self.an_buf = np.empty((1024, 6), np.int64)
        self.cnt = np.zeros(5, np.int64)
        self.firsts = np.full(32, -1, np.int64)
        self.an_parts: list[np.ndarray] = []

    def run(self, words: WordArray, lo: int, hi: int, state: IntArray, out: SegmentOut) -> None:
        K = _kernels()
        e_pos, e_tick, e_level, e_seq, a_pos, a_tick, a_code = out
        i = lo
        while True:
            i = K.decode(words, i, hi, state, e_pos, e_tick, e_level, e_seq, a_pos, a_tick,
                        a_code, self.hb_pos, self.hb_tick, self.ov, self.hd, self.inv,
                        self.an_buf, self.cnt, self.firsts)
            self.an_parts.append(self.an_buf[:self.cnt[4]].copy())
            self.cnt[4] = 0
            if i >= hi:
                break

    def anomalies(self) -> np.ndarray:
        return np.concatenate(self.an_parts) if self.an_parts else np.empty((0, 6), np.int64)

    def take(self, name: str, k: int) -> IntArray:
        buf: IntArray = getattr(self, name)
        return buf[:int(self.cnt[k])]


def _split_point(words: np.ndarray) -> int:
    """Index of a heartbeat near the middle that is not an overflow record's, or 0."""
    mid = words.size // 2
    window = words[mid:mid + (1 << 16)] >> np.uint64(60)
    for j in np.flatnonzero(window == TAG_HEARTBEAT):
        s = mid + int(j)
        if (words[s - 1] >> np.uint64(60)) != TAG_OVERFLOW:
            return s
    return 0


def _decode_chunk(words: np.ndarray, state: np.ndarray) -> Decoded:
    """Decode one chunk with `state` carried in and out. Large inputs are decoded as two
    segments on two threads (split at a heartbeat, which anchors time by itself), then joined
    so the result equals the sequential decode exactly."""
    K = _kernels()
    n = words.size
    split = _split_point(words) if n >= _PARALLEL_MIN_WORDS else 0
    bounds = [(0, split), (split, n)] if split else [(0, n)]
    hists = [np.zeros(256, np.int64) for _ in bounds]
    if split:
        last_hdr = list(_pool().map(lambda k: K.histogram(words, *bounds[k], hists[k]), range(2)))
    else:
        K.histogram(words, 0, n, hists[0])
    segs = [_Segment(h) for h in hists]
    if split and segs[1].n_header:
        # a re-arm in the second half: its header resets history; decode sequentially
        split, bounds, segs = 0, [(0, n)], [_Segment(hists[0] + hists[1])]
    e_cnt = np.sum([sg.n_edge for sg in segs], axis=0)
    a_cnt = np.sum([sg.n_analog for sg in segs], axis=0)
    e_off = np.concatenate(([0], np.cumsum(e_cnt)[:-1])).astype(np.int64)
    a_off = np.concatenate(([0], np.cumsum(a_cnt)[:-1])).astype(np.int64)
    ne, na = int(e_cnt.sum()), int(a_cnt.sum())
    bufs: Buffers = (np.empty(ne, np.int64), np.empty(ne, np.uint8), np.empty(ne, np.uint16),
                     np.empty(na, np.int64), np.empty(na, np.int16))
    outs: list[SegmentOut] = [(e_off.copy(), *bufs[:3], a_off.copy(), *bufs[3:])]
    pos0 = int(state[ST.POS])
    if split:
        st2 = new_state(int(state[ST.HB_PERIOD]))
        st2[ST.POS] = pos0
        if split >= 2 and (words[split - 1] >> np.uint64(60)) == TAG_HEARTBEAT and \
                (words[split - 2] >> np.uint64(60)) == TAG_OVERFLOW:
            # the split heartbeat is the one that waited during an overflow: segment 2 must
            # know the record's heartbeat before it, as the sequential decode does
            raw = np.int64(words[split] & np.uint64(TIMESTAMP_MASK))
            rec = np.int64(words[split - 1] & np.uint64(TIMESTAMP_MASK))
            st2[ST.LAST_HB] = K.extend(raw, rec, 60)
            st2[ST.REC_HB_POS] = pos0 + split - 1
        st2[ST.NDIG], st2[ST.NAN] = _header_context(words, last_hdr[0], state)
        e_lo, a_lo = e_off + segs[0].n_edge, a_off + segs[0].n_analog
        outs.append((e_lo.copy(), *bufs[:3], a_lo.copy(), *bufs[3:]))
        jobs = [(0, 0, split, state), (1, split, n, st2)]
        list(_pool().map(lambda j: segs[j[0]].run(words, j[1], j[2], j[3], outs[j[0]]), jobs))
        st1 = state.copy()
        anomalies = _join(words, split, st1, st2, segs, outs, bufs, state, e_lo, a_lo)
        e_n, a_n = _compact(segs, outs, e_off, a_off, bufs)
    else:
        segs[0].run(words, 0, n, state, outs[0])
        anomalies = segs[0].anomalies()
        e_n, a_n = outs[0][0] - e_off, outs[0][4] - a_off
    state[ST.POS] = pos0 + n
    e_tick, e_level, e_seq, a_tick, a_code = bufs
    ov = np.concatenate([sg.take("ov", 1) for sg in segs])
    hd = np.concatenate([sg.take("hd", 2) for sg in segs])
    # channels listed: those with data, and every channel a header of this chunk declares
    ndig = int(hd[:, 3].max()) if hd.size else 0
    nan_ = int(hd[:, 4].max()) if hd.size else 0
    edges = {}
    for c in range(MAX_CHANNELS):
        if e_n[c] or c < ndig:
            sl = slice(int(e_off[c]), int(e_off[c] + e_n[c]))
            edges[c] = Edges(e_tick[sl], e_level[sl], e_seq[sl])
    analog = {}
    for c in range(MAX_CHANNELS):
        if a_n[c] or c < nan_:
            sl = slice(int(a_off[c]), int(a_off[c] + a_n[c]))
            analog[c] = Samples(a_tick[sl], a_code[sl])
    an_cols = {k: anomalies[:, j].copy() for j, k in enumerate(_ANOMALY_COLS)}
    an_cols["kind"] = an_cols["kind"].astype(np.int8)
    an_cols["channel"] = an_cols["channel"].astype(np.int16)
    return Decoded(
        n_words=n, edges=edges, analog=analog,
        heartbeats=Table({"pos": np.concatenate([sg.take("hb_pos", 0) for sg in segs]),
                          "tick": np.concatenate([sg.take("hb_tick", 0) for sg in segs])}),
        overflows=Table({k: ov[:, j].copy() for j, k in enumerate(
            ("pos", "count", "first_tick", "end_tick"))}),
        headers=Table({k: hd[:, j].copy() for j, k in enumerate(
            ("pos", "major", "minor", "n_digital", "n_analog", "clock_hz"))}),
        invalid=np.concatenate([sg.take("inv", 3) for sg in segs]), anomalies=Table(an_cols))


def _header_context(words: np.ndarray, last: int, state: np.ndarray) -> tuple[int, int]:
    """Channel counts in force after the first segment: those of its last valid header
    (index `last`, -1 for none), else the state's."""
    if last < 0:
        return int(state[ST.NDIG]), int(state[ST.NAN])
    w = int(words[last])
    return (w >> 47) & 0x1F, (w >> 43) & 0xF


def _compact(segs: list[_Segment], outs: list[SegmentOut], e_off: IntArray, a_off: IntArray,
             bufs: Buffers) -> tuple[IntArray, IntArray]:
    """Close the gap left where segment 1 wrote fewer words than pass 1 counted (words of an
    invalid channel); returns the per-channel counts."""
    counts = []
    for first, cnt1, off, arrs in ((0, segs[0].n_edge, e_off, bufs[:3]),
                                   (4, segs[0].n_analog, a_off, bufs[3:])):
        total = np.zeros(MAX_CHANNELS, np.int64)
        for c in range(MAX_CHANNELS):
            n1 = int(outs[0][first][c] - off[c])
            s2 = int(off[c] + cnt1[c])
            n2 = int(outs[1][first][c] - s2)
            if n1 != cnt1[c] and n2:
                for arr in arrs:
                    arr[off[c] + n1:off[c] + n1 + n2] = arr[s2:s2 + n2].copy()
            total[c] = n1 + n2
        counts.append(total)
    return counts[0], counts[1]


def _join(words: WordArray, split: int, st1: IntArray, st2: IntArray, segs: list[_Segment],
          outs: list[SegmentOut], bufs: Buffers, state: IntArray, e_lo: IntArray,
          a_lo: IntArray) -> IntArray:
    """Make two independently decoded segments equal one sequential decode.

    st1 is the state after segment 1, st2 after segment 2 (which started fresh at the split
    heartbeat). Segment 2's ticks move by the 2^60 wraps segment 1 had seen; the checks that
    span the seam (the split heartbeat's jump/stall tests, each channel's first word after the
    split) are added; `state` receives the sequential end state. Segment 2 wrote channel c's
    edges at [e_lo[c], outs[1][0][c]) and its analog samples at [a_lo[c], outs[1][4][c]).
    Returns all anomalies in stream order."""
    K = _kernels()
    e_tick, e_level, e_seq, a_tick, a_code = bufs
    s1, s2 = segs
    e_hi, a_hi = outs[1][0], outs[1][4]
    base = int(st1[ST.POS])
    seam: list[list[int]] = []
    hb_raw = int(words[split] & np.uint64(TIMESTAMP_MASK))
    shift = 0
    if st1[ST.HAS_ANCHOR]:
        a1 = int(st1[ST.ANCHOR])
        hb_ext = int(K.extend(np.int64(a1), np.int64(hb_raw), 60))
        shift = hb_ext - hb_raw
        if hb_ext < a1 - (1 << 32) or hb_ext > a1 + (1 << 32):
            seam.append([5, -1, base + split, a1, hb_ext, 1])
        lhb, per = int(st1[ST.LAST_HB]), int(st1[ST.HB_PERIOD])
        late = 2 * (hb_ext - lhb) > 3 * per
        if per > 0 and lhb != ST.NONE and st1[ST.OVF_SINCE_HB] == 0 and late:
            seam.append([4, -1, base + split, lhb, hb_ext, 0])
    an2 = s2.anomalies()
    if shift:
        for c in range(MAX_CHANNELS):
            e_tick[e_lo[c]:e_hi[c]] += shift
            a_tick[a_lo[c]:a_hi[c]] += shift
        s2.hb_tick[:int(s2.cnt[0])] += shift
        s2.ov[:int(s2.cnt[1]), 2:] += shift
        if an2.size:
            an2[:, 3:5] += shift
    for c in range(MAX_CHANNELS):
        j = int(s2.firsts[c])
        if j >= 0:
            t, sq = int(e_tick[e_lo[c]]), int(e_seq[e_lo[c]])
            last, lseq = int(st1[ST.LAST_EDGE + c]), int(st1[ST.LAST_SEQ + c])
            if t < last:
                seam.append([1, c, base + j, last, t, 1])
            if lseq >= 0 and (sq - lseq - 1) & SEQ_MASK:
                seam.append([3, c, base + j, last, t, (sq - lseq - 1) & SEQ_MASK])
        j = int(s2.firsts[16 + c])
        if j >= 0:
            t, last = int(a_tick[a_lo[c]]), int(st1[ST.LAST_AN + c])
            if t < last:
                seam.append([2, c, base + j, last, t, 1])
    # the sequential end state: segment 2's, shifted; channels it never saw keep segment 1's
    state[:] = st2
    state[ST.POS] = st1[ST.POS]
    for b, none in ((ST.LAST_EDGE, ST.NONE), (ST.LAST_SEQ, -1), (ST.LAST_AN, ST.NONE)):
        for c in range(MAX_CHANNELS):
            if st2[b + c] == none:
                state[b + c] = st1[b + c]
            elif b != ST.LAST_SEQ:
                state[b + c] = st2[b + c] + shift
    state[ST.ANCHOR] = st2[ST.ANCHOR] + shift
    if len(s2.ov) == 1:   # segment 2 held no overflow word: segment 1's record fields stand
        state[ST.POVF_TS], state[ST.POVF_POS] = st1[ST.POVF_TS], st1[ST.POVF_POS]
    if st2[ST.LAST_HB] != ST.NONE:
        state[ST.LAST_HB] = st2[ST.LAST_HB] + shift
    if st2[ST.REC_HB_POS] == -2:   # segment 2 held no overflow record
        state[ST.REC_HB_POS] = st1[ST.REC_HB_POS]
    allan = np.concatenate([s1.anomalies(), np.asarray(seam, np.int64).reshape(-1, 6), an2])
    # sequential order: by word position; a word's seam checks come before its own checks
    return allan[np.argsort(allan[:, 2], kind="stable")]


def decode(words: object, heartbeat_period_ticks: int = 0) -> Decoded:
    """Decode a whole word stream (uint64 array, list of ints, or little-endian bytes).

    Returns per-channel edges and analog samples with full int64 ticks (capture-clock ticks,
    extended across every wrap), heartbeats, overflow records (count and tick range), headers,
    invalid-word positions and anomalies. Give ``heartbeat_period_ticks`` to detect stalls.
    """
    dec = StreamDecoder(heartbeat_period_ticks)
    first = dec.feed(words)
    last = dec.finish()
    return first if last is None else merge([first, last])


class StreamDecoder:
    """Incremental decoder: feed chunks split at any word (or byte) boundary.

    Keeps the time anchor, per-channel history and a pending overflow record across chunks, so
    the concatenation of the chunk results equals :func:`decode` of the whole stream.
    """

    def __init__(self, heartbeat_period_ticks: int = 0) -> None:
        self.state = new_state(heartbeat_period_ticks)
        self._partial = b""

    @property
    def position(self) -> int:
        """Words consumed so far."""
        return int(self.state[ST.POS])

    def feed(self, data: object) -> Decoded:
        """Decode one chunk: uint64 words, or bytes (a trailing partial word is kept)."""
        if isinstance(data, (bytes, bytearray, memoryview)):
            buf = self._partial + bytes(data)
            n = len(buf) // 8
            self._partial = buf[8 * n:]
            words = np.frombuffer(buf[:8 * n], dtype="<u8").astype(np.uint64, copy=False)
        else:
            words = _as_words(data)
        return _decode_chunk(words, self.state)

    def finish(self) -> Decoded | None:
        """Flush: resolve an overflow word left without its heartbeat at the end of the stream,
        and count a trailing partial word as invalid. None if nothing was pending."""
        pending = self.state[ST.POVF_COUNT] >= 0
        partial = len(self._partial) > 0
        if not pending and not partial:
            return None
        # An invalid tag-0 word resolves the pending overflow inside the kernel.
        pos = self.position
        out = _decode_chunk(np.zeros(1, np.uint64), self.state)
        self.state[ST.POS] = pos + (1 if partial else 0)
        self._partial = b""
        inv = out.invalid if partial else out.invalid[:0]
        return Decoded(n_words=1 if partial else 0, edges=out.edges, analog=out.analog,
                       heartbeats=out.heartbeats, overflows=out.overflows, headers=out.headers,
                       invalid=inv, anomalies=out.anomalies)


def merge(parts: list[Decoded]) -> Decoded:
    """Concatenate the results of consecutive chunks into one :class:`Decoded`."""
    chans_e = sorted({c for p in parts for c in p.edges})
    chans_a = sorted({c for p in parts for c in p.analog})

    def cat(arrs: list[np.ndarray], dtype: npt.DTypeLike) -> np.ndarray:
        return np.concatenate(arrs) if arrs else np.empty(0, dtype)

    edges = {c: Edges(*(cat([getattr(p.edges[c], f) for p in parts if c in p.edges], d)
                        for f, d in (("tick", np.int64), ("level", np.uint8), ("seq", np.uint16))))
             for c in chans_e}
    analog = {c: Samples(*(cat([getattr(p.analog[c], f) for p in parts if c in p.analog], d)
                           for f, d in (("tick", np.int64), ("code", np.int16))))
              for c in chans_a}

    def tcat(name: str) -> Table:
        tabs = [getattr(p, name) for p in parts]
        keys = tabs[0].columns.keys()
        return Table({k: np.concatenate([t.columns[k] for t in tabs]) for k in keys})

    return Decoded(n_words=sum(p.n_words for p in parts), edges=edges, analog=analog,
                   heartbeats=tcat("heartbeats"), overflows=tcat("overflows"),
                   headers=tcat("headers"), invalid=cat([p.invalid for p in parts], np.int64),
                   anomalies=tcat("anomalies"))

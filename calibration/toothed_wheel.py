"""Toothed wheels with reference gaps (60-2, 36-2-1, …): numbering every edge, and each present
tooth's angle.

**Numbering.** An interval much longer than its neighbours' (their running median) ends at the
tooth after a gap. The wheel's pattern (``[encoder] teeth``, ``missing_teeth``) says how many
edges lie from each gap to the next; the gaps found are walked in order and each is matched
with the expected one, so every edge of every revolution gets its number ``count = rev·K + k``
(``K`` edges per revolution, ``k`` the present edge within it, 0 = the first edge after the
first gap in position order). Between two gaps the edges count on by one, whatever the speed:
an engine starting or stopping changes the intervals, not their order. A segment with an
extra edge (a spurious transition) drops the edge that split an interval; one with a missed
edge skips a number at its longest interval. Pulses far shorter than the local interval are
glitches, removed (and counted) before anything else. A wheel whose gaps do not come in the
rig file's pattern is refused with one line naming the pattern found.

**Tooth angles.** Within each complete revolution, the shaft angle is the cubic in time
through the starts of this, the previous and the next two revolutions (it follows a changing
speed); it gives each edge's phase and its deviation from the nominal position. With one
sensor reading the wheel, a speed variation that repeats every revolution (an engine's
combustion) is indistinguishable from the wheel's geometry: the low orders (up to
:data:`LOW_ORDERS`) of the pattern are removed, from each revolution, by least squares on the
present edges; what is left (orders above it) is the wheel's tooth-angle pattern, averaged
over the revolutions (those whose pattern stands far out, a speed change faster than the
cubic follows, are left out and counted) with its standard error from the scatter of
two-revolution means. The gaps
are measured locally: at each pass, a cubic in time through the few edges either side of the
gap, with those after it displaced by the unknown excess of the gap; a speed variation along
the revolution does not bias it, and the neighbours' tooth errors enter only through their
mean.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy.ndimage import median_filter

from orbitrig.calibration.errors import EdgeDataError, EstimationError
from orbitrig.fpga.rig import Encoder

__all__ = ["LOW_ORDERS", "WheelEstimate", "WheelNumbering", "WheelPattern", "estimate_wheel",
           "number_edges", "wheel_pattern"]

#: orders of a once-per-revolution speed variation removed from the tooth-angle pattern
LOW_ORDERS = 4
#: an interval shorter than this share of the local interval is a glitch pulse
GLITCH_SHARE = 0.25
#: running-median window (intervals) of the local interval
MEDIAN_WINDOW = 9
#: a revolution whose pattern's RMS distance from the median pattern exceeds this many times
#: the median distance is left out of the tooth-angle average
OUTLIER_FACTOR = 3.0
#: edges each side of a gap in its local fit
GAP_SIDE = 4
#: how far (edges) a gap may sit from where the pattern expects it and still be matched
SLACK = 3


@dataclass(frozen=True)
class WheelPattern:
    """The edges a wheel gives per revolution: ``nominal_deg`` (K) the nominal angle of each
    present edge (0 = the first after the first gap in position order), ``gap_edges`` the
    indices k that end a long interval, ``gap_deg`` their nominal intervals, ``segments``
    the edge count from each gap's edge to the next's, ``pitch_deg`` 360/teeth."""

    teeth: int
    nominal_deg: np.ndarray
    gap_edges: np.ndarray
    gap_deg: np.ndarray
    segments: np.ndarray
    pitch_deg: float
    per_tooth: int

    @property
    def K(self) -> int:
        """Edges per revolution."""
        return int(self.nominal_deg.size)


def wheel_pattern(encoder: Encoder, edge_mode: str) -> WheelPattern:
    """The edge pattern of a toothed wheel read with ``edge_mode`` (rising, falling or both;
    with both, a tooth's two edges are taken half a pitch apart: the duty is measured)."""
    if not encoder.toothed:
        raise EstimationError("the rig's encoder is a multipole ring, not a toothed wheel")
    n = encoder.teeth
    pitch = 360.0 / n
    present = np.asarray(encoder.present_teeth, dtype=np.int64)
    if not encoder.missing_teeth:
        raise EstimationError("[encoder].missing_teeth is empty: a wheel without a reference "
                              "gap has no revolution origin")
    # start at the first present tooth after a missing one, in position order
    after_gap = present[np.isin((present - 1) % n, np.asarray(encoder.missing_teeth))]
    first = int(after_gap.min())
    order = np.argsort((present - first) % n)
    pos = (present[order] - first) % n
    space = np.diff(np.append(pos, n))          # pitches after each present tooth
    if edge_mode == "both":
        nominal: np.ndarray = np.column_stack((pos, pos + 0.5)).reshape(-1) * pitch
        per = 2
        long_before = np.roll(space, 1) > 1       # tooth k follows a gap
        gap_k = np.flatnonzero(long_before) * 2
        gap_deg = (np.roll(space, 1)[long_before] - 0.5) * pitch
    else:
        nominal = pos * pitch
        per = 1
        long_before = np.roll(space, 1) > 1
        gap_k = np.flatnonzero(long_before)
        gap_deg = np.roll(space, 1)[long_before] * pitch
    K = nominal.size
    seg = np.diff(np.append(gap_k, gap_k[0] + K))
    return WheelPattern(teeth=n, nominal_deg=np.asarray(nominal, np.float64), gap_edges=gap_k,
                        gap_deg=gap_deg.astype(np.float64), segments=seg, pitch_deg=pitch,
                        per_tooth=per)


@dataclass
class WheelNumbering:
    """Edge numbers on a toothed wheel: ``keep`` (mask of the input edges that are numbered),
    ``count`` (their numbers, rev·K + k), and what was repaired: ``glitches`` (edges of glitch
    pulses removed), ``extra`` (spurious edges dropped), ``missed`` (edges that never came),
    ``resyncs`` (times the gap pattern was lost and found again), ``unnumbered`` (edges
    outside any matched gap segment)."""

    keep: np.ndarray
    count: np.ndarray
    K: int
    glitches: int = 0
    extra: int = 0
    missed: int = 0
    resyncs: int = 0
    unnumbered: int = 0

    @property
    def revolutions(self) -> int:
        """Revolutions the numbered edges span (complete or not)."""
        if not self.count.size:
            return 0
        return int(self.count[-1] // self.K - self.count[0] // self.K + 1)


def _local(dt: np.ndarray) -> np.ndarray:
    med: np.ndarray = median_filter(dt, size=MEDIAN_WINDOW, mode="nearest")
    return med


def _deglitch(t: np.ndarray, both: bool) -> tuple[np.ndarray, int]:
    """Mask of the edges kept once glitch pulses (intervals < GLITCH_SHARE of the local one)
    are removed: with both edges a pulse's edges (a bounce keeps its first edge), else the
    one of the short interval's two edges whose other interval is the shorter (the spurious
    edge splits a real interval)."""
    keep = np.ones(t.size, bool)
    removed = 0
    for _ in range(4):
        idx = np.flatnonzero(keep)
        dt = np.diff(t[idx])
        if dt.size < MEDIAN_WINDOW:
            break
        short = np.flatnonzero(dt < GLITCH_SHARE * _local(dt))
        if not short.size:
            break
        if both:
            # a run of r short intervals spans r + 1 edges: a pulse (r odd) is dropped whole,
            # a bounce (r even) keeps its first edge, the transition itself
            starts = short[np.concatenate(([True], np.diff(short) > 1))]
            ends = short[np.concatenate((np.diff(short) > 1, [True]))]
            r = ends - starts + 1
            first = np.where(r % 2 == 1, starts, starts + 1)
            lens = ends + 1 - first + 1
            drop = idx[np.repeat(first, lens) + (np.arange(lens.sum())
                                                 - np.repeat(np.cumsum(lens) - lens, lens))]
        else:
            before = dt[np.maximum(short - 1, 0)]
            after = dt[np.minimum(short + 1, dt.size - 1)]
            later = (after < before) | (short == 0)
            drop = np.unique(np.where(later, idx[short + 1], idx[short]))
        keep[drop] = False
        removed += int(drop.size)
    return keep, removed


def number_edges(t: np.ndarray, pattern: WheelPattern, name: str = "sensor") -> WheelNumbering:
    """Number every edge of a toothed wheel (``t`` edge times in s, increasing; see the module
    text). Raises :class:`EdgeDataError` when the gaps do not come in the wheel's pattern."""
    t = np.asarray(t, np.float64)
    K = pattern.K
    if t.size < 2 * K:
        raise EdgeDataError(f"sensor '{name}': {t.size} edges, fewer than two revolutions "
                            f"of the wheel ({2 * K})")
    keep, glitches = _deglitch(t, pattern.per_tooth == 2)
    idx = np.flatnonzero(keep)
    tt = t[idx]
    dt = np.diff(tt)
    ratio = dt / _local(dt)
    # the nominal interval of a gap in units of the normal interval
    normal = pattern.pitch_deg / pattern.per_tooth
    want = pattern.gap_deg / normal
    thresh = 1.0 + 0.5 * (float(want.min()) - 1.0)
    cand = np.flatnonzero(ratio > thresh) + 1            # edges (in tt) ending a long interval
    G = pattern.gap_edges.size
    if cand.size < 2:
        raise EdgeDataError(f"sensor '{name}': no reference gap found in {t.size} edges (no "
                            f"interval longer than {thresh:.2f}x its neighbours'): the wheel is "
                            f"not the rig file's {_describe(pattern)}")
    seg = pattern.segments
    cset = set(int(c) for c in cand)
    UNSET = np.iinfo(np.int64).min
    count = np.full(tt.size, UNSET, np.int64)
    missed = extra = resyncs = 0

    def start_at(i: int) -> int | None:
        """The gap index g whose expected followers best match the candidates after cand[i]."""
        best, best_g = 0, None
        r = ratio[int(cand[i]) - 1]
        near = np.abs(want - r)
        for g in np.flatnonzero(near <= near.min() + 0.25):
            a, hits = int(cand[i]), 0
            for j in range(2 * G):
                a += int(seg[(g + j) % G])
                hits += a in cset
            if hits > best:
                best, best_g = hits, g
        return int(best_g) if best_g is not None and \
            best >= min(2 * G, max(1, (tt.size - int(cand[i])) // K)) * 0.5 else None

    ci = 0
    g0 = None
    while ci < cand.size and g0 is None:
        g0 = start_at(ci)
        ci += 0 if g0 is not None else 1
    if g0 is None:
        found = np.diff(cand[: 2 * G + 1]).tolist()
        raise EdgeDataError(f"sensor '{name}': the gaps come every {found} edges, the rig file's "
                            f"{_describe(pattern)} gives {seg.tolist()}: fix [encoder] teeth "
                            "and missing_teeth" + _reversed_hint(found, seg))
    a, g, c_a = int(cand[ci]), g0, int(pattern.gap_edges[g0])
    first_anchor = a
    # segments from one gap's edge to the next: start edge, end edge, count at start, lost
    s_start: list[np.ndarray] = []
    s_end: list[np.ndarray] = []
    s_c0: list[np.ndarray] = []
    s_lost: list[np.ndarray] = []

    def add(st: Any, en: Any, c0: Any, lost: bool = False) -> None:
        st = np.atleast_1d(np.asarray(st, np.int64))
        s_start.append(st)
        s_end.append(np.atleast_1d(np.asarray(en, np.int64)))
        s_c0.append(np.atleast_1d(np.asarray(c0, np.int64)))
        s_lost.append(np.full(st.size, lost))

    while True:
        # the run of gaps exactly where the pattern puts them, all at once
        k = int(np.searchsorted(cand, a))
        if k < cand.size and cand[k] == a:
            d = np.diff(cand[k:k + 4097])
            exp = seg[(g + np.arange(d.size)) % G]
            p = int(np.argmin(d == exp)) if not np.all(d == exp) else d.size
            if p:
                ends = cand[k + 1:k + 1 + p]
                c0s = c_a + np.concatenate(([0], np.cumsum(exp[:p - 1])))
                add(cand[k:k + p], ends, c0s)
                a, g, c_a = int(ends[-1]), g + p, int(c0s[-1] + exp[p - 1])
                continue
        L = int(seg[g % G])
        target = a + L
        if target >= tt.size:
            add(a, tt.size, c_a)
            break
        hit = None
        for e in range(SLACK + 1):
            for cand_e in (target + e, target - e):
                if cand_e in cset and cand_e > a:
                    hit = cand_e
                    break
            if hit is not None:
                break
        if hit is None:
            # lost: start again at the next candidate that matches the pattern
            add(a, min(a + L, tt.size), c_a, lost=True)
            found_g = None
            k = int(np.searchsorted(cand, a, side="right"))
            while k < cand.size and found_g is None:
                found_g = start_at(k)
                k += 0 if found_g is not None else 1
            if found_g is None:
                break
            resyncs += 1
            b = int(cand[k])
            # whole revolutions between a and b from the elapsed time
            rev_s = (tt[min(a + L, tt.size - 1)] - tt[a]) / L * K if L else 0.0
            n_rev = round((tt[b] - tt[a]) / rev_s) if rev_s > 0 else 0
            a, g = b, found_g
            c_a = (c_a // K + max(n_rev, 1)) * K + int(pattern.gap_edges[found_g])
            continue
        add(a, hit, c_a)
        d_hit = hit - target
        extra += max(d_hit, 0)
        missed += max(-d_hit, 0)
        a, g, c_a = hit, g + 1, c_a + L
    st, en = np.concatenate(s_start), np.concatenate(s_end)
    c0, lost = np.concatenate(s_c0), np.concatenate(s_lost)
    # counts: consecutive inside each segment
    n_in = en - st
    pos = np.arange(int(n_in.sum())) - np.repeat(np.cumsum(n_in) - n_in, n_in)
    count[np.repeat(st, n_in) + pos] = np.repeat(c0, n_in) + pos
    # a segment with extra edges drops those that split an interval, one with missed edges
    # skips at its longest intervals
    drop = np.zeros(tt.size, bool)
    want = np.append(np.diff(c0), n_in[-1])
    for i in np.flatnonzero((n_in != want) & ~lost & (want > 0)):
        s0, s1, n, L = int(st[i]), int(en[i]), int(n_in[i]), int(want[i])
        inner = dt[s0:s1 - 1]                        # the intervals inside the segment
        if n > L:                                    # extra edges: merge the shortest pairs
            pair = inner[:-1] + inner[1:]
            worst = np.argsort(np.minimum(inner[:-1], inner[1:]) / pair)[:n - L] + s0 + 1
            drop[worst] = True
            kept = np.flatnonzero(~drop[s0:s1]) + s0
            count[kept] = c0[i] + np.arange(kept.size)
        else:                                        # missed edges: skip at the longest
            longest = np.argsort(inner)[::-1][:L - n]
            step = np.ones(n, np.int64)
            step[0] = 0
            step[longest + 1] += 1
            count[s0:s1] = c0[i] + np.cumsum(step)
    # the edges before the first gap count back from it
    count[:first_anchor] = count[first_anchor] - np.arange(first_anchor, 0, -1)
    n_seg = max(int(st.size) - 1, 1)
    if extra + missed > max(2, 0.2 * n_seg):
        found = np.diff(cand[: 2 * G + 1]).tolist()
        raise EdgeDataError(f"sensor '{name}': {extra + missed} of {n_seg} gap-to-gap segments "
                            f"do not hold the edges of the rig file's {_describe(pattern)} "
                            f"({seg.tolist()} from gap to gap; the gaps found come every "
                            f"{found}): fix [encoder] teeth and missing_teeth"
                            + _reversed_hint(found, seg))
    numbered = (count != UNSET) & ~drop
    if numbered.any():           # revolution 0 holds the first numbered edge
        count[numbered] -= (count[numbered][0] // K) * K
    out_keep = np.zeros(t.size, bool)
    out_keep[idx[numbered]] = True
    return WheelNumbering(keep=out_keep, count=count[numbered], K=K, glitches=glitches,
                          extra=extra, missed=missed, resyncs=resyncs,
                          unnumbered=int(np.count_nonzero(count == UNSET)))


def _reversed_hint(found: list[int], seg: np.ndarray) -> str:
    """A hint when the gaps come in the rig file's pattern backwards (the wheel turned the
    other way: the numbering follows increasing tooth positions)."""
    G = seg.size
    if G < 2 or len(found) < G:
        return ""
    back = seg[::-1].tolist()
    for r in range(G):
        rot = back[r:] + back[:r]
        if all(found[i] == rot[i % G] for i in range(len(found))):
            return (", or, as the gaps come in its pattern backwards, check that the wheel "
                    "turns towards increasing tooth positions (the numbering needs it)")
    return ""


def _describe(p: WheelPattern) -> str:
    return (f"{p.teeth}-tooth wheel with gaps of {', '.join(f'{g:g}' for g in p.gap_deg)} deg "
            f"({p.K} edges per revolution)")


@dataclass
class WheelEstimate:
    """What the calibration of a toothed wheel measured (angles in degrees).

    ``tooth_deg``: the mean angle of each present edge (from the first edge of the revolution);
    ``pattern_deg``: the tooth-angle pattern (deviation from nominal, orders above
    :data:`LOW_ORDERS`), ``uncertainty_deg`` its standard error per edge; ``gap_deg``: each
    gap as measured, ``gap_nominal_deg`` as the rig file says; ``pitch_deg``: the mean
    tooth pitch; ``revolutions``: complete revolutions used (``rejected``: left out);
    ``speed_rpm``: their mean speed
    range; ``numbering``: how the edges were numbered; ``notes``: what the report must say."""

    name: str
    tooth_deg: np.ndarray
    pattern_deg: np.ndarray
    uncertainty_deg: np.ndarray
    gap_deg: np.ndarray
    gap_nominal_deg: np.ndarray
    pitch_deg: float
    revolutions: int
    speed_rpm: tuple[float, float]
    numbering: WheelNumbering
    notes: list[str] = field(default_factory=list)
    split_half_rms_deg: float = float("nan")
    rejected: int = 0

    @property
    def pattern_rms_deg(self) -> float:
        """RMS of the tooth-angle pattern (orders above :data:`LOW_ORDERS`)."""
        return float(np.sqrt(np.mean(self.pattern_deg ** 2)))

    @property
    def uncertainty_rms_deg(self) -> float:
        """RMS over the edges of the pattern's standard error."""
        return float(np.sqrt(np.mean(self.uncertainty_deg ** 2)))

    def summary(self) -> dict[str, Any]:
        """Plain-data figures (``orbitrig calibrate --json``'s ``wheel``)."""
        n = self.numbering
        return {"sensor": self.name, "gap_deg": [round(float(g), 4) for g in self.gap_deg],
                "gap_nominal_deg": [float(g) for g in self.gap_nominal_deg],
                "pitch_deg": round(self.pitch_deg, 5), "revolutions": self.revolutions,
                "speed_rpm": [round(v, 2) for v in self.speed_rpm],
                "revolutions_rejected": self.rejected,
                "pattern_rms_deg": self.pattern_rms_deg,
                "uncertainty_rms_deg": self.uncertainty_rms_deg,
                "split_half_rms_deg": self.split_half_rms_deg,
                "tooth_deg": [round(float(x), 5) for x in self.tooth_deg],
                "pattern_deg": [round(float(x), 6) for x in self.pattern_deg],
                "uncertainty_deg": [round(float(x), 6) for x in self.uncertainty_deg],
                "edges_per_rev": n.K, "glitches_removed": n.glitches,
                "extra_edges_dropped": n.extra, "missed_edges": n.missed,
                "resyncs": n.resyncs, "unnumbered_edges": n.unnumbered,
                "notes": list(self.notes)}


def _low_order_basis(nominal_deg: np.ndarray) -> np.ndarray:
    a = np.radians(nominal_deg)
    cols = [np.ones_like(a)]
    for k in range(1, LOW_ORDERS + 1):
        cols += [np.cos(k * a), np.sin(k * a)]
    return np.column_stack(cols)


def _rows(t: np.ndarray, count: np.ndarray, K: int) -> tuple[np.ndarray, np.ndarray]:
    """Phase rows (deg) of the complete revolutions and the duration (s) of each.

    Revolution m runs from its first edge's time S_m to S_{m+1}; the shaft angle within it is
    the cubic through (S_{m−1}, −360°), (S_m, 0), (S_{m+1}, 360°), (S_{m+2}, 720°), which
    follows a changing speed (an engine starting) where a straight line from S_m to S_{m+1}
    would bend every revolution's pattern. A revolution is used when all its K edges and the
    four revolution starts are there."""
    c0 = int(-(-count[0] // K)) * K
    rel = count - c0
    ok = rel >= 0
    rel, tt = rel[ok], t[ok]
    n_rev = int(rel[-1] // K) if rel.size else 0
    grid = np.full((n_rev + 1) * K, np.nan)
    inside = rel < grid.size
    grid[rel[inside]] = tt[inside]
    start = grid[0:n_rev * K + 1:K]
    rows = grid[: n_rev * K].reshape(n_rev, K)
    m = np.arange(1, n_rev - 1)                          # revolutions with S_{m−1} .. S_{m+2}
    if not m.size:
        return np.zeros((0, K)), np.zeros(0)
    S = np.column_stack([start[m - 1], start[m], start[m + 1], start[m + 2]])
    R = rows[m]
    full = np.all(np.isfinite(R), axis=1) & np.all(np.isfinite(S), axis=1)
    S, R = S[full], R[full]
    y = np.array([-360.0, 0.0, 360.0, 720.0])
    phase = np.zeros_like(R)
    for i in range(4):                                   # Lagrange form of the cubic
        w = np.ones_like(R)
        for j in range(4):
            if j != i:
                w *= (R - S[:, j:j + 1]) / (S[:, i:i + 1] - S[:, j:j + 1])
        phase += y[i] * w
    return phase, S[:, 2] - S[:, 1]


def _gap(t: np.ndarray, count: np.ndarray, pat: WheelPattern, k: int) -> float:
    """The gap ending at edge ``k`` (deg), mean over its passes: in each, a cubic in time
    through the :data:`GAP_SIDE` edges each side (at their nominal angles) with the edges after
    the gap displaced by the unknown δ; the gap is its nominal size plus δ."""
    K = pat.K
    c0 = int(count[0])
    grid = np.full(int(count[-1]) - c0 + 1, np.nan)
    grid[count - c0] = t
    j = np.arange(-GAP_SIDE, GAP_SIDE)                  # edges k−GAP_SIDE .. k+GAP_SIDE−1
    nom = pat.nominal_deg[(k + j) % K] + 360.0 * ((k + j) // K)
    first = (k - c0) % K
    ends = np.arange(first, grid.size, K)               # grid index of each pass's edge k
    ends = ends[(ends - GAP_SIDE >= 0) & (ends + GAP_SIDE <= grid.size)]
    nominal_gap = float(pat.gap_deg[list(pat.gap_edges).index(k)])
    if not ends.size:
        return nominal_gap
    tt = grid[ends[:, None] + j[None, :]]
    tt = tt[np.all(np.isfinite(tt), axis=1)]
    if not tt.shape[0]:
        return nominal_gap
    mid = 0.5 * (tt[:, GAP_SIDE - 1] + tt[:, GAP_SIDE])
    span = tt[:, -1] - tt[:, 0]
    x = (tt - mid[:, None]) / span[:, None]
    after = np.broadcast_to(-(j >= 0).astype(np.float64), x.shape)
    X = np.stack((np.ones_like(x), x, x ** 2, x ** 3, after), axis=2)    # passes × edges × 5
    A = np.einsum("rij,rik->rjk", X, X)
    rhs = np.einsum("rij,i->rj", X, nom)
    delta = np.linalg.solve(A, rhs[..., None])[:, 4, 0]
    return nominal_gap + float(delta.mean())


def _standard_error(rows: np.ndarray) -> np.ndarray:
    """Standard error of the mean of revolution rows: from the scatter of two-revolution means
    (a variation that alternates between consecutive revolutions, as a four-stroke engine's
    two-revolution cycle does, cancels in each pair and is no error of the mean), or of the
    rows themselves when fewer than 6 revolutions."""
    M = rows.shape[0]
    if M < 6:
        return np.asarray(rows.std(axis=0, ddof=1) / math.sqrt(M), np.float64)
    pairs = 0.5 * (rows[0:M - 1:2] + rows[1:M:2])
    return np.asarray(pairs.std(axis=0, ddof=1) / math.sqrt(pairs.shape[0]), np.float64)


def estimate_wheel(name: str, t: np.ndarray, encoder: Encoder, edge_mode: str,
                   n_sensors: int = 1) -> WheelEstimate:
    """Number a toothed wheel's edges (``t`` s, increasing) and estimate each present edge's
    angle, the gaps and the pitch (see the module text). ``n_sensors``: how many sensors read
    the wheel (with one, the report says that a once-per-revolution speed variation cannot be
    told from the wheel's geometry)."""
    pat = wheel_pattern(encoder, edge_mode)
    num = number_edges(t, pat, name)
    tk = np.asarray(t, np.float64)[num.keep]
    phase, dur = _rows(tk, num.count, pat.K)
    M = phase.shape[0]
    if M < 2:
        raise EstimationError(f"sensor '{name}': {M} complete revolutions of the wheel; a tooth "
                              "pattern needs at least 2")
    dev = phase - pat.nominal_deg[None, :]
    B = _low_order_basis(pat.nominal_deg)
    proj = B @ np.linalg.lstsq(B, dev.T, rcond=None)[0]
    high = dev - proj.T
    # a revolution whose speed changed faster than the cubic through the revolution starts
    # follows (an engine catching) stands out from the others: left out
    spread = np.sqrt(np.mean((high - np.median(high, axis=0)) ** 2, axis=1))
    calm = spread <= OUTLIER_FACTOR * np.median(spread) + 1e-12
    rejected = int(M - calm.sum())
    high, dev, dur, M = high[calm], dev[calm], dur[calm], int(calm.sum())
    pattern = high.mean(axis=0)
    se = _standard_error(high)
    half = M // 2
    split = float("nan")
    if half >= 2:
        d = high[:half].mean(axis=0) - high[half:2 * half].mean(axis=0)
        split = float(np.sqrt(np.mean(d ** 2)))
    gaps = [_gap(tk, num.count, pat, int(k)) for k in pat.gap_edges]
    mean_dev = dev.mean(axis=0)
    tooth = pat.nominal_deg + mean_dev
    if pat.per_tooth == 2:
        lead = tooth[0::2]
    else:
        lead = tooth
    pos = np.rint(pat.nominal_deg[:: pat.per_tooth] / pat.pitch_deg).astype(np.int64)
    adj = np.flatnonzero(np.diff(pos) == 1)
    pitch = float(np.mean(np.diff(lead)[adj])) if adj.size else pat.pitch_deg
    rpm = 60.0 / dur
    notes = []
    if n_sensors == 1:
        notes.append(f"one sensor reads the wheel: a speed variation that repeats every "
                     f"revolution cannot be told from the wheel's geometry, so orders up to "
                     f"{LOW_ORDERS} are removed from the tooth-angle pattern")
    else:
        notes.append(f"each sensor's tooth pattern is estimated alone, so orders up to "
                     f"{LOW_ORDERS} (where a speed variation that repeats every revolution "
                     "lies) are removed from it")
    n = num
    if rejected:
        notes.append(f"{rejected} revolutions left out of the tooth pattern (their speed "
                     "changed faster than the revolution-start cubic follows)")
    if n.glitches or n.extra or n.missed or n.resyncs:
        notes.append(f"{n.glitches} glitch edges removed, {n.extra} spurious edges dropped, "
                     f"{n.missed} missed edges skipped, {n.resyncs} re-synchronisations")
    return WheelEstimate(name=name, tooth_deg=tooth, pattern_deg=pattern, uncertainty_deg=se,
                         gap_deg=np.asarray(gaps), gap_nominal_deg=pat.gap_deg,
                         pitch_deg=pitch, revolutions=M,
                         speed_rpm=(float(rpm.min()), float(rpm.max())), numbering=num,
                         notes=notes, split_half_rms_deg=split, rejected=rejected)

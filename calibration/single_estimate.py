"""The single estimator's combination step: each sensor alone, its correction is the
synchronous average of its residual over its complete revolutions, without orders 0 and 1
(:mod:`orbitrig.calibration.signature` runs the backfitting around it)."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from orbitrig.calibration.revolution_average import (
    Combined,
    Revolutions,
    per_revolution,
    weighted_se,
)
from orbitrig.calibration.sensor_track import Track
from orbitrig.calibration.spectral import irfft_rows, rfft_rows


def combine_single(tracks: Sequence[Track], revs: Revolutions) -> Combined:
    """Each track's correction (count space, rad per edge): the weighted synchronous average
    of its residual over its complete revolutions without orders 0 and 1; the uncertainties
    from the scatter of those revolutions."""
    cs, pending = [], []
    for tr, rows, w in zip(tracks, revs.rows, revs.weights):
        N = tr.src.edges_per_rev
        f = rfft_rows(per_revolution(tr.resid, rows, N))
        f[:, :2] = 0.0
        c = irfft_rows(np.einsum("m,mn->n", w, f) / w.sum(), N)
        cs.append(c)
        pending.append((f, c, w, N))
    return cs, lambda: [weighted_se(irfft_rows(f, N), c, w) for f, c, w, N in pending]

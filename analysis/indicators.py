"""Fault-severity indicators (paper §4.8–4.9): the PCA ellipse of the orbit (Eq. 18,
L = √(2λ)) and the spectral indicator I = Σ_k log(1 + (S_k⁺ + S_k⁻)/2) at the fault harmonics."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from orbitrig.analysis import kernels
from orbitrig.analysis.errors import SignalError
from orbitrig.analysis.order_spectrum import OrderSpectrum

#: energies enter the spectral indicator in this unit (m²): 1 µm². The paper does not state its
#: unit; log(1 + S) only discriminates when S is O(1), which µm² gives for micrometre orbits.
ENERGY_UNIT_M2 = 1e-12


#: the projection's skewness above which the larger excursions have a side: a defect's
#: rectangular pulses of duty D give (1 − 2D)/√(D(1 − D)), 1.2 at D = 0.24 and 0 at D = 0.5,
#: where pulses and gaps are alike (measured on the emulator: 1.3–2.0 for the 1.8 and 2.8 mm
#: defects, below 0.1 for the 6 mm one and for healthy bearings)
SIDED_SKEWNESS = 0.5


@dataclass
class Ellipse:
    """PCA of orbit points: eigenvalues of the covariance R = XᵀX/N (m²), the semi-axes
    √(2λ) (m; the semi-axes of the ellipse fitted to the points in the least-squares sense,
    §4.9), and the major axis (rad, in the sensors' frame). ``axis_rad`` is the axis folded to
    [0, π): for a defect, the axis through it. ``direction_rad`` is the half of that axis on
    which the orbit makes its larger excursions (the sign of the projection's skewness, which is
    ``skewness`` ≥ 0): a defect's pulses move the shaft one way along the axis, towards the
    defect or away from it depending on which ring carries the defect and which ring the shaft
    carries (docs/explanation/diagnosis-chain.md); below :data:`SIDED_SKEWNESS` that half is a
    coin toss."""

    lambda_max: float
    lambda_min: float
    direction_rad: float
    axis_rad: float
    skewness: float

    @property
    def semi_major_axis_m(self) -> float:
        """L = √(2 λ_max) (m)."""
        return math.sqrt(2 * self.lambda_max)

    @property
    def semi_minor_axis_m(self) -> float:
        """√(2 λ_min) (m)."""
        return math.sqrt(2 * max(self.lambda_min, 0.0))

    @property
    def direction_deg(self) -> float:
        """``direction_rad`` in degrees, 0..360."""
        return math.degrees(self.direction_rad) % 360.0

    @property
    def axis_deg(self) -> float:
        """``axis_rad`` in degrees, 0..180."""
        return math.degrees(self.axis_rad) % 180.0

    @property
    def sided(self) -> bool:
        """True when the larger excursions clearly lie on one side (``direction_rad``)."""
        return self.skewness >= SIDED_SKEWNESS


def pca_ellipse(x: np.ndarray, y: np.ndarray) -> Ellipse:
    """PCA ellipse of orbit points (x, y in m), Eq. 18. The points are centred first (the paper's
    signals are already zero-mean residuals; centring makes that explicit)."""
    x = np.asarray(x, dtype=float)
    y = np.asarray(y, dtype=float)
    if x.shape != y.shape or x.size < 3:
        raise SignalError(f"PCA needs matching x and y with >= 3 points, got {x.shape} and "
                          f"{y.shape}")
    # one compiled pass for the covariance, one for the projection's moments (strided views,
    # e.g. the parts of a complex orbit, need no copies)
    x, y = x.reshape(-1), y.reshape(-1)
    mx, my, sxx, syy, sxy = kernels.second_moments(x, y)
    cov = np.array([[sxx, sxy], [sxy, syy]])
    w, v = np.linalg.eigh(cov)
    major = v[:, 1]
    sd, m3 = kernels.projection_moments(x, y, mx, my, float(major[0]), float(major[1]))
    skew = float(m3 / sd ** 3) if sd > 0 else 0.0
    if skew < 0:
        major = -major
        skew = -skew
    direction = math.atan2(major[1], major[0]) % (2 * math.pi)
    return Ellipse(lambda_max=float(w[1]), lambda_min=float(w[0]), direction_rad=direction,
                   axis_rad=direction % math.pi, skewness=skew)


@dataclass
class SpectralIndicator:
    """I = Σ_k log(1 + (S_k⁺ + S_k⁻)/2) with S in units of ``energy_unit_m2``.

    ``harmonics`` rows (k, S_k⁺, S_k⁻) in m²: the PSD integrated over ±``halfwidth`` orders
    around +k·f̂0 and −k·f̂0."""

    value: float
    harmonics: list[tuple[int, float, float]]
    fault_order: float
    halfwidth: float
    energy_unit_m2: float = ENERGY_UNIT_M2

    def terms(self) -> list[float]:
        """log(1 + (S⁺ + S⁻)/2) per harmonic (the summands of I)."""
        u = self.energy_unit_m2
        return [math.log1p((sp + sm) / 2 / u) for _, sp, sm in self.harmonics]


def spectral_indicator(spectrum: OrderSpectrum, fault_order: float,
                       harmonics: Sequence[int] = range(2, 11), halfwidth: float | None = None,
                       energy_unit_m2: float = ENERGY_UNIT_M2) -> SpectralIndicator:
    """Spectral indicator of Fig. 25 from the Welch PSD of the complex orbit X + iY.

    ``harmonics`` default 2..10 (the paper discards the fundamental, Fig. 24); ``halfwidth``
    (orders) defaults to two PSD bins, the main lobe of the Hann window."""
    hw = 2 * spectrum.resolution if halfwidth is None else float(halfwidth)
    rows = []
    for k in harmonics:
        sp = spectrum.band_energy(k * fault_order, hw)
        sm = spectrum.band_energy(-k * fault_order, hw)
        rows.append((int(k), sp, sm))
    ind = SpectralIndicator(value=0.0, harmonics=rows, fault_order=float(fault_order),
                            halfwidth=hw, energy_unit_m2=energy_unit_m2)
    ind.value = float(sum(ind.terms()))
    return ind

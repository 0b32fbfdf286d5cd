"""The multipole magnetic encoder ring and its signature (paper section 4.5, Fig. 17a).

The ring carries ``2·pole_pairs`` poles around the shaft. An ideal ring shows a magnetic field
whose direction, at the ring's material angle α (rad, fixed to the ring), is ``pole_pairs·α``
(electrical angle per pole pair). A real ring is imperfect in three ways, all fixed to the ring
and therefore seen by every sensor:

* **pitch errors**: pole boundary j (nominally at ``j·π/pole_pairs``) sits at ``b_j + e_j``;
  the ``e_j`` are seeded normal draws with zero mean, scaled to exactly ``signature_rms_rad``
  RMS. The field at the true boundary looks like the nominal boundary, so the field-angle error
  there is ``−e_j``; between boundaries it is the periodic Catmull–Rom spline through those
  values (C¹, one cubic per pole);
* **field distortion within each pole**: harmonics of the pole frequency,
  ``Σ_h a_h sin(h·2P·α + φ_h)`` (amplitudes ``distortion_rad``, seeded phases) — the
  "high-frequency oscillations due to the distortion of the magnetic field for each pole" of
  Fig. 17a;
* **eccentricity**: the ring's magnetic centre is off the shaft axis by ``eccentricity_m`` in
  the ring direction ``eccentricity_deg``; it moves the ring relative to the sensors once per
  revolution, which the sensor geometry (``orbitrig.sim.sensor``) turns into a once-per-revolution
  angle error, different for each sensor.

The first two form σ(α), the ring's **field-angle error**: a sensor reading material angle α
sees the field of angle ``pole_pairs·(α + σ(α))``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from orbitrig.sim.errors import ModelError

#: defaults (assumptions, no source gives them for the paper's ring; see
#: docs/reference/scenario-file.md)
DEFAULT_SIGNATURE_RMS_RAD = 3e-4      # ≈ 0.017°, 0.6 % of a 48-pole-pair pole pitch
DEFAULT_DISTORTION_RAD = (1.5e-4, 0.5e-4)
DEFAULT_ECCENTRICITY_M = 5e-6


@dataclass(frozen=True)
class Ring:
    """An encoder ring with its fixed signature. Angles in rad, lengths in m."""

    pole_pairs: int
    radius_m: float
    pitch_errors: np.ndarray            # e_j (rad), one per pole boundary (2·pole_pairs)
    distortion_amp: np.ndarray          # a_h (rad), harmonic h = 1.. of the pole frequency
    distortion_phase: np.ndarray        # φ_h (rad)
    eccentricity_m: float = 0.0
    eccentricity_rad: float = 0.0

    @classmethod
    def build(cls, pole_pairs: int, radius_m: float, *, signature_rms_rad: float =
              DEFAULT_SIGNATURE_RMS_RAD, distortion_rad: tuple[float, ...] | list[float] =
              DEFAULT_DISTORTION_RAD, eccentricity_m: float = DEFAULT_ECCENTRICITY_M,
              eccentricity_deg: float = 0.0, seed: int = 0) -> Ring:
        """A ring whose pitch errors and distortion phases are drawn from ``seed``.

        ``signature_rms_rad``: RMS of the pole-boundary displacements (rad); ``distortion_rad``:
        amplitudes of the within-pole harmonics (rad); ``eccentricity_m``/``_deg``: offset of
        the ring's magnetic centre from the shaft axis and its direction on the ring."""
        if pole_pairs < 1:
            raise ModelError(f"encoder: pole_pairs must be >= 1, got {pole_pairs}")
        if not radius_m > 0:
            raise ModelError(f"encoder: radius_m must be > 0, got {radius_m}")
        if signature_rms_rad < 0 or any(a < 0 for a in distortion_rad) or eccentricity_m < 0:
            raise ModelError("encoder: signature_rms_rad, distortion_rad and eccentricity_m "
                             "must be >= 0")
        if eccentricity_m >= 0.1 * radius_m:
            raise ModelError(f"encoder: eccentricity_m {eccentricity_m} is not small against "
                             f"radius_m {radius_m}")
        rng = np.random.default_rng([int(seed) & 0xFFFFFFFF, 0x52494E47])  # "RING"
        e = rng.standard_normal(2 * pole_pairs)
        e -= e.mean()                      # a common shift is a rotation, not an error
        rms = float(np.sqrt(np.mean(e * e)))
        e = e * (signature_rms_rad / rms) if rms > 0 else np.zeros_like(e)
        amp = np.asarray(distortion_rad, dtype=np.float64).reshape(-1)
        phase = rng.uniform(0.0, 2 * np.pi, amp.size)
        return cls(int(pole_pairs), float(radius_m), e, amp, phase, float(eccentricity_m),
                   math.radians(eccentricity_deg))

    @property
    def n_poles(self) -> int:
        """Poles on the ring (2 per pole pair)."""
        return 2 * self.pole_pairs

    def field_error(self, alpha: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """σ(α) and dσ/dα at material angles ``alpha`` (rad): the field-angle error of the
        ring (pitch errors + within-pole distortion), periodic in one revolution."""
        a = np.asarray(alpha, dtype=np.float64)
        n = self.n_poles
        pitch = 2 * np.pi / n
        u = np.mod(a, 2 * np.pi) / pitch
        j = np.floor(u).astype(np.int64)
        f = u - j
        v = -self.pitch_errors
        p0, p1, p2, p3 = (v[(j + k) % n] for k in (-1, 0, 1, 2))
        # uniform Catmull-Rom: C1, passes through −e_j at each boundary
        c1 = 0.5 * (p2 - p0)
        c2 = 0.5 * (2 * p0 - 5 * p1 + 4 * p2 - p3)
        c3 = 0.5 * (-p0 + 3 * p1 - 3 * p2 + p3)
        s = p1 + f * (c1 + f * (c2 + f * c3))
        ds = (c1 + f * (2 * c2 + 3 * f * c3)) / pitch
        for h, (amp, ph) in enumerate(zip(self.distortion_amp, self.distortion_phase), start=1):
            k = h * n
            s = s + amp * np.sin(k * a + ph)
            ds = ds + amp * k * np.cos(k * a + ph)
        return s, ds

    def describe(self) -> dict:
        """Plain numbers for the truth attributes of a recording."""
        return {"pole_pairs": self.pole_pairs, "radius_m": self.radius_m,
                "pitch_error_rms_rad": float(np.sqrt(np.mean(self.pitch_errors ** 2))),
                "distortion_rad": [float(a) for a in self.distortion_amp],
                "eccentricity_m": self.eccentricity_m,
                "eccentricity_deg": math.degrees(self.eccentricity_rad)}


@dataclass(frozen=True)
class ToothedWheel:
    """A toothed wheel with reference gaps (60-2, 36-2-1, …) read by one sensor.

    ``teeth`` positions at ``2π/teeth``; those in ``missing`` carry no tooth. Each present
    tooth's leading edge sits at its position plus ``lead_errors`` (rad, seeded normal draws of
    ``tooth_error_rms_rad`` RMS), its trailing edge ``duty`` of a pitch later plus
    ``trail_errors``. Edges are the sensor line's transitions: rising at the leading, falling at
    the trailing edge of each tooth."""

    teeth: int
    missing: tuple[int, ...]
    lead_errors: np.ndarray
    trail_errors: np.ndarray
    duty: float = 0.5

    @classmethod
    def build(cls, teeth: int, missing: tuple[int, ...] | list[int], *,
              tooth_error_rms_rad: float = 2e-4, duty: float = 0.5, seed: int = 0
              ) -> ToothedWheel:
        """A wheel whose tooth errors are drawn from ``seed`` (``tooth_error_rms_rad`` RMS)."""
        miss = tuple(sorted(int(i) for i in missing))
        if teeth < 2 or any(not 0 <= i < teeth for i in miss) or len(set(miss)) != len(miss):
            raise ModelError(f"toothed wheel: teeth >= 2 and distinct missing positions "
                             f"0..{teeth - 1} required, got {teeth}, {list(miss)}")
        if not 0.1 <= duty <= 0.9 or tooth_error_rms_rad < 0:
            raise ModelError("toothed wheel: duty 0.1..0.9 and tooth_error_rms_rad >= 0")
        rng = np.random.default_rng([int(seed) & 0xFFFFFFFF, 0x544F4F54])   # "TOOT"
        lead = rng.standard_normal(teeth) * tooth_error_rms_rad
        trail = rng.standard_normal(teeth) * tooth_error_rms_rad
        gone = np.isin(np.arange(teeth), miss)
        lead[gone] = trail[gone] = 0.0
        return cls(int(teeth), miss, lead, trail, float(duty))

    def edge_angles(self, edge_mode: str = "falling") -> tuple[np.ndarray, np.ndarray]:
        """Angles (rad, in one revolution, increasing) of the edges and the line's level
        after each (1 rising, 0 falling) for ``edge_mode`` rising, falling or both."""
        pitch = 2 * np.pi / self.teeth
        present = np.setdiff1d(np.arange(self.teeth), np.asarray(self.missing, np.int64))
        rise = present * pitch + self.lead_errors[present]
        fall = (present + self.duty) * pitch + self.trail_errors[present]
        if edge_mode == "rising":
            return rise, np.ones(rise.size, np.uint8)
        if edge_mode == "falling":
            return fall, np.zeros(fall.size, np.uint8)
        if edge_mode != "both":
            raise ModelError(f"edge_mode '{edge_mode}': use rising, falling or both")
        ang = np.column_stack((rise, fall)).reshape(-1)
        return ang, np.tile(np.array([1, 0], np.uint8), present.size)

    def edge_times(self, t: np.ndarray, theta: np.ndarray, edge_mode: str = "falling"
                   ) -> tuple[np.ndarray, np.ndarray]:
        """Edge times (s) and levels for a shaft turning by ``theta`` (rad, increasing) at
        the times ``t`` (s; the motion is interpolated linearly between them: sample it
        finely)."""
        th = np.asarray(theta, np.float64)
        if th.size < 2 or np.any(np.diff(th) <= 0):
            raise ModelError("toothed wheel: theta must increase (the shaft turns one way)")
        ang, lvl = self.edge_angles(edge_mode)
        r0, r1 = int(th[0] // (2 * np.pi)), int(th[-1] // (2 * np.pi)) + 1
        revs = np.arange(r0, r1 + 1)
        allang = (revs[:, None] * 2 * np.pi + ang[None, :]).reshape(-1)
        levels = np.tile(lvl, revs.size)
        inside = (allang >= th[0]) & (allang <= th[-1])
        return np.interp(allang[inside], th, np.asarray(t, np.float64)), levels[inside]

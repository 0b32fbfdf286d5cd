"""The options of the analysis pipeline (:mod:`orbitrig.host.pipeline`): frozen dataclasses with
the defaults of the ``orbitrig`` commands, checked when made (a malformed value is a
:class:`~orbitrig.host.errors.UsageError` naming the option), and read from the strings a
command line or a campaign manifest holds (:meth:`DiagnosisOptions.from_mapping`,
:meth:`OrbitOptions.from_mapping`)."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, fields
from typing import TYPE_CHECKING, Any

from orbitrig.fpga.rig import Bearing, Rig
from orbitrig.host.errors import UsageError

if TYPE_CHECKING:
    from orbitrig.analysis.diagnosis import Settings

__all__ = ["CalibrationOptions", "DiagnosisOptions", "OrbitOptions", "parse_band",
           "parse_harmonics"]


@dataclass(frozen=True)
class CalibrationOptions:
    """Options of the signature estimate (``orbitrig calibrate``).

    ``method``: ``"joint"`` (all sensors together, needs two or more) or ``"single"``; None
    takes joint where there are two or more sensors. ``direction``: +1/−1 or None (from the
    sensor layout). ``knots_per_rev``: spline knots per revolution of the speed fit (None: the
    estimator's default). ``window``: ``"rect"`` or ``"hann"`` weights of the revolutions."""

    method: str | None = "joint"
    direction: int | None = None
    knots_per_rev: float | None = None
    window: str = "rect"
    check_period: bool = True


@dataclass(frozen=True)
class OrbitOptions:
    """How the orbit is reconstructed (``orbitrig orbit``'s options).

    ``exact``: solve Eq. 11 exactly instead of the small-displacement Eq. 17;
    ``interpolation``: ``"cubic"`` or ``"pchip"`` onto the common time base; ``rate_hz``: its
    rate (None: the fastest edge rate); ``ignore_serial``: apply a table made on another
    encoder serial."""

    exact: bool = False
    interpolation: str = "cubic"
    rate_hz: float | None = None
    ignore_serial: bool = False

    @classmethod
    def from_mapping(cls, values: Mapping[str, Any]) -> OrbitOptions:
        """The orbit options among a manifest's ``[diagnosis]`` values (``exact``,
        ``interpolation``, ``rate``, ``ignore_serial``); other keys are ignored."""
        return cls(exact=bool(values.get("exact", False)),
                   interpolation=str(values.get("interpolation", "cubic")),
                   rate_hz=None if values.get("rate") is None else float(values["rate"]),
                   ignore_serial=bool(values.get("ignore_serial", False)))

    def __post_init__(self) -> None:
        if self.interpolation not in ("cubic", "pchip"):
            raise UsageError(f"interpolation {self.interpolation!r}: cubic or pchip")
        if self.rate_hz is not None and not self.rate_hz > 0:
            raise UsageError(f"rate {self.rate_hz}: the time base's rate must be > 0 Hz")


def parse_band(text: str, option: str) -> tuple[float, float]:
    """A band ``LO:HI`` in Hz; ``option`` names where it came from in the error."""
    try:
        lo, hi = (float(x) for x in str(text).split(":"))
    except ValueError:
        raise UsageError(f"{option} {text!r}: give a band as LO:HI in Hz, e.g. 380:460") from None
    if not 0 < lo < hi:
        raise UsageError(f"{option} {text!r}: need 0 < LO < HI")
    return lo, hi


def parse_harmonics(text: str, option: str = "--harmonics") -> tuple[int, ...]:
    """Harmonic numbers from ``2-10`` or ``2,3,5``."""
    try:
        if "-" in text:
            a, b = (int(x) for x in text.split("-"))
            ks = tuple(range(a, b + 1))
        else:
            ks = tuple(int(x) for x in text.split(","))
    except ValueError:
        raise UsageError(f"{option} {text!r}: give a range like 2-10 or a list like 2,3,5") \
            from None
    if not ks or min(ks) < 1:
        raise UsageError(f"{option} {text!r}: harmonics are whole numbers >= 1")
    return ks


@dataclass(frozen=True)
class DiagnosisOptions:
    """Options of the diagnosis chain (``orbitrig diagnose``'s), with its defaults.

    ``bearing``: the ``[[bearing]]`` to diagnose (None: the rig's test bearing); ``ring``:
    ``"inner"``/``"outer"`` (None: the bearing's stationary ring); ``fault_order``: the
    theoretical fault order (None: from the geometry); ``search_halfwidth``: the search's
    half-width δ in orders (None: 3 % of the fault order); ``fault_method``: ``"comb"`` or a
    harmonic number K; ``harmonics``: the harmonics summed in I; ``samples_per_rev``: the angle
    grid (None: the edge density); ``segment_revs``: Welch segment length (revolutions);
    ``probe_notch``: ``"auto"``, ``()`` (none) or bands (Hz); ``orbit_notch``: bands removed
    from the angle-sensor orbit (Hz); ``use_probes``: diagnose the probes too;
    ``envelope_band``: the accelerometers' demodulation band (Hz; None: the kurtogram's);
    ``use_envelope``: run the envelope diagnosis of the accelerometers."""

    bearing: str | None = None
    ring: str | None = None
    fault_order: float | None = None
    search_halfwidth: float | None = None
    fault_method: str | int = "comb"
    harmonics: tuple[int, ...] = tuple(range(2, 11))
    samples_per_rev: int | None = None
    segment_revs: float = 16.0
    probe_notch: str | tuple[tuple[float, float], ...] = "auto"
    orbit_notch: tuple[tuple[float, float], ...] = ()
    use_probes: bool = True
    envelope_band: tuple[float, float] | None = None
    use_envelope: bool = True

    def __post_init__(self) -> None:
        if self.ring not in (None, "inner", "outer"):
            raise UsageError(f"--ring {self.ring!r}: inner or outer")
        if self.fault_order is not None and not self.fault_order > 0:
            raise UsageError(f"--fault-order {self.fault_order}: must be > 0")
        if isinstance(self.fault_method, str) and self.fault_method != "comb":
            raise UsageError(f"--fault-method {self.fault_method!r}: comb or a harmonic number")
        if isinstance(self.probe_notch, str) and self.probe_notch != "auto":
            raise UsageError(f"--probe-notch {self.probe_notch!r}: auto, none or LO:HI bands")

    @classmethod
    def from_mapping(cls, values: Mapping[str, Any], names: str = "options"
                     ) -> DiagnosisOptions:
        """Options from the strings of a command line or a manifest's ``[diagnosis]``:
        ``harmonics`` ``"2-10"``, ``probe_notch``/``orbit_notch`` lists of ``"LO:HI"`` (or
        ``["auto"]``/``["none"]``), ``fault_method`` ``"comb"`` or a harmonic number,
        ``no_probes``; keys that are not diagnosis options are ignored (the orbit's).
        ``names``: how errors name a value, ``"options"`` (``--orbit-notch``) or ``"keys"``
        (``orbit_notch``)."""
        def label(k: str) -> str:
            return k if names == "keys" else "--" + k.replace("_", "-")

        kw: dict[str, Any] = {}
        known = {f.name for f in fields(cls)}
        for k, v in values.items():
            if v is None:
                continue
            if k == "harmonics":
                kw[k] = tuple(v) if isinstance(v, (tuple, list)) else \
                    parse_harmonics(str(v), label(k))
            elif k == "fault_method":
                m: str | int = v if isinstance(v, int) else str(v)
                if m != "comb" and not isinstance(m, int):
                    try:
                        m = int(m)
                    except ValueError:
                        raise UsageError(f"{label(k)} {v!r}: comb or a harmonic number") \
                            from None
                kw[k] = m
            elif k in ("probe_notch", "orbit_notch"):
                items = [v] if isinstance(v, str) else list(v)
                if k == "probe_notch" and items in ([], ["auto"]):
                    kw[k] = "auto"
                elif k == "probe_notch" and items == ["none"]:
                    kw[k] = ()
                else:
                    kw[k] = tuple(parse_band(x, label(k)) for x in items)
            elif k == "no_probes":
                kw["use_probes"] = not v
            elif k == "no_envelope":
                kw["use_envelope"] = not v
            elif k == "envelope_band":
                kw[k] = tuple(v) if isinstance(v, (tuple, list)) else parse_band(str(v),
                                                                                  label(k))
            elif k in known:
                kw[k] = v
        return cls(**kw)

    def bearing_of(self, rig: Rig) -> Bearing:
        """The bearing these options diagnose on ``rig``."""
        if self.bearing:
            for b in rig.bearings:
                if b.name == self.bearing:
                    return b
            raise UsageError(f"--bearing {self.bearing}: the rig has no [[bearing]] of that "
                             f"name (has: {', '.join(b.name for b in rig.bearings) or 'none'})")
        test = rig.test_bearing()
        if test is None:
            raise UsageError(f"{rig.source}: no [[bearing]] with role = \"test\"; pass "
                             "--bearing NAME")
        return test

    def settings(self, rig: Rig) -> tuple[Settings, Bearing, str]:
        """The analysis settings for ``rig``; also the bearing and the ring."""
        from orbitrig.analysis.diagnosis import Settings

        b = self.bearing_of(rig)
        ring = self.ring or ("inner" if b.rotating_ring == "outer" else "outer")
        f0 = self.fault_order if self.fault_order is not None else b.fault_order(ring)
        if not f0 > 0:
            raise UsageError(f"--fault-order {f0}: must be > 0")
        s = Settings(fault_order=f0, n_elements=b.n_elements,
                     samples_per_rev=self.samples_per_rev,
                     search_halfwidth=self.search_halfwidth, fault_method=self.fault_method,
                     indicator_harmonics=self.harmonics, segment_revs=self.segment_revs,
                     orbit_notch_hz=self.orbit_notch, probe_notch_hz=self.probe_notch)
        return s, b, ring

"""Emulation scenarios: a rig file plus what the emulator needs to play it.

A scenario (TOML) is a rig file (``orbitrig.fpga.rig``, validated by ``Rig.from_toml``) with extra
keys in the rig's own sections and these extra sections (reference:
``docs/reference/scenario-file.md``):

* ``[run]``: duration_s, speed_rpm or speed_profile = [[t_s, rpm], …], speed_fluctuation,
  fluctuation_band_hz, seed, truth_rate_hz;
* ``[motion]``: model = "kinematic" | "beam", and the kinematic motion's parameters;
* ``[defect]``: bearing, ring, angle_deg, width_m, depth_m, profile, width_growth_m_per_h,
  depth_growth_m_per_h (absent: healthy);
* ``[faults]``: injected hardware faults (``orbitrig.sim.faults``);
* ``[physics]``: the beam model's parameters (validated by ``orbitrig.sim.physics``).

Extra keys of the rig sections: ``[encoder]`` signature_rms_rad, seed, distortion_rad,
eccentricity_m, eccentricity_deg; ``[[sensor]]`` the interpolator and sin/cos error keys;
``[[probe]]`` the probe signal keys; ``[[accelerometer]]`` resonance_hz, resonance_q, shock_g,
noise_g, housing_gain (``orbitrig.sim.accelerometer``); ``[capture]`` fpga_fifo_depth. Unknown
or mistyped keys are errors that name the file, the section and the key.

Seeds: ``[encoder] seed`` fixes the hardware (the ring's signature, each sensor's sin/cos errors
when not given, the shaft's surface pattern under the probes), so one ring keeps its signature
from run to run; ``[run] seed`` drives everything random in a run (noise, speed fluctuation,
vibration, the probe mount's resonance).
"""

from __future__ import annotations

import math
import zlib
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from orbitrig.fpga.errors import RigFileError
from orbitrig.fpga.model import CoreConfig
from orbitrig.fpga.rig import Bearing, Rig
from orbitrig.sim import encoder as E
from orbitrig.sim import icmq_model as I
from orbitrig.sim import kinematic as KM
from orbitrig.sim import accelerometer as A
from orbitrig.sim import probes as P
from orbitrig.sim.errors import ModelError, ScenarioError
from orbitrig.sim.faults import FaultSet, parse_faults
from orbitrig.sim.sensor import AngleSensor, SensorErrors

_F, _I, _S, _FL = "number", "integer", "string", "list of numbers"
_REQ = object()

# key: (type, default); None default = "not given" (the model chooses)
RUN_KEYS: dict[str, tuple[str, Any]] = {
    "duration_s": (_F, 10.0), "speed_rpm": (_F, None), "speed_profile": ("profile", None),
    "speed_fluctuation": (_F, 0.0), "fluctuation_band_hz": (_FL, [0.2, 3.0]),
    "seed": (_I, 0), "truth_rate_hz": (_F, 10_000.0),
}
MOTION_KEYS: dict[str, tuple[str, Any]] = {
    "model": (_S, "kinematic"), "dt_s": (_F, KM.DEFAULT_DT_S),
    "offset_x_m": (_F, 0.0), "offset_y_m": (_F, 0.0),
    "runout_m": (_F, 2e-6), "runout_deg": (_F, 0.0),
    "ellipse_major_m": (_F, 0.6e-6), "ellipse_minor_m": (_F, 0.3e-6), "ellipse_deg": (_F, 30.0),
    "ellipse_order": (_F, 1.0), "ellipse_phase_deg": (_F, 0.0),
    "vibration_rms_m": (_F, 0.3e-6), "vibration_hz": (_F, 120.0), "vibration_q": (_F, 5.0),
    "load_share": (_F, KM.DEFAULT_LOAD_SHARE), "defect_amplitude_m": (_F, None),
    "defect_duty": (_F, None), "defect_order": (_F, None), "defect_edge": (_F, KM.DEFAULT_EDGE),
    "defect_phase": (_F, 0.0), "slip": (_F, 0.0),
}
DEFECT_KEYS: dict[str, tuple[str, Any]] = {
    "bearing": (_S, None), "ring": (_S, "inner"), "angle_deg": (_F, 90.0),
    "width_m": (_F, _REQ), "depth_m": (_F, _REQ), "profile": (_S, "rectangular"),
    "width_growth_m_per_h": (_F, 0.0), "depth_growth_m_per_h": (_F, 0.0),
}
ENCODER_KEYS: dict[str, tuple[str, Any]] = {
    "signature_rms_rad": (_F, E.DEFAULT_SIGNATURE_RMS_RAD), "seed": (_I, 0),
    "distortion_rad": (_FL, list(E.DEFAULT_DISTORTION_RAD)),
    "eccentricity_m": (_F, E.DEFAULT_ECCENTRICITY_M), "eccentricity_deg": (_F, 0.0),
}
SENSOR_KEYS: dict[str, tuple[str, Any]] = {
    "sensing_periods": (_I, I.DEFAULT_SENSING_PERIODS), "b_channel": (_I, -1),
    "z_channel": (_I, -1), "offset_sin": (_F, None), "offset_cos": (_F, None),
    "gain_mismatch": (_F, None), "phase_mismatch_deg": (_F, None), "noise_rad": (_F, 2e-6),
    "noise_bandwidth_hz": (_F, 5000.0), "hysteresis_deg": (_F, I.DEFAULT_HYSTERESIS_DEG),
    "min_transition_s": (_F, I.DEFAULT_MIN_TRANSITION_S), "mode": (_S, "tracking"),
    "sample_rate_hz": (_F, I.DEFAULT_SAMPLE_RATE_HZ), "latency_s": (_F, 0.0),
}
PROBE_KEYS: dict[str, tuple[str, Any]] = {
    "runout_m": (_FL, list(P.DEFAULT_RUNOUT_M)), "noise_m": (_F, P.DEFAULT_NOISE_M),
    "resonance_hz": (_F, P.DEFAULT_RESONANCE_HZ), "resonance_q": (_F, P.DEFAULT_RESONANCE_Q),
    "resonance_rms_m": (_F, P.DEFAULT_RESONANCE_RMS_M),
}
ACCELEROMETER_KEYS: dict[str, tuple[str, Any]] = {
    "resonance_hz": (_F, A.DEFAULT_RESONANCE_HZ), "resonance_q": (_F, A.DEFAULT_RESONANCE_Q),
    "shock_g": (_F, A.DEFAULT_SHOCK_G), "noise_g": (_F, A.DEFAULT_NOISE_G),
    "housing_gain": (_F, A.DEFAULT_HOUSING_GAIN),
}
CAPTURE_KEYS: dict[str, tuple[str, Any]] = {"fpga_fifo_depth": (_I, 1024)}

#: RMS of the seeded sin/cos imperfections of a sensor that does not give them (assumption)
SINCOS_ERROR_RMS = {"offset_sin": 0.003, "offset_cos": 0.003, "gain_mismatch": 0.003,
                    "phase_mismatch_deg": 0.2}

_RIG_EXTRA = {"encoder": ENCODER_KEYS, "sensor": SENSOR_KEYS, "probe": PROBE_KEYS,
              "accelerometer": ACCELEROMETER_KEYS, "capture": CAPTURE_KEYS}
_SECTIONS = {"run": RUN_KEYS, "motion": MOTION_KEYS, "defect": DEFECT_KEYS}


def _check(table: Any, spec: dict[str, tuple[str, Any]], where: str) -> dict[str, Any]:
    """Validate one table against a spec; returns every key (defaults filled in)."""
    if not isinstance(table, dict):
        raise ScenarioError(f"{where}: expected a table")
    out: dict[str, Any] = {}
    for key, val in table.items():
        if key not in spec:
            raise ScenarioError(f"{where}: unknown key '{key}' (known keys: "
                                f"{', '.join(sorted(spec))})")
        typ = spec[key][0]
        out[key] = _convert(val, typ, f"{where}.{key}")
    for key, (_, default) in spec.items():
        if key not in out:
            if default is _REQ:
                raise ScenarioError(f"{where}: missing required key '{key}'")
            out[key] = default
    return out


def _convert(val: Any, typ: str, where: str) -> Any:
    def num(v: Any) -> bool:
        return isinstance(v, (int, float)) and not isinstance(v, bool)

    if typ == _F:
        if not num(val) or not math.isfinite(val):
            raise ScenarioError(f"{where}: expected a number, got {val!r}")
        return float(val)
    if typ == _I:
        if not isinstance(val, int) or isinstance(val, bool):
            raise ScenarioError(f"{where}: expected an integer, got {val!r}")
        return val
    if typ == _S:
        if not isinstance(val, str):
            raise ScenarioError(f"{where}: expected a string, got {val!r}")
        return val
    if typ == _FL:
        if not isinstance(val, list) or not all(num(v) for v in val):
            raise ScenarioError(f"{where}: expected a list of numbers, got {val!r}")
        return [float(v) for v in val]
    if typ == "profile":
        ok = isinstance(val, list) and val and all(
            isinstance(p, list) and len(p) == 2 and all(num(v) for v in p) for p in val)
        if not ok:
            raise ScenarioError(f"{where}: expected [[t_s, rpm], ...] pairs, got {val!r}")
        return [(float(t), float(r)) for t, r in val]
    raise AssertionError(typ)


@dataclass
class Scenario:
    """A parsed, validated scenario. ``rig`` is the rig part; the other fields hold the
    scenario's own sections with every default filled in."""

    rig: Rig
    run: dict[str, Any]
    motion: dict[str, Any]
    defect: dict[str, Any] | None
    faults: FaultSet
    physics: dict[str, Any] | None
    encoder: dict[str, Any]
    sensors: list[dict[str, Any]]
    probes: list[dict[str, Any]]
    capture: dict[str, Any]
    source: str = "<scenario>"
    raw_defect: dict[str, Any] | None = field(default=None, repr=False)
    accelerometers: list[dict[str, Any]] = field(default_factory=list)

    # -- loading ---------------------------------------------------------------------------
    @classmethod
    def load(cls, path: str | Path) -> Scenario:
        """Read and validate a scenario file."""
        extra = {sec: set(spec) for sec, spec in _RIG_EXTRA.items()}
        extra.update({sec: set() for sec in (*_SECTIONS, "faults", "physics")})
        try:
            rig = Rig.from_toml(path, extra_keys=extra)
        except RigFileError as exc:
            raise ScenarioError(str(exc)) from None
        return cls.from_rig(rig)

    @classmethod
    def from_text(cls, text: str, source: str = "<scenario>") -> Scenario:
        """Parse scenario text (``source`` names it in errors)."""
        extra = {sec: set(spec) for sec, spec in _RIG_EXTRA.items()}
        extra.update({sec: set() for sec in (*_SECTIONS, "faults", "physics")})
        try:
            rig = Rig.from_text(text, source, extra_keys=extra)
        except RigFileError as exc:
            raise ScenarioError(str(exc)) from None
        return cls.from_rig(rig)

    @classmethod
    def from_rig(cls, rig: Rig) -> Scenario:
        """Validate the scenario parts kept in ``rig.extra``."""
        src = rig.source
        ex = rig.extra
        secs = {name: _check(ex.get(name, {}), spec, f"{src}: [{name}]")
                for name, spec in _SECTIONS.items() if name != "defect"}
        defect = None
        if "defect" in ex:
            defect = _check(ex["defect"], DEFECT_KEYS, f"{src}: [defect]")
        enc = _check(ex.get("encoder", {}), ENCODER_KEYS, f"{src}: [encoder]")
        cap = _check(ex.get("capture", {}), CAPTURE_KEYS, f"{src}: [capture]")
        srest = ex.get("sensor", [{}] * len(rig.sensors))
        sens = [_check(r, SENSOR_KEYS, f"{src}: [[sensor]] '{s.name}'")
                for s, r in zip(rig.sensors, srest)]
        prest = ex.get("probe", [{}] * len(rig.probes))
        prbs = [_check(r, PROBE_KEYS, f"{src}: [[probe]] '{p.name}'")
                for p, r in zip(rig.probes, prest)]
        arest = ex.get("accelerometer", [{}] * len(rig.accelerometers))
        accs = [_check(r, ACCELEROMETER_KEYS, f"{src}: [[accelerometer]] '{a.name}'")
                for a, r in zip(rig.accelerometers, arest)]
        physics = ex.get("physics")
        if physics is not None and not isinstance(physics, dict):
            raise ScenarioError(f"{src}: [physics] must be a table")
        sc = cls(rig, secs["run"], secs["motion"], defect,
                 parse_faults(ex.get("faults"), src, rig),
                 physics, enc, sens, prbs, cap, src, raw_defect=ex.get("defect"),
                 accelerometers=accs)
        sc.validate()
        return sc

    # -- checks ----------------------------------------------------------------------------
    def validate(self) -> None:
        """Cross-key checks (each error names the key); builds every model once to check it."""
        s, run, mo = self.source, self.run, self.motion
        if not run["duration_s"] > 0:
            raise ScenarioError(f"{s}: [run].duration_s must be > 0, got {run['duration_s']}")
        if run["speed_rpm"] is not None and run["speed_profile"] is not None:
            raise ScenarioError(f"{s}: [run]: give speed_rpm or speed_profile, not both")
        if run["speed_rpm"] is not None and run["speed_rpm"] < 0:
            raise ScenarioError(f"{s}: [run].speed_rpm must be >= 0 (the shaft turns forwards)")
        if len(run["fluctuation_band_hz"]) != 2:
            raise ScenarioError(f"{s}: [run].fluctuation_band_hz must be [low_hz, high_hz]")
        if not run["truth_rate_hz"] > 0:
            raise ScenarioError(f"{s}: [run].truth_rate_hz must be > 0")
        if mo["model"] not in ("kinematic", "beam"):
            raise ScenarioError(f"{s}: [motion].model must be \"kinematic\" or \"beam\", got "
                                f"{mo['model']!r}")
        if not 0 <= mo["slip"] < 0.5:
            raise ScenarioError(f"{s}: [motion].slip must be 0..0.5")
        if self.defect is not None:
            d = self.defect
            if d["ring"] not in ("inner", "outer"):
                raise ScenarioError(f"{s}: [defect].ring must be \"inner\" or \"outer\", got "
                                    f"{d['ring']!r}")
            if d["profile"] not in KM.PROFILES:
                raise ScenarioError(f"{s}: [defect].profile must be one of "
                                    f"{', '.join(KM.PROFILES)}, got {d['profile']!r}")
            if not d["width_m"] > 0 or not d["depth_m"] > 0:
                raise ScenarioError(f"{s}: [defect].width_m and depth_m must be > 0")
            if d["width_growth_m_per_h"] < 0 or d["depth_growth_m_per_h"] < 0:
                raise ScenarioError(f"{s}: [defect].width_growth_m_per_h and "
                                    "depth_growth_m_per_h must be >= 0 (a defect does not heal)")
            if self.growing and mo["model"] != "kinematic":
                raise ScenarioError(f"{s}: [defect].width_growth_m_per_h/depth_growth_m_per_h "
                                    "need [motion].model = \"kinematic\" (the beam model's "
                                    "defect keeps its size)")
            self.defect_bearing()
        if self.capture["fpga_fifo_depth"] < 16:
            raise ScenarioError(f"{s}: [capture].fpga_fifo_depth must be >= 16")
        used = {x.channel for x in self.rig.sensors}
        for sen, ex in zip(self.rig.sensors, self.sensors):
            for key in ("b_channel", "z_channel"):
                ch = ex[key]
                if ch == -1:
                    continue
                if not 0 <= ch < 16 or ch in used:
                    raise ScenarioError(f"{s}: [[sensor]] '{sen.name}'.{key} = {ch}: must be a "
                                        "free digital channel 0..15 (or -1: not wired)")
                used.add(ch)
        if mo["model"] == "kinematic":
            for what, build in (("[motion]", self.kinematic_params),):
                try:
                    build()
                except ModelError as exc:
                    raise ScenarioError(f"{s}: {what}: {exc}") from None
        parts: tuple[tuple[str, Callable[[], object]], ...] = (
            ("[encoder]", self.ring), ("[[sensor]]", self.angle_sensors),
            ("[[probe]]", self.probe_models),
            ("[[accelerometer]]", self.accelerometer_models))
        for what, build_part in parts:
            try:
                build_part()
            except ModelError as exc:
                raise ScenarioError(f"{s}: {what}: {exc}") from None

    # -- models ----------------------------------------------------------------------------
    @property
    def duration_s(self) -> float:
        """The scenario's duration (s)."""
        return float(self.run["duration_s"])

    @property
    def clock_hz(self) -> int:
        """Capture clock (Hz, integer)."""
        return int(round(self.rig.capture.clock_hz))

    def core_config(self) -> CoreConfig:
        """Build-time generics of the emulated core: enough channels for every wired input."""
        n_dig = max([s.channel for s in self.rig.sensors]
                    + [ex[k] for ex in self.sensors for k in ("b_channel", "z_channel")]) + 1
        return CoreConfig(n_digital=max(n_dig, 1), n_analog=max(self.rig.n_analog, 0),
                          clock_hz=self.clock_hz, fifo_depth=int(self.capture["fpga_fifo_depth"]))

    def ring(self) -> E.Ring:
        """The encoder ring."""
        e, x = self.rig.encoder, self.encoder
        if e.toothed:
            raise ScenarioError(f"{self.source}: [encoder] teeth: the emulated board reads a "
                                "multipole ring; a toothed wheel's edge times come from "
                                "orbitrig.sim.encoder.ToothedWheel")
        return E.Ring.build(e.pole_pairs, e.radius_m, signature_rms_rad=x["signature_rms_rad"],
                            distortion_rad=x["distortion_rad"], eccentricity_m=x["eccentricity_m"],
                            eccentricity_deg=x["eccentricity_deg"], seed=x["seed"])

    def _stream_seed(self, *parts: object) -> int:
        """A 62-bit seed for one random stream of the run."""
        key = ":".join(str(p) for p in (self.run["seed"], *parts)).encode()
        return ((zlib.crc32(key) << 30) ^ zlib.crc32(key[::-1])) & 0x3FFFFFFFFFFFFFFF

    def angle_sensors(self, ring: E.Ring | None = None) -> list[AngleSensor]:
        """The angle sensors (one shared ring)."""
        ring = ring or self.ring()
        out = []
        for k, (sen, ex) in enumerate(zip(self.rig.sensors, self.sensors)):
            rng = np.random.default_rng([self.encoder["seed"] & 0xFFFFFFFF, 0x53454E53, k])
            errs = {}
            for key, rms in SINCOS_ERROR_RMS.items():
                draw = float(rng.normal(0.0, rms))      # drawn always: stable per sensor index
                errs[key] = ex[key] if ex[key] is not None else draw
            try:
                interp = I.Interpolator(sen.interpolation, ex["sensing_periods"],
                                        ex["hysteresis_deg"], ex["min_transition_s"], ex["mode"],
                                        ex["sample_rate_hz"], ex["latency_s"])
                errors = SensorErrors(errs["offset_sin"], errs["offset_cos"], errs["gain_mismatch"],
                                      errs["phase_mismatch_deg"], ex["noise_rad"],
                                      ex["noise_bandwidth_hz"])
                out.append(AngleSensor(sen.name, sen.angle_rad, ring, interp, errors, sen.channel,
                                       ex["b_channel"], ex["z_channel"],
                                       self._stream_seed("sensor", k)))
            except ModelError as exc:
                raise ModelError(f"'{sen.name}': {exc}") from None
        return out

    def probe_models(self) -> list[P.ProbeModel]:
        """The eddy-current probes."""
        out = []
        for k, (p, ex) in enumerate(zip(self.rig.probes, self.probes)):
            # the surface pattern is the shaft's: phases from the hardware seed, per harmonic
            rng = np.random.default_rng([self.encoder["seed"] & 0xFFFFFFFF, 0x53484654])
            phases = tuple(rng.uniform(0, 2 * np.pi, len(ex["runout_m"])))
            try:
                out.append(P.ProbeModel(p.name, p.angle_rad, p.channel, p.metres_per_code,
                                        tuple(ex["runout_m"]), phases, ex["noise_m"],
                                        ex["resonance_hz"], ex["resonance_q"],
                                        ex["resonance_rms_m"], self._stream_seed("probe", k)))
            except ModelError as exc:
                raise ModelError(f"'{p.name}': {exc}") from None
        return out

    def accelerometer_models(self) -> list[A.AccelerometerModel]:
        """The accelerometers: the defect's shocks at its true fault order (none when healthy),
        load-zone modulated when the defect is on the rotating ring."""
        true_order, _, _ = self.fault_orders()
        rotating, defect_rad = False, 0.0
        if self.defect is not None:
            rotating = self.defect["ring"] == self.defect_bearing().rotating_ring
            defect_rad = math.radians(self.defect["angle_deg"])
        out = []
        for k, (a, ex) in enumerate(zip(self.rig.accelerometers, self.accelerometers)):
            try:
                out.append(A.AccelerometerModel(
                    a.name, a.axis_rad, a.channel, a.g_per_code, true_order, rotating,
                    defect_rad, ex["resonance_hz"], ex["resonance_q"], ex["shock_g"],
                    ex["noise_g"], self._stream_seed("accelerometer", k),
                    ex["housing_gain"]))
            except ModelError as exc:
                raise ModelError(f"'{a.name}': {exc}") from None
        return out

    def defect_bearing(self) -> Bearing:
        """The bearing named by ``[defect].bearing`` (default: the rig's test bearing)."""
        name = self.defect["bearing"] if self.defect else None
        if name is None:
            b = self.rig.test_bearing()
            if b is None:
                raise ScenarioError(f"{self.source}: [defect] needs a bearing: add a [[bearing]] "
                                    "with role = \"test\" or set [defect].bearing")
            return b
        for b in self.rig.bearings:
            if b.name == name:
                return b
        known = ", ".join(b.name for b in self.rig.bearings) or "none"
        raise ScenarioError(f"{self.source}: [defect].bearing = '{name}' is not a [[bearing]] "
                            f"of the rig (known: {known})")

    @property
    def growing(self) -> bool:
        """True when the scenario's defect grows during the run."""
        d = self.defect
        return d is not None and (d["width_growth_m_per_h"] > 0 or d["depth_growth_m_per_h"] > 0)

    def defect_size(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The defect's width and depth (m) at times ``t`` (s since the run's start): linear
        growth at ``[defect] width_growth_m_per_h`` and ``depth_growth_m_per_h``."""
        d = self.defect
        if d is None:
            raise ScenarioError(f"{self.source}: no [defect]")
        t = np.asarray(t, dtype=np.float64)
        return (d["width_m"] + d["width_growth_m_per_h"] / 3600.0 * t,
                d["depth_m"] + d["depth_growth_m_per_h"] / 3600.0 * t)

    def fault_orders(self) -> tuple[float | None, float | None, float | None]:
        """(true fault order, nominal fault order, true cage order) of the defect: the
        kinematic motion applies ``[motion] slip``; the beam model's own orders replace these
        in the truth when it reports them."""
        if self.defect is None:
            return None, None, None
        if self.motion["model"] == "beam":
            b = self.defect_bearing()
            fo = b.fault_order(self.defect["ring"])
            return fo, fo, b.orders()["ftf"]
        b = self.defect_bearing()
        slip = self.motion["slip"]
        nominal = self.motion["defect_order"] or b.fault_order(self.defect["ring"])
        return nominal * (1 - slip), nominal, b.orders()["ftf"] * (1 - slip)

    def speed_profile(self) -> tuple[tuple[float, ...], tuple[float, ...]]:
        """(times s, speeds rad/s) of the prescribed speed."""
        run = self.run
        if run["speed_profile"] is not None:
            pts = run["speed_profile"]
            if any(r < 0 for _, r in pts):
                raise ScenarioError(f"{self.source}: [run].speed_profile: speeds must be >= 0")
            return tuple(t for t, _ in pts), tuple(r * math.pi / 30 for _, r in pts)
        rpm = 500.0 if run["speed_rpm"] is None else run["speed_rpm"]
        return (0.0,), (rpm * math.pi / 30,)

    def kinematic_params(self) -> KM.KinematicParams:
        """Parameters of the kinematic motion."""
        mo, run = self.motion, self.run
        defect = None
        _, nominal, cage = self.fault_orders()
        if self.defect is not None:
            d = self.defect
            b = self.defect_bearing()
            amp, duty = KM.defect_pulse(b, d["ring"], d["width_m"], d["depth_m"], mo["load_share"])
            if mo["defect_amplitude_m"] is not None:
                amp = mo["defect_amplitude_m"]
            if mo["defect_duty"] is not None:
                duty = mo["defect_duty"]
            edge = mo["defect_edge"] * duty
            slow = min(0.6 * duty, duty - edge)
            entry, exit_ = {"rectangular": (edge, edge), "smooth_entry": (slow, edge),
                            "smooth_exit": (edge, slow)}[d["profile"]]
            growth = None
            if self.growing:
                amp0, duty0 = KM.defect_pulse(b, d["ring"], d["width_m"], d["depth_m"],
                                              mo["load_share"])
                r, per_width = KM.pulse_geometry(b, d["ring"])
                growth = KM.DefectGrowth(
                    d["width_m"], d["depth_m"], d["width_growth_m_per_h"] / 3600.0,
                    d["depth_growth_m_per_h"] / 3600.0, r, per_width, mo["load_share"],
                    amplitude_scale=amp / amp0 if amp0 > 0 else 1.0, duty_scale=duty / duty0)
            defect = KM.DefectTrain(nominal * (1 - mo["slip"]), amp, duty, entry, exit_,
                                    math.radians(d["angle_deg"]),
                                    rotating=d["ring"] == b.rotating_ring, phase=mo["defect_phase"],
                                    growth=growth)
        t, w = self.speed_profile()
        return KM.KinematicParams(
            speed_t_s=t, speed_rad_s=w, speed_fluctuation=run["speed_fluctuation"],
            fluctuation_band_hz=tuple(run["fluctuation_band_hz"]), dt_s=mo["dt_s"],
            offset_x_m=mo["offset_x_m"], offset_y_m=mo["offset_y_m"], runout_m=mo["runout_m"],
            runout_rad=math.radians(mo["runout_deg"]), ellipse_major_m=mo["ellipse_major_m"],
            ellipse_minor_m=mo["ellipse_minor_m"], ellipse_rad=math.radians(mo["ellipse_deg"]),
            ellipse_order=mo["ellipse_order"],
            ellipse_phase_rad=math.radians(mo["ellipse_phase_deg"]),
            vibration_rms_m=mo["vibration_rms_m"], vibration_hz=mo["vibration_hz"],
            vibration_q=mo["vibration_q"], defect=defect, cage_order=cage,
            seed=self._stream_seed("motion") & 0xFFFFFFFF)

    def motion_source(self) -> Any:
        """A fresh :class:`orbitrig.sim.motion.MotionSource` for ``[motion].model``."""
        if self.motion["model"] == "kinematic":
            return KM.KinematicMotion(self.kinematic_params())
        return _beam_source(self)

    def max_speed_rad_s(self) -> float:
        """An upper bound of the shaft speed (rad/s), for the tracker's grid."""
        t, w = self.speed_profile()
        return max(w) * (1 + 4 * math.sqrt(2) * self.run["speed_fluctuation"]) * 1.1


def _beam_source(sc: Scenario) -> Any:
    """The physics motion (:func:`orbitrig.sim.physics.simulation.motion_source`) for
    ``[motion] model = "beam"``, built from the rig, the raw ``[defect]`` and ``[physics]``
    tables and the run's speed. Its errors name the file and the key (each is a ``SimError``)."""
    try:
        from orbitrig.sim.physics.simulation import motion_source as builder
    except ImportError:
        raise ScenarioError(f"{sc.source}: [motion].model = \"beam\": the physics model "
                            "(orbitrig.sim.physics) is not available in this installation; "
                            "use model = \"kinematic\"") from None
    run = sc.run
    kwargs: dict[str, Any] = {"duration_s": sc.duration_s, "seed": run["seed"],
                              "source": sc.source}
    if run["speed_profile"] is not None:
        kwargs["speed_profile"] = sc.speed_profile()
    else:
        kwargs["speed_rpm"] = 500.0 if run["speed_rpm"] is None else run["speed_rpm"]
    return builder(sc.rig, sc.raw_defect, sc.physics, **kwargs)


def load(path: str | Path) -> Scenario:
    """Read and validate a scenario file (same as :meth:`Scenario.load`)."""
    return Scenario.load(path)

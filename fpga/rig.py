"""The rig file (TOML): the operator's description of a physical rig.

It lives in ``fpga`` because every package needs it (the host configures the core from it, the
emulator builds the sensors from it, calibration needs the edge count, analysis the sensor
angles and bearing geometry) and ``fpga`` is the one package all of them may import.

Sections: ``[encoder]``, ``[[sensor]]``, ``[[probe]]``, ``[[accelerometer]]``, ``[capture]``,
``[[bearing]]``, ``[drive]`` (see ``docs/reference/rig-file.md``). Unknown or mistyped keys are
errors that name the file, the section and the key. A scenario (``sim``) extends a rig with more
sections and keys; it passes them in ``extra_keys`` so they are accepted and kept in
:attr:`Rig.extra`.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import MISSING, asdict, dataclass, field, fields
from pathlib import Path
from typing import Any

from orbitrig.fpga.errors import RigFileError

_NUM = (int, float)


_TYPE_NAMES: dict[object, str] = {bool: "a boolean", int: "an integer", float: "a number",
                                  str: "a string"}


def _typename(t: object) -> str:
    return _TYPE_NAMES.get(t, str(t))


def _take(table: dict[str, Any], spec: dict[str, tuple[type, Any]], where: str,
          extra: set[str] | None = None) -> tuple[dict[str, Any], dict[str, Any]]:
    """Check a TOML table against a field spec; returns (known values, extra values)."""
    if not isinstance(table, dict):
        raise RigFileError(f"{where}: expected a table")
    out, rest = {}, {}
    for key, val in table.items():
        if key in spec:
            typ, _ = spec[key]
            ok = isinstance(val, _NUM) and not isinstance(val, bool) if typ is float else \
                isinstance(val, typ) and not (typ is int and isinstance(val, bool))
            if not ok:
                raise RigFileError(f"{where}.{key}: expected {_typename(typ)}, got {val!r}")
            out[key] = float(val) if typ is float else val
        elif extra is not None and key in extra:
            rest[key] = val
        else:
            known = ", ".join(sorted(set(spec) | (extra or set())))
            raise RigFileError(f"{where}: unknown key '{key}' (known keys: {known})")
    for key, (_, default) in spec.items():
        if key not in out:
            if default is _REQUIRED:
                raise RigFileError(f"{where}: missing required key '{key}'")
            out[key] = default
    return out, rest


_REQUIRED = object()


@dataclass(frozen=True)
class Encoder:
    """Multipole magnetic ring (pole pairs), or a toothed wheel (``teeth`` positions, the
    positions 0..teeth−1 in ``missing_teeth`` without a tooth); reading radius R (m), serial."""

    pole_pairs: int = 48
    radius_m: float = 0.040
    serial: str = ""
    teeth: int = 0
    missing_teeth: tuple[int, ...] = ()

    @property
    def toothed(self) -> bool:
        """True for a toothed wheel (``teeth`` given) rather than a multipole ring."""
        return self.teeth > 0

    @property
    def present_teeth(self) -> tuple[int, ...]:
        """The tooth positions that carry a tooth (all but ``missing_teeth``)."""
        gone = set(self.missing_teeth)
        return tuple(i for i in range(self.teeth) if i not in gone)


@dataclass(frozen=True)
class Sensor:
    """Angle sensor at θ_k (deg) reading the ring; `interpolation` = A/B cycles per pole pair
    at its output (sensing periods per pole pair × iC-MQ factor)."""

    name: str
    angle_deg: float
    channel: int
    interpolation: int = 8
    port: str = ""

    @property
    def angle_rad(self) -> float:
        """θ_k in radians."""
        return math.radians(self.angle_deg)


@dataclass(frozen=True)
class Probe:
    """Eddy-current displacement probe on an analog channel: code → V → m."""

    name: str
    angle_deg: float
    channel: int
    volts_per_code: float = 10.0 / 32768
    metres_per_volt: float = 2.5e-4

    @property
    def angle_rad(self) -> float:
        """Probe axis angle in radians."""
        return math.radians(self.angle_deg)

    @property
    def metres_per_code(self) -> float:
        """Displacement per ADC code (m)."""
        return self.volts_per_code * self.metres_per_volt


@dataclass(frozen=True)
class Accelerometer:
    """Accelerometer on an analog channel, its sensing axis at ``axis_deg`` in the frame of
    the sensors and probes: code → V (``volts_per_code``, default the ±10 V input's) → g
    (``volts_per_g``, the sensitivity; default 0.1 V/g). Sampled with the probes, at
    ``[capture] analog_rate_hz`` (the core has one analog sample period for all channels)."""

    name: str
    channel: int
    axis_deg: float = 0.0
    volts_per_code: float = 10.0 / 32768
    volts_per_g: float = 0.1

    @property
    def axis_rad(self) -> float:
        """Sensing axis angle in radians."""
        return math.radians(self.axis_deg)

    @property
    def g_per_code(self) -> float:
        """Acceleration per ADC code (g)."""
        return self.volts_per_code / self.volts_per_g

    @property
    def mps2_per_code(self) -> float:
        """Acceleration per ADC code (m/s²; standard gravity 9.80665 m/s² per g)."""
        return self.g_per_code * STANDARD_GRAVITY


#: m/s² per g
STANDARD_GRAVITY = 9.80665


@dataclass(frozen=True)
class Capture:
    """How the FPGA capture core is configured for this rig."""

    clock_hz: float = 80e6
    edge_mode: str = "both"
    glitch_filter_ticks: int = 8
    analog_rate_hz: float = 50e3
    heartbeat_period_s: float = 0.01
    host_fifo_depth: int = 1 << 20
    bitfile: str = ""
    signature: str = ""
    resource: str = "RIO0"


@dataclass(frozen=True)
class Bearing:
    """Rolling-element bearing geometry (SI lengths, degrees for the contact angle)."""

    name: str
    kind: str = "ball"
    n_elements: int = 11
    rows: int = 1
    pitch_diameter_m: float = 0.052
    element_diameter_m: float = 0.01349
    element_length_m: float = 0.0
    contact_angle_deg: float = 0.0
    clearance_m: float = 20e-6
    rotating_ring: str = "outer"
    position_m: float = 0.0
    role: str = "test"

    @property
    def rho(self) -> float:
        """d/D·cos φ, the ratio every kinematic frequency depends on."""
        return self.element_diameter_m / self.pitch_diameter_m * math.cos(
            math.radians(self.contact_angle_deg))

    def orders(self) -> dict[str, float]:
        """Characteristic orders (events per revolution of the rotating ring), no slip.

        ``ftf``: cage rotation; ``bpfi``/``bpfo``: elements passing a point of the inner/outer
        raceway; ``bsf``: element spin. The cage turns at ½(1 − ρ) of the shaft when the inner
        ring rotates and ½(1 + ρ) when the outer ring does; the passing orders are the same
        either way (BPFI = N/2·(1 + ρ), BPFO = N/2·(1 − ρ)). Paper's test bearing (outer ring
        rotating): BPFI = 6.654, FTF = 0.605."""
        r, n = self.rho, self.n_elements
        ftf = 0.5 * (1 + r) if self.rotating_ring == "outer" else 0.5 * (1 - r)
        return {"ftf": ftf, "bpfi": 0.5 * n * (1 + r), "bpfo": 0.5 * n * (1 - r),
                "bsf": self.pitch_diameter_m / (2 * self.element_diameter_m) * (1 - r * r)}

    def fault_order(self, ring: str) -> float:
        """Order of the shocks from a localised defect on the ``inner`` or ``outer`` ring."""
        if ring not in ("inner", "outer"):
            raise RigFileError(f"bearing '{self.name}': defect ring must be inner or outer, "
                               f"got '{ring}'")
        return self.orders()["bpfi" if ring == "inner" else "bpfo"]


#: The drive protocols of ``[drive].protocol``: a CANopen CiA 402 drive, or a custom drive
#: whose messages the project's DBC file describes.
DRIVE_PROTOCOLS = ("cia402", "dbc")


@dataclass(frozen=True)
class Drive:
    """Rig drive on CAN (python-can interface and channel, protocol)."""

    can_interface: str = "virtual"
    can_channel: str = "orbitrig-drive"
    node_id: int = 1
    bitrate: int = 500_000
    protocol: str = "cia402"
    velocity_unit_rpm: float = 1.0
    watchdog_s: float = 0.5


def _spec(cls: type) -> dict[str, tuple[type, Any]]:
    types = {"int": int, "float": float, "str": str, "bool": bool}
    return {f.name: (types[f.type], _REQUIRED if f.default is MISSING else f.default)
            for f in fields(cls) if f.type in types}


def _encoder_table(table: Any, where: str) -> tuple[dict[str, Any], tuple[int, ...]]:
    """The ``[encoder]`` table without ``missing_teeth`` (a list, checked here) and that list;
    ``pole_pairs`` and ``teeth`` exclude each other."""
    if not isinstance(table, dict):
        return table, ()
    table = dict(table)
    miss = table.pop("missing_teeth", None)
    if "teeth" in table and "pole_pairs" in table:
        raise RigFileError(f"{where}: give either pole_pairs (a multipole ring) or teeth (a "
                           "toothed wheel), not both")
    if miss is None:
        return table, ()
    if "teeth" not in table:
        raise RigFileError(f"{where}.missing_teeth: needs teeth (the number of tooth positions)")
    if not isinstance(miss, list) or not all(isinstance(i, int) and not isinstance(i, bool)
                                             for i in miss):
        raise RigFileError(f"{where}.missing_teeth: expected a list of integers, got {miss!r}")
    return table, tuple(sorted(miss))


def _lenient_keys(doc: dict[str, Any], extra_keys: dict[str, set[str]]) -> dict[str, set[str]]:
    out = {k: set(v) for k, v in extra_keys.items()}
    for sec, val in doc.items():
        keys = out.setdefault(sec, set())
        tables = val if isinstance(val, list) else [val]
        for t in tables:
            if isinstance(t, dict):
                keys.update(t)
    return out


_SECTIONS = {"encoder": Encoder, "capture": Capture, "drive": Drive}
_ARRAYS = {"sensor": Sensor, "probe": Probe, "accelerometer": Accelerometer,
           "bearing": Bearing}


@dataclass(frozen=True)
class Rig:
    """A parsed, validated rig file."""

    encoder: Encoder
    sensors: tuple[Sensor, ...]
    probes: tuple[Probe, ...] = ()
    capture: Capture = Capture()
    bearings: tuple[Bearing, ...] = ()
    drive: Drive | None = None
    accelerometers: tuple[Accelerometer, ...] = ()
    source: str = "<rig>"
    text: str = ""
    extra: dict[str, Any] = field(default_factory=dict)

    # -- loading ---------------------------------------------------------------------------
    @classmethod
    def from_toml(cls, path: str | Path, extra_keys: dict[str, set[str]] | None = None,
                  lenient: bool = False) -> Rig:
        """Read and validate a rig (or scenario) file.

        ``extra_keys`` (section -> keys) admits a scenario's additional sections and keys;
        ``lenient`` accepts any other key or section (for a rig text stored in a recording by a
        program that knew more keys; the known keys are still validated)."""
        p = Path(path)
        try:
            text = p.read_text(encoding="utf-8")
        except OSError as exc:
            raise RigFileError(f"{p}: cannot read ({exc.strerror})") from None
        except UnicodeDecodeError:
            raise RigFileError(f"{p}: not a text file (a rig file is UTF-8 TOML)") from None
        return cls.from_text(text, str(p), extra_keys, lenient)

    @classmethod
    def from_text(cls, text: str, source: str = "<rig>",
                  extra_keys: dict[str, set[str]] | None = None, lenient: bool = False) -> Rig:
        """Parse rig-file text; ``source`` names it in errors."""
        try:
            doc = tomllib.loads(text)
        except tomllib.TOMLDecodeError as exc:
            raise RigFileError(f"{source}: not valid TOML ({exc})") from None
        return cls.from_dict(doc, source, text, extra_keys, lenient)

    @classmethod
    def from_dict(cls, doc: dict[str, Any], source: str = "<rig>", text: str = "",
                  extra_keys: dict[str, set[str]] | None = None, lenient: bool = False) -> Rig:
        """Validate an already-parsed TOML document."""
        extra_keys = dict(extra_keys or {})
        if lenient:
            extra_keys = _lenient_keys(doc, extra_keys)
        allowed = set(_SECTIONS) | set(_ARRAYS)
        extra: dict[str, Any] = {}
        for key in doc:
            if key not in allowed and key not in extra_keys:
                raise RigFileError(f"{source}: unknown section [{key}] (known: "
                                   f"{', '.join(sorted(allowed | set(extra_keys)))})")
            if key not in allowed:
                extra[key] = doc[key]
        vals: dict[str, Any] = {}
        for name, klass in _SECTIONS.items():
            if name == "drive" and name not in doc:
                vals[name] = None
                continue
            table: Any = doc.get(name, {})
            miss: tuple[int, ...] = ()
            if name == "encoder":
                table, miss = _encoder_table(table, f"{source}: [encoder]")
            known, rest = _take(table, _spec(klass), f"{source}: [{name}]",
                                extra_keys.get(name))
            if miss:
                known["missing_teeth"] = miss
            vals[name] = klass(**known)
            if rest:
                extra[name] = rest
        for name, klass in _ARRAYS.items():
            items = doc.get(name, [])
            if not isinstance(items, list):
                raise RigFileError(f"{source}: [{name}] must be an array of tables ([[{name}]])")
            objs, rests = [], []
            for i, item in enumerate(items):
                known, rest = _take(item, _spec(klass), f"{source}: [[{name}]] #{i + 1}",
                                    extra_keys.get(name))
                objs.append(klass(**known))
                rests.append(rest)
            vals[name] = tuple(objs)
            if any(rests):
                extra[name] = rests
        rig = cls(encoder=vals["encoder"], sensors=vals["sensor"], probes=vals["probe"],
                  capture=vals["capture"], bearings=vals["bearing"], drive=vals["drive"],
                  accelerometers=vals["accelerometer"], source=source, text=text, extra=extra)
        rig.validate()
        return rig

    # -- checks ----------------------------------------------------------------------------
    def validate(self) -> None:
        """Physical and wiring checks; raises RigFileError naming the key."""
        s = self.source
        e = self.encoder
        if e.pole_pairs < 1:
            raise RigFileError(f"{s}: [encoder].pole_pairs must be >= 1, got {e.pole_pairs}")
        if e.teeth < 0 or e.teeth == 1 or e.teeth > 4096:
            raise RigFileError(f"{s}: [encoder].teeth must be 2..4096, got {e.teeth}")
        if e.toothed:
            bad = [i for i in e.missing_teeth if not 0 <= i < e.teeth]
            if bad or len(set(e.missing_teeth)) != len(e.missing_teeth):
                raise RigFileError(f"{s}: [encoder].missing_teeth must be distinct positions "
                                   f"0..{e.teeth - 1}, got {list(e.missing_teeth)}")
            if len(e.present_teeth) < 2:
                raise RigFileError(f"{s}: [encoder].missing_teeth leaves fewer than 2 teeth")
            for x in self.sensors:
                if x.interpolation != 1:
                    raise RigFileError(f"{s}: [[sensor]] '{x.name}'.interpolation must be 1 on "
                                       "a toothed wheel (one pulse per tooth)")
        if not e.radius_m > 0:
            raise RigFileError(f"{s}: [encoder].radius_m must be > 0, got {e.radius_m}")
        if not self.sensors and not self.accelerometers:
            raise RigFileError(f"{s}: at least one [[sensor]] (or, for vibration data, one "
                               "[[accelerometer]]) is needed")
        self._unique("sensor", [x.name for x in self.sensors])
        self._unique("sensor channel", [x.channel for x in self.sensors])
        self._unique("probe", [x.name for x in self.probes])
        self._unique("analog channel name", [n for n, _ in self.analog_channels])
        self._unique("analog channel", [ch for _, ch in self.analog_channels])
        for x in self.sensors:
            if not 0 <= x.channel < 16:
                raise RigFileError(f"{s}: [[sensor]] '{x.name}'.channel must be 0..15, "
                                   f"got {x.channel}")
            if x.interpolation < 1:
                raise RigFileError(f"{s}: [[sensor]] '{x.name}'.interpolation must be >= 1")
        for p in self.probes:
            if not 0 <= p.channel < 4:
                raise RigFileError(f"{s}: [[probe]] '{p.name}'.channel must be 0..3, "
                                   f"got {p.channel}")
        for a in self.accelerometers:
            if not 0 <= a.channel < 4:
                raise RigFileError(f"{s}: [[accelerometer]] '{a.name}'.channel must be 0..3, "
                                   f"got {a.channel}")
            if not a.volts_per_code > 0 or not a.volts_per_g > 0:
                raise RigFileError(f"{s}: [[accelerometer]] '{a.name}': volts_per_code and "
                                   "volts_per_g must be > 0")
        c = self.capture
        if c.edge_mode not in ("rising", "falling", "both"):
            raise RigFileError(f"{s}: [capture].edge_mode must be rising, falling or both, "
                               f"got '{c.edge_mode}'")
        if not 1e6 <= c.clock_hz < 2 ** 32:
            raise RigFileError(f"{s}: [capture].clock_hz must be 1e6..4.29e9, got {c.clock_hz}")
        if not 0 <= c.glitch_filter_ticks < 1 << 16:
            raise RigFileError(f"{s}: [capture].glitch_filter_ticks must be 0..65535")
        if not 0 <= c.analog_rate_hz <= c.clock_hz:
            raise RigFileError(f"{s}: [capture].analog_rate_hz must be 0..clock_hz")
        if not 0 <= c.heartbeat_period_s * c.clock_hz < 2 ** 32:
            raise RigFileError(f"{s}: [capture].heartbeat_period_s out of range")
        if c.host_fifo_depth < 1024:
            raise RigFileError(f"{s}: [capture].host_fifo_depth must be >= 1024")
        for b in self.bearings:
            where = f"{s}: [[bearing]] '{b.name}'"
            if b.kind not in ("ball", "roller"):
                raise RigFileError(f"{where}.kind must be ball or roller, got '{b.kind}'")
            if b.rotating_ring not in ("inner", "outer"):
                raise RigFileError(f"{where}.rotating_ring must be inner or outer")
            if b.role not in ("test", "support"):
                raise RigFileError(f"{where}.role must be test or support")
            if b.n_elements < 3 or b.rows < 1:
                raise RigFileError(f"{where}: n_elements >= 3 and rows >= 1 required")
            if not 0 < b.element_diameter_m < b.pitch_diameter_m:
                raise RigFileError(f"{where}: need 0 < element_diameter_m < pitch_diameter_m")
            if not 0 <= b.contact_angle_deg < 90 or b.clearance_m < 0:
                raise RigFileError(f"{where}: contact_angle_deg 0..90 and clearance_m >= 0 "
                                   "required")
        self._unique("bearing", [b.name for b in self.bearings])
        d = self.drive
        if d is not None:
            if d.protocol not in DRIVE_PROTOCOLS:
                raise RigFileError(f"{s}: [drive].protocol must be "
                                   f"{' or '.join(DRIVE_PROTOCOLS)}, got '{d.protocol}'")
            if not 1 <= d.node_id <= 127:
                raise RigFileError(f"{s}: [drive].node_id must be 1..127, got {d.node_id}")
            if not 0 < d.velocity_unit_rpm < float("inf"):
                raise RigFileError(f"{s}: [drive].velocity_unit_rpm must be > 0, got "
                                   f"{d.velocity_unit_rpm}")
            if not 0 <= d.watchdog_s <= 65.535:
                raise RigFileError(f"{s}: [drive].watchdog_s must be 0 (off) .. 65.535 s, got "
                                   f"{d.watchdog_s}")

    def _unique(self, what: str, items: list[object]) -> None:
        seen = set()
        for x in items:
            if x in seen:
                raise RigFileError(f"{self.source}: duplicate {what} '{x}'")
            seen.add(x)

    # -- derived ---------------------------------------------------------------------------
    def edges_per_rev(self, sensor: Sensor | str) -> int:
        """Edges per revolution of one sensor's captured channel A (both edges): on a toothed
        wheel, those of the present teeth."""
        s = self.sensor(sensor) if isinstance(sensor, str) else sensor
        per_cycle = 2 if self.capture.edge_mode == "both" else 1
        if self.encoder.toothed:
            return len(self.encoder.present_teeth) * per_cycle
        return self.encoder.pole_pairs * s.interpolation * per_cycle

    def sensor(self, name: str) -> Sensor:
        """The sensor of that name."""
        for s in self.sensors:
            if s.name == name:
                return s
        raise RigFileError(f"{self.source}: no [[sensor]] named '{name}'")

    def test_bearing(self) -> Bearing | None:
        """The (first) bearing with role = "test", if any."""
        for b in self.bearings:
            if b.role == "test":
                return b
        return None

    @property
    def n_digital(self) -> int:
        """Digital channels the core must have (highest sensor channel + 1)."""
        return max((s.channel for s in self.sensors), default=-1) + 1

    @property
    def analog_channels(self) -> tuple[tuple[str, int], ...]:
        """(name, analog channel) of every probe and accelerometer (``/analog/<name>``)."""
        return tuple([(p.name, p.channel) for p in self.probes]
                     + [(a.name, a.channel) for a in self.accelerometers])

    def accelerometer(self, name: str) -> Accelerometer:
        """The accelerometer of that name."""
        for a in self.accelerometers:
            if a.name == name:
                return a
        raise RigFileError(f"{self.source}: no [[accelerometer]] named '{name}'")

    @property
    def n_analog(self) -> int:
        """Analog channels the core must have (highest probe or accelerometer channel + 1,
        or 0)."""
        return max((ch for _, ch in self.analog_channels), default=-1) + 1

    def core_registers(self) -> dict[str, int]:
        """Register values that configure the capture core for this rig."""
        c = self.capture
        mode = {"rising": 1, "falling": 2, "both": 3}[c.edge_mode]
        en = 0
        edge_mode = 0
        for s in self.sensors:
            en |= 1 << s.channel
            edge_mode |= mode << (2 * s.channel)
        an = 0
        for _, ch in self.analog_channels:
            an |= 1 << ch
        return {
            "ChannelEnable": en,
            "EdgeMode": edge_mode,
            "GlitchFilterTicks": c.glitch_filter_ticks,
            "AnalogEnable": an,
            "AnalogPeriodTicks": (int(round(c.clock_hz / c.analog_rate_hz))
                                  if c.analog_rate_hz else 0),
            "HeartbeatPeriodTicks": int(round(c.heartbeat_period_s * c.clock_hz)),
        }

    def to_dict(self) -> dict[str, Any]:
        """Plain-data form (for JSON reports)."""
        return {"encoder": asdict(self.encoder), "sensor": [asdict(x) for x in self.sensors],
                "probe": [asdict(x) for x in self.probes], "capture": asdict(self.capture),
                "accelerometer": [asdict(x) for x in self.accelerometers],
                "bearing": [asdict(x) for x in self.bearings],
                "drive": asdict(self.drive) if self.drive else None}

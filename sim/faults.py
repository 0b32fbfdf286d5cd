"""Injected hardware faults of an emulation scenario (the ``[faults]`` section).

Each fault kind is a class registered in :data:`FAULT_KINDS` under its section name,
``[faults.<kind>]`` (one table) or ``[[faults.<kind>]]`` (several). A fault acts on the emulated
board only through the hooks of :class:`Fault`, which the emulator calls at fixed points of the
chain; the default of every hook changes nothing, so a kind overrides only the hooks it needs.
Faults that act through the core (back-pressure, the counter preload, pin changes) go through the
capture model's own inputs, so the core reacts exactly as the hardware would:

==================================  ==============================================================
hook                                where it acts (and the faults it is meant for)
==================================  ==============================================================
``blocked(clock_hz)``               output-ready blocked cycle intervals: the DMA stops draining
                                    (``host_stall``; the capture model handles the back-pressure)
``power_up(values)``                the controls' values when the session opens (a
                                    ``TimestampPreload`` left near the counter's wrap)
``arm_registers(values)``           register values loaded at arm
``identity(values)``                the identity registers and the bitfile signature the host
                                    reads at open (``firmware``)
``pin_changes(ch, c, lo, hi, ah)``  a digital channel's pin-change cycles ``c`` of the step
                                    [lo, hi) before the core sees them; ``ah``: the channel's
                                    changes already known after ``hi`` (``sensor_dropout``,
                                    ``glitch_burst``)
``words(words, pos)``               words on their way to the host buffer (``corrupt_words``)
``read_fails(words_read)``          whether the next FIFO read times out (``read_timeout``)
``reset()``                         forget the per-run state (called at every arm)
==================================  ==============================================================

Every fault is deterministic (seeded) and independent of how the emulator cuts time into steps,
so ``orbitrig.sim.emulation.generate_words`` gives the stream a host must record
(docs/explanation/reliability.md).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np

from orbitrig.fpga.registers import FIRMWARE_VERSION, firmware_version_word
from orbitrig.sim.errors import ScenarioError

_T60 = 1 << 60


class Fault:
    """Base of every fault kind: the identity behaviour of every hook."""

    kind: ClassVar[str] = ""
    keys: ClassVar[dict[str, tuple[type, Any]]] = {}

    def blocked(self, clock_hz: float) -> np.ndarray:
        """Blocked output [start, end) cycle intervals, shape (k, 2)."""
        return np.empty((0, 2), np.int64)

    def power_up(self, values: dict[str, int]) -> dict[str, int]:
        """Control values of the board when the session opens (and after ``reset()``)."""
        return values

    def arm_registers(self, values: dict[str, int]) -> dict[str, int]:
        """Register values used at arm."""
        return values

    def identity(self, values: dict[str, Any]) -> dict[str, Any]:
        """Identity registers (FirmwareId, FirmwareVersion, …) and ``signature``."""
        return values

    def pin_changes(self, channel: int, cycles: np.ndarray, lo: int, hi: int,
                    ahead: np.ndarray) -> np.ndarray:
        """Pin-change cycles of one digital channel within the step [lo, hi) (strictly
        increasing); ``ahead``: that channel's changes already computed from ``hi`` on."""
        return cycles

    def words(self, words: np.ndarray, position: int) -> np.ndarray:
        """Words delivered to the host buffer; ``position`` is the index of the first."""
        return words

    def read_fails(self, words_read: int) -> bool:
        """True if a FIFO read (of at least one word) must time out; ``words_read``: the words
        the host has read so far."""
        return False

    def reset(self) -> None:
        """Forget the state of the previous run (the emulator calls it at every arm)."""

    def describe(self) -> dict:
        """Plain values for the truth attributes."""
        return {"kind": self.kind, **{k: getattr(self, k) for k in self.keys}}

    @classmethod
    def build(cls, kw: dict[str, Any], rig: Any, tag: str) -> Fault:
        """The fault from its parsed keys (``rig``: the scenario's rig, for sensor names and
        the clock; ``tag`` names the table in errors)."""
        return cls(**kw)


def _window(at_s: float, duration_s: float, tag: str) -> None:
    if at_s < 0 or duration_s <= 0:
        raise ScenarioError(f"{tag}: need at_s >= 0 and duration_s > 0")


def _sensor_channel(rig: Any, name: str, tag: str) -> int:
    names = [s.name for s in rig.sensors]
    if name not in names:
        raise ScenarioError(f"{tag}.sensor = '{name}' is not a [[sensor]] of the rig "
                            f"(sensors: {', '.join(names)})")
    return int(rig.sensor(name).channel)


def _cycles(seconds: float, rig: Any) -> int:
    return int(round(seconds * float(rig.capture.clock_hz)))


@dataclass(frozen=True)
class HostStall(Fault):
    """The host stops draining the DMA for ``duration_s`` from ``at_s`` (emulated s): the core's
    FIFO fills and drops events, reporting them with an overflow record."""

    kind: ClassVar[str] = "host_stall"
    keys: ClassVar[dict[str, tuple[type, Any]]] = {"at_s": (float, None),
                                                   "duration_s": (float, None)}
    at_s: float = 0.0
    duration_s: float = 0.0

    def blocked(self, clock_hz: float) -> np.ndarray:
        a = int(round(self.at_s * clock_hz))
        b = int(round((self.at_s + self.duration_s) * clock_hz))
        return np.array([[a, b]], dtype=np.int64)

    @classmethod
    def build(cls, kw: dict[str, Any], rig: Any, tag: str) -> Fault:
        _window(kw["at_s"], kw["duration_s"], tag)
        return cls(**kw)


@dataclass(frozen=True, eq=False)
class SensorDropout(Fault):
    """Sensor ``sensor`` stops for ``duration_s`` from ``at_s``: its A line holds the level it
    had (a lost supply or a loose connector); at the end the line takes the sensor's real level
    again (one edge if it differs), and edges continue as the shaft turned meanwhile. The core
    never sees the edges in between, so no sequence number jumps: the host finds the hole from
    the edge timing (docs/how-to/recover-from-faults.md)."""

    kind: ClassVar[str] = "sensor_dropout"
    keys: ClassVar[dict[str, tuple[type, Any]]] = {
        "sensor": (str, None), "at_s": (float, None), "duration_s": (float, None)}
    sensor: str = ""
    at_s: float = 0.0
    duration_s: float = 0.0
    channel: int = -1
    start_cycle: int = 0
    end_cycle: int = 0
    _run: dict = field(default_factory=dict, compare=False, repr=False)

    @classmethod
    def build(cls, kw: dict[str, Any], rig: Any, tag: str) -> Fault:
        _window(kw["at_s"], kw["duration_s"], tag)
        return cls(**kw, channel=_sensor_channel(rig, kw["sensor"], tag),
                   start_cycle=_cycles(kw["at_s"], rig),
                   end_cycle=_cycles(kw["at_s"] + kw["duration_s"], rig))

    def reset(self) -> None:
        self._run.clear()

    def pin_changes(self, channel: int, cycles: np.ndarray, lo: int, hi: int,
                    ahead: np.ndarray) -> np.ndarray:
        a, b = self.start_cycle, self.end_cycle
        if channel != self.channel or hi <= a or lo > b:
            return cycles
        inside = (cycles >= a) & (cycles < b)
        removed = self._run.get("removed", 0) + int(np.count_nonzero(inside))
        self._run["removed"] = removed
        out = cycles[~inside]
        if lo <= b < hi and removed % 2:
            # the line takes the sensor's real level again at b
            j = int(np.searchsorted(out, b))
            out = np.delete(out, j) if j < out.size and out[j] == b else np.insert(out, j, b)
        return out


@dataclass(frozen=True, eq=False)
class GlitchBurst(Fault):
    """``pulses`` short pulses on sensor ``sensor``'s line within ``duration_s`` from ``at_s``
    (interference on the cable), each ``min_width_ticks`` .. ``max_width_ticks`` cycles wide
    (default: the rig's glitch filter G − 2 .. G + 2, so some are filtered and some pass as a
    pair of edges). Positions and widths are seeded; a pulse that would come within a few filter
    lengths of a real edge is left out, so every pulse that passes is a clean pair of edges."""

    kind: ClassVar[str] = "glitch_burst"
    keys: ClassVar[dict[str, tuple[type, Any]]] = {
        "sensor": (str, None), "at_s": (float, None), "duration_s": (float, None),
        "pulses": (int, 20), "min_width_ticks": (int, -1), "max_width_ticks": (int, -1),
        "seed": (int, 0)}
    sensor: str = ""
    at_s: float = 0.0
    duration_s: float = 0.0
    pulses: int = 20
    min_width_ticks: int = -1
    max_width_ticks: int = -1
    seed: int = 0
    channel: int = -1
    starts: np.ndarray = field(default_factory=lambda: np.empty(0, np.int64), repr=False)
    widths: np.ndarray = field(default_factory=lambda: np.empty(0, np.int64), repr=False)
    guard: int = 0
    _run: dict = field(default_factory=dict, compare=False, repr=False)

    @classmethod
    def build(cls, kw: dict[str, Any], rig: Any, tag: str) -> Fault:
        _window(kw["at_s"], kw["duration_s"], tag)
        g = max(1, int(rig.capture.glitch_filter_ticks))
        lo = kw["min_width_ticks"] if kw["min_width_ticks"] >= 0 else max(1, g - 2)
        hi = kw["max_width_ticks"] if kw["max_width_ticks"] >= 0 else g + 2
        if not 1 <= lo <= hi:
            raise ScenarioError(f"{tag}: need 1 <= min_width_ticks <= max_width_ticks "
                                f"(got {lo}, {hi})")
        if kw["pulses"] < 1:
            raise ScenarioError(f"{tag}.pulses: need at least 1 pulse (got {kw['pulses']})")
        kw.update(min_width_ticks=lo, max_width_ticks=hi)
        ch = _sensor_channel(rig, kw["sensor"], tag)
        a, b = _cycles(kw["at_s"], rig), _cycles(kw["at_s"] + kw["duration_s"], rig)
        rng = np.random.default_rng([kw["seed"] & 0xFFFFFFFF, ch, 0x474C4954])
        starts = np.sort(rng.integers(a, max(b - hi, a + 1), kw["pulses"]))
        widths = rng.integers(lo, hi + 1, kw["pulses"])
        # the filter must see every pulse on its own: pulses never overlap or touch
        guard = 2 * (g + hi) + 4
        keep = np.ones(starts.size, bool)
        last_end = -(1 << 62)
        for i in range(starts.size):     # once per pulse, at load time
            if starts[i] - guard <= last_end:
                keep[i] = False
            else:
                last_end = starts[i] + widths[i]
        return cls(**kw, channel=ch, starts=starts[keep].astype(np.int64),
                   widths=widths[keep].astype(np.int64), guard=guard)

    def describe(self) -> dict:
        d = super().describe()
        d["placed_pulses"] = int(self.starts.size)
        return d

    def reset(self) -> None:
        self._run.clear()

    def pin_changes(self, channel: int, cycles: np.ndarray, lo: int, hi: int,
                    ahead: np.ndarray) -> np.ndarray:
        p, w = self.starts, self.widths
        if channel != self.channel or p.size == 0 or hi <= p[0] or lo > p[-1] + w[-1]:
            if channel == self.channel and cycles.size:
                self._run["last_real"] = int(cycles[-1])
            return cycles
        ok = self._run.setdefault("ok", np.zeros(p.size, bool))
        new = np.flatnonzero((p >= lo) & (p < hi))
        if new.size:
            # a pulse is placed only where no real edge is near it (decided once, in the step
            # that holds its start; `ahead` covers a real edge just after the step)
            real = np.concatenate((cycles, ahead))
            g = self.guard
            a = np.searchsorted(real, p[new] - g, side="left")
            b = np.searchsorted(real, p[new] + w[new] + g, side="right")
            clear = (b == a) & (p[new] - g > self._run.get("last_real", -(1 << 62)))
            ok[new] = clear
        if cycles.size:
            self._run["last_real"] = int(cycles[-1])
        tog = np.concatenate((p[ok], p[ok] + w[ok]))
        tog = tog[(tog >= lo) & (tog < hi)]
        if tog.size == 0:
            return cycles
        return np.sort(np.concatenate((cycles, tog)))


@dataclass(frozen=True)
class CounterPreload(Fault):
    """The board's ``TimestampPreload`` control holds ``start_tick`` when the session opens
    (left there by a previous program): the core's 60-bit counter starts at that tick at arm.
    Near 2⁴⁰ the events' 40-bit timestamps wrap during the run, near 2⁶⁰ the counter
    itself."""

    kind: ClassVar[str] = "counter_preload"
    keys: ClassVar[dict[str, tuple[type, Any]]] = {"start_tick": (int, None)}
    start_tick: int = 0

    @classmethod
    def build(cls, kw: dict[str, Any], rig: Any, tag: str) -> Fault:
        if not 0 <= kw["start_tick"] < _T60:
            raise ScenarioError(f"{tag}.start_tick: need 0 <= start_tick < 2**60 (the counter "
                                f"is 60 bits), got {kw['start_tick']}")
        return cls(**kw)

    def power_up(self, values: dict[str, int]) -> dict[str, int]:
        return {**values, "TimestampPreload": self.start_tick}

    def arm_registers(self, values: dict[str, int]) -> dict[str, int]:
        # a host that writes the preload itself wins (the session passes the control's value)
        return values if "TimestampPreload" in values else {**values,
                                                             "TimestampPreload": self.start_tick}


@dataclass(frozen=True, eq=False)
class ReadTimeout(Fault):
    """Once the host has read ``after_words`` words since arm, its next ``reads`` DMA FIFO
    reads (of at least one word) time out with ``nifpga.status.FifoTimeoutError`` although the
    data is there (a transfer that stalls in the driver); nothing is lost unless the host then
    falls behind. Counted in words read, so the fault lands at the same place of the stream
    whatever the pacing."""

    kind: ClassVar[str] = "read_timeout"
    keys: ClassVar[dict[str, tuple[type, Any]]] = {"after_words": (int, None), "reads": (int, 1)}
    after_words: int = 0
    reads: int = 1
    _run: dict = field(default_factory=dict, compare=False, repr=False)

    @classmethod
    def build(cls, kw: dict[str, Any], rig: Any, tag: str) -> Fault:
        if kw["after_words"] < 0 or kw["reads"] < 1:
            raise ScenarioError(f"{tag}: need after_words >= 0 and reads >= 1")
        return cls(**kw)

    def reset(self) -> None:
        self._run.clear()

    def read_fails(self, words_read: int) -> bool:
        n = self._run.get("failed", 0)
        if words_read >= self.after_words and n < self.reads:
            self._run["failed"] = n + 1
            return True
        return False


def _version_word(v: Any, tag: str) -> int:
    if isinstance(v, int) and not isinstance(v, bool):
        return v
    try:
        major, minor, patch = (int(x) for x in str(v).split("."))
        return firmware_version_word((major, minor, patch))
    except (ValueError, TypeError):
        raise ScenarioError(f"{tag}.firmware_version: give \"major.minor.patch\" (e.g. "
                            f"\"{'.'.join(str(x) for x in FIRMWARE_VERSION)}\") or the "
                            f"register word, got {v!r}") from None


@dataclass(frozen=True)
class FirmwareMismatch(Fault):
    """The board reports another firmware: ``firmware_id`` (FirmwareId), ``firmware_version``
    (\"2.0.0\" or the register word), ``signature`` (the bitfile signature) and/or ``clock_hz``
    (ClockHz) replace what the emulated core would say."""

    kind: ClassVar[str] = "firmware"
    keys: ClassVar[dict[str, tuple[type, Any]]] = {
        "firmware_id": (int, -1), "firmware_version": (object, ""), "signature": (str, ""),
        "clock_hz": (int, -1)}
    firmware_id: int = -1
    firmware_version: Any = ""
    signature: str = ""
    clock_hz: int = -1

    @classmethod
    def build(cls, kw: dict[str, Any], rig: Any, tag: str) -> Fault:
        if kw["firmware_id"] < 0 and kw["firmware_version"] == "" and not kw["signature"] \
                and kw["clock_hz"] < 0:
            raise ScenarioError(f"{tag}: give at least one of firmware_id, firmware_version, "
                                "signature, clock_hz")
        if kw["firmware_version"] != "":
            _version_word(kw["firmware_version"], tag)
        return cls(**kw)

    def identity(self, values: dict[str, Any]) -> dict[str, Any]:
        out = dict(values)
        if self.firmware_id >= 0:
            out["FirmwareId"] = self.firmware_id & 0xFFFFFFFF
        if self.firmware_version != "":
            out["FirmwareVersion"] = _version_word(self.firmware_version, "")
        if self.signature:
            out["signature"] = self.signature.upper()
        if self.clock_hz >= 0:
            out["ClockHz"] = self.clock_hz
        return out


@dataclass(frozen=True, eq=False)
class CorruptWords(Fault):
    """Words ``first_word``, ``first_word + spacing``, … (``count`` of them; indices in the
    stream delivered since arm) are damaged on their way to the host: ``mode = "zero"``
    replaces each by the all-zero word (invalid by the spec), ``"flip"`` flips one seeded bit of
    each (which may still decode as a valid word with a wrong field: what the decoder's
    consistency checks are for)."""

    kind: ClassVar[str] = "corrupt_words"
    keys: ClassVar[dict[str, tuple[type, Any]]] = {
        "first_word": (int, None), "count": (int, 1), "spacing": (int, 1), "mode": (str, "zero"),
        "seed": (int, 0)}
    first_word: int = 0
    count: int = 1
    spacing: int = 1
    mode: str = "zero"
    seed: int = 0
    bits: np.ndarray = field(default_factory=lambda: np.empty(0, np.uint64), repr=False)

    @classmethod
    def build(cls, kw: dict[str, Any], rig: Any, tag: str) -> Fault:
        if kw["first_word"] < 0 or kw["count"] < 1 or kw["spacing"] < 1:
            raise ScenarioError(f"{tag}: need first_word >= 0, count >= 1 and spacing >= 1")
        if kw["mode"] not in ("zero", "flip"):
            raise ScenarioError(f"{tag}.mode must be \"zero\" or \"flip\", got {kw['mode']!r}")
        rng = np.random.default_rng([kw["seed"] & 0xFFFFFFFF, 0x464C4950])
        bits = rng.integers(0, 64, kw["count"]).astype(np.uint64)
        return cls(**kw, bits=bits)

    def positions(self) -> np.ndarray:
        """Stream indices of the damaged words."""
        return self.first_word + self.spacing * np.arange(self.count, dtype=np.int64)

    def words(self, words: np.ndarray, position: int) -> np.ndarray:
        n = words.size
        k_lo = max(0, -(-(position - self.first_word) // self.spacing))
        k_hi = min(self.count, -(-(position + n - self.first_word) // self.spacing))
        if k_hi <= k_lo:
            return words
        k = np.arange(k_lo, k_hi)
        idx = self.first_word + self.spacing * k - position
        out = words.copy()
        if self.mode == "zero":
            out[idx] = 0
        else:
            out[idx] ^= np.left_shift(np.uint64(1), self.bits[k])
        return out


FAULT_KINDS: dict[str, type[Fault]] = {c.kind: c for c in (
    HostStall, SensorDropout, GlitchBurst, CounterPreload, ReadTimeout, FirmwareMismatch,
    CorruptWords)}


@dataclass(frozen=True)
class FaultSet:
    """All faults of a scenario, applied in file order."""

    faults: tuple[Fault, ...] = ()

    def blocked(self, clock_hz: float) -> np.ndarray:
        """Every blocked output interval (merged by the capture model)."""
        parts = [f.blocked(clock_hz) for f in self.faults]
        return np.concatenate(parts) if parts else np.empty((0, 2), np.int64)

    def power_up(self, values: dict[str, int]) -> dict[str, int]:
        """Control values at power-up after every fault."""
        for f in self.faults:
            values = f.power_up(values)
        return values

    def arm_registers(self, values: dict[str, int]) -> dict[str, int]:
        """Register values at arm after every fault."""
        for f in self.faults:
            values = f.arm_registers(values)
        return values

    def identity(self, values: dict[str, Any]) -> dict[str, Any]:
        """Identity the host reads, after every fault."""
        for f in self.faults:
            values = f.identity(values)
        return values

    def pin_changes(self, channel: int, cycles: np.ndarray, lo: int, hi: int,
                    ahead: np.ndarray) -> np.ndarray:
        """Pin changes of the step [lo, hi) after every fault."""
        for f in self.faults:
            cycles = f.pin_changes(channel, cycles, lo, hi, ahead)
        return cycles

    def words(self, words: np.ndarray, position: int) -> np.ndarray:
        """Delivered words after every fault."""
        for f in self.faults:
            words = f.words(words, position)
        return words

    def read_fails(self, words_read: int) -> bool:
        """True if any fault fails the read that follows ``words_read`` words (each fault that
        fails it counts the read)."""
        return any([f.read_fails(words_read) for f in self.faults])

    def reset(self) -> None:
        """Forget every fault's per-run state (at arm)."""
        for f in self.faults:
            f.reset()

    def describe(self) -> list[dict]:
        """Plain values for the truth attributes."""
        return [f.describe() for f in self.faults]


def _value(typ: type, v: Any, tag: str, key: str) -> Any:
    if typ is float:
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise ScenarioError(f"{tag}.{key}: expected a number, got {v!r}")
        return float(v)
    if typ is int:
        if isinstance(v, bool) or not isinstance(v, int):
            raise ScenarioError(f"{tag}.{key}: expected an integer, got {v!r}")
        return v
    if typ is str:
        if not isinstance(v, str):
            raise ScenarioError(f"{tag}.{key}: expected a string, got {v!r}")
        return v
    return v


def parse_faults(table: Any, where: str, rig: Any = None) -> FaultSet:
    """The ``[faults]`` section (``where`` names the file in errors; ``rig`` the scenario's rig,
    which faults on a sensor need)."""
    if table is None:
        return FaultSet()
    if not isinstance(table, dict):
        raise ScenarioError(f"{where}: [faults] must be a table of fault kinds")
    out: list[Fault] = []
    for kind, val in table.items():
        cls = FAULT_KINDS.get(kind)
        if cls is None:
            raise ScenarioError(f"{where}: [faults.{kind}] is not a fault kind (known: "
                                f"{', '.join(sorted(FAULT_KINDS))})")
        items = val if isinstance(val, list) else [val]
        for n, item in enumerate(items, start=1):
            tag = f"[faults.{kind}]" + (f" #{n}" if isinstance(val, list) else "")
            if not isinstance(item, dict):
                raise ScenarioError(f"{where}: {tag} must be a table")
            kw = {}
            for key, v in item.items():
                if key not in cls.keys:
                    raise ScenarioError(f"{where}: {tag}: unknown key '{key}' (known keys: "
                                        f"{', '.join(sorted(cls.keys))})")
                kw[key] = _value(cls.keys[key][0], v, f"{where}: {tag}", key)
            for key, (_, default) in cls.keys.items():
                if key not in kw:
                    if default is None:
                        raise ScenarioError(f"{where}: {tag}: missing required key '{key}'")
                    kw[key] = default
            if rig is None and "sensor" in cls.keys:
                raise ScenarioError(f"{where}: {tag} needs the scenario's rig")
            out.append(cls.build(kw, rig, f"{where}: {tag}"))
    return FaultSet(tuple(out))

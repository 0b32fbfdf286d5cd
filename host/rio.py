"""Sessions: open a board by resource name and check its firmware before anything is written.

``RIO0``, ``PXI1Slot2`` or ``rio://host/RIO0`` open a real ``nifpga.Session`` (nifpga is
imported only then; the NI-RIO C library loads when the session is created). Any other
``scheme:target`` (``sim:examples/paper-bench.toml``) is looked up in the ``orbitrig.resources``
entry-point group and the factory is called as ``factory(target, bitfile=None, **options)``; this
is how the emulator is reached without ``host`` importing ``sim``.

A real board's bitfile is checked before the session opens (:func:`check_bitfile`): the ``Words``
DMA FIFO (U64, target-to-host), every register of :func:`orbitrig.fpga.registers.register_map`
with its type and direction, the signature. Its session options are nifpga's own
(:data:`RIO_OPTIONS`); any other is refused, naming it. ``reset_if_last_session_on_exit=true``
resets the FPGA VI when the session closes. DMA reads go into numpy arrays
(:class:`NumpyWordFifo`), never through per-word Python objects.

The environment variable ``ORBITRIG_NIFPGA_LIBRARY=NAME:ARG`` replaces the NI-RIO C library
with the stand-in registered as ``NAME`` in the ``orbitrig.nifpga_libraries`` entry-point group
(``sim:SCENARIO.toml``: the emulated sbRIO behind ``RIO0``) before the session is created, so the
real nifpga code path runs without NI drivers.

After opening, the firmware identity and major version, the bitfile signature (against the rig
file's ``[capture] signature`` when set), the capture clock and the channel counts are checked.
Every check only *reads*: a mismatch closes the session and stops with :class:`FirmwareError`
before any register is written.
"""

from __future__ import annotations

import ctypes
import os
import re
from dataclasses import asdict, dataclass
from importlib.metadata import EntryPoint, entry_points
from pathlib import Path
from collections.abc import Mapping
from typing import Any

import numpy as np

from orbitrig.fpga.bitfile import LV_TYPES, TARGET_TO_HOST, fifo_directions
from orbitrig.fpga.board import (EmulatedBoard, FpgaSession, GroundTruth, ReadValues,
                                 SessionRegister, WordFifo)
from orbitrig.fpga.errors import OrbitrigError
from orbitrig.fpga.registers import DMA_FIFO_NAME, FIRMWARE_ID, FIRMWARE_VERSION, register_map
from orbitrig.fpga.rig import Rig
from orbitrig.host.errors import FirmwareError, ResourceError

RESOURCE_GROUP = "orbitrig.resources"
LIBRARY_GROUP = "orbitrig.nifpga_libraries"
LIBRARY_ENV = "ORBITRIG_NIFPGA_LIBRARY"
#: the session options of a real board: nifpga.Session's keywords
RIO_OPTIONS = ("no_run", "reset_if_last_session_on_exit")
_SCHEME = re.compile(r"^([A-Za-z][A-Za-z0-9+.-]*):(.*)$", re.S)
_NI_NAME = re.compile(r"^[A-Za-z][A-Za-z0-9_]*$")

DRIVER_HINT = ("install NI-RIO on this computer (NI Linux Device Drivers: "
               "https://www.ni.com/en/support/downloads/drivers/download.ni-linux-device-drivers.html)"
               " or run orbitrig on the sbRIO itself (NI-RIO through NI MAX); without hardware use "
               "--scenario FILE.toml (resource sim:FILE.toml)")


@dataclass(frozen=True)
class FirmwareInfo:
    """What the board's read-only registers and bitfile say about its firmware."""

    firmware_id: int
    version: str          # "major.minor.patch"
    clock_hz: int
    n_digital: int
    n_analog: int
    fifo_depth: int       # the core's output FIFO (words)
    signature: str        # bitfile signature ("" when unknown)

    def as_attrs(self) -> dict[str, Any]:
        """Plain values for a recording's root attributes (prefixed ``firmware_`` there)."""
        return asdict(self)


def parse_resource(resource: str) -> tuple[str, str]:
    """Split a resource name into (backend, target): ``("rio", "RIO0")``,
    ``("rio", "rio://host/RIO0")``, ``("sim", "examples/paper-bench.toml")``."""
    r = str(resource).strip()
    if not r:
        raise ResourceError("empty resource name: use RIO0, rio://host/RIO0 or sim:<scenario.toml>")
    m = _SCHEME.match(r)
    if m is None:
        if not _NI_NAME.match(r):
            raise ResourceError(f"resource '{r}' is not a resource name: use RIO0, "
                                "rio://host/RIO0 or sim:<scenario.toml>")
        return "rio", r
    scheme, target = m.group(1).lower(), m.group(2)
    if scheme == "rio":
        if not target.startswith("//") or not target[2:].strip("/"):
            raise ResourceError(f"resource '{r}': a remote board is named rio://HOST/RIO0")
        return "rio", r
    if not target:
        raise ResourceError(f"resource '{r}': nothing after '{scheme}:' (e.g. sim:scenario.toml)")
    return scheme, target


def backends() -> dict[str, EntryPoint]:
    """The registered resource backends (entry points of ``orbitrig.resources``) by name."""
    return {ep.name.lower(): ep for ep in entry_points(group=RESOURCE_GROUP)}


class BoardSession:
    """An open, checked session: the board's session plus what the host learned about it.

    It has the Session surface the host uses (``registers``, ``fifos``, ``close``, context
    manager), :meth:`read`/:meth:`write` of one register, and ``resource``, ``firmware``,
    ``rig`` (the one checked against: given, or the emulated board's own), ``truth`` (an
    emulated board's ground truth, else None) and ``emulated``. ``session`` is the board's
    own session (``nifpga.Session`` or an :class:`~orbitrig.fpga.board.EmulatedBoard`).
    """

    def __init__(self, session: FpgaSession, resource: str, firmware: FirmwareInfo,
                 rig: Rig | None, emulated: bool) -> None:
        self.session = session
        self.resource = resource
        self.firmware = firmware
        self.rig = rig
        self.emulated = emulated
        self.truth: GroundTruth | None = (session.truth if isinstance(session, EmulatedBoard)
                                          else None)
        self._closed = False
        self._fifos: Mapping[str, WordFifo] = session.fifos
        if not emulated:
            self._fifos = {name: NumpyWordFifo(f) if name == DMA_FIFO_NAME else f
                           for name, f in session.fifos.items()}

    @property
    def registers(self) -> Mapping[str, SessionRegister]:
        """``registers[name].read()/.write(v)`` (names of
        ``orbitrig.fpga.registers.register_map``)."""
        return self.session.registers

    @property
    def fifos(self) -> Mapping[str, WordFifo]:
        """``fifos["Words"]``: the target-to-host DMA FIFO (a real board's reads into numpy)."""
        return self._fifos

    def read(self, name: str) -> int:
        """Read one register (int)."""
        return int(self.session.registers[name].read())

    def write(self, name: str, value: int) -> None:
        """Write one register."""
        self.session.registers[name].write(value)

    def ensure_running(self) -> None:
        """Run a real board's FPGA VI if it is not running (opened with ``no_run``: its
        controls are written first, then it runs)."""
        if self.emulated:
            return
        state = getattr(self.session, "fpga_vi_state", None)
        if state is not None and getattr(state, "name", "Running") != "Running":
            self.session.run()  # type: ignore[attr-defined]

    def close(self) -> None:
        """Close the underlying session (once), as its context manager does: a real board's
        ``reset_if_last_session_on_exit`` option decides whether the FPGA VI is reset."""
        if not self._closed:
            self._closed = True
            self.session.__exit__(None, None, None)

    def __enter__(self) -> BoardSession:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def open_session(resource: str, bitfile: str | Path | None = None, *, rig: Rig | None = None,
                 **options: Any) -> BoardSession:
    """Open the board named ``resource`` and check its firmware (nothing is written).

    ``bitfile``: the ``.lvbitx`` for a real board (default: the rig's ``[capture] bitfile``,
    relative to the rig file); ``rig``: the rig file to check against (an emulated board brings
    its own as ``session.rig``); ``options`` go to the backend (e.g. ``pace="fast"``).
    Raises :class:`ResourceError` (cannot open) or :class:`FirmwareError` (wrong firmware).
    """
    backend, target = parse_resource(resource)
    if bitfile is None and rig is not None and rig.capture.bitfile:
        bitfile = _relative_to_rig(rig, rig.capture.bitfile)
    session: FpgaSession
    if backend == "rio":
        session, signature = _open_rio(target, bitfile, rig, options)
        emulated = False
    else:
        session = _open_backend(resource, backend, target, bitfile, options)
        signature = session.bitfile_signature if isinstance(session, EmulatedBoard) else ""
        emulated = True
    board_rig = rig
    if board_rig is None and isinstance(session, EmulatedBoard):
        board_rig = session.rig
    try:
        firmware = check_firmware(session, resource, board_rig, signature)
    except BaseException:
        session.close()
        raise
    return BoardSession(session, resource, firmware, board_rig, emulated)


def _relative_to_rig(rig: Rig, path: str) -> Path:
    p = Path(path).expanduser()
    if not p.is_absolute() and rig.source and not rig.source.startswith("<"):
        p = Path(rig.source).resolve().parent / p
    return p


def _open_backend(resource: str, backend: str, target: str, bitfile: str | Path | None,
                  options: dict[str, Any]) -> FpgaSession:
    eps = backends()
    ep = eps.get(backend)
    if ep is None:
        known = ", ".join(sorted({"rio", *eps}))
        raise ResourceError(f"resource '{resource}': no backend '{backend}' (known: {known})")
    try:
        factory = ep.load()
    except Exception as exc:  # noqa: BLE001 - report any import failure of the plug-in
        raise ResourceError(f"resource '{resource}': backend '{backend}' ({ep.value}) cannot be "
                            f"loaded ({type(exc).__name__}: {exc}); reinstall orbitrig "
                            "(pip install -e .)") from None
    try:
        session: FpgaSession = factory(target, bitfile=None if bitfile is None else str(bitfile),
                                       **options)
        return session
    except OrbitrigError:
        raise
    except TypeError as exc:
        raise ResourceError(f"resource '{resource}': backend '{backend}' rejected the options "
                            f"{sorted(options)} ({exc})") from None
    except Exception as exc:  # noqa: BLE001 - any failure of the plug-in becomes one line
        raise ResourceError(f"resource '{resource}': backend '{backend}' failed to open "
                            f"({type(exc).__name__}: {exc})") from None


def bitfile_signature(path: str | Path) -> str:
    """The signature of a ``.lvbitx`` bitfile (upper-case hex), parsed without NI drivers."""
    return str(_load_bitfile(Path(path)).signature)


def _load_bitfile(path: Path) -> Any:
    try:
        import nifpga
    except ImportError:
        raise ResourceError("the nifpga package is missing: pip install nifpga (PyPI), then "
                            + DRIVER_HINT) from None
    if not path.is_file():
        raise ResourceError(f"{path}: bitfile not found (set [capture] bitfile in the rig file "
                            "or pass --bitfile)")
    try:
        return nifpga.Bitfile(str(path))
    except Exception as exc:  # noqa: BLE001 - nifpga raises bare XML/attribute errors
        raise ResourceError(f"{path}: not a LabVIEW FPGA bitfile (.lvbitx) "
                            f"({type(exc).__name__}: {exc})") from None


def _open_rio(resource: str, bitfile: str | Path | None, rig: Rig | None,
              options: dict[str, Any]) -> tuple[FpgaSession, str]:
    if bitfile is None or str(bitfile) == "":
        raise ResourceError(f"{resource}: a real board needs its bitfile: set [capture] bitfile "
                            "in the rig file or pass --bitfile FILE.lvbitx")
    unknown = sorted(set(options) - set(RIO_OPTIONS))
    if unknown:
        raise ResourceError(f"{resource}: unknown session option '{unknown[0]}' for a real board "
                            f"(known: {', '.join(RIO_OPTIONS)}; --pace is for the emulator)")
    bf = _load_bitfile(Path(bitfile))
    check_bitfile(bf, Path(bitfile))
    check_signature(bf.signature, rig, str(bitfile))
    _install_library()
    import nifpga
    from nifpga import status
    from nifpga.statuscheckedlibrary import LibraryNotFoundError
    try:
        session = nifpga.Session(bf, resource, **options)
    except LibraryNotFoundError:
        raise ResourceError(f"{resource}: the NI-RIO driver (libNiFpga) is not installed: "
                            + DRIVER_HINT) from None
    except OSError as exc:
        raise ResourceError(f"{resource}: the NI-RIO driver cannot be loaded ({exc}): "
                            "reinstall NI-RIO") from None
    except status.SignatureMismatchError:
        raise FirmwareError(f"{resource}: the board reports a signature mismatch for {bitfile}: "
                            "recompile or download the bitfile the rig uses") from None
    except status.InvalidResourceNameError:
        raise ResourceError(f"{resource}: no such RIO device: check the name in NI MAX "
                            "(e.g. RIO0, or rio://HOST/RIO0 for a remote target)") from None
    except status.ErrorStatus as exc:
        raise ResourceError(f"{resource}: NI-RIO error {exc.get_code()} "
                            f"({exc.get_code_string()}) while opening {bitfile}") from None
    return session, bf.signature


def _install_library() -> None:
    """Install the NI-RIO library stand-in named by ``ORBITRIG_NIFPGA_LIBRARY``, if set."""
    spec = os.environ.get(LIBRARY_ENV, "").strip()
    if not spec:
        return
    name, _, arg = spec.partition(":")
    eps = {ep.name.lower(): ep for ep in entry_points(group=LIBRARY_GROUP)}
    ep = eps.get(name.strip().lower())
    if ep is None:
        raise ResourceError(f"{LIBRARY_ENV}={spec}: no NI-RIO library stand-in '{name}' "
                            f"(known: {', '.join(sorted(eps)) or 'none'}); unset it to use "
                            "the NI-RIO driver")
    try:
        ep.load()(arg)
    except OrbitrigError:
        raise
    except Exception as exc:  # noqa: BLE001 - any failure of the plug-in becomes one line
        raise ResourceError(f"{LIBRARY_ENV}={spec}: the stand-in failed to load "
                            f"({type(exc).__name__}: {exc})") from None


def check_bitfile(bf: Any, path: Path) -> None:
    """The bitfile must describe the capture core: the ``Words`` DMA FIFO of U64 words,
    target to host; every register of :func:`~orbitrig.fpga.registers.register_map` with its
    type and direction (indicator for ``R``, control otherwise); a signature. ``bf`` is the
    parsed ``nifpga.Bitfile``. Raises :class:`FirmwareError` naming the first item at fault."""
    hint = "load the orbitrig capture core's bitfile (see fpga/SPEC.md section 8)"
    if not str(bf.signature or "").strip():
        raise FirmwareError(f"{path}: the bitfile has no signature: {hint}")
    fifo = bf.fifos.get(DMA_FIFO_NAME)
    if fifo is None:
        raise FirmwareError(f"{path}: the bitfile has no DMA FIFO '{DMA_FIFO_NAME}': {hint}")
    if str(fifo.datatype) != "U64":
        raise FirmwareError(f"{path}: DMA FIFO '{DMA_FIFO_NAME}' has elements of type "
                            f"{fifo.datatype}, the core's are U64: {hint}")
    try:
        directions = fifo_directions(Path(path).read_text(encoding="utf-8", errors="replace"))
    except Exception as exc:  # noqa: BLE001 - nifpga read it; report anything else as one line
        raise FirmwareError(f"{path}: cannot read the DMA FIFO directions ({exc})") from None
    direction = directions.get(DMA_FIFO_NAME, "")
    if direction != TARGET_TO_HOST:
        raise FirmwareError(f"{path}: DMA FIFO '{DMA_FIFO_NAME}' is "
                            f"{direction or 'of no stated direction'}, the core's is "
                            f"{TARGET_TO_HOST}: {hint}")
    for name, reg in register_map().items():
        got = bf.registers.get(name)
        want_dir = "an indicator" if reg.access == "R" else "a control"
        if got is None:
            raise FirmwareError(f"{path}: the bitfile has no register '{name}' "
                                f"({reg.type}, {want_dir}): {hint}")
        got_type = str(got.datatype)
        if got.is_array() or got_type != reg.type:
            shown = f"an array of {got.datatype}" if got.is_array() else got_type
            raise FirmwareError(f"{path}: register '{name}' is {shown} in the bitfile, the "
                                f"core's is {reg.type} ({LV_TYPES[reg.type]}): {hint}")
        got_dir = "an indicator" if got.is_indicator else "a control"
        if got_dir != want_dir:
            raise FirmwareError(f"{path}: register '{name}' is {got_dir} in the bitfile, the "
                                f"core's is {want_dir}: {hint}")


class NumpyWordFifo:
    """A real board's ``Words`` FIFO (a ``nifpga`` ``_FIFO`` of U64) whose reads fill a numpy
    array through nifpga's status-checked ``ReadFifoU64`` entry point: no Python object per
    word. ``configure``/``start``/``stop`` and everything else go to nifpga's FIFO."""

    def __init__(self, fifo: Any) -> None:
        self._fifo = fifo
        # nifpga's _FIFO keeps its status-checked library, session and FIFO number (nifpga 22);
        # a FIFO without them is read through its own read() and converted
        try:
            self._read_u64: Any = fifo._nifpga["ReadFifoU64"]
            self._session = fifo._session
            self._number = fifo._number
        except (AttributeError, KeyError, TypeError):
            self._read_u64 = None

    def configure(self, requested_depth: int) -> int:
        """Host-side buffer depth (elements); returns the depth granted."""
        return int(self._fifo.configure(requested_depth))

    def start(self) -> None:
        """Start the DMA transfer."""
        self._fifo.start()

    def stop(self) -> None:
        """Stop the DMA transfer."""
        self._fifo.stop()

    def read(self, number_of_elements: int, timeout_ms: int = 0) -> ReadValues:
        """``ReadValues(uint64 array, elements_remaining)``: exactly ``number_of_elements``
        words, waiting up to ``timeout_ms`` ms (−1: forever); nifpga's errors as ``read``."""
        n = int(number_of_elements)
        if self._read_u64 is None:
            rv = self._fifo.read(n, timeout_ms)
            return ReadValues(np.asarray(rv.data, dtype=np.uint64), int(rv.elements_remaining))
        out = np.empty(n, np.uint64)
        remaining = ctypes.c_size_t()
        self._read_u64(self._session, self._number,
                       out.ctypes.data_as(ctypes.POINTER(ctypes.c_uint64)), n,
                       int(timeout_ms) & 0xFFFFFFFF, remaining)
        return ReadValues(out, int(remaining.value))

    def __getattr__(self, name: str) -> Any:
        return getattr(self._fifo, name)


def check_signature(signature: str, rig: Rig | None, what: str) -> None:
    """Compare a bitfile signature with the rig's ``[capture] signature`` (when that is set)."""
    if rig is None or not rig.capture.signature:
        return
    want = rig.capture.signature
    if signature.strip().upper() != want.strip().upper():
        raise FirmwareError(f"{what}: bitfile signature {signature or '(none)'} does not match "
                            f"[capture] signature {want} of {rig.source}: load the bitfile the rig "
                            "was set up with, or correct the rig file")


def _read(session: FpgaSession, name: str, resource: str) -> int:
    try:
        return int(session.registers[name].read())
    except KeyError:
        raise FirmwareError(f"{resource}: the firmware has no register '{name}': it is not the "
                            "orbitrig capture core; load the orbitrig bitfile") from None


def check_firmware(session: FpgaSession, resource: str, rig: Rig | None,
                   signature: str = "") -> FirmwareInfo:
    """Read and check the firmware identity, version, clock and channel counts (reads only)."""
    fid = _read(session, "FirmwareId", resource)
    if fid != FIRMWARE_ID:
        raise FirmwareError(f"{resource}: firmware id 0x{fid:08X} is not the orbitrig capture "
                            f"core (0x{FIRMWARE_ID:08X} 'ORBG'): load the orbitrig bitfile")
    word = _read(session, "FirmwareVersion", resource)
    version = (word >> 16 & 0xFF, word >> 8 & 0xFF, word & 0xFF)
    vtext = ".".join(str(v) for v in version)
    if version[0] != FIRMWARE_VERSION[0]:
        raise FirmwareError(f"{resource}: firmware version {vtext} is not supported by this host "
                            f"(needs {FIRMWARE_VERSION[0]}.x): load a {FIRMWARE_VERSION[0]}.x "
                            "bitfile or use a matching orbitrig")
    if rig is not None:
        check_signature(signature, rig, f"{resource}")
    info = FirmwareInfo(fid, vtext, _read(session, "ClockHz", resource),
                        _read(session, "NumDigital", resource),
                        _read(session, "NumAnalog", resource),
                        _read(session, "FifoDepth", resource), signature)
    try:
        session.fifos[DMA_FIFO_NAME]
    except KeyError:
        raise FirmwareError(f"{resource}: the firmware has no DMA FIFO '{DMA_FIFO_NAME}': load the "
                            "orbitrig bitfile") from None
    if rig is not None:
        check_rig_fits(info, rig, resource)
    return info


def check_rig_fits(info: FirmwareInfo, rig: Rig, resource: str) -> None:
    """The rig file must match the firmware's clock and channel counts."""
    if abs(info.clock_hz - rig.capture.clock_hz) > 0.5:
        raise FirmwareError(f"{resource}: the firmware's capture clock is {info.clock_hz} Hz but "
                            f"{rig.source} says [capture] clock_hz = {rig.capture.clock_hz:g}: "
                            "correct the rig file or load the matching bitfile")
    if rig.n_digital > info.n_digital:
        raise FirmwareError(f"{resource}: {rig.source} uses digital channel {rig.n_digital - 1} "
                            f"but the firmware has {info.n_digital} (0..{info.n_digital - 1}): "
                            "fix [[sensor]] channel")
    if rig.n_analog > info.n_analog:
        raise FirmwareError(f"{resource}: {rig.source} uses analog channel {rig.n_analog - 1} "
                            f"but the firmware has {info.n_analog}: fix the [[probe]] or "
                            "[[accelerometer]] channel")

"""A stand-in for the NI-RIO C library (``libNiFpga``) backed by the emulated sbRIO.

nifpga's Python layer (``nifpga.Session``, ``Bitfile``, ``_Register``, ``_FIFO`` and the status
checks of ``StatusCheckedLibrary``) calls the C library's ``NiFpgaDll_*`` entry points through
ctypes. This module gives those entry points as real ctypes function pointers
(``ctypes.CFUNCTYPE``) over Python functions that drive an
:class:`~orbitrig.sim.emulated_session.EmulatedSession`: every argument goes through ctypes'
conversions with the argument types nifpga declares, every result is an ``NiFpga_Status`` code
that nifpga turns into its own exceptions. Only the loading of the library is replaced:
:func:`install` makes ``nifpga.Session`` build its ``_NiFpga`` from these entry points instead of
``ctypes.cdll.LoadLibrary(find_library("NiFpga"))``; everything above runs unchanged.

The board: resource ``RIO0`` (also ``rio://HOST/RIO0``) is an emulated sbRIO running the
scenario given to :func:`install`, with the capture core's registers at the offsets of
:func:`orbitrig.fpga.bitfile.register_offsets` and the ``Words`` DMA FIFO (number 0, U64).
``NiFpgaDll_Open`` checks the bitfile's signature against the board's
(``SignatureMismatch``, −63106); ``NiFpgaDll_Close`` resets the board unless nifpga passes
``NO_RESET_IF_LAST_SESSION``. Entry points the core does not need (IRQs, host-to-target FIFOs,
arrays, peer-to-peer) are absent, which nifpga answers with ``VersionMismatch`` (−63194), as
for an older driver.

The host reaches it without importing ``sim``: the environment variable
``ORBITRIG_NIFPGA_LIBRARY=sim:SCENARIO.toml`` (options after ``?``, joined by ``&``:
``pace=fast``, ``duration_s=2``, ``threads=1``) names the ``orbitrig.nifpga_libraries``
entry point ``sim`` (this module's :func:`install`) and its argument;
``ORBITRIG_NIFPGA_LIBRARY=replay:WORDS.u64`` plays a recorded word stream instead
(:mod:`orbitrig.sim.nifpga_replay`, which needs no numba). This module loads the emulator only
when a scenario is installed.
"""

from __future__ import annotations

import ctypes
import threading
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol
from urllib.parse import parse_qsl

import numpy as np
import nifpga.nifpga as ni_lib
import nifpga.session as ni_session
from nifpga import status as ni_status
from nifpga.statuscheckedlibrary import (FunctionInfo, LibraryFunctionInfo, StatusCheckedFunctions,
                                         StatusCheckedLibrary, StatusType)

from orbitrig.fpga.bitfile import FIFO_NUMBER, register_offsets
from orbitrig.fpga.memory_board import MemoryWordFifo
from orbitrig.sim.errors import EmulatorError

RESOURCE = "RIO0"
_OK = 0
_SIGNATURE_MISMATCH = ni_status.SignatureMismatchError.CODE
_INVALID_RESOURCE = ni_status.InvalidResourceNameError.CODE
_INVALID_SESSION = ni_status.InvalidSessionError.CODE
_INVALID_PARAMETER = ni_status.InvalidParameterError.CODE
_SOFTWARE_FAULT = ni_status.SoftwareFaultError.CODE
_INFINITE = ni_lib.INFINITE_TIMEOUT
_OPTIONS = {"pace", "duration_s", "threads"}


class StandInBoard(Protocol):
    """The board behind ``RIO0``: an :class:`~orbitrig.sim.emulated_session.EmulatedSession`
    or a :class:`~orbitrig.sim.nifpga_replay.ReplayBoard`."""

    bitfile_signature: str
    words_fifo: MemoryWordFifo

    def read_register(self, name: str) -> int: ...
    def write_register(self, name: str, value: int) -> None: ...
    def run(self) -> None: ...
    def abort(self) -> None: ...
    def reset(self) -> None: ...
    def close(self) -> None: ...
    @property
    def fpga_vi_state(self) -> Any: ...


@dataclass
class _OpenSession:
    """One open session: its resource, its board and the regions it holds."""

    resource: str
    board: StandInBoard
    names: dict[int, str]
    regions: dict[int, np.ndarray] = field(default_factory=dict)


class EmulatedNiFpga:
    """The ``NiFpgaDll_*`` entry points over emulated boards (see the module docstring).

    ``board_factory(no_run)`` makes the board behind ``RIO0`` for each ``NiFpgaDll_Open``.
    ``calls`` counts the entry points called by name; ``closes`` lists ``(resource, reset)``
    for every close (``reset``: the board was reset, i.e. nifpga asked to reset on the last
    close)."""

    def __init__(self, board_factory: Callable[[bool], StandInBoard]) -> None:
        self._factory = board_factory
        self._lock = threading.Lock()
        self._sessions: dict[int, _OpenSession] = {}
        self._next_handle = 1
        self._next_region = 1
        self.calls: dict[str, int] = {}
        self.closes: list[tuple[str, bool]] = []
        self.last_error: BaseException | None = None

    # -- what nifpga loads -------------------------------------------------------------------
    def entry_point(self, name_in_library: str) -> Callable[..., int] | None:
        """The Python body of the C entry point ``name_in_library`` (None: not provided)."""
        impl = getattr(self, "_" + name_in_library.removeprefix("NiFpgaDll_"), None)
        if impl is None:
            return None
        short = name_in_library.removeprefix("NiFpgaDll_")

        def call(*args: Any) -> int:
            self.calls[short] = self.calls.get(short, 0) + 1
            try:
                return int(impl(*args))
            except ni_status.Status as exc:
                return int(exc.get_code())
            except BaseException as exc:  # noqa: BLE001 - a C function returns a status
                self.last_error = exc
                return _SOFTWARE_FAULT
        return call

    # -- sessions ------------------------------------------------------------------------------
    def _get(self, handle: int) -> _OpenSession:
        s = self._sessions.get(int(handle))
        if s is None:
            raise ni_status.InvalidSessionError("NiFpgaDll", ["session"], (handle,))
        return s

    def _Open(self, bitfile: bytes, signature: bytes, resource: bytes, attribute: int,
              session: Any) -> int:
        name = resource.decode("ascii", "replace")
        target = name.rsplit("/", 1)[-1] if name.startswith("rio://") else name
        if target != RESOURCE:
            return _INVALID_RESOURCE
        board = self._factory(bool(attribute & ni_lib.OPEN_ATTRIBUTE_NO_RUN))
        if signature.decode("ascii", "replace").upper() != board.bitfile_signature.upper():
            board.close()
            return _SIGNATURE_MISMATCH
        offsets = register_offsets()       # the same for every build of the core
        with self._lock:
            handle = self._next_handle
            self._next_handle += 1
            self._sessions[handle] = _OpenSession(name, board, {v: k for k, v in offsets.items()})
        session[0] = handle
        return _OK

    def _Close(self, handle: int, attribute: int) -> int:
        with self._lock:
            s = self._sessions.pop(int(handle), None)
        if s is None:
            return _INVALID_SESSION
        reset = not attribute & ni_lib.CLOSE_ATTRIBUTE_NO_RESET_IF_LAST_SESSION
        if reset:
            s.board.reset()
        s.board.close()
        self.closes.append((s.resource, reset))
        return _OK

    def _Run(self, handle: int, attribute: int) -> int:
        self._get(handle).board.run()
        return _OK

    def _Abort(self, handle: int) -> int:
        self._get(handle).board.abort()
        return _OK

    def _Reset(self, handle: int) -> int:
        self._get(handle).board.reset()
        return _OK

    def _Download(self, handle: int) -> int:
        self._get(handle).board.reset()
        return _OK

    def _GetFpgaViState(self, handle: int, state: Any) -> int:
        state[0] = self._get(handle).board.fpga_vi_state.value
        return _OK

    # -- registers -----------------------------------------------------------------------------
    def _name(self, s: _OpenSession, resource: int) -> str:
        name = s.names.get(int(resource) & 0x7FFFFFFF)
        if name is None:
            raise ni_status.InvalidParameterError("NiFpgaDll", ["resource"], (resource,))
        return name

    def _read(self, handle: int, indicator: int, value: Any) -> int:
        s = self._get(handle)
        value[0] = s.board.read_register(self._name(s, indicator))
        return _OK

    def _write(self, handle: int, control: int, value: int) -> int:
        s = self._get(handle)
        s.board.write_register(self._name(s, control), int(value))
        return _OK

    _ReadBool = _ReadU8 = _ReadU16 = _ReadU32 = _ReadU64 = _read
    _WriteBool = _WriteU8 = _WriteU16 = _WriteU32 = _WriteU64 = _write

    # -- the Words DMA FIFO ----------------------------------------------------------------------
    def _fifo(self, handle: int, fifo: int) -> tuple[_OpenSession, Any]:
        s = self._get(handle)
        if int(fifo) != FIFO_NUMBER:
            raise ni_status.InvalidParameterError("NiFpgaDll", ["fifo"], (fifo,))
        return s, s.board.words_fifo

    def _ConfigureFifo2(self, handle: int, fifo: int, requested: int, actual: Any) -> int:
        _, f = self._fifo(handle, fifo)
        actual[0] = int(f.configure(int(requested)))
        return _OK

    def _ConfigureFifo(self, handle: int, fifo: int, depth: int) -> int:
        _, f = self._fifo(handle, fifo)
        f.configure(int(depth))
        return _OK

    def _StartFifo(self, handle: int, fifo: int) -> int:
        self._fifo(handle, fifo)[1].start()
        return _OK

    def _StopFifo(self, handle: int, fifo: int) -> int:
        self._fifo(handle, fifo)[1].stop()
        return _OK

    def _UnreserveFifo(self, handle: int, fifo: int) -> int:
        self._fifo(handle, fifo)[1].stop()
        return _OK

    @staticmethod
    def _timeout(timeout_ms: int) -> int:
        return -1 if int(timeout_ms) == _INFINITE else int(timeout_ms)

    def _take(self, handle: int, fifo: int, n: int, timeout_ms: int,
              remaining: Any) -> np.ndarray:
        _, f = self._fifo(handle, fifo)
        try:
            rv = f.read(int(n), self._timeout(timeout_ms))
        except ni_status.FifoTimeoutError:
            remaining[0] = f.buffered
            raise
        remaining[0] = int(rv.elements_remaining)
        return np.ascontiguousarray(rv.data, dtype=np.uint64)

    def _ReadFifoU64(self, handle: int, fifo: int, data: Any, n: int, timeout_ms: int,
                     remaining: Any) -> int:
        words = self._take(handle, fifo, n, timeout_ms, remaining)
        if words.size:
            ctypes.memmove(data, words.ctypes.data, words.nbytes)
        return _OK

    def _AcquireFifoReadRegion(self, handle: int, fifo: int, region: Any, elements: Any,
                               signed: bool, bytes_per_element: int, n: int, timeout_ms: int,
                               acquired: Any, remaining: Any) -> int:
        if int(bytes_per_element) != 8 or signed:
            return _INVALID_PARAMETER
        s = self._get(handle)
        words = self._take(handle, fifo, n, timeout_ms, remaining)
        with self._lock:
            rid = self._next_region
            self._next_region += 1
            s.regions[rid] = words
        region[0] = rid
        elements[0] = words.ctypes.data
        acquired[0] = int(words.size)
        return _OK

    def _ReleaseFifoRegion(self, handle: int, fifo: int, region: int | None) -> int:
        s = self._get(handle)
        with self._lock:
            if s.regions.pop(int(region or 0), None) is None:
                return _INVALID_PARAMETER
        return _OK

    def _GetFifoPropertyU64(self, handle: int, fifo: int, prop: int, value: Any) -> int:
        _, f = self._fifo(handle, fifo)
        if int(prop) == ni_lib.FifoProperty.BufferSizeElements.value:
            value[0] = int(f.buffer_size)
            return _OK
        if int(prop) == ni_lib.FifoProperty.ElementsCurrentlyAcquired.value:
            value[0] = 0
            return _OK
        return _INVALID_PARAMETER

    def _GetFifoPropertyU32(self, handle: int, fifo: int, prop: int, value: Any) -> int:
        self._fifo(handle, fifo)
        if int(prop) == ni_lib.FifoProperty.BytesPerElement.value:
            value[0] = 8
            return _OK
        return _INVALID_PARAMETER


class _StandInLoader(StatusCheckedLibrary):
    """Loads nifpga's entry points from an :class:`EmulatedNiFpga` instead of the shared
    library, the rest as :class:`StatusCheckedLibrary` does (argument types, restype, the
    VersionMismatch stand-in for a missing symbol, the status checks)."""

    library: EmulatedNiFpga

    def __init__(self, library_name: str,
                 library_function_infos: list[LibraryFunctionInfo]) -> None:
        infos = []
        self._callbacks = []
        for lfi in library_function_infos:
            argtypes = [a.argtype for a in lfi.named_argtypes]
            impl = self.library.entry_point(lfi.name_in_library)
            if impl is None:
                def version_mismatch(*args: Any) -> int:
                    return int(ni_status.VersionMismatchError.CODE)
                func: Any = version_mismatch
            else:
                func = ctypes.CFUNCTYPE(StatusType, *argtypes)(impl)
                func.argtypes = argtypes
                func.restype = StatusType
                func.__name__ = lfi.name_in_library
                self._callbacks.append(func)
            infos.append(FunctionInfo(function=func, name=lfi.pretty_name,
                                      argument_names=[a.name for a in lfi.named_argtypes]))
        StatusCheckedFunctions.__init__(self, infos)


def _nifpga_class(library: EmulatedNiFpga) -> type:
    """A ``_NiFpga`` whose library is ``library`` (nifpga's own entry-point list and checks)."""
    return type("_NiFpga", (ni_lib._NiFpga, _StandInLoader), {"library": library})


# the real one stays in nifpga.nifpga; Session looks it up in nifpga.session
_ORIGINAL = ni_lib._NiFpga


def install_library(library: EmulatedNiFpga) -> None:
    """From now on ``nifpga.Session`` talks to ``library`` (until :func:`uninstall`)."""
    ni_session._NiFpga = _nifpga_class(library)


def uninstall() -> None:
    """``nifpga.Session`` loads the real NI-RIO library again."""
    ni_session._NiFpga = _ORIGINAL


def split_spec(spec: str, known: set[str], what: str) -> tuple[str, dict[str, str]]:
    """``TARGET[?key=value&…]`` → (target, options), refusing options not in ``known``."""
    target, _, query = str(spec).partition("?")
    if not target.strip():
        raise EmulatorError(f"the emulated NI-RIO library needs {what}: "
                            f"ORBITRIG_NIFPGA_LIBRARY=NAME:{what.upper().replace(' ', '_')}")
    options: dict[str, str] = {}
    try:
        pairs = parse_qsl(query, keep_blank_values=True, strict_parsing=bool(query))
    except ValueError:
        raise EmulatorError(f"emulated NI-RIO library: options '{query}' are not "
                            "key=value&key=value") from None
    for key, value in pairs:
        if key not in known:
            raise EmulatorError(f"emulated NI-RIO library: unknown option '{key}' "
                                f"(known: {', '.join(sorted(known))})")
        options[key] = value
    return target.strip(), options


def parse_spec(spec: str) -> tuple[Path, dict[str, Any]]:
    """``SCENARIO.toml[?pace=fast&duration_s=2&threads=1]`` → (scenario path, board options)."""
    from orbitrig.sim.emulated_session import _resolve
    from orbitrig.sim.pacing import parse_pace

    target, raw = split_spec(spec, _OPTIONS, "a scenario")
    options: dict[str, Any] = {}
    for key, value in raw.items():
        try:
            if key == "pace":
                parse_pace(value)
            options[key] = (value if key == "pace" else
                            int(value) if key == "threads" else float(value))
        except (ValueError, EmulatorError):
            raise EmulatorError(f"emulated NI-RIO library: option {key}={value!r} is not "
                                "valid") from None
    return _resolve(target), options


def library_for(spec: str) -> EmulatedNiFpga:
    """The stand-in library whose ``RIO0`` plays the scenario ``spec`` (see :func:`parse_spec`)."""
    from orbitrig.sim.emulated_session import EmulatedSession
    from orbitrig.sim.scenario import Scenario

    path, options = parse_spec(spec)
    Scenario.load(path)         # a bad scenario is reported now, not at the first Open

    def board(no_run: bool) -> StandInBoard:
        return EmulatedSession(Scenario.load(path), pace=options.get("pace", "realtime"),
                               duration_s=options.get("duration_s"), no_run=no_run,
                               threads=options.get("threads"))
    return EmulatedNiFpga(board)


def install(spec: str) -> EmulatedNiFpga:
    """The ``orbitrig.nifpga_libraries`` entry point ``sim``: install the stand-in whose
    ``RIO0`` plays the scenario ``spec`` (``SCENARIO.toml[?pace=fast&…]``); returns it."""
    lib = library_for(spec)
    install_library(lib)
    return lib


@contextmanager
def installed(spec: str) -> Iterator[EmulatedNiFpga]:
    """:func:`install` for the duration of a ``with`` block."""
    lib = install(spec)
    try:
        yield lib
    finally:
        uninstall()

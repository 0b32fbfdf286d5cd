"""The rig drive by protocol: ``[drive].protocol`` (``cia402`` or ``dbc``) picks the class,
:class:`~orbitrig.host.drive_cia402.CiA402Drive` or :class:`~orbitrig.host.drive_can.Drive`, and
the simulated drive that answers on a ``virtual`` bus (entry points ``orbitrig.simulators``
``drive-cia402`` and ``drive``; host does not import sim)."""

from __future__ import annotations

from typing import Any

from orbitrig.host.drive_can import Drive, start_simulated_drive
from orbitrig.host.drive_cia402 import CiA402Drive, start_simulated_cia402
from orbitrig.host.errors import DriveError

PROTOCOLS = ("cia402", "dbc")


def _check(protocol: str) -> None:
    if protocol not in PROTOCOLS:
        raise DriveError(f"drive protocol must be {' or '.join(PROTOCOLS)}, got '{protocol}'")


def make_drive(protocol: str, interface: str, channel: str, node_id: int = 1,
               bitrate: int | None = None, *, velocity_unit_rpm: float = 1.0,
               watchdog_s: float = 0.5, **kwargs: Any) -> Drive:
    """A (not yet opened) drive of ``protocol``; ``velocity_unit_rpm`` (rpm per velocity unit)
    and ``watchdog_s`` (s) apply to ``cia402``; ``kwargs`` go to the class."""
    _check(protocol)
    if protocol == "cia402":
        return CiA402Drive(interface, channel, node_id, bitrate,
                           velocity_unit_rpm=velocity_unit_rpm, watchdog_s=watchdog_s, **kwargs)
    return Drive(interface, channel, node_id, bitrate, **kwargs)


def drive_from_rig(cfg: Any, **kwargs: Any) -> Drive:
    """The drive of a rig file's ``[drive]`` (``orbitrig.fpga.rig.Drive``)."""
    return make_drive(cfg.protocol, cfg.can_interface, cfg.can_channel, cfg.node_id,
                      cfg.bitrate, velocity_unit_rpm=cfg.velocity_unit_rpm,
                      watchdog_s=cfg.watchdog_s, **kwargs)


def start_simulated(protocol: str, interface: str = "virtual", channel: str = "orbitrig-drive",
                    node_id: int = 1, **options: Any) -> Any:
    """Start the simulated drive of ``protocol`` on a bus; returns its object (``close()``,
    ``inject_fault(name)``, ``stop_heartbeat()``, ``go_silent()``, ``resume()``)."""
    _check(protocol)
    if protocol == "cia402":
        return start_simulated_cia402(interface, channel, node_id, **options)
    return start_simulated_drive(interface, channel, node_id, **options)

"""Fixtures of the host tests: the paper rig, a fake board registered as a resource backend."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from orbitrig.fpga.bitfile import bitfile_xml
from orbitrig.fpga.rig import Rig
from orbitrig.host import rio
from tests.host.fakeboard import FakeBoard

ROOT = Path(__file__).resolve().parents[2]
RIG_PATH = ROOT / "examples" / "paper-bench-rig.toml"


def rig_file(tmp_path: Path, channel: str, ports: dict[str, str] | None = None) -> Path:
    """The paper bench's rig file in ``tmp_path`` with its drive on CAN ``channel`` and the
    sensors named in ``ports`` on those serial ports."""
    text = RIG_PATH.read_text().replace('can_channel = "orbitrig-drive"',
                                        f'can_channel = "{channel}"')
    for name, port in (ports or {}).items():
        text = text.replace(f'name = "{name}"\n', f'name = "{name}"\nport = "{port}"\n', 1)
    p = tmp_path / "rig.toml"
    p.write_text(text)
    return p


@pytest.fixture(scope="session")
def rig() -> Rig:
    """The paper's bench rig file."""
    return Rig.from_toml(RIG_PATH)


def rig_with(**capture: object) -> Rig:
    """The paper rig with extra [capture] keys (e.g. signature)."""
    text = RIG_PATH.read_text()
    for k, v in capture.items():
        line = f"{k} = {v!r}".replace("'", '"')
        text, n = re.subn(rf"^{k} = .*$", line, text, count=1, flags=re.M)
        if not n:
            text = text.replace("[capture]\n", f"[capture]\n{line}\n", 1)
    return Rig.from_text(text, str(RIG_PATH))


class FakeEntryPoint:
    def __init__(self, name: str, factory: object) -> None:
        self.name, self.value, self._factory = name, f"tests:{name}", factory

    def load(self) -> object:
        if isinstance(self._factory, Exception):
            raise self._factory
        return self._factory


@pytest.fixture
def fake_backend(monkeypatch: pytest.MonkeyPatch, rig: Rig):
    """Register ``fake:`` as a resource backend; returns the list of boards it opened.

    Options given to open_session (``duration_s``, ``pace``, …) reach FakeBoard."""
    opened: list[FakeBoard] = []

    def factory(target: str, bitfile: str | None = None, **options: object) -> FakeBoard:
        b = FakeBoard(rig, **options)
        b.target = target
        opened.append(b)
        return b

    real = rio.backends

    def backends() -> dict:
        eps = dict(real())
        eps["fake"] = FakeEntryPoint("fake", factory)
        eps["broken"] = FakeEntryPoint("broken", ImportError("No module named 'nowhere'"))
        return eps

    monkeypatch.setattr(rio, "backends", backends)
    return opened


@pytest.fixture
def bitfile(tmp_path: Path) -> Path:
    """The capture core's .lvbitx (:mod:`orbitrig.fpga.bitfile`) with the signature ABC123."""
    p = tmp_path / "orbitrig.lvbitx"
    p.write_text(bitfile_xml(signature="abc123"))
    return p

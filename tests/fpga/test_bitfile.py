"""The generated .lvbitx: what nifpga's own Bitfile parser reads in it is fpga/SPEC.md's table."""

from __future__ import annotations

import re
from pathlib import Path

import nifpga
import pytest

from orbitrig.fpga import bitfile as B
from orbitrig.fpga.registers import DMA_FIFO_NAME, register_map

SPEC = Path(__file__).resolve().parents[2] / "fpga" / "SPEC.md"


def _spec_table() -> dict[str, tuple[str, str]]:
    """name -> (type, access) from the register table of SPEC.md section 8."""
    text = SPEC.read_text(encoding="utf-8")
    section = text[text.index("## 8. Registers"):text.index("## 9.")]
    rows = re.findall(r"^\| `(\w+)` \| (\w+) \| (\w+) \|", section, re.M)
    assert len(rows) >= 20
    return {name: (typ, access) for name, typ, access in rows}


@pytest.mark.parametrize("generics", [(3, 2, 80_000_000, 1024), (16, 4, 40_000_000, 4096),
                                      (1, 0, 80_000_000, 2)])
def test_the_bitfile_nifpga_reads_is_the_spec_table(generics):
    bf = nifpga.Bitfile(B.bitfile_xml(*generics), parse_contents=True)
    spec = _spec_table()
    assert set(bf.registers) == set(spec) == set(register_map())
    for name, (typ, access) in spec.items():
        reg = bf.registers[name]
        assert str(reg.datatype) == typ, name
        assert reg.is_indicator == (access == "R"), name
        assert not reg.is_array() and not reg.is_internal() and not reg.access_may_timeout()
    offsets = [r.offset for r in bf.registers.values()]
    assert len(set(offsets)) == len(offsets)
    assert all(bf.registers[n].offset % 8 == 0 for n, (t, _) in spec.items() if t == "U64")
    fifo = bf.fifos[DMA_FIFO_NAME]
    assert list(bf.fifos) == [DMA_FIFO_NAME]
    assert str(fifo.datatype) == "U64" and fifo.number == B.FIFO_NUMBER
    assert fifo.transfer_size_bytes == 8 and not fifo.is_composite()
    assert B.fifo_directions(B.bitfile_xml(*generics)) == {DMA_FIFO_NAME: "TargetToHost"}
    assert bf.signature == B.core_signature(*generics)
    assert re.fullmatch(r"[0-9A-F]{32}", bf.signature)


def test_the_signature_depends_on_the_build_generics():
    sigs = {B.core_signature(*g) for g in [(3, 2, 80_000_000, 1024), (3, 2, 80_000_000, 2048),
                                           (4, 2, 80_000_000, 1024), (3, 1, 80_000_000, 1024),
                                           (3, 2, 40_000_000, 1024)]}
    assert len(sigs) == 5


def test_the_direction_falls_back_to_the_implementation():
    xml = B.bitfile_xml().replace("<Direction>TargetToHost</Direction>", "")
    assert B.fifo_directions(xml) == {DMA_FIFO_NAME: "TargetToHost"}
    xml = xml.replace("niFpgaTargetToHost", "niFpgaHostToTarget")
    assert B.fifo_directions(xml) == {DMA_FIFO_NAME: "HostToTarget"}
    assert B.fifo_directions(xml.replace("<Implementation>niFpgaHostToTarget</Implementation>",
                                         "")) == {DMA_FIFO_NAME: ""}


def test_command_line_writes_a_parsable_file(tmp_path, capsys):
    out = tmp_path / "core.lvbitx"
    assert B.main([str(out), "--digital", "4", "--analog", "1"]) == 0
    assert nifpga.Bitfile(str(out)).signature == B.core_signature(4, 1)
    assert B.core_signature(4, 1) in capsys.readouterr().out

"""The capture core's bitfile description (``.lvbitx``), generated from the register map.

A LabVIEW FPGA bitfile is an XML file: the bitstream plus the interface of the top-level VI
(its controls and indicators with their types and offsets, its DMA FIFOs with their element
type and direction) and the signature the NI-RIO driver compares with the FPGA's. This module
writes that interface for the orbitrig capture core from :func:`orbitrig.fpga.registers.
register_map` (``fpga/SPEC.md`` §8), in the layout ``nifpga.Bitfile`` parses: every register of
the map with its LabVIEW type (``Boolean``, ``U8``, ``U16``, ``U32``, ``U64``), indicators
(access ``R``) marked ``<Indicator>true``, and the target-to-host DMA FIFO ``Words`` of U64.
The file carries no bitstream: it describes the interface a LabVIEW build of the core must
have, and it is what the emulated NI-RIO driver (``orbitrig.sim.nifpga_library``) opens.

    python -m orbitrig.fpga.bitfile core.lvbitx [--digital 3] [--analog 2] [--clock-hz 80e6]
                                                [--fifo-depth 1024]

:func:`fifo_directions` reads each DMA FIFO's direction from a bitfile's XML (nifpga's
``Bitfile`` does not keep it).
"""

from __future__ import annotations

import argparse
import hashlib
import xml.etree.ElementTree as ET
from pathlib import Path
from xml.sax.saxutils import escape

from orbitrig.fpga.registers import DMA_FIFO_NAME, FIRMWARE_ID, FIRMWARE_VERSION, register_map

#: the LabVIEW type element of each register-map type
LV_TYPES = {"Bool": "Boolean", "U8": "U8", "U16": "U16", "U32": "U32", "U64": "U64"}
#: byte offset of the first register (registers follow at 4-byte steps, U64 at 8-byte ones)
REGISTER_BASE_OFFSET = 0x18000
#: the DMA FIFO's number (its index in the bitfile) and its FPGA-side depth (elements)
FIFO_NUMBER = 0
FIFO_FPGA_DEPTH = 1023
TARGET_TO_HOST = "TargetToHost"


def core_signature(n_digital: int = 3, n_analog: int = 2, clock_hz: int = 80_000_000,
                   fifo_depth: int = 1024) -> str:
    """The signature of a core built with these generics: 32 upper-case hex digits derived from
    the firmware identity, version and generics (the shape of ``nifpga.Bitfile.signature``)."""
    text = f"orbitrig-emulated {FIRMWARE_ID:08X} {FIRMWARE_VERSION} {n_digital} " \
           f"{n_analog} {clock_hz} {fifo_depth}"
    return hashlib.sha256(text.encode()).hexdigest()[:32].upper()


def register_offsets(n_digital: int = 3, n_analog: int = 2) -> dict[str, int]:
    """Byte offset of every register of the map (the order of :func:`register_map`)."""
    offsets: dict[str, int] = {}
    at = REGISTER_BASE_OFFSET
    for name, reg in register_map(n_digital, n_analog).items():
        if reg.bits > 32:
            at = (at + 7) // 8 * 8
        offsets[name] = at
        at += 8 if reg.bits > 32 else 4
    return offsets


def bitfile_xml(n_digital: int = 3, n_analog: int = 2, clock_hz: int = 80_000_000,
                fifo_depth: int = 1024, *, signature: str | None = None) -> str:
    """The ``.lvbitx`` XML of a core built with these generics (``signature``: override the
    one :func:`core_signature` gives, e.g. to describe another build)."""
    regs = register_map(n_digital, n_analog, clock_hz, fifo_depth)
    offsets = register_offsets(n_digital, n_analog)
    sig = core_signature(n_digital, n_analog, clock_hz, fifo_depth) if signature is None \
        else signature
    lines = ['<?xml version="1.0" encoding="UTF-8"?>', "<Bitfile>",
             "<BitfileVersion>4.0</BitfileVersion>",
             f"<SignatureRegister>{escape(sig)}</SignatureRegister>",
             "<SignatureNames>orbitrig_capture</SignatureNames>",
             "<VI>", "<Name>orbitrig_capture.vi</Name>", "<RegisterList>"]
    for name, reg in regs.items():
        lv = LV_TYPES[reg.type]
        lines += ["<Register>", f"<Name>{escape(name)}</Name>",
                  f"<Indicator>{'true' if reg.access == 'R' else 'false'}</Indicator>",
                  f"<Datatype><{lv}><Name>{escape(name)}</Name></{lv}></Datatype>",
                  f"<Offset>{offsets[name]}</Offset>", f"<SizeInBits>{reg.bits}</SizeInBits>",
                  "<Internal>false</Internal>", "<AccessMayTimeout>false</AccessMayTimeout>",
                  "</Register>"]
    lines += ["</RegisterList>", "</VI>", "<Project>",
              "<TargetClass>sbRIO-9627</TargetClass>",
              "<AutoRunWhenDownloaded>false</AutoRunWhenDownloaded>",
              "<CompilationResultsTree>", "<CompilationResults>", "<NiFpga>",
              "<BaseAddressOnDevice>0</BaseAddressOnDevice>",
              "<DmaChannelAllocationList>",
              f'<Channel name="{escape(DMA_FIFO_NAME)}">',
              "<DataType><SubType>U64</SubType></DataType>",
              f"<Direction>{TARGET_TO_HOST}</Direction>",
              "<Implementation>niFpgaTargetToHost</Implementation>",
              f"<Number>{FIFO_NUMBER}</Number>",
              f"<NumberOfElements>{FIFO_FPGA_DEPTH}</NumberOfElements>",
              "<TransferSizeBytes>8</TransferSizeBytes>",
              "<UserVisible>true</UserVisible>",
              "</Channel>", "</DmaChannelAllocationList>",
              "</NiFpga>", "</CompilationResults>", "</CompilationResultsTree>",
              "</Project>", "</Bitfile>", ""]
    return "\n".join(lines)


def write_bitfile(path: str | Path, n_digital: int = 3, n_analog: int = 2,
                  clock_hz: int = 80_000_000, fifo_depth: int = 1024) -> Path:
    """Write :func:`bitfile_xml` to ``path``; returns the path."""
    p = Path(path)
    p.write_text(bitfile_xml(n_digital, n_analog, clock_hz, fifo_depth), encoding="utf-8")
    return p


def fifo_directions(xml_text: str) -> dict[str, str]:
    """Each DMA FIFO's direction by name (``TargetToHost`` / ``HostToTarget``; ``""`` when the
    bitfile says neither ``Direction`` nor ``Implementation``)."""
    root = ET.fromstring(xml_text)
    out: dict[str, str] = {}
    for ch in root.iter("Channel"):
        name = ch.get("name", "")
        direction = (ch.findtext("Direction") or "").strip()
        if not direction:
            impl = (ch.findtext("Implementation") or "").strip()
            direction = {"niFpgaTargetToHost": "TargetToHost",
                         "niFpgaHostToTarget": "HostToTarget"}.get(impl, "")
        out[name] = direction
    return out


def main(argv: list[str] | None = None) -> int:
    """``python -m orbitrig.fpga.bitfile OUT.lvbitx``: write the core's bitfile description."""
    ap = argparse.ArgumentParser(prog="python -m orbitrig.fpga.bitfile",
                                 description="write the capture core's .lvbitx description")
    ap.add_argument("output", help="the .lvbitx file to write")
    ap.add_argument("--digital", type=int, default=3, help="edge channels built (default 3)")
    ap.add_argument("--analog", type=int, default=2, help="analog channels built (default 2)")
    ap.add_argument("--clock-hz", type=float, default=80e6, help="capture clock (Hz)")
    ap.add_argument("--fifo-depth", type=int, default=1024, help="core FIFO depth (words)")
    a = ap.parse_args(argv)
    path = write_bitfile(a.output, a.digital, a.analog, int(a.clock_hz), a.fifo_depth)
    print(f"{path}: signature {core_signature(a.digital, a.analog, int(a.clock_hz), a.fifo_depth)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""Errors raised by the capture-core package.

Every error says what went wrong and what to do about it. ``OrbitrigError`` is the root of
every package's errors (``fpga`` is the one package all others import), so the CLI can catch
them all. Hierarchy here::

    OrbitrigError
    └── FpgaError
        ├── StimulusError      a stimulus or configuration handed to the model is malformed
        ├── RegisterError      unknown register name or a value out of the register's range
        ├── DecodeError        the word stream cannot be decoded at all (e.g. wrong dtype)
        └── RigFileError       a rig file is malformed (the message names the file and key)

Bad *words* never raise: the decoder counts and locates them instead (see ``orbitrig.fpga.words``).
"""

from __future__ import annotations


class OrbitrigError(Exception):
    """Root of every orbitrig error; each package derives its own base from it."""


class FpgaError(OrbitrigError):
    """Base class of every error raised by ``fpga``."""


class StimulusError(FpgaError, ValueError):
    """The stimulus or core configuration is malformed; fix the named field and rerun."""


class RegisterError(FpgaError, KeyError):
    """A register name is unknown or a value does not fit; check ``fpga/SPEC.md`` §7."""

    def __str__(self) -> str:  # KeyError would quote the message
        return str(self.args[0]) if self.args else ""


class DecodeError(FpgaError, ValueError):
    """The input is not a word stream (wrong type or shape); pass uint64 words or raw bytes."""


class RigFileError(FpgaError, ValueError):
    """A rig or scenario file is malformed; the message names the file and the key to fix."""

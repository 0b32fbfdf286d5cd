"""The emulator's word stream pinned by its SHA-256 digest, scenario by scenario.

The determinism tests of ``test_emulator.py`` compare streams of one build with each other; these
digests are fixed in this file, so
any change to a single output word — a crossing time that moves across a clock tick, a probe
code, a noise draw — fails here. The variants between them take every path of the tracker: A
solved exactly and B placed by the cubic step, B/Z wired (everything exact), sampling mode, the
speed sub-grid (6000 rpm) and the "fast" rule (20000 rpm), noise above the chatter rule, a ramp
from standstill, strong sin/cos errors, the minimum transition distance met by a dithering
shaft (the refine pass), and noise-free sensors.

The digests depend on the platform's libm and numpy's SIMD kernels (the last bit of a sine):
they were recorded on x86-64 Linux (glibc 2.36, numpy 2.4) and are checked there only."""

from __future__ import annotations

import hashlib
import platform
import sys
from pathlib import Path

import numpy as np
import pytest

from orbitrig.sim.emulation import generate_words
from orbitrig.sim.scenario import Scenario

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"
PAPER = (EXAMPLES / "paper-bench.toml").read_text()
HEALTHY = (EXAMPLES / "paper-bench-healthy.toml").read_text()

pytestmark = pytest.mark.skipif(
    not (sys.platform.startswith("linux") and platform.machine() == "x86_64"),
    reason="digests recorded on x86-64 Linux (libm and SIMD rounding differ elsewhere)")


def _sensors(extra: str, text: str = PAPER) -> str:
    """The paper bench with ``extra`` key lines in every [[sensor]]."""
    return text.replace("interpolation = 8", "interpolation = 8\n" + extra.strip())


def _run(extra: str = "", text: str = PAPER) -> str:
    return text.replace("speed_rpm = 500.0", extra) if extra else text


_BZ = PAPER.replace("channel = 0\ninterpolation = 8",
                    "channel = 0\ninterpolation = 8\nb_channel = 3\nz_channel = 4", 1)
_DITHER = _run("speed_rpm = 2.0", _sensors("min_transition_s = 5e-3")).replace(
    "vibration_rms_m = 0.3e-6", "vibration_rms_m = 10e-6")

# name: (scenario text, emulated s, all channels enabled, SHA-256 of the little-endian words)
VARIANTS = {
    "paper": (PAPER, 2.0, False,
              "8d6699ab18fe14251cbde685ab578e91266de93264dcd201c95910c079f8584b"),
    "healthy": (HEALTHY, 0.5, False,
                "9b7744e4b21be6d61deb8f92c9b9b5cf6b9da140ac0dd4e851b32c1b760118ac"),
    "b_and_index_wired": (_BZ, 0.4, True,
                          "9c52fae645dcf841af11bcb0835b1c2ce6729831361614df7981f45952c16818"),
    "sampling": (_sensors('mode = "sampling"'), 0.4, False,
                 "eac59759872987b0313124f86e87cfd57d58d227b9791f56a5096ed4b058f5ab"),
    "6000_rpm": (_run("speed_rpm = 6000.0"), 0.2, False,
                 "5207cddb33fd22d569b4b7d949b1e6fc064da78b9b5146ad30f3c0cbf33301cf"),
    "20000_rpm": (_run("speed_rpm = 20000.0"), 0.1, False,
                  "0ac632b62c5ef11c4b0509ec11f6359b701918442de6f12cd6f997f6dafc2e54"),
    "chatter_noise": (_sensors("noise_rad = 3e-5"), 0.4, False,
                      "6c7984fb79951ae68c0b4ad4df5ef7d296e03d670622cc86760ac1e5cbc6cd14"),
    "ramp_from_standstill": (_run("speed_profile = [[0.0, 0.0], [0.5, 300.0]]"), 0.5, False,
                             "f6d89d5fd999bd59989897d520f71f7d97e26c7a1af25f4ca7fdbcc7e5884cc9"),
    "strong_sin_cos_errors": (_sensors("min_transition_s = 30e-6\noffset_sin = 0.19\n"
                                       "offset_cos = 0.19\ngain_mismatch = 0.19\n"
                                       "phase_mismatch_deg = 9.5"), 0.4, False,
                              "5b736a9997de1243ae7b5eb7ed19a412941b2072d9105162e6389ad10026b037"),
    "dither_min_transition": (_DITHER, 1.0, False,
                              "4203e5543081c10f45c81c47822061c1c91c9715d76f4ee0f6547eb021861609"),
    "noise_free": (_sensors("noise_rad = 0.0"), 0.4, False,
                   "fe1459bc961ea2dff70c9719b51c32334b081257ec7c078b3693905cde23cc8e"),
}


@pytest.mark.parametrize("name", list(VARIANTS))
def test_the_stream_is_the_pinned_one(name: str) -> None:
    text, seconds, all_channels, digest = VARIANTS[name]
    sc = Scenario.from_text(text, f"<{name}>")
    regs = None
    if all_channels:
        regs = dict(sc.rig.core_registers(), ChannelEnable=(1 << sc.core_config().n_digital) - 1,
                    EdgeMode=(1 << 2 * sc.core_config().n_digital) - 1)
    words = generate_words(sc, seconds, registers=regs)
    got = hashlib.sha256(np.ascontiguousarray(words, dtype="<u8").tobytes()).hexdigest()
    assert got == digest, f"{name}: {words.size} words, digest {got}"

"""The paper study's physics-model scenario (``examples/paper-study/bench.toml``, ``[motion]
model = "beam"``) rewritten for a test: at another speed, healthy or with another inner-ring
defect."""

from __future__ import annotations

from pathlib import Path

PAPER_SCENARIO = Path(__file__).resolve().parents[2] / "examples" / "paper-study" / "bench.toml"


def beam_scenario(tmp: Path, name: str, defect: tuple[float, float] | None,
                  rpm: float = 500.0) -> Path:
    """``tmp/<name>.toml``: the paper study's scenario at ``rpm`` with a (width, depth) defect
    (m) on the stationary inner ring at 90° (its outer ring turns with the shaft), or healthy
    (None)."""
    text = PAPER_SCENARIO.read_text(encoding="utf-8")
    assert 'model = "beam"' in text and "speed_rpm = 500.0" in text and "width_m = 2.8e-3" in text
    text = text.replace("speed_rpm = 500.0", f"speed_rpm = {rpm:.1f}")
    if defect is None:
        text = text[:text.index("\n[defect]")]
    else:
        text = text.replace("width_m = 2.8e-3", f"width_m = {defect[0]!r}").replace(
            "depth_m = 20e-6", f"depth_m = {defect[1]!r}")
    p = tmp / f"{name}.toml"
    p.write_text(text, encoding="utf-8")
    return p

"""docs/python-api.md runs: its Python code blocks, in order, in one namespace, in a fresh folder
whose ``examples/`` is the repository's."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PAGE = ROOT / "docs" / "python-api.md"


def code_blocks(text: str) -> list[str]:
    """The ```python blocks of a Markdown page."""
    return re.findall(r"^```python\n(.*?)^```", text, flags=re.S | re.M)


def test_the_page_has_code() -> None:
    assert len(code_blocks(PAGE.read_text(encoding="utf-8"))) >= 10


@pytest.mark.slow
def test_every_code_block_runs(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                               capsys: pytest.CaptureFixture[str]) -> None:
    (tmp_path / "examples").symlink_to(ROOT / "examples", target_is_directory=True)
    monkeypatch.chdir(tmp_path)
    namespace: dict[str, object] = {"__name__": "python_api_doc"}
    for i, block in enumerate(code_blocks(PAGE.read_text(encoding="utf-8")), 1):
        try:
            exec(compile(block, f"{PAGE.name} block {i}", "exec"), namespace)
        except Exception as exc:  # noqa: BLE001 - report which block failed
            raise AssertionError(f"{PAGE.name} code block {i} failed: {exc!r}\n{block}") from exc
    out = capsys.readouterr().out
    assert "RecordingError" in out     # the last block shows an error as an operator sees it

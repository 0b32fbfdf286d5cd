"""The operator documentation stays true to the code: the CLI reference is what the parser says,
the rig-file reference covers every key of the schema, and links between pages resolve."""

from __future__ import annotations

import dataclasses
import importlib.util
import re
from pathlib import Path

import pytest

from orbitrig.fpga import rig as R

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"
_LINK = re.compile(r"\[[^\]]*\]\(([^)\s]+)\)")


def _generator():
    spec = importlib.util.spec_from_file_location("make_cli_reference",
                                                  DOCS / "make_cli_reference.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_cli_reference_is_up_to_date():
    want = _generator().render()
    have = (DOCS / "cli-reference.md").read_text(encoding="utf-8")
    assert have == want, ("docs/cli-reference.md is out of date with the CLI: run "
                          "python docs/make_cli_reference.py and commit the result")


def test_cli_reference_covers_every_command_and_option():
    from orbitrig.host.cli import build_parser
    text = (DOCS / "cli-reference.md").read_text(encoding="utf-8")
    parser = build_parser()
    sub = next(a for a in parser._actions if a.__class__.__name__ == "_SubParsersAction")
    for name, p in sub.choices.items():
        assert f"## orbitrig {name}\n" in text
        for a in p._actions:
            if a.__class__.__name__ == "_HelpAction":
                continue
            for opt in a.option_strings:
                assert f"`{opt}`" in text, f"{name} {opt}"


@pytest.mark.parametrize("section, cls", [("encoder", R.Encoder), ("sensor", R.Sensor),
                                          ("probe", R.Probe), ("capture", R.Capture),
                                          ("bearing", R.Bearing), ("drive", R.Drive)])
def test_rig_file_reference_has_every_key(section, cls):
    text = (DOCS / "rig-file.md").read_text(encoding="utf-8")
    head = f"[[{section}]]" if section in ("sensor", "probe", "bearing") else f"[{section}]"
    start = text.index(f"## `{head}`")
    end = text.find("\n## ", start + 1)
    body = text[start:end if end > 0 else None]
    for f in dataclasses.fields(cls):
        assert f"| `{f.name}` |" in body, f"docs/rig-file.md {head} misses '{f.name}'"


def _pages() -> list[Path]:
    return sorted(DOCS.glob("*.md")) + [ROOT / "README.md"]


@pytest.mark.parametrize("page", _pages(), ids=lambda p: p.name)
def test_relative_links_resolve(page):
    for target in _LINK.findall(page.read_text(encoding="utf-8")):
        if re.match(r"^[a-z]+:", target) or target.startswith("#"):
            continue
        path = (page.parent / target.split("#")[0]).resolve()
        assert path.exists(), f"{page.name}: broken link {target}"


def test_index_links_every_page():
    index = (DOCS / "index.md").read_text(encoding="utf-8")
    linked = {t.split("#")[0] for t in _LINK.findall(index)}
    for page in DOCS.glob("*.md"):
        if page.name != "index.md":
            assert page.name in linked, f"docs/index.md does not link {page.name}"
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    assert "docs/index.md" in readme

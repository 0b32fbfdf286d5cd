"""The documentation stays true to the code and to itself: the CLI reference is what the parser
says, the rig-file and scenario references cover every key of their schemas, every relative link
(and its #anchor) resolves, the index reaches every page, and no page points outside the
repository."""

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
#: documents outside the repository that no page may rely on
_OUTSIDE = ("../shared", "/work/shared", "DESIGN.md")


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
    text = (DOCS / "reference" / "rig-file.md").read_text(encoding="utf-8")
    head = f"[[{section}]]" if section in ("sensor", "probe", "bearing") else f"[{section}]"
    start = text.index(f"## `{head}`")
    end = text.find("\n## ", start + 1)
    body = text[start:end if end > 0 else None]
    for f in dataclasses.fields(cls):
        assert f"| `{f.name}` |" in body, f"docs/reference/rig-file.md {head} misses '{f.name}'"


def _rows(text: str, head: str) -> str:
    """The table rows of a reference page whose first cell starts with ``head``."""
    return "\n".join(line for line in text.splitlines() if line.startswith(f"| `{head}"))


def _named(key: str, text: str) -> bool:
    return re.search(rf"(?<![\w.]){re.escape(key)}(?!\w)", text) is not None


def test_scenario_reference_has_every_key():
    from orbitrig.sim import scenario as S
    from orbitrig.sim.faults import FAULT_KINDS
    from orbitrig.sim.physics.params import PhysicsParams
    text = (DOCS / "reference" / "scenario-file.md").read_text(encoding="utf-8")
    sections = {"[run]": S.RUN_KEYS, "[motion]": S.MOTION_KEYS, "[defect]": S.DEFECT_KEYS,
                "[encoder]": S.ENCODER_KEYS, "[[sensor]]": S.SENSOR_KEYS,
                "[[probe]]": S.PROBE_KEYS, "[capture]": S.CAPTURE_KEYS}
    sections.update({f"[faults.{kind}]": cls.keys for kind, cls in FAULT_KINDS.items()})
    for head, keys in sections.items():
        rows = _rows(text, head)
        for key in keys:
            assert _named(key, rows), f"docs/reference/scenario-file.md: {head} misses '{key}'"
    physics = text[text.index("## `[physics]` keys"):]
    for f in dataclasses.fields(PhysicsParams):
        key = "disk" if f.name == "disks" else f.name
        assert _named(key, physics) or f"[physics.{key}]" in physics, \
            f"docs/reference/scenario-file.md: [physics] misses '{key}'"


def test_campaign_reference_has_every_manifest_key():
    from orbitrig.host import campaign_manifest as M
    text = (DOCS / "reference" / "campaign-manifest.md").read_text(encoding="utf-8")
    keys = text[text.index("## Keys of each table"):]
    for table, names in (("[campaign]", M.CAMPAIGN_KEYS), ("[diagnosis]", M.DIAGNOSIS_KEYS),
                         ("[report]", M.REPORT_KEYS), ("[[item]]", M.ITEM_KEYS),
                         ("[[matrix]]", M.MATRIX_KEYS), ("[[matrix.axis]]", M.AXIS_KEYS)):
        for key in names:
            assert f"`{key}`" in keys, \
                f"docs/reference/campaign-manifest.md: {table} misses '{key}'"


def test_recording_reference_has_every_event_kind():
    from orbitrig.host.recording_format import EVENT_KINDS
    text = (DOCS / "reference" / "recording-format.md").read_text(encoding="utf-8")
    for kind in EVENT_KINDS:
        assert _named(kind, _rows(text, "")), f"docs/reference/recording-format.md misses '{kind}'"


def _pages() -> list[Path]:
    return sorted(DOCS.rglob("*.md")) + [ROOT / "README.md", ROOT / "bench" / "README.md"]


def _name(page: Path) -> str:
    return page.relative_to(ROOT).as_posix()


def _anchors(page: Path) -> set[str]:
    """GitHub's anchors of a page's headings: lower case, punctuation dropped, spaces → '-'."""
    out, in_code = set(), False
    for line in page.read_text(encoding="utf-8").splitlines():
        if line.startswith("```"):
            in_code = not in_code
        elif not in_code and re.match(r"^#{1,6} ", line):
            title = re.sub(r"[^\w\- ]", "", line.lstrip("#").strip().lower())
            out.add(title.replace(" ", "-"))
    return out


@pytest.mark.parametrize("page", _pages(), ids=_name)
def test_relative_links_resolve(page):
    for target in _LINK.findall(page.read_text(encoding="utf-8")):
        if re.match(r"^[a-z]+:", target):
            continue
        file, _, anchor = target.partition("#")
        path = (page.parent / file).resolve() if file else page
        assert path.exists(), f"{_name(page)}: broken link {target}"
        if anchor and path.suffix == ".md":
            assert anchor in _anchors(path), f"{_name(page)}: no heading for {target}"


@pytest.mark.parametrize("page", _pages(), ids=_name)
def test_no_page_relies_on_documents_outside_the_repository(page):
    text = page.read_text(encoding="utf-8")
    for name in _OUTSIDE:
        assert name not in text, f"{_name(page)} mentions {name}"


def test_index_links_every_page():
    index = DOCS / "index.md"
    linked = {(index.parent / t.split("#")[0]).resolve()
              for t in _LINK.findall(index.read_text(encoding="utf-8"))
              if not re.match(r"^[a-z]+:", t) and not t.startswith("#")}
    for page in DOCS.rglob("*.md"):
        if page != index:
            assert page.resolve() in linked, f"docs/index.md does not link {_name(page)}"
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    assert "docs/index.md" in readme

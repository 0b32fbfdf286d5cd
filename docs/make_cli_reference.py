"""Write docs/cli-reference.md from the ``orbitrig`` argument parser itself.

    python docs/make_cli_reference.py            # rewrite docs/cli-reference.md
    python docs/make_cli_reference.py --check    # exit 1 if the committed file is out of date

Every subcommand (built in, or added through the ``orbitrig.commands`` entry points) gets its
summary, its description (the module's docstring), its usage line and a table of its arguments
with their defaults. ``tests/test_docs.py`` fails when the file differs from what this script
writes, so the reference cannot drift from the CLI.
"""

from __future__ import annotations

import argparse
import os
import sys
import textwrap
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
OUTPUT = ROOT / "docs" / "cli-reference.md"
sys.path.insert(0, str(ROOT))

HEADER = """# CLI reference

Generated from the `orbitrig` argument parser by `python docs/make_cli_reference.py` — do not
edit by hand; `tests/test_docs.py` checks that this page matches the CLI. The guides explain
the workflows: [record a test](how-to/acquire.md), [calibrate the encoder](how-to/calibrate.md),
[diagnose a bearing](how-to/diagnose.md), [run a campaign](how-to/run-a-campaign.md),
[emulate a rig](how-to/emulate-a-rig.md), [simulate the shaft](how-to/simulate-the-shaft.md),
[configure the sensors and the drive](how-to/configure-sensors-and-drive.md).

Common to every command: errors print one line, `orbitrig COMMAND: error: ...`, with exit
status 2; `--json` prints one JSON object as the last line of the output.
"""


def _subparsers(p: argparse.ArgumentParser) -> list[tuple[str, str, argparse.ArgumentParser]]:
    out = []
    for a in p._actions:
        if isinstance(a, argparse._SubParsersAction):
            helps = {c.dest: c.help or "" for c in a._choices_actions}
            for name, sp in a.choices.items():
                out.append((name, helps.get(name, ""), sp))
    return out


def _cell(text: str) -> str:
    return " ".join(str(text).split()).replace("|", "\\|")


def _default(a: argparse.Action) -> str:
    d = a.default
    if d is None or d is argparse.SUPPRESS or isinstance(a, (argparse._StoreTrueAction,
                                                            argparse._StoreFalseAction,
                                                            argparse._HelpAction)):
        return ""
    if isinstance(d, (list, tuple, str)) and not d:
        return ""
    return f"`{d}`"


def _name(a: argparse.Action) -> str:
    if not a.option_strings:
        return f"`{a.metavar or a.dest}`"
    flags = ", ".join(f"`{o}`" for o in a.option_strings)
    if a.nargs == 0:
        return flags
    if a.choices and not a.metavar:
        meta = "{" + ",".join(str(c) for c in a.choices) + "}"
    else:
        meta = a.metavar or a.dest.upper()
    if isinstance(meta, tuple):
        meta = " ".join(meta)
    return f"{flags} `{meta}`"


def _section(path: str, summary: str, p: argparse.ArgumentParser, level: int) -> list[str]:
    lines = [f"{'#' * level} {path}", ""]
    if summary:
        lines += [summary[0].upper() + summary[1:] + ".", ""]
    usage = " ".join(p.format_usage().split()).removeprefix("usage: ")
    usage = textwrap.fill(usage, 96, subsequent_indent="    ", break_on_hyphens=False,
                          break_long_words=False)
    lines += ["```", usage, "```", ""]
    if p.description:
        lines += [p.description.strip(), ""]
    rows = [a for a in p._actions if not isinstance(a, (argparse._HelpAction,
                                                         argparse._SubParsersAction))]
    if rows:
        lines += ["| argument | meaning | default |", "|---|---|---|"]
        for a in rows:
            lines.append(f"| {_name(a)} | {_cell(a.help or '')} | {_default(a)} |")
        lines.append("")
    for name, help_, sp in _subparsers(p):
        lines += _section(f"{path} {name}", help_, sp, level + 1)
    return lines


def render() -> str:
    """The reference page (Markdown)."""
    os.environ["COLUMNS"] = "100"   # usage lines wrap the same everywhere before joining
    from orbitrig.host.cli import build_parser
    parser = build_parser()
    subs = sorted(_subparsers(parser))
    lines = [HEADER, "| command | what it does |", "|---|---|"]
    lines += [f"| [`orbitrig {n}`](#orbitrig-{n}) | {_cell(h)} |" for n, h, _ in subs]
    lines.append("")
    for name, help_, sp in subs:
        lines += _section(f"orbitrig {name}", help_, sp, 2)
    return "\n".join(lines).rstrip() + "\n"


def main() -> int:
    check = "--check" in sys.argv[1:]
    text = render()
    if check:
        if not OUTPUT.is_file() or OUTPUT.read_text(encoding="utf-8") != text:
            print(f"{OUTPUT} is out of date: run python docs/make_cli_reference.py",
                  file=sys.stderr)
            return 1
        return 0
    OUTPUT.write_text(text, encoding="utf-8")
    print(f"wrote {OUTPUT}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

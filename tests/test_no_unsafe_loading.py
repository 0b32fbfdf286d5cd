"""The shipped code never unpickles or evaluates anything, and listens on loopback only.

Static checks over every Python file orbitrig ships (the five packages, the benches, the
examples and the docs' scripts), by parsing them, not by running them:

* no deserialiser that can run code: ``pickle``/``cPickle``/``dill``/``cloudpickle``/
  ``jsonpickle``/``shelve``/``marshal``, ``joblib.load``, ``pandas.read_pickle``,
  ``torch.load``; no ``allow_pickle=True``; ``yaml.load`` only with a safe loader;
* no ``eval``/``exec``/``compile`` of text, no ``subprocess`` with ``shell=True``;
* every network listener is bound to the loopback interface: a Dask ``LocalCluster`` gets
  ``host=`` a loopback address, a socket ``bind`` a loopback address, and no wildcard address
  (``0.0.0.0``, ``::``, ``""`` as a host) appears.

One listener is allowed elsewhere, by the operator's choice: the browser view binds where
``orbitrig view --host`` says, and a non-loopback ``--host`` always comes with a token (its own
tests check the refusal of requests without it).
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SHIPPED = ["fpga", "sim", "host", "calibration", "analysis", "bench", "examples", "docs"]
LOOPBACK = {"127.0.0.1", "localhost", "::1"}
#: files whose listener binds an operator-chosen address (token-protected), with why
OPERATOR_BIND = {"host/view/server.py": "orbitrig view --host, which requires a token"}

UNSAFE_MODULES = {"pickle", "cPickle", "_pickle", "dill", "cloudpickle", "jsonpickle",
                  "shelve", "marshal"}
UNSAFE_CALLS = {("joblib", "load"), ("pandas", "read_pickle"), ("pd", "read_pickle"),
                ("torch", "load"), ("yaml", "unsafe_load"), ("yaml", "full_load"),
                ("numpy", "load"), ("np", "load")}
SAFE_YAML = {"SafeLoader", "CSafeLoader", "BaseLoader"}


def _files() -> list[Path]:
    out = []
    for top in SHIPPED:
        out.extend(p for p in sorted((ROOT / top).rglob("*.py")) if "__pycache__" not in p.parts)
    return out


def _dotted(node: ast.AST) -> str:
    if isinstance(node, ast.Name):
        return node.id
    if isinstance(node, ast.Attribute):
        return f"{_dotted(node.value)}.{node.attr}"
    return ""


def _problems(path: Path) -> list[str]:
    tree = ast.parse(path.read_text(encoding="utf-8"), str(path))
    where = path.relative_to(ROOT) if path.is_relative_to(ROOT) else path.name
    consts = {t.id: n.value.value for n in ast.walk(tree) if isinstance(n, ast.Assign)
              for t in n.targets if isinstance(t, ast.Name) and isinstance(n.value, ast.Constant)}
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for a in node.names:
                if a.name.split(".")[0] in UNSAFE_MODULES:
                    out.append(f"{where}:{node.lineno}: imports {a.name}")
        elif isinstance(node, ast.ImportFrom):
            if (node.module or "").split(".")[0] in UNSAFE_MODULES:
                out.append(f"{where}:{node.lineno}: imports from {node.module}")
        elif isinstance(node, ast.Call):
            name = _dotted(node.func)
            parts = tuple(name.rsplit(".", 1)) if "." in name else ("", name)
            kw = {k.arg: k.value for k in node.keywords if k.arg}
            if name in ("eval", "exec", "compile", "builtins.eval", "builtins.exec"):
                out.append(f"{where}:{node.lineno}: calls {name}()")
            if parts in UNSAFE_CALLS:
                if parts[1] != "load" or parts[0] not in ("numpy", "np") or (
                        isinstance(kw.get("allow_pickle"), ast.Constant)
                        and kw["allow_pickle"].value is True):
                    out.append(f"{where}:{node.lineno}: calls {name}()")
            if name.endswith("yaml.load") or name == "yaml.load":
                loader = kw.get("Loader")
                if loader is None or _dotted(loader).split(".")[-1] not in SAFE_YAML:
                    out.append(f"{where}:{node.lineno}: yaml.load without a safe Loader")
            if "allow_pickle" in kw and isinstance(kw["allow_pickle"], ast.Constant) and \
                    kw["allow_pickle"].value is True:
                out.append(f"{where}:{node.lineno}: allow_pickle=True")
            if name.startswith("subprocess.") and isinstance(kw.get("shell"), ast.Constant) \
                    and kw["shell"].value is True:
                out.append(f"{where}:{node.lineno}: subprocess with shell=True")
            if name.split(".")[-1] == "LocalCluster":
                host = kw.get("host")
                value = consts.get(host.id) if isinstance(host, ast.Name) else \
                    host.value if isinstance(host, ast.Constant) else None
                if value not in LOOPBACK:
                    out.append(f"{where}:{node.lineno}: LocalCluster without a loopback host")
            if name.split(".")[-1] == "bind" and node.args and isinstance(node.args[0], ast.Tuple):
                h = node.args[0].elts[0]
                value = consts.get(h.id) if isinstance(h, ast.Name) else \
                    h.value if isinstance(h, ast.Constant) else None
                if value not in LOOPBACK:
                    out.append(f"{where}:{node.lineno}: bind() to a non-loopback address")
        elif isinstance(node, ast.Constant) and node.value in ("0.0.0.0", "::"):
            out.append(f"{where}:{node.lineno}: wildcard address {node.value!r}")
    return out


def test_the_scan_covers_the_shipped_code():
    files = {p.relative_to(ROOT).as_posix() for p in _files()}
    assert {"host/recording.py", "calibration/table.py", "sim/scenario.py",
            "host/icmq_config.py", "fpga/rig.py"} <= files
    assert len(files) > 60


@pytest.mark.parametrize("path", _files(), ids=lambda p: p.relative_to(ROOT).as_posix())
def test_nothing_is_unpickled_evaluated_or_served_beyond_loopback(path):
    problems = _problems(path)
    if path.relative_to(ROOT).as_posix() in OPERATOR_BIND:
        problems = [p for p in problems if "bind()" not in p and "wildcard" not in p]
    assert problems == []


def test_the_operator_chosen_listener_still_binds():
    # the exemption above stays tied to a file that really binds a socket
    for rel in OPERATOR_BIND:
        assert any("bind()" in p for p in _problems(ROOT / rel)), rel


@pytest.mark.parametrize("source, found", [
    ("import pickle\n", "imports pickle"),
    ("from cloudpickle import loads\n", "imports from cloudpickle"),
    ("x = eval(text)\n", "calls eval()"),
    ("import numpy as np\na = np.load(f, allow_pickle=True)\n", "allow_pickle=True"),
    ("import yaml\nd = yaml.load(f)\n", "yaml.load without a safe Loader"),
    ("import subprocess\nsubprocess.run(cmd, shell=True)\n", "shell=True"),
    ("from distributed import LocalCluster\nc = LocalCluster(host='0.0.0.0')\n",
     "LocalCluster without a loopback host"),
    ("s.bind(('', 8080))\n", "bind() to a non-loopback address"),
])
def test_the_checks_find_what_they_look_for(tmp_path, source, found):
    p = tmp_path / "probe.py"
    p.write_text(source, encoding="utf-8")
    assert any(found in x for x in _problems(p))


def test_safe_forms_pass(tmp_path):
    p = tmp_path / "probe.py"
    p.write_text("import numpy as np\nimport yaml\na = np.load(f)\n"
                 "d = yaml.load(f, Loader=yaml.SafeLoader)\nLOOP = '127.0.0.1'\n"
                 "c = LocalCluster(host=LOOP)\ns.bind(('127.0.0.1', 0))\n", encoding="utf-8")
    assert _problems(p) == []

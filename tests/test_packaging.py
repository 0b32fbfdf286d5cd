"""The distribution: one import name at the top of site-packages, the installed package works
outside the checkout, and the repository's folders cannot be imported under their bare names."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("fpga", "host", "sim", "calibration", "analysis")


def _copy_of_the_tree(dest: Path) -> Path:
    """The checkout's files (tracked and new, not ignored) copied with their symlinks: building
    there leaves no build/ folder in the checkout."""
    listed = subprocess.run(["git", "ls-files", "--cached", "--others", "--exclude-standard", "-z"],
                            cwd=ROOT, capture_output=True, check=True).stdout.decode()
    for rel in filter(None, listed.split("\0")):
        src, dst = ROOT / rel, dest / rel
        if not src.is_symlink() and not src.is_file():
            continue                      # deleted in the work tree, not yet in the index
        dst.parent.mkdir(parents=True, exist_ok=True)
        if src.is_symlink():
            dst.symlink_to(os.readlink(src))
        else:
            shutil.copy2(src, dst)
    return dest


@pytest.fixture(scope="module")
def wheel(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("wheel")
    tree = _copy_of_the_tree(tmp_path_factory.mktemp("tree"))
    done = subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "-q", "-w",
                           str(out), str(tree)], capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-3000:]
    (whl,) = out.glob("orbitrig-*.whl")
    return whl


def test_the_wheel_puts_only_orbitrig_at_the_top(wheel: Path) -> None:
    names = zipfile.ZipFile(wheel).namelist()
    top = {n.split("/", 1)[0] for n in names}
    assert {t for t in top if not t.endswith(".dist-info")} == {"orbitrig"}
    assert len([t for t in top if t.endswith(".dist-info")]) == 1


def test_the_wheel_holds_every_package_and_its_data(wheel: Path) -> None:
    names = set(zipfile.ZipFile(wheel).namelist())
    for pkg in PACKAGES:
        for init in (ROOT / pkg).rglob("__init__.py"):
            rel = init.relative_to(ROOT).as_posix()
            assert f"orbitrig/{rel}" in names, f"{rel} is not in the wheel"
    for data in ("orbitrig/py.typed", "orbitrig/fpga/SPEC.md",
                 "orbitrig/fpga/vectors/worked_example.json",
                 "orbitrig/fpga/hdl/orbitrig_capture_core.vhd", "orbitrig/host/data/drive.dbc",
                 "orbitrig/host/data/cia402-drive.eds"):
        assert data in names, f"{data} is not in the wheel"


def test_the_installed_package_works_outside_the_checkout(wheel: Path, tmp_path: Path,
                                                          small_recording: Path) -> None:
    site = tmp_path / "site"
    done = subprocess.run([sys.executable, "-m", "pip", "install", "--no-deps", "-q",
                           "--target", str(site), str(wheel)], capture_output=True, text=True,
                          timeout=300)
    assert done.returncode == 0, done.stderr[-3000:]
    code = ("import orbitrig, sys\n"
            "assert orbitrig.__file__.startswith(sys.argv[1]), orbitrig.__file__\n"
            "import orbitrig.fpga, orbitrig.host.recording\n"
            "assert orbitrig.fpga.__file__.startswith(sys.argv[1]), orbitrig.fpga.__file__\n"
            "with orbitrig.open_recording(sys.argv[2]) as rec:\n"
            "    print(rec.summary()['words'], len(rec.edges(rec.sensors[0])))\n")
    env = {**os.environ, "PYTHONPATH": str(site)}
    run = subprocess.run([sys.executable, "-c", code, str(site), str(small_recording)],
                         cwd=tmp_path, env=env, capture_output=True, text=True, timeout=120)
    assert run.returncode == 0, run.stderr[-3000:]
    words, edges = (int(x) for x in run.stdout.split())
    assert words > 0 and edges > 0


@pytest.mark.parametrize("name", PACKAGES)
def test_a_bare_folder_name_is_refused(name: str) -> None:
    # a checkout on sys.path must not give a second copy of a package under its folder's name
    code = f"import sys; sys.path.insert(0, {str(ROOT)!r}); import {name}"
    run = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True,
                         timeout=60)
    assert run.returncode != 0
    assert f"orbitrig.{name}" in run.stderr and "ImportError" in run.stderr


def test_the_tests_import_the_installed_package() -> None:
    import orbitrig.fpga

    assert "fpga" not in sys.modules
    assert Path(orbitrig.fpga.__file__).resolve().parent == (ROOT / "fpga").resolve()

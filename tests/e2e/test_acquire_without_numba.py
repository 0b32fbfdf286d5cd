"""``orbitrig acquire`` and ``orbitrig info`` where numba cannot be imported (as on the sbRIO's
32-bit ARM, which numba has no wheels for): subprocesses whose ``import numba`` (and
``import scipy``, which they do not need either) raises ImportError (a ``sitecustomize``
meta-path hook), recording ``RIO0`` through nifpga's own layer
from a board that replays a word stream (``ORBITRIG_NIFPGA_LIBRARY=replay:…``, no emulator).
Their output is the numba path's, word for word and figure for figure."""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from orbitrig.fpga.bitfile import write_bitfile
from orbitrig.host.recording import Recording
from orbitrig.sim.emulation import generate_words
from tests.orbitrig_command import ORBITRIG

ROOT = Path(__file__).resolve().parents[2]
SCENARIO = ROOT / "examples" / "paper-bench.toml"
RIG = ROOT / "examples" / "paper-bench-rig.toml"

BLOCKER = '''import sys


class _Absent:
    """import numba (and scipy) fails, as where they cannot be installed."""

    def find_spec(self, name, path=None, target=None):
        if name.split(".")[0] in ("numba", "scipy"):
            raise ImportError(f"No module named {name!r} (blocked)")
        return None


sys.meta_path.insert(0, _Absent())
'''

# figures of the run itself (timing, CPU, where the file is), not of the recorded data
_RUN_KEYS = {"path", "wall_s", "words_per_s", "cpu_s", "max_fifo_fill", "start_time"}


@pytest.fixture(scope="module")
def setup(tmp_path_factory) -> dict:
    tmp = tmp_path_factory.mktemp("no-numba")
    (tmp / "block").mkdir()
    (tmp / "block" / "sitecustomize.py").write_text(BLOCKER)
    # a stream with overflow records and their gaps: the decoder's special words too
    scenario = tmp / "stall.toml"
    scenario.write_text(SCENARIO.read_text().replace(
        "[run]", "[faults.host_stall]\nat_s = 0.3\nduration_s = 0.05\n\n[run]", 1))
    words = generate_words(scenario, 0.8)
    np.asarray(words, "<u8").tofile(tmp / "words.u64")
    write_bitfile(tmp / "core.lvbitx")
    (tmp / "rig.toml").write_text(RIG.read_text().replace(
        "[capture]\n", '[capture]\nbitfile = "core.lvbitx"\n', 1))
    return {"tmp": tmp, "words": words}


def _env(setup: dict, numba: bool) -> dict[str, str]:
    env = dict(os.environ, ORBITRIG_NIFPGA_LIBRARY=f"replay:{setup['tmp'] / 'words.u64'}"
                                                   "?pace=fast")
    if not numba:
        env["PYTHONPATH"] = os.pathsep.join(
            [str(setup["tmp"] / "block"), *filter(None, [env.get("PYTHONPATH")])])
    return env


def _run(setup: dict, numba: bool, *args: str) -> subprocess.CompletedProcess:
    return subprocess.run([*ORBITRIG, *args], capture_output=True, text=True, timeout=180,
                          cwd=ROOT, env=_env(setup, numba))


def _last_json(out: str) -> dict:
    return json.loads(out.strip().splitlines()[-1])


def _data(d: dict) -> dict:
    return {k: v for k, v in d.items() if k not in _RUN_KEYS}


def test_the_blocker_blocks(setup):
    for module in ("numba", "scipy"):
        r = subprocess.run([sys.executable, "-c", f"import {module}"], capture_output=True,
                           text=True, env=_env(setup, numba=False), timeout=60)
        assert r.returncode != 0 and "blocked" in r.stderr
    r = subprocess.run([sys.executable, "-c", "from orbitrig.fpga import decode_kernels as K; "
                        "print(K.COMPILED)"], capture_output=True, text=True,
                       env=_env(setup, numba=False), timeout=60)
    assert r.returncode == 0 and r.stdout.strip() == "False", r.stderr


def test_acquire_and_info_without_numba_equal_the_numba_path(setup):
    tmp = setup["tmp"]
    summaries, infos = {}, {}
    for numba in (False, True):
        out = tmp / f"rec-{'numba' if numba else 'numpy'}.h5"
        r = _run(setup, numba, "acquire", "--rig", str(tmp / "rig.toml"), "--resource", "RIO0",
                 "-o", str(out), "-f", "--no-drive", "--json")
        assert r.returncode == 0, r.stderr
        summaries[numba] = _last_json(r.stdout)
        with Recording.open(out) as rec:
            assert rec.words().tobytes() == setup["words"].tobytes()
            assert rec.complete and rec.verify() == []
        info = _run(setup, numba, "info", str(out), "--json", "--verify")
        assert info.returncode == 0, info.stderr
        infos[numba] = _last_json(info.stdout)
        events = _run(setup, numba, "info", str(out), "--events")
        assert events.returncode == 0, events.stderr
        # the text without the file's name and start time
        infos[(numba, "events")] = re.sub(r"\d{4}-\d\d-\d\dT[\d:.]+[+-]\d\d:\d\d", "START",
                                          events.stdout.replace(str(out), "REC"))
    no, yes = summaries[False], summaries[True]
    assert no["overflow_events"] > 0 and no["stop_reason"] == "source_end"
    assert _data(no) == _data(yes)
    assert _data(infos[False]) == _data(infos[True])
    assert infos[(False, "events")] == infos[(True, "events")]
    # and info without numba on the numba path's recording
    cross = _run(setup, False, "info", str(tmp / "rec-numba.h5"), "--json", "--verify")
    assert cross.returncode == 0, cross.stderr
    assert _data(_last_json(cross.stdout)) == _data(infos[True])

"""Suite-wide fixtures and the guard that an empty run fails."""

from __future__ import annotations

from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = ROOT / "examples"


@pytest.fixture(scope="session")
def examples_dir() -> Path:
    """The shipped example rig and scenario files."""
    return EXAMPLES


@pytest.fixture(scope="session")
def small_recording(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """0.2 s of the paper's bench, acquired from the emulator through the Python API."""
    import orbitrig

    path = tmp_path_factory.mktemp("small") / "small.h5"
    orbitrig.record(f"sim:{EXAMPLES / 'paper-bench.toml'}", path, duration_s=0.2, quiet=True,
                    handle_signals=False, resource_options={"pace": "fast"})
    return path


def pytest_sessionfinish(session: pytest.Session, exitstatus: int) -> None:
    # A run that executed no test must fail, also when collection found nothing to select.
    if getattr(session.config, "workerinput", None) is not None:
        return
    reporter = session.config.pluginmanager.get_plugin("terminalreporter")
    passed = len(reporter.stats.get("passed", [])) if reporter else 0
    if passed == 0 and exitstatus == 0:
        session.exitstatus = pytest.ExitCode.NO_TESTS_COLLECTED

"""How the tests start the ``orbitrig`` command in a child process: the console script
operators run, installed beside this interpreter, or the same entry point through ``-c``
where it is not installed."""

from __future__ import annotations

import sys
from pathlib import Path

_SCRIPT = Path(sys.executable).with_name("orbitrig")
ORBITRIG = [str(_SCRIPT)] if _SCRIPT.exists() else [
    sys.executable, "-c", "import sys; from orbitrig.host.cli import main; sys.exit(main())"]

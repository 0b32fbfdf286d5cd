"""Start-up cost of the command line, as a ratio to Python's own start.

Each figure is the best of --repeat runs of a fresh process (wall time, so the operating system's
own start and the imports count): ``python_s`` is ``python -c pass`` (the baseline), ``help_s``
``orbitrig --help``, ``command_help_s`` the slowest ``orbitrig COMMAND --help`` over every
subcommand, ``version_s`` ``orbitrig --version`` and ``info_s`` ``orbitrig info`` on a small
recording (0.2 s of the paper's bench, made first with the emulator). The peak RSS of each is
reported too (``*_rss_mb``).

    python bench/startup.py [--repeat K] [--json]
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

ORBITRIG = [sys.executable, "-c", "import sys; from orbitrig.host.cli import main; "
            "sys.exit(main())"]
_SCRIPT = Path(sys.executable).with_name("orbitrig")
if _SCRIPT.exists():
    ORBITRIG = [str(_SCRIPT)]


def _run(cmd: list[str]) -> tuple[float, float]:
    """Wall time (s) and the child's peak RSS (MiB) of one run of ``cmd``."""
    exe = cmd[0] if os.path.isabs(cmd[0]) else shutil.which(cmd[0]) or cmd[0]
    with tempfile.TemporaryFile() as err:
        t0 = time.perf_counter()
        pid = os.fork()
        if pid == 0:  # pragma: no cover - the child
            os.dup2(os.open(os.devnull, os.O_WRONLY), 1)
            os.dup2(err.fileno(), 2)
            os.execv(exe, cmd)
        _, status, usage = os.wait4(pid, 0)
        dt = time.perf_counter() - t0
        if os.waitstatus_to_exitcode(status) != 0:
            err.seek(0)
            raise SystemExit(f"{' '.join(cmd)} failed: {err.read().decode()[-500:]}")
    return dt, usage.ru_maxrss / 1024.0


def best(cmd: list[str], repeat: int) -> tuple[float, float]:
    """Best wall time over ``repeat`` runs and the peak RSS (MiB) seen, measured from a small
    process of its own: a child's peak RSS counts the memory of the process it was forked
    from, so the measuring process must not have loaded numpy itself."""
    out = subprocess.run([sys.executable, __file__, "--spawn", str(repeat), *cmd],
                         capture_output=True, text=True)
    if out.returncode != 0:
        raise SystemExit(out.stderr.strip())
    t, rss = json.loads(out.stdout)
    return float(t), float(rss)


def main() -> None:
    from bench._common import SCENARIO, parser, report

    p = parser(__doc__.splitlines()[0])
    p.add_argument("--repeat", type=int, default=5, help="runs per figure, best kept (5)")
    args = p.parse_args()
    from orbitrig.host.cli import COMMANDS

    with tempfile.TemporaryDirectory() as tmp:
        rec = Path(tmp) / "small.h5"
        subprocess.run([*ORBITRIG, "acquire", "--scenario", str(SCENARIO), "-o", str(rec),
                        "--duration", "0.2", "--pace", "fast", "-q", "--json"], check=True,
                       stdout=subprocess.DEVNULL)
        python_s, python_rss = best([sys.executable, "-c", "pass"], args.repeat)
        help_s, help_rss = best([*ORBITRIG, "--help"], args.repeat)
        version_s, _ = best([*ORBITRIG, "--version"], args.repeat)
        per_command = {c: best([*ORBITRIG, c, "--help"], args.repeat)
                       for c in sorted([*COMMANDS, "simulate"])}
        info_s, info_rss = best([*ORBITRIG, "info", str(rec)], args.repeat)
    slowest = max(per_command, key=lambda c: per_command[c][0])
    results = {
        "python_s": python_s, "help_s": help_s, "version_s": version_s,
        "command_help_s": per_command[slowest][0], "slowest_command": slowest,
        "commands_help_s": {c: v[0] for c, v in per_command.items()},
        "info_s": info_s,
        "help_vs_python": help_s / python_s, "info_vs_python": info_s / python_s,
        "python_rss_mb": python_rss, "help_rss_mb": help_rss, "info_rss_mb": info_rss,
        "load_average_1min": os.getloadavg()[0],
    }
    lines = [f"command-line start-up, best of {args.repeat}; baseline python -c pass: "
             f"{1e3 * python_s:.0f} ms ({python_rss:.0f} MiB)",
             f"  orbitrig --help          {1e3 * help_s:6.0f} ms  ({help_s / python_s:5.1f} × "
             f"python; {help_rss:.0f} MiB)   target <= 300 ms",
             f"  orbitrig --version       {1e3 * version_s:6.0f} ms",
             f"  orbitrig COMMAND --help  {1e3 * per_command[slowest][0]:6.0f} ms at most "
             f"({slowest})   target <= 300 ms",
             f"  orbitrig info small.h5   {1e3 * info_s:6.0f} ms  ({info_s / python_s:5.1f} × "
             f"python; {info_rss:.0f} MiB)   target <= 600 ms",
             f"  (load average {results['load_average_1min']:.1f} on {os.cpu_count()} cores)"]
    report(results, args.json, lines)


if __name__ == "__main__":
    if len(sys.argv) > 2 and sys.argv[1] == "--spawn":
        runs = [_run(sys.argv[3:]) for _ in range(int(sys.argv[2]))]
        print(json.dumps([min(r[0] for r in runs), max(r[1] for r in runs)]))
    else:
        main()

"""Benchmark of the command line's start-up (issue 10, item 1): ``unicycle-cosim --help`` and an argument error.

    python benchmarks/bench_cli.py [--repeat 5]

Each command runs as a child process (the console script next to this Python, else ``python -m orchestrator.cli``);
prints one JSON document with the median and the spread of ``--repeat`` wall times per command, and the cumulative
import time of ``orchestrator.cli`` measured with ``python -X importtime`` (median over ``--repeat`` children).
No assertions: the numbers are for the report and the pages (docs/figures.py).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import re
import statistics
import subprocess
import sys
import time
from pathlib import Path

SCRIPT = Path(sys.executable).parent / "unicycle-cosim"
#: the console script's command line, or the module when the project is not installed beside this Python
CLI = [str(SCRIPT)] if SCRIPT.is_file() else [sys.executable, "-m", "orchestrator.cli"]
CASES = {
    "help": ["--help"],
    "argument_error": ["run", "--stop-time", "soon"],  # argparse refuses it: exit 2
}


def wall_times(argv: list[str], repeat: int) -> tuple[list[float], int]:
    """Wall times of ``repeat`` runs of ``argv`` as a child process, and its exit status."""
    times, code = [], None
    for _ in range(repeat):
        t0 = time.perf_counter()
        proc = subprocess.run(argv, capture_output=True)
        times.append(time.perf_counter() - t0)
        code = proc.returncode
    return times, code


def import_time(repeat: int) -> float:
    """Median cumulative import time of ``orchestrator.cli`` [s] (``-X importtime``, microseconds per line)."""
    totals = []
    for _ in range(repeat):
        proc = subprocess.run([sys.executable, "-X", "importtime", "-c", "import orchestrator.cli"],
                              capture_output=True, text=True, check=True)
        match = re.search(r"^import time:\s+\d+ \|\s+(\d+) \|\s*orchestrator\.cli$", proc.stderr, re.MULTILINE)
        totals.append(int(match.group(1)) / 1e6)
    return statistics.median(totals)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=5)
    args = parser.parse_args()
    results = {}
    for name, extra in CASES.items():
        times, code = wall_times(CLI + extra, args.repeat)
        results[name] = {"command": " ".join(["unicycle-cosim", *extra]), "exit_status": code,
                         "median_s": round(statistics.median(times), 4), "min_s": round(min(times), 4),
                         "max_s": round(max(times), 4)}
    print(json.dumps({"machine": {"python": platform.python_version(), "cpus": os.cpu_count(),
                                  "load_1min": round(os.getloadavg()[0], 2)},
                      "repeat": args.repeat, "cli": CLI, "wall_time": results,
                      "import_time_orchestrator_cli_s": round(import_time(args.repeat), 4)}, indent=2))


if __name__ == "__main__":
    main()

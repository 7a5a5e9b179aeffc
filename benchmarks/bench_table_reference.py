"""Benchmark of the table reference (``kind = "table"``): loading a scenario whose waypoints come from a CSV, and the
cost of one ``sample`` (what the in-process loop and the reference FMU do at every step), against the figure-eight.

    python benchmarks/bench_table_reference.py [--waypoints 10 100 1000 10000] [--repeat 3] [--samples 20000]

Each case is the shipped ``lap`` scenario (the paper's, 40 s) with its waypoint file replaced by an open table of n
waypoints on an ellipse (1.2 m by 1 m, one lap in 40 s), written as CSV into a temporary folder beside the scenario.
Prints one JSON document: per n the CSV size, the best of ``--repeat`` wall times of ``Scenario.from_toml`` (read,
check, splines, bounds), of ``scenario.reference()`` (what every run and FMU instance builds) and the mean time of
``sample`` at 1 ms steps; the same for the paper's figure-eight; and the machine.  No assertions: the numbers are for
the report.
"""

from __future__ import annotations

import argparse
import json
import math
import platform
import sys
import tempfile
import time
from importlib import resources
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from machine import machine

from fmu_src.scenario import Scenario


def best_of(repeat: int, call) -> tuple[float, object]:
    best, value = math.inf, None
    for _ in range(repeat):
        t0 = time.perf_counter()
        value = call()
        best = min(best, time.perf_counter() - t0)
    return best, value


def sample_time(scenario: Scenario, samples: int) -> float:
    """Mean wall time of ``reference.sample(k * 1 ms)``, k = 0..samples-1 [s]."""
    ref = scenario.reference()
    t0 = time.perf_counter()
    for k in range(samples):
        ref.sample(k * 1e-3)
    return (time.perf_counter() - t0) / samples


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--waypoints", type=int, nargs="+", default=[10, 100, 1000, 10000])
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--samples", type=int, default=20000)
    args = parser.parse_args()
    lap = resources.files("fmu_src").joinpath("scenarios/lap.toml").read_text()
    results = []
    paper = Scenario.preset("paper")
    seconds, _ = best_of(args.repeat, lambda: Scenario.preset("paper"))
    results.append({"case": "figure_eight_paper", "load_s": round(seconds, 6),
                    "reference_s": round(best_of(args.repeat, paper.reference)[0], 6),
                    "sample_us": round(1e6 * sample_time(paper, args.samples), 3)})
    with tempfile.TemporaryDirectory() as tmp:
        for n in args.waypoints:
            folder = Path(tmp) / str(n)
            folder.mkdir()
            lines = ["t,x,y"] + [f"{40.0 * k / (n - 1)!r},{1.2 * math.cos(2 * math.pi * k / (n - 1))!r},"
                                 f"{math.sin(2 * math.pi * k / (n - 1))!r}" for k in range(n)]
            (folder / "waypoints.csv").write_text("\n".join(lines) + "\n")
            (folder / "scenario.toml").write_text(lap.replace('file = "lap.csv"', 'file = "waypoints.csv"')
                                                  .replace("periodic = true", "periodic = false"))
            seconds, sc = best_of(args.repeat, lambda path=folder / "scenario.toml": Scenario.from_toml(path))
            results.append({"case": f"table_{n}_waypoints", "csv_bytes": (folder / "waypoints.csv").stat().st_size,
                            "load_s": round(seconds, 6),
                            "reference_s": round(best_of(args.repeat, sc.reference)[0], 6),
                            "sample_us": round(1e6 * sample_time(sc, args.samples), 3),
                            "bounds": {k: sc.reference_bounds[k] for k in ("v_d_min", "v_d_max", "omega_d_max")}})
    print(json.dumps({"python": platform.python_version(), "machine": machine(), "repeat": args.repeat,
                      "results": results}, indent=1))


if __name__ == "__main__":
    main()

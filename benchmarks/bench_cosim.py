"""Benchmark of the co-simulation: wall time of the 40 s paper run (corrected variant) with the three FMUs in fmpy
(Gauss-Seidel, and Jacobi) against the in-process loop of the same variant.

    python benchmarks/bench_cosim.py [--repeat 3] [--json out.json] [--fmu-dir DIR]

The FMUs are built first (not timed).  ``wall_s`` is the simulation loop as reported in summary.json
(``wall_time_s``); ``total_s`` is the whole ``run()`` call (design, FMU extraction and instantiation included).
Figures are the minimum over the repeats (median also given).

Targets on the 2-core reference machine: co-simulation (Gauss-Seidel) / in-process wall-time ratio <= 1.5, and
the 40 s Gauss-Seidel co-simulation under 4 s.
"""

from __future__ import annotations

import argparse
import json
import statistics
import tempfile
import time
import warnings
from pathlib import Path

from fmu_src.fmi.package import build_all
from fmu_src.scenario import Scenario
from orchestrator.api import run

VARIANT = "corrected"
TARGET_RATIO = 1.5
TARGET_COSIM_S = 4.0


def timed_runs(scenario, fmu_dir: Path, engine: str, master: str, repeat: int) -> dict:
    """Wall (loop) and total (run call) times of ``repeat`` runs, and the run's key figures."""
    walls, totals, summary = [], [], None
    for _ in range(repeat):
        t0 = time.perf_counter()
        result = run(scenario, VARIANT, engine=engine, master=master, fmu_dir=fmu_dir)
        totals.append(time.perf_counter() - t0)
        walls.append(result.summary["wall_time_s"])
        summary = result.summary
    return {
        "wall_s_min": min(walls), "wall_s_median": statistics.median(walls),
        "total_s_min": min(totals), "total_s_median": statistics.median(totals),
        "samples": summary["samples"], "constraints_satisfied": summary["constraints"]["satisfied"],
        "settling_time_0.01": summary["tracking"]["settling_time_0.01"],
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3, help="runs per configuration (default 3)")
    ap.add_argument("--json", help="also write the figures to this file")
    ap.add_argument("--fmu-dir", help="build the FMUs here (default: a temporary folder)")
    args = ap.parse_args()
    if args.repeat < 1:
        ap.error("--repeat must be >= 1")
    warnings.simplefilter("ignore")
    sc = Scenario.preset("paper")
    with tempfile.TemporaryDirectory(prefix="bench-cosim-") as tmp:
        fmu_dir = Path(args.fmu_dir) if args.fmu_dir else Path(tmp) / "fmus"
        t0 = time.perf_counter()
        build_all(sc, VARIANT, fmu_dir)
        build_s = time.perf_counter() - t0
        report = {
            "scenario": sc.name, "variant": VARIANT, "stop_time_s": sc.stop_time, "step_s": sc.step_size,
            "repeat": args.repeat, "build_s": build_s,
            "in_process": timed_runs(sc, fmu_dir, "in-process", "gauss-seidel", args.repeat),
            "cosim_gauss_seidel": timed_runs(sc, fmu_dir, "fmpy", "gauss-seidel", args.repeat),
            "cosim_jacobi": timed_runs(sc, fmu_dir, "fmpy", "jacobi", args.repeat),
        }
    gs, ip = report["cosim_gauss_seidel"], report["in_process"]
    ratio = gs["wall_s_min"] / ip["wall_s_min"]
    report["ratio_gauss_seidel_to_in_process"] = ratio
    report["ratio_total_gauss_seidel_to_in_process"] = gs["total_s_min"] / ip["total_s_min"]
    report["ratio_jacobi_to_in_process"] = report["cosim_jacobi"]["wall_s_min"] / ip["wall_s_min"]
    report["targets"] = {"ratio_max": TARGET_RATIO, "cosim_wall_s_max": TARGET_COSIM_S,
                         "ratio_met": ratio <= TARGET_RATIO, "cosim_wall_met": gs["wall_s_min"] < TARGET_COSIM_S}
    print(json.dumps(report, indent=2))
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(report, fh, indent=2)


if __name__ == "__main__":
    main()

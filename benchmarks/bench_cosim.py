"""Benchmark of the co-simulation: wall time of the 40 s paper run (corrected variant) with the three FMUs in fmpy
(Gauss-Seidel, and Jacobi) against the in-process loop of the same variant, as ratios that carry from machine to
machine.

    python benchmarks/bench_cosim.py [--repeat 3] [--json out.json] [--fmu-dir DIR]

The FMUs are built first (not timed).  ``wall_s`` is the simulation loop as reported in summary.json
(``wall_time_s``); ``total_s`` is the whole ``run()`` call (design, FMU extraction and instantiation included).
The three configurations run in turn, ``--repeat`` rounds; times are the minimum over the rounds (median and
every round also given), ratios are taken round by round (min / median / max over the rounds).

Absolute times depend on the CPU and on what else runs on it; the report names the CPU (model name of
/proc/cpuinfo, number of cores) and the load average (os.getloadavg(), 1/5/15 min) before and after, and gives
``ratios``: co-simulation (Gauss-Seidel, Jacobi) / in-process wall time, and the real-time factor (simulated time
/ wall time) of each engine.  Targets: Gauss-Seidel / in-process <= 1.5 (not met), and the 40 s Gauss-Seidel
co-simulation faster than 10 times real time (under 4 s).
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
import warnings
from pathlib import Path

from machine import machine, publish  # benchmarks/machine.py, beside this script

from fmu_src.fmi.package import build_all
from fmu_src.scenario import Scenario
from orchestrator.api import run

VARIANT = "corrected"
TARGET_RATIO = 1.5
TARGET_COSIM_S = 4.0


CONFIGS = {"in_process": ("in-process", "gauss-seidel"), "cosim_gauss_seidel": ("fmpy", "gauss-seidel"),
           "cosim_jacobi": ("fmpy", "jacobi")}


def _one_run(scenario, fmu_dir: Path, engine: str, master: str) -> tuple[float, float, dict]:
    """Wall (loop) and total (run call) time of one run, and its summary."""
    t0 = time.perf_counter()
    result = run(scenario, VARIANT, engine=engine, master=master, fmu_dir=fmu_dir)
    return result.summary["wall_time_s"], time.perf_counter() - t0, result.summary


def timed_rounds(scenario, fmu_dir: Path, repeat: int) -> tuple[dict, list[dict]]:
    """``repeat`` rounds, each running every configuration once (in-process, Gauss-Seidel, Jacobi, in turn, so that
    a drift of the machine's speed hits all three alike); per configuration its times and key figures, and per
    round the wall times."""
    walls = {name: [] for name in CONFIGS}
    totals = {name: [] for name in CONFIGS}
    summaries = {}
    for _ in range(repeat):
        for name, (engine, master) in CONFIGS.items():
            wall, total, summaries[name] = _one_run(scenario, fmu_dir, engine, master)
            walls[name].append(wall)
            totals[name].append(total)
    out = {}
    for name in CONFIGS:
        s = summaries[name]
        out[name] = {
            "wall_s_min": min(walls[name]), "wall_s_median": statistics.median(walls[name]),
            "wall_s_all": walls[name],
            "total_s_min": min(totals[name]), "total_s_median": statistics.median(totals[name]),
            "samples": s["samples"], "constraints_satisfied": s["constraints"]["satisfied"],
            "settling_time_0.01": s["tracking"]["settling_time_0.01"],
        }
    rounds = [{name: walls[name][i] for name in CONFIGS} for i in range(repeat)]
    return out, rounds


def _spread(values: list[float]) -> dict:
    return {"min": min(values), "median": statistics.median(values), "max": max(values)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3, help="runs per configuration (default 3)")
    ap.add_argument("--json", help="also write the figures to this file")
    ap.add_argument("--fmu-dir", help="build the FMUs here (default: a temporary folder)")
    args = ap.parse_args()
    if args.repeat < 1:
        ap.error("--repeat must be >= 1")
    warnings.simplefilter("ignore")
    before = machine()
    sc = Scenario.preset("paper")
    with tempfile.TemporaryDirectory(prefix="bench-cosim-") as tmp:
        fmu_dir = Path(args.fmu_dir) if args.fmu_dir else Path(tmp) / "fmus"
        t0 = time.perf_counter()
        build_all(sc, VARIANT, fmu_dir)
        build_s = time.perf_counter() - t0
        report = {
            "scenario": sc.name, "variant": VARIANT, "stop_time_s": sc.stop_time, "step_s": sc.step_size,
            "repeat": args.repeat, "build_s": build_s,
        }
        configs, rounds = timed_rounds(sc, fmu_dir, args.repeat)
        report.update(configs)
    gs, ip = report["cosim_gauss_seidel"], report["in_process"]
    ratio = gs["wall_s_min"] / ip["wall_s_min"]
    # ratios round by round (the runs of one round are next to each other in time), and from the minima
    report["ratios"] = {
        "gauss_seidel_to_in_process": _spread([r["cosim_gauss_seidel"] / r["in_process"] for r in rounds]),
        "jacobi_to_in_process": _spread([r["cosim_jacobi"] / r["in_process"] for r in rounds]),
        "gauss_seidel_to_in_process_of_minima": ratio,
        "total_gauss_seidel_to_in_process_of_minima": gs["total_s_min"] / ip["total_s_min"],
        "real_time_factor_in_process": _spread([sc.stop_time / r["in_process"] for r in rounds]),
        "real_time_factor_gauss_seidel": _spread([sc.stop_time / r["cosim_gauss_seidel"] for r in rounds]),
        "real_time_factor_jacobi": _spread([sc.stop_time / r["cosim_jacobi"] for r in rounds]),
    }
    report["targets"] = {"ratio_max": TARGET_RATIO, "cosim_wall_s_max": TARGET_COSIM_S,
                         "ratio_met": ratio <= TARGET_RATIO, "cosim_wall_met": gs["wall_s_min"] < TARGET_COSIM_S}
    publish(report, before, args.json)


if __name__ == "__main__":
    main()

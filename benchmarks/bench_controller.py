"""Benchmark of the controller core (issue 2): design time per variant, per-step cost of the law in feedback and
MPC mode, MPC solve times, and the wall time of the 40 s in-process run.

    python benchmarks/bench_controller.py [--repeat 3] [--json out.json]

Targets on the 2-core reference machine: 40 s corrected run in-process < 2 s; MPC p95 < 5 ms and max < h.
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
import warnings

import numpy as np

from fmu_src.design import VARIANTS, design
from fmu_src.law import FEEDBACK, ControlLaw
from fmu_src.scenario import Scenario
from orchestrator.api import run
from plant_model import UnicyclePlant


def design_times(scenario, repeat: int) -> dict:
    out = {}
    for variant in VARIANTS:
        times = []
        for _ in range(repeat):
            t0 = time.perf_counter()
            design(scenario, variant)
            times.append(time.perf_counter() - t0)
        out[variant] = min(times)
    return out


def per_step_costs(scenario, variant: str = "corrected") -> dict:
    """Time every law.step of a 40 s run and split by what the step did."""
    d = design(scenario, variant)
    law = ControlLaw(d)
    ref = scenario.reference()
    plant = UnicyclePlant(scenario.pose0, scenario.d1, scenario.d2)
    dt = scenario.step_size
    n = int(round(scenario.stop_time / dt))
    fb, hold, solve = [], [], []
    clock = time.perf_counter
    for k in range(n + 1):
        t = k * dt
        r = ref.sample(t)
        t0 = clock()
        v, w, diag = law.step(t, plant.pose, (r.x, r.y, r.theta, r.v, r.omega), dt)
        el = clock() - t0
        (solve if diag.mpc_solved_now else fb if diag.mode == FEEDBACK else hold).append(el)
        if k < n:
            plant.step(t, dt, v, w)
    sol = np.array(law.solve_times)
    return {
        "feedback_step_median_us": 1e6 * statistics.median(fb) if fb else None,
        "mpc_hold_step_median_us": 1e6 * statistics.median(hold) if hold else None,
        "mpc_solve_step_median_ms": 1e3 * statistics.median(solve) if solve else None,
        "mpc_solves": int(sol.size),
        "mpc_solve_median_ms": 1e3 * float(np.median(sol)),
        "mpc_solve_p95_ms": 1e3 * float(np.percentile(sol, 95)),
        "mpc_solve_max_ms": 1e3 * float(sol.max()),
        "application_time_ms": 1e3 * scenario.application_time,
    }


def run_wall_times(scenario, repeat: int) -> dict:
    walls = [run(scenario, "corrected", engine="in-process").summary["wall_time_s"] for _ in range(repeat)]
    return {"in_process_40s_wall_s_min": min(walls), "in_process_40s_wall_s_median": statistics.median(walls)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--json", help="also write the figures to this file")
    args = ap.parse_args()
    warnings.simplefilter("ignore")
    sc = Scenario.preset("paper")
    report = {"design_time_s": design_times(sc, args.repeat), "law": per_step_costs(sc),
              "run": run_wall_times(sc, args.repeat)}
    print(json.dumps(report, indent=2))
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(report, fh, indent=2)


if __name__ == "__main__":
    main()

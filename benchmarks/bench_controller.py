"""Benchmark of the controller core: design time per variant, per-step cost of the law in feedback and MPC mode,
MPC solve times, and the wall time of the 40 s in-process run, with the ratios that carry from machine to machine.

    python benchmarks/bench_controller.py [--repeat 3] [--json out.json]

Absolute times depend on the CPU and on what else runs on it; the report therefore names the CPU (model name of
/proc/cpuinfo, number of cores) and the load average (os.getloadavg(), 1/5/15 min) before and after, and gives
ratios (``ratios``, each as min / median / max over the repetitions):

- ``mpc_solve_p95_over_h``, ``mpc_solve_max_over_h``: MPC solve time over the MPC application time h (the solve
  must end well within h; target p95 < 0.1 h, max < h);
- ``feedback_step_over_dt``: one law step in feedback mode over the 1 ms simulation step;
- ``in_process_real_time_factor``: simulated time / wall time of the 40 s in-process run (how many times faster
  than real time; target > 20, i.e. under 2 s).

The law is timed with the reference passed as a tuple (what the in-process loop and the controller FMU pass) and,
separately, as the ``ReferenceSample`` that ``scenario.reference().sample(t)`` returns.  Each figure is the minimum
over ``--repeat`` repetitions (of the per-run median, for the per-step figures).
"""

from __future__ import annotations

import argparse
import statistics
import time
import warnings

import numpy as np

from machine import machine, publish  # benchmarks/machine.py, beside this script

from fmu_src.design import VARIANTS, design
from fmu_src.law import FEEDBACK, ControlLaw, LawInputError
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


def per_step_costs(scenario, variant: str = "corrected", as_sample: bool = False) -> dict | None:
    """Time every law.step of a 40 s run and split by what the step did; the reference goes in as a tuple, or as
    the ReferenceSample itself with ``as_sample`` (None if the law refuses it)."""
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
        if as_sample:
            t0 = clock()
            try:
                v, w, diag = law.step(t, plant.pose, r, dt)
            except (LawInputError, TypeError):  # a law older than the ReferenceSample input
                return None
            el = clock() - t0
        else:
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
        "step_ms": 1e3 * dt,
    }


PER_REPEAT = ("feedback_step_median_us", "mpc_hold_step_median_us", "mpc_solve_median_ms", "mpc_solve_p95_ms",
              "mpc_solve_max_ms")


def _best(runs: list[dict]) -> dict:
    """Per key, the minimum over the repetitions (counts and constants are the same in each)."""
    return {k: (min(r[k] for r in runs) if runs[0][k] is not None else None) for k in runs[0]}


def _spread(values: list[float]) -> dict:
    return {"min": min(values), "median": statistics.median(values), "max": max(values)}


def run_wall_times(scenario, repeat: int) -> dict:
    walls = [run(scenario, "corrected", engine="in-process").summary["wall_time_s"] for _ in range(repeat)]
    return {"in_process_40s_wall_s_min": min(walls), "in_process_40s_wall_s_median": statistics.median(walls),
            "in_process_40s_wall_s_all": walls}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3, help="repetitions of each measurement (default 3)")
    ap.add_argument("--json", help="also write the figures to this file")
    args = ap.parse_args()
    if args.repeat < 1:
        ap.error("--repeat must be >= 1")
    warnings.simplefilter("ignore")
    before = machine()
    sc = Scenario.preset("paper")
    law_runs = [per_step_costs(sc) for _ in range(args.repeat)]
    sample_runs = [per_step_costs(sc, as_sample=True) for _ in range(args.repeat)]
    law = _best(law_runs)
    report = {
        "design_time_s": design_times(sc, args.repeat),
        "law": law,
        "law_reference_sample": None if None in sample_runs else _best(sample_runs),
        "law_per_repeat": {k: [r[k] for r in law_runs] for k in PER_REPEAT},
        "run": run_wall_times(sc, args.repeat),
    }
    h, dt = law["application_time_ms"], law["step_ms"]
    report["ratios"] = {  # min / median / max over the repetitions
        "mpc_solve_p95_over_h": _spread([r["mpc_solve_p95_ms"] / h for r in law_runs]),
        "mpc_solve_max_over_h": _spread([r["mpc_solve_max_ms"] / h for r in law_runs]),
        "feedback_step_over_dt": _spread([1e-3 * r["feedback_step_median_us"] / dt for r in law_runs]),
        "in_process_real_time_factor": _spread([sc.stop_time / w
                                                for w in report["run"]["in_process_40s_wall_s_all"]]),
    }
    publish(report, before, args.json)


if __name__ == "__main__":
    main()

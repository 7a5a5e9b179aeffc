"""Benchmark of the MPC's two solvers, rti (the real-time iteration, the default: ``fmu_src.mpc.ITERATIONS`` SQP
iterations per sample, DAQP QP) and ipopt (solved to convergence, the reference), and of rti as casadi-generated C,
on the 40 s paper scenario and seeded random cases (``tests/cases.py``), corrected variant, in-process engine.

    python benchmarks/bench_mpc_solvers.py [--cases 20] [--replays 3] [--json out.json]

Per solver, in Python: MPC solve time median / p95 / max over every solve of every run (failed ones included: the
law's own clock around ``_MPCBase._run``), the failed solves and the statuses, for ipopt its iterations (median,
max), the runs whose constraints held, and the tracking figures of each run (final error norm, settling times below
0.05 and 0.01).  Then every rti solve is replayed in the generated C (``fmu_src.native.mpc_codegen``, compiled with
``compile_shared`` and DAQP's static library as ``tests/test_mpc_codegen.py`` does), each from the parameter and
warm start the Python solve started from, through ``mpc.h``, ``--replays`` times: its solve time
(``unicycle_mpc_last_solve_time``, the C's clock around the iteration) in the first replay and the least over the
replays (a replay that another process preempted is left out), whether its verdict is the Python one, and the
largest difference of the new iterate and multipliers (0 expected: both evaluate the same casadi functions).  The report names the CPU and the
load average before and after (``benchmarks/machine.publish``): times depend on what else runs.
"""

from __future__ import annotations

import argparse
import ctypes
import json
import statistics
import sys
import tempfile
import time
import warnings
from pathlib import Path

import numpy as np

from machine import machine, publish  # benchmarks/machine.py, beside this script

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))
from cases import random_case  # tests/cases.py: the seeded random cases the tests use

from fmu_src import mpc as mpc_module
from fmu_src.design import design
from fmu_src.native.compiler import compile_shared
from fmu_src.native.mpc_codegen import NATIVE_DIR, daqp_paths, write_mpc_sources
from fmu_src.scenario import Scenario
from orchestrator.api import run

VARIANT = "corrected"
C_INDEX = 2  # VARIANTS.index("corrected")
_DOUBLES = np.ctypeslib.ndpointer(np.float64, flags="C_CONTIGUOUS")


def _stats_ms(times_s) -> dict:
    t = np.asarray(times_s, float) * 1e3
    if not t.size:
        return {"n": 0}
    return {"n": int(t.size), "median_ms": round(float(np.median(t)), 4),
            "p95_ms": round(float(np.percentile(t, 95)), 4), "max_ms": round(float(t.max()), 4)}


class Recorder:
    """Wraps ``_MPCBase._run`` to keep, per solve, the parameter, the warm start it started from, the outcome, the
    wall time and (ipopt) the iterations."""

    def __init__(self):
        self.solves = []
        self._run = mpc_module._MPCBase._run
        recorder = self

        def recording(mpc, p):
            before = mpc.warm_start()
            out = recorder._run(mpc, p)
            iterations = mpc._ipopt.stats()["iter_count"] if mpc.solver == "ipopt" else None
            recorder.solves.append({"p": np.array(p, float), "before": before, "status": out[1],
                                    "success": out[2], "time_s": out[3], "after": mpc.warm_start(),
                                    "iterations": iterations})
            return out

        mpc_module._MPCBase._run = recording

    def close(self):
        mpc_module._MPCBase._run = self._run


def run_solver(cases, solver: str) -> dict:
    """Every case run in-process with ``solver``: a row of figures per run and every solve recorded."""
    rec = Recorder()
    rows = []
    try:
        for sc in cases:
            first = len(rec.solves)
            t0 = time.perf_counter()
            res = run(sc, variant=VARIANT, engine="in-process", mpc_solver=solver)
            wall = time.perf_counter() - t0
            tr, mp = res.summary["tracking"], res.summary["mpc"]
            rows.append({"case": sc.name, "satisfied": bool(res.satisfied), "mpc_calls": mp["calls"],
                         "mpc_failures": mp["failures"], "final_error_norm": tr["final_error_norm"],
                         "settling_time_0.05": tr["settling_time_0.05"], "settling_time_0.01": tr["settling_time_0.01"],
                         "wall_s": round(wall, 3), "solves": (first, len(rec.solves))})
    finally:
        rec.close()
    return {"rows": rows, "solves": rec.solves}


def _nlp_key(d) -> str:
    """What the corrected MPC's NLP is made of (the C solver is generated once per distinct key)."""
    mpc = {k: v for k, v in d.mpc.items() if k not in ("solver", "time_budget")}
    return json.dumps([mpc, d.lmi["P"], d.limits], sort_keys=True, default=float)


def _load(path):
    lib = ctypes.CDLL(str(path))
    lib.unicycle_mpc_new.restype = ctypes.c_void_p
    lib.unicycle_mpc_new.argtypes = [ctypes.c_int]
    lib.unicycle_mpc_free.argtypes = [ctypes.c_void_p]
    lib.unicycle_mpc_solve.argtypes = [ctypes.c_void_p, _DOUBLES, _DOUBLES, _DOUBLES, _DOUBLES]
    lib.unicycle_mpc_last_solve_time.restype = ctypes.c_double
    lib.unicycle_mpc_last_solve_time.argtypes = [ctypes.c_void_p]
    return lib


def replay_in_c(cases, rti: dict, folder: Path, replays: int) -> dict:
    """Every rti solve replayed ``replays`` times in the generated C from the same parameter and warm start: the
    verdict and solution of the first replay, its solve time and the least of the replays' (which leaves out a
    replay another process preempted)."""
    include, library = daqp_paths()
    libs, compile_s = {}, []
    times, least, agree, worst = [], [], 0, 0.0
    for sc, row in zip(cases, rti["rows"]):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            d = design(sc.replace(mpc={"solver": "rti"}), VARIANT)
        key = _nlp_key(d)
        if key not in libs:
            sub = folder / f"nlp{len(libs)}"
            sub.mkdir()
            t0 = time.perf_counter()
            sources = write_mpc_sources({VARIANT: d}, sub)
            libs[key] = _load(compile_shared(sources, sub / "libmpc.so", include_dirs=(sub, NATIVE_DIR, include),
                                             quick=sources[:1], link=[library]))
            compile_s.append(round(time.perf_counter() - t0, 1))
        lib = libs[key]
        m = lib.unicycle_mpc_new(C_INDEX)
        try:
            lo, hi = row["solves"]
            for s in rti["solves"][lo:hi]:
                each = []
                for _ in range(replays):
                    w, lx, lg = (np.array(s["before"][k], float) for k in ("x0", "lam_x", "lam_g"))
                    code = lib.unicycle_mpc_solve(m, s["p"], w, lx, lg)
                    each.append(lib.unicycle_mpc_last_solve_time(m))
                    if len(each) == 1:
                        first = (code, w, lx, lg)
                code, w, lx, lg = first
                times.append(each[0])
                least.append(min(each))
                agree += (code == 0) == s["success"]
                if code == 0 and s["success"]:
                    after = s["after"]
                    worst = max(worst, *(float(np.max(np.abs(a - np.asarray(after[k]))))
                                         for a, k in ((w, "x0"), (lx, "lam_x"), (lg, "lam_g"))))
        finally:
            lib.unicycle_mpc_free(m)
    return {"solve_time": _stats_ms(times), "least_of_replays_solve_time": _stats_ms(least), "replays": replays,
            "verdicts_agree": agree, "solves": len(times),
            "max_abs_difference": worst, "distinct_nlps": len(libs), "generate_and_compile_s": compile_s}


def _settling(values) -> dict:
    """How many runs never settled, and the median and max settling time of the others."""
    settled = [v for v in values if v is not None]
    return {"never": len(values) - len(settled), "median": statistics.median(settled) if settled else None,
            "max": max(settled, default=None)}


def summarise(result: dict) -> dict:
    """A solver's figures over every run and solve (module docstring)."""
    rows, solves = result["rows"], result["solves"]
    finals = [r["final_error_norm"] for r in rows]
    statuses = {}
    for s in solves:
        statuses[s["status"]] = statuses.get(s["status"], 0) + 1
    iterations = [s["iterations"] for s in solves if s["iterations"] is not None]
    settling = {thr: [r[f"settling_time_{thr}"] for r in rows] for thr in ("0.05", "0.01")}
    return {
        "solve_time": _stats_ms([s["time_s"] for s in solves]),
        "solves": len(solves), "failed_solves": sum(not s["success"] for s in solves), "statuses": statuses,
        "iterations_median_max": ([float(np.median(iterations)), max(iterations)] if iterations
                                  else f"{mpc_module.ITERATIONS} SQP iterations per solve"),
        "runs_with_failures": sum(r["mpc_failures"] > 0 for r in rows),
        "runs_satisfied": sum(r["satisfied"] for r in rows), "runs": len(rows),
        "final_error_norm_max": max(finals), "final_error_norm_median": float(np.median(finals)),
        **{f"settling_{thr}_s": _settling(values) for thr, values in settling.items()},
        "paper": {k: rows[0][k] for k in ("satisfied", "mpc_calls", "mpc_failures", "final_error_norm",
                                          "settling_time_0.05", "settling_time_0.01", "wall_s")},
    }


def printout(report: dict) -> None:
    """The figures side by side, one line per solver (the rest is in the JSON document)."""
    print(f"\n{'':<20} {'solves':>6} {'median ms':>10} {'p95 ms':>8} {'max ms':>8} {'failed':>6} {'safe':>6} "
          f"{'paper settling 0.05 / 0.01 s':>29}")
    for name, key in (("rti, Python", "rti"), ("ipopt, Python", "ipopt")):
        r = report[key]
        t = r["solve_time"]
        print(f"{name:<20} {r['solves']:>6} {t['median_ms']:>10} {t['p95_ms']:>8} {t['max_ms']:>8} "
              f"{r['failed_solves']:>6} {r['runs_satisfied']:>3}/{r['runs']:<2} "
              f"{r['paper']['settling_time_0.05']:>17} / {r['paper']['settling_time_0.01']}")
    c = report["rti_generated_c"]
    for name, key in (("rti, generated C", "solve_time"), (f"  least of {c['replays']}", "least_of_replays_solve_time")):
        t = c[key]
        print(f"{name:<20} {c['solves']:>6} {t['median_ms']:>10} {t['p95_ms']:>8} {t['max_ms']:>8}")
    print(f"generated C: verdicts equal {c['verdicts_agree']}/{c['solves']}, largest difference "
          f"{c['max_abs_difference']:g}\n")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cases", type=int, default=20, help="random cases besides the paper run (default 20)")
    ap.add_argument("--replays", type=int, default=3, help="replays of each solve in the generated C (default 3)")
    ap.add_argument("--json", help="also write the report (with every run's row) to this file")
    args = ap.parse_args(argv)
    before = machine()
    paper = Scenario.preset("paper")
    cases = [paper] + [random_case(paper, seed) for seed in range(args.cases)]
    report = {"command": "python benchmarks/bench_mpc_solvers.py " + " ".join(sys.argv[1:] if argv is None else argv),
              "variant": VARIANT, "cases": len(cases)}
    runs = {}
    for solver in ("rti", "ipopt"):
        runs[solver] = run_solver(cases, solver)
        report[solver] = summarise(runs[solver])
    with tempfile.TemporaryDirectory() as tmp:
        report["rti_generated_c"] = replay_in_c(cases, runs["rti"], Path(tmp), max(1, args.replays))
    report["rows"] = {s: [{k: v for k, v in row.items() if k != "solves"} for row in r["rows"]]
                      for s, r in runs.items()}
    printout(report)
    publish(report, before, args.json)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

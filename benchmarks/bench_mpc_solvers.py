"""Benchmark of the MPC's two NLP solvers, ipopt and sqp (casadi sqpmethod + qrqp), and of the sqp solver as
casadi-generated C, on the 40 s paper scenario and seeded random cases (``tests/cases.py``), corrected variant,
in-process engine.

    python benchmarks/bench_mpc_solvers.py [--cases 20] [--json out.json]

Per solver: MPC solve time median / p95 / max over every solve of every run (failed ones included), the failed
solves and the solver's statuses, its iterations (median, max), for sqp the share of the solve time spent in the QPs
(``stats()["t_wall_QP"]``), the runs whose constraints held, and the tracking figures of each run (final error norm, settling times
below 0.05 and 0.01).  Then every sqp solve is replayed in the generated C (``fmu_src.native.mpc_codegen``,
compiled with ``compile_shared``), from the same parameter and warm start, through ``mpc.h``: its solve time
(``unicycle_mpc_last_solve_time``), whether its verdict is the Python one, and the largest difference of the
solutions.  The report names the CPU and the load average before and after: times depend on what else runs.
"""

from __future__ import annotations

import argparse
import ctypes
import json
import sys
import tempfile
import time
import warnings
from pathlib import Path

import numpy as np

from machine import machine  # benchmarks/machine.py, beside this script

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))
from cases import random_case  # tests/cases.py: the seeded random cases the tests use

from fmu_src import mpc as mpc_module
from fmu_src.design import design
from fmu_src.native.compiler import compile_shared
from fmu_src.native.mpc_codegen import NATIVE_DIR, write_mpc_sources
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
    """Wraps ``_MPCBase._run`` to keep, per solve, the parameter, the warm start it started from, the outcome and
    the wall time."""

    def __init__(self):
        self.solves = []
        self._run = mpc_module._MPCBase._run
        recorder = self

        def recording(mpc, p, lbg=None, ubg=None):
            before = mpc.warm_start()
            out = recorder._run(mpc, p, lbg, ubg)
            stats = mpc.solver_function.stats()
            recorder.solves.append({"p": np.array(p, float), "before": before, "status": out[1],
                                    "success": out[2], "time_s": out[3], "after": mpc.warm_start(),
                                    "iterations": stats["iter_count"], "qp_time_s": stats.get("t_wall_QP")})
            return out

        mpc_module._MPCBase._run = recording

    def close(self):
        mpc_module._MPCBase._run = self._run


def run_solver(cases, solver: str) -> dict:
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


def replay_in_c(cases, sqp: dict, folder: Path) -> dict:
    """Every sqp solve replayed in the generated C from the same parameter and warm start."""
    libs, compile_s = {}, []
    times, agree, worst = [], 0, 0.0
    for sc, row in zip(cases, sqp["rows"]):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            d = design(sc.replace(mpc={"solver": "sqp"}), VARIANT)
        key = _nlp_key(d)
        if key not in libs:
            sub = folder / f"nlp{len(libs)}"
            sub.mkdir()
            t0 = time.perf_counter()
            sources = write_mpc_sources({VARIANT: d}, sub)
            libs[key] = _load(compile_shared(sources, sub / "libmpc.so", include_dirs=(sub, NATIVE_DIR),
                                             quick=sources[:1]))
            compile_s.append(round(time.perf_counter() - t0, 1))
        lib = libs[key]
        m = lib.unicycle_mpc_new(C_INDEX)
        try:
            lo, hi = row["solves"]
            for s in sqp["solves"][lo:hi]:
                w, lx, lg = (np.array(s["before"][k], float) for k in ("x0", "lam_x", "lam_g"))
                code = lib.unicycle_mpc_solve(m, s["p"], w, lx, lg)
                times.append(lib.unicycle_mpc_last_solve_time(m))
                agree += (code == 0) == s["success"]
                if code == 0 and s["success"]:
                    after = s["after"]
                    worst = max(worst, *(float(np.max(np.abs(a - np.asarray(after[k]))))
                                         for a, k in ((w, "x0"), (lx, "lam_x"), (lg, "lam_g"))))
        finally:
            lib.unicycle_mpc_free(m)
    return {"solve_time": _stats_ms(times), "verdicts_agree": agree, "solves": len(times),
            "max_abs_difference": worst, "distinct_nlps": len(libs), "generate_and_compile_s": compile_s}


def summarise(result: dict) -> dict:
    rows, solves = result["rows"], result["solves"]
    finals = [r["final_error_norm"] for r in rows]
    statuses = {}
    for s in solves:
        statuses[s["status"]] = statuses.get(s["status"], 0) + 1
    qp = [s["qp_time_s"] for s in solves if s["qp_time_s"] is not None]
    return {
        "solve_time": _stats_ms([s["time_s"] for s in solves]),
        "solves": len(solves), "failed_solves": sum(not s["success"] for s in solves), "statuses": statuses,
        "iterations_median_max": [float(np.median([s["iterations"] for s in solves])),
                                  max(s["iterations"] for s in solves)],
        "qp_share_of_solve_time": round(sum(qp) / sum(s["time_s"] for s in solves), 3) if qp else None,
        "runs_with_failures": sum(r["mpc_failures"] > 0 for r in rows),
        "runs_satisfied": sum(r["satisfied"] for r in rows), "runs": len(rows),
        "final_error_norm_max": max(finals), "final_error_norm_median": float(np.median(finals)),
        "settling_0.01_never": sum(r["settling_time_0.01"] is None for r in rows),
        "settling_0.01_max_s": max((r["settling_time_0.01"] for r in rows if r["settling_time_0.01"] is not None),
                                   default=None),
        "paper": {k: rows[0][k] for k in ("satisfied", "mpc_calls", "mpc_failures", "final_error_norm",
                                          "settling_time_0.05", "settling_time_0.01", "wall_s")},
    }


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cases", type=int, default=20, help="random cases besides the paper run (default 20)")
    ap.add_argument("--json", help="also write the report (with every run's row) to this file")
    args = ap.parse_args(argv)
    paper = Scenario.preset("paper")
    cases = [paper] + [random_case(paper, seed) for seed in range(args.cases)]
    report = {"command": "python benchmarks/bench_mpc_solvers.py " + " ".join(argv or sys.argv[1:]),
              "machine_before": machine(), "variant": VARIANT, "cases": len(cases)}
    runs = {}
    for solver in ("ipopt", "sqp"):
        runs[solver] = run_solver(cases, solver)
        report[solver] = summarise(runs[solver])
        print(f"{solver}: {json.dumps(report[solver])}", flush=True)
    with tempfile.TemporaryDirectory() as tmp:
        report["sqp_generated_c"] = replay_in_c(cases, runs["sqp"], Path(tmp))
    print(f"sqp, generated C: {json.dumps(report['sqp_generated_c'])}")
    report["machine_after"] = machine()
    report["rows"] = {s: r["rows"] for s, r in runs.items()}
    if args.json:
        Path(args.json).write_text(json.dumps(report, indent=2) + "\n")
    print(f"machine before: {report['machine_before']}\nmachine after: {report['machine_after']}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""Benchmark of the native FMUs (issues 7 and 15): the 40 s paper run (corrected) side by side through the native
FMUs in fmpy and in the C loop master, the pythonfmu FMUs in fmpy and the in-process Python loop, and the per-step
cost of the native controller in feedback and MPC mode, against the targets of issue 15.

    python benchmarks/bench_native.py [--repeat 3] [--solver rti|ipopt] [--work DIR] [--json out.json]

Everything runs on the paper scenario with its default MPC solver, rti (the real-time iteration, which the native
controller runs as casadi-generated C); ``--solver ipopt`` runs the two Python paths (in-process, pythonfmu FMUs)
with IPOPT instead, as a reference.  The FMUs are built first, not timed (into ``--work`` if given, where they are
kept and rebuilt only when stale).  Each round runs the four configurations in turn, ``--repeat`` rounds; wall
times are the simulation loop (``wall_time_s`` of summary.json for the Python master and the in-process loop, the
master's own ``WALL_S`` for the C master: the loop of 40,001 controller steps with every result column read, CSV
writing and process start excluded, given too as ``process_s``), minimum / median / max over the rounds, and
ratios are taken round by round.  The C master also reports its slowest controller fmi2DoStep (``WORST_STEP_S``,
timed alone) and when it began.

Per-step cost: ``benchmarks/native_step.c`` (compiled here with ``cc``) replays the poses and references of the C
master's last closed loop into the extracted native controller (the same steps and MPC solves as in that loop) and
times each ``fmi2DoStep`` (and set + step + get) with CLOCK_MONOTONIC, in C: feedback-mode steps, MPC-mode steps
that hold the command, and MPC instants (a solve), with the slowest MPC instants beside the Python rti solve of the
same instant.  The generated MPC's solve times are the controller's own ``mpc_solve_time`` outputs (the C's
clock_gettime around the solve) of the native runs, in fmpy and in the C master.

Targets (issue 15): the C master >= 250 x real time (40 s in < 0.16 s); the native FMUs in fmpy >= 2 x faster than
the in-process loop; the worst controller doStep in the C master < 1 ms (the communication step); generated MPC
solve p95 <= 0.2 ms and max <= 1 ms (h / 50).  The report names the machine (benchmarks/machine.py: CPU, cores,
load average before and after): absolute times depend on it and on what else runs.
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
import warnings
import zipfile
from pathlib import Path

import numpy as np
from machine import machine, publish  # benchmarks/machine.py, beside this script

from fmu_src.scenario import Scenario
from orchestrator.api import run
from orchestrator.check.hosts import compile_command, compiler
from orchestrator.cosim import packaging
from orchestrator.results import POSE, REFERENCE, read_csv
from orchestrator.summary import mpc_solve_times

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
sys.path.insert(0, str(ROOT / "tests"))
from c_loop import fifo_wrapper, loop_figures, run_loop  # the C master as the tests run it

VARIANT = "corrected"
TARGETS = {"c_master_real_time_factor_min": 250.0, "native_fmpy_speedup_over_in_process_min": 2.0,
           "worst_controller_do_step_s_max": 1e-3, "mpc_p95_s_max": 0.2e-3, "mpc_max_s_max": 1e-3}
CONFIGS = ("in_process", "python_fmpy", "native_fmpy", "native_c_master")


def _cc(source: Path, exe: Path) -> Path:
    """Compile a C host of the tests or benchmarks with the hosts' helper (``orchestrator.check.hosts``), -Wall
    -Wextra; its warnings are an error here too."""
    cc = compiler()
    if cc is None:
        raise SystemExit(f"no C compiler: {os.environ.get('CC') or 'cc'!r} not found (set CC)")
    proc = subprocess.run(compile_command(cc, source, exe), capture_output=True, text=True)
    if proc.returncode != 0 or proc.stderr:
        raise SystemExit(f"compiling {source} failed or warned:\n{proc.stderr}")
    return exe


def extract(fmu_dir: Path, into: Path) -> dict[str, Path]:
    """The FMUs of ``fmu_dir`` (the container FMU left out) extracted into ``into``: {model name: folder}."""
    dirs = {}
    for fmu in sorted(fmu_dir.glob("*.fmu")):
        if fmu.stem == "UnicycleLoop":
            continue
        target = into / fmu.stem
        with zipfile.ZipFile(fmu) as zf:
            zf.extractall(target)
        dirs[fmu.stem] = target
    return dirs


def _spread(values) -> dict:
    values = list(values)
    return {"min": min(values), "median": statistics.median(values), "max": max(values)}


def _c_master(exe: Path, dirs: dict[str, Path], steps: int, dt: float, csv: Path,
              wrapper: tuple[str, ...] = ()) -> tuple[dict, float]:
    """(the master's figures: WALL_S, WORST_STEP_S, WORST_STEP_AT; whole process wall time); ``wrapper`` runs it
    (e.g. under SCHED_FIFO)."""
    t0 = time.perf_counter()
    proc = run_loop(exe, dirs, steps, dt, csv, wrapper=wrapper)
    process = time.perf_counter() - t0
    if proc.returncode != 0:
        raise SystemExit(f"the C master failed: {proc.stderr[-2000:]}")
    return loop_figures(proc.stdout), process


def rounds(sc_python, sc_native, dirs, c_exe, dirs_native, repeat: int, work: Path) -> tuple[dict, list, dict, list]:
    """Each round runs the four configurations in turn, then the C master again under SCHED_FIFO when this user may
    (``c_loop.fifo_wrapper``: not preempted by ordinary processes); returns {config: [wall_s]}, the C process times,
    the C master's worst controller steps ({"normal": [(s, t)], "fifo": [...]}) and the native runs' MPC solve times
    (fmpy and C master)."""
    walls = {name: [] for name in CONFIGS}
    process, solves = [], []
    fifo = fifo_wrapper()
    worst = {"normal": [], **({"fifo": []} if fifo else {})}
    steps = round(sc_native.stop_time / sc_native.step_size)
    for _ in range(repeat):
        walls["in_process"].append(run(sc_python, VARIANT, engine="in-process").summary["wall_time_s"])
        walls["python_fmpy"].append(run(sc_python, VARIANT, kind="python", fmu_dir=dirs["python"])
                                    .summary["wall_time_s"])
        native = run(sc_native, VARIANT, kind="native", fmu_dir=dirs["native"])
        walls["native_fmpy"].append(native.summary["wall_time_s"])
        solves += mpc_solve_times(native.signals).tolist()
        figures, proc = _c_master(c_exe, dirs_native, steps, sc_native.step_size, work / "loop.csv")
        walls["native_c_master"].append(figures["WALL_S"])
        worst["normal"].append((figures["WORST_STEP_S"], figures["WORST_STEP_AT"]))
        solves += mpc_solve_times(read_csv(work / "loop.csv")).tolist()
        process.append(proc)
        if fifo:
            figures, _ = _c_master(c_exe, dirs_native, steps, sc_native.step_size, work / "loop-fifo.csv", fifo)
            worst["fifo"].append((figures["WORST_STEP_S"], figures["WORST_STEP_AT"]))
    return walls, process, worst, solves


def per_step(step_exe: Path, controller_dir: Path, loop_csv: Path, sc: Scenario) -> dict:
    """Per-step cost of the native controller in C, replaying the poses and references of the C master's closed
    loop (``loop_csv``: the same steps and MPC solves as in that loop); with the slowest MPC instants beside the
    Python rti solve at the same instant of the in-process run (the profile of a missed MPC target)."""
    from fmpy import read_model_description

    signals = read_csv(loop_csv)
    python = run(sc, VARIANT, engine="in-process").signals
    vr = {v.name: v.valueReference for v in read_model_description(str(controller_dir)).modelVariables}
    names = (*POSE, *REFERENCE)
    with tempfile.NamedTemporaryFile("w", suffix=".txt", delete=False) as fh:
        for row in zip(*(signals[n].tolist() for n in names)):
            fh.write(" ".join(repr(float(x)) for x in row) + "\n")
        inputs = fh.name
    try:
        proc = subprocess.run([str(step_exe), str(controller_dir), inputs, "--in", ",".join(str(vr[n]) for n in names),
                               "--mode", str(vr["mode"]), "--calls", str(vr["mpc_calls"]),
                               "--dt", repr(sc.step_size)], capture_output=True, text=True, timeout=600)
    finally:
        os.unlink(inputs)
    if proc.returncode != 0:
        raise SystemExit(f"native_step failed: {proc.stderr[-2000:]}")
    rows = np.array([[int(x) for x in line.split()] for line in proc.stdout.splitlines() if line != "DONE"])
    mode, solved, step_ns, call_ns = rows.T

    def stats(mask) -> dict:
        us = step_ns[mask] / 1e3
        full = call_ns[mask] / 1e3
        return {"steps": int(mask.sum()), "do_step_us": {"median": float(np.median(us)),
                                                           "p95": float(np.percentile(us, 95)), "max": float(us.max())},
                "set_step_get_us_median": float(np.median(full))}

    instants = np.nonzero(solved == 1)[0]
    slowest = sorted(instants, key=lambda k: -step_ns[k])[:6]
    # an MPC instant whose solve fails switches to feedback at that very step: it counts as an MPC instant
    return {"feedback": stats((mode == 0) & (solved == 0)), "mpc_held_command": stats((mode == 1) & (solved == 0)),
            "mpc_instant": stats(solved == 1),
            "totals_s": {"mpc_instants": float(step_ns[instants].sum() / 1e9),
                         "other_steps": float(step_ns[solved == 0].sum() / 1e9)},
            "slowest_mpc_instants": [{"t_s": float(signals["time"][k]), "native_ms": float(step_ns[k] / 1e6),
                                      "python_rti_ms": float(python["mpc_solve_time"][k] * 1e3)}
                                     for k in slowest],
            "mpc_instants_after_1_s_us": {"median": float(np.median(step_ns[instants[signals["time"][instants] >= 1.0]]
                                                                  / 1e3)),
                                          "max": float(step_ns[instants[signals["time"][instants] >= 1.0]].max()
                                                       / 1e3)}}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3, help="rounds (default 3)")
    ap.add_argument("--solver", choices=("rti", "ipopt"), default="rti",
                    help="MPC solver of the in-process loop and the pythonfmu FMUs (default rti, the native one)")
    ap.add_argument("--work", help="keep the FMUs here (rebuilt only when stale; default: a temporary folder)")
    ap.add_argument("--json", help="also write the report to this file")
    args = ap.parse_args()
    if args.repeat < 1:
        ap.error("--repeat must be >= 1")
    warnings.simplefilter("ignore")
    before = machine()
    paper = Scenario.preset("paper")
    sc_native = paper  # its default MPC solver, rti, is the native controller's
    sc_python = paper.replace(mpc={"solver": args.solver})
    with tempfile.TemporaryDirectory(prefix="bench-native-") as tmp:
        work = Path(args.work) if args.work else Path(tmp)
        work.mkdir(parents=True, exist_ok=True)
        dirs = {"python": work / "fmus-python", "native": work / "fmus-native"}
        t0 = time.perf_counter()
        packaging("python").ensure_built(sc_python, VARIANT, dirs["python"])
        t1 = time.perf_counter()
        packaging("native").ensure_built(sc_native, VARIANT, dirs["native"])
        t2 = time.perf_counter()
        scratch = Path(tmp) / "extracted"
        dirs_native = extract(dirs["native"], scratch)
        c_exe = _cc(ROOT / "tests" / "host" / "fmi2_loop.c", Path(tmp) / "fmi2_loop")
        step_exe = _cc(HERE / "native_step.c", Path(tmp) / "native_step")
        walls, process, worst, solves = rounds(sc_python, sc_native, dirs, c_exe, dirs_native, args.repeat,
                                               Path(tmp))
        steps = per_step(step_exe, dirs_native["UnicycleController"], Path(tmp) / "loop.csv", sc_native)
    stop = sc_native.stop_time
    n_rounds = range(args.repeat)
    report = {
        "scenario": paper.name, "variant": VARIANT, "stop_time_s": stop, "step_s": sc_native.step_size,
        "python_solver": args.solver, "native_solver": f"{sc_native.mpc_solver} (casadi-generated C)",
        "repeat": args.repeat,
        "build_s": {"python": t1 - t0, "native": t2 - t1},
        "wall_s": {name: _spread(walls[name]) for name in CONFIGS},
        "c_master_process_s": _spread(process),
        "real_time_factor": {name: _spread(stop / w for w in walls[name]) for name in CONFIGS},
        "ratios": {
            "in_process_to_native_fmpy": _spread(walls["in_process"][i] / walls["native_fmpy"][i] for i in n_rounds),
            "python_fmpy_to_native_fmpy": _spread(walls["python_fmpy"][i] / walls["native_fmpy"][i]
                                                  for i in n_rounds),
            "native_fmpy_to_c_master": _spread(walls["native_fmpy"][i] / walls["native_c_master"][i]
                                               for i in n_rounds),
        },
        "c_master_worst_controller_do_step": {
            name: {"per_round_s_and_t": runs, "max_s": max(w for w, _ in runs)} for name, runs in worst.items()},
        "native_controller_step": steps,
        # where the C master's loop time goes (the controller's share measured by native_step replaying the loop)
        "c_master_breakdown_s": {
            "loop_median": statistics.median(walls["native_c_master"]),
            "controller_mpc_instants": steps["totals_s"]["mpc_instants"],
            "controller_other_steps": steps["totals_s"]["other_steps"],
            "plant_reference_and_fmi_calls": statistics.median(walls["native_c_master"])
            - steps["totals_s"]["mpc_instants"] - steps["totals_s"]["other_steps"],
        },
        "generated_mpc_solve_s": {"solves": len(solves), "median": float(np.median(solves)),
                                  "p95": float(np.percentile(solves, 95)), "max": float(max(solves))},
    }
    rtf_c = report["real_time_factor"]["native_c_master"]["median"]
    speedup = report["ratios"]["in_process_to_native_fmpy"]["median"]
    mpc = report["generated_mpc_solve_s"]
    report["targets"] = {
        **TARGETS,
        "c_master_met": rtf_c >= TARGETS["c_master_real_time_factor_min"],
        "native_fmpy_met": speedup >= TARGETS["native_fmpy_speedup_over_in_process_min"],
        "worst_controller_do_step_met": (report["c_master_worst_controller_do_step"]["normal"]["max_s"]
                                         < TARGETS["worst_controller_do_step_s_max"]),
        "mpc_p95_met": mpc["p95"] <= TARGETS["mpc_p95_s_max"],
        "mpc_max_met": mpc["max"] <= TARGETS["mpc_max_s_max"],
    }
    publish(report, before, args.json)


if __name__ == "__main__":
    main()

"""Benchmark of the default 1,000-case campaign (issue 15): the real-time iteration (rti, the default) against the
IPOPT reference on the same cases, and the worst controller doStep of the native FMUs in C over the campaign.

    python benchmarks/bench_campaign.py [--cases N] [--workers 2] [--wcet-cases N] [--check-cases 3]
                                        [--repeat 3] [--work DIR] [--json out.json]

(a) Closed loop.  The default campaign (``orchestrator/campaigns/default.toml``, corrected, in-process, its first
``--cases``) runs twice through ``orchestrator.sweep.sweep`` on ``--workers`` local workers: as shipped (every
case's MPC solver is the default rti) and with its base scenario's ``[mpc] solver = "ipopt"`` (the same cases: a
case is drawn from (seed, index) alone).  Side by side: cases whose constraints held (% safe), settling times below
0.05 and 0.01 (median / p99 / max over the cases that settled, and how many did not), MPC calls and failures, the
clipped steps (``saturated_v``, ``saturated_omega``: the command at a limit of V, W), the predictor's inclusion rate
and the MPC solve times (largest over the campaign).  Each figure says whether rti is better, equal or worse than
ipopt, and for worse whether within 5 % (issue 15: no worse beyond 5 %).

(b) Worst-case execution time seen.  The native FMUs are built once for the paper scenario
(``fmu_src.native.package.build_native``, corrected) and the C loop master (``tests/host/fmi2_loop.c``) runs each of
the first ``--wcet-cases`` cases with that case's start pose, perturbations and reference set as FMU parameters
(``--set``, the values ``fmu_src.fmi.package.start_values`` gives a case).  A case that differs from the paper
scenario in anything else, or whose reference the native reference FMU does not compute (a table), cannot be set
so: it is skipped and counted.  Each case runs twice, with the normal scheduler and under SCHED_FIFO
(``chrt --fifo 50``, when this user may: not preempted by ordinary processes), recording only the MPC's counters
and solve time (``MPC_COLUMNS``).  Reported for each: the worst controller fmi2DoStep over all cases (the master's
``WORST_STEP_S``, against the 1 ms communication step), the MPC solve times (``mpc_solve_time`` at MPC instants:
the generated C's clock around the solve) median / p95 / max over all cases, and the loop's wall time per case.
The native controller carries the paper scenario's design, whereas each case of (a) runs its own (a design depends
on the reference's bounds and the start pose): the C runs are the campaign's cases under the paper design.
Sanity check on the first ``--check-cases``: the C run's settling times (to the ms step), MPC calls and failures are
those of the in-process rti run of the same case under the same design (``orchestrator.inprocess``), printed
beside the campaign's own row of the case (its own design).  Profile of the worst steps: the 5 slowest cases of
each pass run ``--repeat`` times again, with the normal scheduler and under SCHED_FIFO: a worst step that does not
recur at its instant, or shrinks under SCHED_FIFO, was the machine (another process, or the host of this virtual
machine, taking the CPU), not the controller's work.

With ``--work DIR`` the two campaign folders are kept in DIR (``rti/``, ``ipopt/``): a later run reads a finished
campaign back (and resumes an unfinished one) instead of running it again, e.g. to repeat (b) alone.

Prints a readable report and the JSON document (``benchmarks/machine.publish``: CPU, cores, load average before
and after); ``--json`` writes it too.  Times depend on the machine and on what else runs on it.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
import warnings
from pathlib import Path

import numpy as np

from bench_native import extract  # benchmarks/bench_native.py, beside this script
from machine import machine, publish  # benchmarks/machine.py, beside this script

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))
from c_loop import compile_loop, fifo_wrapper, loop_figures, run_loop  # the C loop master as the tests run it

from fmu_src.design import design as make_design
from fmu_src.fmi.package import start_values
from fmu_src.native.package import REFERENCE_KINDS, build_native
from fmu_src.scenario import Scenario
from orchestrator import inprocess, sweep_report
from orchestrator.campaign import Campaign, load
from orchestrator.results import read_csv
from orchestrator.summary import mpc_solve_times, summarise
from orchestrator.sweep import finished_or_swept

VARIANT = "corrected"
#: a case's fields that ``--set`` gives the native FMUs; the rest of its scenario must be the paper scenario's
SETTABLE = {("initial", "pose"), ("perturbations", "d1"), ("perturbations", "d2"), ("reference",)}
#: the columns the timing runs of (b) record: the MPC's counters and solve time (writing and reading every result
#: column, 24 MB a case, would take seconds a case; the sanity check's runs record them all)
MPC_COLUMNS = ("mpc_calls", "mpc_failures", "mpc_solve_time")
#: the tolerance of issue 15: rti no worse than ipopt beyond 5 %
TOLERANCE = 0.05


def _spread(values) -> dict:
    """n, median, p95, p99 and max of ``values`` (None for an empty list)."""
    v = np.asarray([x for x in values if x is not None], float)
    if not v.size:
        return {"n": 0, "median": None, "p95": None, "p99": None, "max": None}
    return {"n": int(v.size), "median": float(np.median(v)), "p95": float(np.percentile(v, 95)),
            "p99": float(np.percentile(v, 99)), "max": float(v.max())}


# ----------------------------------------------------------------------------------------------- (a) closed loop
def ipopt_campaign(campaign: Campaign) -> Campaign:
    """The same campaign (same seed, distributions and cases) whose base scenario solves the MPC with IPOPT."""
    data = campaign.to_dict()
    data["name"] = f"{campaign.name}-ipopt"
    data["scenario"] = campaign.base.replace(mpc={"solver": "ipopt"}).to_dict()
    return Campaign.from_dict(data)


def run_campaign(campaign: Campaign, workers: int, folder: Path) -> tuple[list[dict], dict]:
    """The campaign's rows and its figures (``campaign_figures``), swept into ``folder``.  A folder that already
    holds the whole campaign (``--work``) is read back, with the wall times of the run that made it; one that holds
    part of it is resumed (``orchestrator.sweep.finished_or_swept``, which checks it is the same campaign)."""
    document, rows, read_back = finished_or_swept(campaign, folder, workers)
    run = document["run"]
    figures = campaign_figures(campaign, rows)
    figures.update({"wall_s": round(run["wall_time_s"], 1), "cases_wall_s": round(run["cases_wall_s"], 1),
                    "read_back": read_back})
    return rows, figures


def campaign_figures(campaign: Campaign, rows: list[dict]) -> dict:
    """The figures compared in (a): counts and rates from ``orchestrator.sweep_report.statistics``, settling,
    clipping, inclusion and MPC figures over the cases that ran."""
    stats = sweep_report.statistics(campaign, rows)
    ran = [r for r in rows if r["outcome"] != "error"]
    n = len(ran)
    settling = {}
    for thr in ("0.05", "0.01"):
        values = [r[f"tracking.settling_time_{thr}"] for r in ran]
        settling[thr] = {**_spread(values), "not_settled": sum(v is None for v in values)}
    clipped = {}
    for k in ("v", "omega"):
        fractions = [r[f"actuation.saturated_fraction_{k}"] for r in ran]
        clipped[k] = {"steps": int(round(sum(f * r["samples"] for f, r in zip(fractions, ran)))),
                      "cases_with_clipping": sum(f > 0 for f in fractions),
                      "mean_fraction": float(np.mean(fractions)) if n else None,
                      "max_fraction": max(fractions, default=None)}
    inclusion = [r["predictor.inclusion_rate"] for r in ran]
    return {
        "counts": stats["counts"], "cases": n,
        "safe_percent": 100.0 * stats["rates"]["constraints_held"]["k"] / n if n else None,
        "safe": stats["rates"]["constraints_held"],
        "ok": stats["rates"]["ok"],
        "criteria": {k: v for k, v in stats["rates"].items() if k.startswith("settled_")},
        "settling_s": settling,
        "mpc": {**stats["mpc"], "solve_time_max_s": max((r["mpc.solve_time_max_s"] for r in ran
                                                         if r["mpc.solve_time_max_s"] is not None), default=None),
                "case_median_solve_time_s": _spread(r["mpc.solve_time_median_s"] for r in ran)},
        "clipped": clipped,
        "inclusion": {"mean": float(np.mean(inclusion)) if n else None, "min": min(inclusion, default=None)},
    }


def _verdict(rti, ipopt, lower_is_better: bool) -> str:
    """better / equal / worse (within 5 % or beyond) of rti against ipopt on one figure."""
    if rti is None or ipopt is None:
        return "n/a"
    if rti == ipopt:
        return "equal"
    better = rti < ipopt if lower_is_better else rti > ipopt
    if better:
        return "better"
    if ipopt == 0:
        return "worse (ipopt 0)"
    excess = abs(rti - ipopt) / abs(ipopt)
    return f"worse by {100 * excess:.2f} % ({'within' if excess <= TOLERANCE else 'BEYOND'} 5 %)"


def compare(rti: dict, ipopt: dict, rti_rows: list[dict], ipopt_rows: list[dict]) -> list[dict]:
    """One line per figure: rti, ipopt and the verdict; then case by case, how many settle later, and how many
    earlier, with rti than with ipopt by more than 5 % (and at least one step)."""
    lines = []

    def add(name, a, b, lower=True):
        lines.append({"figure": name, "rti": a, "ipopt": b, "verdict": _verdict(a, b, lower)})

    add("safe %", rti["safe_percent"], ipopt["safe_percent"], lower=False)
    add("ok %", 100 * rti["ok"]["rate"], 100 * ipopt["ok"]["rate"], lower=False)
    for name, rate in rti["criteria"].items():
        add(f"{name} %", 100 * rate["rate"], 100 * ipopt["criteria"][name]["rate"], lower=False)
    for thr in ("0.05", "0.01"):
        for q in ("median", "p99", "max"):
            add(f"settling {thr} {q} [s]", rti["settling_s"][thr][q], ipopt["settling_s"][thr][q])
        add(f"not settled below {thr}", rti["settling_s"][thr]["not_settled"], ipopt["settling_s"][thr]["not_settled"])
    add("MPC failures", rti["mpc"]["failures"], ipopt["mpc"]["failures"])
    add("cases with MPC failures", rti["mpc"]["cases_with_failures"], ipopt["mpc"]["cases_with_failures"])
    for k in ("v", "omega"):
        add(f"clipped steps {k}", rti["clipped"][k]["steps"], ipopt["clipped"][k]["steps"])
        add(f"cases with {k} clipped", rti["clipped"][k]["cases_with_clipping"],
            ipopt["clipped"][k]["cases_with_clipping"])
    add("inclusion mean", rti["inclusion"]["mean"], ipopt["inclusion"]["mean"], lower=False)
    add("inclusion min", rti["inclusion"]["min"], ipopt["inclusion"]["min"], lower=False)
    add("largest MPC solve [s]", rti["mpc"]["solve_time_max_s"], ipopt["mpc"]["solve_time_max_s"])
    add("median of the cases' median solve [s]", rti["mpc"]["case_median_solve_time_s"]["median"],
        ipopt["mpc"]["case_median_solve_time_s"]["median"])
    by_case = {r["case"]: r for r in ipopt_rows}
    for thr in ("0.05", "0.01"):
        key = f"tracking.settling_time_{thr}"
        later = earlier = 0
        for r in rti_rows:
            a, b = r.get(key), by_case[r["case"]].get(key)
            if a is not None and b is not None and abs(a - b) > 1e-3 / 2:
                later += a > b * (1 + TOLERANCE)
                earlier += b > a * (1 + TOLERANCE)
        for word, count in (("later", later), ("earlier", earlier)):
            lines.append({"figure": f"cases settling below {thr} {word} with rti beyond 5 %", "rti": count,
                          "ipopt": None, "verdict": f"{count} of {len(rti_rows)}"})
    return lines


# ----------------------------------------------------------------------------------------------- (b) WCET in C
def settable(case: dict, paper: dict, reference_kinds=REFERENCE_KINDS) -> str | None:
    """None when ``--set`` can give the native FMUs (built for ``paper``) the case ``case`` (scenario dicts), else
    why not."""
    if case["reference"]["kind"] not in reference_kinds:
        return (f"reference kind {case['reference']['kind']!r}: the native reference computes "
                f"{', '.join(reference_kinds)}")
    rest = json.loads(json.dumps(case))
    for path in SETTABLE:
        target, source = rest, paper
        for key in path[:-1]:
            target, source = target[key], source[key]
        target[path[-1]] = source[path[-1]]
    rest["name"], rest["description"] = paper["name"], paper["description"]
    differ = sorted(k for k in rest if rest[k] != paper.get(k))
    return f"differs from the paper scenario in {', '.join(differ)}" if differ else None


def c_case(exe: Path, dirs: dict, sc: Scenario, csv: Path, wrapper: tuple[str, ...] = (),
           columns=MPC_COLUMNS) -> tuple[dict, np.ndarray]:
    """One case in the C loop master (run by ``wrapper``, e.g. under SCHED_FIFO) recording ``columns`` (None: every
    result column): (its figures, the signals)."""
    steps = round(sc.stop_time / sc.step_size)
    proc = run_loop(exe, dirs, steps, sc.step_size, csv, start_values(sc, VARIANT), wrapper, columns)
    if proc.returncode != 0:
        raise SystemExit(f"the C loop master failed on {sc.name}: {proc.stderr[-2000:]}")
    return loop_figures(proc.stdout), read_csv(csv)


def _brief(summary: dict) -> dict:
    tr, mp = summary["tracking"], summary["mpc"]
    return {"safe": summary["constraints"]["satisfied"], "settling_0.05": tr["settling_time_0.05"],
            "settling_0.01": tr["settling_time_0.01"], "mpc_calls": mp["calls"], "mpc_failures": mp["failures"]}


def reruns(exe: Path, dirs: dict, campaign: Campaign, slowest: list[dict], repeat: int, folder: Path) -> list[dict]:
    """The profile of the worst doSteps: each of the ``slowest`` cases (rows of ``wcet``) run ``repeat`` times
    again, with the normal scheduler and under SCHED_FIFO (``chrt --fifo 50``, when this user may), with the worst
    doStep, when it began and the case's largest MPC solve each time.  A worst step that moves from run to run, or shrinks under the
    real-time scheduler, was the machine (another process preempting the master), not the controller's work."""
    fifo = fifo_wrapper()
    policies = {"normal": (), **({"fifo": fifo} if fifo else {})}
    out = []
    for row in slowest:
        sc = Scenario.from_dict(campaign.scenario_dict(row["case"]))
        runs = {}
        for name, wrapper in policies.items():
            runs[name] = []
            for _ in range(repeat):
                figures, signals = c_case(exe, dirs, sc, folder / "loop.csv", wrapper)
                runs[name].append({"worst_step_s": figures["WORST_STEP_S"], "at_s": figures["WORST_STEP_AT"],
                                   "largest_mpc_solve_s": float(mpc_solve_times(signals).max(initial=0.0))})
        first = {"normal": {"worst_step_s": row["worst_step_s"], "at_s": row["worst_step_at"]}}
        if "fifo_worst_step_s" in row:
            first["fifo"] = {"worst_step_s": row["fifo_worst_step_s"], "at_s": row["fifo_worst_step_at"]}
        out.append({"case": row["case"], "first_run": first, **runs})
    return out


def wcet(campaign: Campaign, cases: int, checks: int, rti_rows: list[dict], folder: Path, repeat: int) -> dict:
    """(b): every settable case of the first ``cases`` in the C loop master, with the normal scheduler and again
    under SCHED_FIFO when this user may (its worst step only), the sanity check, and the slowest cases run again
    (``reruns``, ``repeat`` times)."""
    fifo = fifo_wrapper()
    paper = Scenario.preset("paper")
    t0 = time.perf_counter()
    build_native(paper, VARIANT, folder / "fmus")
    build_s = time.perf_counter() - t0
    dirs = extract(folder / "fmus", folder / "extracted")
    exe = compile_loop(folder)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        paper_design = make_design(paper, VARIANT)
    by_case = {r["case"]: r for r in rti_rows}
    skipped, worst, worst_fifo, walls, rows, checked = {}, (0.0, None, None), (0.0, None, None), [], [], []
    solves, fifo_solves = [], []
    for i in range(cases):
        data = campaign.scenario_dict(i)
        why = settable(data, paper.to_dict())
        if why:
            skipped[i] = why
            continue
        sc = Scenario.from_dict(data)
        check = len(checked) < checks
        figures, signals = c_case(exe, dirs, sc, folder / "loop.csv", columns=None if check else MPC_COLUMNS)
        walls.append(figures["WALL_S"])
        solves.append(mpc_solve_times(signals))
        if figures["WORST_STEP_S"] > worst[0]:
            worst = (figures["WORST_STEP_S"], i, figures["WORST_STEP_AT"])
        rows.append({"case": i, "worst_step_s": figures["WORST_STEP_S"], "worst_step_at": figures["WORST_STEP_AT"],
                     "wall_s": figures["WALL_S"], "mpc_calls": int(signals["mpc_calls"][-1]),
                     "mpc_failures": int(signals["mpc_failures"][-1])})
        if fifo:
            f, again = c_case(exe, dirs, sc, folder / "loop.csv", fifo)
            fifo_solves.append(mpc_solve_times(again))
            rows[-1].update({"fifo_worst_step_s": f["WORST_STEP_S"], "fifo_worst_step_at": f["WORST_STEP_AT"]})
            if f["WORST_STEP_S"] > worst_fifo[0]:
                worst_fifo = (f["WORST_STEP_S"], i, f["WORST_STEP_AT"])
        if check:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                same, _ = inprocess.simulate(sc, paper_design, sc.stop_time, sc.step_size)
            python = _brief(summarise(same, sc, VARIANT, "in-process", 0.0, sc.step_size))
            c_loop = _brief(summarise(signals, sc, VARIANT, "c-loop", figures["WALL_S"], sc.step_size))
            own = by_case.get(i)
            checked.append({"case": i, "c_loop": c_loop, "in_process_same_design": python, "agree": python == c_loop,
                            "campaign_row_own_design": None if own is None else {
                                "safe": own["constraints.satisfied"],
                                "settling_0.05": own["tracking.settling_time_0.05"],
                                "settling_0.01": own["tracking.settling_time_0.01"], "mpc_calls": own["mpc.calls"],
                                "mpc_failures": own["mpc.failures"]}})
        if (i + 1) % 100 == 0:
            print(f"  C loop: {i + 1} of {cases} cases, worst controller doStep so far {worst[0] * 1e3:.3f} ms",
                  flush=True)
    all_solves = np.concatenate(solves) if solves else np.array([])
    step_s = paper.step_size
    slowest = sorted(rows, key=lambda r: -r["worst_step_s"])[:5]
    if fifo:  # and the slowest under SCHED_FIFO, to see whether their worst step recurs
        slowest += [r for r in sorted(rows, key=lambda r: -r["fifo_worst_step_s"]) if r not in slowest][:5]
    return {
        "native_build_s": round(build_s, 1), "cases_run": len(rows), "cases_skipped": len(skipped),
        "skipped": {str(k): v for k, v in skipped.items()},
        "worst_controller_do_step_s": worst[0], "worst_case": worst[1], "worst_at_s": worst[2],
        "worst_over_communication_step": worst[0] / step_s, "communication_step_s": step_s,
        "per_case_worst_do_step_s": _spread(r["worst_step_s"] for r in rows),
        "cases_over_communication_step": sum(r["worst_step_s"] > step_s for r in rows),
        "sched_fifo": None if not fifo else {
            "cases_over_communication_step": sum(r["fifo_worst_step_s"] > step_s for r in rows),
            "worst_controller_do_step_s": worst_fifo[0], "worst_case": worst_fifo[1], "worst_at_s": worst_fifo[2],
            "per_case_worst_do_step_s": _spread(r["fifo_worst_step_s"] for r in rows),
            "mpc_solve_time_s": _spread(np.concatenate(fifo_solves).tolist() if fifo_solves else [])},
        "mpc_solve_time_s": _spread(all_solves.tolist()),
        "loop_wall_s_per_case": _spread(walls), "recorded_columns": list(MPC_COLUMNS),
        "c_runs_under_the_paper_design": {"mpc_calls": sum(r["mpc_calls"] for r in rows),
                                          "mpc_failures": sum(r["mpc_failures"] for r in rows),
                                          "cases_with_failures": sum(r["mpc_failures"] > 0 for r in rows)},
        "sanity_check": checked,
        "slowest_cases": slowest,
        "reruns_of_the_slowest": reruns(exe, dirs, campaign, slowest, repeat, folder),
    }


# ----------------------------------------------------------------------------------------------- report
def _fmt(x) -> str:
    if x is None:
        return "-"
    if isinstance(x, float):
        return f"{x:.6g}"
    return str(x)


def printout(report: dict) -> None:
    """The readable part: the comparison table, the WCET figures and the sanity check."""
    if "comparison" in report:
        print(f"\n(a) default campaign, {report['cases']} cases, rti against ipopt "
              f"(wall {report['rti']['wall_s']} s and {report['ipopt']['wall_s']} s on {report['workers']} workers)")
        print(f"{'figure':<52} {'rti':>14} {'ipopt':>14}  verdict")
        for line in report["comparison"]:
            print(f"{line['figure']:<52} {_fmt(line['rti']):>14} {_fmt(line['ipopt']):>14}  {line['verdict']}")
    if "wcet" in report:
        w = report["wcet"]
        s = w["mpc_solve_time_s"]
        print(f"\n(b) C loop master, native FMUs (paper design), {w['cases_run']} cases run, {w['cases_skipped']} "
              f"skipped")
        print(f"worst controller doStep {w['worst_controller_do_step_s'] * 1e3:.4f} ms (case {w['worst_case']}, "
              f"t = {w['worst_at_s']} s) = {w['worst_over_communication_step']:.3f} of the 1 ms step; "
              f"{w['cases_over_communication_step']} cases with a doStep over 1 ms")
        print(f"MPC solve (generated C) over {s['n']} solves: median {s['median'] * 1e3:.4f} ms, p95 "
              f"{s['p95'] * 1e3:.4f} ms, max {s['max'] * 1e3:.4f} ms" if s["n"] else "no MPC solve")
        if w["sched_fifo"]:
            f = w["sched_fifo"]
            print(f"under SCHED_FIFO: worst controller doStep {f['worst_controller_do_step_s'] * 1e3:.4f} ms (case "
                  f"{f['worst_case']}, t = {f['worst_at_s']} s), {f['cases_over_communication_step']} cases with a "
                  f"doStep over 1 ms; per case median "
                  f"{f['per_case_worst_do_step_s']['median'] * 1e3:.4f} ms; MPC solve median "
                  f"{f['mpc_solve_time_s']['median'] * 1e3:.4f} ms, p95 {f['mpc_solve_time_s']['p95'] * 1e3:.4f} ms, "
                  f"max {f['mpc_solve_time_s']['max'] * 1e3:.4f} ms")
        lw = w["loop_wall_s_per_case"]
        print(f"loop wall per 40 s case (recording {', '.join(w['recorded_columns'])}): median {lw['median']:.4f} s, "
              f"max {lw['max']:.4f} s; MPC {w['c_runs_under_the_paper_design']}")
        for r in w["reruns_of_the_slowest"]:
            again = "; ".join(f"{name} " + ", ".join(f"{x['worst_step_s'] * 1e3:.3f} ms at {x['at_s']:.3f} s"
                                                    for x in r[name]) for name in ("normal", "fifo") if name in r)
            first = ", ".join(f"{name} {x['worst_step_s'] * 1e3:.3f} ms at {x['at_s']:.3f} s"
                              for name, x in r["first_run"].items())
            print(f"case {r['case']} (first: {first}) again: {again}")
        for c in w["sanity_check"]:
            print(f"case {c['case']}: C {c['c_loop']}\n         in-process, same design {c['in_process_same_design']}"
                  f" -> {'agree' if c['agree'] else 'DIFFER'}\n         campaign row, own design "
                  f"{c['campaign_row_own_design']}")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cases", type=int, help="the first N cases of the campaign (default: all 1,000)")
    ap.add_argument("--workers", type=int, default=2, help="local worker processes of the sweeps (default 2)")
    ap.add_argument("--wcet-cases", type=int, help="cases run in the C loop master (default: all of --cases)")
    ap.add_argument("--check-cases", type=int, default=3, help="cases of the sanity check (default 3)")
    ap.add_argument("--repeat", type=int, default=3, help="reruns of each of the 5 slowest C cases (default 3)")
    ap.add_argument("--work", help="keep the two campaign folders here (rti/, ipopt/) and resume them: a finished "
                                   "one is read back (default: a temporary folder)")
    ap.add_argument("--json", help="also write the report to this file")
    args = ap.parse_args(argv)
    campaign = load("default")
    if args.cases is not None:
        campaign = campaign.with_overrides(cases=args.cases)
    wcet_cases = campaign.cases if args.wcet_cases is None else min(args.wcet_cases, campaign.cases)
    before = machine()
    report = {"command": "python benchmarks/bench_campaign.py " + " ".join(sys.argv[1:] if argv is None else argv),
              "campaign": campaign.name, "cases": campaign.cases, "seed": campaign.seed, "variant": VARIANT,
              "engine": campaign.engine, "workers": args.workers}
    with tempfile.TemporaryDirectory(prefix="bench-campaign-") as tmp:
        tmp = Path(tmp)
        work = Path(args.work) if args.work else tmp
        work.mkdir(parents=True, exist_ok=True)
        rti_rows, report["rti"] = run_campaign(campaign, args.workers, work / "rti")
        print(f"rti campaign done: {json.dumps(report['rti']['counts'])} (load {machine()['load_average_1_5_15']})",
              flush=True)
        ipopt_rows, report["ipopt"] = run_campaign(ipopt_campaign(campaign), args.workers, work / "ipopt")
        print(f"ipopt campaign done: {json.dumps(report['ipopt']['counts'])} "
              f"(load {machine()['load_average_1_5_15']})", flush=True)
        report["comparison"] = compare(report["rti"], report["ipopt"], rti_rows, ipopt_rows)
        report["load_after_campaigns"] = machine()["load_average_1_5_15"]
        report["wcet"] = wcet(campaign, wcet_cases, args.check_cases, rti_rows, tmp / "wcet", args.repeat)
    printout(report)
    publish(report, before, args.json)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

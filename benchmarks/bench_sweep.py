"""Benchmark of the Dask sweep (issue 9): parallel efficiency on 2 workers against 1, and the per-case overhead of
the Dask path against a plain loop over the same cases.

    python benchmarks/bench_sweep.py [--cases 16] [--stop-time 10] [--rounds 1]

The cases are the first ``--cases`` of the default campaign at ``--stop-time`` (corrected, in-process engine).  Each
round runs, in this order: a plain loop (``orchestrator.run`` of every case in this process, the design included), a
sweep on 1 local worker and a sweep on 2.  For a sweep, ``cases_wall_s`` is the time from the first submitted batch
to the last finished one (``campaign.json`` ``run.cases_wall_s``: after the cluster's start and the workers' imports,
before the report) and ``wall_time_s`` the whole call.

* parallel efficiency = cases_wall_s(1 worker) / (2 cases_wall_s(2 workers)) (1.0: perfect halving);
* per-case overhead = (cases_wall_s(1 worker) - loop) / cases, the loop's own time per case beside it;
* a control: the speed-up of 2 local workers over 1 on 8 equal tasks of pure Python arithmetic (no imports, no
  I/O), i.e. how much of two cores the machine offers at that moment (2.0 on an idle 2-core machine).

Prints one JSON document with the figures of every round, the CPU and the load average before and after.  No
assertions: the numbers are for the pages (docs/figures.py).
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
import warnings
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from machine import machine  # noqa: E402


def plain_loop(campaign) -> float:
    from fmu_src.scenario import Scenario
    from orchestrator import run

    t0 = time.perf_counter()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for i in range(campaign.cases):
            run(Scenario.from_dict(campaign.scenario_dict(i)), variant="corrected", engine="in-process")
    return time.perf_counter() - t0


def burn(n: int) -> float:
    """Pure Python arithmetic for the control measurement."""
    x = 0
    for i in range(n):
        x += i * i
    return float(x)


def control(tasks: int = 8, n: int = 10_000_000) -> float:
    """The speed-up of 2 workers over 1 on ``tasks`` equal pure-Python tasks (see the module docstring)."""
    from orchestrator.sweep import cluster

    times = {}
    for workers in (1, 2):
        with cluster(workers) as (client, _, _):
            client.run(burn, 10)
            t0 = time.perf_counter()
            client.gather([client.submit(burn, n, pure=False) for _ in range(tasks)])
            times[workers] = time.perf_counter() - t0
    return times[1] / times[2]


def one_sweep(campaign, workers: int, folder: Path) -> dict:
    from orchestrator.sweep import sweep

    result = sweep(campaign, folder / f"w{workers}", workers=workers)
    run = result.document["run"]
    return {"cases_wall_s": run["cases_wall_s"], "wall_time_s": run["wall_time_s"],
            "batch_size": run["batch_size"], "counts": result.document["counts"]}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cases", type=int, default=16)
    ap.add_argument("--stop-time", type=float, default=10.0)
    ap.add_argument("--rounds", type=int, default=1)
    args = ap.parse_args()

    from orchestrator.campaign import load

    campaign = load("default").with_overrides(cases=args.cases, stop_time=args.stop_time)
    before = machine()
    rounds = []
    with tempfile.TemporaryDirectory() as tmp:
        for k in range(args.rounds):
            speedup = control()
            loop = plain_loop(campaign)
            one = one_sweep(campaign, 1, Path(tmp) / f"r{k}")
            two = one_sweep(campaign, 2, Path(tmp) / f"r{k}")
            rounds.append({
                "loop_s": loop, "one_worker": one, "two_workers": two,
                "ratios": {
                    "parallel_efficiency_2_vs_1": one["cases_wall_s"] / (2 * two["cases_wall_s"]),
                    "parallel_efficiency_2_vs_1_whole_call": one["wall_time_s"] / (2 * two["wall_time_s"]),
                    "dask_overhead_per_case_s": (one["cases_wall_s"] - loop) / args.cases,
                    "loop_per_case_s": loop / args.cases,
                    "dask_1_worker_over_loop": one["cases_wall_s"] / loop,
                    "control_speedup_2_vs_1": speedup,
                },
            })
    print(json.dumps({"cases": args.cases, "stop_time": args.stop_time, "machine_before": before,
                      "machine_after": machine(), "rounds": rounds}, indent=2))


if __name__ == "__main__":
    main()

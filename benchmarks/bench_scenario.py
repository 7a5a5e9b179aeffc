"""Benchmark of scenario loading (issue 11, defect 5): wall time of ``Scenario.from_dict`` per reference kind.

    python benchmarks/bench_scenario.py [--stop-times 40 400] [--repeat 3] [--only circle]

Every case is the paper preset with its reference (and, where the reference needs it, nothing else) replaced; each is
loaded with every stop time.  Prints one JSON document: per case and stop time the best of ``--repeat`` wall times
the computed reference bounds and the number of grid cells refined per bound.  No assertions: the numbers are for the report and the pages (docs/figures.py).
"""

from __future__ import annotations

import argparse
import json
import platform
import time

from fmu_src.scenario import Scenario, bounds_grid_step

#: name -> reference table; the 1.2 m circle at 0.35 m/s is the scenario of issue 11 (5 min 22 s to load before)
CASES = {
    "figure_eight_paper": {"kind": "figure_eight", "ax": 1.0, "ay": 1.0, "wx": 0.21, "wy": 0.42},
    "figure_eight_paper_reversed": {"kind": "figure_eight", "ax": 1.0, "ay": 1.0, "wx": -0.21, "wy": 0.42},
    "figure_eight_half_speed": {"kind": "figure_eight", "ax": 1.0, "ay": 1.0, "wx": 0.105, "wy": 0.21},
    "figure_eight_1_to_3": {"kind": "figure_eight", "ax": 1.2, "ay": 0.8, "wx": 0.1, "wy": 0.3},
    "ellipse_wx_eq_wy": {"kind": "figure_eight", "ax": 1.2, "ay": 0.8, "wx": 0.3, "wy": 0.3},
    "ellipse_reversed": {"kind": "figure_eight", "ax": 1.2, "ay": 0.8, "wx": 0.3, "wy": -0.3},
    "circle_r0.8_w0.3": {"kind": "circle", "radius": 0.8, "omega": 0.3},
    "circle_r1.2_v0.35_ccw": {"kind": "circle", "radius": 1.2, "omega": 0.35 / 1.2},
    "circle_r1.2_v0.35_cw": {"kind": "circle", "radius": 1.2, "omega": -0.35 / 1.2},
    "circle_r1_w-1_offset": {"kind": "circle", "radius": 1.0, "omega": -1.0, "phase": 0.5, "cx": 0.3, "cy": -0.2},
}


def time_load(data: dict, repeat: int) -> tuple[float, Scenario]:
    """Best wall time of ``repeat`` calls of ``Scenario.from_dict(data)``."""
    best, scenario = float("inf"), None
    for _ in range(repeat):
        t0 = time.perf_counter()
        scenario = Scenario.from_dict(data)
        best = min(best, time.perf_counter() - t0)
    return best, scenario


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--stop-times", type=float, nargs="+", default=[40.0, 400.0])
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--only", default="", help="run only the cases whose name contains this text")
    args = parser.parse_args()
    base = Scenario.preset("paper").to_dict()
    results = []
    for name, reference in CASES.items():
        if args.only not in name:
            continue
        for stop_time in args.stop_times:
            data = dict(base, reference=reference, stop_time=stop_time)
            seconds, sc = time_load(data, args.repeat)
            rb = sc.reference_bounds
            refined = {k: e.refined for k, e in sc.reference().extrema(stop_time, bounds_grid_step(stop_time, sc.step_size)).items()}
            results.append({"case": name, "stop_time_s": stop_time, "load_s": round(seconds, 6),
                            **{k: rb[k] for k in ("v_d_min", "v_d_max", "omega_d_max", "t_v_d_min", "t_v_d_max",
                                                  "t_omega_d_max")},
                            "cells_refined": refined})
    print(json.dumps({"python": platform.python_version(), "repeat": args.repeat, "results": results}, indent=1))


if __name__ == "__main__":
    main()

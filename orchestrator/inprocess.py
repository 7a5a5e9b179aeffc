"""The closed loop without FMUs: reference, law and plant (1) stepped in one Python loop by explicit Euler."""

from __future__ import annotations

import time

from fmu_src.law import ControlLaw
from plant_model import UnicyclePlant

from .results import to_array


def simulate(scenario, design, stop_time: float, step: float, progress=None):
    """Run the loop from 0 to ``stop_time``; the law is evaluated at every point k*step, k = 0..N, and the plant
    stepped N times with the command held (zero-order hold).  Returns (signals, wall_time_s)."""
    law = ControlLaw(design)
    ref = scenario.reference()
    plant = UnicyclePlant(scenario.pose0, scenario.d1, scenario.d2)
    n = int(round(stop_time / step))
    rows = []
    append = rows.append
    t0 = time.perf_counter()
    chunk = max(1, n // 100)
    for k in range(n + 1):
        t = k * step
        r = ref.sample(t)
        pose = plant.pose
        rv = (r.x, r.y, r.theta, r.v, r.omega)
        v, w, diag = law.step(t, pose, rv, step)
        append((t, *pose, *rv, v, w, *diag.values()))
        if k < n:
            plant.step(t, step, v, w)
        if progress is not None and k % chunk == 0:
            progress(k, n)
    wall = time.perf_counter() - t0
    if progress is not None:
        progress(n, n)
    return to_array(rows), wall

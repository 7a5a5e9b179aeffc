"""The closed loop without FMUs: reference, law and plant (1) stepped in one Python loop by explicit Euler, in the
Gauss-Seidel order of ``fmu_src.interface.SEQUENTIAL_ORDER`` (the law reads the pose and the reference at t_k,
its command drives the plant over [t_k, t_k + h)), recording what a master records (``interface.RECORDED``)."""

from __future__ import annotations

import time

from fmu_src.law import ControlLaw
from fmu_src.outputs import Stop
from plant_model import UnicyclePlant

from .results import row, to_array


def simulate(scenario, design, stop_time: float, step: float, progress=None, stop: Stop | None = None):
    """Run the loop from 0 to ``stop_time``; the law is evaluated at every point k*step, k = 0..N, and the plant
    stepped N times with the command held (zero-order hold).  Returns (signals, wall_time_s).

    The reference is sampled where a co-simulation master has the reference FMU: it steps the FMU from t_(k-1) by
    the step, so its outputs are at t_(k-1) + step, which differs from k*step in the last bit at some points (436 of
    the first 2,000 at 1 ms); the MPC can amplify such a difference, and sampling alike makes this loop and the
    Gauss-Seidel co-simulation the same run, to the last bit.

    ``progress(t, stop_time)`` is called as the simulated time t advances and once at the end; ``stop`` (a
    ``fmu_src.outputs.Stop``) is checked before every step (``Interrupted``)."""
    stop = stop or Stop()
    law = ControlLaw(design)
    ref = scenario.reference()
    plant = UnicyclePlant(scenario.pose0, scenario.d1, scenario.d2)
    n = int(round(stop_time / step))
    rows = []
    append = rows.append
    t0 = time.perf_counter()
    every = max(1, n // 1000)
    for k in range(n + 1):
        t = k * step
        if stop.requested:
            stop.check(f"at t = {t:.6g} s of {stop_time:g} s")
        r = ref.sample(t if k == 0 else (k - 1) * step + step)
        pose = plant.pose
        rv = (r.x, r.y, r.theta, r.v, r.omega)
        v, w, diag = law.step(t, pose, rv, step)
        append(row(t, (pose, rv, (v, w, *diag.values()))))  # plant, reference, controller: RECORDED's order
        if k < n:
            plant.step(t, step, v, w)
        if progress is not None and k % every == 0:
            progress(t, stop_time)
    wall = time.perf_counter() - t0
    if progress is not None:
        progress(stop_time, stop_time)
    return to_array(rows), wall

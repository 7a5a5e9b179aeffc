"""Seeded random cases of the paper scenario, shared by the closed-loop, native-law and MPC tests and the
benchmarks: ``random_case(paper, seed)`` is a pure function of the seed."""

from __future__ import annotations

import math

import numpy as np

from fmu_src.scenario import Scenario


def random_case(paper: Scenario, seed: int) -> Scenario:
    """Start pose with |x0|, |y0| <= 1.5 and |e1(0)| <= 1.4; d1, d2 sinusoidal or piecewise-constant, |d_i| <= 0.6."""
    rng = np.random.default_rng(seed)
    x0, y0 = rng.uniform(-1.5, 1.5, 2)
    e1 = rng.uniform(-1.4, 1.4)
    theta0 = paper.reference().sample(0.0).theta - e1

    def profile():
        if rng.random() < 0.5:
            offset = rng.uniform(-0.3, 0.3)
            return {"kind": "sinusoid", "offset": float(offset), "amplitude": float(rng.uniform(0.0, 0.6 - abs(offset))),
                    "frequency": float(rng.uniform(0.1, 5.0)), "phase": float(rng.uniform(0.0, 2 * math.pi))}
        low, high = sorted(rng.uniform(-0.6, 0.6, 2))
        return {"kind": "piecewise_random", "low": float(low), "high": float(high),
                "hold": float(rng.uniform(0.2, 3.0)), "seed": int(rng.integers(0, 2 ** 31))}

    return paper.replace(name=f"random-{seed}", initial={"pose": [float(x0), float(y0), float(theta0)]},
                         perturbations={"d1": profile(), "d2": profile()})


class Nudged:
    """Moves each number of the sequences it is given by one ulp, up or down as a seeded coin falls: the rounding
    noise by which two hosts' inputs differ (``tests/test_closed_loop.py``, ``tests/test_native_law.py``)."""

    def __init__(self, seed: int):
        self.rng = np.random.default_rng(seed)

    def __call__(self, values) -> tuple:
        ups = self.rng.random(len(values)) < 0.5
        return tuple(math.nextafter(v, math.inf if up else -math.inf) for v, up in zip(values, ups))

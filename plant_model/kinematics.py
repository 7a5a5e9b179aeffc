"""Perturbed unicycle kinematics, eq. (1): theta' = (1+d1) w, x' = (1+d2) c(theta) v, y' = (1+d2) s(theta) v."""

from __future__ import annotations

import math

from .perturbations import Perturbation


def unicycle_rhs(theta: float, v: float, omega: float, d1: float, d2: float) -> tuple[float, float, float]:
    """Right-hand side of eq. (1) as (x', y', theta')."""
    speed = (1.0 + d2) * v
    return (speed * math.cos(theta), speed * math.sin(theta), (1.0 + d1) * omega)


class UnicyclePlant:
    """The perturbed unicycle (1), integrated by explicit Euler (the paper's choice) or classical RK4.

    Parameters
    ----------
    pose0 : (x, y, theta) initial pose [m, m, rad].
    d1, d2 : perturbation profiles of eq. (1).
    method : "euler" or "rk4".
    substeps : internal sub-steps per ``step`` call (>= 1).

    The input (v, omega) is held constant over a step (zero-order hold), as a co-simulation master does.
    """

    METHODS = ("euler", "rk4")

    def __init__(self, pose0, d1: Perturbation, d2: Perturbation, method: str = "euler", substeps: int = 1):
        if method not in self.METHODS:
            raise ValueError(f"method must be one of {self.METHODS}, got {method!r}")
        if int(substeps) != substeps or substeps < 1:
            raise ValueError(f"substeps must be an integer >= 1, got {substeps!r}")
        pose0 = tuple(float(p) for p in pose0)
        if len(pose0) != 3 or not all(math.isfinite(p) for p in pose0):
            raise ValueError(f"pose0 must be three finite numbers (x, y, theta), got {pose0!r}")
        self.pose0 = pose0
        self.d1, self.d2 = d1, d2
        self.method = method
        self.substeps = int(substeps)
        self.reset()

    def reset(self) -> None:
        """Return to the initial pose."""
        self.x, self.y, self.theta = self.pose0

    @property
    def pose(self) -> tuple[float, float, float]:
        return (self.x, self.y, self.theta)

    def step(self, t: float, dt: float, v: float, omega: float) -> tuple[float, float, float]:
        """Advance the pose from t to t + dt with the inputs held; returns the new pose."""
        if not dt > 0.0:
            raise ValueError(f"step size must be > 0, got {dt!r}")
        if not (math.isfinite(v) and math.isfinite(omega)):
            raise ValueError(f"inputs must be finite, got v={v!r}, omega={omega!r}")
        h = dt / self.substeps
        d1f, d2f = self.d1, self.d2
        x, y, th = self.x, self.y, self.theta
        for k in range(self.substeps):
            tk = t + k * h
            if self.method == "euler":
                dx, dy, dth = unicycle_rhs(th, v, omega, d1f(tk), d2f(tk))
                x, y, th = x + h * dx, y + h * dy, th + h * dth
            else:
                tm = tk + 0.5 * h
                a1, a2 = d1f(tk), d2f(tk)
                m1, m2 = d1f(tm), d2f(tm)
                e1, e2 = d1f(tk + h), d2f(tk + h)
                k1 = unicycle_rhs(th, v, omega, a1, a2)
                k2 = unicycle_rhs(th + 0.5 * h * k1[2], v, omega, m1, m2)
                k3 = unicycle_rhs(th + 0.5 * h * k2[2], v, omega, m1, m2)
                k4 = unicycle_rhs(th + h * k3[2], v, omega, e1, e2)
                x += h / 6.0 * (k1[0] + 2 * k2[0] + 2 * k3[0] + k4[0])
                y += h / 6.0 * (k1[1] + 2 * k2[1] + 2 * k3[1] + k4[1])
                th += h / 6.0 * (k1[2] + 2 * k2[2] + 2 * k3[2] + k4[2])
        self.x, self.y, self.theta = x, y, th
        return (x, y, th)

    def internal_state(self) -> dict:
        """Everything needed to resume: the pose (the perturbations are pure functions of time)."""
        return {"pose": [self.x, self.y, self.theta]}

    def restore_internal_state(self, state: dict) -> None:
        self.x, self.y, self.theta = (float(p) for p in state["pose"])

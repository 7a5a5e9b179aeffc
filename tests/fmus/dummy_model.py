"""Tiny test model: a first-order lag evaluated by a casadi Function.

State ``x`` follows ``x' = k * (u - x)`` (explicit Euler, casadi-evaluated),
``y = x`` and ``v = u`` (direct feedthrough), ``n`` counts the steps and
the internal accumulator ``acc`` integrates ``x`` (exposed as ``area``).
At initialisation it logs one message with status OK, which a host receives only with debug logging on.
"""
import casadi
import numpy as np

from fmu_src.fmi import BaseSlave, Var


class DummyModel(BaseSlave):
    description = "Test model: casadi-evaluated first-order lag"
    VARIABLES = (
        Var("k", "parameter", "fixed", "Real", "1/s", "Lag rate", 2.0, min=0.0),
        Var("x0", "parameter", "fixed", "Real", "m", "Initial state", 0.5),
        Var("u", "input", "continuous", "Real", "m", "Set point", 0.0),
        Var("w", "input", "continuous", "Real", "rad/s", "Turn rate passed through", 0.0),
        Var("y", "output", "continuous", "Real", "m", "Lagged state"),
        Var("v", "output", "continuous", "Real", "rad/s", "Feedthrough of w", depends=("w",)),
        Var("area", "output", "continuous", "Real", None, "Integral of y over time (m*s)"),
        Var("n", "output", "discrete", "Integer", None, "Number of steps taken"),
    )

    def validate_parameters(self):
        if self.k > 1e3:
            raise ValueError(f"parameter 'k' = {self.k} must be <= 1000 (stiff for explicit Euler)")

    def setup(self):
        x, u, dt = casadi.SX.sym("x"), casadi.SX.sym("u"), casadi.SX.sym("dt")
        self.f = casadi.Function("lag", [x, u, dt], [x + dt * self.k * (u - x)])
        self.x = np.array([self.x0])
        self.acc = 0.0
        self.y = float(self.x[0])
        self.log(f"set up: x = {self.x0}, k = {self.k}")  # status OK: a debug message (logging on only)

    def model_step(self, t, dt):
        self.x = np.array([float(self.f(self.x[0], self.u, dt))])
        self.acc += float(self.x[0]) * dt
        self.y = float(self.x[0])
        self.v = self.w
        self.area = self.acc
        self.n += 1

    def internal_state(self):
        return {"x": self.x.tolist(), "acc": self.acc}

    def restore_internal_state(self, state):
        self.x = np.array(state["x"], dtype=float)
        self.acc = float(state["acc"])

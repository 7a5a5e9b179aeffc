"""Model predictive control with casadi: Problem 1 on the interval predictor (17) for the paper variants, and
the MPC of correction 7 on the sliding dynamics (16) for the corrected variant.

Both build their NLP once, as one symbolic problem solved by either of two solvers (``SOLVERS``):

``"ipopt"``
    casadi's IPOPT interface (interior point), warm-started from the previous solution and multipliers.
``"sqp"``
    casadi's ``sqpmethod`` with the ``qrqp`` active-set QP solver, warm-started likewise.  Its options
    (``SQP_OPTIONS``) print nothing and measure no time, so that the C code casadi generates from it
    (``fmu_src.native.mpc_codegen``) runs the same iterations.

Success rule (both solvers): the solver reports convergence and every number of the solution and its multipliers
is finite.  For sqp, convergence is ``stats()["return_status"] == "Solve_Succeeded"`` (primal infeasibility
< ``tol_pr`` and dual infeasibility < ``tol_du`` before ``SQP_MAX_ITER`` iterations); reaching the iteration cap
(``"Maximum_Iterations_Exceeded"``) or a step below ``min_step_size`` without convergence
(``"Search_Direction_Becomes_Too_Small"``) is a failure.  casadi's generated C returns 0 in all three cases, so
the generator patches it to return the same verdict (``mpc_codegen``).  An optional wall-clock budget
(``time_budget_s``) counts a slower solve as failed, which makes runs depend on the machine.

A failed solve is reported (``success`` false), never yields NaN and resets the warm start: the law then falls
back to the state feedback.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import casadi as ca
import numpy as np

from .design_document import MPC_SOLVERS as SOLVERS

_IPOPT = {
    "ipopt.print_level": 0,
    "print_time": False,
    "ipopt.sb": "yes",
    "ipopt.max_iter": 100,
    "ipopt.tol": 1e-6,
    "ipopt.acceptable_tol": 1e-4,
    "ipopt.acceptable_iter": 5,
    "ipopt.warm_start_init_point": "yes",
    "ipopt.warm_start_bound_push": 1e-6,
    "ipopt.warm_start_mult_bound_push": 1e-6,
    "ipopt.mu_init": 1e-3,
}
_IPOPT_OK = ("Solve_Succeeded", "Solved_To_Acceptable_Level")

#: the iteration cap of the sqp solver: reaching it is a failure
SQP_MAX_ITER = 50
#: sqpmethod + qrqp, exact Hessian, L1 merit line search; silent and deterministic (no timing, no printing).
#: tol_du 1e-4 on the unscaled Lagrangian gradient (the slack penalties are 1e4); 10 line-search steps; each QP
#: capped at 100 active-set iterations (a QP that stops there still gives the step it has, in Python and in C).
SQP_OPTIONS = {
    "qpsol": "qrqp",
    "max_iter": SQP_MAX_ITER,
    "tol_pr": 1e-6,
    "tol_du": 1e-4,
    "max_iter_ls": 10,
    "print_header": False,
    "print_iteration": False,
    "print_status": False,
    "print_time": False,
    "error_on_fail": False,
    "qpsol_options": {"max_iter": 100, "print_iter": False, "print_header": False, "print_info": False,
                      "error_on_fail": False},
}
SQP_OK = "Solve_Succeeded"
SQP_ITERATION_CAP = "Maximum_Iterations_Exceeded"
#: the status of a solve that converged but took longer than its wall-clock budget
TIME_BUDGET_EXCEEDED = "Time_Budget_Exceeded"


def nlp_solver(name: str, solver: str, nlp: dict) -> ca.Function:
    """The casadi ``nlpsol`` of ``solver`` ("ipopt" or "sqp") for the NLP ``{"x", "p", "f", "g"}``."""
    if solver == "ipopt":
        return ca.nlpsol(name, "ipopt", nlp, _IPOPT)
    if solver == "sqp":
        return ca.nlpsol(name, "sqpmethod", nlp, SQP_OPTIONS)
    raise ValueError(f"unknown MPC solver {solver!r}; expected one of {', '.join(SOLVERS)}")


def _solver_settings(design_mpc: dict, solver: str | None) -> tuple[str, float]:
    """(solver, wall-clock budget in s, 0 = none) of a design's ``mpc`` record; ``solver`` overrides it.  A design
    document written before these fields existed used IPOPT with no budget."""
    name = solver or design_mpc.get("solver", "ipopt")
    budget = float(design_mpc.get("time_budget", 0.0)) * float(design_mpc["application_time"])
    return name, budget


@dataclass
class MPCResult:
    """One MPC solve: the first control to apply, the whole plan, the predicted states and the solver outcome."""

    u0: tuple[float, float]
    controls: np.ndarray     # (N, 2)
    states: np.ndarray       # (N + 1, n): predicted e (sliding MPC) or z (Problem 1)
    status: str
    success: bool
    solve_time_s: float
    slack: float = 0.0       # largest soft-constraint violation (sliding MPC)


class _MPCBase:
    """Shared solver plumbing: one solver instance, warm start, success rule, never-NaN results."""

    solver: str
    time_budget_s: float

    def _build_solver(self, w, p, f, g, lbx, ubx, lbg, ubg, extra):
        self.nlp = {"x": w, "p": p, "f": f, "g": g}
        self._solver = nlp_solver("mpc", self.solver, self.nlp)
        self._trajectory = ca.Function("traj", [w, p], extra)
        self._lbx, self._ubx = np.asarray(lbx, float), np.asarray(ubx, float)
        self._lbg, self._ubg = np.asarray(lbg, float), np.asarray(ubg, float)
        self.reset()

    @property
    def solver_function(self) -> ca.Function:
        """The casadi ``nlpsol`` (inputs x0, p, lbx, ubx, lbg, ubg, lam_x0, lam_g0)."""
        return self._solver

    @property
    def bounds(self) -> dict:
        """lbx, ubx, lbg, ubg of the NLP, as float arrays (copies)."""
        return {"lbx": self._lbx.copy(), "ubx": self._ubx.copy(), "lbg": self._lbg.copy(), "ubg": self._ubg.copy()}

    def reset(self) -> None:
        """Forget the warm start."""
        self._x0 = np.clip(np.zeros(self._lbx.size), self._lbx, self._ubx)
        self._lam_x = np.zeros(self._lbx.size)
        self._lam_g = np.zeros(self._lbg.size)

    def warm_start(self) -> dict:
        """The warm-start memory, as plain lists (saved with the FMU state)."""
        return {"x0": self._x0.tolist(), "lam_x": self._lam_x.tolist(), "lam_g": self._lam_g.tolist()}

    def set_warm_start(self, state: dict) -> None:
        self._x0 = np.array(state["x0"], float)
        self._lam_x = np.array(state["lam_x"], float)
        self._lam_g = np.array(state["lam_g"], float)

    def _converged(self) -> tuple[str, bool]:
        """(status, whether it counts as converged) of the last solve, by the solver's own report."""
        status = self._solver.stats()["return_status"]
        return status, (status in _IPOPT_OK) if self.solver == "ipopt" else (status == SQP_OK)

    def _run(self, p, lbg=None, ubg=None):
        t0 = time.perf_counter()
        sol = self._solver(x0=self._x0, p=p, lbx=self._lbx, ubx=self._ubx,
                           lbg=self._lbg if lbg is None else lbg, ubg=self._ubg if ubg is None else ubg,
                           lam_x0=self._lam_x, lam_g0=self._lam_g)
        elapsed = time.perf_counter() - t0
        status, converged = self._converged()
        w = np.asarray(sol["x"]).ravel()
        lam_x, lam_g = np.asarray(sol["lam_x"]).ravel(), np.asarray(sol["lam_g"]).ravel()
        finite = bool(np.all(np.isfinite(w)) and np.all(np.isfinite(lam_x)) and np.all(np.isfinite(lam_g)))
        if converged and self.time_budget_s > 0.0 and elapsed > self.time_budget_s:
            status, converged = TIME_BUDGET_EXCEEDED, False
        success = converged and finite
        if success:
            self._x0, self._lam_x, self._lam_g = w, lam_x, lam_g
        else:
            self.reset()
            if not finite:
                w = np.where(np.isfinite(w), w, 0.0)
        return w, status, success, elapsed


def _rk4(f, x, u, h, steps):
    dt = h / steps
    for _ in range(steps):
        k1 = f(x, u)
        k2 = f(x + 0.5 * dt * k1, u)
        k3 = f(x + 0.5 * dt * k2, u)
        k4 = f(x + dt * k3, u)
        x = x + dt / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
    return x


class SlidingMPC(_MPCBase):
    """Correction 7: MPC on the sliding dynamics e1' = u1, e2' = u2, e3' = -(w_d - u1) e2 + v_d s(e1).

    The reference is propagated by (3) with v_d, w_d held at their current values, so the controller needs no
    preview and works with any reference source.  Hard: |w_d - u0_1| <= rho2_max and u0 in U.  Soft (L1
    penalty): |e1| <= e1_limit, the real position in X, Y shrunk by a margin, |v_d c(e1) + (w_d - u0_1) e3 - u0_2|
    <= speed_max, and the terminal e(T)' P e(T) <= 1.
    """

    def __init__(self, design_mpc: dict, P, limits: dict, solver: str | None = None):
        self.solver, self.time_budget_s = _solver_settings(design_mpc, solver)
        N, dt = int(design_mpc["horizon"]), float(design_mpc["prediction_step"])
        self.N = N
        sc = float(design_mpc["weight_scale"])
        W0 = np.diag(design_mpc["W0"][:3]) * sc
        W1 = np.diag(design_mpc["W1"][:3]) * sc
        W2 = np.diag(design_mpc["W2"]) * sc
        P = np.asarray(P, float)
        r2, vmax_s = float(design_mpc["rho2_max"]), float(design_mpc["speed_max"])
        e1l, mg = float(design_mpc["e1_limit"]), float(design_mpc["workspace_margin"])
        pen = design_mpc["soft_penalty"]
        # slack order per node: heading, x, y, speed; then the terminal set
        weights = ca.DM([pen["heading"], pen["workspace"], pen["workspace"], pen["speed"]] * N + [pen["terminal"]])
        tau1, tau2 = design_mpc["tau_bar"]
        (xlo, xhi), (ylo, yhi) = limits["x"], limits["y"]

        U = ca.SX.sym("U", 2, N)
        S = ca.SX.sym("S", 4 * N + 1)
        p = ca.SX.sym("p", 8)  # e(3), x_d, y_d, theta_d, v_d, w_d
        vd, wd = p[6], p[7]

        def f(x, u):
            e1, e2, thd = x[0], x[1], x[5]
            return ca.vertcat(u[0], u[1], -(wd - u[0]) * e2 + vd * ca.sin(e1),
                              vd * ca.cos(thd), vd * ca.sin(thd), wd)

        x = ca.vertcat(p[0], p[1], p[2], p[3], p[4], p[5])
        g, lbg, ubg, cost, states = [], [], [], 0, [x[:3]]
        for k in range(N):
            u = U[:, k]
            e1, e3 = x[0], x[2]
            # input budget: hard on the turn rate, soft on the speed (it depends on the state)
            g += [wd - u[0]]
            lbg += [-r2]
            ubg += [r2]
            speed = vd * ca.cos(e1) + (wd - u[0]) * e3 - u[1]
            g += [speed - S[4 * k + 3], speed + S[4 * k + 3]]
            lbg += [-ca.inf, -vmax_s]
            ubg += [vmax_s, ca.inf]
            x = _rk4(f, x, u, dt, 2)
            e = x[:3]
            states.append(e)
            th = x[5] - x[0]
            px = x[3] - ca.cos(th) * x[1] + ca.sin(th) * x[2]
            py = x[4] - ca.sin(th) * x[1] - ca.cos(th) * x[2]
            for val, lo, hi, s in ((x[0], -e1l, e1l, S[4 * k]), (px, xlo + mg, xhi - mg, S[4 * k + 1]),
                                   (py, ylo + mg, yhi - mg, S[4 * k + 2])):
                g += [val - s, val + s]
                lbg += [-ca.inf, lo]
                ubg += [hi, ca.inf]
            cost += dt * (ca.bilin(W1, e, e) + ca.bilin(W2, u, u))
        g += [ca.bilin(P, x[:3], x[:3]) - S[4 * N]]
        lbg += [-ca.inf]
        ubg += [1.0]
        cost += ca.bilin(W0, x[:3], x[:3]) + ca.dot(weights, S)
        w = ca.vertcat(ca.vec(U), S)
        lbx = [-tau1, -tau2] * N + [0.0] * (4 * N + 1)
        ubx = [tau1, tau2] * N + [ca.inf] * (4 * N + 1)
        self._build_solver(w, p, cost, ca.vertcat(*g), lbx, ubx, lbg, ubg,
                           [ca.reshape(U, 2, N).T, ca.horzcat(*states).T, S])

    def solve(self, e, ref) -> MPCResult:
        """Solve from the measured e with the reference (x_d, y_d, theta_d, v_d, w_d) at the current time."""
        p = np.array([e[0], e[1], e[2], ref[0], ref[1], ref[2], ref[3], ref[4]], float)
        w, status, success, elapsed = self._run(p)
        Uk, X, S = (np.asarray(v) for v in self._trajectory(w, p))
        u0 = (float(Uk[0, 0]), float(Uk[0, 1])) if success else (0.0, 0.0)
        return MPCResult(u0, Uk, X, status, success, elapsed, float(np.max(S)) if success else float("inf"))


class IntervalMPC(_MPCBase):
    """Problem 1: min z(T)'W0 z(T) + int (z'W1 z + u0'W2 u0) subject to the predictor (17), z in E x E, u0 in U and
    z(t_i + T) in E_f.  The predictor is integrated by explicit Euler with ``substeps`` per prediction step, and
    z+ = max(z, 0), z- = max(-z, 0) as written (non-smooth; IPOPT is what the paper's nlmpc uses)."""

    def __init__(self, design_mpc: dict, predictor: dict, P, threshold: float, substeps: int = 10,
                 solver: str | None = None):
        self.solver, self.time_budget_s = _solver_settings(design_mpc, solver)
        N, dt = int(design_mpc["horizon"]), float(design_mpc["prediction_step"])
        self.N = N
        A0c, A1c, A2c, Bc = (ca.DM(np.asarray(predictor[k], float)) for k in ("A0c", "A1c", "A2c", "Bc"))
        W0, W1 = np.diag(design_mpc["W0"]), np.diag(design_mpc["W1"])
        W2 = np.diag(design_mpc["W2"])
        P0, P1, P2 = (ca.DM(np.asarray(Pl, float)) for Pl in P)
        xy = float(design_mpc["xy_bar"])
        tau1, tau2 = design_mpc["tau_bar"]

        U = ca.SX.sym("U", 2, N)
        p = ca.SX.sym("p", 6)
        z = p
        g, lbg, ubg, cost, states = [], [], [], 0, [z]
        h = dt / substeps
        for k in range(N):
            u = U[:, k]
            for _ in range(substeps):
                z = z + h * (ca.mtimes(A0c, z) + ca.mtimes(A1c, ca.fmax(z, 0)) + ca.mtimes(A2c, ca.fmax(-z, 0))
                             + ca.mtimes(Bc, u))
            states.append(z)
            g += [z[1], z[2], z[4], z[5]]
            lbg += [-xy] * 4
            ubg += [xy] * 4
            cost += dt * (ca.bilin(ca.DM(W1), z, z) + ca.bilin(ca.DM(W2), u, u))
        zp, zm = ca.fmax(z, 0), ca.fmax(-z, 0)
        Vz = ca.dot(P0 * z, z) + ca.dot(P1 * z, zp) - ca.dot(P2 * z, zm)
        g += [Vz]
        lbg += [-ca.inf]
        ubg += [threshold]
        cost += ca.bilin(ca.DM(W0), z, z)
        self._build_solver(ca.vec(U), p, cost, ca.vertcat(*g), [-tau1, -tau2] * N, [tau1, tau2] * N, lbg, ubg,
                           [ca.reshape(U, 2, N).T, ca.horzcat(*states).T])

    def solve(self, z) -> MPCResult:
        p = np.asarray(z, float)
        w, status, success, elapsed = self._run(p)
        Uk, Z = (np.asarray(v) for v in self._trajectory(w, p))
        u0 = (float(Uk[0, 0]), float(Uk[0, 1])) if success else (0.0, 0.0)
        return MPCResult(u0, Uk, Z, status, success, elapsed)

"""Model predictive control with casadi: Problem 1 on the interval predictor (17) for the paper variants, and
the MPC of correction 7 on the sliding dynamics (16) for the corrected variant.

Both build their NLP once, as one symbolic problem solved by either of two solvers (``SOLVERS``):

``"rti"`` (the default of every path)
    real-time iterations (``RealTimeIteration``): a fixed number (``ITERATIONS``) of SQP iterations per sample with
    full steps, warm-started from the previous sample's solution and multipliers; the exact Hessian of the
    Lagrangian is made positive definite by eigenvalue clipping (``eigen_clip``: a fixed number of cyclic Jacobi
    sweeps), and each QP is solved by the dense active-set solver DAQP (casadi's ``daqp`` conic).  The work per
    sample is bounded (``ITERATIONS`` linearisations and QPs, each QP of at most DAQP's iteration limit); the native
    controller FMU runs the same two casadi functions as generated C (``fmu_src.native.mpc_codegen``), to the last
    bit.
``"ipopt"``
    casadi's IPOPT interface (interior point) solved to convergence, warm-started from the previous solution and
    multipliers: the reference solution of the same NLP.

Success rule. rti: every iteration's QP was solved to optimality (DAQP's exit flag, casadi's ``success``), its
linearisation evaluated without error and is a QP (``well_posed``) and every number of the new iterate and
multipliers is finite.  Since the corrected MPC's only hard constraints are linear in the controls and every state
constraint is soft, its QP is feasible by construction, so a failure is a genuine one;
the Problem 1 of the paper variants keeps its hard constraints (as the paper writes it), so there an infeasible QP
is a failure. ipopt: the solver reports convergence and every number is finite. An optional wall-clock budget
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

#: the Hessian's convexification in the real-time iteration: eigenvalues below ``CLIP_MARGIN`` are set to it
#: (``eigen_clip``).  The slacks enter the cost and the constraints linearly, so their directions get the margin as
#: curvature, and 1 / margin bounds how much the QP's solution moves with its data: with casadi's default 1e-7 an
#: input moved by one ulp moved the commands by up to 1.6e-2 (paper run and 10 random cases, corrected), with 1e-3
#: by 1.2e-8, while settling changed by under 0.5 % (1e-2: 6e-9, but settling 1.5 % later)
CLIP_MARGIN = 1e-3
#: cyclic Jacobi sweeps of ``eigen_clip``, a fixed number.  Jacobi's method converges quadratically once the
#: off-diagonal part is small: on the 854 Hessians of the paper run and nine cases of the default campaign
#: (corrected, 10 x 10 control block) the clipped matrix is within 3e-2 / 5e-5 / 3e-9 / 7e-15 of the matrix's
#: largest entry of its value through numpy's ``eigh`` after 3 / 5 / 6 / 7 sweeps.  casadi's ``convexify``, used
#: before, runs a QR iteration whose relative deflation test can stagnate on clustered eigenvalues (default campaign
#: case 314: six eigenvalues at 1e-3, two at 3e-3, two at 2.5e-2) however many iterations it is given: 11 solves of
#: the default campaign failed so
JACOBI_SWEEPS = 7
#: the QP solver of the real-time iteration (casadi conic plugin), with its default settings
QP_SOLVER = "daqp"
#: SQP iterations per sample, a fixed number (no convergence test, whose verdict could flip with rounding noise).
#: One (the classic real-time iteration) left cases of the default campaign in the MPC for the whole 40 s that
#: IPOPT settles in 3.6 s (case 592) or 22 s (case 215); with three, eight of the nine cases one left unsettled
#: settle within its criteria (case 346 reaches 0.05 at 21.3 s, IPOPT at 20.0 s) (docs/performance.md, MPC)
ITERATIONS = 3
#: statuses of a real-time iteration
RTI_OK, RTI_QP_FAILED, RTI_EVALUATION_FAILED = "QP_Solved", "QP_Failed", "Evaluation_Failed"
#: the status of a solve that succeeded but took longer than its wall-clock budget
TIME_BUDGET_EXCEEDED = "Time_Budget_Exceeded"


def jacobi_sweep(n: int) -> ca.Function:
    """One sweep of the cyclic Jacobi method (Golub & Van Loan, Matrix Computations, Alg. 8.5.2/8.5.3) on the
    symmetric n x n (A, V) -> (R' A R, V R): each pair (p, q) in row order is zeroed by the rotation of the
    symmetric 2 x 2 Schur decomposition, R the product of the sweep's rotations.  Straight-line code: a fixed amount
    of work, no convergence test (whose verdict could flip with rounding noise), no failure; V stays orthogonal."""
    a_in, v_in = ca.SX.sym("a", n, n), ca.SX.sym("v", n, n)
    a = [[a_in[i, j] for j in range(n)] for i in range(n)]
    v = [[v_in[i, j] for j in range(n)] for i in range(n)]
    for p in range(n - 1):
        for q in range(p + 1, n):
            apq = a[p][q]
            tau = (a[q][q] - a[p][p]) / (2.0 * apq)
            t = ca.if_else(apq == 0, 0.0, ca.if_else(tau >= 0, 1.0, -1.0) / (ca.fabs(tau) + ca.sqrt(1.0 + tau * tau)))
            c = 1.0 / ca.sqrt(1.0 + t * t)
            s = t * c
            for k in range(n):
                if k not in (p, q):
                    akp, akq = a[k][p], a[k][q]
                    a[k][p] = a[p][k] = c * akp - s * akq
                    a[k][q] = a[q][k] = s * akp + c * akq
                vkp, vkq = v[k][p], v[k][q]
                v[k][p], v[k][q] = c * vkp - s * vkq, s * vkp + c * vkq
            a[p][p], a[q][q] = a[p][p] - t * apq, a[q][q] + t * apq
            a[p][q] = a[q][p] = ca.SX(0.0)
    return ca.Function("jacobi_sweep", [a_in, v_in], [ca.SX(ca.blockcat(a)), ca.SX(ca.blockcat(v))])


def eigen_clip(n: int, margin: float = CLIP_MARGIN, sweeps: int = JACOBI_SWEEPS) -> ca.Function:
    """A -> V max(d, margin) V' for the symmetric n x n A, (V, d) from ``sweeps`` Jacobi sweeps (V' A V = diag(d) +
    what they leave off the diagonal): the nearest matrix (Frobenius) whose eigenvalues are at least ``margin``,
    continuous in A, positive definite however far the sweeps converged (symmetrised against rounding).  The sweeps
    run as one casadi function called ``sweeps`` times (``mapaccum``), so the generated C is a loop."""
    a = ca.MX.sym("a", n, n)
    d, v = (m[:, -n:] for m in jacobi_sweep(n).mapaccum("jacobi", sweeps, 2)(a, ca.MX.eye(n)))
    clipped = ca.mtimes([v, ca.diag(ca.fmax(ca.diag(d), margin)), v.T])
    return ca.Function("eigen_clip", [a], [0.5 * (clipped + clipped.T)])


def well_posed(qp: dict) -> bool:
    """Whether a linearisation is a QP: H, grad f and J_g finite, no bound NaN, no lower bound +inf and no upper
    bound -inf (infinite bounds of one-sided constraints are fine).  Data computed from an overflowing iterate or
    parameter fail it, and the iteration fails rather than hand them to the QP solver; the C runs the same test."""
    finite = all(np.all(np.isfinite(qp[k])) for k in ("h", "g", "a"))
    lower, upper = np.concatenate([qp["lbx"].ravel(), qp["lba"].ravel()]), np.concatenate([qp["ubx"].ravel(),
                                                                                            qp["uba"].ravel()])
    return finite and not (np.any(np.isnan(lower)) or np.any(np.isnan(upper)) or np.any(lower == np.inf)
                           or np.any(upper == -np.inf))


class RealTimeIteration:
    """``ITERATIONS`` SQP iterations of the NLP ``min f(w, p) s.t. lbx <= w <= ubx, lbg <= g(w, p) <= ubg`` with
    full steps (``step``); one of them (``iterate``):

    From the iterate w and the multipliers (lam_x, lam_g), with H = hess_w (f + lam_g' g) convexified by
    ``eigen_clip`` on its structurally nonzero rows and columns (the others, the slacks', get the margin):

        min_dw  1/2 dw' H dw + grad f' dw   s.t.  lbx - w <= dw <= ubx - w,  lbg - g <= J_g dw <= ubg - g

    and the new iterate w + dw with the QP's multipliers.  Two casadi functions, which ``mpc_codegen`` emits as C
    (each named after ``name``): ``linearise(w, p, lam_g) -> (H, grad f, J_g, lbx - w, ubx - w, lbg - g, ubg - g)``
    and the conic ``qp``; built from the same NLP they are the same functions whatever the name.
    The QP starts cold: DAQP takes no initial guess, so the only memory between samples is (w, lam_x, lam_g).
    """

    def __init__(self, nlp: dict, lbx, ubx, lbg, ubg, name: str = "mpc"):
        w, p, f, g = nlp["x"], nlp["p"], nlp["f"], nlp["g"]
        lam = ca.SX.sym("lam_g", g.numel())
        hessian = ca.hessian(f + ca.dot(lam, g), w)[0]
        curved = sorted(set(hessian.sparsity().get_col()))
        flat = ca.DM([0.0 if i in curved else CLIP_MARGIN for i in range(w.numel())])
        clip = eigen_clip(len(curved))
        derivatives = ca.Function("derivatives", [w, p, lam],
                                  [hessian[curved, curved], ca.gradient(f, w), g, ca.jacobian(g, w)])
        W, P, L = ca.MX.sym("w", w.numel()), ca.MX.sym("p", p.numel()), ca.MX.sym("lam_g", g.numel())
        Hc, grad, gw, J = derivatives(W, P, L)
        H = ca.MX(ca.diag(flat))
        H[curved, curved] = clip(ca.densify(Hc))
        self.linearise = ca.Function(
            f"{name}_linearise", [W, P, L],
            [H, grad, J, ca.DM(lbx) - W, ca.DM(ubx) - W, ca.DM(lbg) - gw, ca.DM(ubg) - gw],
            ["w", "p", "lam_g"], ["h", "g", "a", "lbx", "ubx", "lba", "uba"])
        self.qp = ca.conic(f"{name}_qp", QP_SOLVER, {"h": H.sparsity(), "a": J.sparsity()}, {"error_on_fail": False})

    def iterate(self, w, p, lam_x, lam_g):
        """One SQP iteration: (w + dw, lam_x, lam_g, status), the new iterate and the QP's multipliers, or the
        inputs unchanged with the status of a failure (``RTI_QP_FAILED``, ``RTI_EVALUATION_FAILED``)."""
        try:
            qp = self.linearise(w=w, p=p, lam_g=lam_g)
        except RuntimeError:  # an evaluation error of casadi's
            return w, lam_x, lam_g, RTI_EVALUATION_FAILED
        if not well_posed({k: np.asarray(v) for k, v in qp.items()}):
            return w, lam_x, lam_g, RTI_EVALUATION_FAILED
        sol = self.qp(**qp, lam_x0=lam_x, lam_a0=lam_g)
        if not self.qp.stats()["success"]:
            return w, lam_x, lam_g, RTI_QP_FAILED
        new = (w + np.asarray(sol["x"]).ravel(), np.asarray(sol["lam_x"]).ravel(), np.asarray(sol["lam_a"]).ravel())
        if not all(np.all(np.isfinite(v)) for v in new):
            return w, lam_x, lam_g, RTI_EVALUATION_FAILED
        return (*new, RTI_OK)

    def step(self, w, p, lam_x, lam_g):
        """``ITERATIONS`` iterations from (w, lam_x, lam_g) at p: the last iterate, or on a failure the inputs
        unchanged with its status."""
        w1, lam_x1, lam_g1 = w, lam_x, lam_g
        for _ in range(ITERATIONS):
            w1, lam_x1, lam_g1, status = self.iterate(w1, p, lam_x1, lam_g1)
            if status != RTI_OK:
                return w, lam_x, lam_g, status
        return w1, lam_x1, lam_g1, RTI_OK


def _solver_settings(design_mpc: dict, solver: str | None) -> tuple[str, float]:
    """(solver, wall-clock budget in s, 0 = none) of a design's ``mpc`` record; ``solver`` overrides it.  A design
    document written before these fields existed used IPOPT with no budget."""
    name = solver or design_mpc.get("solver", "ipopt")
    if name not in SOLVERS:
        raise ValueError(f"unknown MPC solver {name!r}; expected one of {', '.join(SOLVERS)}")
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
        self._lbx, self._ubx = np.asarray(lbx, float), np.asarray(ubx, float)
        self._lbg, self._ubg = np.asarray(lbg, float), np.asarray(ubg, float)
        if self.solver == "rti":
            self.rti = RealTimeIteration(self.nlp, self._lbx, self._ubx, self._lbg, self._ubg)
        else:
            self._ipopt = ca.nlpsol("mpc", "ipopt", self.nlp, _IPOPT)
        self._trajectory = ca.Function("traj", [w, p], extra)
        self.reset()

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

    def _solve_ipopt(self, p):
        sol = self._ipopt(x0=self._x0, p=p, lbx=self._lbx, ubx=self._ubx, lbg=self._lbg, ubg=self._ubg,
                          lam_x0=self._lam_x, lam_g0=self._lam_g)
        status = self._ipopt.stats()["return_status"]
        w, lam_x, lam_g = (np.asarray(sol[k]).ravel() for k in ("x", "lam_x", "lam_g"))
        finite = all(np.all(np.isfinite(v)) for v in (w, lam_x, lam_g))
        return w, lam_x, lam_g, status, status in _IPOPT_OK and finite

    def _run(self, p):
        """One solve from the warm start: (w, status, success, wall time); w is finite."""
        t0 = time.perf_counter()
        if self.solver == "rti":
            w, lam_x, lam_g, status = self.rti.step(self._x0, p, self._lam_x, self._lam_g)
            success = status == RTI_OK
        else:
            w, lam_x, lam_g, status, success = self._solve_ipopt(p)
        elapsed = time.perf_counter() - t0
        if success and self.time_budget_s > 0.0 and elapsed > self.time_budget_s:
            status, success = TIME_BUDGET_EXCEEDED, False
        if success:
            self._x0, self._lam_x, self._lam_g = w, lam_x, lam_g
        else:
            self.reset()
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

"""LMI designs of the state feedback: Lemma 2, eqs. (19)-(22), and the polytopic design of the corrected variant.

Both are solved with cvxpy (Clarabel first, SCS as fallback); each solution is re-checked with numpy and the
check is returned with it (every inequality with its value, bound and margin, and ``passed``), so a design that
only "solved" numerically is never taken on trust: ``design.design`` refuses a design whose check fails.
"""

from __future__ import annotations

import time

import cvxpy as cp
import numpy as np


class LMIInfeasibleError(RuntimeError):
    """The named LMI has no solution (or the solvers failed on it)."""


SOLVERS = ("CLARABEL", "SCS")
#: Tolerances of the a-posteriori checks: the largest eigenvalue of a matrix that must be negative semidefinite
#: may reach EIG_TOL times the matrix's scale; a bound of the corrected E_f may be exceeded by BOUND_TOL; R1, R2
#: of (21) may reach -R_TOL.
EIG_TOL = 1e-6
BOUND_TOL = 1e-6
R_TOL = 1e-9


def _solve(problem: cp.Problem, name: str) -> tuple[str, str, float]:
    """Solve with the first solver that succeeds; return (solver, status, seconds)."""
    errors = []
    for solver in SOLVERS:
        t0 = time.perf_counter()
        try:
            problem.solve(solver=solver)
        except cp.error.SolverError as exc:
            errors.append(f"{solver}: {exc}")
            continue
        elapsed = time.perf_counter() - t0
        if problem.status in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE):
            return solver, problem.status, elapsed
        errors.append(f"{solver}: {problem.status}")
    raise LMIInfeasibleError(f"{name} is infeasible or unsolved ({'; '.join(errors)})")


def _check(*entries) -> dict:
    """The a-posteriori check from ``(name, value, relation, bound)`` entries, relation one of "<=", ">=", ">".

    Returns ``{name: value, ..., "inequalities": [...], "passed": bool}``; each inequality records its value,
    relation, bound, ``margin`` (how far inside the bound the value lies, negative when it fails) and ``holds``.
    """
    check = {name: value for name, value, _, _ in entries}
    rows = []
    for name, value, relation, bound in entries:
        margin = bound - value if relation == "<=" else value - bound
        holds = bool(margin > 0) if relation == ">" else bool(margin >= 0)  # False for NaN
        rows.append({"name": name, "value": value, "relation": relation, "bound": bound, "margin": margin,
                     "holds": holds})
    check["inequalities"] = rows
    check["passed"] = all(r["holds"] for r in rows)
    return check


def _he(M):
    return M + M.T


def _diag_var(n: int, name: str, nonneg: bool = False):
    v = cp.Variable(n, name=name, nonneg=nonneg)
    return v, cp.diag(v)


def lemma2(A0c: np.ndarray, A1c: np.ndarray, A2c: np.ndarray, Bc: np.ndarray, gains=None, margin: float = 1.0,
           x_cap: float = 1e4) -> dict:
    """Solve the LMIs (20)-(21) of Lemma 2 for the interval predictor (17) and return gains, P_l and beta (22).

    min{Q1, Q2} and min{R1, R2} of (21) (elementwise, the matrices are diagonal) are made convex with auxiliary
    diagonal matrices M_Q <= Q1, Q2 and M_R <= R1, R2.  The LMIs are homogeneous, so the strict (21) is imposed with
    a unit margin and the scale is fixed by X_l <= x_cap I.  With ``gains = (K0, K1, K2)`` the gains are fixed
    (Y_l = K_l X_l, still linear in X_l) and only a certificate is sought, as for the published gains.
    """
    n = A0c.shape[0]
    x = [_diag_var(n, f"X{l}") for l in range(3)]
    X = [m for _, m in x]
    q = [_diag_var(n, f"Q{l}") for l in range(3)]
    Q = [m for _, m in q]
    _, R0 = _diag_var(n, "R0")
    r1, R1 = _diag_var(n, "R1", nonneg=True)
    r2, R2 = _diag_var(n, "R2", nonneg=True)
    mq, MQ = _diag_var(n, "MQ")
    mr, MR = _diag_var(n, "MR")
    if gains is None:
        Y = [cp.Variable((Bc.shape[1], n), name=f"Y{l}") for l in range(3)]
    else:
        Y = [np.asarray(K) @ Xl for K, Xl in zip(gains, X)]
    S0 = A0c @ X[0] + Bc @ Y[0]
    S1 = A1c @ X[1] + Bc @ Y[1]
    S2 = A2c @ X[2] + Bc @ Y[2]
    O11 = _he(S0) + Q[0]
    O12 = S1 + S0.T + R1
    O13 = S2 - S0.T - R2
    O22 = _he(S1) + Q[1]
    O23 = S2 - S1.T + R0
    O33 = Q[2] - _he(S2)
    Omega = cp.bmat([[O11, O12, O13], [O12.T, O22, O23], [O13.T, O23.T, O33]])
    Omega = 0.5 * (Omega + Omega.T)
    cons = [Omega << 0, q[0][0] + mq + 2 * mr >= margin, mq <= q[1][0], mq <= q[2][0], mr <= r1, mr <= r2]
    for xv, _ in x:
        cons += [xv >= 1e-6 * x_cap, xv <= x_cap]
    problem = cp.Problem(cp.Minimize(0), cons)
    solver, status, elapsed = _solve(problem, "Lemma 2 LMIs (20)-(21)")

    Xv = [np.diag(xv.value) for xv, _ in x]
    Yv = [Yl.value if gains is None else np.asarray(K) @ Xl for Yl, K, Xl in
          zip(Y, gains if gains is not None else [None] * 3, Xv)]
    K = [np.asarray(Yl) @ np.linalg.inv(Xl) for Yl, Xl in zip(Yv, Xv)]
    Qv = [np.diag(qv.value) for qv, _ in q]
    R1v, R2v, R0v = np.diag(r1.value), np.diag(r2.value), R0.value
    Omega_v = _omega_numeric(A0c, A1c, A2c, Bc, Xv, Yv, Qv, R0v, R1v, R2v)
    cond21 = Qv[0] + np.minimum(Qv[1], Qv[2]) + 2 * np.minimum(R1v, R2v)
    P = [np.linalg.inv(Xl) for Xl in Xv]
    Qbar = [Pl @ Ql @ Pl for Pl, Ql in zip(P, Qv)]
    Rbar1, Rbar2 = P[1] @ R1v @ P[1], P[2] @ R2v @ P[2]
    Phi = Qbar[0] + np.minimum(Qbar[1], Qbar[2]) + 2 * np.minimum(Rbar1, Rbar2)
    Psum = P[0] + np.maximum(P[1], 0) + np.maximum(P[2], 0)
    beta = float(np.min(np.linalg.eigvals(Phi @ np.linalg.inv(Psum)).real))
    check = _check(
        ("omega_max_eig", float(np.linalg.eigvalsh(Omega_v).max()), "<=",
         EIG_TOL * max(1.0, float(np.abs(Omega_v).max()))),
        ("cond21_min_eig", float(np.diag(cond21).min()), ">", 0.0),
        ("X_min_eig", float(min(np.diag(Xl).min() for Xl in Xv)), ">", 0.0),
        ("R12_min", float(min(np.diag(R1v).min(), np.diag(R2v).min())), ">=", -R_TOL),
    )
    return {
        "solver": solver, "status": status, "solve_time_s": elapsed, "K": [k.tolist() for k in K],
        "P": [np.diag(Pl).tolist() for Pl in P], "beta": beta, "check": check,
        "E_f_empty": bool(beta <= 0.0),
    }


def _omega_numeric(A0c, A1c, A2c, Bc, X, Y, Q, R0, R1, R2) -> np.ndarray:
    S0, S1, S2 = A0c @ X[0] + Bc @ Y[0], A1c @ X[1] + Bc @ Y[1], A2c @ X[2] + Bc @ Y[2]
    O11, O12, O13 = S0 + S0.T + Q[0], S1 + S0.T + R1, S2 - S0.T - R2
    O22, O23, O33 = S1 + S1.T + Q[1], S2 - S1.T + R0, Q[2] - S2 - S2.T
    Om = np.block([[O11, O12, O13], [O12.T, O22, O23], [O13.T, O23.T, O33]])
    return 0.5 * (Om + Om.T)


def polytopic_feedback(vertex_matrices, B: np.ndarray, decay: float, input_bounds, state_bounds,
                       norm_bounds=()) -> dict:
    """Correction 5: u0 = K e with V = e' P e, V' <= -decay V on every vertex of the sliding dynamics (16), and
    E_f = {e' P e <= 1} inside the given limits.

    LMIs (Q = P^-1, Y = K Q): He(A_j Q + B Y) + decay Q <= 0 for each vertex; |K_i e| <= c_i on E_f as
    [[c_i^2, Y_i], [Y_i', Q]] >= 0; |h' e| <= b as h' Q h <= b^2; ||H e|| <= b as H Q H' <= b^2 I.  The largest such
    E_f (max log det Q) is taken.
    """
    n, m = B.shape
    Qv = cp.Variable((n, n), symmetric=True, name="Q")
    Yv = cp.Variable((m, n), name="Y")
    cons = [Qv >> 1e-6 * np.eye(n)]
    for A in vertex_matrices:
        cons.append(_he(A @ Qv + B @ Yv) + decay * Qv << 0)
    for i, c in input_bounds:
        row = Yv[i:i + 1, :]
        cons.append(cp.bmat([[np.array([[c * c]]), row], [row.T, Qv]]) >> 0)
    for h, b in state_bounds:
        h = np.asarray(h, dtype=float)
        cons.append(h @ Qv @ h <= b * b)
    for H, b in norm_bounds:
        H = np.asarray(H, dtype=float)
        M = H @ Qv @ H.T
        cons.append(0.5 * (M + M.T) << b * b * np.eye(H.shape[0]))
    problem = cp.Problem(cp.Maximize(cp.log_det(Qv)), cons)
    solver, status, elapsed = _solve(problem, "polytopic state-feedback LMIs (correction 5)")
    Qn, Yn = Qv.value, Yv.value
    P = np.linalg.inv(Qn)
    P = 0.5 * (P + P.T)
    K = Yn @ P
    lyap = [float(np.linalg.eigvalsh(_he(P @ (A + B @ K)) + decay * P).max()) for A in vertex_matrices]
    Qs = np.linalg.inv(P)
    inputs = [float(np.sqrt(K[i] @ Qs @ K[i]) - c) for i, c in input_bounds]
    states = [float(np.sqrt(np.asarray(h) @ Qs @ np.asarray(h)) - b) for h, b in state_bounds]
    norms = [float(np.sqrt(np.linalg.eigvalsh(np.asarray(H) @ Qs @ np.asarray(H).T).max()) - b)
             for H, b in norm_bounds]
    entries = [("lyapunov_max_eig", max(lyap), "<=", EIG_TOL * max(1.0, float(np.abs(P).max()))),
               ("P_min_eig", float(np.linalg.eigvalsh(P).min()), ">", 0.0)]
    if inputs:
        entries.append(("input_bound_slack_max", max(inputs), "<=", BOUND_TOL))
    if states or norms:
        entries.append(("state_bound_slack_max", max(states + norms), "<=", BOUND_TOL))
    check = _check(*entries)
    return {"solver": solver, "status": status, "solve_time_s": elapsed, "K": K.tolist(), "P": P.tolist(),
            "beta": decay, "check": check, "E_f_empty": False}

"""Integral sliding-mode control, eqs. (11)-(14), and the numbers of Lemma 1."""

from __future__ import annotations

import math


def lemma1(d_max: float, v_max: float, omega_max: float, A_max: float, workspace_x, workspace_y,
           v_d_max: float, omega_d_max: float, gamma: float, F_max: float | None = None) -> dict:
    """The bounds of Lemma 1 and its verdict.

    F_max = d_max sqrt(v_max^2 + w_max^2); e_max = sqrt(pi^2 + 2 xy^2) with xy from (7); the input budget of (8)
    tau_max = ||(wbar_d + w_max, vbar_d + v_max)||; u1_max = 1.1 (F_max + A_max e_max), the paper's rule after
    Lemma 1.  Lemma 1 holds when 0 < gamma <= u1_max - F_max - A_max e_max and u1_max < tau_max (some effort must
    be left for u0, u0_max + u1_max <= tau_max).  ``F_max`` overrides the computed value (published numbers).
    """
    if F_max is None:
        F_max = d_max * math.hypot(v_max, omega_max)
    xy = (workspace_x[1] - workspace_x[0]) + (workspace_y[1] - workspace_y[0])
    e_max = math.sqrt(math.pi ** 2 + 2.0 * xy ** 2)
    tau1, tau2 = omega_d_max + omega_max, v_d_max + v_max
    tau_max = math.hypot(tau1, tau2)
    u1_max = 1.1 * (F_max + A_max * e_max)
    required = gamma + F_max + A_max * e_max
    gamma_room = u1_max - F_max - A_max * e_max
    holds = bool(0.0 < gamma <= gamma_room and u1_max < tau_max)
    return {
        "F_max": F_max,
        "A_max": A_max,
        "xy_bar": xy,
        "e_max": e_max,
        "tau1_bar": tau1,
        "tau2_bar": tau2,
        "tau_max": tau_max,
        "u1_max": u1_max,
        "u0_max": tau_max - u1_max,
        "gamma": gamma,
        "zeta_required_at_e_max": required,
        "lemma1_holds": holds,
        "lemma1_reason": (
            "holds" if holds else
            f"u1_max = 1.1 (F_max + A_max e_max) = {u1_max:.4g} exceeds the input budget tau_max = {tau_max:.4g}"
            if u1_max >= tau_max else f"gamma = {gamma:g} exceeds u1_max - F_max - A_max e_max = {gamma_room:.4g}"
        ),
    }

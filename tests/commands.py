"""The law's command written out for the tests, from the paper's equations and the design's gains (not from
``fmu_src.law``): errors (2), sliding variable (11), state feedback (19) or u0 = K e (correction 5), the ISMC term
(13) with the gain (14) or the gain of correction 6, inverted through (5).  ``LawOracle`` follows a closed loop
step by step beside the law; ``assert_clipped`` checks the clipping to V x W together with its flags."""

from __future__ import annotations

import math

import numpy as np

from fmu_src.law import FEEDBACK


def unclamped_command(reference, e1: float, u0, u1) -> tuple[float, float]:
    """(v, omega) of (5b), (5a) before clipping: v = v_d cos(e1) - tau2, omega = w_d - tau1, tau = u0 + u1 (10)."""
    return reference[3] * math.cos(e1) - (u0[1] + u1[1]), reference[4] - (u0[0] + u1[0])


def assert_clipped(v: float, omega: float, reference, diag, v_set, omega_set) -> None:
    """(v, omega) is the unclamped command of the step's own u0 and u1 clipped to V x W, and the flags
    saturated_v / saturated_omega say exactly where the clipping acted."""
    raw_v, raw_w = unclamped_command(reference, diag.e[0], diag.u0, diag.u1)
    (vlo, vhi), (wlo, whi) = v_set, omega_set
    assert (v, omega) == (min(max(raw_v, vlo), vhi), min(max(raw_w, wlo), whi)), (raw_v, raw_w, v, omega)
    assert diag.saturated_v == (not vlo <= raw_v <= vhi) and diag.saturated_omega == (not wlo <= raw_w <= whi)


class LawOracle:
    """The law of ``design`` recomputed beside a closed loop: ``check(pose, reference, dt, v, omega, diag)`` after
    each ``law.step`` compares the step's errors, u0 in feedback mode, sliding variable and u1 with values computed
    here, then advances this oracle's own integral of (11)."""

    def __init__(self, design):
        self.corrected = design.variant == "corrected"
        self.A0 = np.array(design.polytope["A0"], float)
        self.K = np.array(design.lmi["K"], float)  # K (2 x 3), or K0, K1, K2 of (19) (3 x 2 x 6)
        ism = design.ismc
        self.gamma = float(ism["gamma"])
        if self.corrected:
            self.d_max, self.phi_min = float(design.limits["d_max"]), float(ism["boundary_layer_min"])
        else:
            self.F_max, self.A_max = float(ism["F_max"]), float(ism["A_max"])
        self.e0 = None
        self.integral = np.zeros(2)
        self.previous = (0.0, 0.0)  # (v, omega) of the previous step: zero before the first
        self.held = None  # u0 of the last MPC instant

    def errors(self, pose, reference) -> np.ndarray:
        """e of (2); e1 wrapped to [-pi, pi) in the corrected variant (correction 2; the law's (-pi, pi] differs only
        at pi itself)."""
        x, y, theta = pose
        e1 = reference[2] - theta
        if self.corrected:
            e1 = (e1 + math.pi) % (2 * math.pi) - math.pi
        dx, dy = reference[0] - x, reference[1] - y
        return np.array([e1, math.cos(theta) * dx + math.sin(theta) * dy, math.cos(theta) * dy - math.sin(theta) * dx])

    def feedback(self, e, z) -> np.ndarray:
        """u0 = K e (correction 5) or u0 = K0 z + K1 z+ + K2 z- of (19) on the predictor's z."""
        if self.corrected:
            return self.K @ e
        z = np.array(z, float)
        return self.K[0] @ z + self.K[1] @ np.maximum(z, 0.0) + self.K[2] @ np.maximum(-z, 0.0)

    def ismc(self, e, s, dt) -> np.ndarray:
        """u1 = -zeta s / ||s|| (13) with zeta of (14), or correction 6: the gain from the previous command over a
        boundary layer, u1 = -zeta s / max(||s||, phi_min, zeta dt)."""
        norm = float(np.linalg.norm(s))
        if self.corrected:
            v, w = self.previous
            zeta = self.gamma + self.d_max * math.hypot(w, v) + (1.0 + self.d_max) * abs(w) * abs(e[2])
            return -zeta * s / max(norm, self.phi_min, zeta * dt)
        zeta = self.gamma + self.F_max + self.A_max * float(np.linalg.norm(e))
        return np.zeros(2) if norm == 0.0 else -zeta * s / norm

    def check(self, pose, reference, dt, v, omega, diag) -> None:
        """Compare one step of the law (its inputs, its command and its ``Diagnostics``) with this oracle's values."""
        e = self.errors(pose, reference)
        if self.e0 is None:
            self.e0 = e
        np.testing.assert_allclose(diag.e, e, rtol=0, atol=1e-12)
        if diag.mode == FEEDBACK:
            u0 = self.feedback(e, diag.z)
        else:  # the MPC's first control, solved at an MPC instant and held until the next one
            if not diag.mpc_solved_now:
                assert tuple(diag.u0) == self.held
            u0 = np.array(self.held if not diag.mpc_solved_now else diag.u0)
            self.held = tuple(diag.u0)
        np.testing.assert_allclose(diag.u0, u0, rtol=1e-9, atol=1e-9)
        s = e[:2] - self.e0[:2] - self.integral  # (11) with G = B' = [I 0]
        np.testing.assert_allclose(diag.s, s, rtol=1e-9, atol=1e-9)
        np.testing.assert_allclose(diag.u1, self.ismc(e, s, dt), rtol=1e-9, atol=1e-9)
        self.integral = self.integral + dt * (self.A0[:2] @ e + u0)
        self.previous = (v, omega)

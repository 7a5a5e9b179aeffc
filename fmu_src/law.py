"""The run-time control law tau = u0 + u1 (10): errors (2), ISMC (11)-(14), interval predictor (17), switching
(18) between the MPC and the state feedback (19), inverted through (5) to the robot commands (v, w).

Only numpy and casadi are needed here; every number comes from a ``Design``.  One ``ControlLaw`` serves all three
variants; the variant selects the equations where the paper and the corrected variant differ.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .design_document import Design
from .errors import tracking_errors
from .mpc import IntervalMPC, SlidingMPC

FEEDBACK, MPC = 0, 1
MPC_STATUS_CODES = {"none": 0, "solved": 1, "failed": 2, "infeasible_empty_terminal_set": 3}


class LawInputError(ValueError):
    """A non-finite or otherwise unusable input to the law; the message names it."""


#: Names of the law's diagnostic signals, in the order of ``Diagnostics.values()`` (the controller FMU's outputs).
DIAGNOSTIC_NAMES = (
    "e1", "e2", "e3", "s_norm", "u0_1", "u0_2", "u1_1", "u1_2", "zeta", "mode", "V_z", "mpc_status",
    "mpc_solve_time", "mpc_calls", "mpc_failures", "saturated_v", "saturated_omega",
    "z_lower_1", "z_lower_2", "z_lower_3", "z_upper_1", "z_upper_2", "z_upper_3", "included",
)


@dataclass(slots=True)
class Diagnostics:
    """What the law computed at one step (units: rad, m, rad/s, m/s)."""

    e: tuple
    s: tuple
    u0: tuple
    u1: tuple
    zeta: float
    z: tuple
    V_z: float
    mode: int
    mpc_status: int
    mpc_solve_time: float
    mpc_solved_now: bool
    mpc_calls: int
    mpc_failures: int
    saturated_v: bool
    saturated_omega: bool
    included: bool

    @property
    def s_norm(self) -> float:
        return math.hypot(self.s[0], self.s[1])

    def values(self) -> tuple:
        """The signals named by ``DIAGNOSTIC_NAMES``, as numbers."""
        e, u0, u1, z = self.e, self.u0, self.u1, self.z
        return (e[0], e[1], e[2], math.hypot(self.s[0], self.s[1]), u0[0], u0[1], u1[0], u1[1], self.zeta,
                self.mode, self.V_z, self.mpc_status, self.mpc_solve_time, self.mpc_calls, self.mpc_failures,
                int(self.saturated_v), int(self.saturated_omega), z[0], z[1], z[2], z[3], z[4], z[5],
                int(self.included))


def _pos(x: float) -> float:
    return x if x > 0.0 else 0.0


class ControlLaw:
    """Run-time law for one design.  ``step(t, pose, reference)`` returns (v, omega, Diagnostics)."""

    def __init__(self, design: Design):
        self.design = design
        self.variant = design.variant
        self.corrected = design.variant == "corrected"
        lim = design.limits
        self.v_lo, self.v_hi = lim["v"]
        self.w_lo, self.w_hi = lim["omega"]
        self.d_max = float(lim["d_max"])
        ism = design.ismc
        self.gamma = float(ism["gamma"])
        self.F_max, self.A_max = float(ism["F_max"]), float(ism["A_max"])
        self.phi_min = float(ism.get("boundary_layer_min", 0.0))
        self.A0 = [list(map(float, row)) for row in design.polytope["A0"]]
        self.h = float(design.mpc["application_time"])
        sw = design.switching
        self.threshold = sw["threshold"]
        if self.corrected:
            self.K = [list(map(float, r)) for r in design.lmi["K"]]
            self.P = [list(map(float, r)) for r in design.lmi["P"]]
            self._pred_rows = self._sparse_rows(self.A0, design.predictor["A_tilde"])
            self.mpc = SlidingMPC(design.mpc, design.lmi["P"], lim)
        else:
            pr = design.predictor
            self._A0c, self._A1c, self._A2c, self._Bc = (np.asarray(pr[k], float) for k in ("A0c", "A1c", "A2c", "Bc"))
            self.Kp = [np.asarray(k, float) for k in design.lmi["K"]]
            self.Pp = [np.asarray(p, float) for p in design.lmi["P"]]
            self.mpc = None if sw["empty"] else IntervalMPC(design.mpc, pr, design.lmi["P"], self.threshold)
        self.reset()

    # ------------------------------------------------------------------ state
    def reset(self) -> None:
        """Back to the state before the first step."""
        self.started = False
        self.e0 = (0.0, 0.0, 0.0)
        self.integral = [0.0, 0.0]                 # int_0^t G [A0 e + B u0], eq. (11)
        self.z = list(map(float, self.design.z0["lower"] + self.design.z0["upper"]))
        self.mode = MPC
        self.u0_hold = (0.0, 0.0)
        self.next_switch_time = 0.0
        self.prev_command = (0.0, 0.0)             # (v, omega) applied at the previous step
        self.mpc_status = MPC_STATUS_CODES["none"]
        self.mpc_solve_time = 0.0
        self.last_time = None
        self.counters = {"steps": 0, "mpc_calls": 0, "mpc_failures": 0, "mpc_solve_times": [],
                         "included": 0, "inclusion_checked": 0, "saturated_v": 0, "saturated_omega": 0}
        if self.mpc is not None:
            self.mpc.reset()

    def internal_state(self) -> dict:
        """Everything the law remembers between steps (for FMU get/set/serialise state)."""
        st = {
            "started": self.started, "e0": list(self.e0), "integral": list(self.integral), "z": list(self.z),
            "mode": self.mode, "u0_hold": list(self.u0_hold), "next_switch_time": self.next_switch_time,
            "prev_command": list(self.prev_command), "mpc_status": self.mpc_status,
            "mpc_solve_time": self.mpc_solve_time, "last_time": self.last_time,
            "counters": {k: (list(v) if isinstance(v, list) else v) for k, v in self.counters.items()},
        }
        if self.mpc is not None:
            st["mpc_warm_start"] = self.mpc.warm_start()
        return st

    def restore_internal_state(self, st: dict) -> None:
        self.started = bool(st["started"])
        self.e0 = tuple(st["e0"])
        self.integral = list(st["integral"])
        self.z = list(st["z"])
        self.mode = int(st["mode"])
        self.u0_hold = tuple(st["u0_hold"])
        self.next_switch_time = float(st["next_switch_time"])
        self.prev_command = tuple(st["prev_command"])
        self.mpc_status = int(st["mpc_status"])
        self.mpc_solve_time = float(st["mpc_solve_time"])
        self.last_time = st["last_time"]
        self.counters = {k: (list(v) if isinstance(v, list) else v) for k, v in st["counters"].items()}
        if self.mpc is not None and "mpc_warm_start" in st:
            self.mpc.set_warm_start(st["mpc_warm_start"])

    # ------------------------------------------------------------------ pieces of the law
    def errors(self, pose, ref) -> tuple[float, float, float]:
        """e of eq. (2); the corrected variant wraps e1 to (-pi, pi]."""
        return tracking_errors(pose, ref, self.corrected)

    def lyapunov(self, e) -> float:
        """V_z: z'P0 z + z'P1 z+ - z'P2 z- on the predictor (22), or e'P e (corrected)."""
        if self.corrected:
            (p11, p12, p13), (_, p22, p23), (_, _, p33) = self.P
            e1, e2, e3 = e
            return p11 * e1 * e1 + p22 * e2 * e2 + p33 * e3 * e3 + 2.0 * (p12 * e1 * e2 + p13 * e1 * e3 + p23 * e2 * e3)
        z = np.asarray(self.z)
        P0, P1, P2 = self.Pp
        return float(np.dot(P0 * z, z) + np.dot(P1 * z, np.maximum(z, 0)) - np.dot(P2 * z, np.maximum(-z, 0)))

    def _feedback(self, e) -> tuple[float, float]:
        if self.corrected:
            K = self.K
            return (K[0][0] * e[0] + K[0][1] * e[1] + K[0][2] * e[2], K[1][0] * e[0] + K[1][1] * e[1] + K[1][2] * e[2])
        z = np.asarray(self.z)
        u = self.Kp[0] @ z + self.Kp[1] @ np.maximum(z, 0) + self.Kp[2] @ np.maximum(-z, 0)
        return (float(u[0]), float(u[1]))

    def _ismc(self, e, s) -> tuple[tuple[float, float], float]:
        """u1 of (13) with gain (14), or the corrected gain with a boundary layer (correction 6)."""
        sn = math.hypot(s[0], s[1])
        if self.corrected:
            v, w = self.prev_command
            zeta = self.gamma + self.d_max * math.hypot(w, v) + (1.0 + self.d_max) * abs(w) * abs(e[2])
            den = max(sn, self.phi_min, zeta * self._dt)
        else:
            zeta = self.gamma + self.F_max + self.A_max * math.sqrt(e[0] ** 2 + e[1] ** 2 + e[2] ** 2)
            if sn == 0.0:
                return (0.0, 0.0), zeta
            den = sn
        return (-zeta * s[0] / den, -zeta * s[1] / den), zeta

    @staticmethod
    def _sparse_rows(A0, At) -> list:
        """Per row i, the non-zero (j, a) of A0 and, for each vertex, of A~_j: the predictor's work list."""
        rows = []
        for i in range(3):
            base = [(j, float(A0[i][j])) for j in range(3) if A0[i][j] != 0.0]
            verts = [[(j, float(M[i][j])) for j in range(3) if M[i][j] != 0.0] for M in At]
            rows.append((base, verts if any(verts) else []))
        return rows

    def _advance_predictor(self, u0, dt: float) -> None:
        """One Euler step of the interval predictor: (17), or correction 4 (max over the vertices)."""
        z = self.z
        if self.corrected:
            lo, hi = z[:3], z[3:]
            new = [0.0] * 6
            for i, (base, verts) in enumerate(self._pred_rows):
                up = sum(a * (hi[j] if a > 0 else lo[j]) for j, a in base)
                dn = sum(a * (lo[j] if a > 0 else hi[j]) for j, a in base)
                if verts:
                    up += max(sum(m * (hi[j] if m > 0 else lo[j]) for j, m in v) for v in verts)
                    dn += min(sum(m * (lo[j] if m > 0 else hi[j]) for j, m in v) for v in verts)
                bu = u0[i] if i < 2 else 0.0
                new[i] = lo[i] + dt * (dn + bu)
                new[i + 3] = hi[i] + dt * (up + bu)
            self.z = new
        else:
            zz = np.asarray(z)
            dz = self._A0c @ zz + self._A1c @ np.maximum(zz, 0) + self._A2c @ np.maximum(-zz, 0) + self._Bc @ np.asarray(u0)
            self.z = np.clip(zz + dt * dz, -1e150, 1e150).tolist()

    # ------------------------------------------------------------------ the step
    def step(self, t: float, pose, reference, dt: float):
        """Compute (v, omega) at time t from the measured pose and the reference (x_d, y_d, theta_d, v_d, w_d),
        held over [t, t + dt); advance the integrators to t + dt.  Returns (v, omega, Diagnostics)."""
        if len(pose) != 3:
            raise LawInputError(f"pose must be (x, y, theta), got {len(pose)} values")
        if len(reference) != 5:
            raise LawInputError(f"reference must be (x_d, y_d, theta_d, v_d, omega_d), got {len(reference)} values")
        vals = (t, dt, *pose, *reference)
        for name, val in zip(("t", "dt", "x", "y", "theta", "x_d", "y_d", "theta_d", "v_d", "omega_d"), vals):
            if not math.isfinite(val):
                raise LawInputError(f"{name} must be finite, got {val!r}")
        if not dt > 0.0:
            raise LawInputError(f"dt must be > 0, got {dt!r}")
        self._dt = dt
        e = self.errors(pose, reference)
        if not self.started:
            self.started = True
            self.e0 = e
            self.next_switch_time = t
        e0, I, A0 = self.e0, self.integral, self.A0
        s = (e[0] - e0[0] - I[0], e[1] - e0[1] - I[1])

        solved_now = False
        if t >= self.next_switch_time - 1e-9:
            self.next_switch_time += self.h
            if self.corrected:
                self._reinitialise_predictor(e, s)
            V = self.lyapunov(e)
            inside = self.threshold is not None and V <= self.threshold
            if inside:
                self.mode = FEEDBACK
            else:
                self.mode = MPC
                solved_now = True
                self._solve_mpc(e, reference)
        u0 = self._feedback(e) if self.mode == FEEDBACK else self.u0_hold

        u1, zeta = self._ismc(e, s)
        tau1, tau2 = u0[0] + u1[0], u0[1] + u1[1]
        omega = reference[4] - tau1                   # (5a)
        v = reference[3] * math.cos(e[0]) - tau2      # (5b)
        sat_w, sat_v = not (self.w_lo <= omega <= self.w_hi), not (self.v_lo <= v <= self.v_hi)
        omega = min(max(omega, self.w_lo), self.w_hi)
        v = min(max(v, self.v_lo), self.v_hi)

        z_now = tuple(self.z)
        inc = all(z_now[i] - 1e-12 <= e[i] <= z_now[i + 3] + 1e-12 for i in range(3))
        c = self.counters
        c["steps"] += 1
        c["inclusion_checked"] += 1
        c["included"] += inc
        c["saturated_v"] += sat_v
        c["saturated_omega"] += sat_w
        diag = Diagnostics(e=e, s=s, u0=u0, u1=u1, zeta=zeta, z=z_now, V_z=self.lyapunov(e), mode=self.mode,
                           mpc_status=self.mpc_status, mpc_solve_time=self.mpc_solve_time, mpc_solved_now=solved_now,
                           mpc_calls=c["mpc_calls"], mpc_failures=c["mpc_failures"], saturated_v=sat_v, saturated_omega=sat_w, included=inc)

        # integrators to t + dt (explicit Euler, as the plant)
        I[0] += dt * (A0[0][0] * e[0] + A0[0][1] * e[1] + A0[0][2] * e[2] + u0[0])
        I[1] += dt * (A0[1][0] * e[0] + A0[1][1] * e[1] + A0[1][2] * e[2] + u0[1])
        self._advance_predictor(u0, dt)
        self.prev_command = (v, omega)
        self.last_time = t
        return v, omega, diag

    def _reinitialise_predictor(self, e, s) -> None:
        """Correction 4: restart the interval from the measured e, rows 1-2 widened by the sliding error."""
        wid = [abs(s[0]) + 2.0 * self.phi_min, abs(s[1]) + 2.0 * self.phi_min, 0.0]
        self.z = [e[i] - wid[i] for i in range(3)] + [e[i] + wid[i] for i in range(3)]

    def _solve_mpc(self, e, reference) -> None:
        c = self.counters
        if self.mpc is None:
            # (22) gives an empty E_f (beta <= 0): constraint c) of Problem 1 cannot be met
            c["mpc_calls"] += 1
            c["mpc_failures"] += 1
            self.mpc_status = MPC_STATUS_CODES["infeasible_empty_terminal_set"]
            self.mpc_solve_time = 0.0
            self.mode = FEEDBACK
            return
        res = self.mpc.solve(e, reference) if self.corrected else self.mpc.solve(self.z)
        c["mpc_calls"] += 1
        c["mpc_solve_times"].append(res.solve_time_s)
        self.mpc_solve_time = res.solve_time_s
        if res.success:
            self.mpc_status = MPC_STATUS_CODES["solved"]
            self.u0_hold = res.u0
            self.last_mpc_result = res
        else:
            c["mpc_failures"] += 1
            self.mpc_status = MPC_STATUS_CODES["failed"]
            self.mode = FEEDBACK

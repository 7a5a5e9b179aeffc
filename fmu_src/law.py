"""The run-time control law tau = u0 + u1 (10): errors (2), ISMC (11)-(14), interval predictor (17), switching
(18) between the MPC and the state feedback (19), inverted through (5) to the robot commands (v, w).

Only numpy and casadi are needed here; every number comes from a ``Design``.  One class per law, behind the
interface of ``ControlLaw``:

``ControlLaw``
    what both laws share: input checks, tracking errors (2), sliding variable (11) and its integral, switching timer
    (every h) and test (18) on V_z, MPC bookkeeping, inversion (5), clipping to V x W, diagnostics and counters.
``PaperLaw``
    variants ``paper`` and ``paper-published``: predictor (17) summed over the vertices, gain (14), state feedback
    (19) and V_z (22) on the predictor's z, Problem 1 (``IntervalMPC``), empty E_f.
``CorrectedLaw``
    variant ``corrected``, corrections 2-7 of the design notes: wrapped e1, max-over-vertices predictor
    re-initialised at each MPC instant, polytopic-LMI feedback u0 = K e, V = e'Pe, gain with a boundary layer, MPC
    on the sliding dynamics (``SlidingMPC``).

``ControlLaw(design)`` returns the law of ``design.variant`` (a ``PaperLaw`` or a ``CorrectedLaw``).
"""

from __future__ import annotations

import math
import reprlib
from collections.abc import Mapping, Set
from dataclasses import dataclass

import numpy as np

from .design_document import Design
from .errors import tracking_errors
from .interface import FEEDBACK, MPC, MPC_STATUS_CODES
from .mpc import IntervalMPC, MPCResult, SlidingMPC
from .reference import ReferenceSample


class LawInputError(ValueError):
    """A non-finite or otherwise unusable input to the law; the message names it."""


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
        return norm2(self.s[0], self.s[1])

    def values(self) -> tuple:
        """The signals named by ``fmu_src.interface.DIAGNOSTIC_NAMES`` (the controller FMU's outputs), in that
        order, as numbers."""
        e, u0, u1, z = self.e, self.u0, self.u1, self.z
        return (e[0], e[1], e[2], norm2(self.s[0], self.s[1]), u0[0], u0[1], u1[0], u1[1], self.zeta,
                self.mode, self.V_z, self.mpc_status, self.mpc_solve_time, self.mpc_calls, self.mpc_failures,
                int(self.saturated_v), int(self.saturated_omega), z[0], z[1], z[2], z[3], z[4], z[5],
                int(self.included))


def _floats(values) -> list:
    return [float(x) for x in values]


def norm2(a: float, b: float) -> float:
    """sqrt(a^2 + b^2) evaluated as written (scaled by max(|a|, |b|) above 1e150, where a^2 would overflow).

    Not ``math.hypot``: CPython's hypot has its own rounding (it differs from libm's in about 0.1 % of the
    arguments), and the native law (fmu_src/native/law.c) evaluates this same expression to the last bit."""
    m = max(abs(a), abs(b))
    if m > 1e150:
        a, b = a / m, b / m
        return m * math.sqrt(a * a + b * b)
    return math.sqrt(a * a + b * b)


def _sparse(M) -> list:
    """The rows of the matrix ``M`` as lists of their non-zero (j, M[i][j])."""
    return [[(j, float(a)) for j, a in enumerate(row) if a != 0.0] for row in M]


def _dot(row, x) -> float:
    """sum_j a_j x[j] over a row of ``_sparse``, added left to right from 0.0 (the order the native law uses;
    numpy's ``@`` and ``dot`` call BLAS kernels whose order and fused multiply-adds depend on the machine).
    Skipping the zero entries gives the same sum as the dense one: the terms are finite, so 0 * x only adds a
    zero."""
    acc = 0.0
    for j, a in row:
        acc += a * x[j]
    return acc


class ControlLaw:
    """Run-time law of one design: ``step(t, pose, reference, dt)`` returns (v, omega, Diagnostics).

    ``ControlLaw(design)`` returns an instance of the subclass implementing ``design.variant``.  This class holds
    what the laws share; a subclass provides the heading-error convention ``wrap_heading``, ``lyapunov`` (the V_z of
    the switching test (18)), ``feedback`` (u0 in feedback mode), ``ismc`` (u1 of (13) with its gain),
    ``advance_predictor`` (the interval predictor) and ``_solve_mpc``; its ``__init__`` sets ``self.mpc`` and ends
    with ``reset()``.

    Parameters
    ----------
    design : Design
        The offline design; ``limits``, ``polytope["A0"]``, ``mpc["application_time"]``, ``switching["threshold"]``
        and ``z0`` are read here, the rest by the subclass.
    """

    #: the design variants a subclass implements
    variants: tuple[str, ...] = ()
    #: whether e1 of (2) is wrapped to (-pi, pi]
    wrap_heading = False

    def __new__(cls, design: Design):
        if cls is ControlLaw:
            cls = _law_class(design.variant)
        return super().__new__(cls)

    def __init__(self, design: Design):
        if design.variant not in self.variants:
            raise ValueError(f"{type(self).__name__} implements the variants {', '.join(self.variants)}, "
                             f"not {design.variant!r}")
        self.design = design
        lim = design.limits
        self.v_lo, self.v_hi = lim["v"]
        self.w_lo, self.w_hi = lim["omega"]
        self.A0 = [list(map(float, row)) for row in design.polytope["A0"]]
        self.h = float(design.mpc["application_time"])
        self.threshold = design.switching["threshold"]
        self.mpc: IntervalMPC | SlidingMPC | None = None

    # ------------------------------------------------------------------ state
    def reset(self) -> None:
        """Back to the state before the first step; also empties ``solve_times``."""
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
        self.counters = {"mpc_calls": 0, "mpc_failures": 0}  # the diagnostics mpc_calls, mpc_failures
        #: wall time of every MPC solve since the last reset, in s: a measurement, not part of the state
        self.solve_times: list[float] = []
        if self.mpc is not None:
            self.mpc.reset()

    def internal_state(self) -> dict:
        """Everything the law remembers between steps (for FMU get/set/serialise state).

        Returns
        -------
        dict
            Plain JSON types only (dict, list, float, int, bool), no None, and a fixed shape for a given design:
            the same keys, list lengths and scalar types at every step.  ``mpc_warm_start`` is present when the
            law has an MPC.
        """
        st = {
            "started": self.started, "e0": _floats(self.e0), "integral": _floats(self.integral),
            "z": _floats(self.z), "mode": self.mode, "u0_hold": _floats(self.u0_hold),
            "next_switch_time": float(self.next_switch_time), "prev_command": _floats(self.prev_command),
            "mpc_status": self.mpc_status, "mpc_solve_time": float(self.mpc_solve_time),
            "counters": dict(self.counters),
        }
        if self.mpc is not None:
            st["mpc_warm_start"] = self.mpc.warm_start()
        return st

    def restore_internal_state(self, st: dict) -> None:
        """Restore what ``internal_state()`` returned (or its JSON round trip); the steps that follow are bit
        identical.  The structure is assumed checked against ``internal_state()``; ``solve_times`` is kept."""
        self.started = st["started"]
        self.e0 = tuple(st["e0"])
        self.integral = list(st["integral"])
        self.z = list(st["z"])
        self.mode = st["mode"]
        self.u0_hold = tuple(st["u0_hold"])
        self.next_switch_time = st["next_switch_time"]
        self.prev_command = tuple(st["prev_command"])
        self.mpc_status = st["mpc_status"]
        self.mpc_solve_time = st["mpc_solve_time"]
        self.counters = dict(st["counters"])
        if self.mpc is not None:
            self.mpc.set_warm_start(st["mpc_warm_start"])

    # ------------------------------------------------------------------ pieces of the law (subclasses)
    def errors(self, pose, ref) -> tuple[float, float, float]:
        """e of eq. (2), see ``fmu_src.errors.tracking_errors``; e1 wrapped if ``wrap_heading``."""
        return tracking_errors(pose, ref, self.wrap_heading)

    def lyapunov(self, e) -> float:
        """V_z of the switching test (18) at the measured error ``e``."""
        raise NotImplementedError

    def feedback(self, e) -> tuple[float, float]:
        """u0 in feedback mode at the measured error ``e``."""
        raise NotImplementedError

    def ismc(self, e, s, dt: float) -> tuple[tuple[float, float], float]:
        """(u1 of (13), its gain zeta) for the error ``e``, sliding variable ``s`` (11) and step ``dt``."""
        raise NotImplementedError

    def advance_predictor(self, u0, dt: float) -> None:
        """Move the interval predictor ``z`` = (lower, upper) one Euler step of ``dt`` with the nominal ``u0``."""
        raise NotImplementedError

    def _solve_mpc(self, e, reference) -> MPCResult:
        """Solve the MPC at an MPC instant."""
        raise NotImplementedError

    # ------------------------------------------------------------------ the step
    def step(self, t: float, pose, reference, dt: float):
        """Compute (v, omega) at time t, hold them over [t, t + dt) and advance the integrators to t + dt.

        Parameters
        ----------
        t, dt : float
            Current time and step, s (dt > 0).
        pose : sequence of 3 real numbers
            Measured (x, y, theta): a tuple, list, 1-D numpy array or any other sequence with ``len``.
        reference : ReferenceSample or sequence of 5 real numbers
            The reference at t: a ``fmu_src.reference.ReferenceSample`` (what ``scenario.reference().sample(t)``
            returns) or (x_d, y_d, theta_d, v_d, omega_d) as a sequence like ``pose``.

        Returns
        -------
        v, omega : float
            The commands (5b), (5a) with tau = u0 + u1 (10), clipped to V and W.
        Diagnostics
            What the step computed.

        Raises
        ------
        LawInputError
            On a pose or reference that is not a sequence of the right length (a str, bytes, set, mapping, iterator
            or n-D array is refused), a value that is not a finite real number, or dt <= 0; the message names the
            argument or the value, and the state is left unchanged.
        """
        # fast path: the tuples the in-process loop and the FMU pass; anything else goes through _as_values
        if type(pose) is not tuple:
            pose = _as_values(pose, "pose", _POSE_NAMES)
        if type(reference) is not tuple:
            reference = _as_values(reference, "reference", _REFERENCE_NAMES)
        try:
            ok = len(pose) == 3 and len(reference) == 5 and all(map(math.isfinite, (t, dt, *pose, *reference)))
        except TypeError:  # a value that is not a real number
            ok = False
        if not ok:
            raise _input_error(t, dt, pose, reference)
        if not dt > 0.0:
            raise LawInputError(f"dt must be > 0, got {dt!r}")
        e = self.errors(pose, reference)
        if not self.started:
            self.started = True
            self.e0 = e
            self.next_switch_time = t
        e0, I, A0 = self.e0, self.integral, self.A0
        s = (e[0] - e0[0] - I[0], e[1] - e0[1] - I[1])   # (11): G e - G e(0) - int G [A0 e + B u0], G = B'

        solved_now = False
        if t >= self.next_switch_time - 1e-9:
            self.next_switch_time += self.h
            solved_now = self._switching_instant(e, s, reference)
        u0 = self.feedback(e) if self.mode == FEEDBACK else self.u0_hold

        u1, zeta = self.ismc(e, s, dt)
        tau1, tau2 = u0[0] + u1[0], u0[1] + u1[1]
        omega = reference[4] - tau1                   # (5a)
        v = reference[3] * math.cos(e[0]) - tau2      # (5b)
        sat_w, sat_v = not (self.w_lo <= omega <= self.w_hi), not (self.v_lo <= v <= self.v_hi)
        omega = min(max(omega, self.w_lo), self.w_hi)
        v = min(max(v, self.v_lo), self.v_hi)

        z_now = tuple(self.z)
        inc = all(z_now[i] - 1e-12 <= e[i] <= z_now[i + 3] + 1e-12 for i in range(3))
        c = self.counters
        diag = Diagnostics(e=e, s=s, u0=u0, u1=u1, zeta=zeta, z=z_now, V_z=self.lyapunov(e), mode=self.mode,
                           mpc_status=self.mpc_status, mpc_solve_time=self.mpc_solve_time, mpc_solved_now=solved_now,
                           mpc_calls=c["mpc_calls"], mpc_failures=c["mpc_failures"], saturated_v=sat_v, saturated_omega=sat_w, included=inc)

        # integrators to t + dt (explicit Euler, as the plant)
        I[0] += dt * (A0[0][0] * e[0] + A0[0][1] * e[1] + A0[0][2] * e[2] + u0[0])
        I[1] += dt * (A0[1][0] * e[0] + A0[1][1] * e[1] + A0[1][2] * e[2] + u0[1])
        self.advance_predictor(u0, dt)
        self.prev_command = (v, omega)
        return v, omega, diag

    def _switching_instant(self, e, s, reference) -> bool:
        """Switching test (18) at t_i = t_0 + i h: state feedback if V_z <= threshold (E_f of (22)), else the MPC.
        Returns whether the MPC was called."""
        if self.threshold is not None and self.lyapunov(e) <= self.threshold:
            self.mode = FEEDBACK
            return False
        self.mode = MPC
        self._mpc_instant(e, reference)
        return True

    def _mpc_instant(self, e, reference) -> None:
        """Solve the MPC and hold its first control over [t_i, t_i + h); on a failed solve, state feedback."""
        res = self._solve_mpc(e, reference)
        c = self.counters
        c["mpc_calls"] += 1
        self.solve_times.append(res.solve_time_s)
        self.mpc_solve_time = res.solve_time_s
        if res.success:
            self.mpc_status = MPC_STATUS_CODES["solved"]
            self.u0_hold = res.u0
        else:
            c["mpc_failures"] += 1
            self.mpc_status = MPC_STATUS_CODES["failed"]
            self.mode = FEEDBACK


class PaperLaw(ControlLaw):
    """The paper's law (variants ``paper`` and ``paper-published``), on the interval predictor z = (z_lower, z_upper).

    Predictor (17) with the bounds summed over the polytope's vertices, ISMC gain (14), state feedback (19) and V_z
    of (22) on z, Problem 1 by ``IntervalMPC``.  When (22) gives an empty E_f (beta <= 0) there is no MPC: each MPC
    instant is counted as failed (``infeasible_empty_terminal_set``) and the state feedback is used.
    """

    variants = ("paper", "paper-published")

    def __init__(self, design: Design):
        super().__init__(design)
        ism = design.ismc
        self.gamma = float(ism["gamma"])
        self.F_max, self.A_max = float(ism["F_max"]), float(ism["A_max"])
        pr = design.predictor
        self._A0c, self._A1c, self._A2c, self._Bc = (_sparse(pr[k]) for k in ("A0c", "A1c", "A2c", "Bc"))
        self.Kp = [_sparse(k) for k in design.lmi["K"]]
        self.Pp = [list(map(float, p)) for p in design.lmi["P"]]
        if not design.switching["empty"]:
            self.mpc = IntervalMPC(design.mpc, pr, design.lmi["P"], self.threshold)
        self.reset()

    def lyapunov(self, e) -> float:
        """V_z = z'P0 z + z'P1 z+ - z'P2 z- of (22) on the predictor's z (``e`` is not used; the P_l are
        diagonal, given as vectors); each sum is added left to right from 0.0."""
        z = self.z
        P0, P1, P2 = self.Pp
        a = b = c = 0.0
        for i in range(6):
            zi = z[i]
            a += P0[i] * zi * zi
            b += P1[i] * zi * (zi if zi > 0.0 else 0.0)
            c += P2[i] * zi * (-zi if -zi > 0.0 else 0.0)
        return a + b - c

    def feedback(self, e) -> tuple[float, float]:
        """u0 = K0 z + K1 z+ + K2 z- of (19) on the predictor's z (``e`` is not used)."""
        z = self.z
        zp, zm = _positive_negative(z)
        K0, K1, K2 = self.Kp
        return (_dot(K0[0], z) + _dot(K1[0], zp) + _dot(K2[0], zm),
                _dot(K0[1], z) + _dot(K1[1], zp) + _dot(K2[1], zm))

    def ismc(self, e, s, dt: float) -> tuple[tuple[float, float], float]:
        """u1 = -zeta s / ||s|| of (13) (zero at s = 0) with the gain zeta = gamma + F_max + A_max ||e|| of (14)."""
        sn = norm2(s[0], s[1])
        zeta = self.gamma + self.F_max + self.A_max * math.sqrt(e[0] * e[0] + e[1] * e[1] + e[2] * e[2])
        if sn == 0.0:
            return (0.0, 0.0), zeta
        return (-zeta * s[0] / sn, -zeta * s[1] / sn), zeta

    def advance_predictor(self, u0, dt: float) -> None:
        """One Euler step of (17): z' = A0c z + A1c z+ + A2c z- + Bc u0 (bounds summed over the vertices), z kept
        within +-1e150 so that a diverging predictor stays finite."""
        z = self.z
        zp, zm = _positive_negative(z)
        new = [0.0] * 6
        for i in range(6):
            dz = _dot(self._A0c[i], z) + _dot(self._A1c[i], zp) + _dot(self._A2c[i], zm) + _dot(self._Bc[i], u0)
            zi = z[i] + dt * dz
            new[i] = -1e150 if zi < -1e150 else 1e150 if zi > 1e150 else zi
        self.z = new

    def _mpc_instant(self, e, reference) -> None:
        """Problem 1 at an MPC instant; with an empty E_f (no MPC) constraint c) cannot be met: counted as an
        infeasible call, state feedback instead."""
        if self.mpc is None:
            c = self.counters
            c["mpc_calls"] += 1
            c["mpc_failures"] += 1
            self.mpc_status = MPC_STATUS_CODES["infeasible_empty_terminal_set"]
            self.mpc_solve_time = 0.0
            self.mode = FEEDBACK
            return
        super()._mpc_instant(e, reference)

    def _solve_mpc(self, e, reference) -> MPCResult:
        """Problem 1 from the predictor's z."""
        return self.mpc.solve(self.z)


class CorrectedLaw(ControlLaw):
    """The corrected law (variant ``corrected``), corrections 2-7 of the design notes, on the measured e.

    Correction 2: e1 wrapped to (-pi, pi].  Correction 4: predictor bounds with the max over the vertices,
    re-initialised from the measured e at each MPC instant (the predictor is a monitor here: the MPC and the
    feedback use e).  Correction 5: u0 = K e from the polytopic LMI, V = e'Pe, E_f = {V <= 1}.  Correction 6: gain
    from the previous step's commands with a boundary layer.  Correction 7: ``SlidingMPC`` on the sliding dynamics.
    """

    variants = ("corrected",)
    wrap_heading = True

    def __init__(self, design: Design):
        super().__init__(design)
        lim, ism = design.limits, design.ismc
        self.d_max = float(lim["d_max"])
        self.gamma = float(ism["gamma"])
        self.phi_min = float(ism["boundary_layer_min"])
        self.K = [list(map(float, r)) for r in design.lmi["K"]]
        self.P = [list(map(float, r)) for r in design.lmi["P"]]
        self._pred_rows = self._sparse_rows(self.A0, design.predictor["A_tilde"])
        self.mpc = SlidingMPC(design.mpc, design.lmi["P"], lim)
        self.reset()

    def lyapunov(self, e) -> float:
        """V = e'P e on the measured e (correction 5)."""
        (p11, p12, p13), (_, p22, p23), (_, _, p33) = self.P
        e1, e2, e3 = e
        return p11 * e1 * e1 + p22 * e2 * e2 + p33 * e3 * e3 + 2.0 * (p12 * e1 * e2 + p13 * e1 * e3 + p23 * e2 * e3)

    def feedback(self, e) -> tuple[float, float]:
        """u0 = K e on the measured e (correction 5)."""
        K = self.K
        return (K[0][0] * e[0] + K[0][1] * e[1] + K[0][2] * e[2], K[1][0] * e[0] + K[1][1] * e[1] + K[1][2] * e[2])

    def ismc(self, e, s, dt: float) -> tuple[tuple[float, float], float]:
        """Correction 6: u1 = -zeta s / max(||s||, phi_min, zeta dt) with zeta = gamma + d_max ||(w, v)||
        + (1 + d_max) |w| |e3| from the previous step's (v, w)."""
        sn = norm2(s[0], s[1])
        v, w = self.prev_command
        zeta = self.gamma + self.d_max * norm2(w, v) + (1.0 + self.d_max) * abs(w) * abs(e[2])
        den = max(sn, self.phi_min, zeta * dt)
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

    def advance_predictor(self, u0, dt: float) -> None:
        """One Euler step of the interval predictor of correction 4: the A0 part bounded as in (17), the uncertain
        part by the max (upper) and min (lower) over the vertices A~_j instead of their sum."""
        z = self.z
        lo, hi = z[:3], z[3:]
        new = [0.0] * 6
        for i, (base, verts) in enumerate(self._pred_rows):
            up, dn = _bounds(base, lo, hi)
            if verts:
                ups, dns = zip(*(_bounds(v, lo, hi) for v in verts))
                up += max(ups)
                dn += min(dns)
            bu = u0[i] if i < 2 else 0.0
            new[i] = lo[i] + dt * (dn + bu)
            new[i + 3] = hi[i] + dt * (up + bu)
        self.z = new

    def _switching_instant(self, e, s, reference) -> bool:
        """Correction 4 at t_i: restart the interval from the measured e, rows 1-2 widened by |s| + 2 phi_min (the
        sliding error), then the switching test (18) on V = e'Pe."""
        wid = [abs(s[0]) + 2.0 * self.phi_min, abs(s[1]) + 2.0 * self.phi_min, 0.0]
        self.z = [e[i] - wid[i] for i in range(3)] + [e[i] + wid[i] for i in range(3)]
        return super()._switching_instant(e, s, reference)

    def _solve_mpc(self, e, reference) -> MPCResult:
        """Correction 7 from the measured e and the current reference."""
        return self.mpc.solve(e, reference)


def _positive_negative(z) -> tuple[list, list]:
    """z+ = max(z, 0) and z- = max(-z, 0), elementwise."""
    return [x if x > 0.0 else 0.0 for x in z], [-x if -x > 0.0 else 0.0 for x in z]


def _bounds(row, lo, hi) -> tuple[float, float]:
    """Upper and lower bound of sum_j a_j e_j over lo <= e <= hi for a row of non-zero (j, a_j), each added left
    to right from 0.0."""
    up = dn = 0.0
    for j, a in row:
        if a > 0:
            up += a * hi[j]
            dn += a * lo[j]
        else:
            up += a * lo[j]
            dn += a * hi[j]
    return up, dn


_POSE_NAMES = ("x", "y", "theta")
_REFERENCE_NAMES = ("x_d", "y_d", "theta_d", "v_d", "omega_d")


def _as_values(obj, what: str, names: tuple[str, ...]) -> tuple:
    """``obj`` (a ``pose`` or ``reference`` of ``ControlLaw.step`` that is not a tuple) as a tuple of its values,
    or ``LawInputError`` naming ``what`` and the reason.  Only the length is checked here; the values are checked
    by ``step``."""
    if what == "reference" and isinstance(obj, ReferenceSample):
        return (obj.x, obj.y, obj.theta, obj.v, obj.omega)
    expected = f"{what} must be {'a ReferenceSample or ' if what == 'reference' else ''}a sequence of " \
               f"{len(names)} numbers ({', '.join(names)})"
    if isinstance(obj, (str, bytes, bytearray, Set, Mapping)):
        raise LawInputError(f"{expected}, got a {type(obj).__name__}")
    if isinstance(obj, np.ndarray):
        if obj.ndim != 1:
            raise LawInputError(f"{expected}, got an array of shape {obj.shape}")
        return tuple(obj.tolist())
    try:
        n = len(obj)
    except TypeError:
        raise LawInputError(f"{expected}, got a {type(obj).__name__}, which has no len()") from None
    if n != len(names):
        raise LawInputError(f"{expected}, got {n} values")
    try:
        return tuple(obj)
    except TypeError:
        raise LawInputError(f"{expected}, got a {type(obj).__name__} that cannot be iterated") from None


def _input_error(t, dt, pose, reference) -> LawInputError:
    """The error for the first bad input of ``step`` (the tuples that failed its fast check)."""
    if len(pose) != 3:
        return LawInputError(f"pose must be a sequence of 3 numbers (x, y, theta), got {len(pose)} values")
    if len(reference) != 5:
        return LawInputError("reference must be a ReferenceSample or a sequence of 5 numbers (x_d, y_d, theta_d, "
                             f"v_d, omega_d), got {len(reference)} values")
    for name, val in zip(("t", "dt", *_POSE_NAMES, *_REFERENCE_NAMES), (t, dt, *pose, *reference)):
        try:
            finite = math.isfinite(val)
        except TypeError:
            return LawInputError(f"{name} must be a real number, got {reprlib.repr(val)} ({type(val).__name__})")
        if not finite:
            return LawInputError(f"{name} must be finite, got {val!r}")
    return LawInputError("the inputs were refused")  # not reached: step's check and this one agree


_LAWS = {variant: law for law in (PaperLaw, CorrectedLaw) for variant in law.variants}


def _law_class(variant: str) -> type[ControlLaw]:
    try:
        return _LAWS[variant]
    except KeyError:
        raise ValueError(f"no law for the variant {variant!r}; expected one of {', '.join(_LAWS)}") from None

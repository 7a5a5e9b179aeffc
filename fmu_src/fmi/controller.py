"""Controller FMU: the run-time law of ``fmu_src.law`` behind FMI 2.0 co-simulation.

At ``doStep(t, h)`` the law reads the pose and the reference set for time t, computes (v, omega) and holds them
over [t, t + h): after the step the outputs are the command for that interval (a sampled controller, no direct
feedthrough between communication points).  The designs of the three variants are carried in the resources
(``design-<variant>.json``); the ``variant`` parameter picks one.  Only numpy and casadi are needed at run time.
"""

from __future__ import annotations

from pythonfmu.enums import Fmi2Status

from fmu_src.design_document import VARIANTS, Design
from fmu_src.fmi import BaseSlave, Var
from fmu_src.law import DIAGNOSTIC_NAMES, ControlLaw

_DIAG = {
    "e1": ("Real", "rad", "Heading error e1 = theta_d - theta, eq. (2a)"),
    "e2": ("Real", "m", "Longitudinal error e2, eq. (2b)"),
    "e3": ("Real", "m", "Lateral error e3, eq. (2c)"),
    "s_norm": ("Real", None, "Norm of the sliding variable s, eq. (11)"),
    "u0_1": ("Real", "rad/s", "Nominal control u0, first component (MPC or state feedback), eq. (18)"),
    "u0_2": ("Real", "m/s", "Nominal control u0, second component, eq. (18)"),
    "u1_1": ("Real", "rad/s", "Integral sliding-mode control u1, first component, eq. (13)"),
    "u1_2": ("Real", "m/s", "Integral sliding-mode control u1, second component, eq. (13)"),
    "zeta": ("Real", None, "ISMC gain zeta used at this step, eq. (14) or correction 6"),
    "mode": ("Integer", None, "Switching mode of eq. (18): 0 state feedback, 1 MPC"),
    "V_z": ("Real", None, "Lyapunov function of the switching test, eq. (22)"),
    "mpc_status": ("Integer", None, "Last MPC outcome: 0 none, 1 solved, 2 failed, 3 infeasible (empty E_f)"),
    "mpc_solve_time": ("Real", "s", "Wall time of the last MPC solve"),
    "mpc_calls": ("Integer", None, "Number of MPC instants so far"),
    "mpc_failures": ("Integer", None, "Number of failed MPC instants so far (state feedback used instead)"),
    "saturated_v": ("Boolean", None, "The computed v was outside V and has been clipped"),
    "saturated_omega": ("Boolean", None, "The computed omega was outside W and has been clipped"),
    "z_lower_1": ("Real", "rad", "Interval predictor, lower bound of e1, eq. (17)"),
    "z_lower_2": ("Real", "m", "Interval predictor, lower bound of e2, eq. (17)"),
    "z_lower_3": ("Real", "m", "Interval predictor, lower bound of e3, eq. (17)"),
    "z_upper_1": ("Real", "rad", "Interval predictor, upper bound of e1, eq. (17)"),
    "z_upper_2": ("Real", "m", "Interval predictor, upper bound of e2, eq. (17)"),
    "z_upper_3": ("Real", "m", "Interval predictor, upper bound of e3, eq. (17)"),
    "included": ("Boolean", None, "The measured e lies inside the predicted interval"),
}
_INPUTS = (
    ("x", "m", "Robot position x"), ("y", "m", "Robot position y"), ("theta", "rad", "Robot heading"),
    ("x_d", "m", "Reference position x_d"), ("y_d", "m", "Reference position y_d"),
    ("theta_d", "rad", "Reference heading theta_d (continuous)"),
    ("v_d", "m/s", "Reference speed v_d"), ("omega_d", "rad/s", "Reference turn rate omega_d"),
)
#: design numbers shown to the user as calculated parameters: (name, unit, description, getter)
_DESIGN_NUMBERS = (
    ("gamma", None, "ISMC margin gamma, Lemma 1", lambda d: d.ismc["gamma"]),
    ("F_max", None, "Perturbation bound F_max, Lemma 1", lambda d: d.ismc["F_max"]),
    ("A_max", None, "Uncertainty bound A_max, Lemma 1", lambda d: d.ismc["A_max"]),
    ("beta", None, "beta of eq. (22) (corrected: certified decay rate of V)", lambda d: d.lmi["beta"]),
    ("epsilon", None, "epsilon of eq. (22)", lambda d: d.switching["epsilon"]),
    ("application_time", "s", "MPC application time h", lambda d: d.mpc["application_time"]),
    ("v_max", "m/s", "Speed limit of V", lambda d: d.limits["v_max"]),
    ("omega_max", "rad/s", "Turn-rate limit of W", lambda d: d.limits["omega_max"]),
)


class UnicycleController(BaseSlave):
    description = ("Integral sliding-mode robust interval predictive controller for a perturbed unicycle "
                   "(ISMC + interval predictor + LMI state feedback + MPC)")
    VARIABLES = (
        Var("variant", "parameter", "fixed", "String", None,
            "Controller variant: corrected, paper or paper-published", "corrected"),
        *(Var(n, "input", "continuous", "Real", u, d, 0.0) for n, u, d in _INPUTS),
        Var("v", "output", "continuous", "Real", "m/s", "Linear velocity command, eq. (5b), clipped to V"),
        Var("omega", "output", "continuous", "Real", "rad/s", "Angular velocity command, eq. (5a), clipped to W"),
        *(Var(n, "output", "continuous" if _DIAG[n][0] == "Real" else "discrete", _DIAG[n][0], _DIAG[n][1],
              _DIAG[n][2]) for n in DIAGNOSTIC_NAMES),
        *(Var(n, "calculatedParameter", "fixed", "Real", u, d) for n, u, d, _ in _DESIGN_NUMBERS),
    )

    def validate_parameters(self):
        if self.variant not in VARIANTS:
            raise ValueError(f"parameter 'variant' = {self.variant!r} must be one of {', '.join(VARIANTS)}")
        if not self.resource_path(f"design-{self.variant}.json").is_file():
            raise ValueError(f"parameter 'variant' = {self.variant!r}: this FMU carries no design for it")

    def setup(self):
        design = Design.from_json(self.resource_path(f"design-{self.variant}.json"))
        if not design.verification.get("passed", False):
            failed = ", ".join(row["name"] for row in design.verification.get("failed", [])) or "no record"
            self.report(Fmi2Status.warning,
                        f"variant {self.variant!r}: the design failed its a-posteriori LMI check ({failed}); it is "
                        "used only because the FMU was built with --allow-unverified")
        self.law = ControlLaw(design)
        for name, _, _, get in _DESIGN_NUMBERS:
            value = get(design)
            setattr(self, name, float("nan") if value is None else float(value))

    def model_step(self, t, dt):
        v, omega, diag = self.law.step(t, (self.x, self.y, self.theta),
                                       (self.x_d, self.y_d, self.theta_d, self.v_d, self.omega_d), dt)
        self.v, self.omega = v, omega
        self.__dict__.update(zip(DIAGNOSTIC_NAMES, diag.values()))  # the diagnostic names are the attributes

    def internal_state(self):
        return self.law.internal_state()

    def restore_internal_state(self, state):
        self.law.restore_internal_state(state)

    def teardown(self):
        self.law = None

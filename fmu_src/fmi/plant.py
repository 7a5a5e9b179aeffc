"""Plant FMU: the perturbed unicycle (1) of ``plant_model`` behind FMI 2.0 co-simulation.

d1 and d2 are each constant, a + b sin(w t + phi) (the paper's by default) or piecewise-constant random with a
seed; each is checked to stay in (-1, d_max].  Integration: explicit Euler (default, as in the paper) or RK4 with
internal sub-steps; (v, omega) are held over a step.
"""

from __future__ import annotations

from fmu_src import validation
from fmu_src.fmi import BaseSlave, Var
from fmu_src.validation import D_MAX_BOUNDS, MAX_SUBSTEPS
import plant_model
from plant_model import perturbation_from_dict
from plant_model.perturbations import check_admissible

_KINDS = ("constant", "sinusoid", "piecewise_random")


def _profile_vars(i: int, default: dict) -> tuple:
    p = f"d{i}"
    return (
        Var(f"{p}_kind", "parameter", "fixed", "String", None,
            f"Kind of d{i}(t): constant, sinusoid or piecewise_random", default["kind"]),
        Var(f"{p}_value", "parameter", "fixed", "Real", None, f"constant: d{i} = value", 0.0),
        Var(f"{p}_offset", "parameter", "fixed", "Real", None, f"sinusoid: offset a of d{i}", default["offset"]),
        Var(f"{p}_amplitude", "parameter", "fixed", "Real", None, f"sinusoid: amplitude b of d{i}",
            default["amplitude"]),
        Var(f"{p}_frequency", "parameter", "fixed", "Real", "rad/s", f"sinusoid: angular frequency w of d{i}",
            default["frequency"]),
        Var(f"{p}_phase", "parameter", "fixed", "Real", "rad", f"sinusoid: phase phi of d{i}", default["phase"]),
        Var(f"{p}_low", "parameter", "fixed", "Real", None, f"piecewise_random: lowest value of d{i}", 0.0),
        Var(f"{p}_high", "parameter", "fixed", "Real", None, f"piecewise_random: highest value of d{i}", 0.0),
        Var(f"{p}_hold", "parameter", "fixed", "Real", "s", f"piecewise_random: hold time of d{i}", 1.0),
        Var(f"{p}_seed", "parameter", "fixed", "Integer", None, f"piecewise_random: seed of d{i}", 0),
    )


class UnicyclePlant(BaseSlave):
    description = "Perturbed unicycle kinematics, eq. (1): multiplicative perturbations d1, d2 on the inputs"
    VARIABLES = (
        Var("x0", "parameter", "fixed", "Real", "m", "Initial position x", 1.5),
        Var("y0", "parameter", "fixed", "Real", "m", "Initial position y", 1.5),
        Var("theta0", "parameter", "fixed", "Real", "rad", "Initial heading", 1.5),
        Var("d_max", "parameter", "fixed", "Real", None,
            f"Upper bound of d1, d2 ({D_MAX_BOUNDS[0]:g} < d_max < {D_MAX_BOUNDS[1]:g})", 0.6),
        *_profile_vars(1, {"kind": "sinusoid", "offset": 0.5, "amplitude": 0.1, "frequency": 3.0, "phase": 0.0}),
        *_profile_vars(2, {"kind": "sinusoid", "offset": 0.5, "amplitude": 0.1, "frequency": 1.0,
                           "phase": 1.5707963267948966}),
        Var("method", "parameter", "fixed", "String", None, "Integration method: euler or rk4", "euler"),
        Var("substeps", "parameter", "fixed", "Integer", None,
            f"Internal sub-steps per communication step (1 to {MAX_SUBSTEPS})", 1),
        Var("v", "input", "continuous", "Real", "m/s", "Linear velocity command", 0.0),
        Var("omega", "input", "continuous", "Real", "rad/s", "Angular velocity command", 0.0),
        Var("x", "output", "continuous", "Real", "m", "Position x"),
        Var("y", "output", "continuous", "Real", "m", "Position y"),
        Var("theta", "output", "continuous", "Real", "rad", "Heading (continuous, not wrapped)"),
        Var("d1", "output", "continuous", "Real", None, "Perturbation d1 at the current time"),
        Var("d2", "output", "continuous", "Real", None, "Perturbation d2 at the current time"),
    )

    def _profile(self, i: int):
        p = f"d{i}"
        kind = getattr(self, f"{p}_kind")
        if kind not in _KINDS:
            raise ValueError(f"parameter '{p}_kind' = {kind!r} must be one of {', '.join(_KINDS)}")
        fields = {"constant": ("value",), "sinusoid": ("offset", "amplitude", "frequency", "phase"),
                  "piecewise_random": ("low", "high", "hold", "seed")}[kind]
        spec = {"kind": kind, **{f: getattr(self, f"{p}_{f}") for f in fields}}
        profile = perturbation_from_dict(spec, p)
        check_admissible(profile, self.d_max, f"{p} (parameters {p}_*)")
        return profile

    def validate_parameters(self):
        validation.d_max("parameter 'd_max'", self.d_max)
        if self.method not in plant_model.UnicyclePlant.METHODS:
            raise ValueError(f"parameter 'method' = {self.method!r} must be one of {', '.join(plant_model.UnicyclePlant.METHODS)}")
        if not 1 <= self.substeps <= MAX_SUBSTEPS:
            raise ValueError(f"parameter 'substeps' = {self.substeps} must be in [1, {MAX_SUBSTEPS}]")
        self._profile(1)
        self._profile(2)

    def setup(self):
        self.plant = plant_model.UnicyclePlant((self.x0, self.y0, self.theta0), self._profile(1),
                                               self._profile(2), self.method, self.substeps)
        self._publish(self._start_time)

    def _publish(self, t):
        self.x, self.y, self.theta = self.plant.pose
        self.d1, self.d2 = self.plant.d1(t), self.plant.d2(t)

    def model_step(self, t, dt):
        self.plant.step(t, dt, self.v, self.omega)
        self._publish(t + dt)

    def internal_state(self):
        return self.plant.internal_state()

    def restore_internal_state(self, state):
        self.plant.restore_internal_state(state)

    def teardown(self):
        self.plant = None


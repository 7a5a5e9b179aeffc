"""Plant FMU: the perturbed unicycle (1) of ``plant_model`` behind FMI 2.0 co-simulation.

d1 and d2 are each constant, a + b sin(w t + phi) (the paper's by default) or piecewise-constant random with a
seed; each is checked to stay in (-1, d_max].  Integration: explicit Euler (default, as in the paper) or RK4 with
internal sub-steps; (v, omega) are held over a step.
"""

from __future__ import annotations

from fmu_src import validation
from fmu_src.fmi import BaseSlave
from fmu_src.interface import PERTURBATION_KINDS, PLANT_MODEL
from fmu_src.validation import MAX_SUBSTEPS
import plant_model
from plant_model import perturbation_from_dict
from plant_model.perturbations import check_admissible


class UnicyclePlant(BaseSlave):
    """The variables of ``fmu_src.interface.PLANT_MODEL``."""

    description = PLANT_MODEL.description
    VARIABLES = PLANT_MODEL.variables

    def _profile(self, i: int):
        p = f"d{i}"
        kind = getattr(self, f"{p}_kind")
        if kind not in PERTURBATION_KINDS:
            raise ValueError(f"parameter '{p}_kind' = {kind!r} must be one of {', '.join(PERTURBATION_KINDS)}")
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


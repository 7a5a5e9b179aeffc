"""Controller FMU: the run-time law of ``fmu_src.law`` behind FMI 2.0 co-simulation.

At ``doStep(t, h)`` the law reads the pose and the reference set for time t, computes (v, omega) and holds them
over [t, t + h): after the step the outputs are the command for that interval (a sampled controller, no direct
feedthrough between communication points).  The designs of the three variants are carried in the resources
(``design-<variant>.json``); the ``variant`` parameter picks one.  Only numpy and casadi are needed at run time.
"""

from __future__ import annotations

from operator import attrgetter

from pythonfmu.enums import Fmi2Status

from fmu_src.design_document import Design
from fmu_src.fmi import BaseSlave
from fmu_src.interface import (CONTROLLER_MODEL, DESIGN_NUMBERS, DIAGNOSTIC_NAMES, POSE, REFERENCE, VARIANTS,
                               design_number)
from fmu_src.law import ControlLaw

#: the law's inputs, read from the FMU's input variables (``fmu_src.interface``)
_pose = attrgetter(*POSE)
_reference = attrgetter(*REFERENCE)


class UnicycleController(BaseSlave):
    """The variables of ``fmu_src.interface.CONTROLLER_MODEL``."""

    description = CONTROLLER_MODEL.description
    VARIABLES = CONTROLLER_MODEL.variables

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
        for number in DESIGN_NUMBERS:
            setattr(self, number.name, design_number(design, number))

    def model_step(self, t, dt):
        v, omega, diag = self.law.step(t, _pose(self), _reference(self), dt)
        self.v, self.omega = v, omega
        self.__dict__.update(zip(DIAGNOSTIC_NAMES, diag.values()))  # the diagnostic names are the attributes

    def internal_state(self):
        return self.law.internal_state()

    def restore_internal_state(self, state):
        self.law.restore_internal_state(state)

    def teardown(self):
        self.law = None

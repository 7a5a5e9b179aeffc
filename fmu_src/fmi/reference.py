"""Reference FMU: the reference unicycle (3) of ``fmu_src.reference`` behind FMI 2.0 co-simulation.

Outputs the reference at the current communication point: after initialisation its value at the start time, after
``doStep(t, h)`` its value at t + h.  theta_d is continuous (unwrapped).

A table reference (``kind = "table"``) takes its waypoints from the resource ``reference-table.json`` that the build
wrote from the scenario (``fmu_src.fmi.package``): the FMU is self-contained and no value a host sets names a file.
A host can choose ``kind = "table"`` only in an FMU built from a table scenario (the waypoints are fixed at build
time), and a table that is not periodic is defined on [0, t_n-1] only: a step beyond it is refused (fmi2Error).
"""

from __future__ import annotations

import json

from fmu_src.fmi import BaseSlave
from fmu_src.interface import REFERENCE_MAX_TIME, REFERENCE_MODEL, REFERENCE_PARAMETERS
from fmu_src.reference import reference_from_dict

#: the resource holding a table reference's waypoints: {"t": [...], "x": [...], "y": [...], "periodic": bool}
TABLE_RESOURCE = "reference-table.json"


class UnicycleReference(BaseSlave):
    """The variables of ``fmu_src.interface.REFERENCE_MODEL``."""

    description = REFERENCE_MODEL.description
    MAX_TIME = REFERENCE_MAX_TIME
    VARIABLES = REFERENCE_MODEL.variables

    def _spec(self) -> dict:
        if self.kind not in REFERENCE_PARAMETERS:
            raise ValueError(f"parameter 'kind' = {self.kind!r} must be one of {', '.join(REFERENCE_PARAMETERS)}")
        if self.kind == "table":
            path = self.resource_path(TABLE_RESOURCE)
            if not path.is_file():
                raise ValueError("parameter 'kind' = 'table': this FMU carries no waypoint table (it was built from a "
                                 "scenario whose reference is not a table)")
            return {"kind": "table", **json.loads(path.read_text(encoding="utf-8"))}
        return {"kind": self.kind, **{k: getattr(self, k) for k in REFERENCE_PARAMETERS[self.kind]}}

    def validate_parameters(self):
        reference_from_dict(self._spec(), "reference")

    def setup(self):
        self.reference = reference_from_dict(self._spec(), "reference")
        self._publish(self._start_time)

    def _publish(self, t):
        r = self.reference.sample(t)
        self.x_d, self.y_d, self.theta_d, self.v_d, self.omega_d = r.x, r.y, r.theta, r.v, r.omega

    def model_step(self, t, dt):
        self._publish(t + dt)

    def internal_state(self):
        return {}

    def restore_internal_state(self, state):
        pass

    def teardown(self):
        self.reference = None

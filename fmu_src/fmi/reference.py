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

from fmu_src.fmi import BaseSlave, Var
from fmu_src.reference import reference_from_dict

_PARAMS = {"figure_eight": ("ax", "ay", "wx", "wy", "cx", "cy"), "circle": ("radius", "omega", "phase", "cx", "cy"),
           "table": ()}
#: the resource holding a table reference's waypoints: {"t": [...], "x": [...], "y": [...], "periodic": bool}
TABLE_RESOURCE = "reference-table.json"


class UnicycleReference(BaseSlave):
    description = ("Reference trajectory of eq. (3): the paper's figure-eight (default), a circle or the waypoint "
                   "table built in")
    #: theta_d is unwrapped along the way, at a cost that grows with the time jumped: the FMU is defined for
    #: |t| <= 1e6 s (11.6 days), so that no start time or step keeps a host waiting
    MAX_TIME = 1e6
    VARIABLES = (
        Var("kind", "parameter", "fixed", "String", None, "Trajectory: figure_eight, circle or table (the waypoints built in)", "figure_eight"),
        Var("ax", "parameter", "fixed", "Real", "m", "figure_eight: x_d = cx + ax c(wx t)", 1.0),
        Var("ay", "parameter", "fixed", "Real", "m", "figure_eight: y_d = cy + ay s(wy t)", 1.0),
        Var("wx", "parameter", "fixed", "Real", "rad/s", "figure_eight: angular frequency of x_d", 0.21),
        Var("wy", "parameter", "fixed", "Real", "rad/s", "figure_eight: angular frequency of y_d", 0.42),
        Var("cx", "parameter", "fixed", "Real", "m", "Centre x of the trajectory", 0.0),
        Var("cy", "parameter", "fixed", "Real", "m", "Centre y of the trajectory", 0.0),
        Var("radius", "parameter", "fixed", "Real", "m", "circle: radius", 1.0),
        Var("omega", "parameter", "fixed", "Real", "rad/s", "circle: angular rate (sign = direction)", 0.3),
        Var("phase", "parameter", "fixed", "Real", "rad", "circle: initial polar angle", 0.0),
        Var("x_d", "output", "continuous", "Real", "m", "Reference position x_d"),
        Var("y_d", "output", "continuous", "Real", "m", "Reference position y_d"),
        Var("theta_d", "output", "continuous", "Real", "rad", "Reference heading theta_d (continuous)"),
        Var("v_d", "output", "continuous", "Real", "m/s", "Reference speed v_d"),
        Var("omega_d", "output", "continuous", "Real", "rad/s", "Reference turn rate omega_d"),
    )

    def _spec(self) -> dict:
        if self.kind not in _PARAMS:
            raise ValueError(f"parameter 'kind' = {self.kind!r} must be one of {', '.join(_PARAMS)}")
        if self.kind == "table":
            path = self.resource_path(TABLE_RESOURCE)
            if not path.is_file():
                raise ValueError("parameter 'kind' = 'table': this FMU carries no waypoint table (it was built from a "
                                 "scenario whose reference is not a table)")
            return {"kind": "table", **json.loads(path.read_text(encoding="utf-8"))}
        return {"kind": self.kind, **{k: getattr(self, k) for k in _PARAMS[self.kind]}}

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

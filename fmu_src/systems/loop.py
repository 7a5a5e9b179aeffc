"""The wiring of the closed loop of the paper's Fig. 1: reference -> controller <- plant, controller -> plant.

Every system file (SSP, OSP, container FMU) and every master outside the orchestrator (the C loop master of the
tests) takes its connections from here, so they cannot drift apart.

The controller is a sampled controller (no direct feedthrough): at ``doStep(t_k, h)`` it reads the pose and the
reference at t_k and its outputs become the command held over [t_k, t_k + h), the command of eq. (1)'s inputs
(v, omega).  Stepping controller -> plant -> reference in sequence is therefore the orchestrator's Gauss-Seidel
master (no delay); stepping all three in parallel is its Jacobi master (the plant applies each command one step
late).
"""

from __future__ import annotations

from dataclasses import dataclass

#: element (instance) name -> FMU model name; the element names are the ones every system file uses
ELEMENTS = {"reference": "UnicycleReference", "controller": "UnicycleController", "plant": "UnicyclePlant"}
#: the sequential (Gauss-Seidel) order that reproduces the orchestrator's default master
SEQUENTIAL_ORDER = ("controller", "plant", "reference")
POSE = ("x", "y", "theta")
REFERENCE = ("x_d", "y_d", "theta_d", "v_d", "omega_d")
COMMANDS = ("v", "omega")
#: the controller diagnostics a system exposes besides the pose, the reference and the commands: the tracking error
#: of eq. (2), the sliding variable's norm, the switching mode of eq. (18), the MPC counters and solve time, the
#: saturation flags and the predictor's inclusion flag (every signal ``orchestrator.summary`` needs)
MAIN_DIAGNOSTICS = ("e1", "e2", "e3", "s_norm", "mode", "mpc_calls", "mpc_failures", "mpc_solve_time",
                    "saturated_v", "saturated_omega", "included")


@dataclass(frozen=True)
class Connection:
    """One signal: output ``source_var`` of element ``source`` drives input ``target_var`` of ``target``."""

    source: str
    source_var: str
    target: str
    target_var: str


#: the loop's connections: reference and pose into the controller, its command into the plant
CONNECTIONS = (
    *(Connection("reference", n, "controller", n) for n in REFERENCE),
    *(Connection("plant", n, "controller", n) for n in POSE),
    *(Connection("controller", n, "plant", n) for n in COMMANDS),
)
#: the system's outputs (element, variable): the pose, the reference, the commands and the main diagnostics
OUTPUTS = (*(("plant", n) for n in POSE), *(("reference", n) for n in REFERENCE),
           *(("controller", n) for n in (*COMMANDS, *MAIN_DIAGNOSTICS)))

"""The model interface of the closed loop of the paper's Fig. 1, in one table: the three models (reference,
controller, plant) with every variable (name, causality, variability, type, unit, description, start), the wiring
of the loop, the law's diagnostics, modes and MPC status codes, the controller's design numbers and the variant
order.

Everything that names a variable, a code or an order takes it from here: the pythonfmu FMUs
(``fmu_src.fmi.{reference,controller,plant}``), the native FMUs (their ``model_variables.h`` and the generated
``unicycle_interface.h`` of ``fmu_src.native.interface_header``), the law's diagnostics (``fmu_src.law``), the
system files (``fmu_src.systems``), the result columns (``orchestrator.results``) and both masters
(``orchestrator.cosim``, ``orchestrator.inprocess``).  A variable's value reference is its position in its model's
table (pythonfmu numbers them so, and the native kind follows), so the order of a table is part of the interface.

The controller is a sampled controller (no direct feedthrough): at ``doStep(t_k, h)`` it reads the pose and the
reference at t_k and its outputs become the command held over [t_k, t_k + h), the command of eq. (1)'s inputs
(v, omega).  Stepping controller -> plant -> reference in sequence is therefore the Gauss-Seidel master (no
delay); stepping all three in parallel is the Jacobi master (the plant applies each command one step late).

Only the standard library and ``fmu_src.validation`` (which imports nothing of the project: the limits d_max and
substeps are stated there) are needed here, so that every layer can read it.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, NamedTuple, Optional, Sequence

from .validation import D_MAX_BOUNDS, MAX_SUBSTEPS

#: the controller variants, in the order every table of them follows (the native law's variant index)
VARIANTS = ("paper", "paper-published", "corrected")

_ATTR_NAMES: dict[str, str] = {}


class Var(NamedTuple):
    """One row of a model's variable table.

    Parameters
    ----------
    name : str
        FMI variable name (structured naming convention).
    causality : str
        ``parameter``, ``calculatedParameter``, ``input``, ``output`` or ``local``.
    variability : str
        ``constant``, ``fixed``, ``tunable``, ``discrete`` or ``continuous``.
    type : str
        ``Real``, ``Integer``, ``Boolean`` or ``String``.
    unit : str or None
        Unit symbol (must be known to :mod:`fmu_src.fmi.model_description`).
    description : str
        Human-readable description (required, non-empty).
    start : optional
        Start value; required for inputs, parameters and ``initial`` exact/approx.
    min, max : float, optional
        Range; inputs are checked at set time, parameters at exitInitializationMode.
    initial : str, optional
        ``exact``, ``approx`` or ``calculated``; default per the FMI 2.0 table.
    depends : tuple of str
        Inputs an output depends on *directly* within a step (feedthrough).
        Empty (default) means no direct feedthrough.
    init_depends : tuple of str, optional
        Knowns an initial unknown depends on; default: all inputs and parameters.
    """

    name: str
    causality: str
    variability: str
    type: str = "Real"
    unit: Optional[str] = None
    description: str = ""
    start: Any = None
    min: Optional[float] = None
    max: Optional[float] = None
    initial: Optional[str] = None
    depends: Sequence[str] = ()
    init_depends: Optional[Sequence[str]] = None

    @property
    def attr(self) -> str:
        """Python attribute name that holds the value (cached per name)."""
        try:
            return _ATTR_NAMES[self.name]
        except KeyError:
            attr = _ATTR_NAMES[self.name] = (
                self.name.replace(".", "_").replace("[", "_").replace("]", "").replace(",", "_"))
            return attr

    def effective_initial(self) -> Optional[str]:
        """``initial`` attribute as the FMI 2.0 default table defines it."""
        if self.initial is not None:
            return self.initial
        if self.causality in ("parameter", "input"):
            return None  # must not be given for inputs; parameters are exact
        if self.causality == "calculatedParameter":
            return "calculated"
        if self.variability == "constant":
            return "exact"
        return "calculated"

    def needs_start(self) -> bool:
        """Whether FMI 2.0 requires a start value for this variable."""
        return (
            self.causality in ("parameter", "input")
            or self.variability == "constant"
            or self.effective_initial() in ("exact", "approx")
        )


@dataclass(frozen=True)
class Model:
    """One FMU model: its name (the FMU's model name and identifier), its description and its variable table
    (value reference = position)."""

    name: str
    description: str
    variables: tuple[Var, ...]


# ------------------------------------------------------------------------------------------------ the signals

#: the robot's pose, the plant's outputs (eq. (1))
POSE = ("x", "y", "theta")
#: the reference of eq. (3), the reference's outputs
REFERENCE = ("x_d", "y_d", "theta_d", "v_d", "omega_d")
#: the commands (v, omega) of eq. (5), the controller's first outputs and the plant's inputs
COMMANDS = ("v", "omega")

#: the switching modes of eq. (18), the ``mode`` diagnostic
FEEDBACK, MPC = 0, 1
#: the outcome of the last MPC instant, the ``mpc_status`` diagnostic
MPC_STATUS_CODES = {"none": 0, "solved": 1, "failed": 2, "infeasible_empty_terminal_set": 3}


class Diagnostic(NamedTuple):
    """One diagnostic output of the law (and of the controller FMU)."""

    name: str
    type: str
    unit: Optional[str]
    description: str


#: the law's diagnostics, in the order the law computes them (``fmu_src.law.Diagnostics.values``)
DIAGNOSTICS = (
    Diagnostic("e1", "Real", "rad", "Heading error e1 = theta_d - theta, eq. (2a)"),
    Diagnostic("e2", "Real", "m", "Longitudinal error e2, eq. (2b)"),
    Diagnostic("e3", "Real", "m", "Lateral error e3, eq. (2c)"),
    Diagnostic("s_norm", "Real", None, "Norm of the sliding variable s, eq. (11)"),
    Diagnostic("u0_1", "Real", "rad/s", "Nominal control u0, first component (MPC or state feedback), eq. (18)"),
    Diagnostic("u0_2", "Real", "m/s", "Nominal control u0, second component, eq. (18)"),
    Diagnostic("u1_1", "Real", "rad/s", "Integral sliding-mode control u1, first component, eq. (13)"),
    Diagnostic("u1_2", "Real", "m/s", "Integral sliding-mode control u1, second component, eq. (13)"),
    Diagnostic("zeta", "Real", None, "ISMC gain zeta used at this step, eq. (14) or correction 6"),
    Diagnostic("mode", "Integer", None, f"Switching mode of eq. (18): {FEEDBACK} state feedback, {MPC} MPC"),
    Diagnostic("V_z", "Real", None, "Lyapunov function of the switching test, eq. (22)"),
    Diagnostic("mpc_status", "Integer", None,
               "Last MPC outcome: {none} none, {solved} solved, {failed} failed, {infeasible_empty_terminal_set} "
               "infeasible (empty E_f)".format(**MPC_STATUS_CODES)),
    Diagnostic("mpc_solve_time", "Real", "s", "Wall time of the last MPC solve"),
    Diagnostic("mpc_calls", "Integer", None, "Number of MPC instants so far"),
    Diagnostic("mpc_failures", "Integer", None, "Number of failed MPC instants so far (state feedback used instead)"),
    Diagnostic("saturated_v", "Boolean", None, "The computed v was outside V and has been clipped"),
    Diagnostic("saturated_omega", "Boolean", None, "The computed omega was outside W and has been clipped"),
    Diagnostic("z_lower_1", "Real", "rad", "Interval predictor, lower bound of e1, eq. (17)"),
    Diagnostic("z_lower_2", "Real", "m", "Interval predictor, lower bound of e2, eq. (17)"),
    Diagnostic("z_lower_3", "Real", "m", "Interval predictor, lower bound of e3, eq. (17)"),
    Diagnostic("z_upper_1", "Real", "rad", "Interval predictor, upper bound of e1, eq. (17)"),
    Diagnostic("z_upper_2", "Real", "m", "Interval predictor, upper bound of e2, eq. (17)"),
    Diagnostic("z_upper_3", "Real", "m", "Interval predictor, upper bound of e3, eq. (17)"),
    Diagnostic("included", "Boolean", None, "The measured e lies inside the predicted interval"),
)
DIAGNOSTIC_NAMES = tuple(d.name for d in DIAGNOSTICS)


class DesignNumber(NamedTuple):
    """One number of a design the controller shows as a calculated parameter: ``design.<section>[key]``."""

    name: str
    unit: Optional[str]
    description: str
    section: str
    key: str


#: the design numbers shown to the user as the controller's calculated parameters, in table order
DESIGN_NUMBERS = (
    DesignNumber("gamma", None, "ISMC margin gamma, Lemma 1", "ismc", "gamma"),
    DesignNumber("F_max", None, "Perturbation bound F_max, Lemma 1", "ismc", "F_max"),
    DesignNumber("A_max", None, "Uncertainty bound A_max, Lemma 1", "ismc", "A_max"),
    DesignNumber("beta", None, "beta of eq. (22) (corrected: certified decay rate of V)", "lmi", "beta"),
    DesignNumber("epsilon", None, "epsilon of eq. (22)", "switching", "epsilon"),
    DesignNumber("application_time", "s", "MPC application time h", "mpc", "application_time"),
    DesignNumber("v_max", "m/s", "Speed limit of V", "limits", "v_max"),
    DesignNumber("omega_max", "rad/s", "Turn-rate limit of W", "limits", "omega_max"),
)


def design_number(design, number: DesignNumber) -> float:
    """The value of ``number`` in ``design`` (a ``fmu_src.design_document.Design``), NaN where it has None."""
    value = getattr(design, number.section)[number.key]
    return float("nan") if value is None else float(value)


# ------------------------------------------------------------------------------------------------ the models

#: the perturbation kinds of the plant's d1, d2 (``plant_model.perturbation_from_dict``)
PERTURBATION_KINDS = ("constant", "sinusoid", "piecewise_random")
#: the reference FMU's kinds and the parameters of each (a table's waypoints are built in: ``fmu_src.fmi.reference``)
REFERENCE_PARAMETERS = {"figure_eight": ("ax", "ay", "wx", "wy", "cx", "cy"),
                        "circle": ("radius", "omega", "phase", "cx", "cy"), "table": ()}
#: theta_d is unwrapped along the way, at a cost that grows with the time jumped: the reference FMU is defined
#: for |t| <= 1e6 s (11.6 days), so that no start time or step keeps a host waiting
REFERENCE_MAX_TIME = 1e6


def _perturbation_vars(i: int, default: dict) -> tuple[Var, ...]:
    p = f"d{i}"
    return (
        Var(f"{p}_kind", "parameter", "fixed", "String", None,
            f"Kind of d{i}(t): {', '.join(PERTURBATION_KINDS[:-1])} or {PERTURBATION_KINDS[-1]}", default["kind"]),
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


_POSE_INPUTS = (("x", "m", "Robot position x"), ("y", "m", "Robot position y"), ("theta", "rad", "Robot heading"))
_REFERENCE_SIGNALS = (("x_d", "m", "Reference position x_d"), ("y_d", "m", "Reference position y_d"),
                      ("theta_d", "rad", "Reference heading theta_d (continuous)"),
                      ("v_d", "m/s", "Reference speed v_d"), ("omega_d", "rad/s", "Reference turn rate omega_d"))

REFERENCE_MODEL = Model(
    "UnicycleReference",
    "Reference trajectory of eq. (3): the paper's figure-eight (default), a circle or the waypoint table built in",
    (
        Var("kind", "parameter", "fixed", "String", None,
            "Trajectory: figure_eight, circle or table (the waypoints built in)", "figure_eight"),
        Var("ax", "parameter", "fixed", "Real", "m", "figure_eight: x_d = cx + ax c(wx t)", 1.0),
        Var("ay", "parameter", "fixed", "Real", "m", "figure_eight: y_d = cy + ay s(wy t)", 1.0),
        Var("wx", "parameter", "fixed", "Real", "rad/s", "figure_eight: angular frequency of x_d", 0.21),
        Var("wy", "parameter", "fixed", "Real", "rad/s", "figure_eight: angular frequency of y_d", 0.42),
        Var("cx", "parameter", "fixed", "Real", "m", "Centre x of the trajectory", 0.0),
        Var("cy", "parameter", "fixed", "Real", "m", "Centre y of the trajectory", 0.0),
        Var("radius", "parameter", "fixed", "Real", "m", "circle: radius", 1.0),
        Var("omega", "parameter", "fixed", "Real", "rad/s", "circle: angular rate (sign = direction)", 0.3),
        Var("phase", "parameter", "fixed", "Real", "rad", "circle: initial polar angle", 0.0),
        *(Var(n, "output", "continuous", "Real", u, d) for n, u, d in _REFERENCE_SIGNALS),
    ),
)

CONTROLLER_MODEL = Model(
    "UnicycleController",
    "Integral sliding-mode robust interval predictive controller for a perturbed unicycle "
    "(ISMC + interval predictor + LMI state feedback + MPC)",
    (
        Var("variant", "parameter", "fixed", "String", None,
            "Controller variant: corrected, paper or paper-published", "corrected"),
        *(Var(n, "input", "continuous", "Real", u, d, 0.0) for n, u, d in (*_POSE_INPUTS, *_REFERENCE_SIGNALS)),
        Var("v", "output", "continuous", "Real", "m/s", "Linear velocity command, eq. (5b), clipped to V"),
        Var("omega", "output", "continuous", "Real", "rad/s", "Angular velocity command, eq. (5a), clipped to W"),
        *(Var(d.name, "output", "continuous" if d.type == "Real" else "discrete", d.type, d.unit, d.description)
          for d in DIAGNOSTICS),
        *(Var(n.name, "calculatedParameter", "fixed", "Real", n.unit, n.description) for n in DESIGN_NUMBERS),
    ),
)

PLANT_MODEL = Model(
    "UnicyclePlant",
    "Perturbed unicycle kinematics, eq. (1): multiplicative perturbations d1, d2 on the inputs",
    (
        Var("x0", "parameter", "fixed", "Real", "m", "Initial position x", 1.5),
        Var("y0", "parameter", "fixed", "Real", "m", "Initial position y", 1.5),
        Var("theta0", "parameter", "fixed", "Real", "rad", "Initial heading", 1.5),
        Var("d_max", "parameter", "fixed", "Real", None,
            f"Upper bound of d1, d2 ({D_MAX_BOUNDS[0]:g} < d_max < {D_MAX_BOUNDS[1]:g})", 0.6),
        *_perturbation_vars(1, {"kind": "sinusoid", "offset": 0.5, "amplitude": 0.1, "frequency": 3.0,
                                "phase": 0.0}),
        *_perturbation_vars(2, {"kind": "sinusoid", "offset": 0.5, "amplitude": 0.1, "frequency": 1.0,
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
    ),
)

#: FMU model name -> model, in the order the FMUs are built and loaded
MODELS = {m.name: m for m in (REFERENCE_MODEL, CONTROLLER_MODEL, PLANT_MODEL)}


# ------------------------------------------------------------------------------------------------ the loop

#: element (instance) name -> FMU model name; the element names are the ones every system file and master uses
ELEMENTS = {"reference": REFERENCE_MODEL.name, "controller": CONTROLLER_MODEL.name, "plant": PLANT_MODEL.name}
#: the sequential (Gauss-Seidel) order: reference and pose at t_k into the controller, its fresh command into the
#: plant (no delay)
SEQUENTIAL_ORDER = ("controller", "plant", "reference")
#: the elements whose outputs after ``doStep(t_k, h)`` are their values over [t_k, t_k + h) (the sampled
#: controller), first in ``SEQUENTIAL_ORDER``: a master steps them at the last point t_N too and records a point
#: once they have stepped; the others' outputs after that step are their values at t_k + h
SAMPLED = ("controller",)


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
#: what a master records of each element at every point t_k, in the order of the result columns: the pose, the
#: reference, the commands and every diagnostic
RECORDED = {"plant": POSE, "reference": REFERENCE, "controller": (*COMMANDS, *DIAGNOSTIC_NAMES)}
#: the controller diagnostics a system exposes besides the pose, the reference and the commands: the tracking error
#: of eq. (2), the sliding variable's norm, the switching mode of eq. (18), the MPC counters and solve time, the
#: saturation flags and the predictor's inclusion flag (every signal ``orchestrator.summary`` needs)
MAIN_DIAGNOSTICS = ("e1", "e2", "e3", "s_norm", "mode", "mpc_calls", "mpc_failures", "mpc_solve_time",
                    "saturated_v", "saturated_omega", "included")
#: the system's outputs (element, variable): the pose, the reference, the commands and the main diagnostics
OUTPUTS = (*(("plant", n) for n in POSE), *(("reference", n) for n in REFERENCE),
           *(("controller", n) for n in (*COMMANDS, *MAIN_DIAGNOSTICS)))


def inputs_of(element: str) -> tuple[Connection, ...]:
    """The connections that drive the inputs of ``element``, in ``CONNECTIONS`` order."""
    return tuple(c for c in CONNECTIONS if c.target == element)

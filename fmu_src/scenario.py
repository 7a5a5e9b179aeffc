"""Scenario: the sets, perturbations, reference and tuning of Section V, loaded from TOML and validated.

Every value is checked on load; an invalid one raises ``ScenarioError`` (a ``fmu_src.validation.DocumentError``)
naming the field (or the file) and the rule, whatever the input (wrong types at any level, huge or tiny numbers, deep
nesting, unknown keys, bytes that are not UTF-8).  The rules shared with the other documents and the limits that
protect the machine or that a later layer needs (the FMI Integer of a seed, d_max, the horizon, the number of steps,
the file size) are ``fmu_src.validation``'s, checked before any work starts.  The reference bounds (v_d
min/max, max |w_d|) are computed from the trajectory over [0, stop_time], never typed in.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

from plant_model.perturbations import Perturbation, check_admissible, perturbation_from_dict

from . import validation
from .design_document import MPC_SOLVERS
from .reference import parse_waypoints, reference_from_dict, table_reference
from .validation import MAX_HORIZON, MAX_SAMPLES, DocumentError, exact, show

DEFAULT_MPC_SOLVER = "rti"
"""``mpc.solver`` when the scenario does not name one."""

MAX_TIME_BUDGET = 1.0
"""Largest ``mpc.time_budget``, a fraction of the application time h: a solve may take at most h."""

MAX_NAME_LENGTH = 64
"""Longest scenario ``name``; the name becomes part of the default output folder ``results/<name>-<variant>``."""

MAX_BOUNDS_GRID = 2 ** 20
"""Most grid points for the reference bounds (``bounds_grid_step``): the step is min(step_size, 1 ms), coarsened only
if stop_time needs more points than this (never beyond step_size, by MAX_SAMPLES); extrema between grid points are
refined anyway."""


class ScenarioError(DocumentError):
    """An invalid scenario value; the message names the field and the rule it breaks, on one line."""


_SCHEMA = {
    "name": str,
    "description": str,
    "stop_time": float,
    "step_size": float,
    "workspace": {"x": list, "y": list},
    "actuators": {"v": list, "omega": list},
    "perturbations": {"d_max": float, "d1": dict, "d2": dict},
    "reference": dict,
    "initial": {"pose": list, "interval_half_width": float},
    "ismc": {"gamma": float},
    "mpc": {"horizon": int, "prediction_step": float, "application_time": float, "W0": "weight",
            "W1": "weight", "W2": "weight", "solver": str, "time_budget": float},
    "switching": {"epsilon": float},
}


#: keys that may be left out, with the value they then take
_OPTIONAL = {"mpc.solver": DEFAULT_MPC_SOLVER, "mpc.time_budget": 0.0}


def _number(path: str, value, integer: bool = False) -> float:
    """``validation.number``, refusing with a ``ScenarioError``."""
    return validation.number(path, value, integer, ScenarioError)


def _positive(path: str, value, why: str = "") -> float:
    """``validation.positive``, refusing with a ``ScenarioError``."""
    return validation.positive(path, value, why, ScenarioError)


def _interval(path: str, value) -> tuple[float, float]:
    if not isinstance(value, list) or len(value) != 2:
        raise ScenarioError(f"{path}: expected [lower, upper], got {show(value)}")
    lo, hi = (_number(f"{path}[{i}]", v) for i, v in enumerate(value))
    if not lo < hi:
        raise ScenarioError(f"{path}: the set is empty or inverted (lower {exact(lo)} must be < upper {exact(hi)})")
    return (lo, hi)


def _check_keys(path: str, data: dict, schema: dict) -> None:
    where = path or "scenario"
    unknown = set(data) - set(schema)
    if unknown:
        raise ScenarioError(f"{where}: unknown key(s) {', '.join(sorted(map(show, unknown)))}; "
                            f"allowed: {', '.join(schema)}")
    missing = [k for k in schema if k not in data and f"{path}.{k}" not in _OPTIONAL]
    if missing:
        raise ScenarioError(f"{where}: missing key(s) {', '.join(missing)}")


def _check_steps(stop_time: float, step_size: float) -> None:
    """stop_time is a whole number of steps, at most MAX_SAMPLES of them."""
    steps = stop_time / step_size
    if steps > MAX_SAMPLES:
        raise ScenarioError(f"stop_time: stop_time / step_size = {exact(steps)} steps exceeds the limit of "
                            f"{MAX_SAMPLES} (MAX_SAMPLES)")
    n = round(steps)
    if abs(steps - n) > 1e-6:
        lo, hi = math.floor(steps), math.ceil(steps)
        # the count with as many digits as it takes not to look whole (40000.01, not 40000)
        count = next((c for p in range(6, 17) if float(c := f"{steps:.{p}g}") != round(float(c))), exact(steps))
        raise ScenarioError(f"stop_time: {exact(stop_time)} s is not a whole number of steps of step_size = "
                            f"{exact(step_size)} s ({count} steps); use stop_time = {lo * step_size:.12g} or "
                            f"{hi * step_size:.12g} s, or step_size = {stop_time / lo:.12g} or {stop_time / hi:.12g} s")


def _perturbation(field: str, table, d_max: float, stop_time: float) -> Perturbation:
    """The profile of ``perturbations.d1`` or ``d2``: built by ``plant_model.perturbations``, whose errors are
    reported as ``ScenarioError`` naming ``field``; its values are numbers (a seed one of ``validation.seed``) and
    it must be finite on [0, stop_time], so that the plant can evaluate it at every step."""
    if isinstance(table, dict):
        for key, value in table.items():
            path = f"{field}.{key}" if isinstance(key, str) and key.isidentifier() else f"{field}[{show(key)}]"
            if not isinstance(key, str):
                raise ScenarioError(f"{path}: keys must be strings")
            if key == "kind":
                if not isinstance(value, str):
                    raise ScenarioError(f"{path}: expected a string naming the kind, got {show(value)}")
            elif key == "seed":
                validation.seed(path, value, error=ScenarioError)
            else:
                _number(path, value)
    try:
        profile = perturbation_from_dict(table, field)
        check_admissible(profile, d_max, field)
    except (ValueError, TypeError, ArithmeticError) as exc:  # ValueError is its contract, the rest a safety net
        message = str(exc)
        raise ScenarioError(message if message.startswith(field) else f"{field}: {message}") from None
    try:
        finite = all(math.isfinite(profile(t)) for t in (0.0, stop_time))
    except (ValueError, ArithmeticError):
        finite = False
    if not finite:
        raise ScenarioError(f"{field}: must be finite at every t in [0, stop_time] but cannot be evaluated at "
                            f"t = {exact(stop_time)} s (its frequency * t or t / hold overflows)")
    return profile


def read_waypoints(reference: dict, folder: Path) -> dict:
    """``reference`` with its waypoint file read: a table reference ``{"kind": "table", "file": "<name>.csv", ...}``
    becomes ``{"kind": "table", "t": [...], "x": [...], "y": [...], ...}`` (any other table is returned as it is).

    The file name is a relative path ending in .csv, without '..', taken relative to ``folder`` (the scenario
    file's); the file is UTF-8 CSV of at most ``validation.MAX_FILE_BYTES`` (``fmu_src.reference.parse_waypoints``),
    its numbers within ``validation.MAX_MAGNITUDE``, its waypoints checked by ``fmu_src.reference.table_reference``:
    every problem is a ``ScenarioError`` "reference.file: <path>: line <n>: ...".  The waypoints are copied into the
    scenario, so the scenario (``to_dict``, a reproducer, the reference FMU) never needs the file again.
    """
    if not (isinstance(reference, dict) and reference.get("kind") == "table" and "file" in reference):
        return reference
    name = reference["file"]
    relative = Path(name) if isinstance(name, str) and name and "\0" not in name else None
    if (relative is None or relative.is_absolute() or ".." in relative.parts
            or relative.suffix.lower() != ".csv"):
        raise ScenarioError(f"reference.file: expected the name of a .csv file relative to the scenario file's folder "
                            f"(no absolute path, no '..'), got {show(name)}")
    clash = sorted({"t", "x", "y"} & set(reference))
    if clash:
        raise ScenarioError(f"reference: give the waypoints either in reference.file or inline as t, x, y, not both "
                            f"(found {', '.join(clash)})")
    path = folder / relative
    where = f"reference.file: {path}"
    text = validation.read_text(path, "waypoint file", ScenarioError, ".csv", "CSV", "reference.file: ")
    try:
        t, x, y, lines = parse_waypoints(text, where)
    except ValueError as exc:
        raise ScenarioError(str(exc)) from None

    def label(i, column):
        return f"{where}: line {lines[i]}, {column}"

    for column, values in (("t", t), ("x", x), ("y", y)):
        for i, value in enumerate(values):
            _number(label(i, column), value)
    try:
        table_reference(t, x, y, reference.get("periodic", False), "reference", label)
    except ValueError as exc:
        raise ScenarioError(f"{exc} ({where})" if not str(exc).startswith(where) else str(exc)) from None
    return {**{k: v for k, v in reference.items() if k != "file"}, "t": t, "x": x, "y": y}


@dataclass(frozen=True)
class Scenario:
    """A validated scenario.  Build it with ``Scenario.from_dict``, ``from_toml`` or ``preset``."""

    name: str
    description: str
    stop_time: float
    step_size: float
    x_set: tuple[float, float]
    y_set: tuple[float, float]
    v_set: tuple[float, float]
    omega_set: tuple[float, float]
    d_max: float
    d1: Perturbation
    d2: Perturbation
    reference_spec: dict
    pose0: tuple[float, float, float]
    interval_half_width: float
    gamma: float
    horizon: int
    prediction_step: float
    application_time: float
    W0: tuple[float, ...]
    W1: tuple[float, ...]
    W2: tuple[float, ...]
    mpc_solver: str
    time_budget: float
    epsilon: float
    reference_bounds: dict

    # ----------------------------------------------------------------- construction
    @classmethod
    def from_dict(cls, data: dict) -> "Scenario":
        """Validate a nested dict (the TOML layout of ``scenarios/paper.toml``); the input is not modified."""
        if not isinstance(data, dict):
            raise ScenarioError(f"scenario: expected a table, got {type(data).__name__}")
        _check_keys("", data, _SCHEMA)
        for section, spec in _SCHEMA.items():
            if isinstance(spec, dict):
                if not isinstance(data[section], dict):
                    raise ScenarioError(f"{section}: expected a table, got {show(data[section])}")
                _check_keys(section, data[section], spec)
        name = validation.name(data["name"], MAX_NAME_LENGTH, "results/<name>-<variant>", ScenarioError)
        if not isinstance(data["description"], str):
            raise ScenarioError(f"description: expected a string, got {show(data['description'])}")

        stop_time = _positive("stop_time", data["stop_time"])
        step_size = _positive("step_size", data["step_size"])
        if step_size > stop_time:
            raise ScenarioError(f"step_size: must not exceed stop_time ({exact(stop_time)}), got {exact(step_size)}")
        _check_steps(stop_time, step_size)

        ws, act = data["workspace"], data["actuators"]
        x_set, y_set = _interval("workspace.x", ws["x"]), _interval("workspace.y", ws["y"])
        v_set, w_set = _interval("actuators.v", act["v"]), _interval("actuators.omega", act["omega"])
        for path, (lo, hi) in (("actuators.v", v_set), ("actuators.omega", w_set)):
            if not lo < 0.0 < hi:
                raise ScenarioError(f"{path}: must contain 0 strictly inside (the paper's sets are [-max, max])")

        pert = data["perturbations"]
        d_max = validation.d_max("perturbations.d_max", pert["d_max"], ScenarioError)
        profiles = [_perturbation(f"perturbations.{key}", pert[key], d_max, stop_time) for key in ("d1", "d2")]

        try:
            reference = reference_from_dict(data["reference"], "reference")
        except ValueError as exc:
            raise ScenarioError(str(exc)) from None
        for key, value in data["reference"].items():
            if key in ("t", "x", "y") and data["reference"]["kind"] == "table":
                for i, v in enumerate(value):
                    _number(f"reference.{key}[{i}]", v)
            elif key not in ("kind", "periodic"):
                _number(f"reference.{key}", value)
        if reference.end_time < stop_time:
            raise ScenarioError(f"reference: the waypoint table ends at t = {exact(reference.end_time)} s, before "
                                f"stop_time = {exact(stop_time)} s; add waypoints up to stop_time, or end the path on "
                                f"its first waypoint and set reference.periodic = true")

        ini = data["initial"]
        if not isinstance(ini["pose"], list) or len(ini["pose"]) != 3:
            raise ScenarioError(f"initial.pose: expected [x0, y0, theta0], got {show(ini['pose'])}")
        pose0 = tuple(_number(f"initial.pose[{i}]", p) for i, p in enumerate(ini["pose"]))
        if not (x_set[0] <= pose0[0] <= x_set[1] and y_set[0] <= pose0[1] <= y_set[1]):
            raise ScenarioError(f"initial.pose: (x0, y0) = ({exact(pose0[0])}, {exact(pose0[1])}) lies outside the "
                                "workspace")
        half_width = _number("initial.interval_half_width", ini["interval_half_width"])
        if half_width < 0:
            raise ScenarioError(f"initial.interval_half_width: must be >= 0, got {exact(half_width)}")

        gamma = _positive("ismc.gamma", data["ismc"]["gamma"], " (Lemma 1)")

        mpc = data["mpc"]
        horizon = _number("mpc.horizon", mpc["horizon"], integer=True)
        if not 1 <= horizon <= MAX_HORIZON:
            raise ScenarioError(f"mpc.horizon: N must lie in [1, {MAX_HORIZON}] (MAX_HORIZON), got {horizon}")
        pred_step = _positive("mpc.prediction_step", mpc["prediction_step"])
        app_time = _positive("mpc.application_time", mpc["application_time"], " (the application time h)")
        if app_time >= horizon * pred_step:
            raise ScenarioError(f"mpc.application_time: h must lie in (0, T) with T = N * prediction_step "
                                f"= {exact(horizon * pred_step)}, got {exact(app_time)}")
        if app_time < step_size:
            raise ScenarioError(f"mpc.application_time: h must be >= step_size ({exact(step_size)}), got "
                                f"{exact(app_time)}")
        weights = {}
        for key, size in (("W0", 6), ("W1", 6), ("W2", 2)):
            w = mpc[key]
            if isinstance(w, list):
                if len(w) != size:
                    raise ScenarioError(f"mpc.{key}: expected a number or a list of {size} diagonal entries, "
                                        f"got a list of {len(w)}")
                diag = tuple(_number(f"mpc.{key}[{i}]", v) for i, v in enumerate(w))
            else:
                diag = (_number(f"mpc.{key}", w),) * size
            if min(diag) < 0:
                raise ScenarioError(f"mpc.{key}: weights must be >= 0 (Problem 1), got {diag}")
            weights[key] = diag

        solver = mpc.get("solver", _OPTIONAL["mpc.solver"])
        if not isinstance(solver, str) or solver not in MPC_SOLVERS:
            raise ScenarioError(f"mpc.solver: must be one of {', '.join(map(repr, MPC_SOLVERS))}, got {show(solver)}")
        time_budget = _number("mpc.time_budget", mpc.get("time_budget", _OPTIONAL["mpc.time_budget"]))
        if not 0.0 <= time_budget <= MAX_TIME_BUDGET:
            raise ScenarioError(f"mpc.time_budget: a fraction of h in [0, {MAX_TIME_BUDGET:g}] (0 = no budget), got "
                                f"{exact(time_budget)}")

        epsilon = _positive("switching.epsilon", data["switching"]["epsilon"], " (eq. (22))")

        bounds = reference.bounds(stop_time, bounds_grid_step(stop_time, step_size))
        if not bounds["v_d_min"] > 1e-6 * bounds["v_d_max"]:
            raise ScenarioError(f"reference: v_d must be > 0 everywhere on [0, stop_time] (above 1e-6 v_d,max); it reaches "
                                f"{exact(bounds['v_d_min'])} at t = {exact(bounds['t_v_d_min'])} s")
        if not bounds["v_d_max"] <= min(-v_set[0], v_set[1]):
            raise ScenarioError(f"reference: v_d reaches {exact(bounds['v_d_max'])}, outside actuators.v")
        if not bounds["omega_d_max"] <= min(-w_set[0], w_set[1]):
            raise ScenarioError(f"reference: |w_d| reaches {exact(bounds['omega_d_max'])}, outside actuators.omega")
        x_max, y_max = min(-x_set[0], x_set[1]), min(-y_set[0], y_set[1])
        if not (bounds["x_d_abs_max"] <= x_max and bounds["y_d_abs_max"] <= y_max):
            outside = [(t, x, y) for t, x, y in zip(*(data["reference"].get(c, ()) for c in "txy"))
                       if not (abs(x) <= x_max and abs(y) <= y_max)]
            where = (f": the waypoint at t = {exact(outside[0][0])} s, ({exact(outside[0][1])}, "
                     f"{exact(outside[0][2])}), lies outside"
                     if outside else f": max |x_d| = {bounds['x_d_abs_max']:.6g} (|x| <= {exact(x_max)} allowed), "
                     "max "
                     f"|y_d| = {bounds['y_d_abs_max']:.6g} (|y| <= {exact(y_max)} allowed)")
            raise ScenarioError(f"reference: the trajectory leaves the workspace (Section III assumes it stays "
                                f"inside){where}")

        return cls(
            name=name, description=data["description"], stop_time=stop_time, step_size=step_size,
            x_set=x_set, y_set=y_set, v_set=v_set, omega_set=w_set, d_max=d_max, d1=profiles[0],
            d2=profiles[1], reference_spec=reference.to_dict() if data["reference"]["kind"] == "table"
            else dict(data["reference"]), pose0=pose0,
            interval_half_width=half_width, gamma=gamma, horizon=horizon, prediction_step=pred_step,
            application_time=app_time, W0=weights["W0"], W1=weights["W1"], W2=weights["W2"], mpc_solver=solver,
            time_budget=time_budget, epsilon=epsilon,
            reference_bounds=bounds,
        )

    @classmethod
    def from_toml(cls, path: str | Path) -> "Scenario":
        """Load and validate a TOML scenario file (``validation.read_toml``: UTF-8, at most ``MAX_FILE_BYTES``
        bytes)."""
        path = Path(path)
        data = validation.read_toml(path, "scenario file", ScenarioError)
        if isinstance(data.get("reference"), dict):
            data["reference"] = read_waypoints(data["reference"], path.parent)
        return cls.from_dict(data)

    @classmethod
    def preset(cls, name: str = "paper") -> "Scenario":
        """A scenario shipped with the package (``fmu_src/scenarios/<name>.toml``)."""
        validation.preset(name, preset_names(), "scenario", ScenarioError)
        folder = resources.files(__package__).joinpath("scenarios")
        data = validation.parse_toml(folder.joinpath(f"{name}.toml").read_text(), f"preset {name}", ScenarioError)
        if isinstance(data.get("reference"), dict):
            with resources.as_file(folder) as path:
                data["reference"] = read_waypoints(data["reference"], Path(path))
        return cls.from_dict(data)

    @classmethod
    def load(cls, name_or_path: str | Path) -> "Scenario":
        """A scenario file or a preset, as ``validation.preset_or_path`` tells them apart."""
        found = validation.preset_or_path(name_or_path, preset_names(), "scenario", error=ScenarioError)
        return cls.from_toml(found) if isinstance(found, Path) else cls.preset(found)

    def replace(self, **changes) -> "Scenario":
        """A new validated scenario with some TOML-level fields changed, e.g. ``replace(initial={"pose": [...]})``."""
        data = self.to_dict()
        for key, value in changes.items():
            if isinstance(value, dict) and isinstance(data.get(key), dict) and key != "reference":
                data[key].update(value)
            else:
                data[key] = value
        return Scenario.from_dict(data)

    # ----------------------------------------------------------------- derived quantities
    def reference(self):
        """A fresh reference trajectory object."""
        return reference_from_dict(self.reference_spec)

    @property
    def v_max(self) -> float:
        return min(-self.v_set[0], self.v_set[1])

    @property
    def omega_max(self) -> float:
        return min(-self.omega_set[0], self.omega_set[1])

    def to_dict(self) -> dict:
        """The TOML layout, suitable for ``from_dict`` (round trip)."""
        def weight(w):
            return w[0] if len(set(w)) == 1 else list(w)

        return {
            "name": self.name, "description": self.description, "stop_time": self.stop_time,
            "step_size": self.step_size,
            "workspace": {"x": list(self.x_set), "y": list(self.y_set)},
            "actuators": {"v": list(self.v_set), "omega": list(self.omega_set)},
            "perturbations": {"d_max": self.d_max, "d1": self.d1.to_dict(), "d2": self.d2.to_dict()},
            "reference": dict(self.reference_spec),
            "initial": {"pose": list(self.pose0), "interval_half_width": self.interval_half_width},
            "ismc": {"gamma": self.gamma},
            "mpc": {"horizon": self.horizon, "prediction_step": self.prediction_step,
                    "application_time": self.application_time, "W0": weight(self.W0), "W1": weight(self.W1),
                    "W2": weight(self.W2), "solver": self.mpc_solver, "time_budget": self.time_budget},
            "switching": {"epsilon": self.epsilon},
        }


def bounds_grid_step(stop_time: float, step_size: float) -> float:
    """The grid step of the reference bounds: min(step_size, 1 ms), or stop_time / MAX_BOUNDS_GRID if coarser."""
    return max(min(step_size, 1e-3), stop_time / MAX_BOUNDS_GRID)


def preset_names() -> list[str]:
    """Names of the scenarios shipped in ``fmu_src/scenarios``."""
    folder = resources.files(__package__).joinpath("scenarios")
    return sorted(p.name[:-5] for p in folder.iterdir() if p.name.endswith(".toml"))

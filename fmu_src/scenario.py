"""Scenario: the sets, perturbations, reference and tuning of Section V, loaded from TOML and validated.

Every value is checked on load; an invalid one raises ``ScenarioError`` naming the field and the rule.  The
reference bounds (v_d min/max, max |w_d|) are computed from the trajectory over [0, stop_time], never typed in.
"""

from __future__ import annotations

import copy
import math
import tomllib
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

from plant_model.perturbations import Perturbation, check_admissible, perturbation_from_dict

from .reference import reference_from_dict


class ScenarioError(ValueError):
    """An invalid scenario value; the message names the field and the rule it breaks."""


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
            "W1": "weight", "W2": "weight"},
    "switching": {"epsilon": float},
}


def _number(path: str, value, integer: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ScenarioError(f"{path}: expected a number, got {value!r}")
    if not math.isfinite(value):
        raise ScenarioError(f"{path}: must be finite, got {value!r}")
    if integer and int(value) != value:
        raise ScenarioError(f"{path}: must be an integer, got {value!r}")
    return int(value) if integer else float(value)


def _interval(path: str, value) -> tuple[float, float]:
    if not isinstance(value, list) or len(value) != 2:
        raise ScenarioError(f"{path}: expected [lower, upper], got {value!r}")
    lo, hi = (_number(f"{path}[{i}]", v) for i, v in enumerate(value))
    if not lo < hi:
        raise ScenarioError(f"{path}: the set is empty or inverted (lower {lo:g} must be < upper {hi:g})")
    return (lo, hi)


def _check_keys(path: str, data: dict, schema: dict) -> None:
    unknown = set(data) - set(schema)
    if unknown:
        where = f"{path}: " if path else ""
        raise ScenarioError(f"{where}unknown key(s) {', '.join(sorted(unknown))}; allowed: {', '.join(schema)}")
    missing = [k for k in schema if k not in data]
    if missing:
        where = f"{path}: " if path else ""
        raise ScenarioError(f"{where}missing key(s) {', '.join(missing)}")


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
    epsilon: float
    reference_bounds: dict

    # ----------------------------------------------------------------- construction
    @classmethod
    def from_dict(cls, data: dict) -> "Scenario":
        """Validate a nested dict (the TOML layout of ``scenarios/paper.toml``)."""
        if not isinstance(data, dict):
            raise ScenarioError("scenario: expected a table")
        data = copy.deepcopy(data)
        _check_keys("", data, _SCHEMA)
        for section, spec in _SCHEMA.items():
            if isinstance(spec, dict):
                if not isinstance(data[section], dict):
                    raise ScenarioError(f"{section}: expected a table")
                _check_keys(section, data[section], spec)
        for key in ("name", "description"):
            if not isinstance(data[key], str) or (key == "name" and not data[key].strip()):
                raise ScenarioError(f"{key}: expected a non-empty string")

        stop_time = _number("stop_time", data["stop_time"])
        step_size = _number("step_size", data["step_size"])
        if stop_time <= 0:
            raise ScenarioError(f"stop_time: must be > 0, got {stop_time:g}")
        if step_size <= 0:
            raise ScenarioError(f"step_size: must be > 0, got {step_size:g}")
        if step_size > stop_time:
            raise ScenarioError(f"step_size: must not exceed stop_time ({stop_time:g}), got {step_size:g}")

        ws, act = data["workspace"], data["actuators"]
        x_set, y_set = _interval("workspace.x", ws["x"]), _interval("workspace.y", ws["y"])
        v_set, w_set = _interval("actuators.v", act["v"]), _interval("actuators.omega", act["omega"])
        for path, (lo, hi) in (("actuators.v", v_set), ("actuators.omega", w_set)):
            if not lo < 0.0 < hi:
                raise ScenarioError(f"{path}: must contain 0 strictly inside (the paper's sets are [-max, max])")

        pert = data["perturbations"]
        d_max = _number("perturbations.d_max", pert["d_max"])
        if not 0.0 < d_max < 1.0:
            raise ScenarioError(f"perturbations.d_max: must satisfy 0 < d_max < 1, got {d_max:g}")
        profiles = []
        for key in ("d1", "d2"):
            try:
                profile = perturbation_from_dict(pert[key], f"perturbations.{key}")
                check_admissible(profile, d_max, f"perturbations.{key}")
            except ScenarioError:
                raise
            except ValueError as exc:
                raise ScenarioError(str(exc)) from None
            profiles.append(profile)

        try:
            reference = reference_from_dict(data["reference"], "reference")
        except ValueError as exc:
            raise ScenarioError(str(exc)) from None

        ini = data["initial"]
        if not isinstance(ini["pose"], list) or len(ini["pose"]) != 3:
            raise ScenarioError(f"initial.pose: expected [x0, y0, theta0], got {ini['pose']!r}")
        pose0 = tuple(_number(f"initial.pose[{i}]", p) for i, p in enumerate(ini["pose"]))
        if not (x_set[0] <= pose0[0] <= x_set[1] and y_set[0] <= pose0[1] <= y_set[1]):
            raise ScenarioError(f"initial.pose: (x0, y0) = ({pose0[0]:g}, {pose0[1]:g}) lies outside the workspace")
        half_width = _number("initial.interval_half_width", ini["interval_half_width"])
        if half_width < 0:
            raise ScenarioError(f"initial.interval_half_width: must be >= 0, got {half_width:g}")

        gamma = _number("ismc.gamma", data["ismc"]["gamma"])
        if gamma <= 0:
            raise ScenarioError(f"ismc.gamma: must be > 0 (Lemma 1), got {gamma:g}")

        mpc = data["mpc"]
        horizon = _number("mpc.horizon", mpc["horizon"], integer=True)
        if horizon < 1:
            raise ScenarioError(f"mpc.horizon: N must be >= 1, got {horizon}")
        pred_step = _number("mpc.prediction_step", mpc["prediction_step"])
        app_time = _number("mpc.application_time", mpc["application_time"])
        if pred_step <= 0:
            raise ScenarioError(f"mpc.prediction_step: must be > 0, got {pred_step:g}")
        if app_time <= 0:
            raise ScenarioError(f"mpc.application_time: h must be > 0, got {app_time:g}")
        if app_time >= horizon * pred_step:
            raise ScenarioError(f"mpc.application_time: h must lie in (0, T) with T = N * prediction_step "
                                f"= {horizon * pred_step:g}, got {app_time:g}")
        if app_time < step_size:
            raise ScenarioError(f"mpc.application_time: h must be >= step_size ({step_size:g}), got {app_time:g}")
        weights = {}
        for key, size in (("W0", 6), ("W1", 6), ("W2", 2)):
            w = mpc[key]
            diag = [w] * size if not isinstance(w, list) else w
            if len(diag) != size:
                raise ScenarioError(f"mpc.{key}: expected a number or a list of {size} diagonal entries")
            diag = tuple(_number(f"mpc.{key}", v) for v in diag)
            if min(diag) < 0:
                raise ScenarioError(f"mpc.{key}: weights must be >= 0 (Problem 1), got {diag}")
            weights[key] = diag

        epsilon = _number("switching.epsilon", data["switching"]["epsilon"])
        if epsilon <= 0:
            raise ScenarioError(f"switching.epsilon: must be > 0, eq. (22), got {epsilon:g}")

        bounds = reference.bounds(stop_time, min(step_size, 1e-3))
        if bounds["v_d_min"] <= 1e-6 * bounds["v_d_max"]:
            raise ScenarioError(f"reference: v_d must be > 0 everywhere on [0, stop_time] (above 1e-6 v_d,max); it reaches "
                                f"{bounds['v_d_min']:g} at t = {bounds['t_v_d_min']:g} s")
        if bounds["v_d_max"] > min(-v_set[0], v_set[1]):
            raise ScenarioError(f"reference: v_d reaches {bounds['v_d_max']:g}, outside actuators.v")
        if bounds["omega_d_max"] > min(-w_set[0], w_set[1]):
            raise ScenarioError(f"reference: |w_d| reaches {bounds['omega_d_max']:g}, outside actuators.omega")
        if bounds["x_d_abs_max"] > min(-x_set[0], x_set[1]) or bounds["y_d_abs_max"] > min(-y_set[0], y_set[1]):
            raise ScenarioError("reference: the trajectory leaves the workspace (Section III assumes it stays inside)")

        return cls(
            name=data["name"], description=data["description"], stop_time=stop_time, step_size=step_size,
            x_set=x_set, y_set=y_set, v_set=v_set, omega_set=w_set, d_max=d_max, d1=profiles[0],
            d2=profiles[1], reference_spec=dict(data["reference"]), pose0=pose0,
            interval_half_width=half_width, gamma=gamma, horizon=horizon, prediction_step=pred_step,
            application_time=app_time, W0=weights["W0"], W1=weights["W1"], W2=weights["W2"], epsilon=epsilon,
            reference_bounds=bounds,
        )

    @classmethod
    def from_toml(cls, path: str | Path) -> "Scenario":
        """Load and validate a TOML scenario file."""
        path = Path(path)
        try:
            data = tomllib.loads(path.read_text())
        except FileNotFoundError:
            raise ScenarioError(f"scenario file not found: {path}") from None
        except tomllib.TOMLDecodeError as exc:
            raise ScenarioError(f"{path}: not valid TOML ({exc})") from None
        return cls.from_dict(data)

    @classmethod
    def preset(cls, name: str = "paper") -> "Scenario":
        """A scenario shipped with the package (``fmu_src/scenarios/<name>.toml``)."""
        available = preset_names()
        if name not in available:
            raise ScenarioError(f"unknown scenario preset {name!r}; available: {', '.join(available)}")
        return cls.from_dict(tomllib.loads(resources.files(__package__).joinpath(f"scenarios/{name}.toml").read_text()))

    @classmethod
    def load(cls, name_or_path: str | Path) -> "Scenario":
        """A preset name, or a path to a TOML file."""
        text = str(name_or_path)
        if text.endswith(".toml") or Path(text).exists():
            return cls.from_toml(text)
        return cls.preset(text)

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
                    "W2": weight(self.W2)},
            "switching": {"epsilon": self.epsilon},
        }


def preset_names() -> list[str]:
    """Names of the scenarios shipped in ``fmu_src/scenarios``."""
    folder = resources.files(__package__).joinpath("scenarios")
    return sorted(p.name[:-5] for p in folder.iterdir() if p.name.endswith(".toml"))

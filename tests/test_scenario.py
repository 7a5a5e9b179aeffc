"""Tests of fmu_src/scenario.py: the paper preset, computed reference bounds, TOML round trip and validation."""

from __future__ import annotations

import copy
import json
import math
from importlib import resources

import numpy as np
import pytest

from fmu_src.scenario import Scenario, ScenarioError, preset_names


@pytest.fixture(scope="module")
def paper() -> Scenario:
    return Scenario.preset("paper")


@pytest.fixture()
def base(paper) -> dict:
    """A fresh, mutable copy of the paper scenario in its TOML layout."""
    return copy.deepcopy(paper.to_dict())


def _set(data: dict, path: tuple, value) -> dict:
    node = data
    for key in path[:-1]:
        node = node[key]
    node[path[-1]] = value
    return data


def _toml_value(value) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return json.dumps(value)
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        return repr(value)
    if isinstance(value, list):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    if isinstance(value, dict):
        return "{ " + ", ".join(f"{k} = {_toml_value(v)}" for k, v in value.items()) + " }"
    raise TypeError(value)


def to_toml(data: dict) -> str:
    """A minimal TOML writer for the scenario layout (top-level scalars, then one table per section)."""
    lines = [f"{k} = {_toml_value(v)}" for k, v in data.items() if not isinstance(v, dict)]
    for section, table in data.items():
        if isinstance(table, dict):
            lines.append(f"\n[{section}]")
            lines += [f"{k} = {_toml_value(v)}" for k, v in table.items()]
    return "\n".join(lines) + "\n"


# ----------------------------------------------------------------------------------------------- the preset
def test_paper_preset_loads(paper):
    assert "paper" in preset_names()
    assert paper.name == "paper"
    assert paper.x_set == (-1.6, 1.6) and paper.y_set == (-1.6, 1.6)
    assert paper.v_set == (-5.0, 5.0) and paper.omega_set == (-9.0, 9.0)
    assert paper.v_max == 5.0 and paper.omega_max == 9.0
    assert paper.d_max == 0.6
    assert paper.pose0 == (1.5, 1.5, 1.5)
    assert paper.horizon == 5 and isinstance(paper.horizon, int)
    assert paper.step_size == 0.001 and paper.stop_time == 40.0
    # d1 = 0.5 + 0.1 s(3t), d2 = 0.5 + 0.1 c(t)
    for t in np.linspace(0.0, 40.0, 17):
        assert paper.d1(t) == pytest.approx(0.5 + 0.1 * math.sin(3 * t), abs=1e-15)
        assert paper.d2(t) == pytest.approx(0.5 + 0.1 * math.cos(t), abs=1e-15)


def test_package_file_equals_preset(paper):
    path = resources.files("fmu_src").joinpath("scenarios/paper.toml")
    assert Scenario.from_toml(str(path)) == paper
    assert Scenario.load(str(path)) == paper
    assert Scenario.load("paper") == paper


def test_unknown_preset_names_available():
    with pytest.raises(ScenarioError, match="unknown scenario preset 'nope'.*paper"):
        Scenario.preset("nope")


def test_reference_bounds_match_the_equations(paper):
    rb = paper.reference_bounds
    assert rb["v_d_max"] == pytest.approx(0.4696, abs=1e-4)
    assert rb["omega_d_max"] == pytest.approx(1.2246, abs=1e-4)
    assert rb["v_d_min"] == pytest.approx(0.1462, abs=1e-4)
    period = 2 * math.pi / 0.21  # 29.92 s
    assert math.fmod(rb["t_omega_d_max"], period) == pytest.approx(3.60, abs=0.02)
    # independently, from x_d = c(0.21 t), y_d = s(0.42 t) on a fine grid
    t = np.linspace(0.0, 40.0, 400_001)
    dx, dy = -0.21 * np.sin(0.21 * t), 0.42 * np.cos(0.42 * t)
    ddx, ddy = -0.21 ** 2 * np.cos(0.21 * t), -0.42 ** 2 * np.sin(0.42 * t)
    v = np.hypot(dx, dy)
    w = (dx * ddy - dy * ddx) / v ** 2
    assert rb["v_d_max"] == pytest.approx(v.max(), abs=1e-6)
    assert rb["v_d_min"] == pytest.approx(v.min(), abs=1e-6)
    assert rb["omega_d_max"] == pytest.approx(np.abs(w).max(), abs=1e-5)


def test_reference_bounds_are_computed_not_typed(paper):
    """Slowing the figure-eight by k scales v_d and w_d by k: the bounds follow the reference."""
    k = 0.5
    slow = paper.replace(reference={"kind": "figure_eight", "ax": 1.0, "ay": 1.0, "wx": 0.21 * k, "wy": 0.42 * k},
                         stop_time=80.0)
    for key in ("v_d_max", "v_d_min", "omega_d_max"):
        assert slow.reference_bounds[key] == pytest.approx(k * paper.reference_bounds[key], rel=1e-5)
    circle = paper.replace(reference={"kind": "circle", "radius": 0.8, "omega": 0.3})
    assert circle.reference_bounds["v_d_min"] == pytest.approx(0.24, rel=1e-12)
    assert circle.reference_bounds["v_d_max"] == pytest.approx(0.24, rel=1e-12)
    assert circle.reference_bounds["omega_d_max"] == pytest.approx(0.3, rel=1e-12)


# ----------------------------------------------------------------------------------------------- round trips
def test_dict_round_trip(paper):
    assert Scenario.from_dict(paper.to_dict()) == paper


def test_toml_round_trip(paper, tmp_path):
    path = tmp_path / "paper_copy.toml"
    path.write_text(to_toml(paper.to_dict()))
    again = Scenario.from_toml(path)
    assert again == paper
    assert again.to_dict() == paper.to_dict()


def test_toml_round_trip_of_a_modified_scenario(paper, tmp_path):
    sc = paper.replace(
        name="modified",
        initial={"pose": [-0.5, 0.25, 0.3]},
        perturbations={"d1": {"kind": "piecewise_random", "low": -0.4, "high": 0.3, "hold": 0.7, "seed": 11},
                       "d2": {"kind": "constant", "value": -0.2}},
        mpc={"W1": [1.0, 2.0, 3.0, 4.0, 5.0, 6.0]},
    )
    assert sc.pose0 == (-0.5, 0.25, 0.3)
    assert sc.interval_half_width == paper.interval_half_width  # replace merges sections
    path = tmp_path / "modified.toml"
    path.write_text(to_toml(sc.to_dict()))
    assert Scenario.from_toml(path) == sc


def test_replace_validates(paper):
    with pytest.raises(ScenarioError, match="perturbations.d_max"):
        paper.replace(perturbations={"d_max": 1.5})
    assert paper.d_max == 0.6  # the original is untouched


# ----------------------------------------------------------------------------------------------- validation
SIN = {"kind": "sinusoid", "frequency": 1.0}

INVALID = {
    # rule id: (path, value, field named in the message)
    "d_max_equal_1": (("perturbations", "d_max"), 1.0, "perturbations.d_max"),
    "d_max_above_1": (("perturbations", "d_max"), 1.2, "perturbations.d_max"),
    "d_max_zero": (("perturbations", "d_max"), 0.0, "perturbations.d_max"),
    "d_max_negative": (("perturbations", "d_max"), -0.3, "perturbations.d_max"),
    "d1_reaches_below_minus_1": (("perturbations", "d1"), dict(SIN, offset=-0.5, amplitude=0.6), "perturbations.d1"),
    "d2_reaches_minus_1_exactly": (("perturbations", "d2"), dict(SIN, offset=-0.5, amplitude=0.5),
                                   "perturbations.d2"),
    "d1_constant_minus_1": (("perturbations", "d1"), {"kind": "constant", "value": -1.0}, "perturbations.d1"),
    "d2_above_d_max": (("perturbations", "d2"), dict(SIN, offset=0.5, amplitude=0.2), "perturbations.d2"),
    "d1_constant_above_d_max": (("perturbations", "d1"), {"kind": "constant", "value": 0.61}, "perturbations.d1"),
    "d1_piecewise_above_d_max": (("perturbations", "d1"),
                                 {"kind": "piecewise_random", "low": 0.0, "high": 0.7, "hold": 1.0},
                                 "perturbations.d1"),
    "d1_piecewise_low_above_high": (("perturbations", "d1"),
                                    {"kind": "piecewise_random", "low": 0.3, "high": 0.1, "hold": 1.0},
                                    "perturbations.d1"),
    "d1_piecewise_hold_zero": (("perturbations", "d1"),
                               {"kind": "piecewise_random", "low": 0.0, "high": 0.1, "hold": 0.0},
                               "perturbations.d1.hold"),
    "d1_piecewise_seed_not_integer": (("perturbations", "d1"),
                                      {"kind": "piecewise_random", "low": 0.0, "high": 0.1, "hold": 1.0,
                                       "seed": 1.5}, "perturbations.d1.seed"),
    "d1_missing_field": (("perturbations", "d1"), {"kind": "sinusoid", "offset": 0.1}, "perturbations.d1"),
    "unknown_perturbation_kind": (("perturbations", "d1"), {"kind": "gaussian", "sigma": 0.1},
                                  "perturbations.d1.kind"),
    "perturbation_without_kind": (("perturbations", "d2"), {"value": 0.1}, "perturbations.d2"),
    "workspace_x_inverted": (("workspace", "x"), [1.0, -1.0], "workspace.x"),
    "workspace_x_empty": (("workspace", "x"), [1.0, 1.0], "workspace.x"),
    "workspace_y_inverted": (("workspace", "y"), [1.6, -1.6], "workspace.y"),
    "workspace_x_not_a_pair": (("workspace", "x"), [-1.6, 0.0, 1.6], "workspace.x"),
    "actuators_v_zero_on_the_boundary": (("actuators", "v"), [0.0, 5.0], "actuators.v"),
    "actuators_omega_inverted": (("actuators", "omega"), [9.0, -9.0], "actuators.omega"),
    "actuators_omega_without_zero": (("actuators", "omega"), [1.0, 9.0], "actuators.omega"),
    "circle_with_omega_0": (("reference",), {"kind": "circle", "radius": 1.0, "omega": 0.0}, "reference"),
    "circle_with_radius_0": (("reference",), {"kind": "circle", "radius": 0.0, "omega": 0.3}, "reference"),
    "figure_eight_degenerate_line": (("reference",), {"kind": "figure_eight", "ax": 1.0, "ay": 0.0, "wx": 0.21,
                                                      "wy": 0.42}, "reference"),
    # x_d' = -0.2 s(0.2 t) and y_d' = 0.1 c(0.1 t) vanish together at t = 5 pi = 15.708 s: v_d = 0 there (a cusp)
    "figure_eight_with_a_cusp": (("reference",), {"kind": "figure_eight", "ax": 1.0, "ay": 1.0, "wx": 0.2,
                                                  "wy": 0.1}, "reference"),
    "reference_too_fast_for_v": (("reference",), {"kind": "circle", "radius": 1.0, "omega": 6.0}, "reference"),
    "reference_outside_workspace": (("reference",), {"kind": "circle", "radius": 1.7, "omega": 0.3}, "reference"),
    "unknown_reference_kind": (("reference",), {"kind": "spiral"}, "reference.kind"),
    "unknown_reference_key": (("reference",), {"kind": "circle", "radius": 1.0, "speed": 1.0}, "reference"),
    "horizon_zero": (("mpc", "horizon"), 0, "mpc.horizon"),
    "horizon_negative": (("mpc", "horizon"), -3, "mpc.horizon"),
    "horizon_not_integer": (("mpc", "horizon"), 2.5, "mpc.horizon"),
    "horizon_a_string": (("mpc", "horizon"), "5", "mpc.horizon"),
    "horizon_a_bool": (("mpc", "horizon"), True, "mpc.horizon"),
    "prediction_step_zero": (("mpc", "prediction_step"), 0.0, "mpc.prediction_step"),
    "prediction_step_negative": (("mpc", "prediction_step"), -0.1, "mpc.prediction_step"),
    "application_time_zero": (("mpc", "application_time"), 0.0, "mpc.application_time"),
    "application_time_negative": (("mpc", "application_time"), -0.05, "mpc.application_time"),
    "application_time_equal_T": (("mpc", "application_time"), 0.5, "mpc.application_time"),
    "application_time_above_T": (("mpc", "application_time"), 0.7, "mpc.application_time"),
    "application_time_below_step": (("mpc", "application_time"), 0.0005, "mpc.application_time"),
    "weight_negative": (("mpc", "W1"), -1.0, "mpc.W1"),
    "weight_wrong_length": (("mpc", "W2"), [0.1, 0.1, 0.1], "mpc.W2"),
    "step_size_zero": (("step_size",), 0.0, "step_size"),
    "step_size_negative": (("step_size",), -0.001, "step_size"),
    "step_size_above_stop_time": (("step_size",), 50.0, "step_size"),
    "stop_time_zero": (("stop_time",), 0.0, "stop_time"),
    "stop_time_negative": (("stop_time",), -40.0, "stop_time"),
    "stop_time_a_string": (("stop_time",), "40", "stop_time"),
    "gamma_zero": (("ismc", "gamma"), 0.0, "ismc.gamma"),
    "epsilon_negative": (("switching", "epsilon"), -0.1, "switching.epsilon"),
    "half_width_negative": (("initial", "interval_half_width"), -0.02, "initial.interval_half_width"),
    "pose_outside_workspace_x": (("initial", "pose"), [1.7, 0.0, 0.0], "initial.pose"),
    "pose_outside_workspace_y": (("initial", "pose"), [0.0, -1.61, 0.0], "initial.pose"),
    "pose_wrong_length": (("initial", "pose"), [0.0, 0.0], "initial.pose"),
    "name_empty": (("name",), "  ", "name"),
}


@pytest.mark.parametrize("rule", sorted(INVALID))
def test_invalid_value_is_rejected_naming_the_field(base, rule):
    path, value, field = INVALID[rule]
    with pytest.raises(ScenarioError) as info:
        Scenario.from_dict(_set(base, path, value))
    assert field in str(info.value), str(info.value)


def _numeric_leaves(data, prefix=""):
    """(path tuple, dotted name) of every number in the TOML layout, list elements included."""
    out = []
    for key, value in data.items():
        name = f"{prefix}.{key}" if prefix else key
        if isinstance(value, dict):
            out += [((key, *p), n) for p, n in _numeric_leaves(value, name)]
        elif isinstance(value, list):
            out += [((key, i), name) for i in range(len(value))]
        elif isinstance(value, (int, float)) and not isinstance(value, bool):
            out.append(((key,), name))
    return out


_LEAVES = _numeric_leaves(Scenario.preset("paper").to_dict())


@pytest.mark.parametrize("bad", [float("nan"), float("inf"), float("-inf")], ids=["nan", "inf", "-inf"])
@pytest.mark.parametrize("leaf", _LEAVES, ids=[f"{n}[{p[-1]}]" if isinstance(p[-1], int) else n
                                              for p, n in _LEAVES])
def test_non_finite_number_anywhere_is_rejected(base, leaf, bad):
    path, name = leaf
    with pytest.raises(ScenarioError) as info:
        Scenario.from_dict(_set(base, path, bad))
    assert name in str(info.value), str(info.value)


SECTIONS = ["workspace", "actuators", "perturbations", "initial", "ismc", "mpc", "switching"]


def test_unknown_top_level_key(base):
    base["gravity"] = 9.81
    with pytest.raises(ScenarioError, match="unknown key.*gravity"):
        Scenario.from_dict(base)


@pytest.mark.parametrize("section", SECTIONS)
def test_unknown_key_inside_a_section(base, section):
    base[section]["typo_key"] = 1.0
    with pytest.raises(ScenarioError) as info:
        Scenario.from_dict(base)
    assert section in str(info.value) and "typo_key" in str(info.value)


@pytest.mark.parametrize("which", ["d1", "d2"])
def test_unknown_key_inside_a_perturbation(base, which):
    base["perturbations"][which]["typo_key"] = 1.0
    with pytest.raises(ScenarioError) as info:
        Scenario.from_dict(base)
    assert f"perturbations.{which}" in str(info.value) and "typo_key" in str(info.value)


@pytest.mark.parametrize("section", SECTIONS + ["reference"])
def test_missing_section(base, section):
    del base[section]
    with pytest.raises(ScenarioError, match=f"missing key.*{section}"):
        Scenario.from_dict(base)


def test_missing_key_inside_a_section(base):
    del base["mpc"]["horizon"]
    with pytest.raises(ScenarioError, match="mpc: missing key.*horizon"):
        Scenario.from_dict(base)


def test_section_that_is_not_a_table(base):
    base["mpc"] = 5
    with pytest.raises(ScenarioError, match="mpc"):
        Scenario.from_dict(base)


def test_malformed_toml_file(tmp_path):
    path = tmp_path / "broken.toml"
    path.write_text('name = "broken"\n[workspace\nx = [-1.6, 1.6]\n')
    with pytest.raises(ScenarioError) as info:
        Scenario.from_toml(path)
    assert "broken.toml" in str(info.value) and "TOML" in str(info.value)


def test_toml_file_with_an_invalid_value_names_the_field(paper, tmp_path):
    data = paper.to_dict()
    data["perturbations"]["d_max"] = 1.5
    path = tmp_path / "bad_dmax.toml"
    path.write_text(to_toml(data))
    with pytest.raises(ScenarioError, match="perturbations.d_max"):
        Scenario.from_toml(path)


def test_missing_file(tmp_path):
    path = tmp_path / "does_not_exist.toml"
    with pytest.raises(ScenarioError, match="not found.*does_not_exist.toml"):
        Scenario.from_toml(path)
    with pytest.raises(ScenarioError, match="does_not_exist.toml"):
        Scenario.load(path)


def test_scenario_error_is_a_value_error():
    assert issubclass(ScenarioError, ValueError)

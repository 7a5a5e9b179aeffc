"""Tests of fmu_src/scenario.py: the paper preset, computed reference bounds, TOML round trip, validation, limits,
file errors, and a property-based fuzz of ``from_dict``/``from_toml`` (every input validates or raises
``ScenarioError`` naming a field or the file)."""

from __future__ import annotations

import copy
import math
import os
import re
from importlib import resources
from pathlib import Path

import numpy as np
import pytest
import scipy.interpolate  # noqa: F401 - a table reference imports it at first use: not inside a fuzz deadline
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st
from conftest import FUZZ_SCALE

from fmu_src.scenario import MAX_NAME_LENGTH, Scenario, ScenarioError, bounds_grid_step, preset_names
from fmu_src.validation import MAX_FILE_BYTES, MAX_HORIZON, MAX_MAGNITUDE, MAX_SAMPLES, MAX_SEED
from orchestrator.campaign import toml_text, toml_value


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
    path.write_text(toml_text(paper.to_dict()))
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
    path.write_text(toml_text(sc.to_dict()))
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
    # defect 7: the name becomes part of the output folder results/<name>-<variant>
    "name_escaping_the_results_folder": (("name",), "../../escape", "name"),
    "name_with_a_separator": (("name",), "a/b", "name"),
    "name_with_a_backslash": (("name",), "a\\b", "name"),
    "name_dot": (("name",), ".", "name"),
    "name_dot_dot": (("name",), "..", "name"),
    "name_too_long": (("name",), "x" * (MAX_NAME_LENGTH + 1), "name"),
    "name_with_a_space": (("name",), "my run", "name"),
    "name_with_a_nul": (("name",), "a\0b", "name"),
    "name_not_a_string": (("name",), 3, "name"),
    "description_not_a_string": (("description",), ["a"], "description"),
    # defect 8: limits that protect the machine
    "horizon_above_the_limit": (("mpc", "horizon"), MAX_HORIZON + 1, "mpc.horizon"),
    "horizon_100000": (("mpc", "horizon"), 100_000, "mpc.horizon"),
    "too_many_samples": (("stop_time",), (MAX_SAMPLES + 1000) * 1e-3, "stop_time"),
    "stop_time_not_a_whole_number_of_steps": (("stop_time",), 2.0005, "stop_time"),
    "stop_time_huge": (("stop_time",), 1e308, "stop_time"),
    "stop_time_huge_int": (("stop_time",), 10 ** 400, "stop_time"),
    "gamma_above_the_magnitude_limit": (("ismc", "gamma"), MAX_MAGNITUDE * 1.5, "ismc.gamma"),
    "weight_huge": (("mpc", "W1"), 1e308, "mpc.W1"),
    "weight_list_huge": (("mpc", "W1"), [1.0, 1.0, 1e308, 1.0, 1.0, 1.0], "mpc.W1[2]"),
    "reference_amplitude_huge": (("reference", "ax"), 1e308, "reference.ax"),
    "reference_frequency_huge_int": (("reference", "wx"), 10 ** 400, "reference.wx"),
    "d1_frequency_huge": (("perturbations", "d1", "frequency"), 1e308, "perturbations.d1.frequency"),
    "d1_amplitude_huge_int": (("perturbations", "d1", "amplitude"), 10 ** 400, "perturbations.d1.amplitude"),
    "d1_hold_subnormal": (("perturbations", "d1"),
                          {"kind": "piecewise_random", "low": 0.0, "high": 0.1, "hold": 1e-320}, "perturbations.d1"),
    "d1_seed_negative": (("perturbations", "d1"),
                         {"kind": "piecewise_random", "low": 0.0, "high": 0.1, "hold": 1.0, "seed": -1},
                         "perturbations.d1.seed"),
    # issue 18: a seed the plant FMU's Integer parameter cannot carry is refused on load, before any work
    "d1_seed_beyond_the_fmi_integer": (("perturbations", "d1"),
                                       {"kind": "piecewise_random", "low": 0.0, "high": 0.1, "hold": 1.0,
                                        "seed": MAX_SEED + 1}, "perturbations.d1.seed"),
    "d2_seed_2_to_the_40": (("perturbations", "d2"),
                            {"kind": "piecewise_random", "low": 0.0, "high": 0.1, "hold": 1.0, "seed": 2 ** 40},
                            "perturbations.d2.seed"),
    "d1_seed_beyond_64_bits": (("perturbations", "d1"),
                               {"kind": "piecewise_random", "low": 0.0, "high": 0.1, "hold": 1.0, "seed": 2 ** 63},
                               "perturbations.d1.seed"),
    # defect 8: wrong types at every level
    "reference_a_number": (("reference",), 3, "reference"),
    "reference_kind_a_list": (("reference",), {"kind": ["circle"]}, "reference.kind"),
    "d1_a_string": (("perturbations", "d1"), "x", "perturbations.d1"),
    "d1_value_a_string": (("perturbations", "d1"), {"kind": "constant", "value": "0.1"}, "perturbations.d1.value"),
    "d1_kind_a_list": (("perturbations", "d1"), {"kind": ["constant"], "value": 0.1}, "perturbations.d1.kind"),
    "d1_key_not_a_string": (("perturbations", "d1"), {"kind": "constant", "value": 0.1, 1: 2, "z": 3},
                            "perturbations.d1"),
    "weights_of_wrong_types": (("mpc", "W0"), [True, "a"], "mpc.W0"),
    "weight_a_bool_in_a_list": (("mpc", "W0"), [True, 1, 1, 1, 1, 1], "mpc.W0[0]"),
    "weight_a_table": (("mpc", "W2"), {"a": 1}, "mpc.W2"),
    "workspace_of_strings": (("workspace", "x"), ["a", "b"], "workspace.x[0]"),
    "pose_a_string": (("initial", "pose"), "1.5, 1.5, 1.5", "initial.pose"),
    "horizon_a_list": (("mpc", "horizon"), [5], "mpc.horizon"),
    "gamma_none": (("ismc", "gamma"), None, "ismc.gamma"),
    "section_a_list": (("ismc",), [1.0], "ismc"),
    # defect 5: refused at once, not after minutes of refinement
    "figure_eight_standing_still": (("reference",), {"kind": "figure_eight", "wx": 0.0, "wy": 0.0}, "reference"),
    "figure_eight_subnormal_amplitudes": (("reference",), {"kind": "figure_eight", "ax": 1e-320, "ay": 1e-320},
                                          "reference"),
}


@pytest.mark.parametrize("rule", sorted(INVALID))
def test_invalid_value_is_rejected_naming_the_field(base, rule):
    path, value, field = INVALID[rule]
    with pytest.raises(ScenarioError) as info:
        Scenario.from_dict(_set(base, path, value))
    assert str(info.value).startswith(field), str(info.value)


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
    path.write_text(toml_text(data))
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


# ----------------------------------------------------------------------------------------------- defect 5
@pytest.mark.parametrize("omega", [0.35 / 1.2, -0.35 / 1.2], ids=["ccw", "cw"])
def test_circle_of_issue_11_has_exact_bounds_and_no_refinement(base, omega):
    """Issue 11: a 1.2 m circle at 0.35 m/s took 5 min 22 s to load (one Brent search per grid point)."""
    sc = Scenario.from_dict(_set(base, ("reference",), {"kind": "circle", "radius": 1.2, "omega": omega}))
    rb = sc.reference_bounds
    assert rb["v_d_min"] == pytest.approx(0.35, rel=1e-12) and rb["v_d_max"] == pytest.approx(0.35, rel=1e-12)
    assert rb["omega_d_max"] == pytest.approx(0.35 / 1.2, rel=1e-12)
    ext = sc.reference().extrema(sc.stop_time, bounds_grid_step(sc.stop_time, sc.step_size))
    assert [e.refined for e in ext.values()] == [0, 0, 0]


def test_figure_eight_standing_still_names_the_fields(base):
    with pytest.raises(ScenarioError, match=r"^reference: .*stands still.*reference\.wx"):
        Scenario.from_dict(_set(base, ("reference",), {"kind": "figure_eight", "wx": 0.0, "wy": 0.0}))


def test_bounds_on_the_coarsened_grid_of_the_longest_run(base):
    """At MAX_SAMPLES steps of 1 ms the bounds grid is coarsened to MAX_BOUNDS_GRID points (9.5 ms), yet the
    refinement finds the same extrema as over 40 s (the reference is periodic)."""
    paper_bounds = Scenario.from_dict(copy.deepcopy(base)).reference_bounds
    sc = Scenario.from_dict(_set(base, ("stop_time",), MAX_SAMPLES * 1e-3))
    assert bounds_grid_step(sc.stop_time, sc.step_size) == pytest.approx(1e4 / 2 ** 20)
    for key in ("v_d_min", "v_d_max", "omega_d_max"):
        assert sc.reference_bounds[key] == pytest.approx(paper_bounds[key], rel=1e-12)
    assert sc.reference_bounds["t_v_d_min"] == pytest.approx(paper_bounds["t_v_d_min"], abs=1e-9)


# ----------------------------------------------------------------------------------------------- limits, boundaries
VALID = {
    "name_at_the_length_limit": (("name",), "n" * MAX_NAME_LENGTH),
    "name_with_every_allowed_character": (("name",), "Run-2_b.v3"),
    "name_starting_with_dots": (("name",), "...x"),
    "horizon_at_the_limit": (("mpc", "horizon"), MAX_HORIZON),
    "samples_at_the_limit": (("stop_time",), MAX_SAMPLES * 1e-3),
    "weight_at_the_magnitude_limit": (("mpc", "W1"), MAX_MAGNITUDE),
    "integer_valued_number": (("stop_time",), 40),
    "gamma_subnormal": (("ismc", "gamma"), 1e-320),
    "epsilon_smallest_float": (("switching", "epsilon"), 5e-324),
    "seed_at_the_limit": (("perturbations", "d1"),
                          {"kind": "piecewise_random", "low": 0.0, "high": 0.1, "hold": 1.0, "seed": MAX_SEED}),
    "figure_eight_on_a_line_for_3_s": (("reference",), {"kind": "figure_eight", "wx": 0.0}),
}


@pytest.mark.parametrize("rule", sorted(VALID))
def test_boundary_values_are_accepted(base, rule):
    path, value = VALID[rule]
    if rule == "figure_eight_on_a_line_for_3_s":  # y_d = s(0.42 t) moves until v_d = 0 at t = 3.74 s
        base.update(stop_time=3.0)
    sc = Scenario.from_dict(_set(base, path, value))
    assert Scenario.from_dict(sc.to_dict()) == sc


def test_whole_number_of_steps_message_gives_values_that_work(base):
    """Step 0.0015 does not divide 2 s: the message names stop_time and values of either field that would work."""
    base.update(stop_time=2.0, step_size=0.0015)
    with pytest.raises(ScenarioError) as info:
        Scenario.from_dict(copy.deepcopy(base))
    message = str(info.value)
    assert message.startswith("stop_time:") and "1333.33 steps" in message
    stops = re.search(r"use stop_time = ([\d.]+) or ([\d.]+) s", message).groups()
    steps = re.search(r"step_size = ([\d.]+) or ([\d.]+) s$", message).groups()
    assert [float(s) for s in stops] == pytest.approx([1.9995, 2.001], abs=1e-12)  # 1333 and 1334 steps
    assert [float(s) for s in steps] == pytest.approx([2.0 / 1333, 2.0 / 1334], rel=1e-11)
    for stop in stops:
        assert Scenario.from_dict(dict(base, stop_time=float(stop))).stop_time == float(stop)
    for step in steps:
        assert Scenario.from_dict(dict(base, step_size=float(step))).step_size == float(step)


def test_from_dict_does_not_modify_its_input(base):
    before = copy.deepcopy(base)
    Scenario.from_dict(base)
    base["mpc"]["W0"] = [True, "a"]
    changed = copy.deepcopy(base)
    with pytest.raises(ScenarioError):
        Scenario.from_dict(base)
    assert base == changed and before["mpc"]["W0"] == 1.0


@pytest.mark.parametrize("depth", [10, 5000])
def test_deeply_nested_values_are_refused_naming_the_field(base, depth):
    deep = []
    for _ in range(depth):
        deep = [deep]
    for path, field in ((("name",), "name"), (("initial", "pose"), "initial.pose"), (("mpc", "W1"), "mpc.W1"),
                        (("reference", "ax"), "reference.ax"), (("perturbations", "d2", "offset"),
                                                                  "perturbations.d2.offset")):
        with pytest.raises(ScenarioError) as info:
            Scenario.from_dict(_set(copy.deepcopy(base), path, deep))
        assert str(info.value).startswith(field) and len(str(info.value)) < 400, str(info.value)


def test_a_scenario_that_is_not_a_table():
    for value in (None, 3, "paper", ["a"]):
        with pytest.raises(ScenarioError, match="^scenario: expected a table"):
            Scenario.from_dict(value)


# ----------------------------------------------------------------------------------------------- files (defect 8)
def test_a_directory_is_named(tmp_path):
    for call in (Scenario.from_toml, Scenario.load):
        with pytest.raises(ScenarioError, match="is a directory") as info:
            call(tmp_path)
        assert str(info.value).startswith(str(tmp_path))
    with pytest.raises(ScenarioError, match="is a directory"):
        Scenario.load(str(tmp_path) + "/")


@pytest.mark.parametrize("raw", [b"name = \"caf\xe9\"\n", b"\xff\xfe" + "name = 1".encode("utf-16-le"), b"\xc3\x28"],
                         ids=["latin-1", "utf-16", "truncated-utf-8"])
def test_a_file_that_is_not_utf_8_is_named(tmp_path, raw):
    path = tmp_path / "latin.toml"
    path.write_bytes(raw)
    with pytest.raises(ScenarioError, match="is not UTF-8 text") as info:
        Scenario.from_toml(path)
    assert str(info.value).startswith(str(path))


def test_an_unreadable_file_is_named(tmp_path, monkeypatch):
    path = tmp_path / "secret.toml"
    path.write_text(toml_text(Scenario.preset("paper").to_dict()))
    path.chmod(0)
    if os.access(path, os.R_OK):  # root reads anything: make the operating system's refusal happen anyway
        def refuse(self, *args, **kwargs):
            raise PermissionError(13, "Permission denied", str(self))

        monkeypatch.setattr(Path, "open", refuse)
    with pytest.raises(ScenarioError, match=r"cannot be read \(permission denied\)") as info:
        Scenario.from_toml(path)
    assert str(info.value).startswith(str(path))


def test_a_fifo_is_refused_without_reading_it(tmp_path):
    path = tmp_path / "pipe.toml"
    os.mkfifo(path)  # opening it would block until a writer comes
    with pytest.raises(ScenarioError, match="is not a regular file"):
        Scenario.from_toml(path)


def test_a_file_above_the_size_limit_is_refused(tmp_path):
    path = tmp_path / "big.toml"
    path.write_text(toml_text(Scenario.preset("paper").to_dict()) + "#" * MAX_FILE_BYTES)
    with pytest.raises(ScenarioError, match=f"larger than {MAX_FILE_BYTES} bytes"):
        Scenario.from_toml(path)


@pytest.mark.parametrize("text, reason", [
    ("a = " + "[" * 5000 + "]" * 5000, "nested too deeply"),
    ("a = " + "{ b = " * 3000 + "1" + " }" * 3000, "nested too deeply"),
    ("a = " + "9" * 5000, "too many digits"),
    ("[x]\n[x]\n", "not valid TOML"),
    ("\ufeffname = 1", "not valid TOML"),
])
def test_toml_that_cannot_be_read_is_named(tmp_path, text, reason):
    path = tmp_path / "odd.toml"
    path.write_text(text, encoding="utf-8")
    with pytest.raises(ScenarioError, match=reason) as info:
        Scenario.from_toml(path)
    assert str(info.value).startswith(str(path))


def test_load_tells_files_presets_and_neither_apart(tmp_path):
    with pytest.raises(ScenarioError, match="^scenario file not found: no/such/place$"):
        Scenario.load("no/such/place")
    with pytest.raises(ScenarioError, match="^scenario file not found: .*absent.toml$"):
        Scenario.load(tmp_path / "absent.toml")
    with pytest.raises(ScenarioError, match="^unknown scenario preset 'no-such-preset'; available: lap, paper"):
        Scenario.load("no-such-preset")
    with pytest.raises(ScenarioError, match="File name too long"):
        Scenario.load("x" * 5000)
    with pytest.raises(ScenarioError, match="unknown scenario preset"):
        Scenario.load("a\0b")
    path = tmp_path / "paper"  # an existing file without the .toml suffix is a file
    path.write_text(toml_text(Scenario.preset("paper").to_dict()))
    assert Scenario.load(path) == Scenario.preset("paper")


# ----------------------------------------------------------------------------------------------- fuzz (defect 8)
_PRESET = Scenario.preset("paper").to_dict()
_FIELDS = "|".join(["scenario", *_PRESET])
_NAMES_A_FIELD = re.compile(rf"^({_FIELDS})([.\[][^ :]*)?[: ]")
_ALLOWED_NAME = re.compile(r"[A-Za-z0-9._-]{1,%d}" % MAX_NAME_LENGTH)
_FUZZ = settings(deadline=1000, derandomize=True, database=None,
                 suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])


def _nested(depth: int, table: bool):
    value = 1.0
    for _ in range(depth):
        value = {"a": value} if table else [value]
    return value


_SPECIAL = [0, -0.0, 1, -1, 0.5, 1.0, 1.6, 5.0, 40.0, 1e-3, 1e9, 1e9 + 1, 1e-320, 5e-324, 1e308, -1e308,
            math.nan, math.inf, -math.inf, 10 ** 400, 2 ** 63, -(2 ** 63), True, False, "", "x", "../..", ".",
            "paper", "circle", "figure_eight", "sinusoid", "constant", None]
_LEAF = st.one_of(st.sampled_from(_SPECIAL), st.floats(), st.integers(), st.text(max_size=8), st.booleans())
_SHALLOW = st.recursive(_LEAF, lambda c: st.lists(c, max_size=6) | st.dictionaries(st.text(max_size=6), c,
                                                                                     max_size=4), max_leaves=10)
_VALUE = st.one_of(_SHALLOW, st.builds(_nested, st.integers(2, 3000), st.booleans()))
_F = st.floats
_REFERENCE = st.one_of(
    st.fixed_dictionaries({"kind": st.just("circle")}, optional={
        "radius": _F(0.0, 1.7), "omega": _F(-3.0, 3.0), "phase": _F(-7.0, 7.0), "cx": _F(-0.4, 0.4),
        "cy": _F(-0.4, 0.4)}),
    st.fixed_dictionaries({"kind": st.just("figure_eight")}, optional={
        "ax": _F(-1.5, 1.5), "ay": _F(-1.5, 1.5), "wx": _F(-1.0, 1.0), "wy": _F(-1.0, 1.0), "cx": _F(-0.2, 0.2),
        "cy": _F(-0.2, 0.2)}),
    st.integers(1, 7).flatmap(lambda n: st.fixed_dictionaries({
        "kind": st.just("table"), "t": st.lists(_F(0.0, 45.0), min_size=n - 1, max_size=n - 1).map(
            lambda t: [0.0, *sorted(t)]),
        "x": st.lists(_F(-1.7, 1.7), min_size=n, max_size=n), "y": st.lists(_F(-1.7, 1.7), min_size=n, max_size=n)},
        optional={"periodic": st.booleans()})),
)
_PERTURBATION = st.one_of(
    st.fixed_dictionaries({"kind": st.just("constant"), "value": _F(-1.2, 0.8)}),
    st.fixed_dictionaries({"kind": st.just("sinusoid"), "offset": _F(-0.6, 0.6), "amplitude": _F(-0.6, 0.6),
                           "frequency": _F(-50.0, 50.0)}, optional={"phase": _F(-7.0, 7.0)}),
    st.fixed_dictionaries({"kind": st.just("piecewise_random"), "low": _F(-1.2, 0.6), "high": _F(-0.6, 0.8),
                           "hold": st.one_of(_F(0.0, 5.0), st.just(1e-320))},
                          optional={"seed": st.integers(-5, 2 ** 64)}),
)
_FACTORS = [0.0, -1.0, 0.5, 2.0, 1.0 + 1e-12, 1.0 - 1e-12, 10.0, 1e-3, 1e6, 1e300, 1e-300]


def _paths(node, prefix=(), depth=0):
    """Every key path of the scenario layout (tables and list elements, three levels deep)."""
    out = []
    items = node.items() if isinstance(node, dict) else enumerate(node) if isinstance(node, list) else ()
    for key, value in items:
        out.append((*prefix, key))
        if depth < 2:
            out += _paths(value, (*prefix, key), depth + 1)
    return out


def _node(doc, path):
    for key in path:
        doc = doc[key]
    return doc


def _mutate(data, doc: dict, values=_VALUE) -> None:
    """One random change of ``doc``: a value replaced (drawn from ``values``), a key removed or added, a number
    scaled, a new reference or perturbation table."""
    op = data.draw(st.sampled_from(["set", "delete", "unknown", "scale", "reference", "perturbation"]))
    paths = _paths(doc)
    if op == "reference":
        doc["reference"] = data.draw(_REFERENCE)
    elif op == "perturbation":
        if isinstance(doc.get("perturbations"), dict):
            doc["perturbations"][data.draw(st.sampled_from(["d1", "d2"]))] = data.draw(_PERTURBATION)
    elif op == "unknown":
        tables = [()] + [p for p in paths if isinstance(_node(doc, p), dict)]
        _node(doc, data.draw(st.sampled_from(tables)))[data.draw(st.text(max_size=8))] = data.draw(values)
    elif paths:
        path = data.draw(st.sampled_from(paths))
        parent, key = _node(doc, path[:-1]), path[-1]
        if op == "delete":
            del parent[key]
        elif op == "scale" and isinstance(parent[key], (int, float)) and not isinstance(parent[key], bool):
            parent[key] = parent[key] * data.draw(st.sampled_from(_FACTORS))
        else:
            parent[key] = data.draw(values)


def _check_outcome(load, file: Path | None = None) -> Scenario | None:
    """``load()`` validates, or raises ScenarioError whose one-line message names a field (or the file)."""
    try:
        sc = load()
    except ScenarioError as exc:
        message = str(exc)
        assert "\n" not in message, message
        named = _NAMES_A_FIELD.match(message)
        assert named or (file is not None and str(file) in message), message
        event(f"refused, naming {named.group(1) if named else 'the file'}")
        return None
    event("accepted")
    assert 1 <= sc.horizon <= MAX_HORIZON
    assert sc.stop_time / sc.step_size <= MAX_SAMPLES * (1 + 1e-12)
    assert _ALLOWED_NAME.fullmatch(sc.name) and sc.name not in (".", "..")
    assert (Path("results") / f"{sc.name}-corrected").resolve().parent == Path("results").resolve()
    rb = sc.reference_bounds
    assert 0.0 < rb["v_d_min"] <= rb["v_d_max"] <= sc.v_max and rb["omega_d_max"] <= sc.omega_max
    assert Scenario.from_dict(sc.to_dict()) == sc
    return sc


@settings(_FUZZ, max_examples=800 * FUZZ_SCALE)
@given(data=st.data())
def test_fuzz_mutated_scenario_dicts(data):
    """The paper preset with one to three random mutations (valid, boundary and invalid values, wrong types,
    unknown keys, huge, tiny and non-finite numbers, deep nesting, random reference and perturbation tables)."""
    doc = copy.deepcopy(_PRESET)
    for _ in range(data.draw(st.integers(1, 3))):
        _mutate(data, doc)
    _check_outcome(lambda: Scenario.from_dict(doc))


def _toml_key(key: str) -> str:
    return toml_value(key)


def _toml_any(value) -> str:
    """Any generated value as TOML text (None, which TOML lacks, as a bare word that TOML refuses)."""
    if value is None:
        return "none"
    if isinstance(value, dict):
        return "{ " + ", ".join(f"{_toml_key(k)} = {_toml_any(v)}" for k, v in value.items()) + " }"
    if isinstance(value, list):
        return "[" + ", ".join(_toml_any(v) for v in value) + "]"
    return toml_value(value)


_PUNCTUATION = list("[]{}=\"'.,#\n\t -+_:eE0123456789abcxyz") + ["é", "\u2028", "\x00", "\x7f", "inf", "nan"]


@pytest.fixture(scope="module")
def fuzz_file(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("fuzz") / "scenario.toml"


@settings(_FUZZ, max_examples=300 * FUZZ_SCALE)
@given(data=st.data())
def test_fuzz_toml_text(fuzz_file, data):
    """TOML text: the preset's with random edits, generated documents, or deep nesting, loaded from a file."""
    kind = data.draw(st.sampled_from(["edited", "mutated", "generated", "deep"]))
    if kind == "edited":
        text = toml_text(_PRESET)
        for _ in range(data.draw(st.integers(1, 4))):
            i = data.draw(st.integers(0, len(text)))
            j = data.draw(st.integers(i, min(len(text), i + 12)))
            text = text[:i] + "".join(data.draw(st.lists(st.sampled_from(_PUNCTUATION), max_size=4))) + text[j:]
    elif kind == "mutated":
        doc = copy.deepcopy(_PRESET)
        _mutate(data, doc, _SHALLOW)  # deep nesting is the "deep" kind: this writer recurses
        text = "\n".join(f"{_toml_key(k)} = {_toml_any(v)}" for k, v in doc.items())
    elif kind == "generated":
        doc = data.draw(st.dictionaries(st.sampled_from([*_PRESET, "x"]), _SHALLOW, max_size=6))
        text = "\n".join(f"{_toml_key(k)} = {_toml_any(v)}" for k, v in doc.items())
    else:
        n = data.draw(st.integers(100, 5000))
        text = "a = " + data.draw(st.sampled_from(["[" * n + "]" * n, "{b = " * n + "1" + "}" * n]))
    fuzz_file.write_text(text, encoding="utf-8")
    _check_outcome(lambda: Scenario.from_toml(fuzz_file), fuzz_file)


_PRESET_BYTES = toml_text(_PRESET).encode()


@settings(_FUZZ, max_examples=150 * FUZZ_SCALE)
@given(data=st.data())
def test_fuzz_random_bytes(fuzz_file, data):
    """Random bytes, or the preset's bytes with random bytes spliced in (mostly not UTF-8)."""
    if data.draw(st.booleans()):
        raw = data.draw(st.binary(max_size=300))
    else:
        i = data.draw(st.integers(0, len(_PRESET_BYTES)))
        raw = _PRESET_BYTES[:i] + data.draw(st.binary(min_size=1, max_size=6)) + _PRESET_BYTES[i:]
    fuzz_file.write_bytes(raw)
    _check_outcome(lambda: Scenario.from_toml(fuzz_file), fuzz_file)


@pytest.mark.parametrize("key", ["\n", "a\nb", "\x1b[31m", "tab\there"])
def test_a_key_with_control_characters_gives_a_one_line_error(key):
    """Found by the fuzz at UNICYCLE_FUZZ_SCALE=4: a key "\\n" in a perturbation table put a line break into the
    message.  The key is shown escaped and the message stays on one line."""
    data = Scenario.preset("paper").to_dict()
    data["perturbations"]["d1"][key] = True
    with pytest.raises(ScenarioError) as info:
        Scenario.from_dict(data)
    message = str(info.value)
    assert "\n" not in message and "\x1b" not in message and "\t" not in message
    assert message.startswith("perturbations.d1[")

"""Tests of fmu_src/reference.py: the signals of (3), their extrema between grid points, and input validation.

Expected values come from closed forms derived here (an ellipse, a circle) or from an independent root finder on
hand-written derivatives (the paper's figure-eight), never from the module's own formulas.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st
from conftest import FUZZ_SCALE
from scipy.optimize import brentq

from fmu_src.reference import Circle, FigureEight, reference_from_dict
from fmu_src.scenario import ScenarioError
from fmu_src.validation import MAX_MAGNITUDE

#: a closed lap of waypoints (kind "table", periodic): its knots at multiples of 2.5 s are >= 3 ms from the
#: finite-difference points below, where w_d' jumps
LAP = {"kind": "table", "t": [0.0, 2.5, 5.0, 7.5, 10.0, 12.5, 15.0, 17.5, 20.0],
       "x": [1.2, 0.8, 0.0, -0.9, -1.2, -0.9, 0.0, 0.8, 1.2], "y": [0.0, 0.8, 1.0, 0.6, 0.0, -0.6, -1.0, -0.8, 0.0],
       "periodic": True}

GRID = 1e-3


def _between_grid_points(t: float) -> bool:
    return abs(t / GRID - round(t / GRID)) > 1e-3


# ----------------------------------------------------------------------------------------------- circles
@pytest.mark.parametrize("omega", [0.35 / 1.2, -0.35 / 1.2])
@pytest.mark.parametrize("horizon", [40.0, 400.0])
def test_circle_bounds_are_r_abs_w_without_refinement(omega, horizon):
    """Issue 11: v_d = r|w| and w_d = w are constant, so no cell is refined and the extremum is at t = 0."""
    ext = Circle(radius=1.2, omega=omega).extrema(horizon)
    assert ext["v_d_min"].value == pytest.approx(0.35, rel=1e-12)
    assert ext["v_d_max"].value == pytest.approx(0.35, rel=1e-12)
    assert ext["omega_d_max"].value == pytest.approx(0.35 / 1.2, rel=1e-12)
    assert {e.t for e in ext.values()} == {0.0}
    assert {e.refined for e in ext.values()} == {0}


# ----------------------------------------------------------------------------------------------- an ellipse
# x = ax c(w t), y = ay s(w t): x' = -ax w s, y' = ay w c, so v^2 = w^2 (ax^2 s^2 + ay^2 c^2), and
# x'y'' - y'x'' = ax ay w^3 gives w_d = ax ay w / (ax^2 s^2 + ay^2 c^2).  With ax < ay: v_max = ay |w| at w t = k pi,
# v_min = ax |w| and max |w_d| = ay |w| / ax at w t = pi/2 + k pi.
AX, AY, W = 0.8, 1.2, 0.3
T_STAR = math.pi / (2 * W)  # 5.2359877559829887 s, between two grid points


@pytest.mark.parametrize("w", [W, -W], ids=["ccw", "cw"])
def test_ellipse_extremum_between_grid_points_is_located_to_1e_10(w):
    assert _between_grid_points(T_STAR)
    ext = FigureEight(ax=AX, ay=AY, wx=w, wy=w).extrema(8.0, GRID)
    assert ext["v_d_min"].t == pytest.approx(T_STAR, abs=1e-10)
    assert ext["v_d_min"].value == pytest.approx(AX * W, rel=1e-14)
    assert ext["omega_d_max"].t == pytest.approx(T_STAR, abs=1e-10)
    assert ext["omega_d_max"].value == pytest.approx(AY * W / AX, rel=1e-12)
    assert ext["v_d_max"].t == 0.0 and ext["v_d_max"].value == pytest.approx(AY * W, rel=1e-14)
    assert ext["v_d_min"].refined == ext["omega_d_max"].refined == 1  # one cell holds the one interior extremum
    assert ext["v_d_max"].refined == 0  # the maximum is at t = 0, a grid point


def test_ellipse_reports_the_earliest_of_equal_extrema():
    """Over 20 s, v_max is reached at 0 and pi/w, the minimum and max |w_d| at pi/(2w) and 3 pi/(2w)."""
    ext = FigureEight(ax=AX, ay=AY, wx=W, wy=W).extrema(20.0, GRID)
    assert ext["v_d_max"].t == 0.0
    assert ext["v_d_min"].t == pytest.approx(T_STAR, abs=1e-10)
    assert ext["omega_d_max"].t == pytest.approx(T_STAR, abs=1e-10)
    assert ext["v_d_min"].refined == 2  # both minima were refined, the later one only ties


# ----------------------------------------------------------------------------------------------- the paper
def _paper_half_dv2(t):
    """(1/2) d(v_d^2)/dt for x = c(0.21 t), y = s(0.42 t), written out by hand."""
    return (0.21 * np.sin(0.21 * t)) * (0.21 ** 2 * np.cos(0.21 * t)) - (0.42 * np.cos(0.42 * t)) * (
        0.42 ** 2 * np.sin(0.42 * t))


def _paper_w(t):
    dx, dy = -0.21 * np.sin(0.21 * t), 0.42 * np.cos(0.42 * t)
    ddx, ddy = -0.21 ** 2 * np.cos(0.21 * t), -0.42 ** 2 * np.sin(0.42 * t)
    return (dx * ddy - dy * ddx) / (dx * dx + dy * dy)


@pytest.mark.parametrize("horizon", [40.0, 400.0])
def test_paper_figure_eight_extrema_match_an_independent_root_finder(horizon):
    ext = FigureEight().extrema(horizon, GRID)
    t_min = brentq(_paper_half_dv2, 3.5, 3.7, xtol=1e-15)  # 3.5910846785676
    t_max = brentq(_paper_half_dv2, 7.4, 7.6, xtol=1e-15)
    assert ext["v_d_min"].t == pytest.approx(t_min, abs=1e-10) and _between_grid_points(t_min)
    assert ext["v_d_max"].t == pytest.approx(t_max, abs=1e-10) and _between_grid_points(t_max)
    v = lambda s: math.hypot(0.21 * math.sin(0.21 * s), 0.42 * math.cos(0.42 * s))  # noqa: E731
    assert ext["v_d_min"].value == pytest.approx(v(t_min), rel=1e-14)
    assert ext["v_d_max"].value == pytest.approx(v(t_max), rel=1e-14)
    # max |w_d|: the root of its derivative, from central differences of the hand-written w_d
    h = 1e-5
    t_w = brentq(lambda s: (abs(_paper_w(s + h)) - abs(_paper_w(s - h))) / (2 * h), 3.5, 3.7, xtol=1e-13)
    assert ext["omega_d_max"].t == pytest.approx(t_w, abs=1e-7)  # the central difference limits this check
    assert ext["omega_d_max"].value == pytest.approx(abs(_paper_w(t_w)), rel=1e-12)


def test_only_cells_holding_a_local_extremum_are_refined():
    """Not every grid point (the defect of issue 11): at most one cell per local extremum of the signal, counted
    here on a grid ten times finer."""
    fig = FigureEight()
    t = np.linspace(0.0, 400.0, 4_000_001)
    v = np.hypot(-0.21 * np.sin(0.21 * t), 0.42 * np.cos(0.42 * t))
    w = np.abs(_paper_w(t))
    minima = lambda g: int(np.sum((g[1:-1] < g[:-2]) & (g[1:-1] < g[2:])))  # noqa: E731
    ext = fig.extrema(400.0, GRID)
    assert 0 < ext["v_d_min"].refined <= minima(v)
    assert 0 < ext["v_d_max"].refined <= minima(-v)
    assert 0 < ext["omega_d_max"].refined <= minima(-w)
    assert minima(v) < 100  # against 400 001 grid points


@pytest.mark.parametrize("ref", [FigureEight(), FigureEight(ax=1.2, ay=0.8, wx=-0.1, wy=0.3),
                                 Circle(radius=0.7, omega=-1.3, phase=0.4), reference_from_dict(LAP)],
                         ids=["paper", "1:3", "circle", "table"])
def test_kinematics_derivatives_match_finite_differences(ref):
    t = np.linspace(0.3, 37.0, 97)
    h = 1e-5
    v, dv, w, dw = ref.kinematics(t)
    vp, _, wp, _ = ref.kinematics(t + h)
    vm, _, wm, _ = ref.kinematics(t - h)
    scale_v, scale_w = np.max(np.abs(dv)) + 1e-3, np.max(np.abs(dw)) + 1e-3
    np.testing.assert_allclose(dv, (vp - vm) / (2 * h), rtol=0, atol=1e-7 * scale_v)
    np.testing.assert_allclose(dw, (wp - wm) / (2 * h), rtol=0, atol=1e-7 * scale_w)
    for k in (0, 50, 96):  # the scalar sample agrees with the vectorised signals
        s = ref.sample(float(t[k]))
        assert (s.v, s.omega) == pytest.approx((v[k], w[k]), rel=1e-14)


def test_bounds_keep_their_keys_and_positions():
    rb = FigureEight(ax=1.2, ay=0.8, wx=0.1, wy=0.3, cx=0.2, cy=-0.3).bounds(40.0)
    assert set(rb) == {"v_d_min", "v_d_max", "omega_d_max", "t_v_d_min", "t_v_d_max", "t_omega_d_max",
                       "x_d_abs_max", "y_d_abs_max"}
    assert rb["x_d_abs_max"] == pytest.approx(1.4, abs=1e-12)  # 0.2 + 1.2 at t = 0
    assert rb["y_d_abs_max"] == pytest.approx(1.1, abs=1e-6)  # -0.3 - 0.8 at 0.3 t = 3 pi / 2, on the grid


def test_a_cusp_between_grid_points_is_found():
    """x_d' = -0.2 s(0.2 t) and y_d' = 0.1 c(0.1 t) vanish together at t = 5 pi (a cusp, where v_d = 0)."""
    assert _between_grid_points(5 * math.pi)
    ext = FigureEight(wx=0.2, wy=0.1).extrema(20.0)
    assert ext["v_d_min"].value == pytest.approx(0.0, abs=1e-12)
    assert ext["v_d_min"].t == pytest.approx(5 * math.pi, abs=1e-10)


# ----------------------------------------------------------------------------------------------- validation
@pytest.mark.parametrize("params", [{"wx": 0.0, "wy": 0.0}, {"ax": 0.0, "ay": 0.0}, {"ax": 0.0, "wy": 0.0}])
def test_a_figure_eight_standing_still_is_refused_naming_the_fields(params):
    with pytest.raises(ValueError, match=r"reference: a figure_eight .* stands still .*reference\.wx"):
        reference_from_dict({"kind": "figure_eight", **params})


def test_a_figure_eight_moving_on_a_line_is_accepted():
    """wx = 0 leaves y_d = s(0.42 t): a valid reference until v_d reaches 0 at 0.42 t = pi/2."""
    ext = reference_from_dict({"kind": "figure_eight", "wx": 0.0}).extrema(3.0)
    assert ext["v_d_min"].value == pytest.approx(0.42 * math.cos(0.42 * 3.0), rel=1e-12)


@pytest.mark.parametrize("data, field", [
    ({"kind": "circle", "radius": 0.0}, "reference.radius"),
    ({"kind": "circle", "radius": -1.0}, "reference.radius"),
    ({"kind": "circle", "omega": 0.0}, "reference.omega"),
    ({"kind": "circle", "radius": "1"}, "reference.radius"),
    ({"kind": "circle", "radius": True}, "reference.radius"),
    ({"kind": "circle", "radius": [1.0]}, "reference.radius"),
    ({"kind": "circle", "radius": float("nan")}, "reference.radius"),
    ({"kind": "circle", "radius": 10 ** 400}, "reference.radius"),
    ({"kind": "figure_eight", "ax": 10 ** 5000}, "reference.ax"),
    ({"kind": ["circle"]}, "reference.kind"),
    ({"kind": None}, "reference.kind"),
    ({"kind": "spiral"}, "reference.kind"),
    ({"kind": "circle", "speed": 1.0, 3: 4}, "reference"),
    ({"radius": 1.0}, "reference"),
    ("circle", "reference"),
])
def test_invalid_reference_is_refused_naming_the_field(data, field):
    with pytest.raises(ValueError) as info:
        reference_from_dict(data)
    assert str(info.value).startswith(field), str(info.value)


_NUMBERS = st.one_of(st.floats(), st.floats(-2.0, 2.0), st.sampled_from([0.0, 1e-320, 5e-324, 1e308, -1e308, 1e-150]),
                     st.integers(-3, 3))
#: a case whose signals overflow into NaN bounds (x_d' = -ax wx s(wx t) with ax = 0, wx^2 = inf: 0 * inf)
OVERFLOWING = {"kind": "figure_eight", "ax": 0.0, "ay": 0.42, "wx": -1e308, "wy": 5e-324, "cx": 1e308, "cy": 0.0}


def _assert_usable(rb: dict, horizon: float) -> None:
    """Bounds a scenario can check: 0 <= v_d_min <= v_d_max, max |w_d| >= 0 (inf where v_d reaches 0), max |x_d|,
    max |y_d| >= 0 and the times in [0, horizon].  Each comparison is False on NaN, so a NaN bound fails."""
    assert 0.0 <= rb["v_d_min"] <= rb["v_d_max"], rb
    assert rb["omega_d_max"] >= 0.0 and rb["x_d_abs_max"] >= 0.0 and rb["y_d_abs_max"] >= 0.0, rb
    for key in ("t_v_d_min", "t_v_d_max", "t_omega_d_max"):
        assert 0.0 <= rb[key] <= horizon, (key, rb)


def test_the_bounds_oracle_refuses_not_a_number():
    """The overflowing case gives NaN bounds, which the former oracle ``not v_d_min > v_d_max`` let through."""
    rb = reference_from_dict(OVERFLOWING).bounds(5.0)
    assert math.isnan(rb["v_d_min"]) and not rb["v_d_min"] > rb["v_d_max"]
    with pytest.raises(AssertionError):
        _assert_usable(rb, 5.0)


@settings(max_examples=150 * FUZZ_SCALE, deadline=1000, derandomize=True, database=None,
          suppress_health_check=[HealthCheck.too_slow])
@given(kind=st.sampled_from(["figure_eight", "circle"]), values=st.lists(_NUMBERS, min_size=6, max_size=6))
@example(kind="figure_eight", values=[OVERFLOWING[k] for k in ("ax", "ay", "wx", "wy", "cx", "cy")])
def test_fuzz_any_parameters_give_a_value_error_or_usable_bounds(scenario, kind, values):
    """Huge, tiny, subnormal or non-finite parameters: within the magnitude any scenario admits, a ValueError naming
    the reference or usable bounds (no NaN); beyond it (where the signals can overflow into NaN, as
    ``OVERFLOWING`` does) the scenario refuses the reference, naming it, before any bound is computed."""
    keys = ("ax", "ay", "wx", "wy", "cx", "cy") if kind == "figure_eight" else ("radius", "omega", "phase", "cx",
                                                                                   "cy", "cx")
    spec = {"kind": kind, **dict(zip(keys, values))}
    if any(abs(v) > MAX_MAGNITUDE for v in spec.values() if not isinstance(v, str)):
        with pytest.raises(ScenarioError, match=r"^reference"):
            scenario.replace(reference=spec)
        return
    try:
        ref = reference_from_dict(spec)
    except ValueError as exc:
        assert str(exc).startswith("reference"), str(exc)
        return
    _assert_usable(ref.bounds(5.0), 5.0)


@pytest.mark.parametrize("spec", [{"kind": "figure_eight"}, {"kind": "circle", "radius": 1.2, "omega": -0.35},
                                  {"kind": "figure_eight", "ax": 1.3, "ay": 0.7, "wx": 0.37, "wy": 0.11}, LAP])
def test_a_long_jump_gives_the_heading_of_the_short_steps(spec):
    """theta_d at 1234.5 s reached in one jump (numpy chunks) equals, bit for bit, theta_d reached by 1 s steps
    (the scalar loop): the branch does not depend on the way there."""
    stepped, jumped = reference_from_dict(spec), reference_from_dict(spec)
    for t in range(1, 1235):
        stepped.sample(float(t))
    assert stepped.sample(1234.5).theta == jumped.sample(1234.5).theta
    assert abs(jumped.sample(1234.5).theta) > 0.0

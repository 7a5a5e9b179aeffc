"""Tests of fmu_src/law.py: the law class of each variant, input checks, state save/restore (fixed shape, JSON),
reset, the command against the paper's equations recomputed from the design (tests/commands.py) and the predictor
inclusion."""

from __future__ import annotations

import json
import math
import warnings

import numpy as np
import pytest
from commands import LawOracle, assert_clipped

from fmu_src.design import VARIANTS, design
from fmu_src.interface import DIAGNOSTIC_NAMES
from fmu_src.law import FEEDBACK, ControlLaw, CorrectedLaw, LawInputError, PaperLaw
from plant_model import UnicyclePlant

_SOLVE_TIME = DIAGNOSTIC_NAMES.index("mpc_solve_time")  # wall-clock, the only non-deterministic output


@pytest.fixture(scope="module")
def ref_samples(scenario):
    """The reference on the 1 ms grid over [0, 1.5] s, sampled once."""
    ref = scenario.reference()
    out = []
    for k in range(1501):
        r = ref.sample(k * scenario.step_size)
        out.append((r.x, r.y, r.theta, r.v, r.omega))
    return out


def _outputs(v, w, diag) -> tuple:
    vals = list(diag.values())
    vals[_SOLVE_TIME] = 0.0
    return (v, w, *vals)


def _run(law, plant, refs, k0, k1, dt):
    """Step the closed loop from sample k0 to k1 (exclusive); return the law's outputs at each step."""
    out = []
    for k in range(k0, k1):
        t = k * dt
        v, w, diag = law.step(t, plant.pose, refs[k], dt)
        out.append(_outputs(v, w, diag))
        plant.step(t, dt, v, w)
    return out


# ----------------------------------------------------------------------------------------------- law classes
LAW_CLASS = {"paper": PaperLaw, "paper-published": PaperLaw, "corrected": CorrectedLaw}


@pytest.mark.parametrize("variant", VARIANTS)
def test_each_variant_gets_its_law_class(designs, variant):
    assert type(ControlLaw(designs[variant])) is LAW_CLASS[variant]
    other = CorrectedLaw if LAW_CLASS[variant] is PaperLaw else PaperLaw
    with pytest.raises(ValueError, match=rf"^{other.__name__} implements the variants .*, not '{variant}'"):
        other(designs[variant])


# ----------------------------------------------------------------------------------------------- bad inputs
GOOD_POSE = (1.5, 1.5, 1.5)
GOOD_REF = (1.0, 0.0, math.pi / 2, 0.42, 0.0)
POSE_NAMES = ("x", "y", "theta")
REF_NAMES = ("x_d", "y_d", "theta_d", "v_d", "omega_d")


def _bad_cases():
    cases = []
    for i, name in enumerate(POSE_NAMES):
        for bad in (float("nan"), float("inf")):
            pose = list(GOOD_POSE)
            pose[i] = bad
            cases.append(pytest.param(0.0, pose, GOOD_REF, 1e-3, rf"^{name} must be finite", id=f"pose-{name}-{bad}"))
    for i, name in enumerate(REF_NAMES):
        for bad in (float("nan"), float("-inf")):
            ref = list(GOOD_REF)
            ref[i] = bad
            cases.append(pytest.param(0.0, GOOD_POSE, ref, 1e-3, rf"^{name} must be finite", id=f"ref-{name}-{bad}"))
    cases += [
        pytest.param(float("nan"), GOOD_POSE, GOOD_REF, 1e-3, r"^t must be finite", id="t-nan"),
        pytest.param(0.0, GOOD_POSE, GOOD_REF, 0.0, r"^dt must be > 0", id="dt-zero"),
        pytest.param(0.0, GOOD_POSE, GOOD_REF, -1e-3, r"^dt must be > 0", id="dt-negative"),
        pytest.param(0.0, GOOD_POSE, GOOD_REF, float("nan"), r"^dt must be finite", id="dt-nan"),
        pytest.param(0.0, GOOD_POSE[:2], GOOD_REF, 1e-3, r"pose", id="pose-too-short"),
        pytest.param(0.0, (*GOOD_POSE, 0.0), GOOD_REF, 1e-3, r"pose", id="pose-too-long"),
        pytest.param(0.0, GOOD_POSE, GOOD_REF[:4], 1e-3, r"reference", id="reference-too-short"),
        pytest.param(0.0, GOOD_POSE, (*GOOD_REF, 0.0), 1e-3, r"reference", id="reference-too-long"),
    ]
    return cases


@pytest.mark.parametrize("variant", ["corrected", "paper"])
@pytest.mark.parametrize("t, pose, ref, dt, message", _bad_cases())
def test_bad_input_raises_naming_it(designs, variant, t, pose, ref, dt, message):
    law = ControlLaw(designs[variant])
    before = json.dumps(law.internal_state())
    with pytest.raises(LawInputError, match=message):
        law.step(t, pose, ref, dt)
    assert json.dumps(law.internal_state()) == before  # a rejected call changes nothing


def test_rejected_input_mid_run_does_not_disturb_the_run(designs, scenario, ref_samples):
    dt = scenario.step_size
    law_a, law_b = ControlLaw(designs["corrected"]), ControlLaw(designs["corrected"])
    plant_a = UnicyclePlant(scenario.pose0, scenario.d1, scenario.d2)
    plant_b = UnicyclePlant(scenario.pose0, scenario.d1, scenario.d2)
    a = _run(law_a, plant_a, ref_samples, 0, 100, dt)
    b = _run(law_b, plant_b, ref_samples, 0, 50, dt)
    with pytest.raises(LawInputError):
        law_b.step(50 * dt, (float("nan"), 0.0, 0.0), ref_samples[50], dt)
    b += _run(law_b, plant_b, ref_samples, 50, 100, dt)
    assert a == b
    assert issubclass(LawInputError, ValueError)


# ----------------------------------------------------------------------------------------------- input forms
def _closed_loop(law, scenario, steps, pose_as, ref_as):
    """``steps`` closed-loop steps with the pose and the reference converted by ``pose_as`` / ``ref_as``."""
    ref, dt = scenario.reference(), scenario.step_size
    plant = UnicyclePlant(scenario.pose0, scenario.d1, scenario.d2)
    out = []
    for k in range(steps):
        t = k * dt
        v, w, diag = law.step(t, pose_as(plant.pose), ref_as(ref.sample(t)), dt)
        out.append(_outputs(v, w, diag))
        plant.step(t, dt, v, w)
    return out


def _as_tuple(r):
    return (r.x, r.y, r.theta, r.v, r.omega)


INPUT_FORMS = {
    "reference-sample": (tuple, lambda r: r),
    "lists": (list, lambda r: list(_as_tuple(r))),
    "numpy-arrays": (np.array, lambda r: np.array(_as_tuple(r))),
}


@pytest.mark.parametrize("variant", ["corrected", "paper"])
@pytest.mark.parametrize("form", INPUT_FORMS)
def test_reference_sample_and_other_sequences_give_the_tuple_results(designs, scenario, variant, form):
    """The README's lower-layer example passes ``scenario.reference().sample(t)`` straight to ``step``; lists and
    1-D arrays are sequences too.  Each gives exactly the outputs of the tuples, through MPC solves."""
    pose_as, ref_as = INPUT_FORMS[form]
    expected = _closed_loop(ControlLaw(designs[variant]), scenario, 120, tuple, _as_tuple)
    assert _closed_loop(ControlLaw(designs[variant]), scenario, 120, pose_as, ref_as) == expected


def test_reference_sample_result_is_plain_floats(designs, scenario):
    law = ControlLaw(designs["corrected"])
    v, w, _ = law.step(0.0, np.array(scenario.pose0), scenario.reference().sample(0.0), scenario.step_size)
    assert type(v) is float and type(w) is float


class _NoLen:
    def __iter__(self):
        return iter(GOOD_POSE)


def _container_cases():
    from fmu_src.reference import ReferenceSample

    sample = ReferenceSample(*GOOD_REF)
    pose_msg = r"^pose must be a sequence of 3 numbers \(x, y, theta\), got "
    ref_msg = (r"^reference must be a ReferenceSample or a sequence of 5 numbers "
               r"\(x_d, y_d, theta_d, v_d, omega_d\), got ")
    return [
        pytest.param("1.5", sample, pose_msg + "a str$", id="pose-str"),
        pytest.param(b"abc", sample, pose_msg + "a bytes$", id="pose-bytes"),
        pytest.param({1.5, 1.4, 1.3}, sample, pose_msg + "a set$", id="pose-set"),
        pytest.param({"x": 1.5, "y": 1.5, "theta": 0.0}, sample, pose_msg + "a dict$", id="pose-dict"),
        pytest.param(iter(GOOD_POSE), sample, pose_msg + "a tuple_iterator, which has no len", id="pose-iterator"),
        pytest.param(_NoLen(), sample, pose_msg + "a _NoLen, which has no len", id="pose-no-len"),
        pytest.param(sample, sample, pose_msg + "a ReferenceSample, which has no len", id="pose-reference-sample"),
        pytest.param(None, sample, pose_msg + "a NoneType, which has no len", id="pose-none"),
        pytest.param(1.5, sample, pose_msg + "a float, which has no len", id="pose-number"),
        pytest.param(np.zeros((3, 1)), sample, pose_msg + r"an array of shape \(3, 1\)$", id="pose-2d-array"),
        pytest.param(np.float64(1.0), sample, pose_msg, id="pose-numpy-scalar"),
        pytest.param(np.zeros(4), sample, pose_msg + "4 values$", id="pose-array-too-long"),
        pytest.param([1.5, 1.5], sample, pose_msg + "2 values$", id="pose-list-too-short"),
        pytest.param(GOOD_POSE, None, ref_msg + "a NoneType, which has no len", id="reference-none"),
        pytest.param(GOOD_POSE, "abcde", ref_msg + "a str$", id="reference-str"),
        pytest.param(GOOD_POSE, dict(zip(REF_NAMES, GOOD_REF)), ref_msg + "a dict$", id="reference-dict"),
        pytest.param(GOOD_POSE, np.array([GOOD_REF]), ref_msg + r"an array of shape \(1, 5\)$", id="reference-2d"),
        pytest.param(GOOD_POSE, list(GOOD_REF[:3]), ref_msg + "3 values$", id="reference-list-too-short"),
        pytest.param(GOOD_POSE, GOOD_REF[:3], ref_msg + "3 values$", id="reference-tuple-too-short"),
        pytest.param((1.5, 1.5, "0"), sample, r"^theta must be a real number, got '0' \(str\)$", id="pose-str-value"),
        pytest.param([1.5, None, 0.0], sample, r"^y must be a real number, got None \(NoneType\)$",
                     id="pose-none-value"),
        pytest.param(GOOD_POSE, (*GOOD_REF[:4], 1j), r"^omega_d must be a real number, got 1j \(complex\)$",
                     id="reference-complex-value"),
        pytest.param(GOOD_POSE, ReferenceSample(1.0, 0.0, float("nan"), 0.42, 0.0), r"^theta_d must be finite",
                     id="reference-sample-nan"),
        pytest.param(GOOD_POSE, ReferenceSample(1.0, 0.0, 0.0, "0.42", 0.0),
                     r"^v_d must be a real number, got '0.42' \(str\)$", id="reference-sample-str-value"),
    ]


@pytest.mark.parametrize("pose, ref, message", _container_cases())
def test_unusable_pose_or_reference_raises_naming_it(designs, pose, ref, message):
    law = ControlLaw(designs["corrected"])
    before = json.dumps(law.internal_state())
    with pytest.raises(LawInputError, match=message):
        law.step(0.0, pose, ref, 1e-3)
    assert json.dumps(law.internal_state()) == before  # a rejected call changes nothing


@pytest.mark.parametrize("t, dt, message", [
    (None, 1e-3, r"^t must be a real number, got None"),
    ("0", 1e-3, r"^t must be a real number, got '0'"),
    (0.0, None, r"^dt must be a real number, got None"),
])
def test_time_and_step_that_are_not_numbers_raise_naming_them(designs, t, dt, message):
    with pytest.raises(LawInputError, match=message):
        ControlLaw(designs["corrected"]).step(t, GOOD_POSE, GOOD_REF, dt)


# ----------------------------------------------------------------------------------------------- state
@pytest.mark.parametrize("variant", VARIANTS)
def test_internal_state_round_trip_is_bit_identical(designs, scenario, ref_samples, variant):
    dt = scenario.step_size
    law = ControlLaw(designs[variant])
    plant = UnicyclePlant(scenario.pose0, scenario.d1, scenario.d2)
    _run(law, plant, ref_samples, 0, 1000, dt)
    saved_law = json.loads(json.dumps(law.internal_state()))   # as an FMU serialises it
    saved_plant = plant.internal_state()
    first = _run(law, plant, ref_samples, 1000, 1200, dt)
    # restore into a brand-new law object, as after FMU instantiation + set state
    law2 = ControlLaw(designs[variant])
    law2.restore_internal_state(saved_law)
    plant.restore_internal_state(saved_plant)
    second = _run(law2, plant, ref_samples, 1000, 1200, dt)
    assert len(first) == 200
    assert first == second
    # and into the same object
    law.restore_internal_state(saved_law)
    plant.restore_internal_state(saved_plant)
    assert _run(law, plant, ref_samples, 1000, 1200, dt) == first


def _shape(x):
    """The structure of a state: dicts and lists kept, scalars replaced by their type's name (plain types only)."""
    if type(x) is dict:
        return {k: _shape(v) for k, v in x.items()}
    if type(x) is list:
        return [_shape(v) for v in x]
    assert type(x) in (float, int, bool, str), f"{type(x).__name__} in the state"
    return type(x).__name__


#: long enough to see MPC instants and feedback steps (the corrected variant leaves the MPC at about 3.6 s)
SHAPE_RUN_S = {"paper": 0.3, "paper-published": 0.3, "corrected": 4.5}


@pytest.mark.parametrize("variant", VARIANTS)
def test_internal_state_has_a_fixed_json_shape_and_round_trips(designs, scenario, variant):
    """Same keys, list lengths and plain scalar types after 0 steps, at MPC instants and in feedback mode; JSON
    without NaN; a JSON round trip into a new law restores the same state text."""
    law, other = ControlLaw(designs[variant]), ControlLaw(designs[variant])
    fresh = law.internal_state()
    shape = _shape(fresh)
    json.dumps(fresh, allow_nan=False)
    ref = scenario.reference()
    plant = UnicyclePlant(scenario.pose0, scenario.d1, scenario.d2)
    dt = scenario.step_size
    n_mpc = n_feedback = 0
    prev_mode = None
    for k in range(int(round(SHAPE_RUN_S[variant] / dt))):
        t = k * dt
        r = ref.sample(t)
        v, w, diag = law.step(t, plant.pose, (r.x, r.y, r.theta, r.v, r.omega), dt)
        plant.step(t, dt, v, w)
        st = law.internal_state()
        assert _shape(st) == shape, t
        n_mpc += diag.mpc_solved_now
        n_feedback += diag.mode == FEEDBACK
        if diag.mpc_solved_now or diag.mode != prev_mode:
            text = json.dumps(st, allow_nan=False)
            other.restore_internal_state(json.loads(text))
            assert json.dumps(other.internal_state(), allow_nan=False) == text, t
        prev_mode = diag.mode
    assert n_mpc > 0 and n_feedback > 0
    assert len(law.solve_times) == (law.counters["mpc_calls"] if law.mpc is not None else 0)
    if variant == "corrected":
        assert law.counters["mpc_calls"] > law.counters["mpc_failures"] == 0  # solved, warm-started MPC states


def test_round_trip_covers_mpc_solves(designs, scenario, ref_samples):
    """The 200 replayed steps of the corrected variant include warm-started MPC solves (t = 1.00 .. 1.15 s)."""
    dt = scenario.step_size
    law = ControlLaw(designs["corrected"])
    plant = UnicyclePlant(scenario.pose0, scenario.d1, scenario.d2)
    _run(law, plant, ref_samples, 0, 1000, dt)
    calls = law.counters["mpc_calls"]
    _run(law, plant, ref_samples, 1000, 1200, dt)
    # a solve at each switching instant of (18) in the window: the law is in its MPC phase until about 3.6 s
    assert law.counters["mpc_calls"] - calls == len(range(1000, 1200, round(scenario.application_time / dt))) > 0
    assert law.counters["mpc_failures"] == 0


@pytest.mark.parametrize("variant", VARIANTS)
def test_reset_equals_fresh(designs, scenario, ref_samples, variant):
    dt = scenario.step_size
    fresh = ControlLaw(designs[variant])
    fresh_state = json.dumps(fresh.internal_state())
    used = ControlLaw(designs[variant])
    _run(used, UnicyclePlant(scenario.pose0, scenario.d1, scenario.d2), ref_samples, 0, 400, dt)
    assert json.dumps(used.internal_state()) != fresh_state
    used.reset()
    assert json.dumps(used.internal_state()) == fresh_state
    assert used.solve_times == []
    a = _run(fresh, UnicyclePlant(scenario.pose0, scenario.d1, scenario.d2), ref_samples, 0, 300, dt)
    b = _run(used, UnicyclePlant(scenario.pose0, scenario.d1, scenario.d2), ref_samples, 0, 300, dt)
    assert a == b


# ----------------------------------------------------------------------------------------------- the command
@pytest.mark.parametrize("variant", VARIANTS)
def test_the_command_is_the_papers_law_clipped(designs, scenario, ref_samples, variant):
    """1.5 s of the closed loop with the law recomputed beside it from the design's gains (``commands.LawOracle``):
    errors (2), u0 of the feedback (19) or correction 5, the sliding variable (11), u1 of (13)-(14) or correction 6,
    and (v, omega) their inversion (5) clipped to V x W with the saturation flags.  The corrected design's speed
    budget keeps its command inside V x W without the clipping; the paper's law saturates."""
    dt = scenario.step_size
    law, oracle = ControlLaw(designs[variant]), LawOracle(designs[variant])
    plant = UnicyclePlant(scenario.pose0, scenario.d1, scenario.d2)
    sat = 0
    for k in range(1500):
        t = k * dt
        pose = plant.pose
        v, w, diag = law.step(t, pose, ref_samples[k], dt)
        oracle.check(pose, ref_samples[k], dt, v, w, diag)
        assert_clipped(v, w, ref_samples[k], diag, scenario.v_set, scenario.omega_set)
        assert all(math.isfinite(x) for x in diag.values())
        sat += diag.saturated_v or diag.saturated_omega
        plant.step(t, dt, v, w)
    if variant == "corrected":
        assert sat == 0
    else:
        assert sat > 0  # the clipping is exercised


@pytest.mark.parametrize("variant", VARIANTS)
def test_the_command_on_random_inputs_is_clipped_with_its_flags(designs, scenario, variant):
    law = ControlLaw(designs[variant])
    shape = _shape(law.internal_state())
    rng = np.random.default_rng(2024)
    dt = 1e-3
    sat = 0
    for k in range(200):
        pose = rng.uniform(-20, 20, 3)
        ref = (*rng.uniform(-2, 2, 2), rng.uniform(-50, 50), rng.uniform(0.0, 3.0), rng.uniform(-5, 5))
        v, w, diag = law.step(k * dt, pose, ref, dt)
        assert_clipped(v, w, ref, diag, scenario.v_set, scenario.omega_set)
        sat += diag.saturated_v + diag.saturated_omega
    assert sat > 0  # far errors: the clipping is exercised
    assert _shape(law.internal_state()) == shape  # numpy inputs leave no numpy scalars in the state


# ----------------------------------------------------------------------------------------------- predictor
def _inclusion_in_feedback(d, sc, seconds):
    law = ControlLaw(d)
    ref = sc.reference()
    plant = UnicyclePlant(sc.pose0, sc.d1, sc.d2)
    dt = sc.step_size
    n_feedback, worst = 0, -math.inf
    for k in range(int(round(seconds / dt)) + 1):
        t = k * dt
        r = ref.sample(t)
        v, w, diag = law.step(t, plant.pose, (r.x, r.y, r.theta, r.v, r.omega), dt)
        if diag.mode == FEEDBACK:
            n_feedback += 1
            z, e = np.array(diag.z), np.array(diag.e)
            worst = max(worst, float(np.max(np.concatenate([z[:3] - e, e - z[3:]]))))
        plant.step(t, dt, v, w)
    return n_feedback, worst


@pytest.mark.parametrize("case", ["paper", "random-start-piecewise-d"])
def test_predictor_inclusion_holds_in_feedback_mode(designs, scenario, case):
    if case == "paper":
        sc, d = scenario, designs["corrected"]
    else:
        sc = scenario.replace(
            initial={"pose": [-1.2, 0.7, 2.5]},
            perturbations={"d1": {"kind": "piecewise_random", "low": -0.6, "high": 0.6, "hold": 0.4, "seed": 5},
                           "d2": {"kind": "piecewise_random", "low": -0.5, "high": 0.6, "hold": 0.9, "seed": 6}})
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            d = design(sc, "corrected")
    n_feedback, worst = _inclusion_in_feedback(d, sc, 12.0)
    assert n_feedback > 5000          # most of the 12 s are spent in feedback mode
    assert worst <= 1e-12, worst       # lower <= e <= upper at every feedback step

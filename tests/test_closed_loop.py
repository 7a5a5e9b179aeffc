"""Closed-loop tests through orchestrator.api.run(engine="in-process"): the corrected variant on the paper scenario
and on 20 seeded random cases, the same runs with every controller input moved by one ulp at every step (the MPC's
outcome must not depend on rounding noise), and the paper variants (which must complete and report what happened)."""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest
from cases import Nudged, random_case

from fmu_src.law import ControlLaw
from fmu_src.scenario import Scenario
from orchestrator import inprocess
from orchestrator.api import run

N_RANDOM = 20
RANDOM_STOP_TIME = 30.0  # settling within 20 s, then 10 s more to see that it stays settled


def _run(scenario, variant, stop_time=None):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return run(scenario, variant=variant, engine="in-process", stop_time=stop_time)


@pytest.fixture(scope="module")
def paper() -> Scenario:
    return Scenario.preset("paper")


@pytest.fixture(scope="module")
def corrected(paper):
    return _run(paper, "corrected")


@pytest.fixture(scope="module")
def paper_run(paper):
    return _run(paper, "paper")


@pytest.fixture(scope="module")
def published_run(paper):
    return _run(paper, "paper-published")


def _assert_finite(signals):
    for name in signals.dtype.names:
        assert np.all(np.isfinite(signals[name])), name


def _assert_constraints_every_step(signals, sc):
    for name, (lo, hi) in (("x", sc.x_set), ("y", sc.y_set), ("v", sc.v_set), ("omega", sc.omega_set)):
        values = signals[name]
        assert np.all((values >= lo) & (values <= hi)), (name, values.min(), values.max())


def _error_norm(signals):
    return np.sqrt(signals["e1"] ** 2 + signals["e2"] ** 2 + signals["e3"] ** 2)


def _switching_instants(result) -> np.ndarray:
    """The rows of the switching instants t_i = i h of (18), h the MPC's application time."""
    sc = result.scenario
    return np.arange(0, result.signals.size, round(sc.application_time / sc.step_size))


# ----------------------------------------------------------------------------------------------- corrected, paper scenario
def test_corrected_run_covers_40_s(corrected):
    t = corrected.signals["time"]
    assert t[0] == 0.0 and t[-1] == pytest.approx(40.0, abs=1e-9)
    assert t.size == 40001
    assert corrected.summary["samples"] == 40001 and corrected.summary["engine"] == "in-process"


def test_corrected_no_nan_anywhere(corrected):
    _assert_finite(corrected.signals)
    assert corrected.summary["finite"] is True


def test_corrected_constraints_hold_at_every_step(corrected, paper):
    s = corrected.signals
    _assert_constraints_every_step(s, paper)
    assert np.abs(s["x"]).max() <= 1.6 and np.abs(s["y"]).max() <= 1.6
    # v and omega keep their sets without the law's clipping: the command never saturates
    assert not s["saturated_v"].any() and not s["saturated_omega"].any()
    c = corrected.summary["constraints"]
    assert c["satisfied"] is True and corrected.satisfied
    assert all(c[k]["violations"] == 0 for k in ("x", "y", "v", "omega"))


def test_corrected_tracking(corrected):
    tr = corrected.summary["tracking"]
    assert tr["settling_time_0.01"] is not None and tr["settling_time_0.01"] <= 8.0
    assert tr["settling_time_0.05"] is not None and tr["settling_time_0.05"] <= tr["settling_time_0.01"]
    assert tr["final_error_norm"] < 1e-3
    # the summary agrees with the signals
    s = corrected.signals
    err = _error_norm(s)
    assert tr["final_error_norm"] == pytest.approx(err[-1], rel=1e-12)
    after = s["time"] >= tr["settling_time_0.01"]
    assert np.all(err[after] < 0.01) and err[~after][-1] >= 0.01


def test_corrected_actuation(corrected):
    ac = corrected.summary["actuation"]
    assert ac["saturated_fraction_v"] <= 0.01
    assert ac["saturated_fraction_omega"] <= 0.01
    assert ac["rms_step_change_omega_last_10s"] <= 1e-3
    s = corrected.signals
    last = s["time"] >= 30.0
    assert ac["rms_step_change_omega_last_10s"] == pytest.approx(
        float(np.sqrt(np.mean(np.diff(s["omega"][last]) ** 2))), rel=1e-9)


def test_corrected_mpc(corrected):
    mp = corrected.summary["mpc"]
    assert mp["solver"] == corrected.design.mpc["solver"] == "rti"  # the default, named in summary and design
    assert mp["calls"] > 0
    assert mp["failures"] == 0
    assert corrected.signals["mpc_failures"].max() == 0
    assert mp["solve_time_median_s"] is not None and mp["solve_time_median_s"] > 0
    assert corrected.summary["predictor"]["inclusion_rate"] == pytest.approx(1.0)


# ----------------------------------------------------------------------------------------------- random cases
def test_random_cases_are_within_the_stated_ranges(paper):
    theta_d0 = paper.reference().sample(0.0).theta
    kinds = set()
    for seed in range(N_RANDOM):
        sc = random_case(paper, seed)
        x0, y0, th0 = sc.pose0
        assert abs(x0) <= 1.5 and abs(y0) <= 1.5 and abs(theta_d0 - th0) <= 1.4
        for d in (sc.d1, sc.d2):
            lo, hi = d.bounds()
            assert -0.6 - 1e-12 <= lo <= hi <= 0.6 + 1e-12
            kinds.add(type(d).__name__)
    assert kinds == {"Sinusoid", "PiecewiseConstantRandom"}


@pytest.fixture(scope="module")
def random_runs(paper) -> dict:
    """The corrected variant on each random case, ``RANDOM_STOP_TIME`` long: {seed: (scenario, result)}."""
    runs = {}
    for seed in range(N_RANDOM):
        sc = random_case(paper, seed)
        runs[seed] = (sc, _run(sc, "corrected", stop_time=RANDOM_STOP_TIME))
    return runs


@pytest.mark.parametrize("seed", range(N_RANDOM))
def test_random_case(random_runs, seed):
    sc, res = random_runs[seed]
    s = res.signals
    _assert_finite(s)
    _assert_constraints_every_step(s, sc)
    assert res.summary["constraints"]["satisfied"] is True
    settle = res.summary["tracking"]["settling_time_0.05"]
    assert settle is not None and settle <= 20.0, res.summary["tracking"]
    # the speed budget of correction 3 outranks the terminal set in the MPC: commands stay off the actuator limits
    ac = res.summary["actuation"]
    assert ac["saturated_fraction_v"] <= 0.01 and ac["saturated_fraction_omega"] <= 0.01, ac
    # every state constraint of the corrected MPC is soft, so each QP of the real-time iteration is feasible: no
    # solve fails
    assert res.summary["mpc"]["calls"] > 0 and res.summary["mpc"]["failures"] == 0


# ----------------------------------------------------------------------------------------------- rounding noise
class _NudgedLaw:
    """The law of a design seeing its pose and reference moved by one ulp at every step (``cases.Nudged``)."""

    def __init__(self, design, seed: int):
        self.law, self.nudge = ControlLaw(design), Nudged(seed)

    def step(self, t, pose, reference, dt):
        return self.law.step(t, self.nudge(pose), self.nudge(reference), dt)


def _assert_insensitive(nominal, scenario, design, stop_time, seed, monkeypatch):
    """The closed loop with nudged controller inputs: commands within 1e-6 of the nominal run's at every step,
    and the same MPC outcomes (calls, failures, mode) at every step."""
    monkeypatch.setattr(inprocess, "ControlLaw", lambda d: _NudgedLaw(d, seed))
    nudged, _ = inprocess.simulate(scenario, design, stop_time, scenario.step_size)
    assert nudged.shape == nominal.shape
    for name in ("v", "omega"):
        assert np.max(np.abs(nudged[name] - nominal[name])) <= 1e-6, name
    for name in ("mode", "mpc_calls", "mpc_failures"):
        assert np.array_equal(nudged[name], nominal[name]), name


def test_rounding_noise_does_not_change_the_paper_run(corrected, paper, monkeypatch):
    _assert_insensitive(corrected.signals, paper, corrected.design, paper.stop_time, 0, monkeypatch)


@pytest.mark.parametrize("seed", range(N_RANDOM))
def test_rounding_noise_does_not_change_a_random_case(random_runs, seed, monkeypatch):
    sc, res = random_runs[seed]
    _assert_insensitive(res.signals, sc, res.design, RANDOM_STOP_TIME, seed, monkeypatch)


# ----------------------------------------------------------------------------------------------- paper variants
@pytest.mark.parametrize("which", ["paper_run", "published_run"])
def test_paper_variants_complete_and_report(request, paper, which):
    res = request.getfixturevalue(which)
    s, summ = res.signals, res.summary
    assert s["time"][-1] == pytest.approx(40.0, abs=1e-9)
    _assert_finite(s)
    assert summ["finite"] is True
    c = summ["constraints"]
    assert isinstance(c["satisfied"], bool)
    for name, (lo, hi) in (("x", paper.x_set), ("y", paper.y_set), ("v", paper.v_set), ("omega", paper.omega_set)):
        bad = int(np.count_nonzero((s[name] < lo) | (s[name] > hi)))
        assert c[name]["violations"] == bad
        assert c[name]["min"] == s[name].min() and c[name]["max"] == s[name].max()
        if bad:
            assert c[name]["first_violation_time"] is not None and c[name]["max_violation"] > 0
    assert c["satisfied"] == all(c[k]["violations"] == 0 for k in ("x", "y", "v", "omega"))
    # the paper's law saturates, and each saturated command sits on a bound of its set
    for name, flag, bounds in (("v", "saturated_v", paper.v_set), ("omega", "saturated_omega", paper.omega_set)):
        assert s[flag].any() and np.isin(s[name][s[flag] == 1], bounds).all(), name
    tr, ac, mp = summ["tracking"], summ["actuation"], summ["mpc"]
    for key in ("final_error_norm", "final_position_error", "max_error_norm", "max_error_norm_last_10s"):
        assert math.isfinite(tr[key])
    for key in ("settling_time_0.05", "settling_time_0.01"):
        assert tr[key] is None or math.isfinite(tr[key])
    assert tr["final_error_norm"] == pytest.approx(_error_norm(s)[-1], rel=1e-12)
    for key, value in ac.items():
        assert math.isfinite(value), key
    assert ac["saturated_fraction_v"] == pytest.approx(np.mean(s["saturated_v"]))
    assert 0.0 <= summ["predictor"]["inclusion_rate"] <= 1.0
    assert isinstance(mp["calls"], int) and isinstance(mp["failures"], int)
    assert 0 <= mp["failures"] <= mp["calls"] <= _switching_instants(res).size  # one decision per instant
    assert mp["failures"] == int(s["mpc_failures"][-1]) and mp["calls"] == int(s["mpc_calls"][-1])


def test_paper_variant_counts_every_switching_instant_as_a_failure(paper_run):
    """E_f of (22) is empty for 'paper' (beta < 0): the MPC's terminal constraint can never be met."""
    mp, s = paper_run.summary["mpc"], paper_run.signals
    instants = _switching_instants(paper_run)
    np.testing.assert_array_equal(np.flatnonzero(np.diff(s["mpc_calls"], prepend=0)), instants)
    assert mp["calls"] == mp["failures"] == instants.size == 801  # 40 s / 0.05 s + 1
    assert paper_run.summary["mpc"]["time_in_mpc_mode_s"] == 0.0
    assert set(np.unique(paper_run.signals["mpc_status"])) == {3}


def test_paper_variants_do_not_converge(paper_run, published_run):
    """What the paper-findings report: neither paper variant tracks the reference."""
    for res in (paper_run, published_run):
        assert res.summary["tracking"]["settling_time_0.05"] is None
        assert res.summary["tracking"]["final_error_norm"] > 0.05

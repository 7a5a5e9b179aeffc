"""Tests of fmu_src/mpc.py: the sliding MPC of the corrected variant, Problem 1 (IntervalMPC), and the law's fallback
to the state feedback when a solve fails."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fmu_src.law import FEEDBACK, MPC, MPC_STATUS_CODES, ControlLaw
from fmu_src.mpc import IntervalMPC, MPCResult, SlidingMPC
from plant_model import UnicyclePlant


@pytest.fixture(scope="module")
def ref0(scenario):
    r = scenario.reference().sample(0.0)
    return (r.x, r.y, r.theta, r.v, r.omega)


def _sliding(d) -> SlidingMPC:
    return SlidingMPC(d.mpc, d.lmi["P"], d.limits)


def _check_hard_constraints(res: MPCResult, d, ref):
    N = int(d.mpc["horizon"])
    assert res.controls.shape == (N, 2)
    assert res.states.shape == (N + 1, 3)
    assert np.all(np.isfinite(res.controls)) and np.all(np.isfinite(res.states))
    tau1, tau2 = d.mpc["tau_bar"]
    assert np.all(np.abs(res.controls[:, 0]) <= tau1 + 1e-6)
    assert np.all(np.abs(res.controls[:, 1]) <= tau2 + 1e-6)
    # |w_d - u0_1| <= rho2_max on the whole plan (w_d is held over the horizon)
    assert np.all(np.abs(ref[4] - res.controls[:, 0]) <= d.mpc["rho2_max"] + 1e-6)
    assert res.u0 == (res.controls[0, 0], res.controls[0, 1])


def test_sliding_mpc_from_the_paper_e0(designs, ref0):
    d = designs["corrected"]
    mpc = _sliding(d)
    res = mpc.solve(d.e0, ref0)
    assert res.success, res.status
    assert res.status in ("Solve_Succeeded", "Solved_To_Acceptable_Level")
    _check_hard_constraints(res, d, ref0)
    np.testing.assert_allclose(res.states[0], d.e0, atol=1e-12)
    assert res.slack >= -1e-6 and math.isfinite(res.slack)
    assert res.solve_time_s >= 0.0


def test_sliding_mpc_plan_reduces_the_error_within_the_speed_budget(designs, ref0):
    """The predicted error shrinks over the horizon, and the plan keeps the speed budget of correction 3,
    |v_d c(e1) + (w_d - u0_1) e3 - u0_2| <= speed_max, at every node (that soft constraint outranks the
    terminal set)."""
    d = designs["corrected"]
    res = _sliding(d).solve(d.e0, ref0)
    norms = np.linalg.norm(res.states, axis=1)
    assert norms[-1] < 0.6 * norms[0]
    v_d, w_d = ref0[3], ref0[4]
    e, u = res.states[:-1], res.controls
    speed = v_d * np.cos(e[:, 0]) + (w_d - u[:, 0]) * e[:, 2] - u[:, 1]
    assert np.max(np.abs(speed)) <= d.mpc["speed_max"] + 1e-6


def test_sliding_mpc_warm_start_is_reused(designs, ref0):
    d = designs["corrected"]
    mpc = _sliding(d)
    first = mpc.solve(d.e0, ref0)
    cold_iterations = mpc._solver.stats()["iter_count"]
    memory = mpc.warm_start()
    assert first.success
    # the memory holds the solution just found (controls first, column-major)
    np.testing.assert_allclose(np.array(memory["x0"][:2 * mpc.N]).reshape(mpc.N, 2), first.controls, atol=1e-12)
    second = mpc.solve(d.e0, ref0)
    assert second.success, second.status
    assert mpc._solver.stats()["iter_count"] < cold_iterations
    np.testing.assert_allclose(second.controls, first.controls, atol=1e-4)  # IPOPT tol 1e-6 on the scaled KKT
    # set_warm_start restores the memory exactly; reset forgets it
    other = _sliding(d)
    other.set_warm_start(memory)
    assert other.warm_start() == memory
    other.reset()
    assert not np.any(other.warm_start()["lam_g"])


def test_sliding_mpc_from_a_far_error_returns_finite(designs, ref0):
    d = designs["corrected"]
    mpc = _sliding(d)
    for e in ([3.0, 5.0, -5.0], [1e6, -1e6, 1e6]):
        res = mpc.solve(e, ref0)
        assert isinstance(res.success, bool)
        assert all(math.isfinite(u) for u in res.u0)
        assert np.all(np.isfinite(res.controls)) and np.all(np.isfinite(res.states))
        if not res.success:
            assert res.u0 == (0.0, 0.0)
    # and it still solves the nominal problem afterwards (a failure resets the warm start)
    assert mpc.solve(d.e0, ref0).success


@pytest.mark.parametrize("scale", [1.0, 10.0, 1e3])
def test_interval_mpc_published_returns_without_nan(designs, scale):
    d = designs["paper-published"]
    mpc = IntervalMPC(d.mpc, d.predictor, d.lmi["P"], d.switching["threshold"])
    z0 = np.array(d.z0["lower"] + d.z0["upper"]) * scale
    res = mpc.solve(z0)
    assert isinstance(res.success, bool) and isinstance(res.status, str) and res.status
    assert all(math.isfinite(u) for u in res.u0)
    assert res.controls.shape == (mpc.N, 2) and res.states.shape == (mpc.N + 1, 6)
    assert np.all(np.isfinite(res.controls)) and np.all(np.isfinite(res.states))
    assert math.isfinite(res.solve_time_s)
    if res.success:
        tau1, tau2 = d.mpc["tau_bar"]
        assert np.all(np.abs(res.controls) <= np.array([tau1, tau2]) + 1e-6)
    else:
        assert res.u0 == (0.0, 0.0)


def test_paper_variant_has_no_mpc_and_counts_the_empty_terminal_set(designs, scenario, ref0):
    law = ControlLaw(designs["paper"])
    assert law.mpc is None
    v, w, diag = law.step(0.0, scenario.pose0, ref0, scenario.step_size)
    assert diag.mpc_failures == 1 and diag.mpc_calls == 1
    assert diag.mpc_status == MPC_STATUS_CODES["infeasible_empty_terminal_set"]
    assert diag.mode == FEEDBACK
    assert math.isfinite(v) and math.isfinite(w)


# ----------------------------------------------------------------------------------------------- fallback in the law
def _failed(N):
    return MPCResult(u0=(float("nan"), float("nan")), controls=np.full((N, 2), np.nan), states=np.full((N + 1, 3), np.nan),
                     status="Infeasible_Problem_Detected", success=False, solve_time_s=1e-3, slack=float("inf"))


def test_failed_solve_falls_back_to_feedback_and_is_counted(designs, scenario, monkeypatch):
    d = designs["corrected"]
    law = ControlLaw(d)
    calls = []

    def fail(e, ref):
        calls.append(tuple(e))
        return _failed(law.mpc.N)

    monkeypatch.setattr(law.mpc, "solve", fail)
    ref = scenario.reference()
    plant = UnicyclePlant(scenario.pose0, scenario.d1, scenario.d2)
    dt = scenario.step_size
    K = np.array(d.lmi["K"])
    (vlo, vhi), (wlo, whi) = scenario.v_set, scenario.omega_set
    for k in range(301):
        t = k * dt
        r = ref.sample(t)
        v, w, diag = law.step(t, plant.pose, (r.x, r.y, r.theta, r.v, r.omega), dt)
        assert math.isfinite(v) and math.isfinite(w)
        assert vlo <= v <= vhi and wlo <= w <= whi
        assert diag.mode == FEEDBACK
        np.testing.assert_allclose(diag.u0, K @ np.array(diag.e), rtol=1e-12, atol=1e-12)
        assert all(math.isfinite(x) for x in diag.values())
        plant.step(t, dt, v, w)
    # a solve is attempted at every switching instant (e0 is outside E_f): t = 0, 0.05, ..., 0.30
    assert len(calls) == 7
    assert diag.mpc_calls == 7 and diag.mpc_failures == 7
    assert diag.mpc_status == MPC_STATUS_CODES["failed"]
    assert law.counters["mpc_failures"] == 7


def test_one_failure_among_successes(designs, scenario, monkeypatch):
    """Only the second solve fails: the law uses feedback for that interval and the MPC again afterwards."""
    d = designs["corrected"]
    law = ControlLaw(d)
    real = law.mpc.solve
    count = {"n": 0}

    def sometimes(e, ref):
        count["n"] += 1
        return _failed(law.mpc.N) if count["n"] == 2 else real(e, ref)

    monkeypatch.setattr(law.mpc, "solve", sometimes)
    ref = scenario.reference()
    plant = UnicyclePlant(scenario.pose0, scenario.d1, scenario.d2)
    dt = scenario.step_size
    modes = []
    for k in range(200):
        t = k * dt
        r = ref.sample(t)
        v, w, diag = law.step(t, plant.pose, (r.x, r.y, r.theta, r.v, r.omega), dt)
        assert math.isfinite(v) and math.isfinite(w)
        assert scenario.v_set[0] <= v <= scenario.v_set[1] and scenario.omega_set[0] <= w <= scenario.omega_set[1]
        modes.append(diag.mode)
        plant.step(t, dt, v, w)
    assert modes[:50] == [MPC] * 50
    assert modes[50:100] == [FEEDBACK] * 50
    assert modes[100:] == [MPC] * 100
    assert diag.mpc_failures == 1 and diag.mpc_calls == 4
    assert diag.mpc_status == MPC_STATUS_CODES["solved"]


# ----------------------------------------------------------------------------------------------- the sqp solver
def _with_mpc(d, **changes):
    from fmu_src.design_document import Design

    doc = d.to_dict()
    doc["mpc"] = {**doc["mpc"], **changes}
    return Design.from_dict(doc)


def test_sqp_solves_the_sliding_mpc_like_ipopt(designs, ref0):
    """Both solvers solve the same NLP: the same plan to the solvers' tolerances, and sqp's warm start holds its
    solution and multipliers."""
    d = designs["corrected"]
    ip = SlidingMPC(d.mpc, d.lmi["P"], d.limits, solver="ipopt").solve(d.e0, ref0)
    mpc = SlidingMPC(d.mpc, d.lmi["P"], d.limits, solver="sqp")
    sq = mpc.solve(d.e0, ref0)
    assert ip.success and sq.success and sq.status == "Solve_Succeeded"
    _check_hard_constraints(sq, d, ref0)
    np.testing.assert_allclose(sq.controls, ip.controls, atol=2e-3)
    assert np.array(mpc.warm_start()["x0"][:2 * mpc.N]).reshape(mpc.N, 2).tolist() == sq.controls.tolist()
    assert any(mpc.warm_start()["lam_g"])
    again = mpc.solve(d.e0, ref0)  # warm-started from its own solution: converges at once
    assert again.success and mpc._solver.stats()["iter_count"] <= 1


def test_sqp_iteration_cap_and_short_step_are_failures(designs, scenario):
    """Problem 1 of the published design over the first 0.5 s of the paper run: sqp stops at its iteration cap or on
    a short step without converging; both are failures that reset the warm start and give finite, zero controls,
    and the law falls back to the state feedback."""
    from fmu_src.mpc import SQP_ITERATION_CAP, SQP_MAX_ITER

    law = ControlLaw(_with_mpc(designs["paper-published"], solver="sqp"))
    mpc, solve = law.mpc, law.mpc.solve
    statuses = []

    def checked(z):
        res = solve(z)
        statuses.append(res.status)
        assert not res.success and res.u0 == (0.0, 0.0)
        assert np.all(np.isfinite(res.controls)) and np.all(np.isfinite(res.states))
        if res.status == SQP_ITERATION_CAP:
            assert mpc._solver.stats()["iter_count"] == SQP_MAX_ITER
        assert not any(mpc.warm_start()["lam_g"]) and not any(mpc.warm_start()["lam_x"])
        return res

    mpc.solve = checked
    ref, dt = scenario.reference(), scenario.step_size
    plant = UnicyclePlant(scenario.pose0, scenario.d1, scenario.d2)
    for k in range(500):
        r = ref.sample(k * dt)
        v, w, diag = law.step(k * dt, plant.pose, (r.x, r.y, r.theta, r.v, r.omega), dt)
        assert diag.mode == FEEDBACK
        plant.step(k * dt, dt, v, w)
    assert len(statuses) == 10 and diag.mpc_failures == 10
    assert {SQP_ITERATION_CAP, "Search_Direction_Becomes_Too_Small"} <= set(statuses)


@pytest.mark.parametrize("solver", ["ipopt", "sqp"])
def test_time_budget_turns_a_slow_solve_into_a_fallback(designs, scenario, solver):
    """A budget of 1e-6 h (50 ns) is below any solve: every MPC instant is counted as failed, with the state
    feedback instead; without a budget the same solve succeeds."""
    from fmu_src.mpc import TIME_BUDGET_EXCEEDED

    d = designs["corrected"]
    r = scenario.reference().sample(0.0)
    ref = (r.x, r.y, r.theta, r.v, r.omega)
    tight = SlidingMPC(_with_mpc(d, time_budget=1e-6).mpc, d.lmi["P"], d.limits, solver=solver)
    assert tight.time_budget_s == pytest.approx(1e-6 * scenario.application_time)
    res = tight.solve(d.e0, ref)
    assert res.status == TIME_BUDGET_EXCEEDED and not res.success and res.u0 == (0.0, 0.0)
    assert SlidingMPC(d.mpc, d.lmi["P"], d.limits, solver=solver).solve(d.e0, ref).success
    law = ControlLaw(_with_mpc(d, time_budget=1e-6, solver=solver))
    _, _, diag = law.step(0.0, scenario.pose0, ref, scenario.step_size)
    assert diag.mode == FEEDBACK and diag.mpc_failures == 1 and diag.mpc_status == MPC_STATUS_CODES["failed"]


def test_the_law_uses_the_designs_solver(designs):
    d = designs["corrected"]
    assert ControlLaw(_with_mpc(d, solver="sqp")).mpc.solver == "sqp"
    assert ControlLaw(_with_mpc(d, solver="ipopt")).mpc.solver == "ipopt"
    with pytest.raises(ValueError, match="unknown MPC solver 'newton'"):
        ControlLaw(_with_mpc(d, solver="newton"))


def test_sqp_closed_loop_keeps_the_constraints_on_the_paper_scenario():
    """The 40 s paper run, corrected variant, in-process with the sqp solver: every constraint at every step, and it
    tracks; one of the 73 solves (t = 0.65 s, the early transient) reaches the iteration cap and the state feedback
    takes that interval (measured; the same in the co-simulations, which sample the reference alike)."""
    from orchestrator import run

    result = run("paper", variant="corrected", engine="in-process", mpc_solver="sqp")
    s = result.summary
    assert result.design.mpc["solver"] == "sqp"
    assert result.satisfied
    assert s["mpc"]["calls"] == 73 and s["mpc"]["failures"] == 1
    assert s["tracking"]["final_error_norm"] < 1e-3
    assert s["tracking"]["settling_time_0.01"] < 10.0


# ----------------------------------------------------------------------------------------------- [mpc] solver, time_budget
def test_scenario_mpc_solver_and_time_budget(scenario):
    from fmu_src.scenario import DEFAULT_MPC_SOLVER, Scenario, ScenarioError

    data = scenario.to_dict()
    assert data["mpc"]["solver"] == scenario.mpc_solver and data["mpc"]["time_budget"] == scenario.time_budget
    # both may be left out
    del data["mpc"]["solver"], data["mpc"]["time_budget"]
    sc = Scenario.from_dict(data)
    assert sc.mpc_solver == DEFAULT_MPC_SOLVER and sc.time_budget == 0.0
    changed = scenario.replace(mpc={"solver": "sqp", "time_budget": 0.5})
    assert (changed.mpc_solver, changed.time_budget) == ("sqp", 0.5)
    assert Scenario.from_dict(changed.to_dict()) == changed
    for bad, message in (({"solver": "newton"}, "mpc.solver: must be one of 'ipopt', 'sqp', got 'newton'"),
                         ({"solver": 1}, "mpc.solver: must be one of 'ipopt', 'sqp', got 1"),
                         ({"solver": ["sqp"]}, "mpc.solver: must be one of"),
                         ({"time_budget": -0.1}, r"mpc.time_budget: a fraction of h in \[0, 1\]"),
                         ({"time_budget": 1.5}, r"mpc.time_budget: a fraction of h in \[0, 1\]"),
                         ({"time_budget": "fast"}, "mpc.time_budget: expected a number"),
                         ({"time_budget": float("nan")}, "mpc.time_budget: must be finite")):
        with pytest.raises(ScenarioError, match=message):
            scenario.replace(mpc=bad)
    with pytest.raises(ScenarioError, match="mpc: unknown key"):
        scenario.replace(mpc={"solvers": "sqp"})


def test_design_json_records_the_solver_and_budget(scenario, tmp_path):
    from fmu_src.design import design
    from fmu_src.design_document import Design

    d = design(scenario.replace(mpc={"solver": "sqp", "time_budget": 0.25}), "corrected")
    back = Design.from_json(d.to_json(tmp_path / "d.json"))
    assert back.mpc["solver"] == "sqp" and back.mpc["time_budget"] == 0.25


def test_cli_mpc_solver_overrides_the_scenario(tmp_path, capsys):
    import json

    from orchestrator.cli import main

    out = tmp_path / "design.json"
    assert main(["design", "--mpc-solver", "sqp", "--out", str(out), "--quiet"]) == 0
    assert json.loads(out.read_text())["mpc"]["solver"] == "sqp"
    with pytest.raises(SystemExit) as exc:
        main(["design", "--mpc-solver", "newton", "--out", str(tmp_path / "x.json")])
    assert exc.value.code == 2
    assert "invalid choice: 'newton'" in capsys.readouterr().err

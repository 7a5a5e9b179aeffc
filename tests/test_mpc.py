"""Tests of fmu_src/mpc.py: the sliding MPC of the corrected variant, Problem 1 (IntervalMPC), the real-time
iteration against independent oracles (the QP's KKT conditions checked with numpy, IPOPT on the same NLP), and the
law's fallback to the state feedback when a solve fails.

The tests of the NLP's solution (its constraints, its plan) solve it to convergence with IPOPT; the real-time
iteration takes one step per sample and reaches that solution only over several samples."""

from __future__ import annotations

import math

import numpy as np
import pytest
from commands import assert_clipped

from fmu_src.law import FEEDBACK, MPC, MPC_STATUS_CODES, ControlLaw
from fmu_src.mpc import IntervalMPC, MPCResult, SlidingMPC
from plant_model import UnicyclePlant


@pytest.fixture(scope="module")
def ref0(scenario):
    r = scenario.reference().sample(0.0)
    return (r.x, r.y, r.theta, r.v, r.omega)


def _sliding(d, solver: str = "ipopt") -> SlidingMPC:
    return SlidingMPC(d.mpc, d.lmi["P"], d.limits, solver=solver)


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
    cold_iterations = mpc._ipopt.stats()["iter_count"]
    memory = mpc.warm_start()
    assert first.success
    # the memory holds the solution just found (controls first, column-major)
    np.testing.assert_allclose(np.array(memory["x0"][:2 * mpc.N]).reshape(mpc.N, 2), first.controls, atol=1e-12)
    second = mpc.solve(d.e0, ref0)
    assert second.success, second.status
    assert mpc._ipopt.stats()["iter_count"] < cold_iterations
    np.testing.assert_allclose(second.controls, first.controls, atol=1e-4)  # IPOPT tol 1e-6 on the scaled KKT
    # set_warm_start restores the memory exactly; reset forgets it
    other = _sliding(d)
    other.set_warm_start(memory)
    assert other.warm_start() == memory
    other.reset()
    assert not np.any(other.warm_start()["lam_g"])


@pytest.mark.parametrize("solver", ["rti", "ipopt"])
def test_sliding_mpc_from_a_far_error_returns_finite(designs, ref0, solver):
    d = designs["corrected"]
    mpc = _sliding(d, solver)
    for e in ([3.0, 5.0, -5.0], [1e6, -1e6, 1e6]):
        res = mpc.solve(e, ref0)
        assert isinstance(res.success, bool)
        assert all(math.isfinite(u) for u in res.u0)
        assert np.all(np.isfinite(res.controls)) and np.all(np.isfinite(res.states))
        if not res.success:
            assert res.u0 == (0.0, 0.0)
    # and it still solves the nominal problem afterwards (a failure resets the warm start)
    assert mpc.solve(d.e0, ref0).success


@pytest.mark.parametrize("solver", ["rti", "ipopt"])
@pytest.mark.parametrize("scale", [1.0, 10.0, 1e3])
def test_interval_mpc_published_returns_without_nan(designs, scale, solver):
    d = designs["paper-published"]
    mpc = IntervalMPC(d.mpc, d.predictor, d.lmi["P"], d.switching["threshold"], solver=solver)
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
    for k in range(301):
        t = k * dt
        r = ref.sample(t)
        rv = (r.x, r.y, r.theta, r.v, r.omega)
        v, w, diag = law.step(t, plant.pose, rv, dt)
        assert math.isfinite(v) and math.isfinite(w)
        assert_clipped(v, w, rv, diag, scenario.v_set, scenario.omega_set)
        assert diag.mode == FEEDBACK
        np.testing.assert_allclose(diag.u0, K @ np.array(diag.e), rtol=1e-12, atol=1e-12)
        assert all(math.isfinite(x) for x in diag.values())
        plant.step(t, dt, v, w)
    # a solve is attempted at every switching instant t_i = i h of (18) (e0 is outside E_f): t = 0, 0.05, ..., 0.30
    instants = len(range(0, 301, round(scenario.application_time / dt)))
    assert len(calls) == instants == 7
    assert diag.mpc_calls == instants and diag.mpc_failures == instants
    assert diag.mpc_status == MPC_STATUS_CODES["failed"]
    assert law.counters["mpc_failures"] == instants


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
        rv = (r.x, r.y, r.theta, r.v, r.omega)
        v, w, diag = law.step(t, plant.pose, rv, dt)
        assert math.isfinite(v) and math.isfinite(w)
        assert_clipped(v, w, rv, diag, scenario.v_set, scenario.omega_set)
        modes.append(diag.mode)
        plant.step(t, dt, v, w)
    per = round(scenario.application_time / dt)  # steps between switching instants (18): 50
    assert modes[:per] == [MPC] * per
    assert modes[per:2 * per] == [FEEDBACK] * per
    assert modes[2 * per:] == [MPC] * (200 - 2 * per)
    assert diag.mpc_failures == 1 and diag.mpc_calls == len(range(0, 200, per))
    assert diag.mpc_status == MPC_STATUS_CODES["solved"]


# ----------------------------------------------------------------------------------------------- the real-time iteration
def _with_mpc(d, **changes):
    from fmu_src.design_document import Design

    doc = d.to_dict()
    doc["mpc"] = {**doc["mpc"], **changes}
    return Design.from_dict(doc)


def _p(e, ref):
    return np.array([*e, *ref], float)


def test_rti_step_satisfies_the_kkt_conditions_of_its_qp(designs, ref0):
    """Each SQP iteration's step dw solves the QP that ``linearise`` describes, checked with numpy alone: H positive
    definite (the convexification), dw within its bounds, J dw within its bounds, stationarity
    H dw + g + J' lam_a + lam_x = 0, and each multiplier of the right sign and zero where its bound is inactive
    (casadi's convention: lam < 0 at a lower bound, > 0 at an upper one).  Along the iterations of a sequence of
    warm-started solves, whose result is the last iteration's."""
    from fmu_src.mpc import ITERATIONS, RTI_OK

    d = designs["corrected"]
    mpc = _sliding(d, "rti")
    rti = mpc.rti
    e = np.array(d.e0, float)
    for k in range(4):
        w, lx, lg = (np.array(v, float) for v in mpc.warm_start().values())
        p = _p(e, ref0)
        for _ in range(ITERATIONS):
            qp = {k_: np.array(v) for k_, v in rti.linearise(w=w, p=p, lam_g=lg).items()}
            w1, lx, lg, status = rti.iterate(w, p, lx, lg)
            assert status == RTI_OK
            dw, w = w1 - w, w1
            H, g, J = qp["h"], qp["g"].ravel(), qp["a"]
            assert np.allclose(H, H.T, rtol=0, atol=0) and np.linalg.eigvalsh(H).min() > 0.0
            tol = 1e-7 * (1.0 + np.abs(g).max())
            # DAQP's primal tolerance is 1e-6 in its own scaled variables: up to 6e-6 is seen on rows of norm 1.4
            row = 1e-5 * (1.0 + np.linalg.norm(J, axis=1))
            for x, lo, hi, lam, eps in ((dw, qp["lbx"].ravel(), qp["ubx"].ravel(), lx, 1e-6),
                                        (J @ dw, qp["lba"].ravel(), qp["uba"].ravel(), lg, row)):
                assert np.all(x >= lo - eps) and np.all(x <= hi + eps)
                assert np.all(lam[x > lo + 10 * eps] >= -tol) and np.all(lam[x < hi - 10 * eps] <= tol)
            np.testing.assert_allclose(H @ dw + g + J.T @ lg + lx, 0.0, atol=tol)
        res = mpc.solve(e, ref0)
        assert res.success, res.status
        assert mpc.warm_start()["x0"] == w.tolist()  # the solve is these iterations
        e = res.states[1]  # the next sample starts from the predicted error


def test_rti_iterations_converge_to_the_ipopt_solution(designs, ref0):
    """Repeated at one parameter, real-time iterations are SQP iterations with full steps: they reach the NLP's
    solution as found by IPOPT (an independent solver, interior point), to IPOPT's tolerance."""
    d = designs["corrected"]
    rti = _sliding(d, "rti")
    for _ in range(30):
        res = rti.solve(d.e0, ref0)
        assert res.success, res.status
    ip = _sliding(d, "ipopt").solve(d.e0, ref0)
    assert ip.success
    np.testing.assert_allclose(res.controls, ip.controls, atol=1e-4)
    assert res.slack == pytest.approx(ip.slack, rel=1e-4)  # the terminal set is out of reach from e0: both relax it


def test_rti_failures_reset_the_warm_start(designs, monkeypatch, ref0):
    """A QP that DAQP does not solve, or a linearisation that raises, is a failure: zero controls, finite arrays,
    the warm start forgotten."""
    from fmu_src.mpc import RTI_EVALUATION_FAILED, RTI_QP_FAILED

    d = designs["corrected"]
    mpc = _sliding(d, "rti")
    assert mpc.solve(d.e0, ref0).success and any(mpc.warm_start()["lam_g"])

    class Unsolved:
        def __call__(self, **qp):
            return {"x": np.full(qp["g"].shape, np.nan), "lam_x": qp["lam_x0"], "lam_a": qp["lam_a0"]}

        def stats(self):
            return {"success": False}

    monkeypatch.setattr(mpc.rti, "qp", Unsolved())
    res = mpc.solve(d.e0, ref0)
    assert (res.status, res.success, res.u0) == (RTI_QP_FAILED, False, (0.0, 0.0))
    assert not any(mpc.warm_start()["lam_g"]) and np.all(np.isfinite(res.controls))

    def raising(**_):
        raise RuntimeError("eigenvalue iteration did not converge")

    monkeypatch.setattr(mpc.rti, "linearise", raising)
    res = mpc.solve(d.e0, ref0)
    assert (res.status, res.success, res.u0) == (RTI_EVALUATION_FAILED, False, (0.0, 0.0))


def test_rti_on_problem_1_fails_where_its_hard_constraints_are_infeasible(designs, scenario):
    """Problem 1 of the published design keeps the paper's hard constraints (z in E x E, the terminal V_z <=
    epsilon / beta): from the predictor of the paper run they are infeasible, IPOPT fails on every instant of the
    first 0.5 s (as the full run shows), and so does every real-time iteration; each failure resets the warm start
    and the law falls back to the state feedback."""
    law = ControlLaw(_with_mpc(designs["paper-published"], solver="rti"))
    reference = IntervalMPC(designs["paper-published"].mpc, designs["paper-published"].predictor,
                            designs["paper-published"].lmi["P"], designs["paper-published"].switching["threshold"],
                            solver="ipopt")
    mpc, solve = law.mpc, law.mpc.solve
    statuses = []

    def checked(z):
        res = solve(z)
        statuses.append(res.status)
        assert not res.success and res.u0 == (0.0, 0.0)
        assert np.all(np.isfinite(res.controls)) and np.all(np.isfinite(res.states))
        assert not any(mpc.warm_start()["lam_g"]) and not any(mpc.warm_start()["lam_x"])
        reference.reset()
        assert not reference.solve(z).success
        return res

    mpc.solve = checked
    ref, dt = scenario.reference(), scenario.step_size
    plant = UnicyclePlant(scenario.pose0, scenario.d1, scenario.d2)
    for k in range(500):
        r = ref.sample(k * dt)
        v, w, diag = law.step(k * dt, plant.pose, (r.x, r.y, r.theta, r.v, r.omega), dt)
        assert diag.mode == FEEDBACK
        plant.step(k * dt, dt, v, w)
    instants = len(range(0, 500, round(scenario.application_time / dt)))  # t_i = i h of (18) within 0.5 s
    assert len(statuses) == instants and diag.mpc_failures == instants


@pytest.mark.parametrize("solver", ["ipopt", "rti"])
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
    assert d.mpc["solver"] == "rti"  # the default of the paper scenario
    assert ControlLaw(d).mpc.solver == "rti"
    assert ControlLaw(_with_mpc(d, solver="ipopt")).mpc.solver == "ipopt"
    with pytest.raises(ValueError, match="unknown MPC solver 'newton'"):
        ControlLaw(_with_mpc(d, solver="newton"))


# ----------------------------------------------------------------------------------------------- [mpc] solver, time_budget
def test_scenario_mpc_solver_and_time_budget(scenario):
    from fmu_src.scenario import DEFAULT_MPC_SOLVER, Scenario, ScenarioError

    data = scenario.to_dict()
    assert data["mpc"]["solver"] == scenario.mpc_solver and data["mpc"]["time_budget"] == scenario.time_budget
    # both may be left out
    del data["mpc"]["solver"], data["mpc"]["time_budget"]
    sc = Scenario.from_dict(data)
    assert sc.mpc_solver == DEFAULT_MPC_SOLVER and sc.time_budget == 0.0
    changed = scenario.replace(mpc={"solver": "ipopt", "time_budget": 0.5})
    assert (changed.mpc_solver, changed.time_budget) == ("ipopt", 0.5)
    assert Scenario.from_dict(changed.to_dict()) == changed
    for bad, message in (({"solver": "newton"}, "mpc.solver: must be one of 'rti', 'ipopt', got 'newton'"),
                         ({"solver": "sqp"}, "mpc.solver: must be one of 'rti', 'ipopt', got 'sqp'"),
                         ({"solver": 1}, "mpc.solver: must be one of 'rti', 'ipopt', got 1"),
                         ({"solver": ["rti"]}, "mpc.solver: must be one of"),
                         ({"time_budget": -0.1}, r"mpc.time_budget: a fraction of h in \[0, 1\]"),
                         ({"time_budget": 1.5}, r"mpc.time_budget: a fraction of h in \[0, 1\]"),
                         ({"time_budget": "fast"}, "mpc.time_budget: expected a number"),
                         ({"time_budget": float("nan")}, "mpc.time_budget: must be finite")):
        with pytest.raises(ScenarioError, match=message):
            scenario.replace(mpc=bad)
    with pytest.raises(ScenarioError, match="mpc: unknown key"):
        scenario.replace(mpc={"solvers": "rti"})


def test_design_json_records_the_solver_and_budget(scenario, tmp_path):
    from fmu_src.design import design
    from fmu_src.design_document import Design

    d = design(scenario.replace(mpc={"solver": "ipopt", "time_budget": 0.25}), "corrected")
    back = Design.from_json(d.to_json(tmp_path / "d.json"))
    assert back.mpc["solver"] == "ipopt" and back.mpc["time_budget"] == 0.25


def test_cli_mpc_solver_overrides_the_scenario(tmp_path, capsys):
    import json

    from orchestrator.cli import main

    out = tmp_path / "design.json"
    assert main(["design", "--mpc-solver", "ipopt", "--out", str(out), "--quiet"]) == 0
    assert json.loads(out.read_text())["mpc"]["solver"] == "ipopt"
    with pytest.raises(SystemExit) as exc:
        main(["design", "--mpc-solver", "newton", "--out", str(tmp_path / "x.json")])
    assert exc.value.code == 2
    assert "invalid choice: 'newton'" in capsys.readouterr().err

"""Tests of fmu_src/design.py (with ismc.py and lmi.py): the design JSON of each variant and its a-posteriori claims,
re-checked here with numpy (and, for beta of (22), a small SDP) from the JSON alone."""

from __future__ import annotations

import json
import math
import warnings

import cvxpy as cp
import numpy as np
import pytest

from fmu_src import lmi
from fmu_src.design import PUBLISHED, VARIANTS, Design, DesignError, VerificationError, design
from fmu_src.law import ControlLaw
from fmu_src.lmi import SOLVERS
from fmu_src.scenario import Scenario
from plant_model import UnicyclePlant

E0 = (0.0708, -1.5316, 0.3926)


@pytest.fixture(scope="module")
def docs(designs) -> dict:
    """The design JSON documents, parsed strictly (NaN or Infinity in the text is an error)."""
    def reject(token):
        raise ValueError(f"non-standard JSON constant {token}")

    return {v: json.loads(d.to_json(), parse_constant=reject) for v, d in designs.items()}


# ----------------------------------------------------------------------------------------------- paper
def test_paper_json_fields(docs):
    doc = docs["paper"]
    assert doc["variant"] == "paper"
    rb = doc["reference_bounds"]
    # the figures of the design notes' independent prototype (paper-findings.md, section 1), to their 4 digits
    assert rb["v_d_min"] == pytest.approx(0.1462, abs=1e-4)
    assert rb["v_d_max"] == pytest.approx(0.4696, abs=1e-4)
    assert rb["omega_d_max"] == pytest.approx(1.2246, abs=1e-4)
    assert doc["e0"] == pytest.approx(E0, abs=1e-4)
    ism = doc["ismc"]
    assert ism["F_max"] == pytest.approx(6.177, abs=1e-3)
    assert ism["A_max"] == pytest.approx(57.75, abs=0.01)
    assert ism["lemma1_holds"] is False
    assert isinstance(ism["lemma1_reason"], str) and ism["lemma1_reason"] and ism["lemma1_reason"] != "holds"
    lm = doc["lmi"]
    assert lm["solver"] in SOLVERS
    assert lm["status"] in ("optimal", "optimal_inaccurate")
    assert math.isfinite(lm["solve_time_s"]) and lm["solve_time_s"] >= 0.0
    assert isinstance(lm["check"], dict) and lm["check"]["passed"] is True
    assert math.isfinite(lm["beta"])


@pytest.mark.parametrize("variant", VARIANTS)
def test_e0_matches_the_centre_of_the_published_z0(docs, variant):
    centre = 0.5 * (np.array(PUBLISHED["z0_lower"]) + np.array(PUBLISHED["z0_upper"]))
    assert docs[variant]["e0"] == pytest.approx(centre, abs=5e-5)


def test_paper_ismc_numbers_recomputed(docs, scenario):
    doc = docs["paper"]
    ism, poly = doc["ismc"], doc["polytope"]
    F = scenario.d_max * math.hypot(scenario.v_max, scenario.omega_max)
    A = sum(np.linalg.norm(np.array(M), 2) for M in poly["A_j"])
    assert ism["F_max"] == pytest.approx(F, rel=1e-12)
    assert ism["A_max"] == pytest.approx(A, rel=1e-12)
    assert poly["rho2_max"] == pytest.approx(1.6 * 9.0, rel=1e-12)
    xy = 3.2 + 3.2
    e_max = math.sqrt(math.pi ** 2 + 2 * xy ** 2)
    tau_max = math.hypot(doc["reference_bounds"]["omega_d_max"] + 9.0, doc["reference_bounds"]["v_d_max"] + 5.0)
    u1_max = 1.1 * (F + A * e_max)
    assert ism["e_max"] == pytest.approx(e_max, rel=1e-12)
    assert ism["tau_max"] == pytest.approx(tau_max, rel=1e-12)
    assert ism["u1_max"] == pytest.approx(u1_max, rel=1e-12)
    assert u1_max > tau_max  # hence Lemma 1 fails: no input budget is left
    assert "tau_max" in ism["lemma1_reason"]


def _best_beta(doc: dict) -> float:
    """The largest beta of (22) any (Q_l, R_l) satisfying (20)-(21) can give with the JSON's P_l and K_l.

    The JSON carries X_l = P_l^-1 and Y_l = K_l X_l but not Q_l, R_l; with P_l diagonal, beta = min_i Phi_ii /
    (P0 + P1+ + P2+)_ii and Phi is concave in (Q, R), so the maximum is a convex problem.
    """
    pr, lm = doc["predictor"], doc["lmi"]
    A0c, A1c, A2c, Bc = (np.array(pr[k], float) for k in ("A0c", "A1c", "A2c", "Bc"))
    P = [np.array(p, float) for p in lm["P"]]
    X = [np.diag(1.0 / p) for p in P]
    Y = [np.array(k, float) @ x for k, x in zip(lm["K"], X)]
    S0, S1, S2 = A0c @ X[0] + Bc @ Y[0], A1c @ X[1] + Bc @ Y[1], A2c @ X[2] + Bc @ Y[2]
    n = 6
    q = [cp.Variable(n) for _ in range(3)]
    r0, r1, r2 = cp.Variable(n), cp.Variable(n, nonneg=True), cp.Variable(n, nonneg=True)
    Q = [cp.diag(v) for v in q]
    R0, R1, R2 = cp.diag(r0), cp.diag(r1), cp.diag(r2)
    O12, O13, O23 = S1 + S0.T + R1, S2 - S0.T - R2, S2 - S1.T + R0
    Om = cp.bmat([[S0 + S0.T + Q[0], O12, O13], [O12.T, S1 + S1.T + Q[1], O23], [O13.T, O23.T, Q[2] - S2 - S2.T]])
    t, mq, mr = cp.Variable(), cp.Variable(n), cp.Variable(n)
    psum = P[0] + np.maximum(P[1], 0) + np.maximum(P[2], 0)
    cons = [0.5 * (Om + Om.T) << 0,
            q[0] + cp.minimum(q[1], q[2]) + 2 * cp.minimum(r1, r2) >= 1e-6,
            mq <= cp.multiply(P[1] ** 2, q[1]), mq <= cp.multiply(P[2] ** 2, q[2]),
            mr <= cp.multiply(P[1] ** 2, r1), mr <= cp.multiply(P[2] ** 2, r2),
            cp.multiply(P[0] ** 2, q[0]) + mq + 2 * mr >= t * psum]
    prob = cp.Problem(cp.Maximize(t), cons)
    prob.solve(solver="CLARABEL")
    assert prob.status in ("optimal", "optimal_inaccurate"), prob.status
    return float(t.value)


def test_paper_beta_sign_recomputed_from_P(docs):
    doc = docs["paper"]
    lm, sw = doc["lmi"], doc["switching"]
    assert all(min(p) > 0 for p in lm["P"])  # X_l > 0
    best = _best_beta(doc)
    # the (20)-(21) certificate exists for the JSON's P, K (the SDP is feasible) but beta < 0 for every one:
    assert best < 0.0
    assert lm["beta"] <= best + 1e-6 * abs(best)
    assert lm["beta"] < 0.0 and lm["E_f_empty"] is True
    assert sw["empty"] is True and sw["threshold"] is None


def test_published_variant_reports_the_published_numbers(docs):
    doc = docs["paper-published"]
    ism, lm, sw = doc["ismc"], doc["lmi"], doc["switching"]
    assert ism["F_max"] == 0.6177
    assert ism["A_max"] == 8.1458
    assert ism["gamma"] == 0.5
    assert lm["beta"] == 5.0911 and sw["beta"] == 5.0911
    assert sw["epsilon"] == 0.0011
    assert sw["threshold"] == pytest.approx(0.0011 / 5.0911, rel=1e-12)
    assert doc["z0"] == {"lower": PUBLISHED["z0_lower"], "upper": PUBLISHED["z0_upper"]}
    for K, Kp in zip(lm["K"], (PUBLISHED["K0"], PUBLISHED["K1"], PUBLISHED["K2"])):
        np.testing.assert_array_equal(np.array(K, float), np.array(Kp, float))
    assert doc["polytope"]["rho1_range"][1] == 0.6918  # the published vbar_d
    assert ism["lemma1_holds"] is False
    # the certificate found for the published gains gives a negative beta, and it is disclosed
    assert lm["beta_from_certificate"] < 0.0
    assert _best_beta(doc) < 0.0


# ----------------------------------------------------------------------------------------------- corrected
def _corrected_arrays(doc):
    lm = doc["lmi"]
    P, K, beta = np.array(lm["P"], float), np.array(lm["K"], float), float(lm["beta"])
    (lo, hi), r2 = doc["polytope"]["rho1_range"], doc["polytope"]["rho2_max"]
    vertices = [np.array([[0.0, 0.0, 0.0], [0.0, 0.0, 0.0], [r1, -s * r2, 0.0]]) for r1 in (lo, hi) for s in (-1, 1)]
    return P, K, beta, vertices


def test_corrected_lyapunov_inequality_on_the_vertices(docs):
    doc = docs["corrected"]
    P, K, beta, vertices = _corrected_arrays(doc)
    B = np.array([[1.0, 0.0], [0.0, 1.0], [0.0, 0.0]])
    np.testing.assert_allclose(P, P.T, atol=1e-12)
    assert np.linalg.eigvalsh(P).min() > 0.0
    assert beta > 0.0 and doc["lmi"]["check"]["passed"] is True
    # the design's sliding-dynamics vertices (A0 + A~_j) are the four corners of rho1 e1 - rho2 e2
    design_vertices = [np.array(doc["predictor"]["A0"]) + np.array(M) for M in doc["predictor"]["A_tilde"]]
    for M in vertices:
        assert any(np.allclose(M, D, atol=1e-12) for D in design_vertices)
    tol = 1e-6 * np.linalg.norm(P, 2)
    for A in vertices:
        Acl = A + B @ K
        L = P @ Acl + Acl.T @ P + beta * P
        assert np.linalg.eigvalsh(0.5 * (L + L.T)).max() <= tol
    # and the closed loop really decays at rate beta / 2 on every vertex (V' <= -beta V)
    for A in vertices:
        assert np.linalg.eigvals(A + B @ K).real.max() <= -beta / 2 + 1e-6


def test_corrected_E_f_respects_the_stated_limits(docs, scenario):
    doc = docs["corrected"]
    P, K, _, _ = _corrected_arrays(doc)
    lm = doc["lmi"]
    lim, (u1b, u2b) = lm["ef_limits"], lm["u0_bounds"]
    rb, mpc = doc["reference_bounds"], doc["mpc"]
    # the limits follow from the scenario (corrections 3 and 5)
    assert mpc["rho2_max"] == pytest.approx(0.4 * 9.0, rel=1e-12)
    assert mpc["speed_max"] == pytest.approx(0.4 * 5.0, rel=1e-12)
    assert u1b == pytest.approx(mpc["rho2_max"] - rb["omega_d_max"], rel=1e-12)
    assert u2b == pytest.approx(mpc["speed_max"] - rb["v_d_max"] - mpc["rho2_max"] * lim["e3"], rel=1e-12)
    assert lim["e1"] == pytest.approx(math.pi / 4) and lim["e3"] == 0.25
    assert lim["e23_norm"] == pytest.approx(1.6 - max(rb["x_d_abs_max"], rb["y_d_abs_max"]), abs=1e-9)
    # points on the boundary of E_f = {e'Pe <= 1}: e = L^-T u with P = L L', ||u|| = 1
    L = np.linalg.cholesky(P)
    rng = np.random.default_rng(7)
    u = rng.normal(size=(20000, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    e = np.linalg.solve(L.T, u.T).T
    np.testing.assert_allclose(np.einsum("ij,jk,ik->i", e, P, e), 1.0, rtol=1e-9)
    rel = 1.0 + 1e-6
    assert np.abs(e[:, 0]).max() <= lim["e1"] * rel
    assert np.abs(e[:, 2]).max() <= lim["e3"] * rel
    assert np.hypot(e[:, 1], e[:, 2]).max() <= lim["e23_norm"] * rel
    u0 = e @ K.T
    assert np.abs(u0[:, 0]).max() <= u1b * rel
    assert np.abs(u0[:, 1]).max() <= u2b * rel
    # the exact support values agree (max of |h'e| over E_f is sqrt(h' P^-1 h))
    Pi = np.linalg.inv(P)
    assert math.sqrt(Pi[0, 0]) <= lim["e1"] * rel and math.sqrt(Pi[2, 2]) <= lim["e3"] * rel
    assert math.sqrt(K[0] @ Pi @ K[0]) <= u1b * rel and math.sqrt(K[1] @ Pi @ K[1]) <= u2b * rel
    # ||(e2, e3)|| <= 0.6 with |x_d|, |y_d| <= 1 keeps the robot inside the workspace on all of E_f
    th = rng.uniform(-math.pi, math.pi, e.shape[0])
    dx = np.abs(-np.cos(th) * e[:, 1] + np.sin(th) * e[:, 2])
    dy = np.abs(-np.sin(th) * e[:, 1] - np.cos(th) * e[:, 2])
    assert (1.0 + dx).max() <= scenario.x_set[1] * rel and (1.0 + dy).max() <= scenario.y_set[1] * rel


def test_corrected_gain_structure(docs):
    """K ~ [[-4.21, 0, -11.29], [0, -7.92, 0]] is solver-dependent; only its sign structure is checked."""
    K = np.array(docs["corrected"]["lmi"]["K"])
    assert K.shape == (2, 3)
    assert K[0, 0] < 0 and K[0, 2] < 0 and K[1, 1] < 0


@pytest.mark.parametrize("variant", VARIANTS)
def test_json_polytope_identity(docs, variant):
    poly = docs[variant]["polytope"]
    A0 = np.array(poly["A0"])
    Aj = [np.array(M) for M in poly["A_j"]]
    (lo, hi), c = poly["rho1_range"], poly["rho2_max"]
    assert poly["identity_max_error"] < 1e-12
    rng = np.random.default_rng(99)
    for r1, r2 in zip(rng.uniform(lo, hi, 300), rng.uniform(-c, c, 300)):
        s, r = (r1 - lo) / (hi - lo), (r2 + c) / (2 * c)
        al = [(1 - s) * (1 - r), (1 - s) * r, s * (1 - r), s * r]  # vertex order (lo,-c), (lo,c), (hi,-c), (hi,c)
        A = np.array([[0, 0, 0], [0, 0, r2], [r1, -r2, 0]], float)
        assert np.abs(A0 + sum(a * M for a, M in zip(al, Aj)) - A).max() < 1e-12
    assert [list(v) for v in poly["vertices"]] == [[lo, -c], [lo, c], [hi, -c], [hi, c]]


# ----------------------------------------------------------------------------------------------- JSON, warnings, errors
@pytest.mark.parametrize("variant", VARIANTS)
def test_json_round_trip(designs, variant, tmp_path):
    d = designs[variant]
    text = d.to_json()
    again = Design.from_json(text)
    assert again.to_dict() == json.loads(text)
    assert again.to_json() == text
    path = tmp_path / "design.json"
    d.to_json(path)
    from_file = Design.from_json(path)
    assert from_file.to_json() == text
    assert from_file.scenario_object() == Scenario.from_dict(d.scenario)


def test_law_from_the_round_tripped_design_is_identical(designs, scenario):
    d = designs["corrected"]
    laws = [ControlLaw(d), ControlLaw(Design.from_json(d.to_json()))]
    ref = scenario.reference()
    plants = [UnicyclePlant(scenario.pose0, scenario.d1, scenario.d2) for _ in laws]
    dt = scenario.step_size
    for k in range(300):
        t = k * dt
        r = ref.sample(t)
        rv = (r.x, r.y, r.theta, r.v, r.omega)
        out = [law.step(t, p.pose, rv, dt)[:2] for law, p in zip(laws, plants)]
        assert out[0] == out[1]
        for p, (v, w) in zip(plants, out):
            p.step(t, dt, v, w)


def test_from_dict_rejects_incomplete_or_unknown(docs):
    doc = dict(docs["corrected"])
    del doc["lmi"]
    with pytest.raises(DesignError, match="lmi"):
        Design.from_dict(doc)
    with pytest.raises(DesignError, match="nonsense"):
        Design.from_dict(dict(docs["corrected"], variant="nonsense"))


@pytest.mark.parametrize("variant", ["paper", "paper-published"])
def test_warns_when_lemma1_fails(scenario, variant):
    with pytest.warns(UserWarning) as record:
        d = design(scenario, variant)
    assert d.ismc["lemma1_holds"] is False
    messages = [str(w.message) for w in record]
    assert any("Lemma 1 does not hold" in m and d.ismc["lemma1_reason"] in m for m in messages), messages


def test_corrected_reports_lemma1_without_warning(scenario):
    """The corrected variant does not use the gain (14): Lemma 1's verdict is reported, not warned about."""
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        d = design(scenario, "corrected")
    assert d.ismc["lemma1_holds"] is False and d.ismc["lemma1_reason"]


def test_paper_warns_that_E_f_is_empty(scenario):
    with pytest.warns(UserWarning) as record:
        design(scenario, "paper")
    assert any("E_f of (22) is empty" in str(w.message) for w in record)


def test_unknown_variant(scenario):
    with pytest.raises(DesignError, match="unknown variant 'magic'"):
        design(scenario, "magic")


@pytest.mark.parametrize("which, profile", [
    ("d1", {"kind": "constant", "value": -0.7}),
    ("d2", {"kind": "sinusoid", "offset": -0.3, "amplitude": 0.4, "frequency": 1.0}),
    ("d1", {"kind": "piecewise_random", "low": -0.65, "high": 0.1, "hold": 1.0, "seed": 2}),
])
def test_corrected_refuses_d_below_minus_d_max(scenario, which, profile):
    sc = scenario.replace(perturbations={which: profile})  # valid for the paper: -1 < d_i <= d_max
    with pytest.raises(DesignError, match=r"assumes \|d_i\| <= d_max"):
        design(sc, "corrected")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        assert design(sc, "paper").variant == "paper"


def test_corrected_accepts_d_down_to_minus_d_max(scenario):
    sc = scenario.replace(perturbations={"d1": {"kind": "constant", "value": -0.6}})
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        d = design(sc, "corrected")
    assert d.lmi["check"]["passed"] is True


# ----------------------------------------------------------------------------------------------- verification
@pytest.mark.parametrize("variant", VARIANTS)
def test_check_margins_follow_from_the_values(docs, variant):
    """Every inequality of the check holds exactly when its margin says so, and ``passed`` is their conjunction."""
    check = docs[variant]["lmi"]["check"]
    rows = check["inequalities"]
    assert rows and {r["name"] for r in rows} <= set(check)
    for r in rows:
        assert r["value"] == check[r["name"]]
        sign = {"<=": -1.0, ">=": 1.0, ">": 1.0}[r["relation"]]
        assert r["margin"] == pytest.approx(sign * (r["value"] - r["bound"]))
        assert r["holds"] is (r["margin"] > 0 if r["relation"] == ">" else r["margin"] >= 0)
    assert check["passed"] is all(r["holds"] for r in rows) is True
    assert docs[variant]["verification"] == {"passed": True, "failed": [], "allowed_unverified": False}
    assert docs[variant]["written_by"] == "unicycle-cosim"


def test_a_nan_fails_the_check():
    check = lmi._check(("x", float("nan"), "<=", 1.0), ("y", 1.0, ">", 0.0))
    assert check["passed"] is False and [r["holds"] for r in check["inequalities"]] == [False, True]


@pytest.mark.parametrize("variant, tolerance, failing", [
    # the corrected E_f must keep 1 mm inside its bounds: the LMI optimum touches them
    ("corrected", ("BOUND_TOL", -1e-3), {"input_bound_slack_max", "state_bound_slack_max"}),
    # Omega of (20) must be negative definite with a margin of its own scale: the solution's is far smaller
    ("paper", ("EIG_TOL", -1.0), {"omega_max_eig"}),
])
def test_a_failing_check_refuses_the_design(scenario, monkeypatch, variant, tolerance, failing):
    monkeypatch.setattr(lmi, *tolerance)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        with pytest.raises(VerificationError) as info:
            design(scenario, variant)
    message = str(info.value)
    assert message.startswith(f"[{variant}] the design's a-posteriori check failed: lmi.check.")
    for name in failing:
        assert f"lmi.check.{name} = " in message
    assert "(misses it by " in message and "--allow-unverified" in message
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        d = design(scenario, variant, allow_unverified=True)
    assert any("check failed" in str(w.message) and "used anyway" in str(w.message) for w in caught)
    ver = d.verification
    assert ver["passed"] is False and ver["allowed_unverified"] is True and d.lmi["check"]["passed"] is False
    assert {f["name"] for f in ver["failed"]} == failing
    assert all(f["margin"] < 0 and not f["holds"] for f in ver["failed"])
    assert Design.from_json(d.to_json()).verification == json.loads(json.dumps(ver))

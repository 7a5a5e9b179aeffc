"""Offline design of the controller for one scenario and one variant; the result serialises to JSON.

Variants
--------
``paper``            the paper's equations, every bound computed from the scenario's sets.
``paper-published``  the same law with the numbers printed in Section V (F_max, A_max, gamma, K0-K2, beta,
                     epsilon, z0, vbar_d, wbar_d), to reproduce what the paper reports.
``corrected``        the same architecture with the minimum justified corrections (``CORRECTIONS``); the default.

The design runs once (cvxpy is needed here only); the run-time law in ``law.py`` reads the JSON with numpy.

Verification: the LMI solution is re-checked with numpy (``lmi``); a design whose check fails raises
``VerificationError`` naming each failing inequality and its margin, unless ``allow_unverified``, in which case
it is returned with a warning.  Either way the document records ``verification = {"passed", "failed",
"allowed_unverified"}``.
"""

from __future__ import annotations

import math
import time
import warnings

import numpy as np

from . import lmi
from .design_document import DEFAULT_VARIANT, VARIANTS, Design, DesignError, VerificationError
from .errors import tracking_errors
from .ismc import lemma1
from .polytope import B, Polytope, corrected_polytope, paper_polytope, sinc_minimum
from .scenario import Scenario

#: Numbers printed in Section V of the paper, used only by ``paper-published``.
PUBLISHED = {
    "v_d_max": 0.6918,
    "omega_d_max": 0.3094,
    "F_max": 0.6177,
    "A_max": 8.1458,
    "gamma": 0.5,
    "beta": 5.0911,
    "epsilon": 0.0011,
    "z0_lower": [0.0508, -1.5516, 0.3726],
    "z0_upper": [0.0908, -1.5116, 0.4126],
    "K0": [[-0.05, 0.00, -0.036, -0.05, 0.00, -0.036], [0.00, -0.024, 0.00, 0.00, -0.024, 0.00]],
    "K1": [[-0.211, 0.00, -0.09, -126.479, -0.055, -0.09], [0.00, -0.205, 0.00, -0.059, -116.542, 0.00]],
    "K2": [[126.426, -0.078, 0.089, 0.211, 0, 0.089], [-0.082, 116.441, 0.00, 0.00, 0.204, 0.00]],
}

#: Tuning of the corrected variant (each number is a design choice, documented in docs/reproduction.md).
CORRECTED_TUNING = {
    "e1_limit_mpc": math.pi / 2,      # |e1| kept below pi/2 by the MPC so that rho1 > 0 (correction 2)
    "e1_limit_ef": math.pi / 4,       # |e1| <= pi/4 inside E_f
    "e3_limit_ef": 0.25,              # |e3| <= 0.25 inside E_f (bounds the rho2 e3 term of the v budget)
    "decay": 0.4,                     # V' <= -decay V on every vertex (correction 5)
    "workspace_margin": 0.03,         # the MPC keeps |x|, |y| <= limit - margin (correction 7)
    "boundary_layer_min": 0.002,      # phi = max(0.002, zeta dt) (correction 6)
    "mpc_weight_scale": 1e-4,         # the paper's W0, W1, W2 scaled for conditioning (correction 7)
    # L1 penalties of the soft constraints, by priority: workspace and actuator budget first, then the heading
    # limit, then the terminal set (reached over several MPC instants rather than at any price in one horizon)
    "soft_penalty": {"workspace": 1e4, "speed": 1e4, "heading": 1e3, "terminal": 10.0},
}

CORRECTIONS = [
    "1. A0 is the known part of A(rho) at the centre of the polytope (rows 1-2 zero, A0(3,1) = mid rho1): "
    "the paper's -I diagonal is not part of A(rho), and putting it into A0 puts +1 on the diagonal of every A_j. "
    "With G = B^T, G A0 = 0 and the sliding variable is s = e_12 - e_12(0) - int u0.",
    "2. The heading error is wrapped to (-pi, pi] and kept in |e1| <= pi/2 by the MPC, so rho1 = v_d sc(e1) lies "
    "in [v_d,min sc(pi/2), vbar_d] and the e1 -> e3 coupling has a known sign.",
    "3. On the sliding surface rho2 = (1 + d1) w = w_d - u0_1 is known given u0: bounding |w_d - u0_1| <= "
    "(1 - d_max) w_max and |(1 + d2) v| <= (1 - d_max) v_max keeps |w| <= w_max and |v| <= v_max for every "
    "|d_i| <= d_max (this variant assumes |d_i| <= d_max, the paper only -1 < d_i <= d_max).",
    "4. The interval predictor bounds sum_j alpha_j A~_j e by the maximum over the vertices (valid since "
    "sum alpha_j = 1) instead of the sum, and is re-initialised from the measured e at every MPC instant, rows 1-2 "
    "widened by the sliding error; it is a monitor (its inclusion rate is reported), not the MPC model.",
    "5. The state feedback u0 = K e on the measured e comes from a polytopic LMI with a decay rate on the four "
    "vertices of the sliding dynamics (16), with LMIs that make E_f = {e' P e <= 1} respect the input budget, "
    "|e1| <= pi/4, |e3| <= 0.25 and ||(e2, e3)|| <= the workspace margin around the reference (so x, y stay in "
    "X, Y inside E_f).",
    "6. The ISMC gain bounds the matched terms of (12) with the commands actually applied (previous step): "
    "zeta = gamma + d_max ||(w, v)|| + (1 + d_max) |w| |e3|, with a boundary layer s / max(||s||, phi), "
    "phi = max(0.002, zeta dt); Lemma 1's worst-case gain is far above the input budget.",
    "7. The MPC predicts with the sliding dynamics (rho evaluated along the prediction, the reference propagated by "
    "(3) with v_d, w_d held), constrains the real position x = x_d - c(theta) e2 + s(theta) e3, "
    "y = y_d - s(theta) e2 - c(theta) e3 to X, Y shrunk by a margin, uses soft state constraints with L1 "
    "penalties ordered by priority (workspace and speed budget 1e4, heading 1e3, terminal set E_f 10), and the "
    "paper's weights scaled by 1e-4.",
]


def predictor_matrices(p: Polytope) -> dict:
    """The matrices of the interval predictor (17): Abar = sum A~_j^+, Alow = sum A~_j^-, cal-A0..2, cal-B."""
    At = p.A_tilde
    Abar = sum(np.maximum(M, 0.0) for M in At)
    Alow = sum(np.maximum(-M, 0.0) for M in At)
    Z = np.zeros((3, 3))
    return {
        "Abar": Abar, "Alow": Alow,
        "A0c": np.block([[p.A0, Z], [Z, p.A0]]),
        "A1c": np.block([[Z, -Alow], [Z, Abar]]),
        "A2c": np.block([[-Abar, Z], [Alow, Z]]),
        "Bc": np.vstack([B, B]),
    }


def design(scenario: Scenario, variant: str = DEFAULT_VARIANT, allow_unverified: bool = False) -> Design:
    """Carry out the offline design of ``variant`` for ``scenario`` (Sections III-V; corrections for
    ``corrected``).

    Raises ``DesignError`` (the scenario cannot be designed for) or ``lmi.LMIInfeasibleError`` with the reason, and
    ``VerificationError`` when the a-posteriori LMI check fails, unless ``allow_unverified`` (then a warning).
    """
    if variant not in VARIANTS:
        raise DesignError(f"unknown variant {variant!r}; expected one of {', '.join(VARIANTS)}")
    t0 = time.perf_counter()
    rb = dict(scenario.reference_bounds)
    ref0 = scenario.reference().sample(0.0)
    wrap = variant == "corrected"
    e0 = np.array(tracking_errors(scenario.pose0, (ref0.x, ref0.y, ref0.theta), wrap))
    limits = {"x": list(scenario.x_set), "y": list(scenario.y_set), "v": list(scenario.v_set),
              "omega": list(scenario.omega_set), "v_max": scenario.v_max, "omega_max": scenario.omega_max,
              "d_max": scenario.d_max}
    mpc = {"horizon": scenario.horizon, "prediction_step": scenario.prediction_step,
           "application_time": scenario.application_time, "W0": list(scenario.W0), "W1": list(scenario.W1),
           "W2": list(scenario.W2), "solver": scenario.mpc_solver, "time_budget": scenario.time_budget}
    smin = sinc_minimum()
    if variant == "corrected":
        out = _design_corrected(scenario, rb, e0, smin, limits, mpc)
    else:
        out = _design_paper(scenario, rb, e0, smin, limits, mpc, published=(variant == "paper-published"))
    d = Design(variant=variant, scenario=scenario.to_dict(), reference_bounds=rb, e0=e0.tolist(),
               limits=limits, **out)
    d.design_time_s = time.perf_counter() - t0
    d.verification = verification(d.lmi["check"], allow_unverified)
    if not d.verification["passed"]:
        text = f"[{variant}] the design's a-posteriori check failed: {describe_failures(d.verification)}"
        if not allow_unverified:
            raise VerificationError(f"{text}; the design is refused (--allow-unverified uses it anyway)")
        warnings.warn(f"{text}; used anyway (--allow-unverified)", stacklevel=2)
    if not d.ismc["lemma1_holds"] and variant != "corrected":  # corrected does not use the gain (14)
        warnings.warn(f"[{variant}] Lemma 1 does not hold: {d.ismc['lemma1_reason']}", stacklevel=2)
    if d.lmi.get("E_f_empty"):
        warnings.warn(f"[{variant}] beta = {d.lmi['beta']:.4g} <= 0: the switching set E_f of (22) is empty",
                      stacklevel=2)
    return d


def verification(check: dict, allow_unverified: bool) -> dict:
    """The verification record of a design from its LMI ``check``: passed, the failing inequalities, and whether
    the design is used although it failed."""
    failed = [row for row in check["inequalities"] if not row["holds"]]
    return {"passed": not failed, "failed": failed, "allowed_unverified": bool(failed) and allow_unverified}


def describe_failures(record: dict) -> str:
    """The failing inequalities of a verification record, one clause each: name, value, bound and shortfall."""
    return "; ".join(f"lmi.check.{r['name']} = {r['value']:.4g} must be {r['relation']} {r['bound']:.4g} "
                     f"(misses it by {-r['margin']:.3g})" for r in record["failed"])


def _polytope_record(p: Polytope) -> dict:
    rec = p.to_dict()
    rec["identity_max_error"] = p.identity_error(samples=2000, seed=1)
    return rec


def _design_paper(scenario, rb, e0, smin, limits, mpc, published: bool) -> dict:
    v_d_max = PUBLISHED["v_d_max"] if published else rb["v_d_max"]
    w_d_max = PUBLISHED["omega_d_max"] if published else rb["omega_d_max"]
    rho2_max = (1.0 + scenario.d_max) * scenario.omega_max
    poly = paper_polytope(v_d_max, rho2_max, smin)
    A_max = PUBLISHED["A_max"] if published else poly.A_max
    ism = lemma1(scenario.d_max, scenario.v_max, scenario.omega_max, A_max, scenario.x_set, scenario.y_set,
                 v_d_max, w_d_max, PUBLISHED["gamma"] if published else scenario.gamma,
                 F_max=PUBLISHED["F_max"] if published else None)
    ism.update({"gain": "zeta = gamma + F_max + A_max ||e|| (14)", "boundary_layer": False})
    pm = predictor_matrices(poly)
    if published:
        gains = (PUBLISHED["K0"], PUBLISHED["K1"], PUBLISHED["K2"])
        sol = lmi.lemma2(pm["A0c"], pm["A1c"], pm["A2c"], pm["Bc"], gains=gains)
        sol["beta_from_certificate"] = sol["beta"]
        sol["beta"] = PUBLISHED["beta"]
        sol["E_f_empty"] = False
        sol["K"] = [list(map(list, g)) for g in gains]
        sol["note"] = ("published K0-K2 and beta; P_l are not printed, so they come from a certificate of "
                       "(20)-(21) with the published gains fixed (Y_l = K_l X_l)")
        epsilon = PUBLISHED["epsilon"]
        z0 = {"lower": PUBLISHED["z0_lower"], "upper": PUBLISHED["z0_upper"]}
    else:
        sol = lmi.lemma2(pm["A0c"], pm["A1c"], pm["A2c"], pm["Bc"])
        epsilon = scenario.epsilon
        hw = scenario.interval_half_width
        z0 = {"lower": (e0 - hw).tolist(), "upper": (e0 + hw).tolist()}
    beta = sol["beta"]
    switching = {"epsilon": epsilon, "beta": beta,
                 "threshold": (epsilon / beta) if beta > 0 else None,
                 "set": "E_f = {z : V_z(z) <= epsilon / beta}, V_z = z'P0 z + z'P1 z+ - z'P2 z- (22)",
                 "empty": bool(beta <= 0)}
    return {
        "z0": z0, "polytope": _polytope_record(poly), "ismc": ism,
        "predictor": {"form": "sum over vertices (17)", "Abar": pm["Abar"], "Alow": pm["Alow"],
                      "A0c": pm["A0c"], "A1c": pm["A1c"], "A2c": pm["A2c"], "Bc": pm["Bc"],
                      "reinitialise": False},
        "lmi": sol, "switching": switching,
        "mpc": dict(mpc, kind="problem1", description="Problem 1 on the interval predictor (17)",
                    tau_bar=[ism["tau1_bar"], ism["tau2_bar"]], xy_bar=ism["xy_bar"]),
        "published": PUBLISHED if published else {},
        "corrections": [],
    }


def _design_corrected(scenario, rb, e0, smin, limits, mpc) -> dict:
    tun = CORRECTED_TUNING
    for name, profile in (("d1", scenario.d1), ("d2", scenario.d2)):
        if profile.bounds()[0] < -scenario.d_max - 1e-12:
            raise DesignError(f"the corrected variant assumes |d_i| <= d_max = {scenario.d_max:g} (correction 3); "
                              f"perturbations.{name} reaches {profile.bounds()[0]:g}")
    rho2_max = (1.0 - scenario.d_max) * scenario.omega_max
    speed_max = (1.0 - scenario.d_max) * scenario.v_max
    poly = corrected_polytope(rb["v_d_min"], rb["v_d_max"], tun["e1_limit_mpc"], rho2_max)
    ism = lemma1(scenario.d_max, scenario.v_max, scenario.omega_max, poly.A_max, scenario.x_set, scenario.y_set,
                 rb["v_d_max"], rb["omega_d_max"], scenario.gamma)
    ism.update({"gain": "zeta = gamma + d_max ||(w, v)|| + (1 + d_max) |w| |e3|, previous step's (w, v)",
                "boundary_layer": True, "boundary_layer_min": tun["boundary_layer_min"]})
    u01_max = rho2_max - rb["omega_d_max"]
    u02_max = speed_max - rb["v_d_max"] - rho2_max * tun["e3_limit_ef"]
    if u01_max <= 0 or u02_max <= 0:
        raise DesignError(f"no input budget left for u0 inside E_f (u0_1 <= {u01_max:.4g}, u0_2 <= {u02_max:.4g}): "
                          "the reference is too fast for the actuators and d_max")
    margin_xy = min(min(scenario.x_set[1], -scenario.x_set[0]) - rb["x_d_abs_max"],
                    min(scenario.y_set[1], -scenario.y_set[0]) - rb["y_d_abs_max"])
    if margin_xy <= 0:
        raise DesignError("the reference leaves no room to the workspace boundary")
    vertices = [poly.A0 + M for M in poly.A_tilde]
    sol = lmi.polytopic_feedback(
        vertices, B, tun["decay"],
        input_bounds=[(0, u01_max), (1, u02_max)],
        state_bounds=[([1.0, 0.0, 0.0], tun["e1_limit_ef"]), ([0.0, 0.0, 1.0], tun["e3_limit_ef"])],
        norm_bounds=[(np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]), margin_xy)],
    )
    sol["note"] = ("polytopic LMI on the sliding dynamics (16); beta is the certified decay rate of V = e'Pe, "
                   "E_f = {e'Pe <= 1}")
    sol["u0_bounds"] = [u01_max, u02_max]
    sol["ef_limits"] = {"e1": tun["e1_limit_ef"], "e3": tun["e3_limit_ef"], "e23_norm": margin_xy}
    hw = scenario.interval_half_width
    z0 = {"lower": (e0 - hw).tolist(), "upper": (e0 + hw).tolist()}
    At = poly.A_tilde
    scale = tun["mpc_weight_scale"]
    return {
        "z0": z0, "polytope": _polytope_record(poly), "ismc": ism,
        "predictor": {"form": "max over vertices, re-initialised from the measured e at each MPC instant",
                      "A0": poly.A0, "A_tilde": At, "reinitialise": True},
        "lmi": sol,
        "switching": {"epsilon": 1.0, "beta": sol["beta"], "threshold": 1.0, "empty": False,
                      "set": "E_f = {e : e'P e <= 1} on the measured e"},
        "mpc": dict(mpc, kind="sliding", description="MPC on the sliding dynamics (16), correction 7",
                    weight_scale=scale, rho2_max=rho2_max, speed_max=speed_max,
                    e1_limit=tun["e1_limit_mpc"], workspace_margin=tun["workspace_margin"],
                    soft_penalty=tun["soft_penalty"], tau_bar=[ism["tau1_bar"], ism["tau2_bar"]]),
        "corrections": CORRECTIONS,
        "published": {},
    }


"""Print the table of docs/reproduction.md: the paper's printed numbers beside the ones its equations give.

    python docs/reproduce.py
"""

from __future__ import annotations

import argparse
import json
import warnings
from pathlib import Path

from fmu_src.design import PUBLISHED, design
from fmu_src.polytope import sinc_minimum
from fmu_src.scenario import Scenario


def rows() -> list[tuple[str, str, str]]:
    warnings.simplefilter("ignore")
    sc = Scenario.preset("paper")
    paper, pub, cor = (design(sc, v) for v in ("paper", "paper-published", "corrected"))
    rb, ism, pism = paper.reference_bounds, paper.ismc, pub.ismc
    z0c = [0.5 * (a + b) for a, b in zip(PUBLISHED["z0_lower"], PUBLISHED["z0_upper"])]
    smin = sinc_minimum()
    return [
        ("vbar_d (max v_d)", f"{PUBLISHED['v_d_max']}", f"{rb['v_d_max']:.4f} (v_d min {rb['v_d_min']:.4f})"),
        ("wbar_d (max abs w_d)", f"{PUBLISHED['omega_d_max']}", f"{rb['omega_d_max']:.4f} (at t = {rb['t_omega_d_max']:.2f} s)"),
        ("e(0)", "centre of z0: (" + ", ".join(f"{v:.4f}" for v in z0c) + ")",
         "(" + ", ".join(f"{v:.4f}" for v in paper.e0) + ") with theta_d(0) = pi/2"),
        ("F_max = d_max sqrt(v_max^2 + w_max^2)", f"{PUBLISHED['F_max']}", f"{ism['F_max']:.4f}"),
        ("A_max = sum_j ||A_j||", f"{PUBLISHED['A_max']}",
         f"{ism['A_max']:.2f} (rho2 in +-(1+d_max) w_max = +-{paper.polytope['rho2_max']:.1f})"),
        ("A0(3,1) / vbar_d", "0.3914", f"{(1 + smin) / 2:.4f} = (1 + min sc)/2, min sc = {smin:.4f}"),
        ("gamma + F_max + A_max e_max (Lemma 1 needs u1_max above it)",
         f"{pism['zeta_required_at_e_max']:.1f} with the printed numbers",
         f"{ism['zeta_required_at_e_max']:.1f}; input budget tau_max = {ism['tau_max']:.2f}"),
        ("Lemma 1 holds", "claimed", f"{ism['lemma1_holds']} ({ism['lemma1_reason']})"),
        ("beta of (22)", f"{PUBLISHED['beta']}",
         f"{paper.lmi['beta']:.4g} from our LMI solution; {pub.lmi['beta_from_certificate']:.4g} certifying the "
         "printed gains: E_f empty"),
        ("predictor Abar(3,3) (sum over vertices)", "-", f"{paper.predictor['Abar'][2][2]:.0f}: upper e3 bound grows "
         f"like e^({paper.predictor['Abar'][2][2] - 1:.0f} t)"),
        ("corrected: K, beta", "-", f"K = {[[round(v, 2) + 0.0 for v in r] for r in cor.lmi['K']]}, decay beta = "
         f"{cor.lmi['beta']:g}, LMI {cor.lmi['solver']} {1e3 * cor.lmi['solve_time_s']:.0f} ms"),
    ]


VARIANT_ORDER = ("corrected", "paper", "paper-published")


def _never(x, fmt):
    return "never" if x is None else fmt.format(x)


def _abs_max(s, k):
    return max(abs(s["constraints"][k]["min"]), abs(s["constraints"][k]["max"]))


RUN_ROWS = [
    ("constraints satisfied", lambda s: str(s["constraints"]["satisfied"])),
    ("max abs x, y [m] (limit 1.6)", lambda s: f"{_abs_max(s, 'x'):.3f}, {_abs_max(s, 'y'):.3f}"),
    ("max abs v [m/s], w [rad/s] (limits 5, 9)",
     lambda s: f"{s['actuation']['max_abs_v']:.2f}, {s['actuation']['max_abs_omega']:.2f}"),
    ("saturated v, w [% of steps]", lambda s: f"{100 * s['actuation']['saturated_fraction_v']:.1f}, "
                                              f"{100 * s['actuation']['saturated_fraction_omega']:.1f}"),
    ("error norm < 0.05 from [s]", lambda s: _never(s["tracking"]["settling_time_0.05"], "{:.3f}")),
    ("error norm < 0.01 from [s]", lambda s: _never(s["tracking"]["settling_time_0.01"], "{:.3f}")),
    ("final error norm (e1 unwrapped in the paper variants)", lambda s: f"{s['tracking']['final_error_norm']:.3g}"),
    ("final position error sqrt(e2^2 + e3^2) [m]", lambda s: f"{s['tracking']['final_position_error']:.3g}"),
    ("RMS step change v, w over the last 10 s", lambda s: f"{s['actuation']['rms_step_change_v_last_10s']:.2g}, "
                                                          f"{s['actuation']['rms_step_change_omega_last_10s']:.2g}"),
    ("predictor inclusion [% of steps]", lambda s: f"{100 * s['predictor']['inclusion_rate']:.2f}"),
    ("MPC calls / failures", lambda s: f"{s['mpc']['calls']} / {s['mpc']['failures']}"),
    ("MPC solve median / p95 / max [ms] (all calls, failed ones included)",
     lambda s: "none solved" if s["mpc"]["solve_time_median_s"] is None else
     f"{1e3 * s['mpc']['solve_time_median_s']:.2f} / {1e3 * s['mpc']['solve_time_p95_s']:.2f} / "
     f"{1e3 * s['mpc']['solve_time_max_s']:.2f}"),
    ("MPC last in charge at [s]", lambda s: _never(s["mpc"]["last_mpc_time"], "{:.3f}")),
    ("wall time [s]", lambda s: f"{s['wall_time_s']:.2f}"),
]


def run_table(folder: Path) -> list[str]:
    summaries = {v: json.loads((folder / f"paper-{v}" / "summary.json").read_text()) for v in VARIANT_ORDER}
    lines = ["| figure | " + " | ".join(f"`{v}`" for v in VARIANT_ORDER) + " |", "|---|---|---|---|"]
    lines += [f"| {name} | " + " | ".join(fn(summaries[v]) for v in VARIANT_ORDER) + " |" for name, fn in RUN_ROWS]
    return lines


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=Path, help="folder holding paper-<variant>/summary.json of the three runs")
    args = ap.parse_args()
    if args.runs:
        print("\n".join(run_table(args.runs)))
        return
    print("| quantity | paper | from its equations (this code) |")
    print("|---|---|---|")
    for name, printed, ours in rows():
        print(f"| {name} | {printed} | {ours} |")


if __name__ == "__main__":
    main()

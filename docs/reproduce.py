"""Print the table of docs/reproduction.md: the paper's printed numbers beside the ones its equations give.

    python docs/reproduce.py
"""

from __future__ import annotations

import warnings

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


def main() -> None:
    print("| quantity | paper | from its equations (this code) |")
    print("|---|---|---|")
    for name, printed, ours in rows():
        print(f"| {name} | {printed} | {ours} |")


if __name__ == "__main__":
    main()

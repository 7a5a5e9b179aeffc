"""The summary of a closed-loop run: tracking verdict, constraints, tracking, actuation, predictor and MPC figures.

Everything is computed from the signals alone, so an in-process run and a co-simulation are summarised alike.
Times on the step grid (stop time, settling and first-violation times, MPC times) are rounded to the step's
decimals; measurements (errors, commands, solve and wall times) keep full precision in ``summary.json`` and are
rounded only in ``text_summary``.
"""

from __future__ import annotations

import numpy as np

#: the error-norm thresholds of the settling times; the run tracked when ||e|| settled below the first
SETTLING_THRESHOLDS = (0.05, 0.01)


def settling_time(t: np.ndarray, err: np.ndarray, threshold: float):
    """Earliest time after which ``err`` stays below ``threshold`` to the end; None if it never does."""
    above = np.nonzero(err >= threshold)[0]
    if above.size == 0:
        return float(t[0])
    if above[-1] == t.size - 1:
        return None
    return float(t[above[-1] + 1])


def grid_decimals(step: float) -> int:
    """The number of decimals that writes ``step`` exactly (3 for 1 ms, 4 for 2.5 ms; at most 12)."""
    return next((d for d in range(13) if abs(round(step, d) - step) <= 1e-9 * step), 12)


def _round(x: float | None, decimals: int) -> float | None:
    return None if x is None else round(x, decimals)


def _rms_step(x: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.diff(x) ** 2))) if x.size > 1 else 0.0


def constraint_report(t: np.ndarray, values: np.ndarray, lower: float, upper: float, decimals: int = 12) -> dict:
    """min, max, bounds, number of samples outside, first violation time (to ``decimals``) and the largest excess."""
    excess = np.maximum(values - upper, lower - values)
    bad = np.nonzero(excess > 0.0)[0]
    return {
        "min": float(values.min()), "max": float(values.max()), "lower": lower, "upper": upper,
        "violations": int(bad.size), "first_violation_time": round(float(t[bad[0]]), decimals) if bad.size else None,
        "max_violation": float(excess.max()) if bad.size else 0.0,
    }


def mpc_solve_times(signals: np.ndarray) -> np.ndarray:
    """The measured MPC solve times of a run: ``mpc_solve_time`` at the rows where ``mpc_calls`` grows (a solve at
    that step), where positive (a solve refused before it started measures nothing)."""
    new_solve = np.nonzero(np.diff(signals["mpc_calls"], prepend=0) > 0)[0]
    solves = signals["mpc_solve_time"][new_solve]
    return solves[solves > 0.0]


def tracking_verdict(tracking: dict, stop_time: float) -> tuple[bool, str]:
    """Whether the run tracked the reference, and one sentence saying so.

    The run tracked when the error norm ||e|| of eq. (2) settled below ``SETTLING_THRESHOLDS[0]`` (stayed below it
    to the stop time); the sentence names the tightest threshold it settled below, and from when. This is a
    verdict on the simulated horizon only.
    """
    loose, tight = SETTLING_THRESHOLDS
    t_loose, t_tight = tracking[f"settling_time_{loose:g}"], tracking[f"settling_time_{tight:g}"]
    if t_tight is not None:
        return True, f"tracked: error norm < {tight:g} from t = {t_tight:.12g} s (< {loose:g} from {t_loose:.12g} s)"
    if t_loose is not None:
        return True, f"tracked: error norm < {loose:g} from t = {t_loose:.12g} s (did not settle below {tight:g})"
    return False, (f"did not track: error norm did not settle below {loose:g} in the {stop_time:.12g} s run "
                   f"(final error norm {tracking['final_error_norm']:.3g}, "
                   f"position error {tracking['final_position_error']:.3g} m)")


def summarise(signals: np.ndarray, scenario, variant: str, engine: str, wall_time_s: float, step_size: float,
              master: str | None = None, last_window: float = 10.0, fmu_kind: str | None = None) -> dict:
    """The ``summary.json`` document (schema in the README).

    ``fmu_kind`` is the kind of FMUs a co-simulation ran (``"python"`` or ``"native"``); like ``master`` it is
    recorded for co-simulations only (an in-process run has neither).

    ``last_window`` is the length of the final window of the ``*_last_10s`` figures; a shorter run uses its whole
    length, recorded as ``last_window_s``.
    """
    t = signals["time"]
    dec = grid_decimals(step_size)
    cons = {
        "x": constraint_report(t, signals["x"], *scenario.x_set, decimals=dec),
        "y": constraint_report(t, signals["y"], *scenario.y_set, decimals=dec),
        "v": constraint_report(t, signals["v"], *scenario.v_set, decimals=dec),
        "omega": constraint_report(t, signals["omega"], *scenario.omega_set, decimals=dec),
    }
    cons["satisfied"] = all(cons[k]["violations"] == 0 for k in ("x", "y", "v", "omega"))
    err = np.sqrt(signals["e1"] ** 2 + signals["e2"] ** 2 + signals["e3"] ** 2)
    pos = np.hypot(signals["e2"], signals["e3"])
    stop_time = round(float(t[-1]), dec)
    window = round(min(last_window, stop_time - float(t[0])), dec)
    last = t >= t[-1] - window - 0.5 * step_size
    finite = bool(all(np.all(np.isfinite(signals[n])) for n in signals.dtype.names))
    calls = signals["mpc_calls"]
    solves = mpc_solve_times(signals)
    mode_mpc = np.nonzero(signals["mode"] == 1)[0]
    held = np.count_nonzero(signals["mode"][:-1] == 1)  # row k's command is held over [t_k, t_k+1)
    tracking = {
        "final_error_norm": float(err[-1]),
        "final_position_error": float(pos[-1]),
        **{f"settling_time_{thr:g}": _round(settling_time(t, err, thr), dec) for thr in SETTLING_THRESHOLDS},
        "max_error_norm_last_10s": float(err[last].max()),
        "max_error_norm": float(err.max()),
    }
    tracked, verdict = tracking_verdict(tracking, stop_time)
    summary = {
        "scenario": scenario.name,
        "variant": variant,
        "engine": engine,
        "step_size": float(step_size),
        "stop_time": stop_time,
        "samples": int(t.size),
        "last_window_s": window,
        "finite": finite,
        "constraints": cons,
        "tracking": {"tracked": tracked, "verdict": verdict, **tracking},
        "actuation": {
            "saturated_fraction_v": float(np.mean(signals["saturated_v"])),
            "saturated_fraction_omega": float(np.mean(signals["saturated_omega"])),
            "rms_step_change_v": _rms_step(signals["v"]),
            "rms_step_change_omega": _rms_step(signals["omega"]),
            "rms_step_change_v_last_10s": _rms_step(signals["v"][last]),
            "rms_step_change_omega_last_10s": _rms_step(signals["omega"][last]),
            "max_abs_v": float(np.abs(signals["v"]).max()),
            "max_abs_omega": float(np.abs(signals["omega"]).max()),
        },
        "predictor": {"inclusion_rate": float(np.mean(signals["included"]))},
        "mpc": {
            "solver": scenario.mpc_solver,
            "calls": int(calls[-1]),
            "failures": int(signals["mpc_failures"][-1]),
            "solve_time_median_s": float(np.median(solves)) if solves.size else None,
            "solve_time_p95_s": float(np.percentile(solves, 95)) if solves.size else None,
            "solve_time_max_s": float(solves.max()) if solves.size else None,
            "time_in_mpc_mode_s": round(held * float(step_size), dec),
            "last_mpc_time": round(float(t[mode_mpc[-1]]), dec) if mode_mpc.size else None,
        },
        "wall_time_s": float(wall_time_s),
    }
    if master is not None:
        summary["master"] = master
    if fmu_kind is not None:
        summary["fmu_kind"] = fmu_kind
    return summary


def run_label(summary: dict) -> str:
    """The run named once each by scenario, variant and engine (with the master of a co-simulation)."""
    master = f" ({summary['master']})" if "master" in summary else ""
    kind = f", {summary['fmu_kind']} FMUs" if summary.get("fmu_kind") else ""
    return (f"scenario {summary['scenario']}, variant {summary['variant']}, engine {summary['engine']}{master}"
            f"{kind}")


def text_summary(summary: dict) -> str:
    """A one-screen human summary of ``summary``: the tracking verdict first, then the figures to 3 significant
    digits (ranges of positions and commands to the mm and mm/s, percentages to 0.01 %, times on the step grid
    as rounded in ``summary``)."""
    c, tr, ac, mp = summary["constraints"], summary["tracking"], summary["actuation"], summary["mpc"]
    win = f"last {summary['last_window_s']:.12g} s" + (" (the whole run)" if summary["last_window_s"]
                                                     >= summary["stop_time"] else "")
    units = {"x": "m", "y": "m", "v": "m/s", "omega": "rad/s"}

    settled = []
    for thr in SETTLING_THRESHOLDS:  # loosest first: a tighter one cannot settle when a looser one did not
        at = tr[f"settling_time_{thr:g}"]
        settled.append(f"not settled below {thr:g}" if at is None else f"below {thr:g} from {at:.12g} s")
        if at is None:
            break

    def constraint(k):
        r = c[k]
        broken = (f", {r['violations']} violations from t = {r['first_violation_time']:.12g} s"
                  if r["violations"] else "")
        return f"{k} in [{r['min']:.3f}, {r['max']:.3f}] {units[k]} (limits {r['lower']:g}..{r['upper']:g}{broken})"

    verdict = tr["verdict"] if tr["tracked"] else tr["verdict"].replace("did not track", "DID NOT TRACK", 1)
    solve = (f"; solve median {mp['solve_time_median_s'] * 1e3:.3g} ms, p95 {mp['solve_time_p95_s'] * 1e3:.3g} ms, "
             f"max {mp['solve_time_max_s'] * 1e3:.3g} ms" if mp["solve_time_median_s"] is not None else "")
    lines = [
        verdict,
        f"{run_label(summary)}: {summary['stop_time']:.12g} s at {summary['step_size'] * 1e3:g} ms steps",
        f"constraints {'satisfied' if c['satisfied'] else 'VIOLATED'}: "
        + ", ".join(constraint(k) for k in ("x", "y", "v", "omega")),
        f"tracking: final error norm {tr['final_error_norm']:.3g}, position error {tr['final_position_error']:.3g} m; "
        + ", ".join(settled) + "; "
        f"max error norm over the {win} {tr['max_error_norm_last_10s']:.3g}",
        f"actuation: saturated v {ac['saturated_fraction_v'] * 100:.2f} %, omega "
        f"{ac['saturated_fraction_omega'] * 100:.2f} % of the steps; RMS step change over the {win} "
        f"v {ac['rms_step_change_v_last_10s']:.3g} m/s, omega {ac['rms_step_change_omega_last_10s']:.3g} rad/s",
        f"MPC ({mp['solver']}): {mp['calls']} calls, {mp['failures']} failed"
        + (f", in charge {mp['time_in_mpc_mode_s']:.12g} s, last at t = {mp['last_mpc_time']:.12g} s"
           if mp["last_mpc_time"] is not None else ", never in charge")
        + solve,
        f"predictor inclusion {summary['predictor']['inclusion_rate'] * 100:.2f} % of the steps; "
        f"wall time {summary['wall_time_s']:.3g} s",
    ]
    return "\n".join(lines)


def design_text(design) -> str:
    """What ``unicycle-cosim design`` prints: the design's bounds, Lemma 1's verdict and why it is what it is
    for this variant, and the LMI.

    ``corrected`` does not use the gain (14) of Lemma 1 (correction 6 bounds the matched terms of (12) with the
    commands actually applied), so Lemma 1 failing there is expected; the paper variants use (14).
    """
    rb, ism, lm = design.reference_bounds, design.ismc, design.lmi
    lemma = "Lemma 1 holds" if ism["lemma1_holds"] else f"Lemma 1 fails ({ism['lemma1_reason']})"
    if design.variant == "corrected":
        lemma += (", as expected:" if not ism["lemma1_holds"] else ";") + (
            " this variant does not use its gain (14) but that of correction 6, from the commands actually applied")
    else:
        lemma += " for the gain (14) this variant uses" if ism["lemma1_holds"] else (
            ": the gain (14) this variant uses comes without its guarantee")
    beta = f"beta {lm['beta']:.4g}" + (" (E_f of (22) empty)" if design.switching.get("empty") else "")
    return (f"variant {design.variant}: vbar_d {rb['v_d_max']:.4f}, wbar_d {rb['omega_d_max']:.4f}, "
            f"F_max {ism['F_max']:.4g}, A_max {ism['A_max']:.4g}; LMI {lm['solver']} {lm['status']}, check "
            f"{'passed' if lm['check']['passed'] else 'FAILED'}, {beta}\n{lemma}")

"""The summary of a closed-loop run: constraints, tracking, actuation, predictor and MPC figures.

Everything is computed from the signals alone, so an in-process run and a co-simulation are summarised alike.
"""

from __future__ import annotations


import numpy as np


def settling_time(t: np.ndarray, err: np.ndarray, threshold: float):
    """Earliest time after which ``err`` stays below ``threshold`` to the end; None if it never does."""
    above = np.nonzero(err >= threshold)[0]
    if above.size == 0:
        return float(t[0])
    if above[-1] == t.size - 1:
        return None
    return float(t[above[-1] + 1])


def _rms_step(x: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.diff(x) ** 2))) if x.size > 1 else 0.0


def constraint_report(t: np.ndarray, values: np.ndarray, lower: float, upper: float) -> dict:
    """min, max, bounds, number of samples outside, first violation time and the largest excess."""
    excess = np.maximum(values - upper, lower - values)
    bad = np.nonzero(excess > 0.0)[0]
    return {
        "min": float(values.min()), "max": float(values.max()), "lower": lower, "upper": upper,
        "violations": int(bad.size), "first_violation_time": float(t[bad[0]]) if bad.size else None,
        "max_violation": float(excess.max()) if bad.size else 0.0,
    }


def summarise(signals: np.ndarray, scenario, variant: str, engine: str, wall_time_s: float, step_size: float,
              master: str | None = None, last_window: float = 10.0) -> dict:
    """The ``summary.json`` document (schema in the README)."""
    t = signals["time"]
    cons = {
        "x": constraint_report(t, signals["x"], *scenario.x_set),
        "y": constraint_report(t, signals["y"], *scenario.y_set),
        "v": constraint_report(t, signals["v"], *scenario.v_set),
        "omega": constraint_report(t, signals["omega"], *scenario.omega_set),
    }
    cons["satisfied"] = all(cons[k]["violations"] == 0 for k in ("x", "y", "v", "omega"))
    err = np.sqrt(signals["e1"] ** 2 + signals["e2"] ** 2 + signals["e3"] ** 2)
    pos = np.hypot(signals["e2"], signals["e3"])
    last = t >= t[-1] - last_window
    finite = bool(all(np.all(np.isfinite(signals[n])) for n in signals.dtype.names))
    calls = signals["mpc_calls"]
    new_solve = np.nonzero(np.diff(calls, prepend=0) > 0)[0]
    solves = signals["mpc_solve_time"][new_solve]
    solves = solves[solves > 0.0]
    mode_mpc = np.nonzero(signals["mode"] == 1)[0]
    summary = {
        "scenario": scenario.name,
        "variant": variant,
        "engine": engine,
        "step_size": float(step_size),
        "stop_time": float(t[-1]),
        "samples": int(t.size),
        "finite": finite,
        "constraints": cons,
        "tracking": {
            "final_error_norm": float(err[-1]),
            "final_position_error": float(pos[-1]),
            "settling_time_0.05": settling_time(t, err, 0.05),
            "settling_time_0.01": settling_time(t, err, 0.01),
            "max_error_norm_last_10s": float(err[last].max()),
            "max_error_norm": float(err.max()),
        },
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
            "calls": int(calls[-1]),
            "failures": int(signals["mpc_failures"][-1]),
            "solve_time_median_s": float(np.median(solves)) if solves.size else None,
            "solve_time_p95_s": float(np.percentile(solves, 95)) if solves.size else None,
            "solve_time_max_s": float(solves.max()) if solves.size else None,
            "time_in_mpc_mode_s": float(mode_mpc.size * step_size),
            "last_mpc_time": float(t[mode_mpc[-1]]) if mode_mpc.size else None,
        },
        "wall_time_s": float(wall_time_s),
    }
    if master is not None:
        summary["master"] = master
    return summary


def text_summary(summary: dict) -> str:
    """A one-screen human summary of ``summary``."""
    c, tr, ac, mp = summary["constraints"], summary["tracking"], summary["actuation"], summary["mpc"]

    def fmt(v, unit="s"):
        return "never" if v is None else f"{v:.3f} {unit}"

    lines = [
        f"scenario {summary['scenario']}  variant {summary['variant']}  engine {summary['engine']}"
        + (f" ({summary['master']})" if "master" in summary else "")
        + f"  {summary['stop_time']:g} s at {summary['step_size'] * 1e3:g} ms",
        f"constraints {'satisfied' if c['satisfied'] else 'VIOLATED'}: "
        + ", ".join(f"{k} in [{c[k]['min']:.3f}, {c[k]['max']:.3f}] (limits {c[k]['lower']:g}..{c[k]['upper']:g}"
                    f"{', %d violations from t = %.3f s' % (c[k]['violations'], c[k]['first_violation_time']) if c[k]['violations'] else ''})"
                    for k in ("x", "y", "v", "omega")),
        f"tracking: final |e| = {tr['final_error_norm']:.3e}, |e| < 0.05 from {fmt(tr['settling_time_0.05'])}, "
        f"< 0.01 from {fmt(tr['settling_time_0.01'])}, max |e| over the last 10 s {tr['max_error_norm_last_10s']:.3e}",
        f"actuation: saturated v {ac['saturated_fraction_v'] * 100:.2f} %, omega {ac['saturated_fraction_omega'] * 100:.2f} %; "
        f"RMS step change last 10 s v {ac['rms_step_change_v_last_10s']:.2e}, omega {ac['rms_step_change_omega_last_10s']:.2e}",
        f"MPC: {mp['calls']} calls, {mp['failures']} failures"
        + (f", solve median {mp['solve_time_median_s'] * 1e3:.2f} ms, p95 {mp['solve_time_p95_s'] * 1e3:.2f} ms, "
           f"max {mp['solve_time_max_s'] * 1e3:.2f} ms" if mp["solve_time_median_s"] is not None else "")
        + (f", last used at {mp['last_mpc_time']:.3f} s" if mp["last_mpc_time"] is not None else ""),
        f"predictor inclusion {summary['predictor']['inclusion_rate'] * 100:.2f} %;  wall time {summary['wall_time_s']:.2f} s",
    ]
    return "\n".join(lines)



"""orchestrator.summary on synthetic signals: the tracking verdict, the real length of the final window, times
rounded to the step grid, measurements at full precision, the text summary, and what ``design`` prints."""
from __future__ import annotations

import dataclasses
import json
import re
import warnings

import numpy as np
import pytest

from fmu_src.design import design
from fmu_src.scenario import Scenario
from orchestrator.results import dtype
from orchestrator.summary import design_text, grid_decimals, run_label, summarise, text_summary

STEP = 1e-3


@pytest.fixture(scope="module")
def paper() -> Scenario:
    return Scenario.preset("paper")


def signals(stop: float, err, mode=None, step: float = STEP) -> np.ndarray:
    """A run of ``stop`` s at ``step`` with time k*step (float noise included, as the engines make it), the error
    norm ``err(t)`` carried by e1, commands inside their limits and ``mode`` (1 = MPC) per sample."""
    n = int(round(stop / step))
    s = np.zeros(n + 1, dtype=dtype())
    s["time"] = np.arange(n + 1) * step
    s["e1"] = err(s["time"])
    s["v"] = 0.1 * np.sin(s["time"])
    s["omega"] = 0.2 * np.cos(s["time"])
    if mode is not None:
        s["mode"] = mode(s["time"])
    s["included"] = 1
    return s


def decaying(t):
    """||e|| = exp(-t): below 0.05 from ln 20 = 2.996 s, below 0.01 from ln 100 = 4.605 s."""
    return np.exp(-t)


def test_grid_decimals():
    assert [grid_decimals(h) for h in (1.0, 0.05, 1e-3, 2.5e-3, 1e-4)] == [0, 2, 3, 4, 4]


def test_times_on_the_step_grid_are_rounded_to_it(paper):
    # 7.007 = 7007 * 0.001 is 7.007000000000001 in floating point: the raw settling time carries the noise
    assert 7007 * STEP != 7.007
    s = signals(10.0, lambda t: np.where(t < 7007 * STEP - STEP / 2, 1.0, 1e-3),
                mode=lambda t: (t < 3.5995).astype(int))
    s["x"][8018:] = 2.0  # leaves the workspace at t = 8.018
    summ = summarise(s, paper, "corrected", "in-process", 1.0, STEP)
    assert summ["tracking"]["settling_time_0.01"] == 7.007
    assert summ["tracking"]["settling_time_0.05"] == 7.007
    assert summ["constraints"]["x"]["first_violation_time"] == 8.018
    assert summ["mpc"]["last_mpc_time"] == 3.599
    assert summ["mpc"]["time_in_mpc_mode_s"] == 3.6
    assert summ["stop_time"] == 10.0
    text = json.dumps(summ)
    assert "7.007000000000001" not in text and "8.018000000000001" not in text


def test_measurements_keep_full_precision(paper):
    s = signals(12.0, decaying)
    wall = 1.234567890123
    summ = summarise(s, paper, "corrected", "in-process", wall, STEP)
    assert summ["wall_time_s"] == wall
    assert summ["tracking"]["final_error_norm"] == float(np.exp(-s["time"][-1]))
    assert summ["constraints"]["v"]["max"] == float(s["v"].max())


def test_time_in_mpc_mode_counts_the_commands_held_within_the_run(paper):
    """Row k's command is held over [t_k, t_k+1): a 2 s run in MPC mode throughout spent 2 s in it, not 2.001."""
    summ = summarise(signals(2.0, decaying, mode=lambda t: np.ones(t.size, int)), paper, "corrected",
                     "in-process", 0.1, STEP)
    assert summ["mpc"]["time_in_mpc_mode_s"] == 2.0
    assert summ["mpc"]["last_mpc_time"] == 2.0


def test_a_run_that_settles_tracked(paper):
    summ = summarise(signals(40.0, decaying), paper, "corrected", "in-process", 1.0, STEP)
    tr = summ["tracking"]
    assert tr["tracked"] is True
    assert tr["settling_time_0.05"] == 2.996 and tr["settling_time_0.01"] == 4.606
    assert tr["verdict"] == "tracked: error norm < 0.01 from t = 4.606 s (< 0.05 from 2.996 s)"
    assert text_summary(summ).splitlines()[0] == tr["verdict"]


def test_a_run_below_the_looser_threshold_only_tracked(paper):
    summ = summarise(signals(20.0, lambda t: 0.02 + np.exp(-t)), paper, "corrected", "in-process", 1.0, STEP)
    tr = summ["tracking"]
    assert tr["tracked"] is True and tr["settling_time_0.01"] is None
    assert tr["verdict"] == f"tracked: error norm < 0.05 from t = {tr['settling_time_0.05']:g} s " \
                            "(did not settle below 0.01)"


def test_a_diverging_run_within_its_limits_did_not_track(paper):
    """The paper-published case: every constraint held, yet the error norm grew to 503."""
    summ = summarise(signals(40.0, lambda t: 1.0 + 12.55 * t), paper, "paper-published", "in-process", 1.0, STEP)
    assert summ["constraints"]["satisfied"]
    tr = summ["tracking"]
    assert tr["tracked"] is False
    assert tr["verdict"].startswith("did not track: error norm did not settle below 0.05 in the 40 s run")
    assert "final error norm 503," in tr["verdict"]
    first = text_summary(summ).splitlines()[0]
    assert first.startswith("DID NOT TRACK: ") and "final error norm 503," in first


def test_an_error_norm_that_rises_again_at_the_end_did_not_track(paper):
    s = signals(10.0, lambda t: np.where(t < 9.9995, 1e-3, 1.0))
    tr = summarise(s, paper, "corrected", "in-process", 1.0, STEP)["tracking"]
    assert tr["tracked"] is False and tr["settling_time_0.05"] is None


@pytest.mark.parametrize("stop, window", [(40.0, 10.0), (10.0, 10.0), (2.0, 2.0)])
def test_the_final_window_is_named_by_its_real_length(paper, stop, window):
    s = signals(stop, lambda t: 1.0 + t)  # the window's maximum is the final value, its minimum at its start
    summ = summarise(s, paper, "corrected", "in-process", 1.0, STEP)
    assert summ["last_window_s"] == window
    assert summ["tracking"]["max_error_norm_last_10s"] == float(s["e1"][-1])
    start = s["time"][-1] - window
    inside = np.abs(s["time"] - start) < STEP / 2
    assert np.count_nonzero(inside) == 1  # the window [stop - window, stop] holds its first sample
    v = s["v"][s["time"] > start - STEP / 2]
    assert summ["actuation"]["rms_step_change_v_last_10s"] == float(np.sqrt(np.mean(np.diff(v) ** 2)))
    text = text_summary(summ)
    assert f"last {window:g} s" in text
    assert ("last 10 s" in text) == (window == 10.0)
    assert ("(the whole run)" in text) == (window == stop)


def test_the_documented_keys_stay(paper):
    summ = summarise(signals(12.0, decaying), paper, "corrected", "fmpy", 1.0, STEP, master="jacobi")
    assert {"scenario", "variant", "engine", "master", "step_size", "stop_time", "samples", "last_window_s",
            "finite", "constraints", "tracking", "actuation", "predictor", "mpc", "wall_time_s"} == set(summ)
    assert {"tracked", "verdict", "final_error_norm", "final_position_error", "settling_time_0.05",
            "settling_time_0.01", "max_error_norm_last_10s", "max_error_norm"} == set(summ["tracking"])
    assert {"rms_step_change_v_last_10s", "rms_step_change_omega_last_10s"} <= set(summ["actuation"])


def test_text_summary_rounds_every_figure(paper):
    s = signals(40.0, decaying, mode=lambda t: (t < 3.5995).astype(int))
    s["mpc_calls"] = np.minimum(np.arange(s.size) // 50 + 1, 72)
    s["mpc_solve_time"] = 1.0 / 3.0 * 1e-3
    summ = summarise(s, paper, "corrected", "in-process", 2.377043247000074, STEP)
    text = text_summary(summ)
    for number in re.findall(r"\d[\d.]*", re.sub(r"[\d.]+ %", "", text)):  # percentages are to 0.01 %
        digits = number.replace(".", "").lstrip("0")
        assert len(digits) <= 4, (number, text)  # 3 significant digits, times to the ms step
    assert "wall time 2.38 s" in text and "solve median 0.333 ms" in text
    assert "in charge 3.6 s, last at t = 3.599 s" in text
    assert text.splitlines()[1] == "scenario paper, variant corrected, engine in-process: 40 s at 1 ms steps"


def test_run_label_names_each_part_once():
    label = run_label({"scenario": "paper", "variant": "paper", "engine": "fmpy", "master": "gauss-seidel"})
    assert label == "scenario paper, variant paper, engine fmpy (gauss-seidel)"


# ----------------------------------------------------------------------------------------------- design_text
@pytest.fixture(scope="module")
def designs(paper):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return {v: design(paper, v) for v in ("corrected", "paper")}


def test_design_text_says_why_lemma_1_failing_is_expected_for_corrected(designs):
    d = designs["corrected"]
    assert not d.ismc["lemma1_holds"]
    first, second = design_text(d).splitlines()
    assert first.startswith("variant corrected: vbar_d 0.4696, wbar_d 1.2246,")
    assert "check passed, beta 0.4" in first
    assert second.startswith(f"Lemma 1 fails ({d.ismc['lemma1_reason']}), as expected: ")
    assert "does not use its gain (14)" in second and "correction 6" in second


def test_design_text_of_a_paper_variant_says_its_gain_lacks_the_guarantee(designs):
    d = designs["paper"]
    first, second = design_text(d).splitlines()
    assert first.endswith("beta -163.4 (E_f of (22) empty)")
    assert second == f"Lemma 1 fails ({d.ismc['lemma1_reason']}): the gain (14) this variant uses comes " \
                     "without its guarantee"
    assert "expected" not in second


@pytest.mark.parametrize("variant, tail", [
    ("corrected", "Lemma 1 holds; this variant does not use its gain (14)"),
    ("paper", "Lemma 1 holds for the gain (14) this variant uses"),
])
def test_design_text_when_lemma_1_holds(designs, variant, tail):
    d = designs[variant]
    holding = dataclasses.replace(d, ismc={**d.ismc, "lemma1_holds": True, "lemma1_reason": "holds"})
    assert design_text(holding).splitlines()[1].startswith(tail)

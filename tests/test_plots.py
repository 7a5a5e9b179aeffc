"""orchestrator.plots on synthetic signals, asserted on the matplotlib figure objects: titles, axis labels with
units, complete legends outside the data, the limits, the thresholds and the MPC phases."""
from __future__ import annotations

import numpy as np
import pytest

from fmu_src.scenario import Scenario
from orchestrator.plots import FILES, figures, plot_all
from orchestrator.results import dtype
from orchestrator.summary import run_label

STEP = 1e-3
TITLE = run_label({"scenario": "paper", "variant": "paper", "engine": "in-process"})


@pytest.fixture(scope="module")
def paper() -> Scenario:
    return Scenario.preset("paper")


def signals(mpc_until: float | None) -> np.ndarray:
    """10 s of a robot that leaves the workspace to the upper left (where a legend inside the axes would sit),
    saturated commands, and the MPC in charge on [0, mpc_until) or never."""
    t = np.arange(10001) * STEP
    s = np.zeros(t.size, dtype=dtype())
    s["time"] = t
    s["x_d"], s["y_d"] = np.cos(0.21 * t), np.sin(0.42 * t)
    s["x"], s["y"] = 1.5 - 0.4 * t, 1.5 + 0.7 * t
    s["theta"], s["theta_d"] = 13.0 * t, 0.5 * t
    s["v"] = 5.0
    s["omega"] = np.where(t < 1.0, -9.0, 9.0)
    s["e1"] = 1.0 + t
    if mpc_until is not None:
        s["mode"] = (t < mpc_until - STEP / 2).astype(int)
    return s


@pytest.fixture(scope="module")
def figs(paper):
    return figures(signals(3.6), paper, TITLE)


def legend_texts(ax) -> list[str]:
    return [t.get_text() for t in ax.get_legend().get_texts()]


def labelled(ax) -> dict:
    return {line.get_label(): line for line in ax.get_lines() if not line.get_label().startswith("_")}


def test_titles_name_scenario_variant_and_engine_once(figs):
    assert TITLE == "scenario paper, variant paper, engine in-process"
    fig1, fig2, fig3 = figs
    titles = [fig1.get_suptitle(), fig2.get_suptitle(), fig3.axes[0].get_title()]
    assert titles == [f"System trajectories - {TITLE}", f"Control signals - {TITLE}",
                      f"Tracking error norm - {TITLE}"]
    for title in titles:
        assert title.count("paper") == 2 and title.count("scenario") == title.count("variant") == 1


def test_fig1_labels_and_legends(figs):
    path, heading = figs[0].axes
    assert (path.get_xlabel(), path.get_ylabel()) == ("x [m]", "y [m]")
    assert (heading.get_xlabel(), heading.get_ylabel()) == ("time [s]", r"heading $\theta$ [rad]")
    assert legend_texts(path) == ["workspace X × Y", "reference $(x_d, y_d)$", "robot $(x, y)$", "start"]
    assert legend_texts(heading) == ["MPC in charge", r"reference $\theta_d$", r"robot $\theta$"]


def test_fig2_legend_lists_the_commands_the_limits_and_the_mpc(figs, paper):
    v_ax, w_ax = figs[1].axes
    assert legend_texts(v_ax) == ["MPC in charge", "command v", "limits of V"]
    assert legend_texts(w_ax) == ["MPC in charge", r"command $\omega$", "limits of W"]
    assert (v_ax.get_ylabel(), w_ax.get_ylabel(), w_ax.get_xlabel()) == (
        "v [m/s]", r"$\omega$ [rad/s]", "time [s]")
    for ax, (lo, hi) in ((v_ax, paper.v_set), (w_ax, paper.omega_set)):
        limits = sorted(line.get_ydata()[0] for line in ax.get_lines() if line.get_linestyle() == "--")
        assert limits == [lo, hi]
        bottom, top = ax.get_ylim()
        assert bottom < lo and top > hi  # the limits inside the frame, visible against a saturated command


def test_error_norm_thresholds_are_labelled_and_drawn(figs):
    ax = figs[2].axes[0]
    assert legend_texts(ax) == ["MPC in charge", r"$\|e\|$", "settling threshold 0.05", "settling threshold 0.01"]
    lines = labelled(ax)
    for thr in (0.05, 0.01):
        assert list(lines[f"settling threshold {thr:g}"].get_ydata()) == [thr, thr]
    assert "[rad]" in ax.get_ylabel() and "[m]" in ax.get_ylabel()
    assert ax.get_yscale() == "log"


def test_mpc_phase_shaded_on_every_time_plot_up_to_the_last_held_command(figs):
    for ax in (figs[0].axes[1], *figs[1].axes, figs[2].axes[0]):
        spans = [p for p in ax.patches if p.get_label() == "MPC in charge"]
        assert len(spans) == 1
        start = spans[0].get_x()
        assert (start, start + spans[0].get_width()) == pytest.approx((0.0, 3.6))


def test_a_run_without_mpc_phase_says_so(paper):
    for fig in figures(signals(None), paper, TITLE):
        for ax in fig.axes:
            if ax.get_xlabel() == "time [s]" and ax.get_legend() is not None:
                assert legend_texts(ax)[0] == "MPC never in charge"
                assert "MPC in charge" not in legend_texts(ax)


def test_several_mpc_phases_are_shaded_and_labelled_once(paper):
    s = signals(None)
    s["mode"] = ((s["time"] < 1.0) | ((s["time"] > 5.0) & (s["time"] < 6.0))).astype(int)
    ax = figures(s, paper, TITLE)[2].axes[0]
    assert legend_texts(ax).count("MPC in charge") == 1
    assert len([p for p in ax.patches if p.get_alpha() == 0.25]) == 2


def test_legends_do_not_cover_the_axes(figs):
    for fig in figs:
        fig.draw_without_rendering()  # runs the layout
        for ax in fig.axes:
            legend, frame = ax.get_legend().get_window_extent(), ax.get_window_extent()
            assert not legend.overlaps(frame), (fig.get_suptitle(), ax.get_title())
            assert fig.bbox.contains(legend.x0, legend.y0) and fig.bbox.contains(legend.x1, legend.y1)


def test_plot_all_writes_the_three_pngs(paper, tmp_path):
    paths = plot_all(signals(3.6), paper, tmp_path, TITLE)
    assert [p.name for p in paths] == list(FILES) == ["fig1_trajectory.png", "fig2_commands.png", "error_norm.png"]
    assert all(p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" for p in paths)

"""orchestrator.plots on synthetic signals, asserted on the matplotlib figure objects: titles, axis labels with
units, complete legends outside the data, the limits, the thresholds and the MPC phases; where it is about what
one sees (a command drawn over its limit), on the rendered pixels.  Also the campaign histograms
(orchestrator.sweep_report)."""
from __future__ import annotations

import numpy as np
import pytest
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.colors import to_rgb
from matplotlib.lines import Line2D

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
    titles = [fig1.get_suptitle(), fig2.get_suptitle(), fig3.get_suptitle()]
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
    """... in its legend, without a swatch: nothing is shaded, so nothing may look as if it were (issue 17)."""
    checked = 0
    for fig in figures(signals(None), paper, TITLE):
        for ax in fig.axes:
            if ax.get_xlabel() != "x [m]" and ax.get_legend() is not None:  # every time plot (v has no x label)
                assert legend_texts(ax)[0] == "MPC never in charge"
                assert "MPC in charge" not in legend_texts(ax)
                handle = ax.get_legend().legend_handles[0]
                assert isinstance(handle, Line2D) and handle.get_linestyle() == "None"
                assert handle.get_marker() in ("None", "none", None, "")
                assert list(ax.patches) == []  # no span of zero width either
                checked += 1
    assert checked == 4  # heading, v, omega, error norm


@pytest.mark.parametrize("scenario", ["paper", "s" * 64])  # a preset; the longest name a scenario may have
def test_titles_lie_inside_the_image(paper, scenario):
    """The longest run labels (a co-simulation with its master and FMU kind): every title lies inside the image,
    clear of its edges (the error norm's title used to start at the image's left edge, issue 17), whole."""
    title = run_label({"scenario": scenario, "variant": "paper-published", "engine": "fmpy",
                       "master": "gauss-seidel", "fmu_kind": "python"})
    for fig in figures(signals(3.6), paper, title):
        fig.draw_without_rendering()
        width = fig.bbox.width
        texts = [t for t in fig.texts if t.get_text()] + [ax.title for ax in fig.axes if ax.get_title()]
        assert any(title in " ".join(t.get_text().split()) for t in texts)  # wrapped on lines, never cut
        for text in texts:
            box = text.get_window_extent()
            assert 0.01 * width <= box.x0 and box.x1 <= 0.99 * width, (text.get_text(), box, width)


def test_a_saturated_command_shows_above_its_limit_line(paper):
    """The command held at the upper limit of V (the paper variant saturates so): along the limit, outside the MPC
    shading, the drawn pixels are the command's colour, not the limit line's (issue 17)."""
    fig = figures(signals(3.6), paper, TITLE)[1]
    canvas = FigureCanvasAgg(fig)
    canvas.draw()
    pixels = np.asarray(canvas.buffer_rgba())[..., :3].astype(float)
    v_ax = fig.axes[0]
    command = labelled(v_ax)["command v"]
    limits = [line for line in v_ax.get_lines() if line.get_linestyle() == "--"]
    assert all(line.get_zorder() < command.get_zorder() for line in limits)
    assert all(to_rgb(line.get_color()) != to_rgb(command.get_color()) for line in limits)
    red = np.array(to_rgb(command.get_color())) * 255
    for t in np.linspace(4.0, 9.5, 60):
        x, y = v_ax.transData.transform((t, paper.v_set[1]))
        row, col = int(round(fig.bbox.height - y)), int(round(x))
        assert np.abs(pixels[row, col] - red).max() < 40, (t, pixels[row, col])


def test_a_table_reference_marks_its_waypoints(paper):
    lap = Scenario.preset("lap")
    path = figures(signals(3.6), lap, TITLE)[0].axes[0]
    marks = labelled(path)["waypoints"]
    assert list(marks.get_xdata()) == lap.reference_spec["x"] and list(marks.get_ydata()) == lap.reference_spec["y"]
    assert marks.get_linestyle() == "None" and "waypoints" in legend_texts(path)
    assert "waypoints" not in legend_texts(figures(signals(3.6), paper, TITLE)[0].axes[0])  # a figure-eight has none


@pytest.mark.parametrize("settled", [0, 2])
def test_campaign_histograms_span_the_run_with_whole_counts(settled):
    """6 cases, none or two settled: the settling-time axes span [0, stop time] (not -0.04 to 0.04 around an empty
    histogram), every count axis has whole-number ticks, an empty histogram says so (issue 17)."""
    from orchestrator.sweep_report import histogram_figure

    rows = [{"outcome": "ok" if i < settled else "not settled", "tracking.final_error_norm": 10.0 ** -(i + 1),
             "tracking.settling_time_0.05": 1.5 + i if i < settled else None,
             "tracking.settling_time_0.01": 2.5 + i if i < settled else None} for i in range(6)]
    fig = histogram_figure(rows, "test", stop_time=5.0)
    fig.draw_without_rendering()
    *settling, final = fig.axes
    for ax in fig.axes:
        ticks = [t for t in ax.get_yticks() if ax.get_ylim()[0] <= t <= ax.get_ylim()[1]]
        assert ticks and all(float(t).is_integer() for t in ticks), ticks
        assert ax.get_ylim()[0] == 0
    for ax, threshold in zip(settling, (0.05, 0.01)):
        assert ax.get_xlim() == (0.0, 5.0)
        assert sum(p.get_height() for p in ax.patches) == settled
        said = [t.get_text() for t in ax.texts]
        assert said == ([f"no case settled below {threshold:g}"] if not settled else [])
    assert sum(p.get_height() for p in final.patches) == 6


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

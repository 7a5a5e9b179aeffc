"""PNG figures of a run: the paper's Fig. 1 (path, heading) and Fig. 2 (commands), and the error norm.

Every time plot shades the intervals where the MPC was in charge (or says in its legend, with no swatch, that it
never was); legends sit outside the axes so that they never cover the data; titles are the figures' own, centred
on the image.  Limits are drawn beneath the commands, in grey, so that a command held at its limit (saturated)
shows above the dashed line; a table reference's waypoints are marked on the path.
"""

from __future__ import annotations

import textwrap
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure
from matplotlib.patches import Rectangle

from .summary import SETTLING_THRESHOLDS

#: the file names ``plot_all`` writes, in order
FILES = ("fig1_trajectory.png", "fig2_commands.png", "error_norm.png")


def _mpc_spans(t, mode):
    """(start, end) intervals where the MPC was in charge; row k's command is held until t_(k+1)."""
    on = np.asarray(mode) == 1
    edges = np.diff(on.astype(int), prepend=0, append=0)
    starts, ends = np.nonzero(edges == 1)[0], np.nonzero(edges == -1)[0]
    return [(t[a], t[min(b, len(t) - 1)]) for a, b in zip(starts, ends)]


def _shade_mpc(ax, t, mode) -> None:
    """Shade the MPC phases on ``ax``, labelled once; with none, a legend entry says the MPC was never in charge."""
    spans = _mpc_spans(t, mode)
    for i, (a, b) in enumerate(spans):
        ax.axvspan(a, b, color="tab:orange", alpha=0.25, lw=0, label="MPC in charge" if i == 0 else None)
    if not spans:  # a legend entry without a swatch: there is nothing shaded to stand for
        ax.plot([], [], ls="none", marker="none", label="MPC never in charge")


def _suptitle(fig, text: str) -> None:
    """The figure's title, centred on the image and wrapped to lines that fit its width (a long run label, e.g. a
    scenario name of 64 characters, would run past the image's edges)."""
    fig.suptitle("\n".join(textwrap.wrap(text, int(fig.get_figwidth() * 10))))  # 12-point text: ~11.6 chars/inch


def _legend_right(ax) -> None:
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8, borderaxespad=0.0)


def _legend_below(ax, ncol: int = 2) -> None:
    ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.14), fontsize=8, ncol=ncol)


def figures(signals: np.ndarray, scenario, title: str) -> list:
    """The three figures of ``plot_all``, as matplotlib ``Figure`` objects outside pyplot (nothing to close).

    ``title`` names the run (scenario, variant, engine: ``summary.run_label``) and ends every figure's title.
    """
    t = signals["time"]
    figs = []

    fig = Figure(figsize=(11, 5.2), layout="constrained")
    ax1, ax2 = fig.subplots(1, 2)
    (xl, xh), (yl, yh) = scenario.x_set, scenario.y_set
    ax1.add_patch(Rectangle((xl, yl), xh - xl, yh - yl, fill=False, ls="--", color="k", lw=1,
                            label="workspace X × Y"))
    ax1.plot(signals["x_d"], signals["y_d"], color="tab:blue", lw=1.2, label="reference $(x_d, y_d)$")
    ax1.plot(signals["x"], signals["y"], color="tab:red", lw=1.2, label="robot $(x, y)$")
    ax1.plot(signals["x"][0], signals["y"][0], "o", color="tab:red", ms=4, label="start")
    spec = scenario.reference_spec
    if spec["kind"] == "table":  # the points the spline passes through
        ax1.plot(spec["x"], spec["y"], "D", color="tab:blue", mfc="white", ms=5, mew=1.2, zorder=4,
                 label="waypoints")
    pad = 0.1 * max(xh - xl, yh - yl)
    lim_x = (min(xl, signals["x"].min()) - pad, max(xh, signals["x"].max()) + pad)
    lim_y = (min(yl, signals["y"].min()) - pad, max(yh, signals["y"].max()) + pad)
    ax1.set(xlim=lim_x, ylim=lim_y, xlabel="x [m]", ylabel="y [m]", aspect="equal", title="Path")
    _legend_below(ax1)
    _shade_mpc(ax2, t, signals["mode"])
    ax2.plot(t, signals["theta_d"], color="tab:blue", label=r"reference $\theta_d$")
    ax2.plot(t, signals["theta"], color="tab:red", label=r"robot $\theta$")
    ax2.set(xlabel="time [s]", ylabel=r"heading $\theta$ [rad]", title="Heading")
    _legend_below(ax2, ncol=3)
    _suptitle(fig, f"System trajectories - {title}")
    figs.append(fig)

    fig = Figure(figsize=(9, 5.5), layout="constrained")
    axes = fig.subplots(2, 1, sharex=True)
    for ax, name, (lo, hi), symbol, unit, space in ((axes[0], "v", scenario.v_set, "v", "m/s", "V"),
                                                     (axes[1], "omega", scenario.omega_set, r"$\omega$", "rad/s", "W")):
        _shade_mpc(ax, t, signals["mode"])
        ax.plot(t, signals[name], color="tab:red", lw=1.2, zorder=3, label=f"command {symbol}")
        for bound, label in ((lo, f"limits of {space}"), (hi, None)):  # beneath the command: a saturated one shows
            ax.axhline(bound, ls="--", color="0.55", lw=1.4, zorder=1, label=label)
        pad = 0.08 * (hi - lo)  # the limits inside the frame, not on it
        ax.set_ylim(min(lo, signals[name].min()) - pad, max(hi, signals[name].max()) + pad)
        ax.set_ylabel(f"{symbol} [{unit}]")
        _legend_right(ax)
    axes[1].set_xlabel("time [s]")
    _suptitle(fig, f"Control signals - {title}")
    figs.append(fig)

    fig = Figure(figsize=(9, 4), layout="constrained")
    ax = fig.subplots()
    err = np.sqrt(signals["e1"] ** 2 + signals["e2"] ** 2 + signals["e3"] ** 2)
    _shade_mpc(ax, t, signals["mode"])
    ax.semilogy(t, np.maximum(err, 1e-12), color="k", lw=1, label=r"$\|e\|$")
    for thr, ls in zip(SETTLING_THRESHOLDS, (":", "-.")):
        ax.axhline(thr, ls=ls, color="gray", lw=0.9, label=f"settling threshold {thr:g}")
    ax.set(xlabel="time [s]", ylabel=r"$\|e\|$ of (2) ($e_1$ [rad], $e_2, e_3$ [m])")
    _legend_right(ax)
    _suptitle(fig, f"Tracking error norm - {title}")  # the figure's, not the axes': that one overflowed to the left
    figs.append(fig)
    return figs


def plot_all(signals: np.ndarray, scenario, out_dir: str | Path, title: str) -> list[Path]:
    """Write ``FILES`` (fig1_trajectory.png, fig2_commands.png, error_norm.png) into ``out_dir``; return their
    paths. ``title`` names the run, see ``figures``."""
    paths = []
    for fig, name in zip(figures(signals, scenario, title), FILES):
        paths.append(Path(out_dir) / name)
        fig.savefig(paths[-1], dpi=110)
    return paths

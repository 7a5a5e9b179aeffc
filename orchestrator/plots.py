"""PNG figures of a run: the paper's Fig. 1 (path, heading) and Fig. 2 (commands), and the error norm."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402


def _mpc_spans(t, mode):
    """(start, end) intervals where the MPC was in charge."""
    on = np.asarray(mode) == 1
    edges = np.diff(on.astype(int), prepend=0, append=0)
    starts, ends = np.nonzero(edges == 1)[0], np.nonzero(edges == -1)[0] - 1
    return [(t[a], t[b]) for a, b in zip(starts, ends)]


def plot_all(signals: np.ndarray, scenario, out_dir: str | Path, title: str) -> list[Path]:
    """Write fig1_trajectory.png, fig2_commands.png and error_norm.png into ``out_dir``; return their paths."""
    out = Path(out_dir)
    t = signals["time"]
    paths = []

    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 4.6))
    (xl, xh), (yl, yh) = scenario.x_set, scenario.y_set
    ax1.add_patch(plt.Rectangle((xl, yl), xh - xl, yh - yl, fill=False, ls="--", color="k", lw=1, label="workspace"))
    ax1.plot(signals["x_d"], signals["y_d"], color="tab:blue", lw=1.2, label="$(x_d, y_d)$")
    ax1.plot(signals["x"], signals["y"], color="tab:red", lw=1.2, label="$(x, y)$")
    ax1.plot(signals["x"][0], signals["y"][0], "o", color="tab:red", ms=4)
    pad = 0.1 * max(xh - xl, yh - yl)
    lim_x = (min(xl, signals["x"].min()) - pad, max(xh, signals["x"].max()) + pad)
    lim_y = (min(yl, signals["y"].min()) - pad, max(yh, signals["y"].max()) + pad)
    ax1.set(xlim=lim_x, ylim=lim_y, xlabel="X [m]", ylabel="Y [m]", aspect="equal")
    ax1.legend(loc="upper left", fontsize=8)
    ax2.plot(t, signals["theta_d"], color="tab:blue", label=r"$\theta_d$")
    ax2.plot(t, signals["theta"], color="tab:red", label=r"$\theta$")
    ax2.set(xlabel="Time [s]", ylabel="[rad]")
    ax2.legend(fontsize=8)
    fig.suptitle(f"System trajectories - {title}")
    fig.tight_layout()
    paths.append(out / "fig1_trajectory.png")
    fig.savefig(paths[-1], dpi=110)
    plt.close(fig)

    fig, axes = plt.subplots(2, 1, figsize=(8, 5.5), sharex=True)
    for ax, name, (lo, hi), unit in ((axes[0], "v", scenario.v_set, "m/s"),
                                     (axes[1], "omega", scenario.omega_set, "rad/s")):
        ax.plot(t, signals[name], color="tab:red", lw=1)
        ax.axhline(lo, ls="--", color="k", lw=0.8)
        ax.axhline(hi, ls="--", color="k", lw=0.8, label="limit")
        ax.set_ylabel(f"{'v' if name == 'v' else chr(969)} [{unit}]")
        ax.legend(loc="upper right", fontsize=8)
    axes[1].set_xlabel("Time [s]")
    fig.suptitle(f"Control signals - {title}")
    fig.tight_layout()
    paths.append(out / "fig2_commands.png")
    fig.savefig(paths[-1], dpi=110)
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(8, 4))
    err = np.sqrt(signals["e1"] ** 2 + signals["e2"] ** 2 + signals["e3"] ** 2)
    for i, (a, b) in enumerate(_mpc_spans(t, signals["mode"])):
        ax.axvspan(a, b, color="tab:orange", alpha=0.25, lw=0, label="MPC" if i == 0 else None)
    ax.semilogy(t, np.maximum(err, 1e-12), color="k", lw=1, label=r"$\|e\|$")
    for thr in (0.05, 0.01):
        ax.axhline(thr, ls=":", color="gray", lw=0.8)
    ax.set(xlabel="Time [s]", ylabel=r"$\|e\|$")
    ax.legend(fontsize=8)
    ax.set_title(f"Tracking error norm (MPC phases shaded) - {title}")
    fig.tight_layout()
    paths.append(out / "error_norm.png")
    fig.savefig(paths[-1], dpi=110)
    plt.close(fig)
    return paths

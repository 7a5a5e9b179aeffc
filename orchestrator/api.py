"""Python API over the closed-loop runs; the command line is a thin layer over ``run``."""

from __future__ import annotations

import json
import os
import shutil
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from fmu_src.design import DEFAULT_VARIANT, Design, design as make_design
from fmu_src.scenario import Scenario

from . import inprocess, plots
from .results import write_csv, write_violations
from .summary import summarise

ENGINES = ("fmpy", "in-process")
MASTERS = ("gauss-seidel", "jacobi")


@dataclass
class Result:
    """A finished run: the signals (structured array, time column first), its summary and its design."""

    signals: np.ndarray
    summary: dict
    design: Design
    scenario: Scenario
    files: list = field(default_factory=list)

    @property
    def satisfied(self) -> bool:
        return bool(self.summary["constraints"]["satisfied"])

    def write(self, out_dir: str | Path, with_plots: bool = True) -> Path:
        """Write summary.json, results.csv, design.json, the plots and, when a constraint was violated,
        violations.csv (every violating sample with its time and excess) into ``out_dir``.

        The files are written into a temporary sibling folder that is renamed at the end, so an interrupted run
        never leaves a directory that looks complete.
        """
        out = Path(out_dir)
        out.parent.mkdir(parents=True, exist_ok=True)
        tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.partial-", dir=out.parent))
        try:
            write_csv(self.signals, tmp / "results.csv")
            if not self.satisfied:
                sc = self.scenario
                write_violations(self.signals, {"x": sc.x_set, "y": sc.y_set, "v": sc.v_set, "omega": sc.omega_set},
                                 tmp / "violations.csv")
            self.design.to_json(tmp / "design.json")
            title = f"{self.summary['scenario']}, {self.summary['variant']}, {self.summary['engine']}"
            if with_plots:
                plots.plot_all(self.signals, self.scenario, tmp, title)
            (tmp / "summary.json").write_text(json.dumps(self.summary, indent=2) + "\n")
            if out.exists():
                shutil.rmtree(out)
            os.replace(tmp, out)
        except BaseException:
            shutil.rmtree(tmp, ignore_errors=True)
            raise
        self.files = sorted(p.name for p in out.iterdir())
        return out


def resolve_scenario(scenario) -> Scenario:
    """A ``Scenario``, a preset name or a TOML path."""
    return scenario if isinstance(scenario, Scenario) else Scenario.load(scenario)


def run(scenario="paper", variant: str = DEFAULT_VARIANT, engine: str = "fmpy", master: str = "gauss-seidel",
        stop_time: float | None = None, step: float | None = None, fmu_dir: str | Path | None = None,
        progress=None) -> Result:
    """Run the closed loop and summarise it.

    Parameters
    ----------
    scenario : Scenario, preset name or TOML path.
    variant : "corrected" (default), "paper" or "paper-published".
    engine : "fmpy" (co-simulation of the three FMUs) or "in-process" (plain Python loop).
    master : "gauss-seidel" or "jacobi" (fmpy engine only).
    stop_time, step : override the scenario's.
    fmu_dir : where the FMUs are (built there first if missing or stale).
    progress : optional callable (done, total).
    """
    sc = resolve_scenario(scenario)
    if engine not in ENGINES:
        raise ValueError(f"engine must be one of {', '.join(ENGINES)}, got {engine!r}")
    if master not in MASTERS:
        raise ValueError(f"master must be one of {', '.join(MASTERS)}, got {master!r}")
    stop_time = sc.stop_time if stop_time is None else float(stop_time)
    step = sc.step_size if step is None else float(step)
    if not stop_time > 0 or not step > 0 or step > stop_time:
        raise ValueError(f"need 0 < step <= stop_time, got step={step!r}, stop_time={stop_time!r}")
    d = make_design(sc, variant)
    if engine == "in-process":
        signals, wall = inprocess.simulate(sc, d, stop_time, step, progress)
        summary = summarise(signals, sc, variant, "in-process", wall, step)
    else:
        from . import cosim

        signals, wall = cosim.simulate(sc, variant, stop_time, step, master=master, fmu_dir=fmu_dir,
                                       progress=progress)
        summary = summarise(signals, sc, variant, "fmpy", wall, step, master=master)
    return Result(signals=signals, summary=summary, design=d, scenario=sc)

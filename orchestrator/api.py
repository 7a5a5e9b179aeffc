"""Python API over the closed-loop runs; the command line is a thin layer over ``run``.

Errors: ``USER_ERRORS`` are the exceptions that mean the user's input is at fault (an argument, the scenario, a
campaign: every ``fmu_src.validation.DocumentError``; a scenario the variant cannot be designed for, a refused output
path); anything else is a failure (FMU, solver,
numpy, law, a design whose check failed: ``VerificationError``).  ``fmu_src.outputs.Interrupted`` (a
``BaseException``) means the work stopped at the request of a ``fmu_src.outputs.Stop`` passed in.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from fmu_src.design import DEFAULT_VARIANT, Design, DesignError, design as make_design
from fmu_src.outputs import OutputError, Staged, Stop
from fmu_src.scenario import Scenario, ScenarioError
from fmu_src.validation import DocumentError

from . import ENGINES, FMU_KINDS, MASTERS, inprocess, plots
from .results import write_csv, write_violations
from .summary import run_label, summarise

#: the default results folder: a run of scenario S with variant V goes to ``results/S-V``
RESULTS = Path("results")


class UsageError(DocumentError):
    """A bad argument (the user's input); the message names it and the rule."""


#: the exceptions that mean the user's input is at fault (exit status 2 on the command line): a document's rule
#: (``fmu_src.validation.DocumentError``: an argument, a scenario, a campaign), a scenario the variant cannot be
#: designed for, a refused output path
USER_ERRORS = (DocumentError, DesignError, OutputError)


def default_out(scenario: Scenario, variant: str) -> Path:
    """The default results folder of a run, ``results/<scenario name>-<variant>`` (must stay inside
    ``RESULTS``: pass ``root=RESULTS`` to ``Staged``)."""
    return RESULTS / f"{scenario.name}-{variant}"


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

    def write(self, out_dir: str | Path, with_plots: bool = True, root: str | Path | None = None) -> Path:
        """Write the results folder ``out_dir`` (see ``write_into``), replacing it as a whole.

        The folder is written through ``fmu_src.outputs.Staged``: into a temporary sibling swapped in when
        complete, so a failure leaves the previous results in place and no partial folder; a folder holding files
        the tool did not write is refused (``OutputError``), as is, with ``root``, one outside ``root``.
        """
        with Staged(out_dir, "results folder", root=root) as folder:
            self.write_into(folder, with_plots)
        return Path(out_dir)

    def write_into(self, folder: Path, with_plots: bool = True, stop: Stop | None = None) -> None:
        """Write summary.json, results.csv, design.json, the plots and, when a constraint was violated,
        violations.csv (every violating sample with its time and excess) into ``folder``, the staging folder of a
        ``Staged`` results folder (``write`` makes one; the command line makes it before the run starts).

        ``stop`` is checked before each file (``Interrupted``, which makes ``Staged`` discard the folder)."""
        stop = stop or Stop()
        writing = "while writing the results"
        stop.check(writing)
        write_csv(self.signals, folder / "results.csv")
        if not self.satisfied:
            sc = self.scenario
            stop.check(writing)
            write_violations(self.signals, {"x": sc.x_set, "y": sc.y_set, "v": sc.v_set, "omega": sc.omega_set},
                             folder / "violations.csv")
        stop.check(writing)
        self.design.to_json(folder / "design.json")
        if with_plots:
            stop.check(writing)
            plots.plot_all(self.signals, self.scenario, folder, run_label(self.summary))
        stop.check(writing)
        (folder / "summary.json").write_text(json.dumps(self.summary, indent=2) + "\n")
        self.files = sorted(p.name for p in folder.iterdir())


def resolve_scenario(scenario, mpc_solver: str | None = None) -> Scenario:
    """A ``Scenario``, a preset name or a TOML path; ``mpc_solver`` ("rti" or "ipopt") overrides its [mpc] solver
    (``ScenarioError`` for another value)."""
    sc = scenario if isinstance(scenario, Scenario) else Scenario.load(scenario)
    return sc if mpc_solver is None else sc.replace(mpc={"solver": mpc_solver})


def run(scenario="paper", variant: str = DEFAULT_VARIANT, engine: str = "fmpy", master: str = "gauss-seidel",
        stop_time: float | None = None, step: float | None = None, fmu_dir: str | Path | None = None,
        progress=None, allow_unverified: bool = False, stop: Stop | None = None,
        scratch_beside: str | Path | None = None, kind: str = "python", mpc_solver: str | None = None) -> Result:
    """Run the closed loop and summarise it.

    Parameters
    ----------
    scenario : Scenario, preset name or TOML path.
    variant : "corrected" (default), "paper" or "paper-published".
    engine : "fmpy" (co-simulation of the three FMUs) or "in-process" (plain Python loop).
    master : "gauss-seidel" or "jacobi" (fmpy engine only).
    stop_time, step : override the scenario's, validated by the scenario's own rules (``ScenarioError``, e.g.
        a step above the MPC application time h); the design and the FMUs stay the scenario's.
    fmu_dir : where the FMUs are (built there first if missing or stale; default ``build/fmus`` for the python kind,
        ``build/fmus-native`` for the native kind).
    progress : optional callable ``progress(t, stop_time)``, called as the simulated time t advances.
    allow_unverified : use a design whose a-posteriori check failed (else ``VerificationError`` before any
        FMU is built or any simulation runs).
    stop : optional ``fmu_src.outputs.Stop``; once requested (e.g. from a signal handler or another thread) the
        run stops at its next check: after the design, between FMU builds and loads, before every step.
    scratch_beside : the fmpy engine extracts the FMUs into a hidden folder beside this path, removed after the
        run (default: in the system's temporary folder; see ``fmu_src.outputs.scratch``).
    kind : "python" (default: the pythonfmu FMUs) or "native" (the C FMUs, no Python at run time), fmpy engine
        only; recorded as ``fmu_kind`` in the summary (absent for an in-process run, which runs no FMU).
    mpc_solver : "rti" or "ipopt": overrides the scenario's [mpc] solver (default: the scenario's).

    Raises
    ------
    UsageError, ScenarioError, DesignError, OutputError
        The user's input is at fault (``USER_ERRORS``).
    VerificationError
        The design's a-posteriori check failed and ``allow_unverified`` is false (a failure, not the input).
    fmu_src.outputs.Interrupted
        ``stop`` was requested.
    """
    sc = resolve_scenario(scenario, mpc_solver)
    if engine not in ENGINES:
        raise UsageError(f"engine must be one of {', '.join(ENGINES)}, got {engine!r}")
    if master not in MASTERS:
        raise UsageError(f"master must be one of {', '.join(MASTERS)}, got {master!r}")
    if kind not in FMU_KINDS:
        raise UsageError(f"kind must be one of {', '.join(FMU_KINDS)}, got {kind!r}")
    if engine == "in-process" and kind != "python":
        raise UsageError(f"kind {kind!r} needs the fmpy engine: an in-process run uses no FMU")
    stop_time, step = horizon(sc, stop_time, step)
    stop = stop or Stop()
    d = make_design(sc, variant, allow_unverified)
    stop.check("while designing the controller")
    if engine == "in-process":
        signals, wall = inprocess.simulate(sc, d, stop_time, step, progress, stop)
        summary = summarise(signals, sc, variant, "in-process", wall, step)
    else:
        from . import cosim

        signals, wall = cosim.simulate(sc, variant, stop_time, step, master=master, fmu_dir=fmu_dir,
                                       progress=progress, allow_unverified=allow_unverified, stop=stop,
                                       scratch_beside=scratch_beside, kind=kind)
        summary = summarise(signals, sc, variant, "fmpy", wall, step, master=master, fmu_kind=kind)
    return Result(signals=signals, summary=summary, design=d, scenario=sc)


def horizon(sc: Scenario, stop_time: float | None, step: float | None) -> tuple[float, float]:
    """The run's stop time and step: the scenario's, or overrides that pass the scenario's own validation
    (``ScenarioError`` naming the override and the rule)."""
    changes = {k: v for k, v in (("stop_time", stop_time), ("step_size", step)) if v is not None}
    if not changes:
        return sc.stop_time, sc.step_size
    try:
        checked = sc.replace(**changes)
    except ScenarioError as exc:
        given = ", ".join(f"{k} = {v!r}" for k, v in changes.items())
        raise ScenarioError(f"the run's {given}: {exc}") from None
    return checked.stop_time, checked.step_size

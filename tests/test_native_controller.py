"""The native controller FMU (``fmu_src/native/controller.c``) against the in-process Python law with the rti solver
(the default, which the native MPC runs as casadi-generated C), and the closed loop of the three native FMUs.

* Open loop: the FMU is fed the poses and references recorded in an in-process run of the Python law and must
  give its v, omega and every diagnostic, the same doubles (both evaluate the same operations in the same order
  with this machine's libm; ``mpc_solve_time``, a measured wall time, only where it is positive): the 40 s paper
  run for each variant, and 20 random cases (``tests/cases.py``: start pose and
  perturbations drawn per seed; 20 s each) run by the paper scenario's design, the one the native build carries
  (a design depends on the start pose only through its initial predictor box, which the law re-initialises at the
  first MPC instant; both sides use the same design, so the comparison is exact all the same).
* Closed loop: ``run(kind="native")`` (fmpy, Gauss-Seidel) and the C loop master (``tests/host/fmi2_loop.c``,
  in an empty environment but for this machine's CPU-feature settings) give the signals, to the last bit, and
  the summary figures of the in-process loop (``orchestrator.inprocess``: the Python law with the rti solver and ``plant_model``).
  That loop samples the reference where a master has the reference FMU, at t_(k-1) + h, which differs from k h in
  the last bit at some steps (436 of the first 2000), so that both loops compute the same doubles.  The C master
  also runs a random case whose parameters it sets itself (``--set``), reports its slowest controller doStep, and
  refuses a malformed ``--set``.
* FMU state: save at 1 s (an MPC instant), 1.025 s (inside an MPC application interval, the command held), 5 s
  (state feedback); restore; the continuation is bit-identical, also from the serialised state in a fresh instance.
* Bad inputs in MPC and in feedback mode are fmi2Error with a message naming the input.
"""
from __future__ import annotations

import ctypes
import json
import math
import shutil
import subprocess
import warnings
import zipfile
from pathlib import Path

import numpy as np
import pytest
from cases import random_case

from fmu_src.design import design as make_design
from fmu_src.interface import DIAGNOSTIC_NAMES
from fmu_src.scenario import Scenario
from orchestrator import inprocess
from orchestrator.api import run
from orchestrator.campaign import toml_text
from orchestrator.cosim import FMUError, Slave, packaging, simulate
from orchestrator.results import COMMANDS, POSE, REFERENCE, read_csv
from orchestrator.summary import summarise

DT = 1e-3
VARIANT = "corrected"
WALL = "mpc_solve_time"
OUTPUTS = (*COMMANDS, *DIAGNOSTIC_NAMES)
SEEDS = range(20)
RANDOM_STOP = 20.0
ERROR = 3
#: summary fields that are measurements of the machine or name the engine, not figures of the run
MEASURED = {"wall_time_s", "engine", "master", "fmu_kind", "solve_time_median_s", "solve_time_p95_s",
            "solve_time_max_s"}


# ------------------------------------------------------------------ fixtures
@pytest.fixture(scope="session")
def rti_scenario() -> Scenario:
    """The paper scenario, whose MPC solver is the default rti, the solver of the native MPC."""
    sc = Scenario.preset("paper")
    assert sc.mpc_solver == "rti"  # the default, and the one solver of the native MPC
    return sc


@pytest.fixture(scope="session")
def rti_designs(rti_scenario) -> dict:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return {v: make_design(rti_scenario, v) for v in ("paper", "paper-published", "corrected")}


@pytest.fixture(scope="session")
def native_dir(native_fmu_dir, rti_scenario) -> Path:
    """The three native FMUs of conftest (built once for the paper scenario, variant corrected)."""
    assert packaging("native").is_current(rti_scenario, VARIANT, native_fmu_dir)
    return native_fmu_dir


@pytest.fixture(scope="session")
def native_dirs(native_dir, tmp_path_factory) -> dict[str, Path]:
    """Each native FMU extracted once: {model name: folder}."""
    dirs = {}
    for fmu in sorted(native_dir.glob("*.fmu")):
        target = tmp_path_factory.mktemp(fmu.stem)
        with zipfile.ZipFile(fmu) as zf:
            zf.extractall(target)
        dirs[fmu.stem] = target
    return dirs


def in_process(scenario: Scenario, design, stop_time: float) -> np.ndarray:
    """Signals of an in-process run of ``scenario``'s plant under ``design``."""
    signals, _ = inprocess.simulate(scenario, design, stop_time, DT)
    return signals


#: how long the paper run of each variant is replayed: the whole 40 s
PAPER_STOP = {"corrected": 40.0, "paper": 40.0, "paper-published": 40.0}


@pytest.fixture(scope="session")
def paper_runs(rti_scenario, rti_designs) -> dict[str, np.ndarray]:
    """The in-process paper run of each variant (rti), ``PAPER_STOP`` long."""
    return {v: in_process(rti_scenario, d, PAPER_STOP[v]) for v, d in rti_designs.items()}


# ------------------------------------------------------------------ the controller FMU in fmpy
class Controller:
    """The native controller FMU in fmpy through the orchestrator's own ``Slave`` and ``Port`` (raw ctypes calls,
    preallocated buffers), stepped at k * DT."""

    def __init__(self, native_dir: Path, workdir: Path, name: str = "controller", variant: str = VARIANT):
        self.slave = Slave(native_dir / "UnicycleController.fmu", name, workdir)
        self.slave.start(0.0, {"variant": variant})
        self.inputs = self.slave.port((*POSE, *REFERENCE), "in")
        self.outputs = self.slave.port(OUTPUTS, "out")
        self.inputs.bind()
        self.outputs.bind()
        self.k = 0

    def drive(self, rows: np.ndarray) -> np.ndarray:
        """Set each row (pose, reference), step, read v, omega and the diagnostics."""
        out = []
        for row in rows.tolist():
            self.inputs.set(row)
            self.slave.step(self.k * DT, DT)
            self.k += 1
            out.append(self.outputs.get())
        return np.array(out, float)

    def close(self):
        self.slave.close()

    def free_after_error(self):
        """Free an instance in its error state (where fmi2Terminate is refused)."""
        self.slave.fmu.freeInstance()
        self.slave._instantiated = False


def recorded(signals: np.ndarray, names) -> np.ndarray:
    return np.column_stack([signals[n].astype(float) for n in names])


def assert_same_as_law(fmu: np.ndarray, law: np.ndarray, atol: float) -> None:
    """Every output equal to ``atol`` at every step, the wall time only where it is positive."""
    assert fmu.shape == law.shape
    j = OUTPUTS.index(WALL)
    a, b = np.delete(fmu, j, axis=1), np.delete(law, j, axis=1)
    bad = np.argwhere(~(np.abs(a - b) <= atol))
    if bad.size:
        k, c = bad[0]
        names = [n for n in OUTPUTS if n != WALL]
        pytest.fail(f"{len(bad)} differences; first at step {k} ({names[c]}): native {a[k, c]!r}, law {b[k, c]!r}")
    assert np.array_equal(fmu[:, j] > 0, law[:, j] > 0), "the MPC did not solve at the same steps"


def replay(native_dir: Path, workdir: Path, signals: np.ndarray, variant: str) -> np.ndarray:
    ctrl = Controller(native_dir, workdir, variant=variant)
    try:
        return ctrl.drive(recorded(signals, (*POSE, *REFERENCE)))
    finally:
        ctrl.close()


# ------------------------------------------------------------------ open loop: the FMU equals the law
@pytest.mark.parametrize("variant", list(PAPER_STOP))
def test_native_controller_equals_the_rti_law_over_the_paper_run(native_dir, paper_runs, variant, tmp_path):
    signals = paper_runs[variant]
    fmu = replay(native_dir, tmp_path, signals, variant)
    assert_same_as_law(fmu, recorded(signals, OUTPUTS), 0.0)
    calls, failures = signals["mpc_calls"][-1], signals["mpc_failures"][-1]
    if variant == "corrected":  # the MPC in charge first, then the state feedback: both paths were compared; no
        # solve fails (every state constraint of the corrected MPC is soft, so its QP is feasible by construction)
        assert signals["mode"][0] == 1 and signals["mode"][-1] == 0 and calls > 50 and failures == 0
    elif variant == "paper":  # E_f of (22) is empty: every MPC instant counted as infeasible
        assert calls == failures > 0 and set(signals["mpc_status"][signals["mpc_calls"] > 0]) == {3}
    else:  # the published numbers: Problem 1 attempted by the generated MPC at every instant
        assert calls > 50 and np.count_nonzero(signals[WALL][signals["mpc_calls"] > 0] > 0) > 0


@pytest.mark.parametrize("seed", SEEDS)
def test_native_controller_equals_the_rti_law_on_a_random_case(native_dir, rti_scenario, rti_designs, seed,
                                                               tmp_path):
    case = random_case(rti_scenario, seed)
    signals = in_process(case, rti_designs[VARIANT], RANDOM_STOP)
    fmu = replay(native_dir, tmp_path, signals, VARIANT)
    assert_same_as_law(fmu, recorded(signals, OUTPUTS), 0.0)
    assert signals["mpc_calls"][-1] > 0


# ------------------------------------------------------------------ closed loop
def figures(summary: dict, path: str = "") -> dict:
    """The summary's figures, flattened to {dotted key: value}, without the measured ones."""
    flat = {}
    for key, value in summary.items():
        if key in MEASURED:
            continue
        if isinstance(value, dict):
            flat.update(figures(value, f"{path}{key}."))
        else:
            flat[f"{path}{key}"] = value
    return flat


@pytest.fixture(scope="session")
def python_loop(rti_scenario, rti_designs) -> np.ndarray:
    return inprocess.simulate(rti_scenario, rti_designs[VARIANT], rti_scenario.stop_time, DT)[0]


def assert_same_loop(got: np.ndarray, want: np.ndarray, scenario: Scenario) -> None:
    """The same closed loop: every signal the same double (the same operations with the same libm; the solve time
    only where positive), so the same summary figures, equal."""
    assert got.size == want.size
    for name in want.dtype.names:
        if name != WALL:
            diff = np.abs(got[name].astype(float) - want[name].astype(float))
            assert diff.max() == 0.0, (name, int(np.argmax(diff)), float(diff.max()))
    assert np.array_equal(got[WALL] > 0, want[WALL] > 0)
    assert figures(summarise(got, scenario, VARIANT, "fmpy", 0.0, DT)) == figures(
        summarise(want, scenario, VARIANT, "in-process", 0.0, DT))


def test_closed_loop_run_kind_native_gives_the_python_loop(native_dir, rti_scenario, python_loop, tmp_path):
    fmu_dir = shutil.copytree(native_dir, tmp_path / "fmus")  # run() may rebuild a stale folder: not the shared one
    result = run(rti_scenario, VARIANT, kind="native", fmu_dir=fmu_dir)
    s = result.summary
    assert s["fmu_kind"] == "native" and s["engine"] == "fmpy" and s["master"] == "gauss-seidel"
    assert s["mpc"]["calls"] > 50 and s["tracking"]["tracked"] and s["constraints"]["satisfied"]
    assert_same_loop(result.signals, python_loop, rti_scenario)


def test_the_native_and_the_pythonfmu_closed_loops_are_identical(native_dir, rti_scenario, tmp_path):
    """A host swaps one kind for the other without a difference: the 40 s Gauss-Seidel runs of the two kinds of
    FMUs, built from the same scenario, are bit-identical (the measured solve time only where positive)."""
    python_dir = tmp_path / "python-fmus"
    packaging("python").ensure_built(rti_scenario, VARIANT, python_dir)
    stop = rti_scenario.stop_time
    native, _ = simulate(rti_scenario, VARIANT, stop, DT, fmu_dir=shutil.copytree(native_dir, tmp_path / "native"),
                         kind="native")
    python, _ = simulate(rti_scenario, VARIANT, stop, DT, fmu_dir=python_dir, kind="python")
    for name in python.dtype.names:
        if name != WALL:
            assert np.array_equal(native[name], python[name]), name
    assert np.array_equal(native[WALL] > 0, python[WALL] > 0) and native["mpc_calls"][-1] > 50


def test_c_loop_master_runs_the_native_fmus_without_python(native_dirs, rti_scenario, python_loop, tmp_path):
    """The C loop master, with an empty environment (no Python on PATH, no PYTHONHOME), runs the three native FMUs
    40 s at 1 ms; its CSV is the Python loop's."""
    from c_loop import compile_loop, run_loop

    exe = compile_loop(tmp_path)
    steps = round(rti_scenario.stop_time / DT)
    proc = run_loop(exe, native_dirs, steps, DT, tmp_path / "loop.csv")
    assert proc.returncode == 0, proc.stderr[-3000:]
    signals = read_csv(tmp_path / "loop.csv")
    assert signals.size == steps + 1
    assert_same_loop(signals, python_loop, rti_scenario)


def test_c_loop_master_sets_a_case_and_reports_the_worst_controller_step(native_dirs, rti_designs, tmp_path):
    """``--set`` gives the FMUs a case's parameters before initialisation (a random case's start pose and
    perturbations, one sinusoidal, one piecewise-random: Real, Integer and String parameters), so that the C loop
    runs that case: its first row is the case's start pose, and its 3 s are the in-process run of the case under the
    design the native FMUs carry.  The master reports its slowest controller doStep and when it began."""
    from c_loop import compile_loop, loop_figures, run_loop

    from fmu_src.fmi.package import start_values

    paper = Scenario.preset("paper")
    case = random_case(paper, 0)
    assert case.pose0 != paper.pose0 and case.d2.to_dict()["kind"] == "piecewise_random"
    exe = compile_loop(tmp_path)
    steps = 3000
    proc = run_loop(exe, native_dirs, steps, DT, tmp_path / "loop.csv", start_values(case, VARIANT))
    assert proc.returncode == 0, proc.stderr[-3000:]
    signals = read_csv(tmp_path / "loop.csv")
    assert tuple(float(signals[n][0]) for n in POSE) == case.pose0
    assert_same_loop(signals, in_process(case, rti_designs[VARIANT], steps * DT), case)
    figures = loop_figures(proc.stdout)
    assert proc.stdout.splitlines()[-1] == "DONE" and figures["STEPS"] == steps
    assert 0.0 < figures["WORST_STEP_S"] <= figures["WALL_S"]
    k = round(figures["WORST_STEP_AT"] / DT)
    assert 0 <= k <= steps and figures["WORST_STEP_AT"] == k * DT


@pytest.mark.parametrize("option,status,message", [
    ("r:2.0=abc", 1, "--set r:I.VR=VALUE takes a number"),
    ("i:2.0=4294967296", 1, "takes a 32-bit integer"),
    ("b:2.0=yes", 1, "takes 0, 1, false or true"),
    ("x:2.0=1", 1, "expected a type r, i, b or s"),
    ("r:3.0=1", 1, "the index of an --fmu given before"),
    ("r:2.0", 1, "expected --set T:I.VR=VALUE"),
    ("kind", 2, "fmi2ExitInitializationMode of UnicycleReference"),
], ids=["real", "integer", "boolean", "type", "index", "no-value", "refused-by-the-fmu"])
def test_c_loop_master_refuses_a_bad_setting(native_dirs, tmp_path, option, status, message):
    """A malformed ``--set`` is a usage error (exit 1); a value the FMU refuses fails its initialisation (exit 2):
    here the reference FMU's kind set to a String it does not know."""
    from c_loop import compile_loop, loop_arguments

    exe = compile_loop(tmp_path)
    if option == "kind":
        args = loop_arguments(native_dirs, 10, DT, tmp_path / "loop.csv", {"UnicycleReference": {"kind": "spiral"}})
    else:
        args = loop_arguments(native_dirs, 10, DT, tmp_path / "loop.csv") + ["--set", option]
    proc = subprocess.run([str(exe), *args], capture_output=True, text=True, timeout=60)
    assert proc.returncode == status and message in proc.stderr, proc.stderr


# ------------------------------------------------------------------ FMU state
def comparable(rows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    j = OUTPUTS.index(WALL)
    return np.delete(rows, j, axis=1), rows[:, j] > 0


def assert_identical(a: np.ndarray, b: np.ndarray) -> None:
    (va, ta), (vb, tb) = comparable(a), comparable(b)
    assert np.array_equal(va, vb), f"first difference in row {np.argwhere(va != vb)[0]}"
    assert np.array_equal(ta, tb)


@pytest.mark.parametrize("t_save", [1.0, 1.025, 5.0])
def test_state_rollback_and_serialised_state_continue_bit_identically(native_dir, paper_runs, t_save, tmp_path):
    inputs = recorded(paper_runs[VARIANT], (*POSE, *REFERENCE))
    k0, k1 = round(t_save / DT), round((t_save + 1.0) / DT)
    a = Controller(native_dir, tmp_path, "a")
    a.drive(inputs[:k0])
    fmu = a.slave.fmu
    state = fmu.getFMUstate()
    blob = fmu.serializeFMUstate(state)
    first = a.drive(inputs[k0:k1])
    fmu.setFMUstate(state)
    a.k = k0
    again = a.drive(inputs[k0:k1])
    b = Controller(native_dir, tmp_path, "b")
    b.drive(inputs[:3] * 0.5)  # another history, replaced by the state
    b.slave.fmu.setFMUstate(b.slave.fmu.deSerializeFMUstate(blob))
    b.k = k0
    fresh = b.drive(inputs[k0:k1])
    fmu.freeFMUstate(state)
    a.close()
    b.close()
    assert_identical(first, again)
    assert_identical(first, fresh)
    mode, calls = first[:, OUTPUTS.index("mode")], first[:, OUTPUTS.index("mpc_calls")]
    if t_save < 3.0:  # in the MPC phase: the warm start and the held command are part of the state
        assert np.all(mode == 1) and calls[-1] > calls[0] and np.any(comparable(first)[1])
    else:
        assert np.all(mode == 0)


# ------------------------------------------------------------------ bad input
@pytest.mark.parametrize("t_bad,mode", [(1.01, 1), (5.0, 0)], ids=["mpc-mode", "feedback-mode"])
@pytest.mark.parametrize("value", [math.nan, math.inf], ids=["nan", "inf"])
def test_a_bad_input_is_an_error_naming_it(native_dir, paper_runs, t_bad, mode, value, tmp_path):
    inputs = recorded(paper_runs[VARIANT], (*POSE, *REFERENCE))
    ctrl = Controller(native_dir, tmp_path)
    rows = ctrl.drive(inputs[:round(t_bad / DT)])
    assert rows[-1, OUTPUTS.index("mode")] == mode
    slave = ctrl.slave
    vr = (ctypes.c_uint * 1)(slave.vars["theta"].valueReference)
    slave.messages.clear()
    assert slave.fmu.dll.fmi2SetReal(slave.fmu.component, vr, 1, (ctypes.c_double * 1)(value)) == ERROR
    assert any("'theta'" in m and "finite" in m for m in slave.messages), slave.messages
    assert slave.fmu.dll.fmi2DoStep(slave.fmu.component, ctrl.k * DT, DT, 1) == ERROR  # no step after an error
    after = ctrl.outputs.get()
    assert np.array_equal(after, rows[-1]) and all(math.isfinite(x) for x in after)
    ctrl.free_after_error()


def test_an_unknown_variant_is_an_error_naming_it(native_dir, tmp_path):
    slave = Slave(native_dir / "UnicycleController.fmu", "controller", tmp_path)
    with pytest.raises(FMUError, match="fmi2ExitInitializationMode") as err:
        slave.start(0.0, {"variant": "foo"})
    assert "'variant'" in str(err.value) and "'foo'" in str(err.value) and "must be one of" in str(err.value)
    slave.fmu.freeInstance()


# ------------------------------------------------------------------ the command line and the API
def test_cli_run_kind_native_uses_the_native_fmus(native_dir, rti_scenario, tmp_path):
    from orchestrator.cli import main

    toml = tmp_path / "paper-rti.toml"
    toml.write_text(toml_text(rti_scenario.to_dict()))
    fmu_dir = shutil.copytree(native_dir, tmp_path / "fmus")
    assert packaging("native").is_current(Scenario.load(toml), VARIANT, fmu_dir)  # so the run builds nothing
    out = tmp_path / "res"
    assert main(["run", "--kind", "native", "--scenario", str(toml), "--fmu-dir", str(fmu_dir), "--stop-time",
                 "0.2", "--out", str(out), "--quiet"]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["fmu_kind"] == "native" and summary["engine"] == "fmpy" and summary["samples"] == 201


def test_kind_needs_the_fmus_and_must_be_known(capsys):
    from orchestrator.api import UsageError
    from orchestrator.cli import main

    assert main(["run", "--kind", "native", "--in-process", "--quiet"]) == 2
    assert "--kind native" in capsys.readouterr().err
    with pytest.raises(UsageError, match="kind must be one of python, native"):
        run("paper", kind="c")
    with pytest.raises(UsageError, match="needs the fmpy engine"):
        run("paper", engine="in-process", kind="native")

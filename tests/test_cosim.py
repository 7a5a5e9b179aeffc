"""Co-simulation of the three FMUs in fmpy (orchestrator.cosim) against the in-process loop.

The FMUs are built once into a temporary folder; the 40 s paper scenario (corrected variant) is run once per
master and once in-process, and every test reads those runs.
"""
from __future__ import annotations

import hashlib
import json
import math
import os
import random
import shutil
import subprocess
import sys
import tempfile
import zipfile
from pathlib import Path
from xml.etree import ElementTree

import numpy as np
import pytest
from fmpy import read_model_description
from fmpy.cross_check import validate_result
from fmpy.cross_check.validate_vendor_repo import read_csv as cross_check_read_csv

from fmu_src.fmi.package import STAMP, ensure_built, fmu_digests, fmu_paths, is_current
from fmu_src.law import MPC, ControlLaw
from fmu_src.scenario import Scenario
from orchestrator.api import run
from orchestrator.cosim import FMUError, Slave, simulate
from orchestrator.results import COLUMNS, read_csv, to_array
from plant_model import UnicyclePlant
from plant_model.kinematics import unicycle_rhs

VARIANT = "corrected"
STOP, STEP = 40.0, 1e-3
N = int(round(STOP / STEP))
PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


# ----------------------------------------------------------------------------------------------- fixtures
@pytest.fixture(scope="module")
def paper(scenario) -> Scenario:
    return scenario


@pytest.fixture(scope="module")
def fmu_dir(product_fmu_dir) -> Path:
    """The three FMUs built once for the paper scenario, corrected variant."""
    return product_fmu_dir


@pytest.fixture(scope="module")
def inproc(paper):
    return run(paper, VARIANT, engine="in-process")


@pytest.fixture(scope="module")
def gs(paper, fmu_dir):
    return run(paper, VARIANT, engine="fmpy", master="gauss-seidel", fmu_dir=fmu_dir)


@pytest.fixture(scope="module")
def jacobi(paper, fmu_dir):
    return run(paper, VARIANT, engine="fmpy", master="jacobi", fmu_dir=fmu_dir)


@pytest.fixture(scope="module")
def gs_written(gs, tmp_path_factory) -> Path:
    """The Gauss-Seidel result written with Result.write (CSV, JSON, plots)."""
    return gs.write(tmp_path_factory.mktemp("written") / "paper-corrected-gs")


def fresh_copy(src: Path, dst: Path, scenario: Scenario, variant: str = VARIANT) -> Path:
    """A current copy of a build folder (rebuilt first if the sources changed meanwhile)."""
    shutil.copytree(src, dst)
    ensure_built(scenario, variant, dst)
    return dst


def vouch_for(folder: Path) -> None:
    """Make the build stamp in ``folder`` record the FMU files as they are now (a forged stamp: a real build never
    records a corrupt or misplaced FMU), so that ``simulate`` loads them instead of rebuilding them."""
    stamp = json.loads((folder / STAMP).read_text())
    stamp["fmus"] = fmu_digests(folder)
    (folder / STAMP).write_text(json.dumps(stamp))


def start_value(fmu: Path, name: str) -> str:
    """The start attribute of variable ``name`` in the FMU's modelDescription.xml."""
    with zipfile.ZipFile(fmu) as zf:
        root = ElementTree.fromstring(zf.read("modelDescription.xml"))
    for sv in root.iter("ScalarVariable"):
        if sv.get("name") == name:
            return next(iter(sv)).get("start")
    raise KeyError(name)


def euler_residual(signals: np.ndarray, scenario: Scenario, lag: int) -> float:
    """max_k |pose[k+1] - Euler(pose[k], command recorded at k - lag)| over k = lag .. N-1."""
    t = signals["time"]
    x, y, th, v, w = (signals[n] for n in ("x", "y", "theta", "v", "omega"))
    worst = 0.0
    for k in range(lag, t.size - 1):
        dx, dy, dth = unicycle_rhs(th[k], v[k - lag], w[k - lag], scenario.d1(t[k]), scenario.d2(t[k]))
        h = t[k + 1] - t[k]
        worst = max(worst, abs(x[k] + h * dx - x[k + 1]), abs(y[k] + h * dy - y[k + 1]),
                    abs(th[k] + h * dth - th[k + 1]))
    return worst


def key_tree(d):
    """The nested key structure of a summary (values dropped)."""
    return {k: key_tree(v) for k, v in d.items()} if isinstance(d, dict) else None


# ----------------------------------------------------------------------------------------------- Gauss-Seidel
def without_measurements(summary: dict) -> dict:
    """A summary without what is measured (wall and solve times) or names the engine (engine, master, FMU kind)."""
    return {k: without_measurements(v) if isinstance(v, dict) else v for k, v in summary.items()
            if not k.startswith(("wall_time", "solve_time")) and k not in ("engine", "master", "fmu_kind")}


def test_gauss_seidel_summary_equals_in_process(gs, inproc):
    """The README's promise: the same run to the last bit, so every figure is equal (not close)."""
    a, b = gs.summary, inproc.summary
    assert (a["engine"], a["master"], b["engine"]) == ("fmpy", "gauss-seidel", "in-process")
    assert a["samples"] == b["samples"] == N + 1
    assert a["stop_time"] == b["stop_time"] == STOP
    assert a["finite"] and b["finite"]
    assert a["constraints"]["satisfied"] is True and b["constraints"]["satisfied"] is True
    for key in ("settling_time_0.05", "settling_time_0.01"):
        assert a["tracking"][key] is not None and b["tracking"][key] is not None
    assert a["mpc"]["calls"] > 0
    assert without_measurements(a) == without_measurements(b)


def test_gauss_seidel_signals_equal_in_process(gs, inproc):
    """Every column equal, bit for bit (the README's "same run to the last bit"); only the measured solve time
    differs, and it is positive at the same rows (a solve at the same instants)."""
    a, b = gs.signals, inproc.signals
    assert a.dtype.names == b.dtype.names == COLUMNS
    unequal = [n for n in COLUMNS if n != "mpc_solve_time" and not np.array_equal(a[n], b[n])]
    assert unequal == [], {n: float(np.max(np.abs(a[n] - b[n]))) for n in unequal}
    np.testing.assert_array_equal(a["mpc_solve_time"] > 0, b["mpc_solve_time"] > 0)


def test_gauss_seidel_plant_applies_the_current_command(gs, paper):
    """pose[k+1] = Euler(pose[k], command of row k); with a one-step lag the identity breaks (falsifiable)."""
    assert euler_residual(gs.signals, paper, lag=0) < 1e-12
    assert euler_residual(gs.signals, paper, lag=1) > 1e-4


def test_mpc_calls_follow_the_switching_rule(gs):
    """The controller FMU's counter mpc_calls grows exactly at the switching instants t_i = i h of (18) where
    V = e'Pe (correction 5, computed here from the e columns and the design's P) is above the threshold of E_f; the
    mode column is MPC from each such instant to the next (no solve fails), feedback otherwise."""
    s, d = gs.signals, gs.design
    k = np.arange(s.size)
    instants = k % round(d.mpc["application_time"] / STEP) == 0
    e = np.column_stack([s["e1"], s["e2"], s["e3"]])
    called = instants & (np.einsum("ij,jk,ik->i", e, np.array(d.lmi["P"]), e) > d.switching["threshold"])
    np.testing.assert_array_equal(np.diff(s["mpc_calls"], prepend=0), called.astype(int))
    last_instant = np.maximum.accumulate(np.where(instants, k, 0))
    np.testing.assert_array_equal(s["mode"] == MPC, called[last_instant])
    assert s["mpc_failures"][-1] == 0 and gs.summary["mpc"]["calls"] == np.count_nonzero(called) > 0


# ----------------------------------------------------------------------------------------------- Jacobi
def test_jacobi_summary_complete(jacobi, gs):
    s = jacobi.summary
    assert s["engine"] == "fmpy" and s["master"] == "jacobi"
    assert key_tree(s) == key_tree(gs.summary)
    assert s["samples"] == N + 1 and s["stop_time"] == STOP and s["step_size"] == STEP
    assert s["finite"] is True
    assert s["constraints"]["satisfied"] is True
    assert all(s["constraints"][k]["violations"] == 0 for k in ("x", "y", "v", "omega"))
    assert s["tracking"]["settling_time_0.05"] is not None and s["tracking"]["settling_time_0.01"] is not None
    assert s["mpc"]["failures"] == 0
    assert s["wall_time_s"] > 0


def test_jacobi_plant_applies_each_command_one_step_late(jacobi, paper):
    """Jacobi: pose[k+1] = Euler(pose[k], command recorded at k-1); the first step uses the controller's start
    output (0, 0), so pose[1] = pose[0]; the Gauss-Seidel identity (lag 0) does not hold."""
    sig = jacobi.signals
    assert euler_residual(sig, paper, lag=1) < 1e-12
    assert euler_residual(sig, paper, lag=0) > 1e-4
    for n in ("x", "y", "theta"):
        assert sig[n][1] == sig[n][0], n
    assert (sig["x"][0], sig["y"][0], sig["theta"][0]) == paper.pose0


def test_jacobi_controller_sees_the_current_pose(jacobi):
    """Only the plant lags: row k's errors are those of row k's pose and reference (e1 = theta_d - theta)."""
    sig = jacobi.signals
    e1 = sig["theta_d"] - sig["theta"]
    e1 = (e1 + math.pi) % (2 * math.pi) - math.pi
    assert np.max(np.abs(e1 - sig["e1"])) < 1e-12


def test_jacobi_is_the_loop_with_each_command_one_step_late(jacobi, paper):
    """The Jacobi master is the in-process loop with one change, written out here: the plant steps with the previous
    command (the controller's start output (0, 0) first), the reference sampled where the reference FMU is (t_(k-1)
    + h).  That loop gives the Jacobi run, every column, to the last bit."""
    law, ref = ControlLaw(jacobi.design), paper.reference()
    plant = UnicyclePlant(paper.pose0, paper.d1, paper.d2)
    rows, previous = [], (0.0, 0.0)
    for k in range(N + 1):
        t = k * STEP
        r = ref.sample(t if k == 0 else (k - 1) * STEP + STEP)
        pose, rv = plant.pose, (r.x, r.y, r.theta, r.v, r.omega)
        v, w, diag = law.step(t, pose, rv, STEP)
        rows.append((t, *pose, *rv, v, w, *diag.values()))
        if k < N:
            plant.step(t, STEP, *previous)
        previous = (v, w)
    mine, sig = to_array(rows), jacobi.signals
    unequal = [n for n in COLUMNS if n != "mpc_solve_time" and not np.array_equal(mine[n], sig[n])]
    assert unequal == [], {n: float(np.max(np.abs(mine[n] - sig[n]))) for n in unequal}


def test_jacobi_differs_from_gauss_seidel_but_converges_alike(jacobi, gs):
    """The lag excites the sliding mode in the first tens of ms (a larger max |v|, predictor misses); the loop then
    settles within 50 ms of the Gauss-Seidel run's times, to a final error within 1e-5 of it."""
    a, b = jacobi.summary, gs.summary
    assert np.max(np.abs(jacobi.signals["v"] - gs.signals["v"])) > 1e-3
    assert np.max(np.abs(jacobi.signals["x"] - gs.signals["x"])) > 1e-4
    np.testing.assert_array_equal(jacobi.signals["x_d"], gs.signals["x_d"])  # the reference is not in the loop
    for key in ("settling_time_0.05", "settling_time_0.01"):
        assert abs(a["tracking"][key] - b["tracking"][key]) < 0.05, key
    assert abs(a["tracking"]["final_error_norm"] - b["tracking"]["final_error_norm"]) < 1e-5
    assert a["tracking"]["max_error_norm_last_10s"] < 1e-3
    assert a["actuation"]["max_abs_v"] > b["actuation"]["max_abs_v"]
    assert a["predictor"]["inclusion_rate"] < 1.0 == b["predictor"]["inclusion_rate"]
    assert a["mpc"]["calls"] == b["mpc"]["calls"]


# ----------------------------------------------------------------------------------------------- results.csv
def test_results_csv_header(gs_written):
    first = (gs_written / "results.csv").read_text().split("\n", 1)[0]
    fields = first.split(",")
    assert first.startswith('"time",')
    assert all(f.startswith('"') and f.endswith('"') and f.count('"') == 2 for f in fields), first
    assert tuple(f.strip('"') for f in fields) == COLUMNS
    assert " " not in first and ";" not in first


def test_results_csv_passes_fmpy_cross_check_validation(gs_written, fmu_dir):
    path = gs_written / "results.csv"
    controller_vars = [v.name for v in read_model_description(str(fmu_dir / "UnicycleController.fmu")).modelVariables]
    # the cross-check reader: time increasing, every column a variable of the (controller) FMU
    result = cross_check_read_csv(str(path), variable_names=controller_vars)
    reference = cross_check_read_csv(str(path))
    assert result.dtype.names == COLUMNS and result.size == N + 1
    assert validate_result(result=result, reference=reference, t_start=0.0, t_stop=STOP) is None
    # the validator is not vacuous: a shifted signal fails it
    shifted = result.copy()
    shifted["x"] += 1.0
    problem = validate_result(result=shifted, reference=reference, t_start=0.0, t_stop=STOP)
    assert problem is not None and '"x"' in problem


def test_results_csv_round_trip(gs_written, gs):
    back = read_csv(gs_written / "results.csv")
    assert back.dtype.names == COLUMNS
    for n in COLUMNS:
        np.testing.assert_array_equal(back[n], gs.signals[n], err_msg=n)


# ----------------------------------------------------------------------------------------------- Result.write
def test_written_files(gs_written, gs):
    names = {"summary.json", "results.csv", "design.json", "fig1_trajectory.png", "fig2_commands.png",
             "error_norm.png"}
    assert set(gs.files) == names
    # and the marker: a folder this tool wrote (and may replace)
    assert {p.name for p in gs_written.iterdir()} == names | {".unicycle-cosim"}
    assert json.loads((gs_written / "summary.json").read_text()) == json.loads(json.dumps(gs.summary))
    assert not list(gs_written.parent.glob(f".{gs_written.name}.partial-*"))


@pytest.mark.parametrize("name", ["fig1_trajectory.png", "fig2_commands.png", "error_norm.png"])
def test_plots_are_valid_png_with_content(gs_written, name):
    import matplotlib.image

    path = gs_written / name
    assert path.read_bytes()[:8] == PNG_SIGNATURE
    img = matplotlib.image.imread(path)
    assert img.ndim == 3 and img.shape[0] > 200 and img.shape[1] > 200
    assert float(img.std()) > 0.05
    colours = np.unique(img.reshape(-1, img.shape[2]), axis=0)
    assert len(colours) > 20


# ----------------------------------------------------------------------------------------------- staleness
def _mtimes(folder: Path) -> dict:
    return {p.name: p.stat().st_mtime_ns for p in sorted(folder.iterdir())}


def _age(folder: Path) -> None:
    for p in folder.iterdir():
        os.utime(p, ns=(10**18, 10**18))


def test_ensure_built_does_not_rebuild_when_current(fmu_dir, paper, tmp_path):
    d = fresh_copy(fmu_dir, tmp_path / "fmus", paper)
    _age(d)
    before = _mtimes(d)
    assert is_current(paper, VARIANT, d)
    paths = ensure_built(paper, VARIANT, d)
    assert _mtimes(d) == before
    assert paths == fmu_paths(d) and set(paths) == {"UnicycleReference", "UnicycleController", "UnicyclePlant"}


def test_ensure_built_rebuilds_when_the_scenario_changes(fmu_dir, paper, tmp_path):
    d = fresh_copy(fmu_dir, tmp_path / "fmus", paper)
    _age(d)
    before = _mtimes(d)
    moved = paper.replace(initial={"pose": [1.2, -0.4, 0.3]})
    assert not is_current(moved, VARIANT, d)
    ensure_built(moved, VARIANT, d)
    after = _mtimes(d)
    assert all(after[n] != before[n] for n in before), (before, after)
    assert is_current(moved, VARIANT, d) and not is_current(paper, VARIANT, d)
    stamp = json.loads((d / STAMP).read_text())
    assert stamp["scenario"]["initial"]["pose"] == [1.2, -0.4, 0.3] and stamp["variant"] == VARIANT
    assert float(start_value(d / "UnicyclePlant.fmu", "x0")) == 1.2
    assert float(start_value(d / "UnicyclePlant.fmu", "theta0")) == 0.3


def test_ensure_built_rebuilds_when_the_variant_changes(fmu_dir, paper, tmp_path):
    d = fresh_copy(fmu_dir, tmp_path / "fmus", paper)
    _age(d)
    assert start_value(d / "UnicycleController.fmu", "variant") == VARIANT
    assert not is_current(paper, "paper", d)
    ensure_built(paper, "paper", d)
    assert (d / "UnicycleController.fmu").stat().st_mtime_ns != 10**18
    assert json.loads((d / STAMP).read_text())["variant"] == "paper"
    assert start_value(d / "UnicycleController.fmu", "variant") == "paper"
    assert is_current(paper, "paper", d) and not is_current(paper, VARIANT, d)


def test_the_stamp_records_each_fmu_and_a_changed_one_is_stale(fmu_dir, paper, tmp_path):
    """The stamp holds the SHA-256 of each FMU file; a corrupt or swapped FMU makes the folder stale and
    ``ensure_built`` rebuilds it (the same content again)."""
    d = fresh_copy(fmu_dir, tmp_path / "fmus", paper)
    recorded = json.loads((d / STAMP).read_text())["fmus"]
    assert recorded == {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in fmu_paths(d).values()}
    for change in (_corrupt, lambda p: shutil.copyfile(d / "UnicycleReference.fmu", p)):
        change(d / "UnicyclePlant.fmu")
        assert not is_current(paper, VARIANT, d)
        ensure_built(paper, VARIANT, d)
        assert is_current(paper, VARIANT, d) and fmu_digests(d) == recorded


def test_ensure_built_rebuilds_a_missing_fmu(fmu_dir, paper, tmp_path):
    d = fresh_copy(fmu_dir, tmp_path / "fmus", paper)
    (d / "UnicyclePlant.fmu").unlink()
    assert not is_current(paper, VARIANT, d)
    ensure_built(paper, VARIANT, d)
    assert zipfile.ZipFile(d / "UnicyclePlant.fmu").testzip() is None
    assert is_current(paper, VARIANT, d)


# ----------------------------------------------------------------------------------------------- FMU errors
def _corrupt(path: Path) -> None:
    path.write_bytes(random.Random(1234).randbytes(4096))


def test_corrupt_fmu_raises_fmu_error(fmu_dir, paper, tmp_path, monkeypatch):
    scratch = tmp_path / "scratch"
    scratch.mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(scratch))
    d = fresh_copy(fmu_dir, tmp_path / "fmus", paper)
    _corrupt(d / "UnicyclePlant.fmu")
    vouch_for(d)
    with pytest.raises(FMUError) as info:
        simulate(paper, VARIANT, 0.01, STEP, fmu_dir=d)
    msg = str(info.value)
    assert msg.startswith("plant: cannot read ") and "UnicyclePlant.fmu" in msg and "zip" in msg, msg
    assert "\n" not in msg
    assert (d / "UnicyclePlant.fmu").read_bytes() == random.Random(1234).randbytes(4096)  # not rebuilt
    assert list(scratch.iterdir()) == []  # the extraction folder (default: in the temporary folder) is removed


def test_corrupt_fmu_through_the_api(fmu_dir, paper, tmp_path):
    d = fresh_copy(fmu_dir, tmp_path / "fmus", paper)
    _corrupt(d / "UnicycleController.fmu")
    vouch_for(d)
    with pytest.raises(FMUError, match=r"^controller: cannot read .*UnicycleController\.fmu"):
        run(paper, VARIANT, engine="fmpy", stop_time=0.01, fmu_dir=d)


def test_the_fmus_load_from_a_scratch_folder_beside_results_with_any_name(fmu_dir, tmp_path):
    """The FMUs load from a scratch folder beside results whose path holds @, + or a non-ASCII letter (fmpy
    escapes them in the resource URI, which pythonfmu 0.7.0 alone does not decode: the shim does; a child process,
    so that a regression shows as a crash there), and nothing is left there or in the temporary folder (the signal
    tests see the folder appear beside the results)."""
    odd = tmp_path / "results@host+\u00e4"
    odd.mkdir()
    tmp = tmp_path / "tmp"
    tmp.mkdir()
    code = ("import sys; from fmu_src.scenario import Scenario; from orchestrator.cosim import simulate; "
            f"s, _ = simulate(Scenario.preset('paper'), {VARIANT!r}, 0.01, {STEP!r}, fmu_dir=sys.argv[1], "
            "scratch_beside=sys.argv[2]); print(s.size)")
    proc = subprocess.run([sys.executable, "-c", code, str(fmu_dir), str(odd / "res")], capture_output=True,
                          text=True, timeout=300, env=dict(os.environ, TMPDIR=str(tmp)))
    assert proc.returncode == 0 and proc.stdout.split() == ["11"], proc.stderr[-2000:]
    assert list(odd.iterdir()) == [] and list(tmp.iterdir()) == []


def test_missing_fmu_raises_fmu_error(tmp_path):
    missing = tmp_path / "nowhere" / "UnicyclePlant.fmu"
    with pytest.raises(FMUError) as info:
        Slave(missing, "plant", tmp_path)
    assert str(info.value) == f"plant: FMU not found: {missing}"


def test_wrong_fmu_in_a_slot_names_the_missing_variables(fmu_dir, paper, tmp_path):
    """The reference FMU put where the plant is expected: no inputs v / outputs x, y, theta."""
    d = fresh_copy(fmu_dir, tmp_path / "fmus", paper)
    shutil.copyfile(d / "UnicycleReference.fmu", d / "UnicyclePlant.fmu")
    vouch_for(d)
    with pytest.raises(FMUError, match=r"^plant: the FMU has no variable\(s\) v\b"):
        simulate(paper, VARIANT, 0.01, STEP, fmu_dir=d)


# FMU errors after loading: the status of fmi2DoStep / fmi2Set* and the FMU's own log text.
@pytest.fixture
def plant_slave(fmu_dir, tmp_path):
    """An initialised plant FMU instance driven through orchestrator.cosim.Slave."""
    s = Slave(fmu_dir / "UnicyclePlant.fmu", "plant", tmp_path)
    s.start(0.0)
    yield s
    try:
        s.close()
    except Exception:  # the instance may be in error state
        pass


def test_do_step_error_is_fmu_error_with_the_fmu_message(plant_slave):
    """A rejected fmi2DoStep (time does not continue the previous step) must raise FMUError carrying the FMU's
    message.  At HEAD fmpy's wrapper raises fmpy.fmi1.FMICallException first ("fmi2DoStep failed with status 3
    (error).") so Slave.step's FMUError branch is never reached."""
    with pytest.raises(FMUError, match="does not continue the previous step"):
        plant_slave.step(5.0, STEP)


def test_fmu_log_text_reaches_the_error_message(plant_slave):
    """Slave.call wraps the failure, but the FMU's log must hold the message text.  At HEAD the shim passes the
    text as a %s argument and the plain ctypes logger records only the format: "[logStatusError] %s"."""
    with pytest.raises(FMUError) as info:
        plant_slave.call("fmi2DoStep", plant_slave.fmu.doStep, 5.0, STEP)
    assert "does not continue the previous step" in str(info.value), str(info.value)


def test_rejected_input_is_fmu_error(plant_slave):
    """A non-finite input rejected by fmi2SetReal must raise FMUError naming the input; at HEAD Port.set lets
    fmpy's FMICallException ("fmi2SetReal failed with status 3 (error).") through."""
    port = plant_slave.port(("v", "omega"), "in")
    port.bind()
    with pytest.raises(FMUError, match="'v' = nan"):
        port.set([float("nan"), 0.0])

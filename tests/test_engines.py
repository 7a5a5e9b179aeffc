"""The closed loop in engines other than the orchestrator, each compared with the orchestrator's own master on the
40 s paper scenario (corrected variant), figures from ``orchestrator.summary`` applied to the engine's signals:

* the C loop master ``tests/host/fmi2_loop.c`` (three FMUs dlopen-ed, ``env -i``) and the container FMU
  ``UnicycleLoop.fmu`` in fmpy: equal to the Gauss-Seidel run, to the last bit;
* libcosim (libcosimpy) from ``OspSystemStructure.xml`` and from ``UnicycleLoop.ssp``: the Jacobi master; every
  difference from the orchestrator's Jacobi run is explained with numbers (``test_libcosim_from_the_osp_file``);
* ``fmpy.ssp.simulate_ssp`` on ``UnicycleLoop.ssp``: it runs, but it is not the Jacobi master; the test shows
  why, with numbers.

One 40 s run per engine, each a session fixture.  ``mpc_solve_time`` is a measured wall time: it is compared by
where it is positive, never by value.
"""
from __future__ import annotations

import re
import shutil
import zipfile

import numpy as np
import pytest
from c_loop import compile_loop, run_loop
from engines import CONTROLLER_COLUMNS, WALL_TIME, align, flat, jacobi_on, libcosim_run, max_differences

from fmu_src.interface import OUTPUTS, REFERENCE
from orchestrator import cosim
from orchestrator.results import COLUMNS, read_csv
from orchestrator.summary import summarise

STOP, DT = 40.0, 1e-3
N = round(STOP / DT)


# ----------------------------------------------------------------------------------------------- fixtures
@pytest.fixture(scope="session")
def gauss_seidel(scenario, product_fmu_dir) -> np.ndarray:
    return cosim.simulate(scenario, "corrected", STOP, DT, master="gauss-seidel", fmu_dir=product_fmu_dir)[0]


@pytest.fixture(scope="session")
def jacobi(scenario, product_fmu_dir) -> np.ndarray:
    return cosim.simulate(scenario, "corrected", STOP, DT, master="jacobi", fmu_dir=product_fmu_dir)[0]


@pytest.fixture(scope="session")
def osp_run(product_fmu_dir) -> np.ndarray:
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level

    log_output_level(CosimLogLevel.ERROR)
    return libcosim_run(CosimExecution.from_osp_config_file(str(product_fmu_dir / "OspSystemStructure.xml")), N, DT)


def summary(signals, scenario) -> dict:
    return flat(summarise(signals, scenario, "corrected", "engine", 0.0, DT))


def assert_same_solve_instants(got, ref) -> None:
    """The measured solve time is positive at the same rows (an MPC solve at the same instants)."""
    assert np.array_equal(got[WALL_TIME] > 0, ref[WALL_TIME] > 0)


# ----------------------------------------------------------------------------------------------- Gauss-Seidel
def test_c_loop_master_equals_gauss_seidel(tmp_path, fmu_dirs, gauss_seidel, scenario):
    exe = compile_loop(tmp_path)
    proc = run_loop(exe, fmu_dirs, N, DT, tmp_path / "loop.csv")
    assert proc.returncode == 0, proc.stderr[-2000:]
    got = read_csv(tmp_path / "loop.csv")
    assert got.dtype.names == COLUMNS and got.shape == gauss_seidel.shape == (N + 1,)
    diff = max_differences(got, gauss_seidel)  # the same calls with the same libm: the same doubles
    assert max(diff.values()) == 0.0, {k: v for k, v in diff.items() if v > 0.0}
    assert_same_solve_instants(got, gauss_seidel)
    assert summary(got, scenario) == summary(gauss_seidel, scenario)


@pytest.fixture(scope="session")
def container_run(product_fmu_dir) -> np.ndarray:
    """The container FMU in fmpy for N + 1 steps (module docstring of tests/engines.py), aligned."""
    from fmpy import simulate_fmu

    names = [name for _, name in OUTPUTS]
    res = simulate_fmu(str(product_fmu_dir / "UnicycleLoop.fmu"), stop_time=(N + 1) * DT, step_size=DT,
                       output_interval=DT, output=names)
    assert len(res) == N + 2 and abs(res["time"][-1] - (N + 1) * DT) < 1e-9
    return align(np.arange(N + 2) * DT, res)


def test_container_fmu_in_fmpy_equals_gauss_seidel(container_run, gauss_seidel, scenario):
    columns = ("time", *(name for _, name in OUTPUTS))
    diff = max_differences(container_run, gauss_seidel, columns)  # the same calls on the same FMUs: the same doubles
    assert max(diff.values()) == 0.0, {k: v for k, v in diff.items() if v > 0.0}
    assert_same_solve_instants(container_run, gauss_seidel)
    # the summary needs only the container's outputs (the columns it has not, u0_1 ... z_upper_3, are 0 in both)
    both = gauss_seidel.copy()
    for name in set(COLUMNS) - set(columns):
        both[name] = 0
    assert summary(container_run, scenario) == summary(both, scenario)


def test_container_fmu_passes_check_in_every_host(product_fmu_dir):
    from orchestrator.check.compliance import check_matrix
    from orchestrator.check.outcome import FAIL, SKIP

    report = check_matrix(product_fmu_dir / "UnicycleLoop.fmu", hosts=True)
    assert report.problems == []
    assert {n for n, o in report.outcomes.items() if o.status == SKIP} == {"state round trip", "bad-input refusal"}
    assert report.outcomes["state round trip"].messages == [
        "not run: the FMU does not declare canGetAndSetFMUstate (optional in FMI 2.0)"]
    assert report.outcomes["bad-input refusal"].messages == ["not run: the FMU has no Real input"]
    assert not [o for o in report.outcomes.values() if o.status == FAIL]


# ----------------------------------------------------------------------------------------------- libcosim
def reference_on(fmu_dir, times) -> np.ndarray:
    """The reference FMU's outputs in fmpy after initialisation and after each ``fmi2DoStep(times[k],
    times[k + 1] - times[k])``."""
    from fmpy import read_model_description
    from fmpy.fmi2 import FMU2Slave

    md = read_model_description(str(fmu_dir))
    vrs = [next(v.valueReference for v in md.modelVariables if v.name == n) for n in REFERENCE]
    fmu = FMU2Slave(guid=md.guid, unzipDirectory=str(fmu_dir), modelIdentifier=md.coSimulation.modelIdentifier,
                    instanceName="clock")
    fmu.instantiate()
    fmu.setupExperiment(startTime=0.0)
    fmu.enterInitializationMode()
    fmu.exitInitializationMode()
    rows = [fmu.getReal(vrs)]
    for t, h in zip(times[:-1], np.diff(times)):
        fmu.doStep(t, h)
        rows.append(fmu.getReal(vrs))
    fmu.terminate()
    fmu.freeInstance()
    return np.array(rows)


def test_libcosim_from_the_osp_file(osp_run, jacobi, scenario, fmu_dirs, product_fmu_dir, tmp_path):
    """libcosim is the Jacobi master, on a clock of integer nanoseconds: it calls ``fmi2DoStep(t_k, h_k)`` with
    t_k = (k * 10^6 ns) / 10^9 and h_k = t_(k+1) - t_k.  The orchestrator's own Jacobi master stepped on that clock
    (``engines.jacobi_on``) gives libcosim's run to the last bit, every column.  On the orchestrator's clock
    (t_k = k * 0.001, h = 0.001) the times differ in the last bit at 5,346 of the 40,001 points, so the reference
    differs by at most 2e-14 (the reference FMU stepped on libcosim's clock gives exactly libcosim's reference) and
    the first 40 rows agree to 1e-12; the MPC instants are the same; while the MPC is in charge the Jacobi loop's
    sliding mode (its pose a step late) chatters, which lets those differences grow, until the state feedback
    contracts them (the largest difference of each later window smaller, by over 10^6 in the last 20 s); the
    tracking figures are then equal (to 1e-9 relative where a float), a settling time to within its 1 ms step."""
    k = np.arange(N + 2)
    clock = k * 1_000_000 / 1e9
    paths = {name: product_fmu_dir / f"{name}.fmu" for name in fmu_dirs}
    on_its_clock = jacobi_on(paths, clock, tmp_path)
    assert {n: d for n, d in max_differences(on_its_clock, osp_run).items() if n != "time"} == {
        n: 0.0 for n in COLUMNS[1:] if n != WALL_TIME}
    # a fact of IEEE-754 arithmetic on the two clocks, no figure of the product: the docstring and the README quote it
    assert np.count_nonzero(clock[:N + 1] != k[:N + 1] * DT) == 5346
    assert np.array_equal(reference_on(fmu_dirs["UnicycleReference"], clock[:2000]),
                          np.column_stack([osp_run[n][:2000] for n in REFERENCE]))
    assert max(max_differences(osp_run, jacobi, REFERENCE).values()) <= 2e-14
    assert max(max_differences(osp_run[:40], jacobi[:40]).values()) <= 1e-12
    for name in ("mode", "mpc_calls", "mpc_failures"):
        assert np.array_equal(osp_run[name], jacobi[name])
    assert_same_solve_instants(osp_run, jacobi)
    state = ("x", "y", "theta", *CONTROLLER_COLUMNS[:5])
    t = jacobi["time"]
    windows = [max(max_differences(osp_run[(t >= a) & (t < b)], jacobi[(t >= a) & (t < b)], state).values())
               for a, b in ((0.0, 10.0), (10.0, 20.0), (20.0, 40.1))]
    assert windows[0] > windows[1] > windows[2] and windows[2] < 1e-6 * windows[0]  # the state feedback contracts
    got, ref = summary(osp_run, scenario), summary(jacobi, scenario)
    for key in ("constraints.satisfied", "tracking.tracked", "mpc.calls", "mpc.failures", "mpc.last_mpc_time"):
        assert got[key] == ref[key], key
    for key in ("tracking.settling_time_0.05", "tracking.settling_time_0.01"):  # a crossing may move by one step
        assert abs(got[key] - ref[key]) <= DT * (1 + 1e-9), key
    for key in ("tracking.final_error_norm", "tracking.final_position_error", "tracking.max_error_norm_last_10s",
                "actuation.rms_step_change_omega_last_10s"):
        assert got[key] == pytest.approx(ref[key], rel=1e-9), key


def test_libcosim_from_the_ssp_file_equals_the_osp_file(product_fmu_dir, osp_run):
    from libcosimpy.CosimExecution import CosimExecution

    ssp = libcosim_run(CosimExecution.from_ssp_file(str(product_fmu_dir / "UnicycleLoop.ssp")), N, DT)
    assert max(max_differences(ssp, osp_run).values()) == 0.0
    assert_same_solve_instants(ssp, osp_run)


def test_libcosim_applies_the_files_parameter_values(product_fmu_dir, tmp_path):
    """The parameter values in the SSP (SSV bindings) and the OSP file (initial values) are the ones libcosim
    uses: a changed x0 is the pose the controller is given at t_0."""
    from libcosimpy.CosimExecution import CosimExecution

    folder = tmp_path / "fmus"
    shutil.copytree(product_fmu_dir, folder)
    osp = folder / "OspSystemStructure.xml"
    osp.write_text(re.sub(r'(<InitialValue variable="x0">\s*<Real value=")1.5"', r'\g<1>0.25"', osp.read_text()))
    ssp = folder / "UnicycleLoop.ssp"
    with zipfile.ZipFile(product_fmu_dir / "UnicycleLoop.ssp") as zin, zipfile.ZipFile(ssp, "w") as zout:
        for name in zin.namelist():
            data = zin.read(name)
            if name == "SystemStructure.ssd":
                data = re.sub(rb'(<ssv:Parameter name="x0">\s*<ssv:Real value=")1.5"', rb'\g<1>0.75"', data)
            zout.writestr(name, data)
    assert osp.read_text().count('"0.25"') == 1 and b'"0.75"' in zipfile.ZipFile(ssp).read("SystemStructure.ssd")
    for execution, x0 in ((CosimExecution.from_osp_config_file(str(osp)), 0.25),
                          (CosimExecution.from_ssp_file(str(ssp)), 0.75)):
        first = libcosim_run(execution, 2, DT)
        assert first["x"][0] == x0 and first["y"][0] == 1.5


# ----------------------------------------------------------------------------------------------- fmpy.ssp
def test_fmpy_simulate_ssp_runs_the_package_but_is_not_the_jacobi_master(product_fmu_dir, jacobi, scenario,
                                                                         designs):
    """fmpy 0.3.32's ``simulate_ssp`` loads and runs UnicycleLoop.ssp (wiring and parameters as in the SSD) with
    a parallel master, but not the orchestrator's Jacobi run: (1) it starts every connector at 0.0 instead of the
    FMUs' initial outputs, so the controller's first step sees pose (0, 0, 0) and a zero reference, e = 0, and
    commands v = omega = 0 (the Jacobi run: e(0) of the design and a non-zero command); (2) it advances time by
    adding the step (``time += step_size``), so t_k drifts from k * h (by up to 1.6e-11) and its loop ``while time <
    stop_time`` makes 40,001 steps, the last from 39.99999999999748 s; (3) it applies no parameter binding of the
    SSD (only a ``parameter_set`` argument), harmless here since the bindings hold the FMUs' own start values.
    Through (1) the sliding variable starts from e(0) = 0, the first commands saturate and x leaves the workspace
    early on (measured: up to 1.825 > 1.6, from 0.065 s); the MPC catches it up and the loop tracks, later than the
    Jacobi run, to the same final error."""
    from fmpy.ssp.simulation import simulate_ssp

    res = simulate_ssp(str(product_fmu_dir / "UnicycleLoop.ssp"), stop_time=STOP, step_size=DT)
    assert len(res) == N + 1 and res["time"][-1] == pytest.approx(STOP, abs=1e-11) and res["time"][-1] < STOP
    assert 1e-12 < np.max(np.abs(res["time"] - np.arange(N + 1) * DT)) < 5e-11
    # (1): the first step from zero inputs
    assert res["controller.v"][0] == 0.0 and res["controller.omega"][0] == 0.0 and res["controller.e1"][0] == 0.0
    assert jacobi["e1"][0] == designs["corrected"].e0[0] != 0.0 and jacobi["v"][0] != 0.0
    # the wiring: after each step every input connector holds its source's output
    for source, target in (("plant.x", "controller.x"), ("reference.x_d", "controller.x_d"),
                           ("controller.v", "plant.v"), ("controller.omega", "plant.omega")):
        assert np.array_equal(res[source], res[target])
    # the orchestrator's layout: the controller's inputs given at step k (zeros at k = 0) and its outputs
    rows = np.zeros(N + 1, dtype=jacobi.dtype)
    rows["time"] = np.arange(N + 1) * DT
    for name in COLUMNS[1:]:
        column = res[f"controller.{name}"].astype(float)
        rows[name] = column if name in CONTROLLER_COLUMNS else np.concatenate([[0.0], column[:-1]])
    got, ref = summary(rows, scenario), summary(jacobi, scenario)
    # the wrong first step (e(0) = 0 taken for the sliding variable's start) saturates v and drives x out of the
    # workspace, only in that transient: every violation comes before the MPC hands over to the state feedback
    assert ref["constraints.satisfied"] and not got["constraints.satisfied"]
    for name, (lo, hi) in (("x", scenario.x_set), ("y", scenario.y_set)):  # counted here from the rows
        assert got[f"constraints.{name}.violations"] == np.count_nonzero((rows[name] < lo) | (rows[name] > hi))
    assert got["constraints.x.violations"] > 0 and got["constraints.y.violations"] == 0
    assert rows["time"][np.abs(rows["x"]) > scenario.x_set[1]].max() < got["mpc.last_mpc_time"]
    assert got["actuation.saturated_fraction_v"] > ref["actuation.saturated_fraction_v"]
    # it recovers and tracks, no earlier than the Jacobi run, to the same end; each settling time is where the
    # run's own error norm goes below its threshold for good
    assert got["tracking.tracked"] and ref["tracking.tracked"]
    err = np.sqrt(rows["e1"] ** 2 + rows["e2"] ** 2 + rows["e3"] ** 2)
    for threshold in (0.05, 0.01):
        key = f"tracking.settling_time_{threshold:g}"
        after = rows["time"] >= got[key] - DT / 2
        assert np.all(err[after] < threshold) and err[~after][-1] >= threshold, key
        assert got[key] >= ref[key], key
    assert got["tracking.final_error_norm"] == pytest.approx(ref["tracking.final_error_norm"], rel=1e-9)

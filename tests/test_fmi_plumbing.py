"""Tests of the shared FMI plumbing (fmu_src.fmi) with the dummy casadi model."""
from __future__ import annotations

import ctypes
import json
import math
import subprocess
import sys
import zipfile
from pathlib import Path
from xml.etree import ElementTree

import numpy as np
import pytest
from conftest import STATE_HEADER as HEADER, fmi2_callbacks, frame_state, tamper_state
from fmpy import read_model_description
from fmpy.fmi2 import FMU2Slave, fmi2Real, fmi2ValueReference
from fmpy.validation import validate_fmu

from orchestrator.check.hosts import empty_environment
from fmu_src.fmi import build
from fmu_src.fmi.model_description import validate_xsd

TESTS = Path(__file__).resolve().parent
DUMMY = TESTS / "fmus" / "dummy_model.py"
# value references of the dummy model (table order)
K, X0, U, W, Y, V, AREA, N = range(8)
DT = 1e-3


class Instance:
    """An FMPy instance of the dummy FMU that records log messages and raw statuses."""

    def __init__(self, fmu_dir: Path, name: str = "inst", logging_on: bool = False):
        self.md = read_model_description(str(fmu_dir))
        self.messages: list[tuple[int, str]] = []
        self.callbacks = fmi2_callbacks(self._log)
        self.fmu = FMU2Slave(guid=self.md.guid, unzipDirectory=str(fmu_dir),
                             modelIdentifier=self.md.coSimulation.modelIdentifier, instanceName=name)
        self.fmu.instantiate(callbacks=self.callbacks, loggingOn=logging_on)
        self.c = self.fmu.component
        self.t = 0.0

    def _log(self, env, name, status, category, message):
        self.messages.append((status, message.decode()))

    def init(self, **values):
        self.fmu.setupExperiment(startTime=0.0)
        self.fmu.enterInitializationMode()
        for name, value in values.items():
            self.fmu.setReal([self.vr(name)], [value])
        self.fmu.exitInitializationMode()
        self.t = 0.0
        return self

    def vr(self, name: str) -> int:
        return next(v.valueReference for v in self.md.modelVariables if v.name == name)

    def set_raw(self, vr: int, value: float) -> int:
        return self.fmu.dll.fmi2SetReal(self.c, (fmi2ValueReference * 1)(vr), ctypes.c_size_t(1),
                                        (fmi2Real * 1)(value))

    def step_raw(self, t: float, h: float) -> int:
        return self.fmu.dll.fmi2DoStep(self.c, fmi2Real(t), fmi2Real(h), 1)

    def run(self, n: int, u=None, w=None) -> np.ndarray:
        """Do ``n`` steps (optionally setting inputs first); return rows (y, v, area, n)."""
        rows = []
        for _ in range(n):
            if u is not None:
                self.fmu.setReal([U, W], [u, w])
            self.fmu.doStep(self.t, DT)
            self.t += DT
            rows.append(self.fmu.getReal([Y, V, AREA]) + [float(self.fmu.getInteger([N])[0])])
        return np.array(rows)

    def free(self):
        self.fmu.terminate()
        self.fmu.freeInstance()


# ----------------------------------------------------------------- the build
def test_archive_layout(dummy_fmu):
    names = set(zipfile.ZipFile(dummy_fmu).namelist())
    assert {"binaries/linux64/DummyModel.so", "binaries/linux64/DummyModel_pythonfmu.so",
            "resources/fmu_environment.json", "resources/dummy_model.py", "resources/slavemodule.txt",
            "resources/fmu_src/fmi/slave.py", "resources/unicycle_fmu_boot.py"} <= names
    assert not any(n.startswith("binaries/win64") for n in names)
    assert not any("__pycache__" in n for n in names)


def test_inner_binary_names_libpython(dummy_fmu_dir):
    inner = dummy_fmu_dir / "binaries" / "linux64" / "DummyModel_pythonfmu.so"
    needed = subprocess.run([build._patchelf(), "--print-needed", str(inner)], capture_output=True,
                            text=True, check=True).stdout.split()
    assert build.libpython_path().name in needed


def test_validate_fmu_reports_nothing(dummy_fmu):
    assert validate_fmu(str(dummy_fmu)) == []


def test_xsd_validation(dummy_fmu):
    assert validate_xsd(zipfile.ZipFile(dummy_fmu).read("modelDescription.xml")) == []


def test_fmu_manipulation_toolbox_check(dummy_fmu):
    pytest.importorskip("fmu_manipulation_toolbox")
    exe = Path(sys.executable).with_name("fmutool")
    proc = subprocess.run([str(exe), "-input", str(dummy_fmu), "-check"], capture_output=True, text=True,
                          timeout=300)
    out = proc.stdout + proc.stderr
    assert "compliant with FMI-2.0" in out and "No semantic error" in out, out


def test_model_description_content(dummy_fmu):
    root = ElementTree.fromstring(zipfile.ZipFile(dummy_fmu).read("modelDescription.xml"))
    assert root.get("generationDateAndTime") is None
    units = {u.get("name"): u.find("BaseUnit").attrib for u in root.iter("Unit")}
    assert units["m"] == {"m": "1"} and units["rad/s"] == {"rad": "1", "s": "-1"}
    svs = root.find("ModelVariables").findall("ScalarVariable")
    assert all(sv.get("description") for sv in svs)
    by_name = {sv.get("name"): sv for sv in svs}
    assert by_name["u"].find("Real").get("start") == "0.0"
    assert by_name["u"].find("Real").get("declaredType") == "Position"
    assert by_name["y"].find("Real").get("start") is None  # initial="calculated"
    ms = root.find("ModelStructure")
    outputs = {u.get("index"): u.get("dependencies") for u in ms.find("Outputs")}
    assert outputs == {"5": "", "6": "4", "7": "", "8": ""}  # v = w feeds through
    initial = [u.get("index") for u in ms.find("InitialUnknowns")]
    assert initial == ["5", "6", "7", "8"]
    cs = root.find("CoSimulation")
    assert cs.get("canGetAndSetFMUstate") == "true" and cs.get("canSerializeFMUstate") == "true"


def test_guid_is_content_derived(dummy_fmu, tmp_path):
    again = build.build_fmu(DUMMY, tmp_path / "a")
    changed = build.build_fmu(DUMMY, tmp_path / "b", start_values={"k": 3.0})
    guid = read_model_description(str(dummy_fmu)).guid
    assert read_model_description(str(again)).guid == guid
    assert again.read_bytes() == dummy_fmu.read_bytes()  # the whole archive is reproducible
    assert read_model_description(str(changed)).guid != guid
    md = read_model_description(str(changed))
    assert next(v.start for v in md.modelVariables if v.name == "k") == "3.0"


def test_build_rejects_bad_table(tmp_path):
    script = tmp_path / "bad_model.py"
    script.write_text("from fmu_src.fmi import BaseSlave, Var\n"
                      "class Bad(BaseSlave):\n"
                      "    VARIABLES = (Var('u', 'input', 'continuous', 'Real', None, 'no start'),)\n"
                      "    def model_step(self, t, dt):\n        pass\n")
    with pytest.raises(ValueError, match="'u': a start value is required"):
        build.build_fmu(script, tmp_path)


# ------------------------------------------------------------- running it
def fmpy_trajectory(fmu_dir: Path, steps: int = 1000) -> np.ndarray:
    inst = Instance(fmu_dir).init(u=1.0, w=0.25)
    try:
        return inst.run(steps)
    finally:
        inst.free()


def run_host(exe: Path, fmu_dir: Path, *args: str) -> subprocess.CompletedProcess:
    """Run the C host with an empty environment (no PYTHONPATH, no LD_PRELOAD)."""
    return subprocess.run([*empty_environment(), str(exe), str(fmu_dir), *args],
                          capture_output=True, text=True, timeout=300)


def test_c_host_matches_fmpy(fmi2_host, dummy_fmu_dir):
    proc = run_host(fmi2_host, dummy_fmu_dir, "--steps", "1000", "--dt", "1e-3",
                    "--set", f"{U}=1", "--set", f"{W}=0.25", "--get", f"{Y},{V},{AREA}")
    assert proc.returncode == 0, proc.stderr
    lines = proc.stdout.splitlines()
    assert lines[-1] == "DONE"
    host = np.array([[float(x) for x in line.split()[2:]] for line in lines if line.startswith("T ")])
    ref = fmpy_trajectory(dummy_fmu_dir)[:, :3]
    assert host.shape == (1000, 3)
    assert np.array_equal(host, ref)  # same doubles, bit for bit
    assert np.all(np.isfinite(host)) and host[-1, 0] > 0.9


def test_c_host_two_instances_and_cycles(fmi2_host, dummy_fmu_dir):
    proc = run_host(fmi2_host, dummy_fmu_dir, "--instances", "2", "--steps", "50", "--set", f"{U}=1",
                    "--get", f"{Y}")
    assert proc.returncode == 0, proc.stderr
    finals = [line for line in proc.stdout.splitlines() if line.startswith("I")]
    assert finals[0].split()[1] == finals[1].split()[1]
    proc = run_host(fmi2_host, dummy_fmu_dir, "--cycles", "100", "--set", f"{U}=1")
    assert proc.returncode == 0, proc.stderr
    rss = dict(line.split() for line in proc.stdout.splitlines() if line.startswith("RSS"))
    assert int(rss["RSS_LAST_KB"]) - int(rss["RSS_FIRST_KB"]) < 50 * 1024


def test_exit_with_live_casadi_instances_is_clean(fmi2_host, dummy_fmu_dir):
    """Hosts that exit without fmi2FreeInstance must not crash (C host and Python host)."""
    proc = run_host(fmi2_host, dummy_fmu_dir, "--instances", "2", "--steps", "20", "--get", f"{Y}", "--no-free")
    assert proc.returncode == 0 and proc.stdout.endswith("DONE\n"), proc.stderr
    code = ("import sys; sys.path.insert(0, sys.argv[2]); from pathlib import Path; "
            "from test_fmi_plumbing import Instance; Instance(Path(sys.argv[1])).init(u=1.0).run(20)")
    proc = subprocess.run([sys.executable, "-c", code, str(dummy_fmu_dir), str(TESTS)],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr


def test_c_host_nan_input_is_error(fmi2_host, dummy_fmu_dir):
    proc = run_host(fmi2_host, dummy_fmu_dir, "--set", f"{U}=nan")
    assert proc.returncode == 2
    assert "FAILED fmi2SetReal 3" in proc.stdout
    assert "input 'u' = nan rejected: value must be finite" in proc.stderr


def test_c_host_environment_override(fmi2_host, dummy_fmu_dir):
    """UNICYCLE_FMU_PYTHONPATH replaces the recorded site-packages in a non-Python host."""
    site_dir = json.loads((dummy_fmu_dir / "resources" / "fmu_environment.json").read_text())["site_packages"][0]
    for value, ok in ((site_dir, True), ("/nonexistent", False)):
        proc = subprocess.run([*empty_environment(), f"UNICYCLE_FMU_PYTHONPATH={value}",
                               str(fmi2_host), str(dummy_fmu_dir), "--steps", "5"],
                              capture_output=True, text=True, timeout=300)
        assert (proc.returncode == 0) is ok, proc.stderr
        if not ok:
            assert "UNICYCLE_FMU_PYTHONPATH do not exist: ['/nonexistent']" in proc.stderr


def test_c_host_rejects_wrong_guid(fmi2_host, dummy_fmu_dir, tmp_path):
    import shutil

    copy = tmp_path / "fmu"
    shutil.copytree(dummy_fmu_dir, copy)
    md = copy / "modelDescription.xml"
    md.write_text(md.read_text().replace('guid="{', 'guid="{0'))
    proc = run_host(fmi2_host, copy, "--steps", "1")
    assert "FAILED fmi2Instantiate" in proc.stdout
    assert "GUID does not match" in proc.stderr


def test_libcosim_matches_fmpy(dummy_fmu, dummy_fmu_dir):
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimObserver import CosimObserver
    from libcosimpy.CosimSlave import CosimLocalSlave

    log_output_level(CosimLogLevel.ERROR)
    execution = CosimExecution.from_step_size(step_size=1_000_000)  # ns
    index = execution.add_local_slave(CosimLocalSlave(fmu_path=str(dummy_fmu), instance_name="dummy"))
    observer = CosimObserver.create_last_value()
    execution.add_observer(observer)
    assert execution.real_initial_value(index, U, 1.0) and execution.real_initial_value(index, W, 0.25)
    assert execution.step(1000)
    got = observer.last_real_values(index, [Y, V, AREA]) + observer.last_integer_values(index, [N])
    ref = fmpy_trajectory(dummy_fmu_dir)[-1]
    np.testing.assert_allclose(got, ref, rtol=1e-12, atol=0)  # libcosim's time is integer ns


def test_fmpy_simulate_fmu(dummy_fmu, dummy_fmu_dir):
    from fmpy import simulate_fmu

    res = simulate_fmu(str(dummy_fmu), stop_time=1.0, step_size=DT, output_interval=DT,
                       start_values={"u": 1.0, "w": 0.25}, output=["y", "area"])
    ref = fmpy_trajectory(dummy_fmu_dir)
    # simulate_fmu derives each step size from its time grid: equal up to rounding
    np.testing.assert_allclose([res["y"][-1], res["area"][-1]], ref[-1, [0, 2]], rtol=1e-12)


# ----------------------------------------------------------------- state
def test_state_get_set_and_serialize_round_trip(dummy_fmu_dir):
    a = Instance(dummy_fmu_dir).init(u=1.0)
    a.run(300, 1.0, 0.1)
    state = a.fmu.getFMUstate()
    blob = bytes(a.fmu.serializeFMUstate(state))
    t_saved = a.t
    first = a.run(200, -0.5, 0.3)
    a.fmu.setFMUstate(state)
    a.t = t_saved
    again = a.run(200, -0.5, 0.3)
    assert np.array_equal(first, again)  # includes the internal x and acc

    b = Instance(dummy_fmu_dir, "b").init(u=7.0)  # different history
    b.run(5, 7.0, 7.0)
    b.fmu.setFMUstate(b.fmu.deSerializeFMUstate(blob))
    b.t = t_saved
    assert np.array_equal(b.run(200, -0.5, 0.3), first)
    a.fmu.freeFMUstate(state)
    a.free()
    b.free()


def test_state_survives_a_later_step_mutation(dummy_fmu_dir):
    """The saved state must be a copy: numpy arrays of the model are mutated later."""
    a = Instance(dummy_fmu_dir).init(u=1.0)
    a.run(10)
    state = a.fmu.getFMUstate()
    y10 = a.fmu.getReal([Y])
    a.run(10)
    a.fmu.setFMUstate(state)
    assert a.fmu.getReal([Y]) == y10
    a.fmu.setFMUstate(state)  # the same state can be restored twice
    assert a.fmu.getReal([Y]) == y10
    a.free()


def test_corrupt_serialized_state_is_error(dummy_fmu_dir):
    a = Instance(dummy_fmu_dir).init()
    bad = ctypes.create_string_buffer(b"not a pickle", 12)
    state = ctypes.c_void_p()
    status = a.fmu.dll.fmi2DeSerializeFMUstate(a.c, bad, ctypes.c_size_t(12), ctypes.byref(state))
    assert status == 3
    assert any("fmi2DeSerializeFMUstate" in m for _, m in a.messages)
    a.free()


def test_reset_equals_fresh(dummy_fmu_dir):
    fresh = fmpy_trajectory(dummy_fmu_dir, 300)
    a = Instance(dummy_fmu_dir).init(u=-3.0, w=2.0)
    a.run(123, 5.0, 1.0)
    a.fmu.reset()
    a.init(u=1.0, w=0.25)
    assert np.array_equal(a.run(300), fresh)
    a.free()


def test_two_instances_independent(dummy_fmu_dir):
    solo = fmpy_trajectory(dummy_fmu_dir, 200)
    a = Instance(dummy_fmu_dir, "a").init(u=1.0, w=0.25)
    b = Instance(dummy_fmu_dir, "b")
    b.fmu.setupExperiment(startTime=0.0)
    b.fmu.enterInitializationMode()
    b.fmu.setReal([K, X0], [10.0, -1.0])
    b.fmu.exitInitializationMode()
    rows_a, rows_b = [], []
    for _ in range(200):
        rows_a.append(a.run(1)[0])
        rows_b.append(b.run(1, -2.0, 9.0)[0])
    assert np.array_equal(np.array(rows_a), solo)
    assert not np.allclose(np.array(rows_b)[:, 0], solo[:, 0])
    a.free()
    b.free()


def test_instantiate_free_cycles_in_process(dummy_fmu_dir):
    """Twenty instantiate / initialise / step / free cycles in one process: every cycle is a fresh instance
    (the same rows as the first, its step counter from 0, nothing logged) and each freed handle is refused (a
    terminated instance still answers fmi2GetReal; a freed one is no instance any more)."""
    expected, x, area = [], 0.5, 0.0  # the lag of the dummy model, Euler steps written out: k = 2, u = 1
    for n in (1, 2, 3):
        x = x + DT * 2.0 * (1.0 - x)
        area += x * DT
        expected.append([x, 0.0, area, float(n)])
    for k in range(20):
        inst = Instance(dummy_fmu_dir, f"c{k}").init(u=1.0)
        rows = inst.run(3)
        np.testing.assert_allclose(rows, expected, rtol=1e-15, atol=0)
        if k == 0:
            first = rows
        assert np.array_equal(rows, first), k
        assert inst.messages == [], k
        out = (fmi2Real * 1)()
        assert inst.fmu.dll.fmi2GetReal(inst.c, (fmi2ValueReference * 1)(Y), ctypes.c_size_t(1), out) == 0, k
        inst.free()
        assert inst.fmu.dll.fmi2GetReal(inst.c, (fmi2ValueReference * 1)(Y), ctypes.c_size_t(1), out) == 3, k


# ----------------------------------------------------------------- errors
@pytest.mark.parametrize("value", [math.nan, math.inf, -math.inf])
def test_non_finite_input_is_error_with_message(dummy_fmu_dir, value):
    a = Instance(dummy_fmu_dir).init(u=1.0)
    a.run(5)
    state = a.fmu.getFMUstate()
    y = a.fmu.getReal([Y])
    assert a.set_raw(U, value) == 3  # fmi2Error
    status, message = a.messages[-1]
    assert status == 3 and "'u'" in message and "must be finite" in message
    assert a.fmu.getReal([U]) == [1.0]  # rejected value not stored
    assert a.step_raw(a.t, DT) == 3  # error state: no stepping until restored
    assert a.fmu.getReal([Y]) == y and all(math.isfinite(x) for x in a.fmu.getReal([Y, V, AREA]))
    a.fmu.setFMUstate(state)  # recovery as the standard describes
    assert a.step_raw(a.t, DT) == 0
    a.free()


def test_non_positive_step_is_error(dummy_fmu_dir):
    for h in (-DT, 0.0, math.nan):
        a = Instance(dummy_fmu_dir).init()
        assert a.step_raw(0.0, h) == 3
        assert "communicationStepSize" in a.messages[-1][1]
        a.free()


def test_discontinuous_time_is_error(dummy_fmu_dir):
    a = Instance(dummy_fmu_dir).init()
    a.run(10)
    assert a.step_raw(0.5, DT) == 3
    status, message = a.messages[-1]
    assert status == 3 and "does not continue" in message and "0.5" in message
    b = Instance(dummy_fmu_dir, "b").init()
    b.run(10)
    assert b.step_raw(b.t - DT, DT) == 3  # going back in time
    a.free()
    b.free()


def test_invalid_parameter_is_error_at_exit_initialization(dummy_fmu_dir):
    for name, value, text in (("k", -1.0, "violates min = 0.0"), ("k", 5e3, "must be <= 1000")):
        a = Instance(dummy_fmu_dir)
        a.fmu.setupExperiment(startTime=0.0)
        a.fmu.enterInitializationMode()
        a.fmu.setReal([K], [value])
        assert a.fmu.dll.fmi2ExitInitializationMode(a.c) == 3
        status, message = a.messages[-1]
        assert status == 3 and "'k'" in message and text in message
        a.free()


def test_setting_outputs_or_fixed_parameters_late_is_error(dummy_fmu_dir):
    a = Instance(dummy_fmu_dir).init()
    assert a.set_raw(Y, 1.0) == 3
    assert "only inputs and parameters" in a.messages[-1][1]
    b = Instance(dummy_fmu_dir, "b").init()
    assert b.set_raw(K, 1.0) == 3
    assert "fixed parameters" in b.messages[-1][1]
    a.free()
    b.free()


def test_debug_messages_follow_logging_on(dummy_fmu_dir):
    """Messages with status OK (the dummy model logs one at initialisation) reach the host's logger only while debug
    logging is on, as fmi2Instantiate's loggingOn and then fmi2SetDebugLogging set it; errors always do."""
    setup = (0, "set up: x = 0.5, k = 2.0")
    quiet = Instance(dummy_fmu_dir, logging_on=False).init()
    assert quiet.messages == []
    quiet.set_raw(U, math.nan)
    assert [s for s, _ in quiet.messages] == [3]  # errors are always delivered
    quiet.free()
    loud = Instance(dummy_fmu_dir, "loud", logging_on=True).init()
    assert loud.messages == [setup]
    loud.fmu.setDebugLogging(False, [])
    loud.fmu.reset()
    loud.init()
    assert loud.messages == [setup]  # nothing new: debug logging is off now
    loud.set_raw(U, math.nan)
    assert [s for s, _ in loud.messages] == [0, 3]
    loud.free()
    switched = Instance(dummy_fmu_dir, "switched", logging_on=False)
    switched.fmu.setDebugLogging(True, [])
    switched.init()
    assert switched.messages == [setup]
    switched.free()


# --------------------------------------------------------------- bootstrap
def test_environment_override_variable(dummy_fmu_dir, tmp_path, monkeypatch):
    """UNICYCLE_FMU_PYTHONPATH replaces the recorded site-packages (checked in-process)."""
    sys.path.insert(0, str(dummy_fmu_dir / "resources"))
    try:
        import unicycle_fmu_boot as boot
    finally:
        sys.path.pop(0)
    extra = tmp_path / "site"
    extra.mkdir()
    monkeypatch.setenv(boot.ENV_VAR, str(extra))
    before = list(sys.path)
    try:
        assert boot.activate(str(dummy_fmu_dir / "resources")) == [str(extra)]
    finally:
        sys.path[:] = before
        sys.modules.pop("unicycle_fmu_boot", None)


# ------------------------------------------------- each FMU runs its own code
PROJECT = TESTS.parent


@pytest.fixture(scope="module")
def plant_and_reference(tmp_path_factory) -> tuple[Path, Path]:
    """The product plant and reference FMUs with their default parameters (no scenario needed)."""
    out = tmp_path_factory.mktemp("own_code")
    return (build.build_fmu(PROJECT / "fmu_src" / "fmi" / "plant.py", out),
            build.build_fmu(PROJECT / "fmu_src" / "fmi" / "reference.py", out))


def run_fresh(code: str, *args: str) -> subprocess.CompletedProcess:
    """Run ``code`` in a fresh interpreter (nothing of the project imported beforehand)."""
    return subprocess.run([sys.executable, "-c", code, *map(str, args)], capture_output=True, text=True,
                          timeout=300, cwd=str(TESTS.parent.parent))


def test_fmus_sharing_a_process_import_their_own_bundles(plant_and_reference):
    """simulate_fmu deletes each extraction folder; a later FMU must not depend on an earlier one's."""
    code = """if True:
        import json, sys
        from fmpy import simulate_fmu
        plant, ref = sys.argv[1:3]
        out = [simulate_fmu(p, stop_time=0.01, output_interval=1e-3)[-1].tolist() for p in (plant, ref, plant)]
        mods = {n: getattr(m, "__file__", None) for n, m in sys.modules.items()
                if n.split(".")[0] in ("fmu_src", "plant_model")}
        print(json.dumps({"out": out, "plain": mods}))
    """
    proc = run_fresh(code, *plant_and_reference)
    assert proc.returncode == 0, proc.stderr
    res = json.loads(proc.stdout.splitlines()[-1])
    first, ref, again = res["out"]
    assert first == again and first[1:4] == [1.5, 1.5, 1.5]  # the plant's pose after 10 steps from rest
    assert ref[1] == pytest.approx(math.cos(0.21 * 0.01))  # x_d = cos(wx t) of the figure-eight
    assert res["plain"] == {}  # nothing imported under the project's own names


def _dummy_variant(tmp_path: Path, name: str, increment: int) -> Path:
    assert "self.n += 1" in DUMMY.read_text()
    src = DUMMY.read_text().replace("self.n += 1", f"self.n += {increment}")
    (tmp_path / name).mkdir()
    script = tmp_path / name / "dummy_model.py"
    script.write_text(src)
    return build.build_fmu(script, tmp_path / name / "out")


def test_two_builds_of_one_model_do_not_share_code(tmp_path):
    """Same model and module names, different code: each FMU runs its own version."""
    one, two = _dummy_variant(tmp_path, "one", 1), _dummy_variant(tmp_path, "two", 2)
    assert read_model_description(str(one)).guid != read_model_description(str(two)).guid
    code = """if True:
        import sys
        from fmpy import simulate_fmu
        one, two = sys.argv[1:3]
        print([int(simulate_fmu(p, stop_time=0.01, output_interval=1e-3, output=["n"])["n"][-1])
               for p in (one, two, one, two)])
    """
    proc = run_fresh(code, one, two)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.split("\n")[-2] == "[10, 20, 10, 20]"


def test_python_host_with_the_project_is_left_intact(plant_and_reference, dummy_fmu_dir):
    """A host that imported fmu_src keeps its modules, sys.path and builtins; lazy imports stay its own."""
    code = """if True:
        import builtins, json, sys
        from pathlib import Path
        import fmu_src.fmi.slave as host_slave
        import plant_model
        sys.path.insert(0, sys.argv[4])
        from test_fmi_plumbing import Instance
        sys.path.pop(0)
        before = {n: m for n, m in sys.modules.items() if n.split(".")[0] in ("fmu_src", "plant_model")}
        assert "fmu_src.law" not in before
        path, imp = list(sys.path), builtins.__import__
        from fmpy import simulate_fmu
        plant, ref, dummy = sys.argv[1:4]
        for p in (plant, ref):
            simulate_fmu(p, stop_time=0.01, step_size=1e-3)
        Instance(Path(dummy)).init(u=1.0).run(5)
        assert all(sys.modules[n] is m for n, m in before.items()), "host module replaced"
        new = sorted(n for n in sys.modules if n.split(".")[0] in ("fmu_src", "plant_model") and n not in before)
        assert sys.path == path, (path, sys.path)
        assert builtins.__import__ is imp
        import fmu_src.law  # first imported now: must be the host's
        from fmu_src.fmi.slave import BaseSlave
        assert BaseSlave is host_slave.BaseSlave
        print(json.dumps({"new": new, "law": fmu_src.law.__file__, "plant": plant_model.__file__}))
    """
    proc = run_fresh(code, *plant_and_reference, dummy_fmu_dir, TESTS)
    assert proc.returncode == 0, proc.stderr
    res = json.loads(proc.stdout.splitlines()[-1])
    assert res["new"] == []
    assert Path(res["law"]) == PROJECT / "fmu_src" / "law.py"
    assert Path(res["plant"]) == PROJECT / "plant_model" / "__init__.py"


def test_build_after_running_an_fmu_of_the_same_model(dummy_fmu_dir, tmp_path):
    """A process that ran DummyModel's FMU builds a changed DummyModel from the new source."""
    fmpy_trajectory(dummy_fmu_dir, 3)
    script = tmp_path / "dummy_model.py"
    script.write_text(DUMMY.read_text().replace('"Set point"', '"Changed set point"'))
    md = read_model_description(str(build.build_fmu(script, tmp_path / "out")))
    assert next(v.description for v in md.modelVariables if v.name == "u") == "Changed set point"
    assert fmpy_trajectory(dummy_fmu_dir, 3).shape == (3, 4)  # the running FMU's module is back in place


def test_status_after_reset_and_after_an_error(dummy_fmu_dir):
    """Each status is returned once, by the call that caused it, also for the instance made by fmi2Reset."""
    a = Instance(dummy_fmu_dir).init(u=1.0)
    for _ in range(2):
        assert a.set_raw(U, math.nan) == 3
        assert a.set_raw(U, 0.5) == 0  # the error was reported, not kept pending
        assert a.fmu.dll.fmi2Reset(a.c) == 0
        a.init(u=1.0)
        assert a.step_raw(0.0, DT) == 0
    a.free()


# ----------------------------------------------------- state format and hostile calls
def _serialize(inst: "Instance", state) -> bytes:
    return bytes(inst.fmu.serializeFMUstate(state))


def _deserialize_raw(inst: "Instance", blob: bytes, size: int | None = None):
    """(status, handle) of fmi2DeSerializeFMUstate on ``blob``."""
    handle = ctypes.c_void_p()
    buf = ctypes.create_string_buffer(blob, max(len(blob), 1))
    status = inst.fmu.dll.fmi2DeSerializeFMUstate(inst.c, buf, ctypes.c_size_t(len(blob) if size is None else size),
                                                 ctypes.byref(handle))
    return status, handle


def test_serialized_state_follows_the_documented_layout(dummy_fmu_dir):
    import hashlib
    import struct

    a = Instance(dummy_fmu_dir).init(u=1.0)
    a.run(25, 1.0, 0.5)
    blob = _serialize(a, a.fmu.getFMUstate())
    magic, version, length, digest = struct.unpack_from("<8sIQ32s", blob)
    assert (magic, version, length) == (b"UCFMUST\0", 1, len(blob) - HEADER)
    assert digest == hashlib.sha256(blob[HEADER:]).digest()
    payload = json.loads(blob[HEADER:].decode("utf-8"))
    assert payload["model"] == "DummyModel" and payload["guid"] == a.md.guid
    assert payload["phase"] == "step" and payload["time"] == pytest.approx(25 * DT, abs=1e-15)
    assert set(payload["variables"]) == {v.name for v in a.md.modelVariables}
    assert payload["variables"]["n"] == 25
    assert set(payload["internal"]) == {"x", "acc"} and len(payload["internal"]["x"]) == 1
    assert b"pickle" not in blob and blob[HEADER:HEADER + 1] == b"{"
    a.free()


def _bad_blobs(good: bytes, other_model: bytes) -> dict:
    import pickle

    import numpy

    payload = good[HEADER:]
    flipped = bytearray(good)
    flipped[HEADER + len(payload) // 2] ^= 0x10
    return {
        "empty": b"",
        "random bytes": bytes(range(256)) * 3,
        "old pickle format": pickle.dumps({"format": 1, "model": "DummyModel"}, protocol=4),
        "numpy pickle": pickle.dumps(numpy.zeros(3)),
        "truncated header": good[:30],
        "truncated payload": good[:-1],
        "trailing bytes": good + b"\0",
        "bit flip in the payload": bytes(flipped),
        "bit flip in the checksum": good[:20] + bytes([good[20] ^ 1]) + good[21:],
        "wrong magic": frame_state(payload, magic=b"PICKLE!\0"),
        "future format": frame_state(payload, version=2),
        "length beyond the limit": frame_state(payload, length=1 << 40),
        "other model": other_model,
        "other GUID": tamper_state(good, lambda p: p.update(guid="{00000000-0000-0000-0000-000000000000}")),
        "not JSON": frame_state(b"\x80\x04K\x01."),
        "JSON NaN": frame_state(payload.replace(b'"acc":', b'"acc":NaN,"zz":', 1)),
        "duplicate key": frame_state(payload.replace(b'{"model":', b'{"model":"X","model":', 1)),
        "overflowing number": tamper_state(good, lambda p: p["internal"].update(acc=1e308 * 10)),
        "string for a Real": tamper_state(good, lambda p: p["variables"].update(y="0.5")),
        "float for an Integer": tamper_state(good, lambda p: p["variables"].update(n=2.5)),
        "64-bit Integer": tamper_state(good, lambda p: p["variables"].update(n=2 ** 40)),
        "input out of range": tamper_state(good, lambda p: p["variables"].update(k=-1.0)),
        "internal list too long": tamper_state(good, lambda p: p["internal"].update(x=[0.0, 1.0])),
        "internal extra key": tamper_state(good, lambda p: p["internal"].update(pointer=140000000000)),
        "internal missing": tamper_state(good, lambda p: p.update(internal=None)),
        "unknown phase": tamper_state(good, lambda p: p.update(phase="hacked")),
        "missing variable": tamper_state(good, lambda p: p["variables"].pop("u")),
        "deep nesting": frame_state(b"[" * 100000 + b"]" * 100000),
    }


def test_bad_state_blobs_are_refused_and_leave_the_instance_unchanged(dummy_fmu_dir):
    """Foreign, truncated, bit-flipped, oversized, other-model or tampered blobs: fmi2Error with a message, never a
    crash, and the instance goes on exactly as a twin that never saw them."""
    # fmpy's logger proxy keeps one logger per process, the last one made: make ``a`` last to read its messages
    twin, a = Instance(dummy_fmu_dir, "twin").init(u=1.0), Instance(dummy_fmu_dir, "a").init(u=1.0)
    a.run(40, 1.0, 0.5), twin.run(40, 1.0, 0.5)
    good = _serialize(a, a.fmu.getFMUstate())
    other = tamper_state(good, lambda p: p.update(model="UnicyclePlant"))
    for name, blob in _bad_blobs(good, other).items():
        a.messages.clear()
        status, handle = _deserialize_raw(a, blob)
        if status == 0:  # frame and model were fine: the instance check must refuse it
            status = a.fmu.dll.fmi2SetFMUstate(a.c, handle)
            a.fmu.freeFMUstate(handle)
        assert status == 3, name
        assert any(s == 3 and "state refused" in m for s, m in a.messages), (name, a.messages)
        assert np.array_equal(a.run(3, 1.0, 0.5), twin.run(3, 1.0, 0.5)), name
    a.free()
    twin.free()


def test_a_refused_parameter_in_a_state_is_rolled_back(dummy_fmu_dir):
    """A state whose parameters fail the model's own check (k > 1000) is refused after the run-time objects were
    rebuilt for it; the instance is rolled back and keeps stepping as before."""
    twin, a = Instance(dummy_fmu_dir, "twin").init(u=1.0), Instance(dummy_fmu_dir, "a").init(u=1.0)
    a.run(10), twin.run(10)
    blob = tamper_state(_serialize(a, a.fmu.getFMUstate()), lambda p: p["variables"].update(k=5000.0))
    status, handle = _deserialize_raw(a, blob)
    assert status == 0
    assert a.fmu.dll.fmi2SetFMUstate(a.c, handle) == 3
    assert any("must be <= 1000" in m for _, m in a.messages)
    assert np.array_equal(a.run(5), twin.run(5))
    a.free()
    twin.free()


def test_state_handles_the_fmu_did_not_give_are_refused(dummy_fmu_dir):
    a = Instance(dummy_fmu_dir).init(u=1.0)
    dll, c = a.fmu.dll, a.c
    bogus = ctypes.c_void_p(0x1234)
    assert dll.fmi2SetFMUstate(c, bogus) == 3
    state = a.fmu.getFMUstate()
    handle = ctypes.c_void_p(state.value)
    assert dll.fmi2FreeFMUstate(c, ctypes.byref(handle)) == 0 and handle.value is None
    again = ctypes.c_void_p(state.value)
    assert dll.fmi2FreeFMUstate(c, ctypes.byref(again)) == 3  # double free
    assert dll.fmi2SetFMUstate(c, ctypes.c_void_p(state.value)) == 3  # use after free
    state = a.fmu.getFMUstate()
    size = ctypes.c_size_t()
    assert dll.fmi2SerializedFMUstateSize(c, state, ctypes.byref(size)) == 0 and size.value > HEADER
    small = ctypes.create_string_buffer(size.value - 1)
    assert dll.fmi2SerializeFMUstate(c, state, small, ctypes.c_size_t(size.value - 1)) == 3
    big = ctypes.create_string_buffer(size.value + 100)
    assert dll.fmi2SerializeFMUstate(c, state, big, ctypes.c_size_t(size.value + 100)) == 0
    out = ctypes.c_void_p()
    assert dll.fmi2DeSerializeFMUstate(c, None, ctypes.c_size_t(64), ctypes.byref(out)) == 3
    assert dll.fmi2DeSerializeFMUstate(c, big, ctypes.c_size_t(1 << 40), ctypes.byref(out)) == 3
    assert any("more than a state of this FMU may take" in m for _, m in a.messages)
    assert a.run(2).shape == (2, 4)  # still working
    a.free()


def test_calls_on_a_freed_or_unknown_instance_are_errors(dummy_fmu_dir):
    a = Instance(dummy_fmu_dir).init(u=1.0)
    dll, c = a.fmu.dll, a.c
    a.free()
    out = (fmi2Real * 1)()
    for status in (dll.fmi2DoStep(c, fmi2Real(0.0), fmi2Real(DT), 1),
                   dll.fmi2GetReal(c, (fmi2ValueReference * 1)(Y), ctypes.c_size_t(1), out),
                   dll.fmi2DoStep(ctypes.c_void_p(0xdead), fmi2Real(0.0), fmi2Real(DT), 1),
                   dll.fmi2Reset(c)):
        assert status == 3
    dll.fmi2FreeInstance(c)  # a second free is ignored


@pytest.mark.parametrize("vr", [2147483000, 2147483001, 2147483002, 4294967295, 12345])
def test_unlisted_value_references_are_errors(dummy_fmu_dir, vr):
    a = Instance(dummy_fmu_dir).init(u=1.0)
    dll, c = a.fmu.dll, a.c
    ints, strs = (ctypes.c_int * 1)(1), (ctypes.c_char_p * 1)(b"1")
    refs = (fmi2ValueReference * 1)(vr)
    assert dll.fmi2GetInteger(c, refs, ctypes.c_size_t(1), ints) == 3
    assert dll.fmi2SetInteger(c, refs, ctypes.c_size_t(1), ints) == 3
    assert dll.fmi2GetString(c, refs, ctypes.c_size_t(1), strs) == 3
    assert dll.fmi2SetString(c, refs, ctypes.c_size_t(1), strs) == 3
    assert any(f"value reference {vr}" in m for _, m in a.messages)
    # the shim refuses its hidden references before they reach the instance, which keeps working; an unknown
    # reference reaches it and puts it in its error state, left by fmi2Reset
    assert a.step_raw(0.0, DT) == (0 if vr >= 2147483000 else 3)
    assert a.fmu.dll.fmi2Reset(a.c) == 0
    assert a.init(u=1.0).run(3).shape == (3, 4)
    a.free()


def test_null_arrays_and_bad_strings_are_errors(dummy_fmu_dir):
    a = Instance(dummy_fmu_dir).init(u=1.0)
    dll, c = a.fmu.dll, a.c
    refs = (fmi2ValueReference * 1)(Y)
    assert dll.fmi2GetReal(c, None, ctypes.c_size_t(1), (fmi2Real * 1)()) == 3
    assert dll.fmi2GetReal(c, refs, ctypes.c_size_t(1), None) == 3
    for text in (None, b"\xff\xfe", b"\xed\xa0\x80", b"\xc0\xaf"):  # NULL, invalid, a surrogate, overlong
        assert dll.fmi2SetString(c, refs, ctypes.c_size_t(1), (ctypes.c_char_p * 1)(text)) == 3, text
    assert any("not valid UTF-8" in m for _, m in a.messages)
    assert dll.fmi2GetDirectionalDerivative(c, refs, ctypes.c_size_t(1), refs, ctypes.c_size_t(1), None, None) == 3
    assert a.run(2).shape == (2, 4)
    a.free()


def _raw_binary(fmu_dir: Path):
    """(model description, the FMU binary loaded by ctypes, the list its log messages go to, the callbacks that
    fill it) for calls fmpy would not make, e.g. fmi2Instantiate with bad arguments."""
    md = read_model_description(str(fmu_dir))
    lib = ctypes.CDLL(str(fmu_dir / "binaries" / "linux64" / "DummyModel.so"))
    lib.fmi2Instantiate.restype = ctypes.c_void_p
    messages: list[str] = []
    callbacks = fmi2_callbacks(lambda env, name, status, cat, msg: messages.append(msg.decode()))
    return md, lib, messages, callbacks


def test_instantiate_refuses_incomplete_callbacks(dummy_fmu_dir):
    from fmpy.fmi2 import fmi2CallbackFunctions

    md, lib, messages, good = _raw_binary(dummy_fmu_dir)
    partial = fmi2CallbackFunctions()
    partial.logger = good.logger
    resources = (dummy_fmu_dir / "resources").as_uri().encode()
    assert lib.fmi2Instantiate(b"x", 1, md.guid.encode(), resources, ctypes.byref(partial), 0, 0) is None
    assert lib.fmi2Instantiate(None, 1, md.guid.encode(), resources, ctypes.byref(good), 0, 0) is None
    assert lib.fmi2Instantiate(b"x", 1, md.guid.encode(), None, ctypes.byref(good), 0, 0) is None
    assert messages == ["allocateMemory and freeMemory callbacks are required",
                        "instanceName must be a non-empty string", "fmuResourceLocation is required"]


RAW_INNER_HOST = r"""
import ctypes, json, sys
from pathlib import Path
sys.path.insert(0, sys.argv[2])
from conftest import STATE_HEADER as HEADER, fmi2_callbacks, frame_state, tamper_state
fmu = Path(sys.argv[1])
guid = next(l for l in (fmu / "modelDescription.xml").read_text().split() if l.startswith('guid=')).split('"')[1]
lib = ctypes.CDLL(str(fmu / "binaries" / "linux64" / "DummyModel_pythonfmu.so"))
lib.fmi2Instantiate.restype = ctypes.c_void_p
cb = fmi2_callbacks(lambda *a: None)
c = ctypes.c_void_p(lib.fmi2Instantiate(b"raw", 1, guid.encode(), (fmu / "resources").as_uri().encode(),
                                        ctypes.byref(cb), 0, 0))
target = ctypes.c_int(12345)
value = (ctypes.c_char_p * 1)(str(ctypes.addressof(target)).encode())
lib.fmi2SetString(c, (ctypes.c_uint * 1)(2147483002), ctypes.c_size_t(1), value)
lib.fmi2SetReal(c, (ctypes.c_uint * 1)(2), ctypes.c_size_t(1), (ctypes.c_double * 1)(float("nan")))
print(json.dumps({"target": target.value}))
"""


def test_no_value_is_taken_for_an_address_even_by_the_raw_pythonfmu_binary(dummy_fmu_dir):
    """The reproduction of the defect: through pythonfmu's binary directly (no shim), fmi2SetString on the
    hidden cell reference with the address of a C int, then an error: the int must stay untouched."""
    proc = subprocess.run([sys.executable, "-c", RAW_INNER_HOST, str(dummy_fmu_dir), str(TESTS)],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    assert json.loads(proc.stdout.splitlines()[-1]) == {"target": 12345}


def test_a_good_state_recovers_an_instance_whose_step_overflowed(dummy_fmu_dir):
    """A step rejected for a non-finite result leaves infinities inside the model (x, acc); setting a saved
    state is the way back and must work although the current state cannot be captured (found by the fuzz)."""
    twin, a = Instance(dummy_fmu_dir, "twin").init(u=1.0), Instance(dummy_fmu_dir, "a").init(u=1.0)
    a.run(5), twin.run(5)
    saved = a.fmu.getFMUstate()
    assert a.set_raw(U, 1e308) == 0
    assert a.step_raw(a.t, 10.0) == 3  # x = x + 10 k (1e308 - x) overflows
    assert any("non-finite value for y" in m for _, m in a.messages)
    assert a.fmu.dll.fmi2SetFMUstate(a.c, saved) == 0, a.messages[-1]
    assert np.array_equal(a.run(5, 1.0, 0.0), twin.run(5, 1.0, 0.0))
    a.free()
    twin.free()


@pytest.mark.parametrize("folder", ["at@sign", "per%cent+plus", "sp ace", "n\u00e4me"])
def test_an_fmu_in_a_folder_whose_uri_needs_escapes_runs(dummy_fmu_dir, tmp_path, folder):
    """fmpy encodes '@', '%', '+' and non-ASCII letters in fmuResourceLocation; pythonfmu 0.7.0 decodes only %20
    and crashed on such a folder.  The shim decodes the URI itself (in a child process: a crash is seen)."""
    import shutil

    target = tmp_path / folder / "fmu"
    shutil.copytree(dummy_fmu_dir, target)
    code = ("import sys; sys.path.insert(0, sys.argv[2]); from pathlib import Path; "
            "from test_fmi_plumbing import Instance; print(Instance(Path(sys.argv[1])).init(u=1.0).run(5)[-1, 0])")
    proc = subprocess.run([sys.executable, "-c", code, str(target), str(TESTS)], capture_output=True, text=True,
                          timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert float(proc.stdout.split()[-1]) == fmpy_trajectory(dummy_fmu_dir, 5)[-1, 0]


def test_a_resource_location_that_is_not_a_folder_is_refused(dummy_fmu_dir):
    md, lib, messages, cb = _raw_binary(dummy_fmu_dir)
    for uri in (b"file:///nonexistent/resources", b"http://example.org/r", b"file:///tmp/%zz", b"file:///a%00b"):
        assert lib.fmi2Instantiate(b"x", 1, md.guid.encode(), uri, ctypes.byref(cb), 0, 0) is None, uri
    assert messages == ["fmuResourceLocation does not name an existing folder (the FMU's resources)",
                        "fmuResourceLocation must be a file URI (file:///...)",
                        "fmuResourceLocation has an invalid %-escape", "fmuResourceLocation has an invalid %-escape"]

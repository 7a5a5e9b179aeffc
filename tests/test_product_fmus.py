"""Tests of the three product FMUs (reference, controller, plant) built by ``build_all`` from the paper scenario.

The controller and the plant are driven with the inputs of the in-process closed loop (recorded once per session),
so that the controller's MPC is in charge during the first ~3.5 s as in a real run.  ``mpc_solve_time`` is a
measured wall time: it is never compared for equality; where outputs must be equal, it must be positive at the
same steps instead.
"""
from __future__ import annotations

import ctypes
import math
import subprocess
import sys
import zipfile
from pathlib import Path
from xml.etree import ElementTree

import numpy as np
import pytest
from conftest import fmi2_callbacks, tamper_state
from fmpy import read_model_description
from fmpy.fmi2 import (FMU2Slave, fmi2Boolean, fmi2Integer, fmi2Real, fmi2String,
                       fmi2ValueReference)
from fmpy.validation import validate_fmu

from orchestrator.check.hosts import empty_environment
from fmu_src.design import Design
from fmu_src.fmi.model_description import validate_xsd
from fmu_src.fmi.package import build_all
from fmu_src.interface import DIAGNOSTIC_NAMES
from fmu_src.law import ControlLaw
from fmu_src.scenario import Scenario

TESTS = Path(__file__).resolve().parent
DT = 1e-3
NAMES = ("UnicycleReference", "UnicycleController", "UnicyclePlant")
CONTROLLER_INPUTS = ("x", "y", "theta", "x_d", "y_d", "theta_d", "v_d", "omega_d")
PLANT_INPUTS = ("v", "omega")
INPUTS = {"UnicycleReference": (), "UnicycleController": CONTROLLER_INPUTS, "UnicyclePlant": PLANT_INPUTS}
WALL_TIME = "mpc_solve_time"
OK, ERROR = 0, 3


# ------------------------------------------------------------------ fixtures
@pytest.fixture(scope="session")
def design(fmu_dirs) -> Design:
    """The controller FMU's own design (its resource JSON)."""
    return Design.from_json(fmu_dirs["UnicycleController"] / "resources" / "design-corrected.json")


@pytest.fixture(scope="session")
def closed_loop(design) -> dict[str, np.ndarray]:
    """Inputs of the in-process 40 s closed loop: controller rows k = 0..N, plant rows k = 0..N-1."""
    from orchestrator import inprocess

    signals, _ = inprocess.simulate(Scenario.preset("paper"), design, 40.0, DT)
    ctrl = np.column_stack([signals[n].astype(float) for n in CONTROLLER_INPUTS])
    plant = np.column_stack([signals[n].astype(float) for n in PLANT_INPUTS])[:-1]
    mode = signals["mode"]
    assert mode[0] == 1 and mode[-1] == 0  # MPC first, state feedback later: the phases the tests rely on
    return {"UnicycleController": ctrl, "UnicyclePlant": plant, "UnicycleReference": np.zeros((len(ctrl), 0))}


# ------------------------------------------------------------------ helpers
class Fmu:
    """An fmpy instance of a product FMU: raw statuses, values by name, the log, steps at k * DT."""

    _SET = {"Real": ("fmi2SetReal", fmi2Real), "Integer": ("fmi2SetInteger", fmi2Integer),
            "Boolean": ("fmi2SetBoolean", fmi2Boolean), "String": ("fmi2SetString", fmi2String)}

    def __init__(self, fmu_dir: Path, name: str = "inst"):
        self.md = read_model_description(str(fmu_dir))
        self.vars = {v.name: v for v in self.md.modelVariables}
        self.outputs = [v.name for v in self.md.modelVariables if v.causality == "output"]
        self.messages: list[tuple[int, str]] = []
        self.callbacks = fmi2_callbacks(self._log)
        self.fmu = FMU2Slave(guid=self.md.guid, unzipDirectory=str(fmu_dir),
                             modelIdentifier=self.md.coSimulation.modelIdentifier, instanceName=name)
        self.fmu.instantiate(callbacks=self.callbacks, loggingOn=False)
        self.c, self.dll = self.fmu.component, self.fmu.dll
        self.k = 0

    def _log(self, env, name, status, category, message):
        self.messages.append((status, message.decode()))

    def last(self) -> tuple[int, str]:
        return self.messages[-1] if self.messages else (OK, "")

    def set(self, name: str, value) -> int:
        """Raw fmi2Set<Type> of one variable; returns the status."""
        var = self.vars[name]
        fn, ctype = self._SET[var.type]
        if var.type == "String":
            value = value.encode()
        return getattr(self.dll, fn)(self.c, (fmi2ValueReference * 1)(var.valueReference), ctypes.c_size_t(1),
                                     (ctype * 1)(value))

    def setup(self, **params) -> int:
        """setupExperiment(0), enterInitializationMode, the parameters, exitInitializationMode (its status)."""
        self.fmu.setupExperiment(startTime=0.0)
        self.fmu.enterInitializationMode()
        for name, value in params.items():
            assert self.set(name, value) == OK, self.last()
        self.k = 0
        return self.dll.fmi2ExitInitializationMode(self.c)

    def get(self, names) -> list:
        out = []
        for name in names:
            var = self.vars[name]
            out.append(getattr(self.fmu, f"get{var.type}")([var.valueReference])[0])
        return out

    def values(self, names) -> list:
        """Values of ``names`` (fewer calls than get: one per type)."""
        by_type: dict[str, list] = {}
        for n in names:
            by_type.setdefault(self.vars[n].type, []).append(n)
        got = {}
        for typ, ns in by_type.items():
            vals = getattr(self.fmu, f"get{typ}")([self.vars[n].valueReference for n in ns])
            got.update(zip(ns, vals))
        return [float(got[n]) for n in names]

    def step(self, h: float = DT, t: float | None = None) -> int:
        """Raw fmi2DoStep at ``t`` (default k * DT); k advances on success."""
        st = self.dll.fmi2DoStep(self.c, fmi2Real(self.k * DT if t is None else t), fmi2Real(h), 1)
        if st <= 1:
            self.k += 1
        return st

    def drive(self, inputs: np.ndarray, names=None) -> np.ndarray:
        """Set each row of ``inputs`` (columns = this FMU's inputs), step, read ``names`` (default: outputs)."""
        names = self.outputs if names is None else names
        in_names = INPUTS[self.md.coSimulation.modelIdentifier]
        in_vr = [self.vars[n].valueReference for n in in_names]
        rows = []
        for row in inputs:
            if in_names:
                self.fmu.setReal(in_vr, list(row))
            assert self.step() == OK, self.last()
            rows.append(self.values(names))
        return np.array(rows)

    def free(self):
        self.fmu.terminate()
        self.fmu.freeInstance()


def open_fmu(fmu_dirs, name: str, instance: str = "inst", **params) -> Fmu:
    inst = Fmu(fmu_dirs[name], instance)
    assert inst.setup(**params) == OK, inst.last()
    return inst


def comparable(inst: Fmu, rows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(outputs without the wall time, wall time > 0 per row)."""
    if WALL_TIME not in inst.outputs:
        return rows, np.zeros(len(rows), bool)
    j = inst.outputs.index(WALL_TIME)
    return np.delete(rows, j, axis=1), rows[:, j] > 0


def assert_same_run(inst: Fmu, a: np.ndarray, b: np.ndarray) -> None:
    """Bit-identical outputs (the wall time only where it is positive)."""
    (va, ta), (vb, tb) = comparable(inst, a), comparable(inst, b)
    assert va.shape == vb.shape
    assert np.array_equal(va, vb), f"first difference in row {np.argwhere(va != vb)[0]}"
    assert np.array_equal(ta, tb)


# ------------------------------------------------------------ descriptions
@pytest.mark.parametrize("name", NAMES)
def test_validate_fmu_reports_nothing(fmus, name):
    assert validate_fmu(str(fmus[name])) == []


@pytest.mark.parametrize("name", NAMES)
def test_model_description_validates_against_the_xsd(fmus, name):
    assert validate_xsd(zipfile.ZipFile(fmus[name]).read("modelDescription.xml")) == []


#: Real variables without a physical dimension (perturbations, gains, norms of mixed units, Lyapunov values)
DIMENSIONLESS = {
    "UnicycleReference": set(),
    "UnicycleController": {"s_norm", "zeta", "V_z", "gamma", "F_max", "A_max", "beta", "epsilon"},
    "UnicyclePlant": {"d_max", "d1", "d2"} | {f"d{i}_{f}" for i in (1, 2)
                                              for f in ("value", "offset", "amplitude", "low", "high")},
}
#: Units the physics prescribes for some variables (a wrong unit must fail, not only a missing one)
UNITS = {
    "m": {"x", "y", "x0", "y0", "x_d", "y_d", "e2", "e3", "ax", "ay", "cx", "cy", "radius", "z_lower_2",
          "z_lower_3", "z_upper_2", "z_upper_3"},
    "rad": {"theta", "theta0", "theta_d", "e1", "phase", "d1_phase", "d2_phase", "z_lower_1", "z_upper_1"},
    "m/s": {"v", "v_d", "v_max", "u0_2", "u1_2"},
    "rad/s": {"omega", "omega_d", "omega_max", "wx", "wy", "u0_1", "u1_1", "d1_frequency", "d2_frequency"},
    "s": {"application_time", "mpc_solve_time", "d1_hold", "d2_hold"},
}


@pytest.mark.parametrize("name", NAMES)
def test_every_variable_has_a_description_and_its_unit(fmus, name):
    root = ElementTree.fromstring(zipfile.ZipFile(fmus[name]).read("modelDescription.xml"))
    declared = {t.get("name"): t.find("Real").get("unit") for t in root.iter("SimpleType") if t.find("Real") is not None}
    units = {u.get("name") for u in root.iter("Unit")}
    expected = {n: u for u, ns in UNITS.items() for n in ns}
    seen = set()
    for sv in root.find("ModelVariables").findall("ScalarVariable"):
        var = sv.get("name")
        assert sv.get("description", "").strip(), f"{name}.{var}: no description"
        real = sv.find("Real")
        if real is None:
            continue
        unit = real.get("unit") or declared.get(real.get("declaredType"))
        if var in DIMENSIONLESS[name]:
            assert unit is None, f"{name}.{var} is dimensionless but has unit {unit}"
        else:
            assert unit in units, f"{name}.{var}: no (declared) unit"
            if var in expected:
                assert unit == expected[var], f"{name}.{var}: unit {unit}, expected {expected[var]}"
                seen.add(var)
    assert seen, "no variable with a prescribed unit checked"


def test_guid_is_deterministic_and_scenario_specific(fmus, tmp_path):
    again = build_all(Scenario.preset("paper"), "corrected", tmp_path / "again")
    data = Scenario.preset("paper").to_dict()
    data["initial"]["pose"] = [1.0, -1.0, 0.5]
    other = build_all(Scenario.from_dict(data), "corrected", tmp_path / "other")
    guid = {p.stem: read_model_description(str(p)).guid for p in fmus.values()}
    assert {p.stem: read_model_description(str(p)).guid for p in again} == guid
    other_guid = {p.stem: read_model_description(str(p)).guid for p in other}
    assert all(other_guid[n] != guid[n] for n in NAMES), (guid, other_guid)
    assert len(set(guid.values())) == 3


# ----------------------------------------------------------- the C host
def c_host_run(exe: Path, fmu_dir: Path, inst: Fmu, inputs: np.ndarray, tmp_path: Path) -> np.ndarray:
    """Run the C host on ``fmu_dir`` with an empty environment, the per-step ``inputs`` and every output."""
    name = inst.md.coSimulation.modelIdentifier
    by_type = {t: [n for n in inst.outputs if inst.vars[n].type == t] for t in ("Real", "Integer", "Boolean")}
    args = ["--steps", str(len(inputs)), "--dt", repr(DT)]
    for typ, opt in (("Real", "--get"), ("Integer", "--get-int"), ("Boolean", "--get-bool")):
        if by_type[typ]:
            args += [opt, ",".join(str(inst.vars[n].valueReference) for n in by_type[typ])]
    if INPUTS[name]:
        table = tmp_path / f"{name}-inputs.txt"
        lines = [" ".join(str(inst.vars[n].valueReference) for n in INPUTS[name])]
        lines += [" ".join(repr(float(x)) for x in row) for row in inputs]
        table.write_text("\n".join(lines) + "\n")
        args += ["--inputs", str(table)]
    proc = subprocess.run([*empty_environment(), str(exe), str(fmu_dir), *args],
                          capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    lines = proc.stdout.splitlines()
    assert lines[-1] == "DONE"
    rows = np.array([[float(x) for x in line.split()[2:]] for line in lines if line.startswith("T ")])
    order = by_type["Real"] + by_type["Integer"] + by_type["Boolean"]
    return rows[:, [order.index(n) for n in inst.outputs]]  # back to the table order


@pytest.mark.parametrize("name", NAMES)
def test_c_host_matches_fmpy(fmi2_host, fmu_dirs, closed_loop, name, tmp_path):
    inputs = closed_loop[name][:1000]
    inst = open_fmu(fmu_dirs, name)
    ref = inst.drive(inputs)
    inst.free()
    host = c_host_run(fmi2_host, fmu_dirs[name], inst, inputs, tmp_path)
    assert host.shape == ref.shape == (1000, len(inst.outputs))
    assert np.all(np.isfinite(host))
    assert_same_run(inst, host, ref)


# ------------------------------------------------------------- libcosim
@pytest.mark.parametrize("name", NAMES)
def test_libcosim_matches_fmpy(fmus, fmu_dirs, closed_loop, name):
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimManipulator import CosimManipulator
    from libcosimpy.CosimObserver import CosimObserver
    from libcosimpy.CosimSlave import CosimLocalSlave

    inputs = closed_loop[name][:1000]
    inst = open_fmu(fmu_dirs, name)
    ref = inst.drive(inputs)
    inst.free()
    vr = {n: v.valueReference for n, v in inst.vars.items()}
    log_output_level(CosimLogLevel.ERROR)
    execution = CosimExecution.from_step_size(step_size=1_000_000)  # ns
    index = execution.add_local_slave(CosimLocalSlave(fmu_path=str(fmus[name]), instance_name=name))
    observer = CosimObserver.create_last_value()
    execution.add_observer(observer)
    override = CosimManipulator.create_override()
    execution.add_manipulator(override)
    by_type = {t: [n for n in inst.outputs if inst.vars[n].type == t] for t in ("Real", "Integer", "Boolean")}
    rows = []
    for row in inputs:
        if INPUTS[name]:
            assert override.slave_real_values(index, [vr[n] for n in INPUTS[name]], list(row))
        assert execution.step(1)
        got = dict(zip(by_type["Real"], observer.last_real_values(index, [vr[n] for n in by_type["Real"]])))
        if by_type["Integer"]:
            got.update(zip(by_type["Integer"],
                           observer.last_integer_values(index, [vr[n] for n in by_type["Integer"]])))
        if by_type["Boolean"]:
            got.update(zip(by_type["Boolean"],
                           observer.last_boolean_values(index, [vr[n] for n in by_type["Boolean"]])))
        rows.append([float(got[n]) for n in inst.outputs])
    (got_v, got_t), (ref_v, ref_t) = comparable(inst, np.array(rows)), comparable(inst, ref)
    # libcosim's time is integer ns, converted to seconds in its own way: t_k and h_k differ from fmpy's in the last
    # bit at some steps, which moves the controller's outputs by about 1e-11 (the law's response to rounding noise
    # stays below 1e-6: tests/test_closed_loop.py), far below what a wrong value transfer would give
    np.testing.assert_allclose(got_v, ref_v, rtol=0, atol=1e-9)
    assert np.array_equal(got_t, ref_t)


# ------------------------------------------------------------ FMU state
def _rollback(fmu_dirs, closed_loop, name: str, t_save: float, seconds: float = 1.0):
    """Run to t_save, save and serialise, run ``seconds``, restore, rerun; a fresh instance from the bytes."""
    inputs = closed_loop[name]
    k0, k1 = round(t_save / DT), round((t_save + seconds) / DT)
    a = open_fmu(fmu_dirs, name, "a")
    a.drive(inputs[:k0])
    state = a.fmu.getFMUstate()
    blob = a.fmu.serializeFMUstate(state)
    first = a.drive(inputs[k0:k1])
    a.fmu.setFMUstate(state)
    a.k = k0
    again = a.drive(inputs[k0:k1])
    b = open_fmu(fmu_dirs, name, "b")
    b.drive(inputs[:3] * 0.5)  # another history, overwritten by the state
    b.fmu.setFMUstate(b.fmu.deSerializeFMUstate(blob))
    b.k = k0
    fresh = b.drive(inputs[k0:k1])
    a.fmu.freeFMUstate(state)
    a.free()
    b.free()
    return a, first, again, fresh


# 1 s: MPC phase at an MPC instant (warm start); 1.025 s: inside an application interval (held command);
# 5 s: state feedback
@pytest.mark.parametrize("t_save", [1.0, 1.025, 5.0])
def test_controller_state_rollback_and_serialisation(fmu_dirs, closed_loop, t_save):
    inst, first, again, fresh = _rollback(fmu_dirs, closed_loop, "UnicycleController", t_save)
    assert_same_run(inst, first, again)
    assert_same_run(inst, first, fresh)
    mode, calls = first[:, inst.outputs.index("mode")], first[:, inst.outputs.index("mpc_calls")]
    if t_save < 3.0:  # inside the MPC phase: warm start and held command are part of the state
        assert np.all(mode == 1) and calls[-1] > calls[0] and np.any(comparable(inst, first)[1])
    else:
        assert np.all(mode == 0)


@pytest.mark.parametrize("t_save", [1.0, 5.0])
def test_plant_state_rollback_and_serialisation(fmu_dirs, closed_loop, t_save):
    inst, first, again, fresh = _rollback(fmu_dirs, closed_loop, "UnicyclePlant", t_save)
    assert_same_run(inst, first, again)
    assert_same_run(inst, first, fresh)
    assert not np.array_equal(first[0], first[-1])  # it moved


def refused(inst: Fmu, blob: bytes) -> str:
    """Deserialise ``blob`` (and set it if that passed); assert fmi2Error; return the log text of the refusal."""
    handle = ctypes.c_void_p()
    inst.messages.clear()
    status = inst.dll.fmi2DeSerializeFMUstate(inst.c, ctypes.create_string_buffer(blob, len(blob)),
                                              ctypes.c_size_t(len(blob)), ctypes.byref(handle))
    if status == OK:
        status = inst.dll.fmi2SetFMUstate(inst.c, handle)
        inst.fmu.freeFMUstate(handle)
    assert status == ERROR, inst.messages
    return " ".join(m for _, m in inst.messages)


def test_forged_or_foreign_states_are_refused_and_the_controller_goes_on(fmu_dirs, closed_loop):
    """A state naming a design file outside the FMU, a state of another variant, a plant state: each is refused
    with the reason, and the controller's next outputs equal those of a twin that never saw them."""
    inputs = closed_loop["UnicycleController"]
    plant = open_fmu(fmu_dirs, "UnicyclePlant", "plant")
    plant.drive(closed_loop["UnicyclePlant"][:5])
    plant_blob = bytes(plant.fmu.serializeFMUstate(plant.fmu.getFMUstate()))
    plant.free()
    twin = open_fmu(fmu_dirs, "UnicycleController", "twin")
    a = open_fmu(fmu_dirs, "UnicycleController", "a")  # made last: fmpy's logger proxy reports to it
    a.drive(inputs[:1020]), twin.drive(inputs[:1020])  # MPC phase, inside an application interval
    good = bytes(a.fmu.serializeFMUstate(a.fmu.getFMUstate()))
    text = refused(a, tamper_state(good, lambda p: p["variables"].update(variant="../../../../etc/passwd")))
    assert "'variant'" in text and "must be one of" in text
    text = refused(a, tamper_state(good, lambda p: p["variables"].update(variant="paper")))
    assert "internal" in text  # the paper law's state has another shape
    assert "belongs to model 'UnicyclePlant'" in refused(a, plant_blob)
    assert_same_run(a, a.drive(inputs[1020:1100]), twin.drive(inputs[1020:1100]))
    a.free()
    twin.free()


def test_a_string_parameter_that_is_not_utf8_is_refused(fmu_dirs):
    inst = Fmu(fmu_dirs["UnicycleController"])
    ref = (fmi2ValueReference * 1)(inst.vars["variant"].valueReference)
    assert inst.dll.fmi2SetString(inst.c, ref, ctypes.c_size_t(1), (ctypes.c_char_p * 1)(b"corr\xe9cted")) == ERROR
    assert "not valid UTF-8" in inst.last()[1]
    assert inst.setup() == OK  # the start value is still there
    inst.free()


# --------------------------------------------------- reset, instances, cycles
OTHER_PARAMS = {"UnicycleReference": {"kind": "circle", "radius": 0.5},
                "UnicycleController": {"variant": "paper"},
                "UnicyclePlant": {"x0": -1.0, "method": "rk4", "substeps": 4}}


@pytest.mark.parametrize("name", NAMES)
def test_reset_equals_a_fresh_instance(fmu_dirs, closed_loop, name):
    inputs = closed_loop[name][:400]
    solo = open_fmu(fmu_dirs, name, "solo")
    fresh = solo.drive(inputs)
    solo.free()
    a = open_fmu(fmu_dirs, name, "a", **OTHER_PARAMS[name])
    other = a.drive(inputs[::-1] * 0.9)
    a.fmu.reset()
    assert a.setup() == OK, a.last()
    assert_same_run(a, a.drive(inputs), fresh)
    assert not np.array_equal(comparable(a, other)[0], comparable(a, fresh)[0])
    a.free()


@pytest.mark.parametrize("name", NAMES)
def test_two_instances_are_independent(fmu_dirs, closed_loop, name):
    inputs = closed_loop[name][:300]
    solo = open_fmu(fmu_dirs, name, "solo")
    ref = solo.drive(inputs)
    solo.free()
    a = open_fmu(fmu_dirs, name, "a")
    b = open_fmu(fmu_dirs, name, "b", **OTHER_PARAMS[name])
    rows_a, rows_b = [], []
    for k in range(len(inputs)):
        rows_a.append(a.drive(inputs[k:k + 1])[0])
        rows_b.append(b.drive(inputs[len(inputs) - 1 - k:len(inputs) - k] * 0.9)[0])
    assert_same_run(a, np.array(rows_a), ref)
    assert not np.array_equal(comparable(b, np.array(rows_b))[0], comparable(a, ref)[0])
    a.free()
    b.free()


CYCLES = """if True:
    import sys
    from pathlib import Path
    sys.path.insert(0, sys.argv[3])
    from test_product_fmus import Fmu

    def rss_kb():
        for line in open("/proc/self/status"):
            if line.startswith("VmRSS:"):
                return int(line.split()[1])

    for k in range(int(sys.argv[2])):
        inst = Fmu(Path(sys.argv[1]), f"cycle{k}")
        assert inst.setup() == 0
        for _ in range(10):
            assert inst.step() == 0
        inst.free()
        if k == 0:
            first = rss_kb()
    print("RSS", first, rss_kb())
"""


@pytest.mark.parametrize("name", NAMES)
def test_instantiate_free_cycles_in_one_process(fmu_dirs, name):
    proc = subprocess.run([sys.executable, "-c", CYCLES, str(fmu_dirs[name]), "100", str(TESTS)],
                          capture_output=True, text=True, timeout=900)
    assert proc.returncode == 0, proc.stderr[-3000:]
    first, last = map(int, proc.stdout.split("RSS")[-1].split())
    assert last - first < 50 * 1024, (first, last)


# ------------------------------------------------------------ bad inputs
BAD_INPUTS = [("UnicycleController", n) for n in CONTROLLER_INPUTS] + [("UnicyclePlant", n) for n in PLANT_INPUTS]


@pytest.mark.parametrize("value", [math.nan, math.inf, -math.inf], ids=["nan", "inf", "-inf"])
@pytest.mark.parametrize("name,variable", BAD_INPUTS, ids=[f"{n[7:]}-{v}" for n, v in BAD_INPUTS])
def test_non_finite_input_is_error_naming_the_variable(fmu_dirs, closed_loop, name, variable, value):
    inst = open_fmu(fmu_dirs, name)
    inst.drive(closed_loop[name][:5])
    reals = [n for n in inst.outputs if inst.vars[n].type == "Real"]
    before, previous = inst.values(reals), inst.get([variable])
    assert inst.set(variable, value) == ERROR
    status, message = inst.last()
    assert status == ERROR and f"'{variable}'" in message and "must be finite" in message, message
    assert inst.get([variable]) == previous  # the bad value is not stored
    assert inst.step() == ERROR  # no stepping on after an error ...
    after = inst.values(reals)
    assert after == before and all(math.isfinite(x) for x in after)  # ... and never a NaN output
    inst.free()


BAD_PARAMETERS = [
    ("UnicyclePlant", {"d_max": 1.0}, ["'d_max'", "0 < d_max < 1"]),
    ("UnicyclePlant", {"d1_offset": -0.5, "d1_amplitude": 0.5}, ["d1", "can reach -1", "must stay > -1"]),
    ("UnicyclePlant", {"d1_offset": 0.6}, ["d1", "can reach 0.7", "above d_max = 0.6"]),
    ("UnicyclePlant", {"method": "foo"}, ["'method'", "'foo'", "must be one of euler, rk4"]),
    ("UnicyclePlant", {"substeps": 0}, ["'substeps'", "must be in [1, 10000]"]),
    # found by the long FMU fuzz: 2^31 - 1 sub-steps per step kept the host waiting
    ("UnicyclePlant", {"substeps": 2 ** 31 - 1}, ["'substeps'", "must be in [1, 10000]"]),
    ("UnicycleController", {"variant": "foo"}, ["'variant'", "'foo'", "must be one of"]),
    ("UnicycleReference", {"kind": "foo"}, ["'kind'", "'foo'", "must be one of figure_eight, circle"]),
    ("UnicycleReference", {"kind": "circle", "radius": 0.0}, ["radius must be > 0"]),
    ("UnicycleReference", {"kind": "circle", "radius": -1.0}, ["radius must be > 0"]),
]


@pytest.mark.parametrize("name,params,texts", BAD_PARAMETERS,
                         ids=[f"{n[7:]}-{'-'.join(f'{k}={v}' for k, v in p.items())}" for n, p, _ in BAD_PARAMETERS])
def test_invalid_parameters_are_error_at_exit_initialization(fmu_dirs, name, params, texts):
    inst = Fmu(fmu_dirs[name])
    assert inst.setup(**params) == ERROR
    status, message = inst.last()
    assert status == ERROR and "fmi2ExitInitializationMode" in message, message
    assert all(t in message for t in texts), message
    assert inst.step() == ERROR
    assert all(math.isfinite(x) for x in inst.values([n for n in inst.outputs if inst.vars[n].type == "Real"]))
    inst.free()


@pytest.mark.parametrize("h", [0.0, -DT, math.nan, math.inf], ids=["zero", "negative", "nan", "inf"])
@pytest.mark.parametrize("name", NAMES)
def test_non_positive_or_non_finite_step_is_error(fmu_dirs, name, h):
    inst = open_fmu(fmu_dirs, name)
    assert inst.step(h) == ERROR
    assert "communicationStepSize" in inst.last()[1]
    inst.free()


@pytest.mark.parametrize("name", NAMES)
def test_time_that_does_not_continue_is_error(fmu_dirs, closed_loop, name):
    for t in (0.5, 9 * DT, math.nan):  # a jump ahead, a step back, no time at all
        inst = open_fmu(fmu_dirs, name)
        inst.drive(closed_loop[name][:10])
        assert inst.step(t=t) == ERROR
        status, message = inst.last()
        assert status == ERROR and "does not continue" in message, message
        inst.free()


@pytest.mark.parametrize("name", NAMES)
def test_calls_in_the_wrong_state(fmu_dirs, name):
    """FMI 2.0: a function called in a state where it is not allowed returns fmi2Error."""
    output = {"UnicycleReference": "x_d", "UnicycleController": "v", "UnicyclePlant": "x"}[name]
    fixed = {"UnicycleReference": ("ax", 2.0), "UnicycleController": ("variant", "paper"),
             "UnicyclePlant": ("x0", 0.0)}[name]
    inst = Fmu(fmu_dirs[name])
    assert inst.step() == ERROR  # doStep before fmi2EnterInitializationMode
    inst.free()
    inst = Fmu(fmu_dirs[name])
    inst.fmu.setupExperiment(startTime=0.0)
    inst.fmu.enterInitializationMode()
    assert inst.step() == ERROR  # doStep in initialization mode
    inst.free()
    inst = open_fmu(fmu_dirs, name)
    assert inst.set(output, 1.0) == ERROR and "only inputs and parameters" in inst.last()[1]
    inst.free()
    inst = open_fmu(fmu_dirs, name)
    assert inst.set(*fixed) == ERROR and "fixed parameters" in inst.last()[1]
    inst.free()
    inst = open_fmu(fmu_dirs, name)
    assert inst.step() == OK
    assert inst.dll.fmi2Terminate(inst.c) == OK
    assert inst.step() == ERROR  # doStep after fmi2Terminate
    inst.fmu.freeInstance()


# ---------------------------------------------- the controller equals the law
def test_controller_fmu_equals_the_in_process_law_over_40_s(fmu_dirs, closed_loop, design):
    inputs = closed_loop["UnicycleController"]
    inst = open_fmu(fmu_dirs, "UnicycleController")
    names = ["v", "omega", *DIAGNOSTIC_NAMES]
    fmu = inst.drive(inputs, names)
    inst.free()
    law = ControlLaw(design)
    ref = np.array([(v, w, *diag.values()) for v, w, diag in
                    (law.step(k * DT, row[:3], row[3:], DT) for k, row in enumerate(inputs.tolist()))], float)
    assert fmu.shape == ref.shape == (40001, len(names))
    j = names.index(WALL_TIME)
    # the same law on the same inputs in the same process: the same doubles
    np.testing.assert_array_equal(np.delete(fmu, j, axis=1), np.delete(ref, j, axis=1))
    assert np.array_equal(fmu[:, j] > 0, ref[:, j] > 0)  # the MPC solved at the same steps
    mode = fmu[:, names.index("mode")]
    assert mode[0] == 1 and mode[-1] == 0


# ------------------------------------------- the orchestrator as Python host
def test_orchestrator_host_and_in_process_objects_keep_working(fmus):
    """The orchestrator imports fmu_src and then runs the FMUs in the same process: both keep working."""
    code = """if True:
        import sys, warnings
        import numpy as np
        from fmu_src.design import design
        from fmu_src.scenario import Scenario
        from orchestrator import cosim, inprocess
        warnings.simplefilter("ignore")
        mods = {n: m for n, m in sys.modules.items() if n.split(".")[0] in ("fmu_src", "plant_model")}
        sc = Scenario.preset("paper")
        d = design(sc, "corrected")
        fmu, _ = cosim.simulate(sc, "corrected", 0.3, 1e-3, fmu_dir=sys.argv[1])
        assert all(sys.modules[n] is m for n, m in mods.items())
        ref, _ = inprocess.simulate(sc, d, 0.3, 1e-3)  # host objects made before the FMUs ran
        names = [n for n in ref.dtype.names if n != "mpc_solve_time"]
        err = max(float(np.max(np.abs(fmu[n].astype(float) - ref[n].astype(float)))) for n in names)
        print("MAXERR", err, int(ref["mode"][0]))
    """
    proc = subprocess.run([sys.executable, "-c", code, str(next(iter(fmus.values())).parent)],
                          capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    err, mode = proc.stdout.split("MAXERR")[-1].split()
    assert float(err) == 0.0 and mode == "1"  # the same run, to the last bit


def test_controller_run_time_needs_no_offline_tools(fmus):
    """The controller FMU runs the law from its design resources: neither cvxpy nor scipy is imported."""
    code = ("import sys; from fmpy import simulate_fmu; "
            f"simulate_fmu({str(fmus['UnicycleController'])!r}, stop_time=0.002, output_interval=1e-3); "
            "print(sorted(m for m in ('cvxpy', 'scipy', 'clarabel') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip().splitlines()[-1] == "[]"


def test_a_controller_built_with_an_unverified_design_says_so(scenario, tmp_path, monkeypatch):
    """Built with allow_unverified from a design whose LMI check really fails (a stricter bound tolerance than
    the solver's solution meets), the controller FMU warns at initialisation, naming the failing inequalities."""
    from fmu_src import lmi

    monkeypatch.setattr(lmi, "BOUND_TOL", -1e-3)
    build_all(scenario, "corrected", tmp_path / "fmus", allow_unverified=True)
    folder = tmp_path / "x"
    with zipfile.ZipFile(tmp_path / "fmus" / "UnicycleController.fmu") as zf:
        zf.extractall(folder)
    for so in (folder / "binaries" / "linux64").glob("*.so"):
        so.chmod(0o755)
    inst = Fmu(folder)
    assert inst.setup() == 1  # fmi2Warning
    assert "input_bound_slack_max" in inst.last()[1] and "--allow-unverified" in inst.last()[1]
    assert inst.step() == OK
    inst.free()


def test_the_reference_refuses_times_beyond_its_range_at_once(fmu_dirs):
    """Found by the fuzz: a step of 1e300 s kept the host waiting in the heading unwrapping.  Start times and steps
    beyond MAX_TIME = 1e6 s are errors; a start at 1e5 s is answered (numpy unwrapping)."""
    inst = Fmu(fmu_dirs["UnicycleReference"])
    assert inst.dll.fmi2SetupExperiment(inst.c, 0, fmi2Real(0.0), fmi2Real(2e6), 0, fmi2Real(0.0)) == ERROR
    assert "outside the model's time range [-1e+06, 1e+06] s" in inst.last()[1]
    inst.free()
    inst = Fmu(fmu_dirs["UnicycleReference"])
    assert inst.dll.fmi2SetupExperiment(inst.c, 0, fmi2Real(0.0), fmi2Real(1e5), 0, fmi2Real(0.0)) == OK
    assert inst.dll.fmi2EnterInitializationMode(inst.c) == OK and inst.dll.fmi2ExitInitializationMode(inst.c) == OK
    assert all(math.isfinite(v) for v in inst.get(["x_d", "y_d", "theta_d", "v_d", "omega_d"]))
    assert inst.step(1e300, t=1e5) == ERROR
    assert "beyond the model's time range" in inst.last()[1]
    inst.free()

"""The native FMUs (``fmu_src.native.package``, issue 7): the plant and the reference against their Python models,
the binaries, and the FMI 2.0 layer ``fmu_src/native/fmi2_layer.c`` that all three share.

* Numbers: the native plant equals ``plant_model`` to 1e-12 over the 40 s paper inputs and a piecewise-random RK4
  case (the SplitMix64 draw of ``plant_model.perturbations`` in both); the native reference equals
  ``fmu_src.reference`` to 1e-12 for the figure-eight and the circle, also after a long first jump (numpy's
  unwrapping path).
* Binaries and descriptions: the ELF dynamic section of each binary names only libc and libm; each FMU passes
  ``unicycle-cosim check``'s checks (FMI 2.0 XSD, fmpy validation, a 10-step run), fmu-manipulation-toolbox's
  check, and has the variables of the pythonfmu kind, value references included, with its own GUID.
* The layer: the generic FMU tests of ``tests/test_product_fmus.py`` run here on the native FMUs (the fixtures
  ``fmus``, ``fmu_dirs`` and ``closed_loop`` below take the place of the pythonfmu ones): C host under ``env -i``,
  libcosimpy, state rollback, reset, two instances, instantiate/free cycles, non-finite inputs, bad parameters,
  steps, times and calls in the wrong state.  Here besides: truncated, bit-flipped, forged and other-model state
  blobs are fmi2Error and leave the instance as it was; 1,000 instantiate/free cycles in the C host with flat RSS;
  bad inputs are fmi2Error with their message in the C host too.
"""
from __future__ import annotations

import ctypes
import math
import shutil
import struct
import subprocess
import sys
import zipfile
from pathlib import Path
from xml.etree import ElementTree

import numpy as np
import pytest
from conftest import fmi2_callbacks
from fmpy import read_model_description
from fmpy.fmi2 import fmi2Real
from test_product_fmus import (  # noqa: F401 - the generic tests, collected here on the native FMUs
    NAMES, Fmu, _rollback, assert_same_run, open_fmu, refused, test_c_host_matches_fmpy, test_calls_in_the_wrong_state,
    test_every_variable_has_a_description_and_its_unit, test_instantiate_free_cycles_in_one_process,
    test_invalid_parameters_are_error_at_exit_initialization, test_libcosim_matches_fmpy,
    test_non_finite_input_is_error_naming_the_variable, test_non_positive_or_non_finite_step_is_error,
    test_plant_state_rollback_and_serialisation, test_reset_equals_a_fresh_instance,
    test_the_reference_refuses_times_beyond_its_range_at_once, test_time_that_does_not_continue_is_error,
    test_two_instances_are_independent)

import plant_model
from orchestrator.check.hosts import empty_environment
from fmu_src.reference import reference_from_dict
from orchestrator.check.compliance import check_fmu

DT = 1e-3
OK, ERROR = 0, 3
PLANT_OUT = ("x", "y", "theta", "d1", "d2")
REFERENCE_OUT = ("x_d", "y_d", "theta_d", "v_d", "omega_d")


# ------------------------------------------------------------------ fixtures (the generic tests use them too)
@pytest.fixture(scope="session")
def fmus(native_fmu_dir) -> dict[str, Path]:
    """The three native FMU archives."""
    return {p.stem: p for p in sorted(native_fmu_dir.glob("*.fmu"))}


@pytest.fixture(scope="session")
def fmu_dirs(fmus, tmp_path_factory) -> dict[str, Path]:
    """Each native FMU extracted once."""
    dirs = {}
    for name, path in fmus.items():
        target = tmp_path_factory.mktemp(f"native_{name}")
        with zipfile.ZipFile(path) as zf:
            zf.extractall(target)
        (target / "binaries" / "linux64" / f"{name}.so").chmod(0o755)
        dirs[name] = target
    return dirs


@pytest.fixture(scope="session")
def closed_loop(scenario, designs) -> dict[str, np.ndarray]:
    """Inputs of the in-process 40 s paper run: controller rows k = 0..N, plant rows k = 0..N-1."""
    from orchestrator import inprocess

    signals, _ = inprocess.simulate(scenario, designs["corrected"], 40.0, DT)
    columns = lambda names: np.column_stack([signals[n].astype(float) for n in names])  # noqa: E731
    ctrl = columns(("x", "y", "theta", "x_d", "y_d", "theta_d", "v_d", "omega_d"))
    return {"UnicycleController": ctrl, "UnicyclePlant": columns(("v", "omega"))[:-1],
            "UnicycleReference": np.zeros((len(ctrl), 0))}


# ------------------------------------------------------------------ the plant and the reference
def python_plant(params: dict, pose0, inputs: np.ndarray) -> np.ndarray:
    """x, y, theta, d1, d2 after each step of ``plant_model`` with the FMU's parameters ``params`` (the step from
    t = k DT to t + DT, the perturbations at t + DT, as a host steps the FMU)."""
    profiles = []
    for i in (1, 2):
        kind = params[f"d{i}_kind"]
        fields = {"constant": ("value",), "sinusoid": ("offset", "amplitude", "frequency", "phase"),
                  "piecewise_random": ("low", "high", "hold", "seed")}[kind]
        profiles.append(plant_model.perturbation_from_dict(
            {"kind": kind, **{f: params[f"d{i}_{f}"] for f in fields}}))
    plant = plant_model.UnicyclePlant(pose0, *profiles, params["method"], params["substeps"])
    rows = []
    for k, (v, w) in enumerate(inputs.tolist()):
        t = k * DT
        plant.step(t, DT, v, w)
        rows.append((*plant.pose, profiles[0](t + DT), profiles[1](t + DT)))
    return np.array(rows)


def test_plant_equals_plant_model_over_the_40_s_paper_inputs(fmu_dirs, closed_loop, scenario):
    inputs = closed_loop["UnicyclePlant"]
    inst = open_fmu(fmu_dirs, "UnicyclePlant")
    params = {n: inst.get([n])[0] for n in inst.vars if inst.vars[n].causality == "parameter"}
    native = inst.drive(inputs, PLANT_OUT)
    inst.free()
    params = {k: v.decode() if isinstance(v, bytes) else v for k, v in params.items()}
    assert params["d1_kind"] == "sinusoid" and params["method"] == "euler"  # the paper's plant
    ref = python_plant(params, scenario.pose0, inputs)
    assert native.shape == ref.shape == (40000, 5)
    np.testing.assert_allclose(native, ref, rtol=0, atol=1e-12)
    assert np.ptp(native[:, 0]) > 1.0  # it went round the figure


PIECEWISE_RK4 = {"d1_kind": "piecewise_random", "d1_low": -0.6, "d1_high": 0.5, "d1_hold": 0.37, "d1_seed": 5,
                 "d2_kind": "piecewise_random", "d2_low": -0.4, "d2_high": 0.6, "d2_hold": 0.9, "d2_seed": -7,
                 "method": "rk4", "substeps": 3}


def test_plant_equals_plant_model_with_piecewise_random_perturbations_and_rk4(fmu_dirs, closed_loop, scenario):
    inputs = closed_loop["UnicyclePlant"][:20000]
    inst = open_fmu(fmu_dirs, "UnicyclePlant", **PIECEWISE_RK4)
    native = inst.drive(inputs, PLANT_OUT)
    inst.free()
    ref = python_plant({**PIECEWISE_RK4, "d1_seed": 5, "d2_seed": -7}, scenario.pose0, inputs)
    np.testing.assert_allclose(native, ref, rtol=0, atol=1e-12)
    d1 = native[:, 3]
    assert len(np.unique(d1)) == math.ceil(20.0 / 0.37)  # one draw per hold interval, each its own
    assert -0.6 <= d1.min() and d1.max() <= 0.5


def test_the_piecewise_random_draws_are_splitmix64():
    """The generator the C plant implements, from its definition (not from the product's code): SplitMix64
    outputs with the known first values of seed 0, and the top 53 bits scaled to [0, 1)."""
    from plant_model.perturbations import _uniform

    mask, gamma = 2 ** 64 - 1, 0x9E3779B97F4A7C15

    def mix(z):
        z = ((z ^ (z >> 30)) * 0xBF58476D1CE4E5B9) & mask
        z = ((z ^ (z >> 27)) * 0x94D049BB133111EB) & mask
        return z ^ (z >> 31)

    assert mix(gamma) == 0xE220A8397B1DCDAF  # the first SplitMix64 output of state 0 (published test vector)
    start = mix(gamma)
    for k in (0, 1, 7, 2 ** 40):
        assert _uniform(0, k) == (mix((start + (k + 1) * gamma) & mask) >> 11) / 2 ** 53
    assert _uniform(-1, 3) == _uniform(2 ** 64 - 1, 3)  # seeds modulo 2^64


@pytest.mark.parametrize("spec", [{"kind": "figure_eight"},
                                  {"kind": "circle", "radius": 0.8, "omega": -0.45, "phase": 1.0, "cx": 0.2}],
                         ids=["figure_eight", "circle"])
@pytest.mark.parametrize("t0", [0.0, 1000.0], ids=["t0=0", "t0=1000"])
def test_reference_equals_the_reference_module(fmu_dirs, spec, t0):
    """40 s (10 s after a start at 1000 s, where the first sample unwraps 50,000 increments as numpy does)."""
    n = 40000 if t0 == 0.0 else 10000
    inst = Fmu(fmu_dirs["UnicycleReference"])
    inst.dll.fmi2SetupExperiment(inst.c, 0, fmi2Real(0.0), fmi2Real(t0), 0, fmi2Real(0.0))
    inst.fmu.enterInitializationMode()
    for key, value in spec.items():
        assert inst.set(key, value) == OK, inst.last()
    assert inst.dll.fmi2ExitInitializationMode(inst.c) == OK, inst.last()
    first = inst.get(list(REFERENCE_OUT))
    native = [first]
    for k in range(n):
        assert inst.step(t=t0 + k * DT) == OK, inst.last()
        native.append(inst.get(list(REFERENCE_OUT)))
    inst.free()
    ref = reference_from_dict(spec)
    expected = [(s.x, s.y, s.theta, s.v, s.omega) for s in (ref.sample(t0 + k * DT) for k in range(n + 1))]
    np.testing.assert_allclose(np.array(native), np.array(expected), rtol=0, atol=1e-12)
    theta = np.array(native)[:, 2]
    assert np.max(np.abs(np.diff(theta))) < 0.1  # continuous: no 2 pi jumps


def test_reference_state_rollback_and_serialisation(fmu_dirs, closed_loop):
    inst, first, again, fresh = _rollback(fmu_dirs, closed_loop, "UnicycleReference", 5.0)
    assert_same_run(inst, first, again)
    assert_same_run(inst, first, fresh)


def test_a_table_reference_is_refused_with_a_clear_message(fmu_dirs):
    inst = Fmu(fmu_dirs["UnicycleReference"])
    assert inst.setup(kind="table") == ERROR
    assert "'table' is not supported by the native reference FMU" in inst.last()[1]
    inst.free()


# ------------------------------------------------------------------ binaries and descriptions
def elf_needed(path: Path) -> list[str]:
    """The DT_NEEDED entries of an ELF64 little-endian shared library, read from its dynamic section."""
    data = path.read_bytes()
    assert data[:4] == b"\x7fELF" and data[4] == 2 and data[5] == 1, "not an ELF64 little-endian file"
    shoff, = struct.unpack_from("<Q", data, 0x28)
    shentsize, shnum = struct.unpack_from("<HH", data, 0x3A)
    sections = [struct.unpack_from("<IIQQQQIIQQ", data, shoff + i * shentsize) for i in range(shnum)]
    needed = []
    for _, kind, _, _, offset, size, link, _, _, entsize in sections:
        if kind != 6:  # SHT_DYNAMIC
            continue
        strtab = sections[link][4]
        for at in range(offset, offset + size, entsize):
            tag, value = struct.unpack_from("<qQ", data, at)
            if tag == 1:  # DT_NEEDED
                end = data.index(b"\0", strtab + value)
                needed.append(data[strtab + value:end].decode())
    return needed


@pytest.mark.parametrize("name", NAMES)
def test_binaries_need_only_libc_and_libm(fmu_dirs, name):
    needed = elf_needed(fmu_dirs[name] / "binaries" / "linux64" / f"{name}.so")
    assert needed and set(needed) <= {"libc.so.6", "libm.so.6"}, needed
    assert list((fmu_dirs[name] / "binaries").rglob("*.so")) == [fmu_dirs[name] / "binaries" / "linux64" /
                                                                 f"{name}.so"]


@pytest.mark.parametrize("name", NAMES)
def test_compliance_check_passes(fmus, name):
    """``unicycle-cosim check``: FMI 2.0 XSD, fmpy's validation, state capabilities, descriptions, a 10-step run."""
    assert check_fmu(fmus[name]) == []


@pytest.mark.parametrize("name", NAMES)
def test_fmu_manipulation_toolbox_check(fmus, name):
    exe = Path(sys.executable).with_name("fmutool")
    proc = subprocess.run([str(exe), "-input", str(fmus[name]), "-check"], capture_output=True, text=True,
                          timeout=300)
    out = proc.stdout + proc.stderr
    assert "compliant with FMI-2.0" in out and "No semantic error" in out, out


def _description(fmu: Path) -> ElementTree.Element:
    return ElementTree.fromstring(zipfile.ZipFile(fmu).read("modelDescription.xml"))


@pytest.mark.parametrize("name", NAMES)
def test_same_variables_and_structure_as_the_python_kind(fmus, product_fmu_dir, name):
    native, python = _description(fmus[name]), _description(product_fmu_dir / f"{name}.fmu")
    for tag in ("ModelVariables", "ModelStructure", "UnitDefinitions", "TypeDefinitions"):
        a, b = native.find(tag), python.find(tag)
        assert ElementTree.tostring(a) == ElementTree.tostring(b), tag
    assert native.get("guid") != python.get("guid")
    cs = native.find("CoSimulation")
    assert cs.get("needsExecutionTool") == "false" and cs.get("modelIdentifier") == name


def test_guid_is_content_derived_and_checked(fmus, fmu_dirs, tmp_path):
    from fmu_src.native.package import build_model
    from fmu_src.fmi.package import start_values
    from fmu_src.scenario import Scenario

    starts = start_values(Scenario.preset("paper"), "corrected")["UnicyclePlant"]
    work, out = tmp_path / "work", tmp_path / "out"
    work.mkdir(), out.mkdir()
    again = build_model("UnicyclePlant", starts, {}, work, out, {"scenario.json": b"{}"})
    assert read_model_description(str(again)).guid == read_model_description(str(fmus["UnicyclePlant"])).guid
    shutil.rmtree(work), work.mkdir()
    other = build_model("UnicyclePlant", {**starts, "x0": -1.0}, {}, work, out, {"scenario.json": b"{}"})
    assert read_model_description(str(other)).guid != read_model_description(str(fmus["UnicyclePlant"])).guid
    messages = []
    callbacks = fmi2_callbacks(lambda env, instance, status, category, message: messages.append(message.decode()))
    lib = ctypes.CDLL(str(fmu_dirs["UnicyclePlant"] / "binaries" / "linux64" / "UnicyclePlant.so"))
    lib.fmi2Instantiate.restype = ctypes.c_void_p
    uri = (fmu_dirs["UnicyclePlant"] / "resources").as_uri().encode()
    assert lib.fmi2Instantiate(b"x", 1, b"{not-the-guid}", uri, ctypes.byref(callbacks), 0, 0) is None
    assert "GUID does not match" in messages[-1], messages


def test_instantiate_reads_the_resource_uri_and_names_as_the_pythonfmu_shim_does(fmu_dirs, tmp_path):
    """The checks of fmuResourceLocation and instanceName are the shim's (fmu_src/fmi/fmi2_guard.c, compiled into
    both kinds): a folder whose URI needs escapes is found, and each bad argument is refused in the words
    tests/test_fmi_plumbing.py expects of the pythonfmu FMUs, after the layer's "fmi2Instantiate: "."""
    plant = fmu_dirs["UnicyclePlant"]
    escaped = tmp_path / "per%cent+plus n\u00e4me" / "plant"
    shutil.copytree(plant, escaped)
    messages = []
    callbacks = fmi2_callbacks(lambda env, instance, status, category, message: messages.append(message.decode()))
    lib = ctypes.CDLL(str(escaped / "binaries" / "linux64" / "UnicyclePlant.so"))
    lib.fmi2Instantiate.restype = ctypes.c_void_p
    lib.fmi2FreeInstance.argtypes = [ctypes.c_void_p]
    guid = read_model_description(str(plant)).guid.encode()
    uri = (escaped / "resources").as_uri().encode()
    assert b"%25" in uri and b"%C3%A4" in uri
    instance = lib.fmi2Instantiate(b"x", 1, guid, uri, ctypes.byref(callbacks), 0, 0)
    assert instance is not None, messages
    lib.fmi2FreeInstance(instance)
    refused = {(b"x", b"file:///nonexistent/resources"): "fmuResourceLocation does not name an existing folder (the "
                                                          "FMU's resources)",
               (b"x", b"http://example.org/r"): "fmuResourceLocation must be a file URI (file:///...)",
               (b"x", b"file:///tmp/%zz"): "fmuResourceLocation has an invalid %-escape",
               (b"x", b"file:///a%00b"): "fmuResourceLocation has an invalid %-escape",
               (b"x", b"file:///\xc3\x28"): "fmuResourceLocation must be valid UTF-8",
               (b"\xed\xa0\x80", uri): "instanceName must be valid UTF-8"}
    for (name, location), words in refused.items():
        assert lib.fmi2Instantiate(name, 1, guid, location, ctypes.byref(callbacks), 0, 0) is None, location
        assert messages[-1] == f"fmi2Instantiate: {words}", (location, messages[-1])


# ------------------------------------------------------------------ FMU state blobs
HEADER, CHECKSUM_AT = 100, 92


def fnv1a(data: bytes) -> int:
    h = 0xCBF29CE484222325
    for b in data:
        h = ((h ^ b) * 0x100000001B3) & (2 ** 64 - 1)
    return h


def reframe(blob: bytes) -> bytes:
    """``blob`` with its payload length and checksum recomputed from the layout of fmi2_state.h's comment."""
    head = bytearray(blob[:HEADER])
    struct.pack_into("<Q", head, 84, len(blob) - HEADER)
    struct.pack_into("<Q", head, CHECKSUM_AT, fnv1a(bytes(head[:CHECKSUM_AT]) + blob[HEADER:]))
    return bytes(head) + blob[HEADER:]


def value_offset(inst: Fmu, blob: bytes, name: str) -> int:
    """Offset in ``blob`` of the value of variable ``name`` (payload: 4 uint32, 3 float64, then the values)."""
    at = HEADER + 16 + 24
    for var in sorted(inst.md.modelVariables, key=lambda v: v.valueReference):
        if var.name == name:
            return at
        if var.type == "String":
            at += 4 + struct.unpack_from("<I", blob, at)[0]
        else:
            at += 8 if var.type == "Real" else 4
    raise KeyError(name)


def test_bad_state_blobs_are_refused_and_the_plant_goes_on(fmu_dirs, closed_loop):
    inputs = closed_loop["UnicyclePlant"]
    ref_inst = open_fmu(fmu_dirs, "UnicycleReference", "reference")
    ref_inst.drive(closed_loop["UnicycleReference"][:5])
    other_model = bytes(ref_inst.fmu.serializeFMUstate(ref_inst.fmu.getFMUstate()))
    ref_inst.free()
    twin = open_fmu(fmu_dirs, "UnicyclePlant", "twin")
    a = open_fmu(fmu_dirs, "UnicyclePlant", "a")
    a.drive(inputs[:500]), twin.drive(inputs[:500])
    good = bytes(a.fmu.serializeFMUstate(a.fmu.getFMUstate()))
    assert reframe(good) == good  # the test's own framing agrees with the layer's
    flipped = bytearray(good)
    flipped[HEADER + 45] ^= 0x10
    assert "truncated" in refused(a, good[:60])
    assert "payload" in refused(a, good[:-3])
    assert "checksum mismatch" in refused(a, bytes(flipped))
    assert "another model" in refused(a, other_model)
    assert "wrong magic" in refused(a, b"X" + good[1:])
    newer = bytearray(good)
    newer[8] = 2
    assert "state format 2 is not supported" in refused(a, reframe(bytes(newer)))
    guid = bytearray(good)
    guid[45] ^= 1
    assert "another FMU" in refused(a, reframe(bytes(guid)))
    for name, value, text in (("x", math.nan, "'x'"), ("v", math.inf, "'v'"), ("d_max", 2.0, "d_max")):
        forged = bytearray(good)
        struct.pack_into("<d", forged, value_offset(a, good, name), value)
        assert text in refused(a, reframe(bytes(forged)))
    forged = bytearray(good)
    struct.pack_into("<I", forged, HEADER, 7)  # phase
    assert "out of range" in refused(a, reframe(bytes(forged)))
    assert_same_run(a, a.drive(inputs[500:600]), twin.drive(inputs[500:600]))  # refusals changed nothing
    a.free()
    twin.free()


def test_unknown_state_handles_are_refused(fmu_dirs):
    a = open_fmu(fmu_dirs, "UnicyclePlant", "a")
    b = open_fmu(fmu_dirs, "UnicyclePlant", "b")
    mine = a.fmu.getFMUstate()
    stale = ctypes.c_void_p(mine.value)
    for handle in (ctypes.c_void_p(12345), mine):  # a made-up pointer; a state of another instance
        b.messages.clear()
        assert b.dll.fmi2SetFMUstate(b.c, handle) == ERROR
        assert "unknown FMU state" in b.last()[1]
    a.fmu.freeFMUstate(mine)
    assert a.dll.fmi2SetFMUstate(a.c, stale) == ERROR  # freed
    assert b.step() == OK  # b was left as it was
    a.free()
    b.free()


# ------------------------------------------------------------------ the layer's other refusals
def test_references_strings_unsupported_calls_and_experiment_setup_are_checked(fmu_dirs):
    """Each refusal is fmi2Error with a message naming what was wrong (one instance per case: an error leaves the
    instance in its error state, as FMI 2.0 says)."""
    from fmpy.fmi2 import fmi2Integer, fmi2ValueReference

    def fresh():
        return Fmu(fmu_dirs["UnicyclePlant"])

    def refs(*vr):
        return (fmi2ValueReference * len(vr))(*vr), ctypes.c_size_t(len(vr))

    cases = {
        "unknown Real value reference 9999":
            lambda i: i.dll.fmi2GetReal(i.c, *refs(9999), (fmi2Real * 1)()),
        "unknown Integer value reference": lambda i: i.dll.fmi2GetInteger(
            i.c, *refs(i.vars["x"].valueReference), (fmi2Integer * 1)()),  # a Real asked as an Integer
        "the value array must not be NULL": lambda i: i.dll.fmi2SetReal(i.c, *refs(i.vars["v"].valueReference),
                                                                        None),
        "is longer than 127 bytes": lambda i: i.set("method", "e" * 200),
        "not valid UTF-8": lambda i: i.dll.fmi2SetString(i.c, *refs(i.vars["method"].valueReference),
                                                         (ctypes.c_char_p * 1)(b"eul\xffer")),
        "fmi2GetDirectionalDerivative: not supported": lambda i: i.dll.fmi2GetDirectionalDerivative(
            i.c, None, ctypes.c_size_t(0), None, ctypes.c_size_t(0), None, None),
        "fmi2CancelStep: not supported": lambda i: i.dll.fmi2CancelStep(i.c),
        "stopTime=1 must be >= startTime=2": lambda i: i.dll.fmi2SetupExperiment(
            i.c, 0, fmi2Real(0.0), fmi2Real(2.0), 1, fmi2Real(1.0)),
        "startTime=nan must be finite": lambda i: i.dll.fmi2SetupExperiment(
            i.c, 0, fmi2Real(0.0), fmi2Real(math.nan), 0, fmi2Real(0.0)),
        "unknown log category": lambda i: i.dll.fmi2SetDebugLogging(i.c, 1, ctypes.c_size_t(1),
                                                                   (ctypes.c_char_p * 1)(b"noSuchCategory")),
        "fmi2ExitInitializationMode: not allowed in phase 'instantiated'":
            lambda i: i.dll.fmi2ExitInitializationMode(i.c),
    }
    for text, call in cases.items():
        inst = fresh()
        assert call(inst) == ERROR, text
        assert text in inst.last()[1], (text, inst.last())
        inst.fmu.freeInstance()
    inst = open_fmu(fmu_dirs, "UnicyclePlant")
    assert inst.dll.fmi2SetupExperiment(inst.c, 0, fmi2Real(0.0), fmi2Real(0.0), 0, fmi2Real(0.0)) == ERROR
    assert "not allowed in phase 'step'" in inst.last()[1]
    inst.fmu.freeInstance()


# ------------------------------------------------------------------ the C host
def host(exe: Path, fmu_dir: Path, *args: str) -> subprocess.CompletedProcess:
    return subprocess.run([*empty_environment(), str(exe), str(fmu_dir), *args], capture_output=True,
                          text=True, timeout=600)


@pytest.mark.parametrize("name", NAMES)
def test_1000_instantiate_free_cycles_in_the_c_host_keep_memory_flat(fmi2_host, fmu_dirs, name):
    proc = host(fmi2_host, fmu_dirs[name], "--cycles", "1000")
    assert proc.returncode == 0, proc.stderr[-3000:]
    rss = dict(line.split() for line in proc.stdout.splitlines() if line.startswith("RSS"))
    first, last = int(rss["RSS_FIRST_KB"]), int(rss["RSS_LAST_KB"])
    assert last - first < 1024, (first, last)  # under 1 KiB per cycle after the first


def _vr(fmu_dir: Path, name: str) -> int:
    return next(v.valueReference for v in read_model_description(str(fmu_dir)).modelVariables if v.name == name)


@pytest.mark.parametrize("case", ["nan-input", "inf-input", "bad-parameter", "zero-step", "nan-step", "guid"])
def test_bad_inputs_are_errors_with_their_message_in_the_c_host(fmi2_host, fmu_dirs, case, tmp_path):
    plant = fmu_dirs["UnicyclePlant"]
    args, folder = [], plant
    if case in ("nan-input", "inf-input"):
        args, failed, text = ["--set", f"{_vr(plant, 'omega')}={case[:3]}"], "fmi2SetReal", "'omega'"
    elif case == "bad-parameter":
        args, failed, text = ["--set", f"{_vr(plant, 'd_max')}=1.5"], "fmi2ExitInitializationMode", "0 < d_max < 1"
    elif case in ("zero-step", "nan-step"):
        args, failed, text = ["--dt", "0" if case == "zero-step" else "nan"], "fmi2DoStep", "communicationStepSize"
    else:
        folder = tmp_path / "plant"
        shutil.copytree(plant, folder)
        md = folder / "modelDescription.xml"
        md.write_text(md.read_text().replace(read_model_description(str(plant)).guid, "{0-forged}"))
        failed, text = "fmi2Instantiate", "GUID does not match"
    proc = host(fmi2_host, folder, "--steps", "3", *args)
    assert proc.returncode == 2 and f"FAILED {failed}" in proc.stdout, (proc.stdout, proc.stderr)
    assert f"status={ERROR}" in proc.stderr and text in proc.stderr, proc.stderr

"""The native law (``fmu_src/native/law.c`` with the generated ``design_constants.h`` and the casadi-generated MPC of
``fmu_src.native.mpc_codegen``), compiled once into a test library and driven through ctypes, against the
in-process Python law with the rti solver (the default, the solver the native MPC runs).

* Open loop: the native law is fed the poses and references of an in-process closed-loop run of the Python law and
  must give its v, omega and every diagnostic at every step, to the last bit (the issue asks 1e-9; the C law follows
  the Python law's order of operations), ``mpc_solve_time`` (a measured wall time) only where it is positive:
  the 40 s paper run of each variant, and 5 random cases (``tests/cases.py``, corrected, 20 s each; the 20 cases
  of the issue are run through the controller FMU by ``tests/test_native_controller.py``, which drives this law) run with
  the paper scenario's design (a design depends on the start pose only through the initial predictor box, which
  the corrected law re-initialises at its first step; both sides use the same design, so the comparison is exact
  all the same, and one library serves).
* Bad inputs are refused with a message naming the value, the state unchanged; reset restores the initial
  behaviour; a copy of the flat state continues identically in another instance; a state that cannot be one is
  refused.
* The design numbers the C law carries are those of the designs; the compiler helper fails on any warning.
"""
from __future__ import annotations

import ctypes
import math
import re
import warnings

import numpy as np
import pytest
from cases import Nudged, random_case

from fmu_src.design import design as make_design
from fmu_src.design_document import VARIANTS
from fmu_src.interface import DESIGN_NUMBERS, DIAGNOSTIC_NAMES
from fmu_src.native import mpc_codegen
from fmu_src.native.compiler import CACHE_VARIABLE, CompileError, compile_shared
from fmu_src.native.design_header import DesignHeaderError, header_text, write_design_header
from fmu_src.native.interface_header import write_interface_header
from fmu_src.scenario import Scenario
from orchestrator import inprocess
from orchestrator.results import COMMANDS, POSE, REFERENCE
from plant_model import UnicyclePlant

DT = 1e-3
OUTPUTS = (*COMMANDS, *DIAGNOSTIC_NAMES)
WALL = OUTPUTS.index("mpc_solve_time")
SEEDS = range(5)  # the 20 cases: tests/test_native_controller.py (the FMU around this law)
RANDOM_STOP = 20.0
D = ctypes.c_double
P = ctypes.POINTER


# ------------------------------------------------------------------ the test library
@pytest.fixture(scope="module")
def rti_scenario() -> Scenario:
    """The paper scenario, whose MPC solver is the default rti."""
    sc = Scenario.preset("paper")
    assert sc.mpc_solver == "rti"  # the default, and the one solver of the native MPC
    return sc


@pytest.fixture(scope="module")
def rti_designs(rti_scenario) -> dict:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return {v: make_design(rti_scenario, v) for v in VARIANTS}


@pytest.fixture(scope="module")
def lib(rti_designs, tmp_path_factory) -> ctypes.CDLL:
    """law.c + unicycle_interface.h + design_constants.h + the generated MPC of the three designs, compiled once."""
    folder = tmp_path_factory.mktemp("native_law")
    sources = mpc_codegen.write_mpc_sources(rti_designs, folder)
    write_interface_header(folder)
    write_design_header(rti_designs, folder)
    daqp_include, daqp_library = mpc_codegen.daqp_paths()
    so = compile_shared([mpc_codegen.NATIVE_DIR / "law.c", *sources], folder / "law_test.so",
                        include_dirs=(folder, mpc_codegen.NATIVE_DIR, daqp_include), quick=sources[:1],
                        link=[daqp_library])
    lib = ctypes.CDLL(str(so))
    lib.unicycle_law_size.restype = lib.unicycle_law_state_size.restype = ctypes.c_size_t
    lib.unicycle_law_init.argtypes = [ctypes.c_void_p, ctypes.c_int, ctypes.c_char_p, ctypes.c_size_t]
    lib.unicycle_law_step.argtypes = [ctypes.c_void_p, D, P(D), P(D), D, P(D), P(D), P(D), ctypes.c_char_p,
                                      ctypes.c_size_t]
    lib.unicycle_law_reset.argtypes = lib.unicycle_law_free.argtypes = [ctypes.c_void_p]
    lib.unicycle_law_save.argtypes = [ctypes.c_void_p, ctypes.c_void_p]
    lib.unicycle_law_restore.argtypes = [ctypes.c_void_p, ctypes.c_void_p, ctypes.c_char_p, ctypes.c_size_t]
    lib.unicycle_variant_index.argtypes = [ctypes.c_char_p]
    lib.unicycle_design_number.argtypes = [ctypes.c_int, ctypes.c_char_p]
    lib.unicycle_design_number.restype = D
    lib.unicycle_design_failed_checks.restype = ctypes.c_char_p
    return lib


class NativeLawError(RuntimeError):
    pass


class NativeLaw:
    """One ``UnicycleLaw`` in memory allocated here (``unicycle_law_size()`` bytes), with preallocated buffers."""

    def __init__(self, lib, variant: str):
        self.lib = lib
        self.mem = ctypes.create_string_buffer(lib.unicycle_law_size())
        self.err = ctypes.create_string_buffer(256)
        self.v, self.w, self.diag = D(), D(), (D * len(DIAGNOSTIC_NAMES))()
        self.pose, self.ref = (D * 3)(), (D * 5)()
        if lib.unicycle_law_init(self.mem, VARIANTS.index(variant), self.err, len(self.err)) != 0:
            raise NativeLawError(self.err.value.decode())

    def step(self, t, pose, ref, dt=DT) -> tuple:
        self.pose[:], self.ref[:] = pose, ref
        if self.lib.unicycle_law_step(self.mem, t, self.pose, self.ref, dt, ctypes.byref(self.v),
                                      ctypes.byref(self.w), self.diag, self.err, len(self.err)) != 0:
            raise NativeLawError(self.err.value.decode())
        return (self.v.value, self.w.value, *self.diag)

    def drive(self, inputs: np.ndarray, k0: int = 0) -> np.ndarray:
        """Step at t = k DT, k = k0, k0 + 1, ..., with the rows (x, y, theta, x_d, ..., omega_d) of ``inputs``."""
        return np.array([self.step((k0 + k) * DT, row[:3], row[3:]) for k, row in enumerate(inputs.tolist())])

    def state(self) -> bytes:
        out = ctypes.create_string_buffer(self.lib.unicycle_law_state_size())
        self.lib.unicycle_law_save(self.mem, out)
        return out.raw

    def restore(self, blob: bytes) -> None:
        if self.lib.unicycle_law_restore(self.mem, blob, self.err, len(self.err)) != 0:
            raise NativeLawError(self.err.value.decode())

    def reset(self) -> None:
        self.lib.unicycle_law_reset(self.mem)

    def close(self) -> None:
        self.lib.unicycle_law_free(self.mem)


@pytest.fixture
def make_law(lib):
    """``make_law(variant)``: a fresh native law, freed after the test."""
    laws = []

    def make(variant: str) -> NativeLaw:
        laws.append(NativeLaw(lib, variant))
        return laws[-1]

    yield make
    for law in laws:
        law.close()


# ------------------------------------------------------------------ the Python runs
def in_process(scenario: Scenario, design, stop_time: float) -> np.ndarray:
    signals, _ = inprocess.simulate(scenario, design, stop_time, DT)
    return signals


def columns(signals: np.ndarray, names) -> np.ndarray:
    return np.column_stack([signals[n].astype(float) for n in names])


@pytest.fixture(scope="module")
def paper_runs(rti_scenario, rti_designs) -> dict[str, np.ndarray]:
    """The in-process 40 s paper run of each variant (rti)."""
    return {v: in_process(rti_scenario, d, rti_scenario.stop_time) for v, d in rti_designs.items()}


def assert_same(native: np.ndarray, law: np.ndarray) -> None:
    """Every output equal at every step (the same doubles); the wall time positive at the same steps."""
    assert native.shape == law.shape
    a, b = np.delete(native, WALL, axis=1), np.delete(law, WALL, axis=1)
    bad = np.argwhere(a != b)
    if bad.size:
        k, c = bad[0]
        name = [n for i, n in enumerate(OUTPUTS) if i != WALL][c]
        pytest.fail(f"{len(bad)} differences; first at step {k} ({name}): native {a[k, c]!r}, Python {b[k, c]!r}")
    assert np.array_equal(native[:, WALL] > 0, law[:, WALL] > 0), "the MPC did not solve at the same steps"


# ------------------------------------------------------------------ open loop: native == Python
@pytest.mark.parametrize("variant", VARIANTS)
def test_native_law_equals_the_rti_law_over_the_40_s_paper_run(make_law, paper_runs, variant):
    """To the last bit (the 1e-9 asked is met a fortiori): law.c evaluates every expression in the Python law's order
    (fmu_src.law: plain left-to-right sums, no numpy BLAS, no math.hypot) without fused multiply-adds, with the
    libm the Python law calls, and the generated MPC evaluates the casadi functions the Python rti evaluates."""
    signals = paper_runs[variant]
    native = make_law(variant).drive(columns(signals, (*POSE, *REFERENCE)))
    assert_same(native, columns(signals, OUTPUTS))
    status = set(signals["mpc_status"].tolist())
    if variant == "corrected":  # MPC solves held, then the state feedback: both paths compared
        assert signals["mode"][0] == 1 and signals["mode"][-1] == 0 and 1 in status
    elif variant == "paper":    # empty E_f: every MPC instant counted infeasible
        assert status == {3}
    else:                        # Problem 1 never solves: the failure path, warm start reset
        assert status == {2} and signals["mpc_calls"][-1] == signals["mpc_failures"][-1] > 700


@pytest.mark.parametrize("seed", SEEDS)
def test_native_law_equals_the_rti_law_on_a_random_case(make_law, rti_scenario, rti_designs, seed):
    signals = in_process(random_case(rti_scenario, seed), rti_designs["corrected"], RANDOM_STOP)
    native = make_law("corrected").drive(columns(signals, (*POSE, *REFERENCE)))
    assert_same(native, columns(signals, OUTPUTS))
    assert signals["mpc_calls"][-1] > 0


# ------------------------------------------------------------------ closed loop: rounding noise
def native_loop(law: NativeLaw, scenario: Scenario, stop_time: float, nudge=None) -> np.ndarray:
    """The closed loop of the native law and the Python plant, stepped as ``orchestrator.inprocess`` does (the
    reference at t_(k-1) + DT); ``nudge`` moves the law's inputs.  Rows: v, omega, then the diagnostics."""
    ref = scenario.reference()
    plant = UnicyclePlant(scenario.pose0, scenario.d1, scenario.d2)
    rows = []
    for k in range(round(stop_time / DT) + 1):
        t = k * DT
        r = ref.sample(t if k == 0 else (k - 1) * DT + DT)
        pose, rv = plant.pose, (r.x, r.y, r.theta, r.v, r.omega)
        if nudge is not None:
            pose, rv = nudge(pose), nudge(rv)
        rows.append(law.step(t, pose, rv))
        plant.step(t, DT, rows[-1][0], rows[-1][1])
    return np.array(rows)


@pytest.mark.parametrize("seed", [None, *range(20)])
def test_rounding_noise_does_not_change_the_native_closed_loop(make_law, rti_scenario, seed):
    """The paper run (seed None, 40 s) and 20 random cases (``RANDOM_STOP``) with every input of the C law moved by
    one ulp at every step: commands within 1e-6 of the nominal loop's at every step, the same MPC outcomes."""
    sc = rti_scenario if seed is None else random_case(rti_scenario, seed)
    stop = sc.stop_time if seed is None else RANDOM_STOP
    nominal = native_loop(make_law("corrected"), sc, stop)
    nudged = native_loop(make_law("corrected"), sc, stop, Nudged(0 if seed is None else seed + 1))
    assert np.max(np.abs(nudged[:, :2] - nominal[:, :2])) <= 1e-6
    for name in ("mode", "mpc_calls", "mpc_failures"):
        j = OUTPUTS.index(name)
        assert np.array_equal(nudged[:, j], nominal[:, j]), name
    assert nominal[-1, OUTPUTS.index("mpc_calls")] > 0 and nominal[-1, OUTPUTS.index("mpc_failures")] == 0


# ------------------------------------------------------------------ bad input, reset, state
_INPUT_NAMES = ("t", "x", "y", "theta", "x_d", "y_d", "theta_d", "v_d", "omega_d", "dt")


@pytest.mark.parametrize("variant", ["corrected", "paper-published"])
def test_bad_input_is_refused_naming_the_value_and_the_state_is_unchanged(make_law, paper_runs, variant):
    inputs = columns(paper_runs[variant], (*POSE, *REFERENCE))
    law, ref_law = make_law(variant), make_law(variant)
    law.drive(inputs[:30])
    ref_law.drive(inputs[:30])
    before = law.state()
    cases = [(i, bad) for i in range(len(_INPUT_NAMES)) for bad in (math.nan, math.inf, -math.inf)]
    cases += [(_INPUT_NAMES.index("dt"), bad) for bad in (0.0, -0.0, -1e-3)]
    for i, bad in cases:
        args = [30 * DT, *inputs[30], DT]
        args[i] = bad
        with pytest.raises(NativeLawError) as info:
            law.step(args[0], args[1:4], args[4:9], args[9])
        rule = "finite" if not math.isfinite(bad) else "> 0"
        assert str(info.value) == f"{_INPUT_NAMES[i]} must be {rule}, got {bad!r}"
        assert law.state() == before
    # the refused steps left no trace: the continuation equals that of a law that never saw them
    assert np.array_equal(np.delete(law.drive(inputs[30:80], 30), WALL, axis=1),
                          np.delete(ref_law.drive(inputs[30:80], 30), WALL, axis=1))


def test_reset_restores_the_initial_behaviour(make_law, paper_runs):
    inputs = columns(paper_runs["corrected"], (*POSE, *REFERENCE))[:1200]   # MPC solves held over 1.2 s
    law = make_law("corrected")
    fresh_state = law.state()
    first = law.drive(inputs)
    assert law.state() != fresh_state
    law.reset()
    assert law.state() == fresh_state
    again = law.drive(inputs)
    assert np.array_equal(np.delete(first, WALL, axis=1), np.delete(again, WALL, axis=1))
    assert first[:, OUTPUTS.index("mpc_calls")].max() > 10


@pytest.mark.parametrize("k0", [1000, 1025, 5000])  # an MPC instant, a held MPC command, the state feedback
def test_a_copy_of_the_state_continues_identically_in_another_instance(make_law, paper_runs, k0):
    signals = paper_runs["corrected"]
    inputs = columns(signals, (*POSE, *REFERENCE))
    a, b = make_law("corrected"), make_law("corrected")
    a.drive(inputs[:k0])
    b.restore(a.state())
    assert b.state() == a.state()
    cont_a, cont_b = a.drive(inputs[k0:k0 + 500], k0), b.drive(inputs[k0:k0 + 500], k0)
    assert np.array_equal(np.delete(cont_a, WALL, axis=1), np.delete(cont_b, WALL, axis=1))
    assert_same(cont_b, columns(signals, OUTPUTS)[k0:k0 + 500])
    assert signals["mode"][k0] == (0 if k0 == 5000 else 1)


def test_a_state_that_cannot_be_one_is_refused(make_law):
    law = make_law("corrected")
    good = law.state()
    # law.h: int32 started, mode, mpc_status, pad_, then int64 mpc_calls, mpc_failures, then the doubles
    forged = {
        "a flag out of range": good[:0] + (2).to_bytes(4, "little") + good[4:],
        "a mode out of range": good[:4] + (7).to_bytes(4, "little") + good[8:],
        "an MPC status out of range": good[:8] + (9).to_bytes(4, "little") + good[12:],
        "MPC counters that do not add up": good[:24] + (1).to_bytes(8, "little") + good[32:],
        "a number that is not finite": good[:-8] + np.float64(np.nan).tobytes(),
    }
    for reason, blob in forged.items():
        with pytest.raises(NativeLawError, match=f"^not a state of the law: {reason}$"):
            law.restore(blob)
        assert law.state() == good


# ------------------------------------------------------------------ design numbers, header, compiler
def test_the_c_law_carries_the_designs_numbers(lib, rti_designs):
    for i, v in enumerate(VARIANTS):
        d = rti_designs[v]
        assert lib.unicycle_variant_index(v.encode()) == i
        for number in DESIGN_NUMBERS:
            value = getattr(d, number.section)[number.key]
            got = lib.unicycle_design_number(i, number.name.encode())
            assert (math.isnan(got) and value is None) or got == float(value), (v, number.name, got, value)
        assert lib.unicycle_design_verified(i) == int(d.verification["passed"]) == 1
        assert lib.unicycle_design_allowed_unverified(i) == 0
        assert lib.unicycle_design_failed_checks(i) == b"no record"
        assert math.isnan(lib.unicycle_design_number(i, b"no_such_number"))
    assert rti_designs["paper"].switching["threshold"] is None  # the flag path of the header
    for name in (b"Corrected", b"", b"paper "):
        assert lib.unicycle_variant_index(name) == -1
    assert math.isnan(lib.unicycle_design_number(3, b"gamma"))


def test_an_unverified_design_is_carried_with_its_failing_checks(rti_designs):
    doc = rti_designs["corrected"].to_dict()
    doc["verification"] = {"passed": False, "allowed_unverified": True,
                           "failed": [{"name": "decay_vertex_1"}, {"name": 'odd "name"\\'}]}
    designs = {**rti_designs, "corrected": type(rti_designs["corrected"]).from_dict(doc)}
    text = header_text(designs)
    block = text[text.index("/* corrected */"):]
    assert ".verified = 0" in block and ".allowed_unverified = 1" in block
    assert '.failed_checks = "decay_vertex_1, odd \\042name\\042\\134"' in block  # '"' and '\\' as octal


def test_the_scenario_name_cannot_end_the_header_comment(rti_designs):
    docs = {v: d.to_dict() for v, d in rti_designs.items()}
    for doc in docs.values():
        doc["scenario"]["name"] = "x */ int injected; /* y"
    text = header_text({v: type(rti_designs[v]).from_dict(doc) for v, doc in docs.items()})
    assert "x____int_injected_____y" in text and "int injected;" not in text


def test_the_header_needs_every_variant_under_its_name(rti_designs):
    with pytest.raises(DesignHeaderError, match="^no design for the variant"):
        header_text({"corrected": rti_designs["corrected"]})
    with pytest.raises(DesignHeaderError, match=r"^designs\['paper'\] is the design of 'corrected'"):
        header_text({**rti_designs, "paper": rti_designs["corrected"]})


def test_every_number_is_written_exactly(rti_designs):
    text = header_text(rti_designs)
    literals = re.findall(r"(-?0x[0-9a-f.]+p[-+][0-9]+) /\* ([^*]+) \*/", text)
    assert len(literals) > 300
    for hex_literal, decimal in literals:
        assert float.fromhex(hex_literal) == float(decimal)
    assert float.fromhex(re.search(r"\.phi_min = (\S+)", text).group(1)) == 0.002


def test_compile_shared_fails_on_a_warning_and_honours_cc(tmp_path, monkeypatch):
    src = tmp_path / "w.c"
    src.write_text("int f(int x) { return 1; }\n")
    with pytest.raises(CompileError, match="unused parameter"):
        compile_shared([src], tmp_path / "w.so")
    assert not (tmp_path / "w.so").exists()
    needs_cc = tmp_path / "cc.c"
    needs_cc.write_text("#ifndef FROM_CC\n#error CC was not used\n#endif\nint g(void) { return FROM_CC; }\n")
    monkeypatch.setenv("CC", "cc -DFROM_CC=1")
    assert compile_shared([needs_cc], tmp_path / "cc.so").is_file()
    monkeypatch.setenv("CC", str(tmp_path / "no-such-compiler"))
    with pytest.raises(CompileError, match="^cannot run the C compiler"):
        compile_shared([needs_cc], tmp_path / "cc2.so")


def test_quick_objects_are_cached_by_what_determines_them(tmp_path, monkeypatch):
    """A quick source is compiled once into the cache; the same text, flags and compiler link the cached object
    again (not recompiled: its mtime stays); a change in a header it includes is a new object."""
    monkeypatch.setenv(CACHE_VARIABLE, str(tmp_path / "cache"))
    (tmp_path / "value.h").write_text("#define VALUE 1\n")
    src = tmp_path / "q.c"
    src.write_text('#include "value.h"\nint q(void) { return VALUE; }\n')

    def build(name: str) -> int:
        lib = ctypes.CDLL(str(compile_shared([src], tmp_path / name, include_dirs=[tmp_path], quick=[src])))
        return lib.q()

    assert build("a.so") == 1
    (first,) = (tmp_path / "cache").iterdir()
    stamp = first.stat().st_mtime_ns
    assert build("b.so") == 1
    assert list((tmp_path / "cache").iterdir()) == [first] and first.stat().st_mtime_ns == stamp
    (tmp_path / "value.h").write_text("#define VALUE 2\n")
    assert build("c.so") == 2
    assert len(list((tmp_path / "cache").iterdir())) == 2


def test_an_unwritable_object_cache_is_one_clear_error(tmp_path, monkeypatch):
    blocker = tmp_path / "file"
    blocker.write_text("")
    monkeypatch.setenv(CACHE_VARIABLE, str(blocker / "cache"))
    src = tmp_path / "q.c"
    src.write_text("int q(void) { return 1; }\n")
    with pytest.raises(CompileError, match=f"cannot write the object cache .*; set {CACHE_VARIABLE}"):
        compile_shared([src], tmp_path / "q.so", quick=[src])

"""The casadi-generated MPC (fmu_src/native/mpc_codegen.py, mpc_wrapper.c, mpc.h) against the Python real-time
iteration (fmu_src.mpc, solver rti).

The generated C is compiled once per session into a test library and called through mpc.h with ctypes.  The
sequences of warm-started solves come from real closed-loop runs of the Python law on the paper scenario; the C
solver carries its own warm start through the sequence (reset after a failure, as the law does), so any difference
would accumulate.  Both evaluate the same casadi functions with this machine's libm, so they must give the same
doubles.
"""

from __future__ import annotations

import ctypes
import subprocess
import warnings

import numpy as np
import pytest

from fmu_src.design_document import VARIANTS, Design
from fmu_src.law import ControlLaw
from fmu_src.mpc import RTI_OK
from fmu_src.native.compiler import compile_shared
from fmu_src.native.mpc_codegen import (MAX_INSTANCES, NATIVE_DIR, MPCCodegenError, _mend_daqp_setup_failure,
                                        daqp_paths, write_mpc_sources)
from plant_model import UnicyclePlant

OK, FAILED, TIME_BUDGET, NO_MPC = 0, 1, 2, 3
#: seconds of the paper run whose MPC solves are recorded, per variant
RECORDED_S = {"corrected": 4.0, "paper-published": 18.0}
_DOUBLES = np.ctypeslib.ndpointer(np.float64, flags="C_CONTIGUOUS")


@pytest.fixture(scope="module")
def ref0(scenario):
    r = scenario.reference().sample(0.0)
    return (r.x, r.y, r.theta, r.v, r.omega)


def _rti(design: Design) -> Design:
    assert design.mpc["solver"] == "rti"  # the paper scenario's default
    return design


def _load(path):
    lib = ctypes.CDLL(str(path))
    lib.unicycle_mpc_new.restype = ctypes.c_void_p
    lib.unicycle_mpc_new.argtypes = [ctypes.c_int]
    lib.unicycle_mpc_free.argtypes = [ctypes.c_void_p]
    lib.unicycle_mpc_dims.argtypes = [ctypes.c_int] + [ctypes.POINTER(ctypes.c_int)] * 3
    lib.unicycle_mpc_reset_warm_start.argtypes = [ctypes.c_int, _DOUBLES, _DOUBLES, _DOUBLES]
    lib.unicycle_mpc_solve.argtypes = [ctypes.c_void_p, _DOUBLES, _DOUBLES, _DOUBLES, _DOUBLES]
    lib.unicycle_mpc_last_solve_time.restype = ctypes.c_double
    lib.unicycle_mpc_last_solve_time.argtypes = [ctypes.c_void_p]
    return lib


@pytest.fixture(scope="session")
def mpc_lib(designs, tmp_path_factory):
    """The generated MPC of the three paper-scenario designs, compiled with compile_shared (-Wall -Wextra -Werror)."""
    folder = tmp_path_factory.mktemp("mpc_codegen")
    sources = write_mpc_sources(designs, folder)
    include, library = daqp_paths()
    lib = _load(compile_shared(sources, folder / "libmpc_test.so", include_dirs=(folder, NATIVE_DIR, include),
                               quick=sources[:1], link=[library]))
    lib.generated_source = sources[0].read_text()
    return lib


def _dims(lib, index):
    n = [ctypes.c_int(-1) for _ in range(3)]
    has = lib.unicycle_mpc_dims(index, *map(ctypes.byref, n))
    return has, tuple(x.value for x in n)


def _record(design: Design, stop_time: float, scenario):
    """The MPC solves of the Python law (rti) over [0, stop_time) of the paper run: per solve the parameter, the
    warm start it started from, and the outcome (status, warm start after it)."""
    law = ControlLaw(_rti(design))
    solves = []
    run = law.mpc._run

    def recording(p):
        before = law.mpc.warm_start()
        out = run(p)
        solves.append({"p": np.array(p, float), "before": before, "status": out[1], "success": out[2],
                       "after": law.mpc.warm_start()})
        return out

    law.mpc._run = recording
    ref, dt = scenario.reference(), scenario.step_size
    plant = UnicyclePlant(scenario.pose0, scenario.d1, scenario.d2)
    for k in range(round(stop_time / dt)):
        t = k * dt
        r = ref.sample(t)
        v, w, _ = law.step(t, plant.pose, (r.x, r.y, r.theta, r.v, r.omega), dt)
        plant.step(t, dt, v, w)
    return solves


@pytest.fixture(scope="session")
def recorded(designs, scenario):
    """corrected: the solves of the MPC phase (first 4 s); paper-published: the first 18 s (360 solves, all failing:
    infeasible QPs, and from about 17.9 s a predictor beyond 1e20 on which DAQP's setup fails)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return {variant: _record(designs[variant], seconds, scenario) for variant, seconds in RECORDED_S.items()}


def _expected_code(status: str) -> int:
    return OK if status == RTI_OK else FAILED


def _replay(lib, index, solves):
    """Run the sequence in C with its own warm start; the codes and the warm start after each solve."""
    _, (n_w, _, n_g) = _dims(lib, index)
    w, lx, lg = np.empty(n_w), np.empty(n_w), np.empty(n_g)
    lib.unicycle_mpc_reset_warm_start(index, w, lx, lg)
    m = lib.unicycle_mpc_new(index)
    assert m
    out = []
    try:
        for s in solves:
            before = (w.copy(), lx.copy(), lg.copy())
            code = lib.unicycle_mpc_solve(m, s["p"], w, lx, lg)
            if code != OK:  # unchanged on failure; the law then resets its warm start
                for a, b in zip(before, (w, lx, lg)):
                    np.testing.assert_array_equal(a, b)
                lib.unicycle_mpc_reset_warm_start(index, w, lx, lg)
            out.append((code, w.copy(), lx.copy(), lg.copy()))
    finally:
        lib.unicycle_mpc_free(m)
    return out


@pytest.mark.parametrize("variant", ["corrected", "paper-published"])
def test_generated_solver_equals_the_python_rti(mpc_lib, recorded, scenario, variant):
    solves = recorded[variant]
    codes = []
    for s, (code, w, lx, lg) in zip(solves, _replay(mpc_lib, VARIANTS.index(variant), solves), strict=True):
        codes.append(code)
        assert code == _expected_code(s["status"]), s["status"]
        after = s["after"]
        assert w.tolist() == after["x0"] and lx.tolist() == after["lam_x"] and lg.tolist() == after["lam_g"]
    if variant == "corrected":  # the MPC phase of the paper run: every QP solved (they are feasible by construction)
        assert len(codes) > 50 and codes == [OK] * len(codes)
    else:  # Problem 1 of the published design: no solve succeeds, the last ones on a predictor beyond 1e20
        steps, per = (round(x / scenario.step_size) for x in (RECORDED_S[variant], scenario.application_time))
        assert OK not in codes and len(codes) == len(range(0, steps, per))  # a solve at every instant of (18)
        assert np.abs(solves[-1]["p"]).max() > 1e20


def test_outcomes_agree_far_from_the_reference(mpc_lib, designs, ref0):
    """Far from the reference (and beyond any float range of the problem's data) each outcome, and the solution when
    one is found, is the Python solver's."""
    mpc = ControlLaw(_rti(designs["corrected"])).mpc
    index = VARIANTS.index("corrected")
    _, (n_w, _, n_g) = _dims(mpc_lib, index)
    m = mpc_lib.unicycle_mpc_new(index)
    seen = set()
    try:
        for e in ([3.0, 5.0, -5.0], [1e6, -1e6, 1e6], [0.0, 40.0, 40.0], [1.5, -1.2, 0.8], [1e20, -1e20, 1e20],
                  [1e200, 1e200, -1e200]):
            mpc.reset()
            w, lx, lg = np.empty(n_w), np.empty(n_w), np.empty(n_g)
            mpc_lib.unicycle_mpc_reset_warm_start(index, w, lx, lg)
            res = mpc.solve(e, ref0)
            code = mpc_lib.unicycle_mpc_solve(m, np.array([*e, *ref0], float), w, lx, lg)
            assert code == _expected_code(res.status), (e, res.status)
            seen.add(code)
            if res.success:
                assert w.tolist() == mpc.warm_start()["x0"]
    finally:
        mpc_lib.unicycle_mpc_free(m)
    # a solved QP, one DAQP does not solve (1e6) and a linearisation whose numbers overflow (1e200)
    assert seen == {OK, FAILED}


def test_dims_reset_and_instances(mpc_lib, designs):
    # paper: E_f is empty, no MPC
    assert _dims(mpc_lib, 0) == (0, (0, 0, 0))
    assert not mpc_lib.unicycle_mpc_new(0)
    assert not mpc_lib.unicycle_mpc_new(3) and not mpc_lib.unicycle_mpc_new(-1)
    for variant, n_p in (("paper-published", 6), ("corrected", 8)):
        index = VARIANTS.index(variant)
        mpc = ControlLaw(_rti(designs[variant])).mpc
        b = mpc.bounds
        assert _dims(mpc_lib, index) == (1, (b["lbx"].size, n_p, b["lbg"].size))
        w, lx, lg = np.full(b["lbx"].size, np.nan), np.full(b["lbx"].size, np.nan), np.full(b["lbg"].size, np.nan)
        mpc_lib.unicycle_mpc_reset_warm_start(index, w, lx, lg)
        ws = mpc.warm_start()  # after construction = after reset
        assert w.tolist() == ws["x0"] and lx.tolist() == ws["lam_x"] and lg.tolist() == ws["lam_g"]
    # instances are freed and come back: more create/free cycles than the pool holds
    for _ in range(200):
        m = mpc_lib.unicycle_mpc_new(2)
        assert m
        mpc_lib.unicycle_mpc_free(m)
    # the pool holds MAX_INSTANCES at once; one more is refused, and freeing one makes room again
    held = [mpc_lib.unicycle_mpc_new(2) for _ in range(MAX_INSTANCES)]
    assert all(held)
    assert not mpc_lib.unicycle_mpc_new(2)
    mpc_lib.unicycle_mpc_free(held.pop())
    held.append(mpc_lib.unicycle_mpc_new(2))
    assert held[-1]
    for m in held:
        mpc_lib.unicycle_mpc_free(m)


def test_null_arguments_are_refused(mpc_lib):
    w = np.zeros(31)
    assert mpc_lib.unicycle_mpc_solve(None, np.zeros(8), w, w.copy(), np.zeros(46)) == NO_MPC
    assert mpc_lib.unicycle_mpc_last_solve_time(None) == 0.0


def test_generated_library_needs_only_libc_and_libm(mpc_lib):
    out = subprocess.run(["readelf", "-d", mpc_lib._name], capture_output=True, text=True, check=True).stdout
    needed = [line.split("[")[1].rstrip("]") for line in out.splitlines() if "(NEEDED)" in line]
    assert needed and set(needed) <= {"libc.so.6", "libm.so.6"}, needed


def test_the_generated_code_reports_a_failed_daqp_setup(mpc_lib):
    """The compiled MPC carries the mended setup failure (an uninitialised flag cannot be caught by running it)."""
    from fmu_src.native.mpc_codegen import _DAQP_SETUP_MENDED, _DAQP_SETUP_RETURN

    assert mpc_lib.generated_source.count(_DAQP_SETUP_MENDED) == 1
    assert _DAQP_SETUP_RETURN not in mpc_lib.generated_source


def test_the_daqp_setup_failure_is_mended_or_the_code_refused():
    """The one rewrite of casadi's generated DAQP interface: a failed setup marks the QP as failed (its caller reads
    the flag); code where the return does not appear exactly once is refused."""
    before = ("int casadi_daqp_solve(...) {\n  flag = setup_daqp(&d->daqp,&d->work,&(d->res.setup_time));\n"
              "  if (flag<0) return 1;\n  daqp_solve(&d->res,&d->work);\n")
    mended = _mend_daqp_setup_failure(before)
    assert "if (flag<0) {\n    d_qp->success = 0;\n    return 1;\n  }\n  daqp_solve" in mended
    with pytest.raises(MPCCodegenError, match="appears 0 times, not once"):
        _mend_daqp_setup_failure(before.replace("return 1;", "goto fail;"))
    with pytest.raises(MPCCodegenError, match="appears 2 times"):
        _mend_daqp_setup_failure(before + before)


def test_unknown_variant_is_refused(designs, tmp_path):
    with pytest.raises(MPCCodegenError, match="unknown variant"):
        write_mpc_sources({"other": designs["corrected"]}, tmp_path)

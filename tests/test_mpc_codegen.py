"""The casadi-generated MPC (fmu_src/native/mpc_codegen.py, mpc_wrapper.c, mpc.h) against the Python sqp solver.

The generated C is compiled once per session into a test library and called through mpc.h with ctypes.  The
sequences of warm-started solves come from real closed-loop runs of the Python law with the sqp solver on the paper
scenario; the C solver carries its own warm start through the sequence (reset after a failure, as the law does), so
any difference would accumulate.
"""

from __future__ import annotations

import ctypes
import subprocess
import warnings

import numpy as np
import pytest

from fmu_src.design_document import VARIANTS, Design
from fmu_src.law import ControlLaw
from fmu_src.mpc import SQP_ITERATION_CAP, SQP_OK
from fmu_src.native.compiler import compile_shared
from fmu_src.native.mpc_codegen import (MAX_INSTANCES, NATIVE_DIR, MPCCodegenError, _patch_exit_codes,
                                        write_mpc_sources)
from plant_model import UnicyclePlant

OK, FAILED, ITERATION_CAP, TIME_BUDGET, NO_MPC = 0, 1, 2, 3, 4
_DOUBLES = np.ctypeslib.ndpointer(np.float64, flags="C_CONTIGUOUS")


@pytest.fixture(scope="module")
def ref0(scenario):
    r = scenario.reference().sample(0.0)
    return (r.x, r.y, r.theta, r.v, r.omega)


def _sqp(design: Design, **mpc_changes) -> Design:
    doc = design.to_dict()
    doc["mpc"] = {**doc["mpc"], "solver": "sqp", **mpc_changes}
    return Design.from_dict(doc)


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
    return _load(compile_shared(sources, folder / "libmpc_test.so", include_dirs=(folder, NATIVE_DIR),
                                quick=sources[:1]))


def _dims(lib, index):
    n = [ctypes.c_int(-1) for _ in range(3)]
    has = lib.unicycle_mpc_dims(index, *map(ctypes.byref, n))
    return has, tuple(x.value for x in n)


def _record(design: Design, stop_time: float, scenario):
    """The MPC solves of the Python law (sqp) over [0, stop_time) of the paper run: per solve the parameter, the
    warm start it started from, and the outcome (status, warm start after it)."""
    law = ControlLaw(_sqp(design))
    solves = []
    run = law.mpc._run

    def recording(p, lbg=None, ubg=None):
        before = law.mpc.warm_start()
        out = run(p, lbg, ubg)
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
    """corrected: the 72 solves of the MPC phase (first 3.6 s); paper-published: the first 0.5 s (10 solves, all
    failing: the iteration cap and short steps)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return {"corrected": _record(designs["corrected"], 4.0, scenario),
                "paper-published": _record(designs["paper-published"], 0.5, scenario)}


def _expected_code(status: str) -> int:
    return OK if status == SQP_OK else ITERATION_CAP if status == SQP_ITERATION_CAP else FAILED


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
def test_generated_solver_equals_the_python_sqp_solver(mpc_lib, recorded, variant):
    solves = recorded[variant]
    codes = []
    for s, (code, w, lx, lg) in zip(solves, _replay(mpc_lib, VARIANTS.index(variant), solves), strict=True):
        codes.append(code)
        assert code == _expected_code(s["status"]), s["status"]
        after = s["after"]
        np.testing.assert_allclose(w, after["x0"], rtol=0, atol=1e-12)
        np.testing.assert_allclose(lx, after["lam_x"], rtol=0, atol=1e-12)
        np.testing.assert_allclose(lg, after["lam_g"], rtol=0, atol=1e-12)
    if variant == "corrected":
        assert codes == [OK] * 72
    else:  # Problem 1 of the published design: no solve succeeds, and both kinds of failure occur
        assert OK not in codes and {FAILED, ITERATION_CAP} <= set(codes)


def test_failure_codes_agree_on_infeasible_and_capped_solves(mpc_lib, designs, ref0):
    """Far from the reference the corrected MPC cannot be solved; each outcome (and the solution when one is found)
    is the Python solver's."""
    mpc = ControlLaw(_sqp(designs["corrected"])).mpc
    index = VARIANTS.index("corrected")
    _, (n_w, _, n_g) = _dims(mpc_lib, index)
    m = mpc_lib.unicycle_mpc_new(index)
    seen = set()
    try:
        for e in ([3.0, 5.0, -5.0], [1e6, -1e6, 1e6], [0.0, 40.0, 40.0], [1.5, -1.2, 0.8]):
            mpc.reset()
            w, lx, lg = np.empty(n_w), np.empty(n_w), np.empty(n_g)
            mpc_lib.unicycle_mpc_reset_warm_start(index, w, lx, lg)
            res = mpc.solve(e, ref0)
            code = mpc_lib.unicycle_mpc_solve(m, np.array([*e, *ref0], float), w, lx, lg)
            assert code == _expected_code(res.status), (e, res.status)
            seen.add(code)
            if res.success:
                np.testing.assert_allclose(w, mpc.warm_start()["x0"], rtol=0, atol=1e-12)
    finally:
        mpc_lib.unicycle_mpc_free(m)
    assert FAILED in seen or ITERATION_CAP in seen


def test_dims_reset_and_instances(mpc_lib, designs):
    # paper: E_f is empty, no MPC
    assert _dims(mpc_lib, 0) == (0, (0, 0, 0))
    assert not mpc_lib.unicycle_mpc_new(0)
    assert not mpc_lib.unicycle_mpc_new(3) and not mpc_lib.unicycle_mpc_new(-1)
    for variant, n_p in (("paper-published", 6), ("corrected", 8)):
        index = VARIANTS.index(variant)
        mpc = ControlLaw(_sqp(designs[variant])).mpc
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


def test_unrecognised_generated_code_is_refused():
    text = ("\n  casadi_int iter_count=0, ls_iter=0;\n"
            "\n    if (iter_count >= 0 && pr_inf < 1e-06 && du_inf < 0.0001) break;"
            "\n    if (iter_count >= 50) break;"
            "\n  if (d_nlp.lam_p) casadi_copy(d_nlp.lam_p, 8, d_nlp.lam_p);\n  return 0;\n}")
    patched = _patch_exit_codes(text, 1)
    assert "{ unicycle_exit = 0; break; }" in patched and "{ unicycle_exit = 2; break; }" in patched
    assert patched.endswith("return unicycle_exit;\n}")
    with pytest.raises(MPCCodegenError, match="matches 1 times, not 2"):
        _patch_exit_codes(text, 2)
    with pytest.raises(MPCCodegenError, match="does not use the options"):
        _patch_exit_codes(text.replace(">= 50)", ">= 30)"), 1)
    with pytest.raises(MPCCodegenError, match="matches 0 times"):
        _patch_exit_codes(text.replace("break;", "goto done;"), 1)


def test_unknown_variant_is_refused(designs, tmp_path):
    with pytest.raises(MPCCodegenError, match="unknown variant"):
        write_mpc_sources({"other": designs["corrected"]}, tmp_path)

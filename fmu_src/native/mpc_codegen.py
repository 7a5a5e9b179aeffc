"""The MPC of the native controller as C: ``write_mpc_sources(designs, folder)`` writes, at build time, the two
casadi functions of the real-time iteration of each variant that has an MPC (``fmu_src.mpc.RealTimeIteration``:
``linearise`` and the DAQP ``qp``) as generated C, and ``mpc_generated.h`` (sizes, bounds, time budget, entry
points) for ``mpc_wrapper.c``, which implements ``mpc.h``.

The functions are those the Python law evaluates: ``RealTimeIteration`` built from the NLP of the ``fmu_src.mpc``
instance that ``fmu_src.law.ControlLaw`` builds for the design with ``mpc.solver = "rti"`` (``SlidingMPC`` for
``corrected``, ``IntervalMPC`` for the paper variants, none when E_f of (22) is empty), under a per-variant name
(each then keeps its own memory pool in C, so that an instance holds its slots for its life).
The step the wrapper takes from their results (w + dw, the QP's multipliers, its success flag) is the one
``RealTimeIteration.step`` takes, so the C and the Python law compute the same doubles.

One defect of casadi 3.8.2's generated DAQP interface is mended (``_mend_daqp_setup_failure``): when DAQP's setup
fails (it does on the diverging predictor of the published design, |z| ~ 1e20), the generated ``casadi_daqp_solve``
returns before it sets the QP's success flag, which its caller then reads uninitialised, so a failed QP could pass
as solved where casadi's own interface reports the failure.  The rewrite must match exactly once, else
``MPCCodegenError``: a casadi whose generated code differs is refused rather than misread.

The generated code compiles with ``compiler.compile_shared`` (-Wall -Wextra -Werror) once its one warning,
-Wunused-parameter (casadi's functions take iw, w and mem whether they use them or not), is silenced by a pragma at
the top of the generated file (``GENERATED_PRAGMAS``); it includes DAQP's header and links DAQP's static library as
shipped in the casadi wheel (``daqp_paths``), so the result needs libc and libm only.
"""

from __future__ import annotations

import math
from pathlib import Path

import casadi as ca

from fmu_src.design_document import VARIANTS, Design
from fmu_src.mpc import ITERATIONS, RealTimeIteration

NATIVE_DIR = Path(__file__).resolve().parent
#: the fixed part: the interface and its implementation on top of the generated tables
MPC_HEADER = NATIVE_DIR / "mpc.h"
WRAPPER = NATIVE_DIR / "mpc_wrapper.c"
#: written into the build folder
GENERATED_HEADER = "mpc_generated.h"
CASADI_NAME = "unicycle_mpc_casadi"
#: how many solver instances may exist at once (casadi's static memory pool per function)
MAX_INSTANCES = 64
#: casadi's generated functions leave some parameters unused (iw, w, mem): the only warning -Wall -Wextra gives on
#: them, silenced in the generated file alone
GENERATED_PRAGMAS = '#pragma GCC diagnostic ignored "-Wunused-parameter"'


class MPCCodegenError(RuntimeError):
    """The MPC cannot be generated: a design is unusable, a dependency is missing or casadi's generated code is not
    the one expected."""


def daqp_paths() -> tuple[Path, Path]:
    """(include folder, static library) of DAQP as the casadi wheel ships them: ``include/daqp/api.h`` and
    ``libdaqpstat.a`` beside casadi's Python module.  ``MPCCodegenError`` if either is missing."""
    root = Path(ca.__file__).resolve().parent
    include, library = root / "include", root / "libdaqpstat.a"
    if not (include / "daqp" / "api.h").is_file() or not library.is_file():
        raise MPCCodegenError(f"casadi {ca.__version__} at {root} lacks DAQP's header include/daqp/api.h or its "
                              f"static library libdaqpstat.a, which the native MPC links")
    return include, library


def rti_mpc(design: Design):
    """The MPC the Python law of ``design`` builds with the rti solver, or None when the variant has none."""
    from fmu_src.law import ControlLaw

    doc = design.to_dict()
    doc["mpc"] = {**doc["mpc"], "solver": "rti"}
    return ControlLaw(Design.from_dict(doc)).mpc


def c_prefix(index: int) -> str:
    """The name of the real-time iteration of the variant ``VARIANTS[index]``: its functions are
    ``<prefix>_linearise`` and ``<prefix>_qp`` in C."""
    return f"unicycle_mpc_v{index}"


def write_mpc_sources(designs: dict[str, Design], folder) -> list[Path]:
    """Write the generated MPC into ``folder`` (which must exist).

    Parameters
    ----------
    designs : dict
        ``{variant: Design}``; a variant left out, or whose design has no MPC (empty E_f), gets none in C
        (``unicycle_mpc_dims`` returns 0).
    folder : path
        The build folder.

    Returns
    -------
    list of Path
        The C sources to compile, ``folder/unicycle_mpc_casadi.c`` and ``fmu_src/native/mpc_wrapper.c``; compile
        them with ``include_dirs=(folder, NATIVE_DIR, daqp_paths()[0])``, ``link=daqp_paths()[1:]`` and
        ``quick=`` the first, the generated one (-O1, see ``compiler.compile_shared``).

    Raises
    ------
    MPCCodegenError
        An unknown variant, or no DAQP in the casadi installation.
    """
    folder = Path(folder)
    unknown = sorted(set(designs) - set(VARIANTS))
    if unknown:
        raise MPCCodegenError(f"unknown variant(s) {', '.join(map(repr, unknown))}; expected {', '.join(VARIANTS)}")
    daqp_paths()
    mpcs = {i: rti_mpc(designs[v]) for i, v in enumerate(VARIANTS) if v in designs}
    mpcs = {i: m for i, m in mpcs.items() if m is not None}
    budgets = {i: float(designs[VARIANTS[i]].mpc.get("time_budget", 0.0))
               * float(designs[VARIANTS[i]].mpc["application_time"]) for i in mpcs}
    source = folder / f"{CASADI_NAME}.c"
    if mpcs:
        cg = ca.CodeGenerator(f"{CASADI_NAME}.c", {"with_header": True})
        for i, m in mpcs.items():
            b = m.bounds
            rti = RealTimeIteration(m.nlp, b["lbx"], b["ubx"], b["lbg"], b["ubg"], name=c_prefix(i))
            cg.add(rti.linearise)
            cg.add(rti.qp)
        cg.generate(f"{folder}/")
        text = _mend_daqp_setup_failure(source.read_text())
    else:
        text = "/* no variant has an MPC */\n"
        (folder / f"{CASADI_NAME}.h").write_text("/* no variant has an MPC */\n#define casadi_real double\n"
                                                 "#define casadi_int long long int\n")
    source.write_text(f"#define CASADI_MAX_NUM_THREADS {MAX_INSTANCES}\n{GENERATED_PRAGMAS}\n{text}")
    (folder / GENERATED_HEADER).write_text(_generated_header(mpcs, budgets))
    return [source, WRAPPER]


#: casadi_daqp_solve's early return on a failed DAQP setup, and the same return with the QP marked as failed
_DAQP_SETUP_RETURN = "\n  flag = setup_daqp(&d->daqp,&d->work,&(d->res.setup_time));\n  if (flag<0) return 1;\n"
_DAQP_SETUP_MENDED = ("\n  flag = setup_daqp(&d->daqp,&d->work,&(d->res.setup_time));\n"
                      "  if (flag<0) {\n    d_qp->success = 0;\n    return 1;\n  }\n")


def _mend_daqp_setup_failure(text: str) -> str:
    """The generated C with a failed DAQP setup reported as a failed QP (see the module's docstring)."""
    found = text.count(_DAQP_SETUP_RETURN)
    if found != 1:
        raise MPCCodegenError(f"casadi {ca.__version__}'s generated DAQP interface is not the one expected: its setup "
                              f"failure return appears {found} times, not once")
    return text.replace(_DAQP_SETUP_RETURN, _DAQP_SETUP_MENDED)


def _num(x: float) -> str:
    x = float(x)
    if math.isinf(x):
        return "INFINITY" if x > 0 else "-INFINITY"
    if math.isnan(x):
        raise MPCCodegenError("a bound of the MPC is NaN")
    return x.hex()


def _array(name: str, values) -> str:
    values = list(values)
    body = ", ".join(_num(v) for v in values) if values else "0.0"
    return f"static const double {name}[{max(len(values), 1)}] = {{{body}}};\n"


def _sizes(m) -> tuple[int, int, int, int, int]:
    """(n_w, n_p, n_g, non-zeros of the QP's H, of its A) of an MPC."""
    lin = m.rti.linearise
    return (m.bounds["lbx"].size, int(m.nlp["p"].numel()), m.bounds["lbg"].size,
            lin.sparsity_out("h").nnz(), lin.sparsity_out("a").nnz())


def _function_entry(name: str) -> str:
    return f"{{{name}, {name}_work, {name}_checkout, {name}_release}}"


def _generated_header(mpcs: dict, budgets: dict) -> str:
    sizes = {i: _sizes(m) for i, m in mpcs.items()}

    def largest(k: int) -> int:
        return max([s[k] for s in sizes.values()] + [1])

    lines = [
        "/* Generated by fmu_src/native/mpc_codegen.py at build time: the MPC of each variant for mpc_wrapper.c. */",
        "#ifndef UNICYCLE_MPC_GENERATED_H",
        "#define UNICYCLE_MPC_GENERATED_H",
        "",
        f"#define UNICYCLE_MPC_N_VARIANTS {len(VARIANTS)}",
        f"#define UNICYCLE_MPC_MAX_W {largest(0)}",
        f"#define UNICYCLE_MPC_MAX_P {largest(1)}",
        f"#define UNICYCLE_MPC_MAX_G {largest(2)}",
        f"#define UNICYCLE_MPC_MAX_INSTANCES {MAX_INSTANCES}",
        f"#define UNICYCLE_MPC_ITERATIONS {int(ITERATIONS)}",
        "",
        "#ifdef UNICYCLE_MPC_TABLES",
        f'#include "{CASADI_NAME}.h"',
        "",
    ]
    entries = []
    none = "{NULL, NULL, NULL, NULL}"
    for i in range(len(VARIANTS)):
        if i not in mpcs:
            entries.append(f"    {{0, 0, 0, 0, 0, 0, NULL, NULL, 0.0, {none}, {none}}}, /* {VARIANTS[i]}: no MPC */")
            continue
        b = mpcs[i].bounds
        lines.append(f"/* {VARIANTS[i]} */")
        for key in ("lbx", "ubx"):
            lines.append(_array(f"unicycle_mpc_{key}_v{i}", b[key]).rstrip())
        n_w, n_p, n_g, nnz_h, nnz_a = sizes[i]
        entries.append(f"    {{1, {n_w}, {n_p}, {n_g}, {nnz_h}, {nnz_a}, unicycle_mpc_lbx_v{i}, unicycle_mpc_ubx_v{i}, "
                       f"{_num(budgets[i])}, {_function_entry(c_prefix(i) + '_linearise')}, "
                       f"{_function_entry(c_prefix(i) + '_qp')}}}, /* {VARIANTS[i]} */")
    lines += ["", "static const UnicycleMPCVariant unicycle_mpc_variants[UNICYCLE_MPC_N_VARIANTS] = {", *entries,
              "};", "#endif /* UNICYCLE_MPC_TABLES */", "", "#endif /* UNICYCLE_MPC_GENERATED_H */", ""]
    return "\n".join(lines)

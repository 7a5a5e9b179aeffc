"""The MPC of the native controller as C: ``write_mpc_sources(designs, folder)`` writes, at build time, the
casadi-generated sqpmethod + qrqp solver of each variant that has an MPC and ``mpc_generated.h`` (sizes, bounds,
time budget, entry points) for ``mpc_wrapper.c``, which implements ``mpc.h``.

The NLP is the very object the Python law solves: the ``fmu_src.mpc`` instance that ``fmu_src.law.ControlLaw``
builds for the design with ``mpc.solver = "sqp"`` (``SlidingMPC`` for ``corrected``, ``IntervalMPC`` for the paper
variants, none when E_f of (22) is empty), with the options ``fmu_src.mpc.SQP_OPTIONS``.

casadi 3.8.2's generated solver returns 0 whether it converged, reached ``max_iter`` or stopped on a short step
(only evaluation errors give non-zero).  So that the C path applies the success rule of the Python path
(``stats()["return_status"] == "Solve_Succeeded"``), ``_patch_exit_codes`` rewrites the three stopping tests of
each generated main loop to set the function's return value: 0 converged, 2 iteration cap, 1 any other stop.
Each rewrite must match exactly once per solver with the thresholds of ``SQP_OPTIONS``, else
``MPCCodegenError``: a casadi whose generated code differs is refused rather than misread.

The generated code compiles with ``compiler.compile_shared`` (-Wall -Wextra -Werror) once its one warning,
-Wunused-parameter (casadi's functions take iw, w and mem whether they use them or not), is silenced by a pragma at
the top of the generated file (``GENERATED_PRAGMAS``); it links against libc and libm only.
"""

from __future__ import annotations

import math
import re
from pathlib import Path

import casadi as ca

from fmu_src.design_document import VARIANTS, Design
from fmu_src.mpc import SQP_OPTIONS

NATIVE_DIR = Path(__file__).resolve().parent
#: the fixed part: the interface and its implementation on top of the generated tables
MPC_HEADER = NATIVE_DIR / "mpc.h"
WRAPPER = NATIVE_DIR / "mpc_wrapper.c"
#: written into the build folder
GENERATED_HEADER = "mpc_generated.h"
CASADI_NAME = "unicycle_mpc_casadi"
#: how many solver instances may exist at once (casadi's static memory pool per solver)
MAX_INSTANCES = 64
#: casadi's generated functions leave some parameters unused (iw, w, mem): the only warning -Wall -Wextra gives on
#: them, silenced in the generated file alone
GENERATED_PRAGMAS = '#pragma GCC diagnostic ignored "-Wunused-parameter"'


class MPCCodegenError(RuntimeError):
    """The MPC cannot be generated: a design is unusable or casadi's generated code is not the one expected."""


def sqp_mpc(design: Design):
    """The MPC the Python law of ``design`` builds with the sqp solver, or None when the variant has none."""
    from fmu_src.law import ControlLaw

    doc = design.to_dict()
    doc["mpc"] = {**doc["mpc"], "solver": "sqp"}
    return ControlLaw(Design.from_dict(doc)).mpc


def solver_name(index: int) -> str:
    """The C name of the generated solver of the variant ``VARIANTS[index]``."""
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
        them with ``include_dirs=(folder, NATIVE_DIR)`` (``mpc_generated.h`` and ``unicycle_mpc_casadi.h`` are in
        ``folder``, ``mpc.h`` in ``NATIVE_DIR``) and ``quick=`` the first, the generated one (-O1: a third of the
        compile time, see ``compiler.compile_shared``).

    Raises
    ------
    MPCCodegenError
        An unknown variant, or generated code that ``_patch_exit_codes`` does not recognise.
    """
    folder = Path(folder)
    unknown = sorted(set(designs) - set(VARIANTS))
    if unknown:
        raise MPCCodegenError(f"unknown variant(s) {', '.join(map(repr, unknown))}; expected {', '.join(VARIANTS)}")
    mpcs = {i: sqp_mpc(designs[v]) for i, v in enumerate(VARIANTS) if v in designs}
    mpcs = {i: m for i, m in mpcs.items() if m is not None}
    budgets = {i: float(designs[VARIANTS[i]].mpc.get("time_budget", 0.0))
               * float(designs[VARIANTS[i]].mpc["application_time"]) for i in mpcs}
    source = folder / f"{CASADI_NAME}.c"
    if mpcs:
        cg = ca.CodeGenerator(f"{CASADI_NAME}.c", {"with_header": True})
        for i, m in mpcs.items():
            cg.add(ca.nlpsol(solver_name(i), "sqpmethod", m.nlp, SQP_OPTIONS))
        cg.generate(f"{folder}/")
        text = _patch_exit_codes(source.read_text(), len(mpcs))
    else:
        text = "/* no variant has an MPC */\n"
        (folder / f"{CASADI_NAME}.h").write_text("/* no variant has an MPC */\n#define casadi_real double\n"
                                                 "#define casadi_int long long int\n")
    source.write_text(f"#define CASADI_MAX_NUM_THREADS {MAX_INSTANCES}\n{GENERATED_PRAGMAS}\n{text}")
    (folder / GENERATED_HEADER).write_text(_generated_header(mpcs, budgets))
    return [source, WRAPPER]


def _patch_exit_codes(text: str, n_solvers: int) -> str:
    """The generated C with each sqpmethod main loop returning 0 (converged), 2 (iteration cap) or 1 (other stop)."""
    opts = SQP_OPTIONS
    rules = [
        # declare the verdict, "other stop" until a test below says otherwise
        (r"(\n  casadi_int iter_count=0, ls_iter=0;\n)", r"\1  int unicycle_exit = 1;\n", None),
        (r"(\n    if \(iter_count >= 0 && pr_inf < ([-+.e0-9]+) && du_inf < ([-+.e0-9]+)\)) break;",
         r"\1 { unicycle_exit = 0; break; }", (opts["tol_pr"], opts["tol_du"])),
        (r"(\n    if \(iter_count >= ([0-9]+)\)) break;", r"\1 { unicycle_exit = 2; break; }", (opts["max_iter"],)),
        (r"(\n  if \(d_nlp\.lam_p\) casadi_copy\(d_nlp\.lam_p, [0-9]+, d_nlp\.lam_p\);\n)  return 0;\n}",
         r"\1  return unicycle_exit;\n}", None),
    ]
    for pattern, replacement, expected in rules:
        matches = list(re.finditer(pattern, text))
        if len(matches) != n_solvers:
            raise MPCCodegenError(f"casadi {ca.__version__}'s generated sqpmethod is not the one expected: "
                                  f"{pattern!r} matches {len(matches)} times, not {n_solvers}")
        for m in matches:
            if expected is not None and tuple(float(g) for g in m.groups()[1:]) != tuple(map(float, expected)):
                raise MPCCodegenError(f"generated stopping test {m.group(1).strip()!r} does not use the options "
                                      f"{expected}")
        text = re.sub(pattern, replacement, text)
    return text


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


def _generated_header(mpcs: dict, budgets: dict) -> str:
    dims = {i: (m.bounds["lbx"].size, int(m.nlp["p"].numel()), m.bounds["lbg"].size) for i, m in mpcs.items()}
    lines = [
        "/* Generated by fmu_src/native/mpc_codegen.py at build time: the MPC of each variant for mpc_wrapper.c. */",
        "#ifndef UNICYCLE_MPC_GENERATED_H",
        "#define UNICYCLE_MPC_GENERATED_H",
        "",
        f"#define UNICYCLE_MPC_N_VARIANTS {len(VARIANTS)}",
        f"#define UNICYCLE_MPC_MAX_W {max([d[0] for d in dims.values()] + [1])}",
        f"#define UNICYCLE_MPC_MAX_P {max([d[1] for d in dims.values()] + [1])}",
        f"#define UNICYCLE_MPC_MAX_G {max([d[2] for d in dims.values()] + [1])}",
        f"#define UNICYCLE_MPC_SQP_MAX_ITER {int(SQP_OPTIONS['max_iter'])}",
        f"#define UNICYCLE_MPC_MAX_INSTANCES {MAX_INSTANCES}",
        "",
        "#ifdef UNICYCLE_MPC_TABLES",
        f'#include "{CASADI_NAME}.h"',
        "",
    ]
    entries = []
    for i in range(len(VARIANTS)):
        if i not in mpcs:
            entries.append(f"    {{0, 0, 0, 0, NULL, NULL, NULL, NULL, 0.0, NULL, NULL, NULL, NULL}}, "
                           f"/* {VARIANTS[i]}: no MPC */")
            continue
        b = mpcs[i].bounds
        lines.append(f"/* {VARIANTS[i]} */")
        for key in ("lbx", "ubx", "lbg", "ubg"):
            lines.append(_array(f"unicycle_mpc_{key}_v{i}", b[key]).rstrip())
        n_w, n_p, n_g = dims[i]
        f = solver_name(i)
        entries.append(f"    {{1, {n_w}, {n_p}, {n_g}, unicycle_mpc_lbx_v{i}, unicycle_mpc_ubx_v{i}, "
                       f"unicycle_mpc_lbg_v{i}, unicycle_mpc_ubg_v{i}, {_num(budgets[i])}, {f}, {f}_work, "
                       f"{f}_checkout, {f}_release}}, /* {VARIANTS[i]} */")
    lines += ["", "static const UnicycleMPCVariant unicycle_mpc_variants[UNICYCLE_MPC_N_VARIANTS] = {", *entries,
              "};", "#endif /* UNICYCLE_MPC_TABLES */", "", "#endif /* UNICYCLE_MPC_GENERATED_H */", ""]
    return "\n".join(lines)

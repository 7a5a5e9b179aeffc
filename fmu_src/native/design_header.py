"""The design numbers of the three variants as C: ``write_design_header(designs, folder)`` writes
``design_constants.h`` for the native law (``law.c``), at build time.

Every number is written as a C99 hexadecimal floating literal (``float.hex``), so the C law reads the very doubles
the Python law reads (``fmu_src.law``), with the decimal ``repr`` beside it as a comment.  The header defines
``UnicycleDesign`` (what the law of one variant needs: limits, A0, z0, h, the switching threshold of (18)/(22),
the ISMC numbers of (13)/(14) or correction 6, the predictor (17) or correction 4, the feedback (19) or K of
correction 5, V_z of (22) or P, whether there is an MPC, the verification verdict) and ``UNICYCLE_DESIGNS``, one per
variant in the order of ``fmu_src.interface.VARIANTS``, each with the controller's calculated parameters in the
order of ``fmu_src.interface.DESIGN_NUMBERS`` (NaN where Python has None).  The variant order and the numbers' names
come from the generated ``unicycle_interface.h`` (``fmu_src.native.interface_header``), which it includes.
"""

from __future__ import annotations

import math
import re
from pathlib import Path

from fmu_src.c_literals import c_real, c_string
from fmu_src.design_document import Design
from fmu_src.interface import DESIGN_NUMBERS, VARIANTS, design_number

from .interface_header import HEADER as INTERFACE_HEADER

HEADER = "design_constants.h"
#: largest number of polytope vertices of the corrected predictor (the corrected polytope has 4)
MAX_VERTICES = 8


class DesignHeaderError(ValueError):
    """The designs cannot be written as the header (a variant missing, a shape the law does not know)."""


def _num(x) -> str:
    """One double as an exact C literal (NaN for None, as the controller's calculated parameters)."""
    x = float("nan") if x is None else float(x)
    if math.isnan(x):
        return "NAN"
    if math.isinf(x):
        return "INFINITY" if x > 0 else "-INFINITY"
    return f"{c_real(x)} /* {x!r} */"


def _array(values, shape: tuple[int, ...], name: str) -> str:
    """A nested C initialiser of ``shape`` from nested sequences, checked to have that shape."""
    if not shape:
        return _num(values)
    values = list(values)
    if len(values) != shape[0]:
        raise DesignHeaderError(f"{name}: expected {shape[0]} entries, got {len(values)}")
    sep = ",\n" if len(shape) > 1 else ", "
    return "{" + sep.join(_array(v, shape[1:], name) for v in values) + "}"


def _fields(d: Design) -> list[tuple[str, str]]:
    """(field, C initialiser) of one variant's ``UnicycleDesign``."""
    corrected = d.variant == "corrected"
    thr = d.switching["threshold"]
    ver = d.verification
    f = [
        ("corrected", "1" if corrected else "0"),
        ("verified", "1" if ver.get("passed", False) else "0"),
        ("allowed_unverified", "1" if ver.get("allowed_unverified", False) else "0"),
        ("failed_checks", c_string(", ".join(row["name"] for row in ver.get("failed", [])) or "no record")),
        ("has_mpc", "1" if corrected or not d.switching["empty"] else "0"),
        ("has_threshold", "0" if thr is None else "1"),
        ("threshold", _num(0.0 if thr is None else thr)),
        ("h", _num(d.mpc["application_time"])),
        ("v_lo", _num(d.limits["v"][0])), ("v_hi", _num(d.limits["v"][1])),
        ("w_lo", _num(d.limits["omega"][0])), ("w_hi", _num(d.limits["omega"][1])),
        ("A0", _array(d.polytope["A0"], (3, 3), "polytope.A0")),
        ("z0", _array(list(d.z0["lower"]) + list(d.z0["upper"]), (6,), "z0")),
        ("gamma", _num(d.ismc["gamma"])),
    ]
    if corrected:
        At = d.predictor["A_tilde"]
        if not 0 < len(At) <= MAX_VERTICES:
            raise DesignHeaderError(f"predictor.A_tilde: 1 to {MAX_VERTICES} vertices expected, got {len(At)}")
        f += [
            ("d_max", _num(d.limits["d_max"])),
            ("phi_min", _num(d.ismc["boundary_layer_min"])),
            ("K", _array(d.lmi["K"], (2, 3), "lmi.K")),
            ("P", _array(d.lmi["P"], (3, 3), "lmi.P")),
            ("n_vertices", str(len(At))),
            ("A_tilde", "{" + ",\n".join(_array(M, (3, 3), "predictor.A_tilde") for M in At) + "}"),
        ]
    else:
        pr = d.predictor
        f += [
            ("F_max", _num(d.ismc["F_max"])), ("A_max", _num(d.ismc["A_max"])),
            ("A0c", _array(pr["A0c"], (6, 6), "predictor.A0c")),
            ("A1c", _array(pr["A1c"], (6, 6), "predictor.A1c")),
            ("A2c", _array(pr["A2c"], (6, 6), "predictor.A2c")),
            ("Bc", _array(pr["Bc"], (6, 2), "predictor.Bc")),
            ("Kl", _array(d.lmi["K"], (3, 2, 6), "lmi.K")),
            ("Pl", _array(d.lmi["P"], (3, 6), "lmi.P")),
        ]
    f.append(("numbers", "{" + ", ".join(_num(design_number(d, n)) for n in DESIGN_NUMBERS) + "}"))
    return f


_STRUCT = """\
typedef struct {
    int corrected;            /* 1: CorrectedLaw (corrections 2-7), 0: PaperLaw */
    int verified;             /* the design passed its a-posteriori LMI check */
    int allowed_unverified;   /* used although it failed (--allow-unverified) */
    const char *failed_checks; /* the failing inequalities, comma-separated ("no record" if none is named) */
    int has_mpc;              /* 0: empty E_f, every MPC instant counted as infeasible */
    int has_threshold;        /* 0: no switching set (threshold None in Python) */
    double threshold;         /* V_z <= threshold selects the state feedback, (18) */
    double h;                 /* MPC application time, s */
    double v_lo, v_hi, w_lo, w_hi;  /* V and W */
    double A0[3][3];          /* known part of A(rho): the integral of (11) */
    double z0[6];             /* predictor at reset (z_lower, z_upper) */
    double gamma;             /* ISMC margin, (14) and correction 6 */
    /* PaperLaw: gain (14), predictor (17), feedback (19), V_z (22) with diagonal P_l */
    double F_max, A_max;
    double A0c[6][6], A1c[6][6], A2c[6][6], Bc[6][2];
    double Kl[3][2][6], Pl[3][6];
    /* CorrectedLaw: gain and boundary layer (correction 6), u0 = K e and V = e'Pe (correction 5),
       max/min predictor over the vertices A_tilde (correction 4) */
    double d_max, phi_min;
    double K[2][3], P[3][3];
    int n_vertices;
    double A_tilde[UNICYCLE_DESIGN_MAX_VERTICES][3][3];
    double numbers[UNICYCLE_N_DESIGN_NUMBERS];  /* UNICYCLE_DESIGN_NUMBER_NAMES (unicycle_interface.h) */
} UnicycleDesign;
"""


def header_text(designs: dict[str, Design]) -> str:
    """The text of ``design_constants.h`` for ``designs`` (one ``Design`` per variant of ``VARIANTS``)."""
    missing = [v for v in VARIANTS if v not in designs]
    if missing:
        raise DesignHeaderError(f"no design for the variant(s) {', '.join(missing)}")
    wrong = [v for v in VARIANTS if designs[v].variant != v]
    if wrong:
        raise DesignHeaderError(f"designs[{wrong[0]!r}] is the design of {designs[wrong[0]].variant!r}")
    # the scenario's name is the user's text: only letters, digits and ._- of it go into the comment
    scen = sorted({re.sub(r"[^A-Za-z0-9._-]", "_", str(designs[v].scenario.get("name", ""))) for v in VARIANTS})
    out = [
        "/* Generated by fmu_src/native/design_header.py at build time: the designs of the scenario "
        f"{', '.join(scen)}. Do not edit. */",
        "#ifndef UNICYCLE_DESIGN_CONSTANTS_H", "#define UNICYCLE_DESIGN_CONSTANTS_H", "",
        "#include <math.h>", "",
        f'#include "{INTERFACE_HEADER}"', "",
        f"#define UNICYCLE_DESIGN_MAX_VERTICES {MAX_VERTICES}", "",
        _STRUCT,
        "static const UnicycleDesign UNICYCLE_DESIGNS[UNICYCLE_N_VARIANTS] = {",
    ]
    for v in VARIANTS:
        body = ",\n".join(f"    .{name} = {init}".replace("\n", "\n        ") for name, init in _fields(designs[v]))
        out.append(f"    /* {v} */\n    {{\n{body}\n    }},")
    out += ["};", "", "#endif", ""]
    return "\n".join(out)


def write_design_header(designs: dict[str, Design], folder) -> Path:
    """Write ``design_constants.h`` for ``designs`` into ``folder`` (which must exist) and return its path.

    Raises
    ------
    DesignHeaderError
        A variant of ``VARIANTS`` has no design, or a matrix has a shape the law does not know.
    """
    path = Path(folder) / HEADER
    path.write_text(header_text(designs))
    return path

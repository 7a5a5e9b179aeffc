"""``unicycle-cosim check``: FMI 2.0 compliance checks on any FMU (exit status = number of problems)."""

from __future__ import annotations

import sys
import zipfile
from pathlib import Path

from fmpy import read_model_description, simulate_fmu
from fmpy.validation import validate_fmu

from fmu_src.fmi.model_description import validate_xsd


def check_fmu(path: str | Path) -> list[str]:
    """Problems found in one FMU: fmpy's validation, the FMI 2.0 XSD, co-simulation capabilities and a 10-step
    run in fmpy.  An empty list means the FMU passed."""
    path = Path(path)
    if not path.is_file():
        return [f"{path}: no such file"]
    try:
        with zipfile.ZipFile(path) as zf:
            xml = zf.read("modelDescription.xml")
    except (zipfile.BadZipFile, KeyError) as exc:
        return [f"{path}: not an FMU archive ({exc})"]
    problems = [f"fmpy validation: {p}" for p in validate_fmu(str(path))]
    problems += [f"FMI 2.0 XSD: {p}" for p in validate_xsd(xml)]
    if problems:
        return problems
    md = read_model_description(str(path))
    cs = md.coSimulation
    if cs is None:
        return ["no CoSimulation element: not a co-simulation FMU"]
    for flag in ("canGetAndSetFMUstate", "canSerializeFMUstate"):
        if not getattr(cs, flag):
            problems.append(f"CoSimulation/{flag} is false")
    for v in md.modelVariables:
        if not v.description:
            problems.append(f"variable {v.name} has no description")
    try:
        simulate_fmu(str(path), stop_time=0.01, step_size=1e-3, output_interval=1e-3, validate=False)
    except Exception as exc:
        problems.append(f"10-step run in fmpy failed: {exc}")
    return problems


def check_fmus(paths) -> int:
    """Check each FMU, print its problems, return the total number of problems."""
    total = 0
    for p in paths:
        problems = check_fmu(p)
        total += len(problems)
        print(f"{p}: {'OK' if not problems else f'{len(problems)} problem(s)'}")
        for msg in problems:
            print(f"  - {msg}")
    if total:
        print(f"{total} problem(s)", file=sys.stderr)
    return total

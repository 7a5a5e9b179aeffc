"""The variables of the built FMUs as the system files need them: read from each FMU's own model description, so
that a system file always names what the FMU really has."""

from __future__ import annotations

from pathlib import Path

from fmu_src.interface import ELEMENTS


class SystemFileError(RuntimeError):
    """A system file (SSP, OSP, container, cross-check artifact) could not be written or failed its validation;
    the message names the file and the problem."""


def descriptions(fmu_dir: str | Path) -> dict:
    """{element name: fmpy ModelDescription} of the loop's FMUs in ``fmu_dir``."""
    from fmpy import read_model_description

    return {element: read_model_description(str(Path(fmu_dir) / f"{model}.fmu"), validate=False)
            for element, model in ELEMENTS.items()}


def variables(md) -> dict:
    """{name: fmpy ModelVariable} of one model description."""
    return {v.name: v for v in md.modelVariables}


def parameters(md) -> list:
    """The FMU's parameters a tool may set (causality ``parameter``) with their start values, the scenario's: the
    build writes the scenario into every parameter's start value."""
    return [v for v in md.modelVariables if v.causality == "parameter"]


def xml_value(var) -> str:
    """The start value of ``var`` written as XML Schema writes its type (``true``/``false`` for a Boolean)."""
    if var.type == "Boolean":
        return "true" if str(var.start).lower() in ("true", "1") else "false"
    return str(var.start)

"""``UnicycleLoop.fmu``: the closed loop as one FMI 2.0 co-simulation FMU, made with fmu-manipulation-toolbox's
container (the ``fmucontainer`` tool's Python API).

The container embeds the three FMUs, steps them at the scenario's step (1 ms) in the sequential order controller
-> plant -> reference (``fmu_src.interface.SEQUENTIAL_ORDER``), the order that reproduces the orchestrator's
Gauss-Seidel master exactly (the toolbox's default parallel mode is the Jacobi master), with the loop's
connections inside.  It has no inputs; its outputs are the pose, the reference, the commands and the main
diagnostics (``fmu_src.interface.OUTPUTS``, under their own names); every parameter of the three FMUs is exposed as
``<fmu in lower case>.<name>`` (e.g. ``unicycleplant.x0``) with the scenario's value as its start value.  The
other outputs of the embedded FMUs are dropped explicitly.

The toolbox warns about two things this loop does on purpose; ``write_container`` accepts exactly these two and
refuses the build (``SystemFileError``) on any other warning or error of the toolbox:

* ``Loop of links through the embedded FMU 'UnicycleController.fmu': it is initialized without the values its
  inputs get from the loop``: the controller is a sampled controller, it reads its inputs at ``fmi2DoStep`` only,
  so its initialisation does not use them; before its first step the container has set them from the plant's and
  the reference's initial outputs;
* ``Sequential mode: the order of the configuration does not match the topological order of the links``: the
  topological order (reference, controller, plant) would step the reference to t_1 before the controller reads
  it; controller first is the Gauss-Seidel order, reference and pose at t_k into the controller, its fresh
  command into the plant.
"""

from __future__ import annotations

import logging
import re
from pathlib import Path

from fmu_src.interface import CONNECTIONS, ELEMENTS, OUTPUTS, SEQUENTIAL_ORDER
from .variables import SystemFileError, descriptions

NAME = "UnicycleLoop"
FILE = f"{NAME}.fmu"
#: the toolbox warnings this loop causes on purpose (module docstring)
EXPECTED_WARNINGS = (
    re.compile(r"Loop of links through the embedded FMU 'UnicycleController\.fmu'"),
    re.compile(r"Sequential mode: the order of the configuration does not match the topological order"),
)


class _Collect(logging.Handler):
    def __init__(self):
        super().__init__(logging.WARNING)
        self.records: list[logging.LogRecord] = []

    def emit(self, record: logging.LogRecord) -> None:
        self.records.append(record)


def write_container(fmu_dir: str | Path, step_size: float) -> Path:
    """Write ``UnicycleLoop.fmu`` beside the FMUs in ``fmu_dir`` (module docstring); ``SystemFileError`` on a
    toolbox failure or an unexpected toolbox warning."""
    from fmu_manipulation_toolbox.assembly import AssemblyNode

    fmu_dir = Path(fmu_dir)
    mds = descriptions(fmu_dir)
    node = AssemblyNode(FILE, step_size=step_size, sequential=True, auto_link=False, auto_input=False,
                        auto_output=False, auto_parameter=True)
    fmu = {element: f"{model}.fmu" for element, model in ELEMENTS.items()}
    for element in SEQUENTIAL_ORDER:
        node.add_fmu(fmu[element])
    used = set(OUTPUTS) | {(c.source, c.source_var) for c in CONNECTIONS}
    for c in CONNECTIONS:
        node.add_link(fmu[c.source], c.source_var, fmu[c.target], c.target_var)
    for element, name in OUTPUTS:
        node.add_output(fmu[element], name, name)
    for element, md in mds.items():
        for v in md.modelVariables:
            if v.causality == "output" and (element, v.name) not in used:
                node.add_drop_port(fmu[element], v.name)
    logger = logging.getLogger("fmu_manipulation_toolbox")
    handler, propagate = _Collect(), logger.propagate
    logger.addHandler(handler)
    logger.propagate = False
    try:
        node.make_fmu(fmu_dir)
    except Exception as exc:  # AssemblyError, or whatever the toolbox raises on the way
        raise SystemFileError(f"{FILE}: fmu-manipulation-toolbox failed: {exc}") from None
    finally:
        logger.removeHandler(handler)
        logger.propagate = propagate
    unexpected = [r.getMessage() for r in handler.records
                  if not any(p.search(r.getMessage()) for p in EXPECTED_WARNINGS)]
    if unexpected:
        (fmu_dir / FILE).unlink(missing_ok=True)
        raise SystemFileError(f"{FILE}: fmu-manipulation-toolbox warned: {'; '.join(unexpected)}")
    return fmu_dir / FILE

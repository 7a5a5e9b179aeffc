"""The pythonfmu kind of the product's three FMUs (reference, controller, plant), built from one scenario by the
packaging base ``fmu_src.packaging`` (paths, stamp, staleness, ``ensure_built``); this module supplies only how the
models are built (``write_models``).

Each FMU is built by ``fmu_src.fmi.build.build_fmu`` from its wrapper script (``MODELS``) with its parameter start
values from the scenario (a table reference's waypoints go into the reference FMU's resources instead:
``reference_resources``), the scenario as ``resources/scenario.json`` and, in the controller, the design JSON of
every variant.  Beside the FMUs it writes the loop's system files (``fmu_src.systems``: ``UnicycleLoop.ssp``,
``OspSystemStructure.xml``, the container ``UnicycleLoop.fmu``), each validated (``SystemFileError`` refuses the
build); the stamp records their SHA-256 too.
"""

from __future__ import annotations

import json
from pathlib import Path

from fmu_src.interface import CONTROLLER_MODEL, PLANT_MODEL, REFERENCE_MODEL, VARIANTS
from fmu_src.outputs import Stop
from fmu_src.packaging import STAMP, Packaging, fmu_digests, fmu_paths, start_values
from fmu_src.scenario import Scenario
from fmu_src.systems.write import write_system_files

from .build import build_fmu
from .reference import TABLE_RESOURCE

#: what the callers of the pythonfmu kind use, the packaging base's names among them
__all__ = ["MODELS", "PYTHON", "STAMP", "build_all", "ensure_built", "fmu_digests", "fmu_paths", "is_current",
           "reference_resources", "start_values", "write_models"]

HERE = Path(__file__).resolve().parent
#: FMU name -> wrapper script
MODELS = {
    REFERENCE_MODEL.name: HERE / "reference.py",
    CONTROLLER_MODEL.name: HERE / "controller.py",
    PLANT_MODEL.name: HERE / "plant.py",
}
KIND = "python"


def reference_resources(scenario: Scenario) -> dict[str, bytes]:
    """The reference FMU's own resources for ``scenario``: a table reference's waypoints (``TABLE_RESOURCE``,
    floats written exactly, so that the FMU's spline is the in-process one), nothing for the other kinds."""
    spec = scenario.reference_spec
    if spec["kind"] != "table":
        return {}
    table = {key: spec[key] for key in ("t", "x", "y", "periodic")}
    return {TABLE_RESOURCE: (json.dumps(table) + "\n").encode()}


def _design_resource(d) -> bytes:
    """The design JSON without its run-time measurements (design and LMI solve times), so that the same
    sources and scenario give the same FMU content and GUID."""
    data = d.to_dict()
    data.pop("design_time_s", None)
    data["lmi"].pop("solve_time_s", None)
    return (json.dumps(data, indent=2) + "\n").encode()


def write_models(scenario: Scenario, variant: str, designs: dict, folder: Path, stop: Stop) -> None:
    """Build the three pythonfmu FMUs into ``folder`` and write the system files beside them (``Packaging``)."""
    design_files = {f"design-{v}.json": _design_resource(designs[v]) for v in VARIANTS}
    starts = start_values(scenario, variant)
    scenario_json = json.dumps(scenario.to_dict(), indent=1, sort_keys=True).encode()
    for name, script in MODELS.items():
        stop.check("while building the FMUs")
        resources = {"scenario.json": scenario_json}
        if name == CONTROLLER_MODEL.name:
            resources.update(design_files)
        if name == REFERENCE_MODEL.name:
            resources.update(reference_resources(scenario))
        build_fmu(script, folder, resources=resources, start_values=starts[name])
    stop.check("while building the FMUs")
    write_system_files(folder, scenario)  # UnicycleLoop.ssp, OspSystemStructure.xml, UnicycleLoop.fmu, validated


PYTHON = Packaging(KIND, write_models)
build_all = PYTHON.build
is_current = PYTHON.is_current
ensure_built = PYTHON.ensure_built

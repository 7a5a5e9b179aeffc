"""The native kind of the product's three FMUs: the same models in C99, compiled at build time, no Python at run time.

Built by the packaging base ``fmu_src.packaging`` (paths, stamp, staleness, ``ensure_built``: ``NATIVE``), this
module supplying how a model is built (``write_models``) and the scenarios refused up front (``check_scenario``).
``build_native(scenario, variant, out_dir)`` writes ``UnicycleReference.fmu``, ``UnicycleController.fmu`` and
``UnicyclePlant.fmu``: each holds ``binaries/linux64/<model>.so`` (the FMI 2.0 layer ``fmi2_layer.c`` with its state
blob ``fmi2_state.c``, the checks shared with the pythonfmu kind ``fmu_src/fmi/fmi2_guard.c``, and the model's C file,
linked against libc and libm only), ``modelDescription.xml`` rendered by ``fmu_src.fmi.model_description`` from the
model's table in ``fmu_src.interface``, as the pythonfmu kind's (names, value references, causalities,
variabilities, units, descriptions; start values from the scenario) and ``resources/scenario.json``.  Each model is
compiled with its generated ``model_variables.h`` (the table as C, with the scenario's start values; see
fmi2_layer.h) and ``unicycle_interface.h`` (``fmu_src.native.interface_header``: variants, diagnostics, codes);
the controller also with ``design_constants.h`` (``fmu_src.native.design_header``, every number of the three
designs) and the casadi-generated MPC (``fmu_src.native.mpc_codegen``).  Generated files go into a temporary build
folder, removed afterwards.

The GUID is derived from the content (the description without its GUID, every source and generated file): the same
sources and scenario give the same GUID, and the binary checks it at ``fmi2Instantiate``.  The stamp names the kind,
so that ``is_current`` never takes FMUs of one kind for the other.
"""

from __future__ import annotations

import hashlib
import json
import tempfile
import uuid
from pathlib import Path
from xml.etree.ElementTree import Element, SubElement, tostring

from fmu_src import reference
from fmu_src.c_literals import c_real, c_string
from fmu_src.fmi import model_description
from fmu_src.fmi.build import write_fmu_archive
from fmu_src.fmi.guard import GUARD_DIR, GUARD_HEADER, GUARD_SOURCE
from fmu_src.fmi.slave import BaseSlave
from fmu_src.fmi.state import MAX_STATE_BYTES
from fmu_src.interface import (CONTROLLER_MODEL, MODELS as INTERFACE, PLANT_MODEL, REFERENCE_MAX_TIME,
                               REFERENCE_MODEL, Var)
from fmu_src.outputs import Stop
from fmu_src.packaging import Packaging, start_values
from fmu_src.scenario import Scenario, ScenarioError
from fmu_src.validation import D_MAX_BOUNDS, FMI_INTEGER, MAX_SUBSTEPS

from . import mpc_codegen
from .compiler import FLAGS, compile_shared
from .design_header import write_design_header
from .interface_header import write_interface_header

NATIVE_DIR = Path(__file__).resolve().parent
KIND = "native"
#: FMU name -> the model's C file in this folder
MODELS = {REFERENCE_MODEL.name: "reference.c", CONTROLLER_MODEL.name: "controller.c", PLANT_MODEL.name: "plant.c"}
GUID_NAMESPACE = uuid.UUID("0c6f6a52-2d1e-5e39-8f0b-7a4e1d3c9b25")
GENERATION_TOOL = "fmu_src.native (C99 + FMI 2.0 co-simulation layer)"
#: reference kinds the native reference computes (fmu_src/native/reference.c)
REFERENCE_KINDS = ("figure_eight", "circle")
#: the MPC solver the native controller runs (fmu_src/native/mpc_codegen.py)
NATIVE_MPC_SOLVER = "rti"
#: the size of a String variable's buffer in the FMI layer, terminating NUL included (FMI2L_MAX_STRING)
MAX_STRING = 128


def layer_defines() -> dict[str, str]:
    """The FMI layer's limits, given to the C compiler (fmi2_layer.h, fmi2_state.h): stated here and in
    ``fmu_src.fmi.state`` only."""
    return {"FMI2L_MAX_STRING": str(MAX_STRING), "FMI2L_MAX_STATE_BYTES": f"((size_t){MAX_STATE_BYTES})"}
_C_ENUMS = {
    "type": {"Real": "FMI2L_REAL", "Integer": "FMI2L_INTEGER", "Boolean": "FMI2L_BOOLEAN", "String": "FMI2L_STRING"},
    "causality": {"parameter": "FMI2L_PARAMETER", "calculatedParameter": "FMI2L_CALCULATED_PARAMETER",
                  "input": "FMI2L_INPUT", "output": "FMI2L_OUTPUT", "local": "FMI2L_LOCAL"},
    "variability": {"constant": "FMI2L_CONSTANT", "fixed": "FMI2L_FIXED", "tunable": "FMI2L_TUNABLE",
                    "discrete": "FMI2L_DISCRETE", "continuous": "FMI2L_CONTINUOUS"},
}


def _model_constants(name: str) -> dict[str, str]:
    """The numbers (and the native reference's kinds) of a model's Python definition that its C file needs, as
    exact C literals."""
    if name == PLANT_MODEL.name:
        return {"UNICYCLE_PLANT_MAX_SUBSTEPS": str(int(MAX_SUBSTEPS)),
                "UNICYCLE_PLANT_D_MAX_LOWER": c_real(D_MAX_BOUNDS[0]),
                "UNICYCLE_PLANT_D_MAX_UPPER": c_real(D_MAX_BOUNDS[1])}
    if name == REFERENCE_MODEL.name:
        return {"UNICYCLE_REFERENCE_MAX_TIME": c_real(REFERENCE_MAX_TIME),
                "UNICYCLE_REFERENCE_UNWRAP_STEP": c_real(reference.UNWRAP_STEP),
                "UNICYCLE_REFERENCE_VECTOR_FROM": str(int(reference.VECTOR_FROM)),
                "UNICYCLE_REFERENCE_CHUNK": str(int(reference.CHUNK)),
                "UNICYCLE_REFERENCE_NATIVE_KIND_LIST": c_string(", ".join(REFERENCE_KINDS))}
    return {}


def _start(var: Var, starts: dict, model: str):
    """The start value of ``var`` (the scenario's if given), checked to fit the C table."""
    value = starts.get(var.name, var.start)
    if value is None:
        return None
    if var.type == "Integer" and not FMI_INTEGER[0] <= int(value) <= FMI_INTEGER[1]:
        raise ScenarioError(f"{model}: the value {int(value)} of '{var.name}' does not fit the FMU's 32-bit Integer "
                            f"parameter (native kind)")
    if var.type == "String" and len(str(value).encode("utf-8")) >= MAX_STRING:
        raise ScenarioError(f"{model}: the value of '{var.name}' is longer than the native FMU's {MAX_STRING - 1} "
                            f"bytes")
    return value


def variables_header(name: str, table, starts: dict) -> str:
    """The text of ``model_variables.h`` for the model ``name`` (see fmi2_layer.h): its identifier, one ``VR_<name>``
    per variable (value reference = position in the table, as pythonfmu numbers them), the table with the start
    values ``starts`` (name -> value) over the table's own, and the model's constants."""
    rows, defines = [], []
    for vr, var in enumerate(table):
        if not var.name.isidentifier() or not var.name.isascii():
            raise ValueError(f"{name}: variable name {var.name!r} is not a C identifier")
        defines.append(f"#define VR_{var.name} {vr}")
        start = _start(var, starts, name)
        real = c_real(start) if var.type == "Real" and start is not None else "0.0"
        integer = str(int(start)) if var.type in ("Integer", "Boolean") and start is not None else "0"
        string = c_string(str(start)) if var.type == "String" and start is not None else '""'
        lo, hi = var.min, var.max
        rows.append(f"    {{{c_string(var.name)}, {_C_ENUMS['type'][var.type]}, "
                    f"{_C_ENUMS['causality'][var.causality]}, {_C_ENUMS['variability'][var.variability]}, {real}, "
                    f"{integer}, {string}, {int(lo is not None)}, {int(hi is not None)}, "
                    f"{c_real(lo if lo is not None else 0.0)}, {c_real(hi if hi is not None else 0.0)}}},")
    constants = [f"#define {k} {v}" for k, v in _model_constants(name).items()]
    return "\n".join([
        f"/* {name}: the variable table of fmu_src.native.package (generated at build time, do not edit) */",
        "#ifndef UNICYCLE_MODEL_VARIABLES_H", "#define UNICYCLE_MODEL_VARIABLES_H", "",
        f"#define FMI2L_MODEL_IDENTIFIER {c_string(name)}", f"#define FMI2L_N_VARIABLES {len(table)}",
        *defines, *constants, "",
        "static const Fmi2lVariable FMI2L_VARIABLES[FMI2L_N_VARIABLES] = {", *rows, "};", "", "#endif", ""])


def description_source(name: str, table) -> bytes:
    """The skeleton ``fmu_src.fmi.model_description.render`` completes: the model's attributes, its co-simulation
    capabilities, log categories and each variable's value reference (its position in the table)."""
    root = Element("fmiModelDescription", fmiVersion="2.0", modelName=name, guid="",
                   variableNamingConvention="structured")
    SubElement(root, "CoSimulation", modelIdentifier=name, needsExecutionTool="false",
               canHandleVariableCommunicationStepSize="true", canInterpolateInputs="false",
               canBeInstantiatedOnlyOncePerProcess="false", canNotUseMemoryManagementFunctions="true",
               canGetAndSetFMUstate="true", canSerializeFMUstate="true")
    categories = SubElement(root, "LogCategories")
    for category, text in BaseSlave.log_categories.items():
        SubElement(categories, "Category", name=category, description=text)
    variables = SubElement(root, "ModelVariables")
    for vr, var in enumerate(table):
        SubElement(variables, "ScalarVariable", name=var.name, valueReference=str(vr))
    return tostring(root, "utf-8")


def fmi_headers() -> Path:
    """The folder of the standard FMI 2.0 headers shipped with fmpy."""
    import fmpy

    return Path(fmpy.__file__).parent / "c-code"


def _guid(name: str, xml_without_guid: bytes, files: list[Path]) -> str:
    h = hashlib.sha256()
    defines = " ".join(f"{k}={v}" for k, v in sorted(layer_defines().items()))
    for part in (b"native", name.encode(), " ".join(FLAGS).encode(), defines.encode(), xml_without_guid):
        h.update(len(part).to_bytes(8, "little") + part)
    for path in sorted(files, key=lambda p: p.name):
        h.update(path.name.encode() + b"\0" + hashlib.sha256(path.read_bytes()).digest())
    return "{" + str(uuid.uuid5(GUID_NAMESPACE, h.hexdigest())) + "}"


def check_scenario(scenario: Scenario) -> None:
    """``ScenarioError`` for a scenario the native FMUs cannot carry: a table reference, an MPC solver other than
    the generated one."""
    kind = scenario.reference_spec.get("kind")
    if kind not in REFERENCE_KINDS:
        raise ScenarioError(f"reference.kind {kind!r} is not available in the native FMUs (they compute "
                            f"{', '.join(REFERENCE_KINDS)}): build the python kind for it")
    if scenario.mpc_solver != NATIVE_MPC_SOLVER:
        raise ScenarioError(f"mpc.solver {scenario.mpc_solver!r} is not available in the native FMUs (their MPC is "
                            f"the generated {NATIVE_MPC_SOLVER!r}): use --mpc-solver {NATIVE_MPC_SOLVER} or build the "
                            f"python kind")


def _controller_sources(designs: dict, folder: Path) -> list[Path]:
    """The generated design header and MPC in ``folder`` and the controller's C sources besides its own file."""
    write_design_header(designs, folder)
    return [NATIVE_DIR / "law.c", *mpc_codegen.write_mpc_sources(designs, folder)]


def build_model(name: str, starts: dict, designs: dict, work: Path, out_dir: Path,
                resources: dict[str, bytes]) -> Path:
    """Compile and package the native FMU ``name`` into ``out_dir``; generated files go into ``work``."""
    model = INTERFACE[name]
    folder = work / name
    folder.mkdir()
    (folder / "model_variables.h").write_text(variables_header(name, model.variables, starts))
    write_interface_header(folder)
    sources = [NATIVE_DIR / "fmi2_layer.c", NATIVE_DIR / "fmi2_state.c", GUARD_SOURCE, NATIVE_DIR / MODELS[name]]
    quick = []  # the casadi-generated MPC, compiled at -O1 (see compiler.compile_shared)
    include_dirs, link = (folder, NATIVE_DIR, GUARD_DIR, fmi_headers()), ()
    if name == CONTROLLER_MODEL.name:
        mpc_sources = _controller_sources(designs, folder)
        sources += mpc_sources
        quick = mpc_sources[1:2]
        daqp_include, daqp_library = mpc_codegen.daqp_paths()
        include_dirs, link = (*include_dirs, daqp_include), (daqp_library,)
    render = dict(starts=starts, description=model.description, generation_tool=GENERATION_TOOL)
    skeleton = description_source(name, model.variables)
    xml0 = model_description.render(skeleton, model.variables, guid="", **render)
    headers = sorted(NATIVE_DIR.glob("*.h")) + [GUARD_HEADER] + sorted(folder.glob("*.h"))
    guid = _guid(name, xml0, sources + headers)
    library = compile_shared(sources, folder / f"{name}.so", include_dirs=include_dirs,
                             defines={"FMI2L_GUID": f'"{guid}"', **layer_defines()}, quick=quick, link=link)
    files = {"modelDescription.xml": model_description.render(skeleton, model.variables, guid=guid, **render),
             f"binaries/linux64/{name}.so": library.read_bytes(),
             **{f"resources/{k}": v for k, v in resources.items()}}
    target = out_dir / f"{name}.fmu"
    write_fmu_archive(target, files)
    return target


def write_models(scenario: Scenario, variant: str, designs: dict, folder: Path, stop: Stop) -> None:
    """Compile and package the three native FMUs into ``folder`` (``Packaging``); generated files go into a
    temporary build folder, removed afterwards."""
    starts = start_values(scenario, variant)
    resources = {"scenario.json": json.dumps(scenario.to_dict(), indent=1, sort_keys=True).encode()}
    with tempfile.TemporaryDirectory(prefix="unicycle_native_") as work:
        for name in MODELS:
            stop.check("while building the FMUs")
            build_model(name, starts[name], designs, Path(work), folder, resources)


#: the native kind: refuses a scenario it cannot carry (a table reference, an MPC solver other than rti) up front;
#: ``build_native`` may also raise ``ScenarioError`` for a value beyond the C table (a seed beyond 32 bits) and
#: ``fmu_src.native.compiler.CompileError`` if the C compiler fails or warns
NATIVE = Packaging(KIND, write_models, check_scenario)
build_native = NATIVE.build
is_current = NATIVE.is_current
ensure_built = NATIVE.ensure_built

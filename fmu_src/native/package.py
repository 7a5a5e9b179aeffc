"""The native kind of the product's three FMUs: the same models in C99, compiled at build time, no Python at run time.

``build_native(scenario, variant, out_dir)`` writes ``UnicycleReference.fmu``, ``UnicycleController.fmu`` and
``UnicyclePlant.fmu``: each holds ``binaries/linux64/<model>.so`` (the FMI 2.0 layer ``fmi2_layer.c`` with its state
blob ``fmi2_state.c``, the checks shared with the pythonfmu kind ``fmu_src/fmi/fmi2_guard.c``, and the model's C file,
linked against libc and libm only), ``modelDescription.xml`` rendered by ``fmu_src.fmi.model_description``
from the same variable tables as the pythonfmu kind (``fmu_src/fmi/{reference,controller,plant}.py``: names, value
references, causalities, variabilities, units, descriptions; start values from the scenario) and
``resources/scenario.json``.  Each model is compiled with its generated ``model_variables.h`` (the table as C, with
the scenario's start values; see fmi2_layer.h); the controller also with ``design_constants.h``
(``fmu_src.native.design_header``, every number of the three designs) and the casadi-generated MPC
(``fmu_src.native.mpc_codegen``).  Generated files go into a temporary build folder, removed afterwards.

The GUID is derived from the content (the description without its GUID, every source and generated file): the same
sources and scenario give the same GUID, and the binary checks it at ``fmi2Instantiate``.  The folder is written
through ``fmu_src.outputs.Staged`` and stamped as the pythonfmu kind is (``fmu_src.fmi.package``), the stamp naming
the kind, so that ``is_current`` never takes FMUs of one kind for the other.
"""

from __future__ import annotations

import hashlib
import json
import tempfile
import uuid
from pathlib import Path
from xml.etree.ElementTree import Element, SubElement, tostring

from fmu_src.fmi import model_description
from fmu_src.fmi.build import write_fmu_archive
from fmu_src.fmi.guard import GUARD_DIR, GUARD_HEADER, GUARD_SOURCE
from fmu_src.fmi.package import STAMP, _source_digest, check_variant, design_variants, fmu_digests, start_values
from fmu_src.fmi.slave import BaseSlave, Var
from fmu_src.outputs import Staged, Stop
from fmu_src.scenario import Scenario, ScenarioError
from fmu_src.validation import D_MAX_BOUNDS, FMI_INTEGER, MAX_SUBSTEPS

from . import mpc_codegen
from .compiler import FLAGS, compile_shared

NATIVE_DIR = Path(__file__).resolve().parent
KIND = "native"
#: FMU name -> the model's C file in this folder
MODELS = {"UnicycleReference": "reference.c", "UnicycleController": "controller.c", "UnicyclePlant": "plant.c"}
GUID_NAMESPACE = uuid.UUID("0c6f6a52-2d1e-5e39-8f0b-7a4e1d3c9b25")
GENERATION_TOOL = "fmu_src.native (C99 + FMI 2.0 co-simulation layer)"
#: reference kinds the native reference computes (fmu_src/native/reference.c)
REFERENCE_KINDS = ("figure_eight", "circle")
#: the MPC solver the native controller runs (fmu_src/native/mpc_codegen.py)
NATIVE_MPC_SOLVER = "rti"
_C_ENUMS = {
    "type": {"Real": "FMI2L_REAL", "Integer": "FMI2L_INTEGER", "Boolean": "FMI2L_BOOLEAN", "String": "FMI2L_STRING"},
    "causality": {"parameter": "FMI2L_PARAMETER", "calculatedParameter": "FMI2L_CALCULATED_PARAMETER",
                  "input": "FMI2L_INPUT", "output": "FMI2L_OUTPUT", "local": "FMI2L_LOCAL"},
    "variability": {"constant": "FMI2L_CONSTANT", "fixed": "FMI2L_FIXED", "tunable": "FMI2L_TUNABLE",
                    "discrete": "FMI2L_DISCRETE", "continuous": "FMI2L_CONTINUOUS"},
}


def model_classes() -> dict:
    """FMU name -> the pythonfmu model class whose variable table the native FMU shares."""
    from fmu_src.fmi.controller import UnicycleController
    from fmu_src.fmi.plant import UnicyclePlant
    from fmu_src.fmi.reference import UnicycleReference

    return {"UnicycleReference": UnicycleReference, "UnicycleController": UnicycleController,
            "UnicyclePlant": UnicyclePlant}


def _model_constants(name: str) -> dict[str, str]:
    """The numbers of a model's Python definition that its C file needs, as exact C literals."""
    if name == "UnicyclePlant":
        return {"UNICYCLE_PLANT_MAX_SUBSTEPS": str(int(MAX_SUBSTEPS)),
                "UNICYCLE_PLANT_D_MAX_LOWER": float(D_MAX_BOUNDS[0]).hex(),
                "UNICYCLE_PLANT_D_MAX_UPPER": float(D_MAX_BOUNDS[1]).hex()}
    if name == "UnicycleReference":
        from fmu_src import reference
        from fmu_src.fmi.reference import UnicycleReference

        return {"UNICYCLE_REFERENCE_MAX_TIME": float(UnicycleReference.MAX_TIME).hex(),
                "UNICYCLE_REFERENCE_UNWRAP_STEP": float(reference._Reference.unwrap_step).hex(),
                "UNICYCLE_REFERENCE_VECTOR_FROM": str(int(reference._VECTOR_FROM)),
                "UNICYCLE_REFERENCE_CHUNK": str(int(reference._CHUNK))}
    return {}


def c_string(text: str) -> str:
    """``text`` as a C string literal (UTF-8; quotes, backslashes and every byte outside printable ASCII escaped
    as three-digit octal, so that no following character can extend an escape)."""
    out = []
    for b in text.encode("utf-8"):
        ch = chr(b)
        if ch in '"\\' or not 0x20 <= b < 0x7F or ch == "?":
            out.append(f"\\{b:03o}")
        else:
            out.append(ch)
    return '"' + "".join(out) + '"'


def _c_real(value) -> str:
    return float(value).hex()


def _start(var: Var, starts: dict, model: str):
    """The start value of ``var`` (the scenario's if given), checked to fit the C table."""
    value = starts.get(var.name, var.start)
    if value is None:
        return None
    if var.type == "Integer" and not FMI_INTEGER[0] <= int(value) <= FMI_INTEGER[1]:
        raise ScenarioError(f"{model}: the value {int(value)} of '{var.name}' does not fit the FMU's 32-bit Integer "
                            f"parameter (native kind)")
    if var.type == "String" and len(str(value).encode("utf-8")) >= 128:
        raise ScenarioError(f"{model}: the value of '{var.name}' is longer than the native FMU's 127 bytes")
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
        real = _c_real(start) if var.type == "Real" and start is not None else "0.0"
        integer = str(int(start)) if var.type in ("Integer", "Boolean") and start is not None else "0"
        string = c_string(str(start)) if var.type == "String" and start is not None else '""'
        lo, hi = var.min, var.max
        rows.append(f"    {{{c_string(var.name)}, {_C_ENUMS['type'][var.type]}, "
                    f"{_C_ENUMS['causality'][var.causality]}, {_C_ENUMS['variability'][var.variability]}, {real}, "
                    f"{integer}, {string}, {int(lo is not None)}, {int(hi is not None)}, "
                    f"{_c_real(lo if lo is not None else 0.0)}, {_c_real(hi if hi is not None else 0.0)}}},")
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
    for part in (b"native", name.encode(), " ".join(FLAGS).encode(), xml_without_guid):
        h.update(len(part).to_bytes(8, "little") + part)
    for path in sorted(files, key=lambda p: p.name):
        h.update(path.name.encode() + b"\0" + hashlib.sha256(path.read_bytes()).digest())
    return "{" + str(uuid.uuid5(GUID_NAMESPACE, h.hexdigest())) + "}"


def _check_scenario(scenario: Scenario) -> None:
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
    from .design_header import write_design_header

    write_design_header(designs, folder)
    return [NATIVE_DIR / "law.c", *mpc_codegen.write_mpc_sources(designs, folder)]


def build_model(name: str, starts: dict, designs: dict, work: Path, out_dir: Path,
                resources: dict[str, bytes]) -> Path:
    """Compile and package the native FMU ``name`` into ``out_dir``; generated files go into ``work``."""
    cls = model_classes()[name]
    folder = work / name
    folder.mkdir()
    (folder / "model_variables.h").write_text(variables_header(name, cls.VARIABLES, starts))
    sources = [NATIVE_DIR / "fmi2_layer.c", NATIVE_DIR / "fmi2_state.c", GUARD_SOURCE, NATIVE_DIR / MODELS[name]]
    quick = []  # the casadi-generated MPC, compiled at -O1 (see compiler.compile_shared)
    include_dirs, link = (folder, NATIVE_DIR, GUARD_DIR, fmi_headers()), ()
    if name == "UnicycleController":
        mpc_sources = _controller_sources(designs, folder)
        sources += mpc_sources
        quick = mpc_sources[1:2]
        daqp_include, daqp_library = mpc_codegen.daqp_paths()
        include_dirs, link = (*include_dirs, daqp_include), (daqp_library,)
    render = dict(starts=starts, description=cls.description, generation_tool=GENERATION_TOOL)
    skeleton = description_source(name, cls.VARIABLES)
    xml0 = model_description.render(skeleton, cls.VARIABLES, guid="", **render)
    headers = sorted(NATIVE_DIR.glob("*.h")) + [GUARD_HEADER] + sorted(folder.glob("*.h"))
    guid = _guid(name, xml0, sources + headers)
    library = compile_shared(sources, folder / f"{name}.so", include_dirs=include_dirs,
                             defines={"FMI2L_GUID": f'"{guid}"'}, quick=quick, link=link)
    files = {"modelDescription.xml": model_description.render(skeleton, cls.VARIABLES, guid=guid, **render),
             f"binaries/linux64/{name}.so": library.read_bytes(),
             **{f"resources/{k}": v for k, v in resources.items()}}
    target = out_dir / f"{name}.fmu"
    write_fmu_archive(target, files)
    return target


def _stamp(scenario: Scenario, variant: str, allow_unverified: bool, fmus: dict[str, str]) -> dict:
    return {"kind": KIND, "sources": _source_digest(), "scenario": scenario.to_dict(), "variant": variant,
            "allow_unverified": allow_unverified, "fmus": fmus}


def build_native(scenario: Scenario, variant: str, out_dir: str | Path, allow_unverified: bool = False,
                 stop: Stop | None = None) -> list[Path]:
    """Build the three native FMUs into the folder ``out_dir``, replacing it as a whole; return their paths
    (reference, controller, plant).

    Raises ``fmu_src.outputs.OutputError`` before any design if ``out_dir`` may not be written, ``ScenarioError``
    for a scenario the native FMUs cannot carry (a table reference, a seed beyond 32 bits), ``VerificationError``
    before any FMU is built if a variant's check fails and not ``allow_unverified`` (the controller carries all
    three designs), ``fmu_src.native.compiler.CompileError`` if the C compiler fails or warns, and
    ``fmu_src.outputs.Interrupted`` between two designs or two FMUs once ``stop`` is requested (``out_dir`` is then
    left as it was).
    """
    stop = stop or Stop()
    check_variant(variant)
    _check_scenario(scenario)
    starts = start_values(scenario, variant)
    with Staged(out_dir, "FMU folder") as tmp:
        designs = design_variants(scenario, variant, allow_unverified, stop)
        resources = {"scenario.json": json.dumps(scenario.to_dict(), indent=1, sort_keys=True).encode()}
        names = []
        with tempfile.TemporaryDirectory(prefix="unicycle_native_") as work:
            for name in MODELS:
                stop.check("while building the FMUs")
                names.append(build_model(name, starts[name], designs, Path(work), tmp, resources).name)
        stop.check("while building the FMUs")
        stamp = _stamp(scenario, variant, allow_unverified, fmu_digests(tmp))
        (tmp / STAMP).write_text(json.dumps(stamp, indent=1, sort_keys=True) + "\n")
    return [Path(out_dir) / n for n in names]


def fmu_paths(out_dir: str | Path) -> dict[str, Path]:
    """{name: path} of the three FMUs in ``out_dir``."""
    return {name: Path(out_dir) / f"{name}.fmu" for name in MODELS}


def is_current(scenario: Scenario, variant: str, out_dir: str | Path, allow_unverified: bool = False) -> bool:
    """True when ``out_dir`` holds the native FMUs built from the current sources for this scenario and variant,
    with the same ``allow_unverified``, and they are the files that build wrote (their SHA-256 in the stamp)."""
    out = Path(out_dir)
    try:
        recorded = json.loads((out / STAMP).read_text())
        digests = fmu_digests(out)
    except (OSError, ValueError):
        return False
    return (len(digests) == len(MODELS)
            and recorded == json.loads(json.dumps(_stamp(scenario, variant, allow_unverified, digests))))


def ensure_built(scenario: Scenario, variant: str, out_dir: str | Path, allow_unverified: bool = False,
                 stop: Stop | None = None) -> dict[str, Path]:
    """Build the native FMUs (``build_native``) unless they are current; return {name: path}."""
    if not is_current(scenario, variant, out_dir, allow_unverified):
        build_native(scenario, variant, out_dir, allow_unverified=allow_unverified, stop=stop)
    return fmu_paths(out_dir)

"""``OspSystemStructure.xml``: the closed loop for the Open Simulation Platform (libcosim, cosim-cli).

One ``Simulator`` per element, its ``source`` the FMU beside the file, its ``InitialValues`` the scenario's
parameter values; the connections of ``fmu_src.interface.CONNECTIONS`` as ``VariableConnection``s (source
first); base step 1 ms (the scenario's step), the fixed-step algorithm (all FMUs step in parallel and exchange
values after each step: the orchestrator's Jacobi master), start 0 and end at the scenario's stop time.

The schema: libcosim validates an OSP file against the ``OspSystemStructure`` XSD compiled into its library; no
separate ``.xsd`` file is installed (neither by libcosimpy nor any other package here), so ``osp_schema`` reads
that schema text out of the installed ``libcosimc.so`` (the one ``<xs:schema>`` whose target namespace is the
OSP system structure's) and ``validate_osp`` validates against it with xmlschema, then checks the wiring against
the FMUs' own model descriptions.  Without libcosimpy the schema cannot be had and the build says so
(``SystemFileError``).
"""

from __future__ import annotations

import functools
from pathlib import Path

from lxml import etree

from fmu_src.interface import CONNECTIONS, ELEMENTS
from .variables import SystemFileError, descriptions, parameters, variables, xml_value

FILE = "OspSystemStructure.xml"
NAMESPACE = "http://opensimulationplatform.com/MSMI/OSPSystemStructure"


def _e(parent, tag: str, text: str | None = None, **attrib):
    el = etree.SubElement(parent, f"{{{NAMESPACE}}}{tag}", {k: str(v) for k, v in attrib.items()})
    el.text = text
    return el


def osp_document(fmu_dir: str | Path, scenario) -> bytes:
    """The ``OspSystemStructure.xml`` of the FMUs in ``fmu_dir`` for ``scenario`` (see the module docstring)."""
    mds = descriptions(fmu_dir)
    root = etree.Element(f"{{{NAMESPACE}}}OspSystemStructure", {"version": "0.1"}, nsmap={None: NAMESPACE})
    _e(root, "StartTime", "0.0")
    _e(root, "EndTime", repr(float(scenario.stop_time)))
    _e(root, "BaseStepSize", repr(float(scenario.step_size)))
    _e(root, "Algorithm", "fixedStep")
    simulators = _e(root, "Simulators")
    for element, model in ELEMENTS.items():
        sim = _e(simulators, "Simulator", name=element, source=f"{model}.fmu", stepSize=repr(float(scenario.step_size)))
        initial = _e(sim, "InitialValues")
        for v in parameters(mds[element]):
            _e(_e(initial, "InitialValue", variable=v.name), v.type, value=xml_value(v))
    connections = _e(root, "Connections")
    for c in CONNECTIONS:
        conn = _e(connections, "VariableConnection")
        _e(conn, "Variable", simulator=c.source, name=c.source_var)
        _e(conn, "Variable", simulator=c.target, name=c.target_var)
    return etree.tostring(root, xml_declaration=True, encoding="UTF-8", pretty_print=True)


def write_osp(fmu_dir: str | Path, scenario) -> Path:
    """Write ``OspSystemStructure.xml`` beside the FMUs in ``fmu_dir`` and validate it (``validate_osp``)."""
    path = Path(fmu_dir) / FILE
    path.write_bytes(osp_document(fmu_dir, scenario))
    validate_osp(path)
    return path


@functools.cache
def osp_schema():
    """The OSP system structure XSD that the installed libcosim validates with (module docstring), as an
    ``xmlschema.XMLSchema``."""
    import importlib.util

    import xmlschema

    spec = importlib.util.find_spec("libcosimpy")
    library = Path(spec.origin).parent / "libcosimc" / "libcosimc.so" if spec and spec.origin else None
    if library is None or not library.is_file():
        raise SystemFileError("the OSP system structure XSD is not available: it comes compiled into libcosimpy's "
                              "libcosimc.so, and libcosimpy is not installed")
    data = library.read_bytes()
    at = data.find(f'targetNamespace="{NAMESPACE}"'.encode())
    start = data.rfind(b"<xs:schema", 0, at) if at >= 0 else -1
    end = data.find(b"</xs:schema>", at)
    if start < 0 or end < 0:
        raise SystemFileError(f"no OSP system structure XSD found in {library}")
    return xmlschema.XMLSchema(data[start:end + len(b"</xs:schema>")].decode())


def validate_osp(path: str | Path) -> None:
    """Validate ``path`` against the OSP XSD (``osp_schema``) and check its wiring: each simulator's FMU exists
    beside it, every initial value names a parameter of that FMU with its type, and every connection joins an
    output to an input of one type; ``SystemFileError`` otherwise."""
    from fmpy import read_model_description

    path = Path(path)
    root = etree.parse(str(path)).getroot()
    problems = [f"line {e.sourceline}: {e.reason}" for e in osp_schema().iter_errors(root)]
    if problems:
        raise SystemFileError(f"{path.name} is not valid against the OSP XSD: {'; '.join(problems)}")
    ns = {"o": NAMESPACE}
    found = {}
    for sim in root.findall("o:Simulators/o:Simulator", ns):
        fmu = path.parent / sim.get("source")
        if not fmu.is_file():
            raise SystemFileError(f"{path.name}: simulator {sim.get('name')} refers to {fmu.name}, not beside it")
        found[sim.get("name")] = found_vars = variables(read_model_description(str(fmu), validate=False))
        for iv in sim.findall("o:InitialValues/o:InitialValue", ns):
            var, typed = found_vars.get(iv.get("variable")), iv[0].tag.split("}")[1]
            if var is None or var.causality != "parameter" or var.type != typed:
                raise SystemFileError(f"{path.name}: initial value {sim.get('name')}.{iv.get('variable')} "
                                      f"({typed}) is not a parameter of that type of {fmu.name}")
    for conn in root.findall("o:Connections/o:VariableConnection", ns):
        (a, b) = [found.get(v.get("simulator"), {}).get(v.get("name")) for v in conn.findall("o:Variable", ns)]
        what = " -> ".join(f"{v.get('simulator')}.{v.get('name')}" for v in conn.findall("o:Variable", ns))
        if a is None or b is None:
            raise SystemFileError(f"{path.name}: connection {what} names a variable the FMU does not have")
        if (a.causality, b.causality) != ("output", "input") or a.type != b.type:
            raise SystemFileError(f"{path.name}: connection {what} must join an output to an input of one type")

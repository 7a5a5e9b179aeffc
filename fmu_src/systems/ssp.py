"""``UnicycleLoop.ssp``: the closed loop as an SSP 1.0 package (System Structure and Parameterization).

Layout: ``SystemStructure.ssd`` at the root, the three FMUs under ``resources/``.  The SSD holds one system,
``UnicycleLoop``, whose three components (``reference``, ``controller``, ``plant``) list their inputs, outputs and
parameters as connectors; the connections of ``fmu_src.interface.CONNECTIONS``; per component an inline
parameter set (SSV) with the scenario's parameter values; and the default experiment (start and stop time of the
scenario; its step in the ``com.opensimulationplatform`` annotation libcosim reads, ``osp:Algorithm`` /
``osp:FixedStepAlgorithm baseStepSize``, as SSP 1.0 has no step attribute).  SSP fixes no master algorithm:
libcosim runs it as parallel fixed-step (the orchestrator's Jacobi master).

``write_ssp`` validates the SSD against the SSP 1.0 XSDs with fmpy (``read_ssd(..., validate=True)``) and checks
that every connection joins an output to an input of the same type; any failure raises ``SystemFileError``.
"""

from __future__ import annotations

import zipfile
from pathlib import Path

from lxml import etree

from fmu_src.interface import CONNECTIONS, ELEMENTS
from .variables import SystemFileError, descriptions, parameters, variables, xml_value

NAME = "UnicycleLoop"
FILE = f"{NAME}.ssp"
SSD = "http://ssp-standard.org/SSP1/SystemStructureDescription"
SSC = "http://ssp-standard.org/SSP1/SystemStructureCommon"
SSV = "http://ssp-standard.org/SSP1/SystemStructureParameterValues"
OSP_ANNOTATIONS = "http://opensimulationplatform.com/SSP/OSPAnnotations"
#: the annotation type of the default experiment's step
STEP_ANNOTATION = "com.opensimulationplatform"
_KIND = {"input": "input", "output": "output", "parameter": "parameter"}


def _e(parent, ns: str, tag: str, **attrib):
    return etree.SubElement(parent, f"{{{ns}}}{tag}", {k: str(v) for k, v in attrib.items()})


def ssd_document(fmu_dir: str | Path, scenario) -> bytes:
    """The ``SystemStructure.ssd`` of the FMUs in ``fmu_dir`` for ``scenario`` (see the module docstring)."""
    mds = descriptions(fmu_dir)
    root = etree.Element(f"{{{SSD}}}SystemStructureDescription", {"version": "1.0", "name": NAME},
                         nsmap={"ssd": SSD, "ssc": SSC, "ssv": SSV, "osp": OSP_ANNOTATIONS})
    system = _e(root, SSD, "System", name=NAME, description="Closed loop of the paper's Fig. 1: reference and plant "
                "pose into the controller, its command (v, omega) into the plant")
    elements = _e(system, SSD, "Elements")
    for element, model in ELEMENTS.items():
        md = mds[element]
        comp = _e(elements, SSD, "Component", name=element, source=f"resources/{model}.fmu",
                  type="application/x-fmu-sharedlibrary")
        connectors = _e(comp, SSD, "Connectors")
        for v in md.modelVariables:
            if v.causality in _KIND:
                _e(_e(connectors, SSD, "Connector", name=v.name, kind=_KIND[v.causality]), SSC, v.type)
        bindings = _e(comp, SSD, "ParameterBindings")
        binding = _e(bindings, SSD, "ParameterBinding", type="application/x-ssp-parameter-set")
        pset = _e(_e(binding, SSD, "ParameterValues"), SSV, "ParameterSet", version="1.0",
                  name=f"{scenario.name}-{element}")
        params = _e(pset, SSV, "Parameters")
        for v in parameters(md):
            _e(_e(params, SSV, "Parameter", name=v.name), SSV, v.type, value=xml_value(v))
    connections = _e(system, SSD, "Connections")
    for c in CONNECTIONS:
        _e(connections, SSD, "Connection", startElement=c.source, startConnector=c.source_var,
           endElement=c.target, endConnector=c.target_var)
    experiment = _e(root, SSD, "DefaultExperiment", startTime=0.0, stopTime=repr(float(scenario.stop_time)))
    annotation = _e(_e(experiment, SSD, "Annotations"), SSC, "Annotation", type=STEP_ANNOTATION)
    # the osp prefix is declared on the root: libcosim takes any attribute of osp:Algorithm, a namespace
    # declaration too, for an algorithm it does not know
    algorithm = etree.SubElement(annotation, f"{{{OSP_ANNOTATIONS}}}Algorithm")
    etree.SubElement(algorithm, f"{{{OSP_ANNOTATIONS}}}FixedStepAlgorithm",
                     baseStepSize=repr(float(scenario.step_size)))
    return etree.tostring(root, xml_declaration=True, encoding="UTF-8", pretty_print=True)


def write_ssp(fmu_dir: str | Path, scenario) -> Path:
    """Write ``UnicycleLoop.ssp`` beside the FMUs in ``fmu_dir`` and validate it (``validate_ssp``)."""
    fmu_dir = Path(fmu_dir)
    path = fmu_dir / FILE
    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as zf:
        zf.writestr("SystemStructure.ssd", ssd_document(fmu_dir, scenario))
        for model in ELEMENTS.values():
            zf.write(fmu_dir / f"{model}.fmu", f"resources/{model}.fmu")
    validate_ssp(path)
    return path


def validate_ssp(path: str | Path) -> None:
    """Validate the SSD of the package ``path`` against the SSP 1.0 XSDs (fmpy) and check its wiring: every
    component's FMU is in the package and every connection joins an output to an input of the same type, both
    present in the FMUs' own model descriptions; ``SystemFileError`` otherwise."""
    from fmpy import read_model_description
    from fmpy.ssp.ssd import read_ssd

    path = Path(path)
    try:
        ssd = read_ssd(str(path), validate=True)
    except Exception as exc:
        raise SystemFileError(f"{path.name}: SystemStructure.ssd is not valid SSP 1.0: {exc}") from None
    found = {}
    with zipfile.ZipFile(path) as zf:
        names = set(zf.namelist())
        for comp in ssd.system.elements:
            if comp.source not in names:
                raise SystemFileError(f"{path.name}: component {comp.name} refers to {comp.source}, not in the "
                                      "package")
            with zf.open(comp.source) as fh:
                found[comp.name] = variables(read_model_description(fh, validate=False))
    for c in ssd.system.connections:
        start = found.get(c.startElement, {}).get(c.startConnector)
        end = found.get(c.endElement, {}).get(c.endConnector)
        what = f"{c.startElement}.{c.startConnector} -> {c.endElement}.{c.endConnector}"
        if start is None or end is None:
            raise SystemFileError(f"{path.name}: connection {what} names a variable the FMU does not have")
        if (start.causality, end.causality) != ("output", "input") or start.type != end.type:
            raise SystemFileError(f"{path.name}: connection {what} goes from a {start.type} {start.causality} to a "
                                  f"{end.type} {end.causality}; it must join an output to an input of one type")

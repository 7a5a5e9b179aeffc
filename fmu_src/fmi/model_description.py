"""Write a standard-conforming FMI 2.0 ``modelDescription.xml``.

pythonfmu 0.7.0 writes no ``ModelStructure/InitialUnknowns``, no units, a
random GUID and a time stamp.  :func:`render` produces the description from
the model's variable table (:class:`fmu_src.fmi.slave.Var`) instead, keeping
pythonfmu's value references, with

* ``UnitDefinitions`` (SI base-unit exponents) and ``TypeDefinitions`` for
  the units that are used, and ``unit``/``declaredType`` on each variable;
* a description on every variable, start values exactly where FMI 2.0
  requires or allows them, ``min``/``max`` where given;
* ``ModelStructure`` with ``Outputs`` (dependencies = direct feedthrough
  inputs) and ``InitialUnknowns`` (outputs with initial approx/calculated and
  calculated parameters, ascending index, with dependencies);
* ``canGetAndSetFMUstate``/``canSerializeFMUstate`` set to true;
* a caller-supplied GUID and no generation time stamp (reproducible).

:func:`validate_xsd` checks a description against the FMI 2.0 XSD shipped
with FMPy.
"""
from __future__ import annotations

from pathlib import Path
from typing import Dict, Mapping, Optional, Sequence, Tuple
from xml.dom.minidom import parseString
from xml.etree.ElementTree import Element, SubElement, fromstring, tostring

from fmu_src.interface import Var

__all__ = ["UNITS", "render", "validate_xsd", "xsd_path"]

#: unit symbol -> (SI base-unit exponents, SimpleType name, quantity)
UNITS: Dict[str, Tuple[Dict[str, int], str, str]] = {
    "m": ({"m": 1}, "Position", "Length"),
    "rad": ({"rad": 1}, "Angle", "Angle"),
    "m/s": ({"m": 1, "s": -1}, "Velocity", "Velocity"),
    "rad/s": ({"rad": 1, "s": -1}, "AngularVelocity", "AngularVelocity"),
    "s": ({"s": 1}, "Time", "Time"),
    "1/s": ({"s": -1}, "Rate", "Frequency"),
    "m/s2": ({"m": 1, "s": -2}, "Acceleration", "Acceleration"),
    "rad/s2": ({"rad": 1, "s": -2}, "AngularAcceleration", "AngularAcceleration"),
}

def _fmt(value, kind: str) -> str:
    if kind == "Real":
        return repr(float(value))
    if kind == "Boolean":
        return "true" if value else "false"
    if kind == "Integer":
        return str(int(value))
    return str(value)


def render(
    pythonfmu_xml: bytes,
    table: Sequence[Var],
    *,
    guid: str,
    starts: Optional[Mapping[str, object]] = None,
    description: Optional[str] = None,
    generation_tool: str = "PythonFMU 0.7.0 + fmu_src.fmi",
    cosim_options: Optional[Mapping[str, bool]] = None,
) -> bytes:
    """Return the final modelDescription.xml.

    Parameters
    ----------
    pythonfmu_xml : bytes
        Description written by pythonfmu (source of value references,
        CoSimulation attributes, log categories, default experiment).
    table : sequence of Var
        The model's variable table.
    guid : str
        GUID to write.
    starts : mapping, optional
        Start values overriding the table (name -> value).
    description : str, optional
        Model description attribute.
    generation_tool : str
        ``generationTool`` attribute.
    cosim_options : mapping, optional
        CoSimulation capability flags to set (e.g. ``canGetAndSetFMUstate``).

    Returns
    -------
    bytes
        UTF-8 encoded, pretty-printed XML.
    """
    starts = dict(starts or {})
    src = fromstring(pythonfmu_xml)
    vrs = {sv.get("name"): int(sv.get("valueReference")) for sv in src.iter("ScalarVariable")}
    names = [v.name for v in table]
    if sorted(vrs) != sorted(names):
        raise ValueError(f"pythonfmu variables {sorted(vrs)} differ from the table {sorted(names)}")
    unknown = set(starts) - set(names)
    if unknown:
        raise ValueError(f"start values given for unknown variables: {sorted(unknown)}")

    attrib = {k: v for k, v in src.attrib.items() if k != "generationDateAndTime"}
    attrib.update(guid=guid, generationTool=generation_tool)
    if description:
        attrib["description"] = description
    root = Element("fmiModelDescription", attrib)

    cosim = src.find("CoSimulation")
    cs = SubElement(root, "CoSimulation", dict(cosim.attrib))
    for key, value in (cosim_options or {}).items():
        cs.set(key, "true" if value else "false")

    used = sorted({v.unit for v in table if v.unit})
    for unit in used:
        if unit not in UNITS:
            raise ValueError(f"unit {unit!r} is not defined in fmu_src.fmi.model_description.UNITS")
    if used:
        units = SubElement(root, "UnitDefinitions")
        for unit in used:
            exps = UNITS[unit][0]
            SubElement(SubElement(units, "Unit", name=unit), "BaseUnit",
                       {k: str(e) for k, e in exps.items()})
        types = SubElement(root, "TypeDefinitions")
        for unit in used:
            _, tname, quantity = UNITS[unit]
            SubElement(SubElement(types, "SimpleType", name=tname), "Real", quantity=quantity, unit=unit)

    for tag in ("LogCategories", "DefaultExperiment"):
        node = src.find(tag)
        if node is not None:
            for el in node.iter():  # drop pythonfmu's pretty-printing whitespace
                el.text = el.tail = None
            root.append(node)

    mv = SubElement(root, "ModelVariables")
    ordered = sorted(table, key=lambda v: vrs[v.name])
    index = {v.name: i + 1 for i, v in enumerate(ordered)}
    for var in ordered:
        a = {"name": var.name, "valueReference": str(vrs[var.name]), "description": var.description,
             "causality": var.causality, "variability": var.variability}
        if var.initial is not None:
            a["initial"] = var.initial
        sv = SubElement(mv, "ScalarVariable", a)
        t = {}
        if var.unit:
            t["declaredType"] = UNITS[var.unit][1]
            t["unit"] = var.unit
        start = starts.get(var.name, var.start)
        if var.needs_start() or (var.effective_initial() != "calculated" and start is not None):
            if start is None:
                raise ValueError(f"variable {var.name!r} requires a start value")
            t["start"] = _fmt(start, var.type)
        if var.min is not None:
            t["min"] = repr(float(var.min))
        if var.max is not None:
            t["max"] = repr(float(var.max))
        SubElement(sv, var.type, t)

    ms = SubElement(root, "ModelStructure")
    outputs = [v for v in ordered if v.causality == "output"]
    if outputs:
        node = SubElement(ms, "Outputs")
        for v in outputs:
            deps = sorted(index[d] for d in v.depends)
            SubElement(node, "Unknown", index=str(index[v.name]), dependencies=" ".join(map(str, deps)))
    knowns = [v.name for v in ordered if v.causality in ("input", "parameter")]
    initial_unknowns = [v for v in ordered
                        if (v.causality == "output" and v.effective_initial() in ("approx", "calculated"))
                        or v.causality == "calculatedParameter"]
    if initial_unknowns:
        node = SubElement(ms, "InitialUnknowns")
        for v in initial_unknowns:
            deps = v.init_depends if v.init_depends is not None else knowns
            SubElement(node, "Unknown", index=str(index[v.name]),
                       dependencies=" ".join(str(i) for i in sorted(index[d] for d in deps)))

    text = parseString(tostring(root, "utf-8")).toprettyxml(indent="  ", encoding="UTF-8")
    return text


def xsd_path() -> Path:
    """Path of the FMI 2.0 ``fmi2ModelDescription.xsd`` shipped with FMPy."""
    import fmpy

    return Path(fmpy.__file__).parent / "schema" / "fmi2" / "fmi2ModelDescription.xsd"


def validate_xsd(xml: bytes) -> list:
    """Validate ``xml`` against the FMI 2.0 schema; return a list of problems."""
    import xmlschema

    schema = xmlschema.XMLSchema(str(xsd_path()))
    return [str(e) for e in schema.iter_errors(xml.decode("utf-8"))]

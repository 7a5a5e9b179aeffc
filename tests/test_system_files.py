"""The system files ``build_all`` writes beside the FMUs (``fmu_src.systems``): their content, their schema
validation (which must be able to fail), and the build's refusal of an invalid one."""
from __future__ import annotations

import re
import shutil
import zipfile

import pytest
from lxml import etree

from fmu_src.fmi.package import STAMP, build_all, ensure_built, is_current, start_values
from fmu_src.systems import container, osp, ssp
from fmu_src.interface import CONNECTIONS, ELEMENTS, OUTPUTS
from fmu_src.systems.variables import SystemFileError

NS = {"ssd": ssp.SSD, "ssc": ssp.SSC, "ssv": ssp.SSV, "o": osp.NAMESPACE, "osp": ssp.OSP_ANNOTATIONS}


@pytest.fixture(scope="module")
def ssd(product_fmu_dir):
    with zipfile.ZipFile(product_fmu_dir / ssp.FILE) as zf:
        return etree.fromstring(zf.read("SystemStructure.ssd"))


@pytest.fixture
def folder(product_fmu_dir, tmp_path):
    """A copy of the built folder, to change."""
    out = tmp_path / "fmus"
    shutil.copytree(product_fmu_dir, out)
    return out


def expected_parameters(scenario) -> dict:
    """{element: {name: value as text}} of the scenario (the build's start values)."""
    starts = start_values(scenario, "corrected")
    return {element: {k: (str(v).lower() if isinstance(v, bool) else str(v)) for k, v in starts[model].items()}
            for element, model in ELEMENTS.items()}


def test_the_build_writes_the_three_system_files_and_stamps_them(product_fmu_dir):
    import json

    for name in (ssp.FILE, osp.FILE, container.FILE):
        assert (product_fmu_dir / name).is_file(), name
    assert set(json.loads((product_fmu_dir / STAMP).read_text())["system_files"]) == {ssp.FILE, osp.FILE,
                                                                                      container.FILE}


# ----------------------------------------------------------------------------------------------- SSP
def test_ssp_layout_and_schema(product_fmu_dir):
    from fmpy.ssp.ssd import read_ssd

    with zipfile.ZipFile(product_fmu_dir / ssp.FILE) as zf:
        assert sorted(zf.namelist()) == ["SystemStructure.ssd", *sorted(f"resources/{m}.fmu"
                                                                        for m in ELEMENTS.values())]
        for model in ELEMENTS.values():
            assert zf.read(f"resources/{model}.fmu") == (product_fmu_dir / f"{model}.fmu").read_bytes()
    parsed = read_ssd(str(product_fmu_dir / ssp.FILE), validate=True)  # the SSP 1.0 XSDs fmpy ships
    assert [c.name for c in parsed.system.elements] == list(ELEMENTS)
    ssp.validate_ssp(product_fmu_dir / ssp.FILE)


def test_ssd_connections_parameters_and_experiment(ssd, scenario):
    got = {(c.get("startElement"), c.get("startConnector"), c.get("endElement"), c.get("endConnector"))
           for c in ssd.iterfind("ssd:System/ssd:Connections/ssd:Connection", NS)}
    assert got == {(c.source, c.source_var, c.target, c.target_var) for c in CONNECTIONS} and len(got) == 10
    expected = expected_parameters(scenario)
    for comp in ssd.iterfind("ssd:System/ssd:Elements/ssd:Component", NS):
        values = {p.get("name"): p[0].get("value") for p in comp.iterfind(
            "ssd:ParameterBindings/ssd:ParameterBinding/ssd:ParameterValues/ssv:ParameterSet/ssv:Parameters/"
            "ssv:Parameter", NS)}
        assert expected[comp.get("name")].items() <= values.items(), comp.get("name")
    assert expected["plant"]["x0"] == "1.5" and expected["reference"]["kind"] == "figure_eight"
    experiment = ssd.find("ssd:DefaultExperiment", NS)
    assert (float(experiment.get("startTime")), float(experiment.get("stopTime"))) == (0.0, scenario.stop_time)
    step = experiment.find("ssd:Annotations/ssc:Annotation/osp:Algorithm/osp:FixedStepAlgorithm", NS)
    assert float(step.get("baseStepSize")) == scenario.step_size == 1e-3


def _rewrite_ssd(path, change):
    data = {}
    with zipfile.ZipFile(path) as zf:
        for name in zf.namelist():
            data[name] = zf.read(name)
    data["SystemStructure.ssd"] = change(data["SystemStructure.ssd"])
    with zipfile.ZipFile(path, "w") as zf:
        for name, blob in data.items():
            zf.writestr(name, blob)


@pytest.mark.parametrize("change, words", [
    (lambda x: x.replace(b'<ssd:System name="UnicycleLoop"', b'<ssd:System nom="UnicycleLoop"', 1),
     "is not valid SSP 1.0"),
    (lambda x: x.replace(b'endConnector="v"/>', b'endConnector="speed"/>', 1), "names a variable the FMU does not"),
    (lambda x: x.replace(b'startElement="plant" startConnector="x"', b'startElement="plant" startConnector="v"', 1),
     "goes from a Real input to a Real input"),
    (lambda x: x.replace(b'source="resources/UnicyclePlant.fmu"', b'source="resources/Missing.fmu"', 1),
     "not in the package"),
])
def test_an_invalid_ssp_is_refused(folder, change, words):
    _rewrite_ssd(folder / ssp.FILE, change)
    with pytest.raises(SystemFileError, match=re.escape(words)):
        ssp.validate_ssp(folder / ssp.FILE)


# ----------------------------------------------------------------------------------------------- OSP
def test_osp_file_schema_connections_and_initial_values(product_fmu_dir, scenario):
    path = product_fmu_dir / osp.FILE
    root = etree.parse(str(path)).getroot()
    assert osp.osp_schema().is_valid(root)  # libcosim's own XSD (read out of libcosimc.so)
    osp.validate_osp(path)
    assert float(root.findtext("o:BaseStepSize", namespaces=NS)) == 1e-3
    assert root.findtext("o:Algorithm", namespaces=NS) == "fixedStep"
    pairs = {tuple((v.get("simulator"), v.get("name")) for v in c.iterfind("o:Variable", NS))
             for c in root.iterfind("o:Connections/o:VariableConnection", NS)}
    assert pairs == {((c.source, c.source_var), (c.target, c.target_var)) for c in CONNECTIONS}
    expected = expected_parameters(scenario)
    for sim in root.iterfind("o:Simulators/o:Simulator", NS):
        assert sim.get("source") == f"{ELEMENTS[sim.get('name')]}.fmu"
        values = {iv.get("variable"): iv[0].get("value") for iv in sim.iterfind("o:InitialValues/o:InitialValue", NS)}
        assert expected[sim.get("name")].items() <= values.items()


def test_the_osp_schema_is_libcosims_and_rejects_what_libcosim_rejects(folder):
    schema = osp.osp_schema()
    assert schema.target_namespace == osp.NAMESPACE and "OspSystemStructure" in schema.elements
    path = folder / osp.FILE
    text = path.read_text()
    path.write_text(text.replace("<BaseStepSize>0.001</BaseStepSize>", "<BaseStepSize>1 ms</BaseStepSize>"))
    with pytest.raises(SystemFileError, match="is not valid against the OSP XSD"):
        osp.validate_osp(path)
    path.write_text(text.replace('<Real value="1.5"/>', '<Integer value="1"/>', 1))
    with pytest.raises(SystemFileError, match="is not a parameter of that type"):
        osp.validate_osp(path)


# ----------------------------------------------------------------------------------------------- container
def test_container_fmu_interface(product_fmu_dir, scenario):
    from fmpy import read_model_description
    from fmpy.validation import validate_fmu

    md = read_model_description(str(product_fmu_dir / container.FILE))
    assert validate_fmu(str(product_fmu_dir / container.FILE)) == []
    assert [v for v in md.modelVariables if v.causality == "input"] == []
    assert [v.name for v in md.modelVariables if v.causality == "output"] == [name for _, name in OUTPUTS]
    params = {v.name: v.start for v in md.modelVariables if v.causality == "parameter"}
    expected = expected_parameters(scenario)
    for element, model in ELEMENTS.items():
        for name, value in expected[element].items():
            assert params[f"{model.lower()}.{name}"] == value, (element, name)
    assert float(md.defaultExperiment.stepSize) == 1e-3


def test_an_unexpected_toolbox_warning_refuses_the_container(folder, monkeypatch):
    (folder / container.FILE).unlink()
    monkeypatch.setattr(container, "EXPECTED_WARNINGS", container.EXPECTED_WARNINGS[1:])
    with pytest.raises(SystemFileError, match="fmu-manipulation-toolbox warned: Loop of links"):
        container.write_container(folder, 1e-3)
    assert not (folder / container.FILE).exists()


# ----------------------------------------------------------------------------------------------- build
def test_an_invalid_system_file_refuses_the_build_and_leaves_the_folder(scenario, tmp_path, monkeypatch):
    out = tmp_path / "fmus"
    monkeypatch.setattr(ssp, "ssd_document", lambda fmu_dir, sc: b"<ssd:SystemStructureDescription "
                        b'xmlns:ssd="http://ssp-standard.org/SSP1/SystemStructureDescription"/>')
    with pytest.raises(SystemFileError, match="is not valid SSP 1.0"):
        build_all(scenario, "corrected", out)
    assert not out.exists() and list(tmp_path.iterdir()) == []


def test_a_changed_system_file_makes_the_folder_stale(folder, scenario):
    ensure_built(scenario, "corrected", folder)  # rebuilt only if the sources changed since the session's build
    assert is_current(scenario, "corrected", folder)
    (folder / osp.FILE).unlink()  # ``run`` needs only the FMUs
    assert is_current(scenario, "corrected", folder)
    with open(folder / ssp.FILE, "ab") as fh:
        fh.write(b"\0")
    assert not is_current(scenario, "corrected", folder)

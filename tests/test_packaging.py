"""The packaging base of both FMU kinds (``fmu_src.packaging``): stamp, staleness, paths and ``ensure_built``, with a
kind whose ``write_models`` writes stand-in files (the real kinds are built in tests/test_cosim.py,
tests/test_cli_cosim.py and tests/test_native_fmus.py); and the rule that no product module imports a private name
of another package (the native packager took three)."""

from __future__ import annotations

import ast
import json
import shutil
from pathlib import Path

import pytest

from fmu_src import packaging
from fmu_src.fmi import package as python_package
from fmu_src.interface import MODELS, VARIANTS
from fmu_src.native import package as native_package
from fmu_src.outputs import Interrupted, Stop
from fmu_src.packaging import STAMP, Packaging, fmu_digests, fmu_paths
from fmu_src.scenario import ScenarioError
from fmu_src.systems.write import FILES as SYSTEM_FILES

ROOT = Path(__file__).resolve().parents[1]
PRODUCT_PACKAGES = ("fmu_src", "orchestrator", "plant_model")


def stand_in(kind: str, system_files: bool = False, log: list | None = None) -> Packaging:
    """A kind that writes one small file per model (its name, the kind and the variant), and the system files."""

    def write_models(scenario, variant, designs, folder, stop):
        assert sorted(designs) == sorted(VARIANTS)
        for name in MODELS:
            stop.check("while building the FMUs")
            (folder / f"{name}.fmu").write_text(f"{kind} {name} {variant}\n")
            if log is not None:
                log.append(name)
        if system_files:
            for name in SYSTEM_FILES:
                (folder / name).write_text(f"{kind} {name}\n")

    return Packaging(kind, write_models)


@pytest.fixture(scope="module")
def built(scenario, tmp_path_factory) -> Path:
    """A folder built by the stand-in kind "python-like", with system files (treat as read-only)."""
    folder = tmp_path_factory.mktemp("packaging") / "fmus"
    stand_in("python-like", system_files=True).build(scenario, "corrected", folder)
    return folder


@pytest.fixture
def copy(built, tmp_path) -> Path:
    target = tmp_path / "fmus"
    shutil.copytree(built, target)
    return target


def test_the_build_writes_the_models_and_stamps_what_it_wrote(built, scenario):
    kind = stand_in("python-like", system_files=True)
    stamp = json.loads((built / STAMP).read_text())
    assert stamp["kind"] == "python-like" and stamp["variant"] == "corrected"
    assert stamp["sources"] == packaging.source_digest()
    assert stamp["scenario"] == json.loads(json.dumps(scenario.to_dict()))
    assert stamp["fmus"] == fmu_digests(built) and sorted(stamp["fmus"]) == sorted(f"{m}.fmu" for m in MODELS)
    assert sorted(stamp["system_files"]) == sorted(SYSTEM_FILES)
    assert kind.is_current(scenario, "corrected", built)
    assert not kind.is_current(scenario, "paper", built)
    assert not kind.is_current(scenario, "corrected", built, allow_unverified=True)


def test_a_folder_of_one_kind_is_never_current_for_another(built, scenario):
    assert stand_in("python-like").is_current(scenario, "corrected", built)
    for other in ("native-like", python_package.PYTHON.kind, native_package.NATIVE.kind):
        assert not stand_in(other).is_current(scenario, "corrected", built), other


def test_a_changed_fmu_or_recorded_system_file_is_stale_a_missing_system_file_is_not(copy, scenario):
    kind = stand_in("python-like", system_files=True)
    (copy / SYSTEM_FILES[0]).unlink()
    assert kind.is_current(scenario, "corrected", copy)  # run needs only the FMUs
    (copy / SYSTEM_FILES[1]).write_text("changed\n")
    assert not kind.is_current(scenario, "corrected", copy)
    kind.ensure_built(scenario, "corrected", copy)
    assert kind.is_current(scenario, "corrected", copy)
    fmu = fmu_paths(copy)["UnicyclePlant"]
    fmu.write_text(fmu.read_text() + "x")
    assert not kind.is_current(scenario, "corrected", copy)
    (copy / STAMP).write_text("not JSON")
    assert not kind.is_current(scenario, "corrected", copy)


def test_ensure_built_builds_only_a_stale_folder(copy, scenario):
    log = []
    kind = stand_in("python-like", system_files=True, log=log)
    assert kind.ensure_built(scenario, "corrected", copy) == fmu_paths(copy)
    assert log == []
    assert kind.ensure_built(scenario, "paper", copy) == fmu_paths(copy)
    assert log == list(MODELS)
    assert json.loads((copy / STAMP).read_text())["variant"] == "paper"


def test_the_kinds_scenario_check_comes_before_anything_is_written(scenario, tmp_path):
    def refuse(s):
        raise ScenarioError("not for this kind")

    log = []
    kind = Packaging("picky", stand_in("picky", log=log).write_models, refuse)
    with pytest.raises(ScenarioError, match="^not for this kind$"):
        kind.build(scenario, "corrected", tmp_path / "fmus")
    assert log == [] and not (tmp_path / "fmus").exists()


def test_a_stop_between_two_fmus_leaves_the_folder_as_it_was(copy, scenario):
    written = []

    def write_models(s, variant, designs, folder, stop):
        for name in MODELS:
            stop.check("while building the FMUs")
            (folder / f"{name}.fmu").write_text("new\n")
            written.append(name)
            stop.request()  # as a signal handler would, during the first FMU

    before = {p.name: p.read_bytes() for p in copy.iterdir()}
    with pytest.raises(Interrupted, match="^interrupted while building the FMUs$"):
        Packaging("python-like", write_models).build(scenario, "paper", copy, stop=Stop())
    assert written == [next(iter(MODELS))]
    assert {p.name: p.read_bytes() for p in copy.iterdir()} == before


def _foreign(module: str, package: str) -> bool:
    """Whether ``module`` (a dotted name) is a product module outside ``package`` (neither the package itself nor
    one of its modules)."""
    return module.split(".")[0] in PRODUCT_PACKAGES and module != package and module.rpartition(".")[0] != package


def _private_imports(path: Path) -> list[str]:
    """Every private name (leading underscore) ``path`` takes from a product module of another package: ``from m
    import _x`` and ``m._x`` on an imported module ``m``."""
    package = ".".join(path.relative_to(ROOT).with_suffix("").parts[:-1])
    tree = ast.parse(path.read_text(encoding="utf-8"))
    found, modules = [], {}
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.module != "__future__":
            source = node.module or ""
            if node.level:
                parts = package.split(".")
                source = ".".join([*parts[:len(parts) - node.level + 1], *([source] if source else [])])
            for alias in node.names:
                if alias.name.startswith("_") and _foreign(source, package):
                    found.append(f"line {node.lineno}: from {source} import {alias.name}")
                modules[alias.asname or alias.name] = f"{source}.{alias.name}"
        elif isinstance(node, ast.Import):
            for alias in node.names:
                modules[alias.asname or alias.name.split(".")[0]] = alias.name
    for node in ast.walk(tree):
        if (isinstance(node, ast.Attribute) and node.attr.startswith("_") and not node.attr.startswith("__")
                and isinstance(node.value, ast.Name) and node.value.id in modules
                and _foreign(modules[node.value.id], package)):
            found.append(f"line {node.lineno}: {node.value.id}.{node.attr}")
    return found


def test_no_product_module_takes_a_private_name_of_another_package():
    found = {str(p.relative_to(ROOT)): _private_imports(p)
             for pkg in PRODUCT_PACKAGES for p in sorted((ROOT / pkg).rglob("*.py"))}
    assert {path: names for path, names in found.items() if names} == {}


def test_the_private_import_rule_finds_both_forms(tmp_path, monkeypatch):
    monkeypatch.setattr(f"{__name__}.ROOT", tmp_path)
    module = tmp_path / "fmu_src" / "native" / "m.py"
    module.parent.mkdir(parents=True)
    module.write_text("from fmu_src.fmi.package import _digest, ok\nfrom fmu_src import reference\n"
                      "from . import _own\nx = reference._CHUNK + reference.CHUNK\n")
    assert _private_imports(module) == ["line 1: from fmu_src.fmi.package import _digest", "line 4: reference._CHUNK"]

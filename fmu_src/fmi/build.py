"""Build a self-contained FMI 2.0 co-simulation FMU from a model script.

API
---
``build_fmu(model_script, out_dir, *, resources=None, start_values=None,
project_packages=("fmu_src", "plant_model"), class_name=None) -> Path``

``model_script``
    Python file defining exactly one concrete :class:`~fmu_src.fmi.slave.BaseSlave`
    subclass (or name it with ``class_name``).  The class name is the FMU's
    ``modelName``/``modelIdentifier``; the FMU is ``out_dir/<ClassName>.fmu``.
    A script inside a bundled project package (e.g. ``fmu_src/fmi/plant.py``)
    is imported by its dotted name, any other script is copied to resources.
``resources``
    ``{relative name: bytes | Path}`` extra files for ``resources/`` (e.g. the
    scenario TOML); the model reads them with ``self.resource_path(name)``.
``start_values``
    ``{variable name: value}`` overriding the table's start values; they are
    written to modelDescription.xml and to ``resources/fmu_parameters.json``,
    which the instance reads at construction, so both always agree.
``project_packages``
    Pure-Python project packages copied into ``resources/`` (``*.py`` and
    ``*.toml``), so the FMU needs nothing of the source tree.

Steps: pythonfmu 0.7.0's ``FmuBuilder`` builds a generated entry module
(it loads the bootstrap :mod:`._boot` by path, which binds ``<Class>`` from
this FMU's own code bundle); the result is then rewritten:

* ``modelDescription.xml`` re-rendered by :mod:`.model_description`;
* pythonfmu's linux64 binary patched with ``patchelf --add-needed
  libpython3.X.so.1.0 --set-rpath <LIBDIR>`` and renamed
  ``<id>_pythonfmu.so``; the FMU binary ``<id>.so`` is the C shim of
  :mod:`.shim` (needs ``cc`` and Python.h at build time); win64 is dropped
  (not supported by this build);
* ``resources/fmu_environment.json`` records Python version, site-packages,
  libpython of the building interpreter (see :mod:`._boot`);
* ``resources/fmu_bundle.json`` lists the bundled top-level names (project
  packages, pythonfmu, a stand-alone script) and a digest of their files: at
  run time they are imported as ``unicycle_fmu_<digest>.<name>``, never
  under their own names (see :mod:`._boot`);
* GUID = uuid5 of a SHA-256 over the model description (without GUID),
  every resource except the machine-specific environment record, the shim
  source and the pythonfmu version: same sources + scenario -> same GUID;
* archive written with sorted entries and fixed time stamps (reproducible).

Requirements: Linux x86-64, CPython built with ``--enable-shared``, ``cc``,
``patchelf`` (PyPI package).
"""
from __future__ import annotations

import hashlib
import importlib
import importlib.util
import inspect
import json
import os
import shutil
import site
import stat
import subprocess
import sys
import sysconfig
import tempfile
import uuid
import zipfile
from pathlib import Path, PurePosixPath
from typing import Dict, Iterable, Mapping, Optional, Union

from . import _boot, model_description, shim
from .slave import PARAMETERS_FILE, BaseSlave

__all__ = ["build_fmu", "write_fmu_archive", "environment_record", "libpython_path", "ENV_FILE", "BUNDLE_FILE", "BOOT_MODULE"]

ENV_FILE = _boot.ENV_FILE
BUNDLE_FILE = _boot.BUNDLE_FILE
BOOT_MODULE = "unicycle_fmu_boot"
GUID_NAMESPACE = uuid.UUID("6f0d6c1e-3f7a-5b7e-9a64-1c9d2f6b8a10")
_BUNDLED_SUFFIXES = {".py", ".toml"}
_ZIP_TIME = (1980, 1, 1, 0, 0, 0)


def libpython_path() -> Path:
    """Absolute path of the shared libpython of the running interpreter."""
    if not sysconfig.get_config_var("Py_ENABLE_SHARED"):
        raise RuntimeError("the FMU needs a CPython built with --enable-shared (no shared libpython)")
    path = Path(sysconfig.get_config_var("LIBDIR")) / sysconfig.get_config_var("INSTSONAME")
    if not path.is_file():
        raise RuntimeError(f"shared libpython not found at {path}")
    return path


def environment_record() -> dict:
    """Describe the building interpreter for ``resources/fmu_environment.json``."""
    dirs = list(site.getsitepackages())
    if site.ENABLE_USER_SITE and os.path.isdir(site.getusersitepackages()):
        dirs.append(site.getusersitepackages())
    return {
        "python_version": list(sys.version_info[:2]),
        "implementation": sys.implementation.name,
        "site_packages": dirs,
        "base_prefix": sys.base_prefix,
        "libpython": str(libpython_path()),
    }


def _patchelf() -> str:
    exe = shutil.which("patchelf", path=os.pathsep.join([str(Path(sys.executable).parent),
                                                         os.environ.get("PATH", "")]))
    if exe is None:
        raise RuntimeError("patchelf not found: pip install patchelf")
    return exe


def _package_dir(name: str) -> Path:
    spec = importlib.util.find_spec(name)
    if spec is None or not spec.submodule_search_locations:
        raise RuntimeError(f"project package {name!r} not importable")
    return Path(list(spec.submodule_search_locations)[0]).resolve()


def _package_files(name: str) -> Dict[str, bytes]:
    root = _package_dir(name)
    files = {}
    for path in sorted(root.rglob("*")):
        rel = path.relative_to(root)
        if path.is_file() and path.suffix in _BUNDLED_SUFFIXES and "__pycache__" not in rel.parts:
            files[str(PurePosixPath(name, *rel.parts))] = path.read_bytes()
    return files


def _find_model(model_script: Path, packages: Iterable[str], class_name: Optional[str]):
    """Import the script and return (module name, class, bundled-in-package?)."""
    module_name, in_package = model_script.stem, False
    for pkg in packages:
        try:
            root = _package_dir(pkg)
        except RuntimeError:
            continue
        if model_script.is_relative_to(root):
            rel = model_script.relative_to(root).with_suffix("")
            module_name, in_package = ".".join((pkg, *rel.parts)), True
            break
    if in_package:
        module = importlib.import_module(module_name)
    else:
        spec = importlib.util.spec_from_file_location(module_name, model_script)
        module = importlib.util.module_from_spec(spec)
        sys.path.insert(0, str(model_script.parent))
        try:
            spec.loader.exec_module(module)
        finally:
            sys.path.remove(str(model_script.parent))
    classes = [obj for _, obj in inspect.getmembers(module, inspect.isclass)
               if issubclass(obj, BaseSlave) and obj is not BaseSlave and obj.__module__ == module.__name__
               and (class_name is None or obj.__name__ == class_name)]
    if len(classes) != 1:
        raise ValueError(f"{model_script}: expected exactly one BaseSlave subclass"
                         f"{'' if class_name is None else ' named ' + class_name}, found "
                         f"{[c.__name__ for c in classes]}")
    return module_name, classes[0], in_package


def _resource_name(name: str) -> str:
    p = PurePosixPath(name)
    if p.is_absolute() or ".." in p.parts or not p.parts:
        raise ValueError(f"resource name {name!r} must be a relative path inside resources/")
    return str(p)


def _guid(xml_without_guid: bytes, files: Mapping[str, bytes]) -> str:
    h = hashlib.sha256()
    for part in (b"pythonfmu", _pythonfmu_version().encode(), b"shim", shim.source_bytes(),
                 b"modelDescription", xml_without_guid):
        h.update(len(part).to_bytes(8, "little") + part)
    for name in sorted(files):
        if name == f"resources/{ENV_FILE}":
            continue
        h.update(name.encode() + b"\0" + hashlib.sha256(files[name]).digest())
    return "{" + str(uuid.uuid5(GUID_NAMESPACE, h.hexdigest())) + "}"


def _pythonfmu_version() -> str:
    import pythonfmu

    return pythonfmu.__version__


def _entry_source(model_id: str, entry_name: str, module_name: str) -> str:
    """Source of the entry module that ``slavemodule.txt`` names (see :mod:`._boot`)."""
    return f'''"""FMU entry module generated by fmu_src.fmi.build for {model_id} (do not edit).

pythonfmu 0.7.0 imports this module by name, then re-executes this source in the module's namespace at every
fmi2Instantiate with the instantiated FMU's resources folder at sys.path[0]; the module object may be a cached one
of another FMU.  So the source locates its own folder, loads that folder's bootstrap by path and binds the model
class of this FMU's own code bundle (see {BOOT_MODULE}.load_model).
"""
import importlib.util as _util
import os as _os
import sys as _sys

_here = (_sys.path[0] if _sys.path and _os.path.isfile(_os.path.join(_sys.path[0], "{entry_name}.py"))
         else _os.path.dirname(_os.path.abspath(__file__)))
_spec = _util.spec_from_file_location("{BOOT_MODULE}", _os.path.join(_here, "{BOOT_MODULE}.py"))
_boot = _util.module_from_spec(_spec)
_spec.loader.exec_module(_boot)
{model_id} = _boot.load_model(globals(), _here, "{module_name}", "{model_id}")
'''


def _bundle_manifest(files: Mapping[str, bytes], names: Iterable[str]) -> bytes:
    """``resources/fmu_bundle.json``: the bundled top-level names and the digest of their files and the boot."""
    names = sorted(set(names))
    members = {}
    for key, content in files.items():
        rel = key[len("resources/"):] if key.startswith("resources/") else None
        if rel is None:
            continue
        top = rel.split("/", 1)[0]
        if (top in names and "/" in rel) or rel in {f"{n}.py" for n in names} or rel == f"{BOOT_MODULE}.py":
            members[rel] = content
    return (json.dumps({"format": 1, "names": names, "digest": _boot.bundle_digest(members)},
                       indent=1, sort_keys=True) + "\n").encode()


def _run_pythonfmu(staging: Path, entry: Path, project_files, out: Path) -> Path:
    from pythonfmu.builder import FmuBuilder

    saved_path = list(sys.path)
    # An FMU of the same model run in this process left its entry module in sys.modules; pythonfmu's
    # builder imports the entry by name and would describe that (other) class.  Set it aside meanwhile.
    shadowed = {name: sys.modules.pop(name) for name in (entry.stem, BOOT_MODULE) if name in sys.modules}
    saved_modules = set(sys.modules)
    try:
        return FmuBuilder.build_FMU(entry, dest=out, project_files=project_files,
                                    canGetAndSetFMUstate=True, canSerializeFMUstate=True)
    finally:
        sys.path[:] = saved_path
        for name in set(sys.modules) - saved_modules:
            mod = sys.modules.get(name)
            if mod is not None and str(getattr(mod, "__file__", "") or "").startswith(str(staging)):
                del sys.modules[name]
        for name in (entry.stem, BOOT_MODULE):
            sys.modules.pop(name, None)
        sys.modules.update(shadowed)


def build_fmu(
    model_script: Union[str, Path],
    out_dir: Union[str, Path],
    *,
    resources: Optional[Mapping[str, Union[bytes, Path]]] = None,
    start_values: Optional[Mapping[str, object]] = None,
    project_packages: Iterable[str] = ("fmu_src", "plant_model"),
    class_name: Optional[str] = None,
) -> Path:
    """Build ``out_dir/<ClassName>.fmu`` (see the module docstring).

    Parameters
    ----------
    model_script : str or Path
        Script with the model class.
    out_dir : str or Path
        Destination directory (created if needed).
    resources : mapping, optional
        Extra resource files, ``{relative name: bytes | Path}``.
    start_values : mapping, optional
        Start-value overrides, ``{variable name: value}``.
    project_packages : iterable of str
        Project packages to bundle into ``resources/``.
    class_name : str, optional
        Model class to use if the script defines several.

    Returns
    -------
    Path
        The FMU file.
    """
    model_script = Path(model_script).resolve()
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    packages = [p for p in project_packages if importlib.util.find_spec(p) is not None]
    module_name, cls, in_package = _find_model(model_script, packages, class_name)
    model_id = cls.__name__
    starts = dict(start_values or {})
    known = {v.name for v in cls.VARIABLES}
    if set(starts) - known:
        raise ValueError(f"start_values for unknown variables of {model_id}: {sorted(set(starts) - known)}")

    with tempfile.TemporaryDirectory(prefix="fmu_build_") as tmp:
        tmp = Path(tmp)
        staging = tmp / "staging"
        staging.mkdir()
        entry = staging / f"fmu_entry_{model_id.lower()}.py"
        entry.write_text(_entry_source(model_id, entry.stem, module_name), encoding="utf-8")
        boot = staging / f"{BOOT_MODULE}.py"
        boot.write_bytes((Path(__file__).parent / "_boot.py").read_bytes())
        project_files = [boot]
        params = staging / PARAMETERS_FILE
        params.write_text(json.dumps(starts, sort_keys=True, indent=1) + "\n", encoding="utf-8")
        project_files.append(params)
        if not in_package:
            script_copy = staging / model_script.name
            shutil.copy2(model_script, script_copy)
            project_files.append(script_copy)
        built = _run_pythonfmu(staging, entry, project_files, tmp / "pythonfmu.fmu")

        files: Dict[str, bytes] = {}
        with zipfile.ZipFile(built) as zf:
            for info in zf.infolist():
                if not info.is_dir():
                    files[info.filename] = zf.read(info)
        pythonfmu_xml = files.pop("modelDescription.xml")
        inner_bin = files.pop(f"binaries/linux64/{model_id}.so")
        for name in [n for n in files if n.startswith("binaries/")]:
            del files[name]  # win64 etc.: not prepared by this build

        for pkg in packages:
            files.update({f"resources/{k}": v for k, v in _package_files(pkg).items()})
        names = list(packages) + (["pythonfmu"] if "resources/pythonfmu/__init__.py" in files else [])
        if not in_package:
            names.append(module_name)
        files[f"resources/{BUNDLE_FILE}"] = _bundle_manifest(files, names)
        for name, content in (resources or {}).items():
            key = f"resources/{_resource_name(name)}"
            if key in files:
                raise ValueError(f"resource {name!r} collides with a generated file")
            files[key] = content if isinstance(content, bytes) else Path(content).read_bytes()
        env = environment_record()
        files[f"resources/{ENV_FILE}"] = (json.dumps(env, indent=1, sort_keys=True) + "\n").encode()

        options = {"canGetAndSetFMUstate": True, "canSerializeFMUstate": True,
                   "canHandleVariableCommunicationStepSize": True}
        render = dict(starts=starts, description=getattr(cls, "description", None), cosim_options=options)
        xml0 = model_description.render(pythonfmu_xml, cls.VARIABLES, guid="", **render)
        guid = _guid(xml0, files)
        files["modelDescription.xml"] = model_description.render(pythonfmu_xml, cls.VARIABLES, guid=guid,
                                                                 **render)

        inner_name = f"{model_id}_pythonfmu.so"
        inner_path = tmp / inner_name
        inner_path.write_bytes(inner_bin)
        libpython = libpython_path()
        subprocess.run([_patchelf(), "--add-needed", libpython.name, "--set-rpath", str(libpython.parent),
                        str(inner_path)], check=True, capture_output=True)
        shim_path = shim.compile_shim(tmp / f"{model_id}.so", inner_name=inner_name, guid=guid,
                                      libpython=str(libpython), python_home=sys.base_prefix,
                                      python_exe=getattr(sys, "_base_executable", sys.executable))
        files[f"binaries/linux64/{inner_name}"] = inner_path.read_bytes()
        files[f"binaries/linux64/{model_id}.so"] = shim_path.read_bytes()

        target = out_dir / f"{model_id}.fmu"
        write_fmu_archive(target, files)
    return target


def write_fmu_archive(target: Path, files: Mapping[str, bytes]) -> None:
    """A reproducible FMU archive of ``files`` ({archive name: content}; sorted entries, fixed time stamps,
    binaries executable), written beside ``target`` and renamed onto it (both FMU kinds are written by this)."""
    partial = target.with_name(f".{target.stem}.{os.getpid()}.fmu.partial")
    with zipfile.ZipFile(partial, "w", zipfile.ZIP_DEFLATED) as zf:
        for name in sorted(files):
            info = zipfile.ZipInfo(name, date_time=_ZIP_TIME)
            info.compress_type = zipfile.ZIP_DEFLATED
            mode = 0o755 if name.startswith("binaries/") else 0o644
            info.external_attr = (stat.S_IFREG | mode) << 16
            zf.writestr(info, files[name])
    os.replace(partial, target)

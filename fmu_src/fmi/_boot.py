"""Bootstrap of an FMU's Python side: environment, and the FMU's own copy of its code.

build.py copies this file into the FMU as ``resources/unicycle_fmu_boot.py``.
The generated entry module (the one ``slavemodule.txt`` names) loads it *by
path* from its own resources folder and calls :func:`load_model`.  It only
uses the standard library.

Environment.  The build records the site-packages directories of the
building interpreter in ``resources/fmu_environment.json``; :func:`activate`
adds the missing ones with :func:`site.addsitedir` (``.pth`` files are
honoured as in the build environment).  The one environment variable
``UNICYCLE_FMU_PYTHONPATH`` (``os.pathsep``-separated directories) replaces
the recorded list, to run the FMU against another environment of the same
Python version.

The FMU's own code.  Every FMU bundles the pure-Python packages it needs
(``fmu_src``, ``plant_model``, pythonfmu's Python part, a stand-alone model
script) in ``resources/``, listed in ``resources/fmu_bundle.json`` with a
digest of their content.  They are *not* imported under their own names:
in one process ``sys.modules`` is shared by every FMU and by a Python host
that may have the project installed (the orchestrator imports ``fmu_src``
first), so the first importer would win -- the code of another FMU build, or
an extraction folder the host has deleted since -- and evicting or
shadowing the host's modules would break the host's own objects and lazy
imports.  Instead the bundle is mounted as the package
``unicycle_fmu_<digest>`` (``unicycle_fmu_<digest>.fmu_src.law`` ...): a
meta-path finder serves those names from the FMU's resources folder, and
every bundled module gets a private ``__builtins__`` whose ``__import__``
maps the absolute imports of bundled names (``from fmu_src.design import
...``, ``import plant_model``) into that package; every other import is
untouched.  The host's ``sys.modules`` entries, ``sys.path`` and builtins
are left as they were (pythonfmu's insertion of the resources folder at
``sys.path[0]`` is removed again).  FMUs with identical bundles (the three
product FMUs of one build) share one copy; the finder then knows every
folder the bundle was mounted from and serves later imports from one that
still exists.  Bundles of different content never share code.  Instances
keep the module objects they were created with.
"""
import builtins
import hashlib
import importlib
import importlib.abc
import importlib.machinery
import importlib.util
import json
import os
import site
import sys
import types

ENV_VAR = "UNICYCLE_FMU_PYTHONPATH"
ENV_FILE = "fmu_environment.json"
BUNDLE_FILE = "fmu_bundle.json"
BUNDLE_PREFIX = "unicycle_fmu_"
_FINDER_ATTR = "__unicycle_fmu_finder__"
_PINS = "__unicycle_fmu_pins__"


def pin(namespace):
    """Take one reference to the entry module's globals per execution.

    pythonfmu 0.7.0's C++ ``findClass`` (run by every ``fmi2Instantiate``)
    re-executes the slave module's source with the module's ``__dict__`` as
    globals and afterwards ``Py_DECREF``s that dict although
    ``PyModule_GetDict`` returned a borrowed reference.  A plain pythonfmu
    script hides this because the re-created class methods keep references
    to the globals; our entry module defines no functions, so the dict would
    be freed on the first instantiation and the second one would crash.
    One reference per execution (kept in the namespace itself, as this
    module is loaded afresh each time) balances the release exactly.
    """
    namespace.setdefault(_PINS, []).append(namespace)


def embedded_by_shim() -> bool:
    """True if the interpreter was started by the FMU's C shim (isolated, no site)."""
    return bool(sys.flags.isolated and sys.flags.no_site)


def activate(resources=None):
    """Extend ``sys.path`` with the recorded (or overridden) site directories.

    Parameters
    ----------
    resources : str, optional
        The FMU's resources directory; default: the directory of this file.

    Returns
    -------
    list of str
        Directories that were added.
    """
    here = resources or os.path.dirname(os.path.abspath(__file__))
    path = os.path.join(here, ENV_FILE)
    if not os.path.isfile(path):
        return []  # at build time: nothing recorded yet, the builder's env is active
    with open(path, encoding="utf-8") as f:
        env = json.load(f)
    want = tuple(env["python_version"])
    if tuple(sys.version_info[:2]) != want:
        raise ImportError(
            f"this FMU was built for Python {want[0]}.{want[1]} but runs in "
            f"{sys.version_info[0]}.{sys.version_info[1]}")
    override = os.environ.get(ENV_VAR)
    dirs = [d for d in override.split(os.pathsep) if d] if override else list(env["site_packages"])
    missing = [d for d in dirs if not os.path.isdir(d)]
    if missing and (override or embedded_by_shim()):
        source = ENV_VAR if override else f"{ENV_FILE} (build environment)"
        raise ImportError(
            f"site-packages directories from {source} do not exist: {missing}; "
            f"set {ENV_VAR} to the site-packages of a Python "
            f"{want[0]}.{want[1]} environment with numpy, scipy and casadi")
    added = []
    for d in dirs:
        if d in sys.path or not os.path.isdir(d):
            continue
        site.addsitedir(d)
        added.append(d)
    return added


# ------------------------------------------------------------------ bundle
def bundle_digest(files):
    """Digest of a bundle: ``files`` maps resource-relative POSIX names to bytes."""
    h = hashlib.sha256()
    for name in sorted(files):
        h.update(name.encode() + b"\0" + hashlib.sha256(files[name]).digest())
    return h.hexdigest()[:24]


def _bundle_builtins(prefix, names):
    """A builtins namespace whose ``__import__`` maps bundled top-level names into ``prefix``."""

    def __import__(name, globals=None, locals=None, fromlist=(), level=0):
        top = name.partition(".")[0]
        if level == 0 and top in names:
            module = builtins.__import__(f"{prefix}.{name}", globals, locals, fromlist, 0)
            return module if fromlist else sys.modules[f"{prefix}.{top}"]
        return builtins.__import__(name, globals, locals, fromlist, level)

    namespace = dict(builtins.__dict__)
    namespace["__import__"] = __import__
    return namespace


class _BundleLoader(importlib.machinery.SourceFileLoader):
    """Source loader that gives the module the bundle's ``__builtins__``."""

    def __init__(self, fullname, path, namespace):
        super().__init__(fullname, path)
        self._builtins = namespace

    def exec_module(self, module):
        module.__dict__["__builtins__"] = self._builtins
        super().exec_module(module)


class _BundleFinder(importlib.abc.MetaPathFinder):
    """Serve ``<prefix>.<bundled name>...`` from the folders the bundle was mounted from."""

    def __init__(self, prefix, names):
        self.prefix = prefix
        self.names = frozenset(names)
        self.roots = []
        self.builtins = _bundle_builtins(prefix, self.names)

    def add_root(self, root):
        if root in self.roots:
            self.roots.remove(root)
        self.roots.insert(0, root)  # newest first; all hold the same content

    def find_spec(self, fullname, path=None, target=None):
        if not fullname.startswith(self.prefix + "."):
            return None
        rel = fullname[len(self.prefix) + 1:].split(".")
        if rel[0] not in self.names:
            return None
        for root in self.roots:
            base = os.path.join(root, *rel)
            init = os.path.join(base, "__init__.py")
            if os.path.isfile(init):
                return importlib.util.spec_from_file_location(
                    fullname, init, loader=_BundleLoader(fullname, init, self.builtins),
                    submodule_search_locations=[base])
            if os.path.isfile(base + ".py"):
                return importlib.util.spec_from_file_location(
                    fullname, base + ".py", loader=_BundleLoader(fullname, base + ".py", self.builtins))
        return None


def mount(resources, bundle):
    """Make the bundle described by ``bundle`` (the parsed BUNDLE_FILE) importable; return its package name."""
    prefix = BUNDLE_PREFIX + bundle["digest"]
    package = sys.modules.get(prefix)
    if package is None or not hasattr(package, _FINDER_ATTR):
        finder = _BundleFinder(prefix, bundle["names"])
        package = types.ModuleType(prefix, f"Code bundled in the FMU(s) with bundle digest {bundle['digest']}")
        package.__path__ = []
        package.__spec__ = importlib.machinery.ModuleSpec(prefix, None, is_package=True)
        setattr(package, _FINDER_ATTR, finder)
        sys.meta_path.insert(0, finder)
        sys.modules[prefix] = package
    getattr(package, _FINDER_ATTR).add_root(os.path.abspath(resources))
    return prefix


def _initializing(namespace):
    """True while ``namespace`` is the module being imported for the first time (not a re-execution)."""
    module = sys.modules.get(namespace.get("__name__"))
    return (module is not None and module.__dict__ is namespace
            and bool(getattr(getattr(module, "__spec__", None), "_initializing", False)))


def load_model(namespace, resources, module, class_name):
    """Bind ``class_name`` of this FMU's bundled ``module`` in the entry module's ``namespace``.

    Parameters
    ----------
    namespace : dict
        ``globals()`` of the entry module (pythonfmu reads the class from there).
    resources : str
        This FMU's resources folder.
    module : str
        Dotted name of the model module as bundled (e.g. ``fmu_src.fmi.plant``).
    class_name : str
        The model class.

    Returns
    -------
    type
        The model class.
    """
    pin(namespace)
    activate(resources)
    manifest = os.path.join(resources, BUNDLE_FILE)
    if not os.path.isfile(manifest):  # at build time: the builder's own packages
        cls = getattr(importlib.import_module(module), class_name)
    else:
        with open(manifest, encoding="utf-8") as f:
            bundle = json.load(f)
        prefix = mount(resources, bundle)
        cls = getattr(importlib.import_module(f"{prefix}.{module}"), class_name)
        # pythonfmu inserted the folder before running the entry; the first import runs the
        # source twice (import, then re-execution), so drop it after the last run only.
        if sys.path and sys.path[0] == resources and not _initializing(namespace):
            del sys.path[0]
    namespace[class_name] = cls
    return cls

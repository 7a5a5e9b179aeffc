"""Make the build environment's third-party packages importable inside an FMU.

build.py copies this file into the FMU as the top-level module
``unicycle_fmu_boot`` and the generated entry module calls :func:`activate`
before importing the model (and so numpy, scipy, casadi).  It only uses the
standard library.

The build records the site-packages directories of the building interpreter
(for a venv those differ from the base prefix) in
``resources/fmu_environment.json``; :func:`activate` adds the missing ones
with :func:`site.addsitedir` (so ``.pth`` files are honoured as in the build
environment).  The one environment variable ``UNICYCLE_FMU_PYTHONPATH``
(``os.pathsep``-separated directories) replaces the recorded list, to run
the FMU against another environment of the same Python version.
"""
import json
import os
import site
import sys

ENV_VAR = "UNICYCLE_FMU_PYTHONPATH"
ENV_FILE = "fmu_environment.json"

_pinned = []


def pin(namespace):
    """Take one reference to the entry module's globals per execution.

    pythonfmu 0.7.0's C++ ``findClass`` (run by every ``fmi2Instantiate``)
    re-executes the slave module's source with the module's ``__dict__`` as
    globals and afterwards ``Py_DECREF``s that dict although
    ``PyModule_GetDict`` returned a borrowed reference.  A plain pythonfmu
    script hides this because the re-created class methods keep references
    to the globals; our entry module defines no functions, so the dict would
    be freed on the first instantiation and the second one would crash.
    Calling ``pin(globals())`` in the entry module balances the release
    exactly (the list grows by one pointer per instantiation).
    """
    _pinned.append(namespace)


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

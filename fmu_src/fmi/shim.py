"""C shim put in front of pythonfmu's binary, and its compilation.

The FMU's ``binaries/linux64/<id>.so`` is this shim; pythonfmu's
``libpythonfmu-export.so`` (patched by patchelf to name libpython) ships
beside it as ``<id>_pythonfmu.so``.  The shim

1. dlopens the recorded ``libpython3.X.so.1.0`` with ``RTLD_GLOBAL``, so the
   ``Py_*`` symbols are visible to pythonfmu's binary *and* to extension
   modules (numpy, casadi) even when the host loaded the FMU with
   ``RTLD_LOCAL`` (NTNU-IHB/PythonFMU issue 202);
2. if no interpreter runs yet (non-Python host), starts one with an
   isolated ``PyConfig`` whose ``home`` is the build interpreter's base
   prefix -- otherwise ``Py_Initialize`` derives the prefix from the host
   executable or from ``python3`` on ``PATH`` and may load a different
   stdlib -- without ``site`` (the FMU's bootstrap adds the recorded
   site-packages) and without signal handlers.  That interpreter is never
   finalised: CPython/numpy do not support re-initialisation, and objects
   of extension modules (casadi) may crash in ``Py_Finalize``;
3. checks the GUID in ``fmi2Instantiate``, and right after pythonfmu's
   ``fmi2Instantiate`` calls its ``finalizePythonInterpreter()``, which only
   drops pythonfmu's *global* reference to its interpreter state: that
   global is otherwise released twice at process exit (C++ static
   destructor plus the same function registered as ELF destructor), a
   use-after-free that aborts the host with "free(): corrupted unsorted
   chunks"; each instance keeps its own reference;
4. after every call returns the worse of the wrapper's status and the
   pending status of the Python instance (pythonfmu itself can only return
   OK, Discard or Fatal).  Right after instantiation (and reset) it reads,
   through the hidden String value reference ``STATUS_CELL_VR``, the address
   of a C ``int`` that the Python instance owns and keeps its pending status
   in, so later statuses are read without another call into Python.  The
   address comes from the instance; no value a host sets is ever taken for
   an address.  The (de)serialisation calls, whose Python hooks are static,
   and an instance without a cell are asked through the hidden Integer
   value reference ``STATUS_VR`` instead (one more call);
5. before ``fmi2FreeInstance``/``fmi2Reset`` writes ``CONTROL_VR`` so the
   Python instance drops its run-time objects (casadi Functions) first;
6. wraps the host's logger: pythonfmu passes Python's text as the printf
   *format* and drops all messages, errors included, when ``loggingOn`` is
   false; the shim forwards the text as ``"%s"``, warnings and worse
   always, OK messages only with debug logging on;
7. stands between hostile or careless hosts and pythonfmu's C++ layer,
   which trusts every argument: calls on an unknown or freed instance,
   NULL arrays and pointers, the hidden value references (every reference
   from ``HIDDEN_VR_MIN`` up), strings that are not valid UTF-8, FMU-state
   handles it did not give out (or freed already), a serialisation buffer
   smaller than the state, a blob above the size limit, missing memory
   callbacks and the capabilities the model description does not declare
   all give ``fmi2Error`` with a message instead of reaching pythonfmu.

The C source is ``shim.c`` beside this module, with the checks both FMU
kinds make (``fmi2_guard.c`` / ``fmi2_guard.h``, :mod:`.guard`, compiled
into the native FMUs too); :func:`compile_shim` writes the per-FMU constants into a
generated ``shim_config.h`` and compiles them.
"""
from __future__ import annotations

import os
import shutil
import subprocess
import sys
import sysconfig
import tempfile
from pathlib import Path

from fmu_src.c_literals import c_string

from .guard import GUARD_DIR, GUARD_HEADER, GUARD_SOURCE
from .slave import CONTROL_RELEASE, CONTROL_VR, HIDDEN_VR_MIN, STATUS_CELL_VR, STATUS_VR
from .state import HEADER_BYTES, MAX_STATE_BYTES

__all__ = ["SHIM_SOURCE_FILE", "source_bytes", "compile_shim"]

#: The shim's C source (package data).
SHIM_SOURCE_FILE = Path(__file__).with_name("shim.c")


def source_bytes() -> bytes:
    """The shim's C sources (the shim and the guard), as compiled into every FMU (part of the GUID)."""
    return b"".join(p.read_bytes() for p in (SHIM_SOURCE_FILE, GUARD_HEADER, GUARD_SOURCE))


def compile_shim(out: Path, *, inner_name: str, guid: str, libpython: str, python_home: str,
                 python_exe: str, cc: str | None = None) -> Path:
    """Compile the shim into ``out``.

    Parameters
    ----------
    out : Path
        Shared object to write.
    inner_name : str
        File name of the pythonfmu binary next to the shim.
    guid : str
        GUID the shim accepts in ``fmi2Instantiate``.
    libpython : str
        Absolute path of the shared libpython to promote to ``RTLD_GLOBAL``.
    python_home, python_exe : str
        ``PyConfig.home`` and ``PyConfig.executable`` for a non-Python host.
    cc : str, optional
        C compiler; default ``$CC`` or ``cc``.

    Returns
    -------
    Path
        ``out``.
    """
    cc = cc or os.environ.get("CC") or "cc"
    if shutil.which(cc) is None:
        raise RuntimeError(f"building an FMU needs a C compiler: {cc!r} not found (set CC)")
    include = sysconfig.get_paths()["include"]
    libdir = sysconfig.get_config_var("LIBDIR")
    ldlib = sysconfig.get_config_var("LDLIBRARY")  # e.g. libpython3.11.so
    if not Path(include, "Python.h").is_file():
        raise RuntimeError(f"Python.h not found in {include}: install the Python development headers")
    config = "\n".join([
        f"#define SHIM_INNER {c_string(inner_name)}",
        f"#define SHIM_GUID {c_string(guid)}",
        f"#define SHIM_LIBPYTHON {c_string(libpython)}",
        f"#define SHIM_PYTHON_HOME {c_string(python_home)}",
        f"#define SHIM_PYTHON_EXE {c_string(python_exe)}",
        f"#define SHIM_PY_VERSION {c_string('%d.%d.' % sys.version_info[:2])}",
        f"#define SHIM_STATUS_VR {STATUS_VR}u",
        f"#define SHIM_CONTROL_VR {CONTROL_VR}u",
        f"#define SHIM_CONTROL_RELEASE {CONTROL_RELEASE}",
        f"#define SHIM_STATUS_CELL_VR {STATUS_CELL_VR}u",
        f"#define SHIM_HIDDEN_VR_MIN {HIDDEN_VR_MIN}u",
        f"#define SHIM_MAX_STATE_BYTES {MAX_STATE_BYTES + HEADER_BYTES}ull",
        "",
    ])
    with tempfile.TemporaryDirectory(prefix="fmu_shim_") as tmp:
        (Path(tmp) / "shim_config.h").write_text(config, encoding="utf-8")
        lib = ldlib[3:].rsplit(".so", 1)[0] if ldlib.startswith("lib") else ldlib
        cmd = [cc, "-shared", "-fPIC", "-O2", "-fvisibility=hidden", "-Wall", "-Wextra", "-Wno-unused-parameter",
               "-I", tmp, "-I", str(GUARD_DIR), "-I", include, "-o", str(out), str(SHIM_SOURCE_FILE),
               str(GUARD_SOURCE), "-L", libdir, f"-l{lib}",
               f"-Wl,-rpath,{libdir}", "-Wl,-z,nodelete", "-ldl", "-lpthread"]
        proc = subprocess.run(cmd, capture_output=True, text=True)
        if proc.returncode != 0:
            raise RuntimeError(f"compiling the FMU shim failed:\n{' '.join(cmd)}\n{proc.stderr}")
    return out

"""Shared fixtures: the dummy FMU, the product FMUs of both kinds (built once per session, shared by the
pytest-xdist workers) and the C FMI host."""
from __future__ import annotations

import fcntl
import json
import os
import re
import shutil
import subprocess
import zipfile
from pathlib import Path

import pytest

TESTS = Path(__file__).resolve().parent
#: Multiplies the example counts of the fuzz tests: 1 in CI; a longer campaign sets e.g.
#: ``UNICYCLE_FUZZ_SCALE=10`` (see docs/other-tools.md, Fuzzing).
FUZZ_SCALE = max(1, int(os.environ.get("UNICYCLE_FUZZ_SCALE", "1")))


@pytest.fixture(scope="session", autouse=True)
def object_cache(tmp_path_factory):
    """The compiled-object cache of the native builds (``fmu_src.native.compiler.object_cache``) in the session's
    common temporary folder, shared by the pytest-xdist workers, never the user's own cache."""
    from fmu_src.native.compiler import CACHE_VARIABLE

    base = tmp_path_factory.getbasetemp()
    folder = (base.parent if os.environ.get("PYTEST_XDIST_WORKER") else base) / "object-cache"
    before = os.environ.get(CACHE_VARIABLE)
    os.environ[CACHE_VARIABLE] = str(folder)
    yield folder
    if before is None:
        os.environ.pop(CACHE_VARIABLE, None)
    else:
        os.environ[CACHE_VARIABLE] = before


def built_once(tmp_path_factory, name: str, build) -> Path:
    """``build(folder)`` run once per test session, also when pytest-xdist runs the tests in several worker
    processes: the first worker to ask builds under a file lock in the session's common temporary folder, the others
    wait and get the same folder (treat it as read-only).  Returns the folder (which ``build`` creates)."""
    base = tmp_path_factory.getbasetemp()
    root = base.parent if os.environ.get("PYTEST_XDIST_WORKER") else base
    folder, done = root / f"shared-{name}", root / f"shared-{name}.done"
    with open(root / f"shared-{name}.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        if not done.exists():
            shutil.rmtree(folder, ignore_errors=True)  # a build that failed in another worker
            build(folder)
            done.touch()
    return folder


@pytest.fixture(scope="session")
def dummy_fmu(tmp_path_factory) -> Path:
    """The test model ``tests/fmus/dummy_model.py`` built into an FMU."""
    from fmu_src.fmi.build import build_fmu

    def build(folder):
        folder.mkdir()
        build_fmu(TESTS / "fmus" / "dummy_model.py", folder)

    return next(built_once(tmp_path_factory, "dummy_fmu", build).glob("*.fmu"))


@pytest.fixture(scope="session")
def dummy_fmu_dir(dummy_fmu, tmp_path_factory) -> Path:
    """The dummy FMU extracted to a directory."""
    target = tmp_path_factory.mktemp("fmu_extracted")
    with zipfile.ZipFile(dummy_fmu) as zf:
        zf.extractall(target)
    for so in (target / "binaries" / "linux64").glob("*.so"):
        so.chmod(0o755)
    return target


@pytest.fixture(scope="session")
def fmi2_host(tmp_path_factory) -> Path:
    """``tests/host/fmi2_host.c`` compiled with ``$CC`` or ``cc`` and the hosts' helper
    (``orchestrator.check.hosts.compile_command``; see its header for usage), warning-free.

    A missing compiler fails the tests that need the host: building the FMUs needs one anyway, and a
    skipped non-Python-host check would hide a defect.
    """
    from orchestrator.check.hosts import compile_command, compiler

    cc = compiler()
    if cc is None:
        pytest.fail(f"no C compiler: {os.environ.get('CC') or 'cc'!r} not found (set CC); the C FMI host tests "
                    "cannot run")
    exe = tmp_path_factory.mktemp("host") / "fmi2_host"
    proc = subprocess.run(compile_command(cc, TESTS / "host" / "fmi2_host.c", exe), capture_output=True, text=True)
    if proc.returncode != 0 or proc.stderr:
        pytest.fail(f"compiling tests/host/fmi2_host.c failed or warned:\n{proc.stderr}")
    return exe


@pytest.fixture(scope="session")
def scenario():
    """The paper scenario (Section V)."""
    from fmu_src.scenario import Scenario

    return Scenario.preset("paper")


@pytest.fixture(scope="session")
def designs(scenario) -> dict:
    """The design of every variant for the paper scenario (warnings of the paper variants silenced)."""
    import warnings

    from fmu_src.design import VARIANTS, design

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return {v: design(scenario, v) for v in VARIANTS}


@pytest.fixture(scope="session")
def product_fmu_dir(tmp_path_factory, scenario) -> Path:
    """The three product FMUs built once for the paper scenario, corrected variant (treat as read-only: copy the
    folder before changing anything in it)."""
    from fmu_src.fmi.package import build_all

    return built_once(tmp_path_factory, "product_fmus", lambda folder: build_all(scenario, "corrected", folder))


@pytest.fixture(scope="session")
def native_fmu_dir(tmp_path_factory) -> Path:
    """The three native FMUs (``fmu_src.native.package.build_native``) built once for the paper scenario (its MPC
    solver is the default rti, the one the native MPC runs), variant corrected (treat as read-only)."""
    from fmu_src.native.package import build_native
    from fmu_src.scenario import Scenario

    paper = Scenario.preset("paper")
    return built_once(tmp_path_factory, "native_fmus", lambda folder: build_native(paper, "corrected", folder))


@pytest.fixture(scope="session")
def fmus(product_fmu_dir) -> dict[str, Path]:
    """The three FMUs of the paper scenario (variant corrected); the container FMU beside them is not one."""
    from fmu_src.fmi.package import MODELS

    return {name: product_fmu_dir / f"{name}.fmu" for name in sorted(MODELS)}


@pytest.fixture(scope="session")
def fmu_dirs(fmus, tmp_path_factory) -> dict[str, Path]:
    """Each FMU extracted once."""
    dirs = {}
    for name, path in fmus.items():
        target = tmp_path_factory.mktemp(name)
        with zipfile.ZipFile(path) as zf:
            zf.extractall(target)
        for so in (target / "binaries" / "linux64").glob("*.so"):
            so.chmod(0o755)
        dirs[name] = target
    return dirs


def fmi2_callbacks(log):
    """fmi2CallbackFunctions with ``log(env, instance, status, category, message)`` as the logger; fmpy's proxy
    formats the variadic message first.  Keep the returned object alive as long as the instance."""
    import ctypes

    from fmpy.fmi2 import (fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE, fmi2CallbackFunctions,
                           fmi2CallbackLoggerTYPE)
    from fmpy.logging import addLoggerProxy

    callbacks = fmi2CallbackFunctions()
    callbacks.logger = fmi2CallbackLoggerTYPE(log)
    callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(ctypes.CDLL(None).calloc)
    callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(ctypes.CDLL(None).free)
    addLoggerProxy(ctypes.byref(callbacks))
    return callbacks


#: Bytes before the payload of a serialized FMU state: magic (8), format (4), payload length (8), SHA-256 (32).
STATE_HEADER = 52


def frame_state(payload: bytes, *, magic=b"UCFMUST\0", version=1, length=None, digest=None) -> bytes:
    """A serialized FMU state in the layout documented in fmu_src/fmi/state.py, written here from that layout
    (not by the product's encoder); the keyword arguments forge one field."""
    import hashlib
    import struct

    return struct.pack("<8sIQ32s", magic, version, len(payload) if length is None else length,
                       hashlib.sha256(payload).digest() if digest is None else digest) + payload


def tamper_state(blob: bytes, change) -> bytes:
    """``blob`` with its JSON payload changed in place by ``change(payload)``, framed correctly again."""
    payload = json.loads(blob[STATE_HEADER:])
    change(payload)
    return frame_state(json.dumps(payload).encode())


def check_whole_steps_message(line: str, stop_time: str, step: str = "0.001") -> None:
    """A refused stop time that is not a whole number of steps (issue 17): the message gives the value as typed (at
    full precision, not rounded to the nearest value that works), the number of steps it makes, and suggestions
    that the scenario's rule accepts."""
    from fmu_src.scenario import Scenario

    stated = re.search(rf"stop_time: {re.escape(stop_time)} s is not a whole number of steps of step_size = "
                       rf"{re.escape(step)} s \((\S+) steps\); use stop_time = (\S+) or (\S+) s, or step_size = "
                       rf"(\S+) or (\S+) s$", line)
    assert stated, line
    steps, *suggested = (float(x) for x in stated.groups())
    assert steps == pytest.approx(float(stop_time) / float(step), rel=1e-5) and steps != round(steps)
    paper = Scenario.preset("paper")
    for value in suggested[:2]:
        paper.replace(stop_time=value)  # accepted
    for value in suggested[2:]:
        paper.replace(stop_time=float(stop_time), step_size=value)

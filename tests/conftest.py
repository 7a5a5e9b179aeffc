"""Shared fixtures: the dummy FMU (built once per session) and the C FMI host."""
from __future__ import annotations

import os
import shutil
import subprocess
import zipfile
from pathlib import Path

import pytest

TESTS = Path(__file__).resolve().parent


@pytest.fixture(scope="session")
def dummy_fmu(tmp_path_factory) -> Path:
    """The test model ``tests/fmus/dummy_model.py`` built into an FMU."""
    from fmu_src.fmi.build import build_fmu

    return build_fmu(TESTS / "fmus" / "dummy_model.py", tmp_path_factory.mktemp("fmu"))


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
    """``tests/host/fmi2_host.c`` compiled with ``$CC`` or ``cc`` (see its header for usage).

    A missing compiler fails the tests that need the host: building the FMUs needs one anyway, and a
    skipped non-Python-host check would hide a defect.
    """
    name = os.environ.get("CC") or "cc"
    cc = shutil.which(name)
    if cc is None:
        pytest.fail(f"no C compiler: {name!r} not found (set CC); the C FMI host tests cannot run")
    exe = tmp_path_factory.mktemp("host") / "fmi2_host"
    proc = subprocess.run([cc, "-O2", "-Wall", "-o", str(exe), str(TESTS / "host" / "fmi2_host.c"), "-ldl"],
                          capture_output=True, text=True)
    if proc.returncode != 0:
        pytest.fail(f"compiling tests/host/fmi2_host.c failed:\n{proc.stderr}")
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

    out = tmp_path_factory.mktemp("product_fmus")
    build_all(scenario, "corrected", out)
    return out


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

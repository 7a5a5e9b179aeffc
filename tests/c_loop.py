"""The C loop master ``tests/host/fmi2_loop.c``: compiled once, its command line built from the loop's wiring
(``fmu_src.systems.loop``) and the FMUs' own model descriptions, so that it runs any three FMUs with the product's
variable names (the pythonfmu FMUs, or native ones)."""
from __future__ import annotations

import os
import shutil
import subprocess
from pathlib import Path

import pytest
from fmpy import read_model_description

from orchestrator.hosts import empty_environment
from fmu_src.law import DIAGNOSTIC_NAMES
from fmu_src.systems.loop import COMMANDS, CONNECTIONS, ELEMENTS, POSE, REFERENCE, SEQUENTIAL_ORDER

SOURCE = Path(__file__).resolve().parent / "host" / "fmi2_loop.c"
_TYPE = {"Real": "r", "Integer": "i", "Boolean": "b"}
#: result column -> element that outputs it (the column order of orchestrator.results.COLUMNS)
COLUMN_SOURCES = {**{n: "plant" for n in POSE}, **{n: "reference" for n in REFERENCE},
                  **{n: "controller" for n in (*COMMANDS, *DIAGNOSTIC_NAMES)}}


def compile_loop(folder: Path) -> Path:
    """Compile the C loop master with ``$CC`` or ``cc``, ``-Wall -Wextra`` warning-free; fail the test otherwise."""
    name = os.environ.get("CC") or "cc"
    cc = shutil.which(name)
    if cc is None:
        pytest.fail(f"no C compiler: {name!r} not found (set CC); the C loop master cannot run")
    exe = folder / "fmi2_loop"
    proc = subprocess.run([cc, "-O2", "-Wall", "-Wextra", "-o", str(exe), str(SOURCE), "-ldl"],
                          capture_output=True, text=True)
    if proc.returncode != 0 or proc.stderr:
        pytest.fail(f"compiling {SOURCE.name} failed or warned:\n{proc.stderr}")
    return exe


def loop_arguments(fmu_dirs: dict[str, Path], steps: int, dt: float, out: Path) -> list[str]:
    """The command line of the C loop master for the extracted FMUs ``fmu_dirs`` ({model name: folder}):
    the FMUs in the sequential order, the loop's connections and every result column, by value reference."""
    index = {element: i for i, element in enumerate(SEQUENTIAL_ORDER)}
    variables = {}
    args = []
    for element in SEQUENTIAL_ORDER:
        folder = fmu_dirs[ELEMENTS[element]]
        variables[element] = {v.name: v for v in read_model_description(str(folder)).modelVariables}
        args += ["--fmu", str(folder)]

    def ref(element: str, name: str) -> tuple[str, str]:
        v = variables[element][name]
        return _TYPE[v.type], f"{index[element]}.{v.valueReference}"

    for c in CONNECTIONS:
        typ, src = ref(c.source, c.source_var)
        args += ["--connect", f"{typ}:{src}>{ref(c.target, c.target_var)[1]}"]
    for column, element in COLUMN_SOURCES.items():
        typ, src = ref(element, column)
        args += ["--record", f"{typ}:{src}={column}"]
    return args + ["--steps", str(steps), "--dt", repr(dt), "--out", str(out)]


def run_loop(exe: Path, fmu_dirs: dict[str, Path], steps: int, dt: float, out: Path) -> subprocess.CompletedProcess:
    """Run the C loop master with an empty environment (``orchestrator.hosts.empty_environment``: ``env -i`` keeping
    only PATH and the CPU-feature settings of this machine)."""
    return subprocess.run([*empty_environment(), str(exe), *loop_arguments(fmu_dirs, steps, dt, out)],
                          capture_output=True, text=True, timeout=1800)

"""The C loop master ``tests/host/fmi2_loop.c``: compiled once, its command line built from the loop's wiring
(``fmu_src.interface``) and the FMUs' own model descriptions, so that it runs any three FMUs with the product's
variable names (the pythonfmu FMUs, or native ones), with parameters set by name (``--set``), and its figures read
back from its standard output (``loop_figures``)."""
from __future__ import annotations

import os
import subprocess
from pathlib import Path

import pytest
from fmpy import read_model_description

from orchestrator.check.hosts import compile_command, compiler, empty_environment
from fmu_src.interface import COMMANDS, CONNECTIONS, DIAGNOSTIC_NAMES, ELEMENTS, POSE, REFERENCE, SEQUENTIAL_ORDER

SOURCE = Path(__file__).resolve().parent / "host" / "fmi2_loop.c"
_TYPE = {"Real": "r", "Integer": "i", "Boolean": "b", "String": "s"}
#: result column -> element that outputs it (the column order of orchestrator.results.COLUMNS)
COLUMN_SOURCES = {**{n: "plant" for n in POSE}, **{n: "reference" for n in REFERENCE},
                  **{n: "controller" for n in (*COMMANDS, *DIAGNOSTIC_NAMES)}}


def compile_loop(folder: Path) -> Path:
    """Compile the C loop master with ``$CC`` or ``cc`` and the hosts' helper
    (``orchestrator.check.hosts.compile_command``), ``-Wall -Wextra`` warning-free; fail the test otherwise."""
    cc = compiler()
    if cc is None:
        pytest.fail(f"no C compiler: {os.environ.get('CC') or 'cc'!r} not found (set CC); the C loop master cannot "
                    "run")
    exe = folder / "fmi2_loop"
    proc = subprocess.run(compile_command(cc, SOURCE, exe), capture_output=True, text=True)
    if proc.returncode != 0 or proc.stderr:
        pytest.fail(f"compiling {SOURCE.name} failed or warned:\n{proc.stderr}")
    return exe


def _value(typ: str, value) -> str:
    """A value as ``--set`` reads it: a Real exactly (repr), an Integer, a Boolean as 0 / 1, a String as is."""
    if typ == "r":
        return repr(float(value))
    if typ == "s":
        return str(value)
    if typ == "b":
        return "1" if value else "0"
    return str(int(value))


def loop_arguments(fmu_dirs: dict[str, Path], steps: int, dt: float, out: Path,
                   settings: dict[str, dict] | None = None, columns=None) -> list[str]:
    """The command line of the C loop master for the extracted FMUs ``fmu_dirs`` ({model name: folder}):
    the FMUs in the sequential order, ``settings`` ({model name: {variable name: value}}, the layout of
    ``fmu_src.fmi.package.start_values``) as ``--set`` options, the loop's connections and the result columns
    ``columns`` (default: every one, ``COLUMN_SOURCES``), by value reference.  A variable the FMU does not have
    raises KeyError."""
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

    element_of = {model: element for element, model in ELEMENTS.items()}
    for model, values in (settings or {}).items():
        for name, value in values.items():
            typ, port = ref(element_of[model], name)
            args += ["--set", f"{typ}:{port}={_value(typ, value)}"]
    for c in CONNECTIONS:
        typ, src = ref(c.source, c.source_var)
        args += ["--connect", f"{typ}:{src}>{ref(c.target, c.target_var)[1]}"]
    for column in COLUMN_SOURCES if columns is None else columns:
        typ, src = ref(COLUMN_SOURCES[column], column)
        args += ["--record", f"{typ}:{src}={column}"]
    return args + ["--steps", str(steps), "--dt", repr(dt), "--out", str(out)]


def run_loop(exe: Path, fmu_dirs: dict[str, Path], steps: int, dt: float, out: Path,
             settings: dict[str, dict] | None = None, wrapper: tuple[str, ...] = (),
             columns=None) -> subprocess.CompletedProcess:
    """Run the C loop master with an empty environment (``orchestrator.check.hosts.empty_environment``: ``env -i``
    keeping only PATH and the CPU-feature settings of this machine); ``settings`` and ``columns`` as in
    ``loop_arguments``; ``wrapper`` is a command that runs it (e.g. ``("chrt", "--fifo", "50")``)."""
    return subprocess.run([*empty_environment(), *wrapper, str(exe),
                           *loop_arguments(fmu_dirs, steps, dt, out, settings, columns)],
                          capture_output=True, text=True, timeout=1800)


def loop_figures(stdout: str) -> dict[str, float]:
    """The figures the C loop master prints (``STEPS``, ``WALL_S``, ``WORST_STEP_S``, ``WORST_STEP_AT``) by name."""
    figures = {}
    for line in stdout.splitlines():
        key, _, value = line.partition(" ")
        if key in ("STEPS", "WALL_S", "WORST_STEP_S", "WORST_STEP_AT"):
            figures[key] = float(value)
    return figures


#: runs a command under the real-time scheduler SCHED_FIFO, priority 50 (util-linux ``chrt``)
FIFO = ("chrt", "--fifo", "50")


def fifo_wrapper() -> tuple[str, ...] | None:
    """``FIFO`` as a ``run_loop`` wrapper when this user may use it here (root, or CAP_SYS_NICE), else None: a
    process under SCHED_FIFO is not preempted by ordinary processes, so its worst step shows its own work rather
    than the machine's other load."""
    try:
        ok = subprocess.run([*FIFO, "true"], capture_output=True).returncode == 0
    except OSError:
        ok = False
    return FIFO if ok else None

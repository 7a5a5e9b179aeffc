"""The host checks of ``unicycle-cosim check --hosts``: the FMU in a C host and in libcosim must give the outputs
of the fmpy short run (``orchestrator.check.runs``: 10 steps of 1 ms from t = 0, inputs at their start values).

The C host ``check_host.c`` is built on the host helper ``fmi_host.c`` / ``fmi_host.h`` beside it (loading an
extracted FMU, its functions, the callbacks, the checked calls), which the C hosts of the tests and benchmarks
share: ``compile_command`` is how every one of them is compiled."""

from __future__ import annotations

import importlib.util
import json
import math
import os
import shutil
import signal
import subprocess
import sys
import zipfile
from pathlib import Path

from .outcome import FAIL, PASS, SKIP, Outcome

STEPS, STEP = 10, 1e-3
HERE = Path(__file__).resolve().parent
#: the C host of the check
SOURCE = HERE / "check_host.c"
#: the helper every C host is compiled with (``compile_command``); its header ``fmi_host.h`` is in the same folder
HELPER = HERE / "fmi_host.c"
#: what a host started with an empty environment keeps: the settings that choose which CPU features this machine's
#: libm (glibc's tunables), numpy and OpenBLAS use, so that the host computes as the process comparing with it does
#: (a dropped ``GLIBC_TUNABLES`` is another libm variant: another machine), not the user's session
CPU_FEATURE_VARIABLES = ("GLIBC_TUNABLES", "NPY_DISABLE_CPU_FEATURES", "OPENBLAS_CORETYPE")


def compiler() -> str | None:
    """The C compiler of the hosts, ``$CC`` or ``cc`` found on ``PATH``; None when there is none."""
    return shutil.which(os.environ.get("CC") or "cc")


def compile_command(cc: str, source: str | os.PathLike, exe: str | os.PathLike) -> list[str]:
    """The command that compiles the C host ``source`` with the helper (``HELPER``) into ``exe``, warning-free
    under ``-Wall -Wextra`` (a host whose compiler prints anything has a defect to fix)."""
    return [cc, "-O2", "-Wall", "-Wextra", f"-I{HERE}", "-o", str(exe), str(source), str(HELPER), "-ldl"]


def empty_environment() -> list[str]:
    """The command prefix that starts a program as a non-Python tool would: ``env -i PATH=/usr/bin:/bin`` and the
    ``CPU_FEATURE_VARIABLES`` that are set here."""
    kept = [f"{name}={os.environ[name]}" for name in CPU_FEATURE_VARIABLES if name in os.environ]
    return ["env", "-i", "PATH=/usr/bin:/bin", *kept]
_TYPE = {"Real": "r", "Integer": "i", "Boolean": "b"}
#: the child's program of the libcosimpy check: ``python -c _LIBCOSIM FMU RESULT_JSON STEPS H`` writes the outputs
#: after the steps, {name: value}
_LIBCOSIM = """\
import json, sys
from libcosimpy.CosimEnums import CosimVariableType
from libcosimpy.CosimExecution import CosimExecution
from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
from libcosimpy.CosimObserver import CosimObserver
from libcosimpy.CosimSlave import CosimLocalSlave

log_output_level(CosimLogLevel.ERROR)
steps, h = int(sys.argv[3]), float(sys.argv[4])
execution = CosimExecution.from_step_size(step_size=round(h * 1e9))
index = execution.add_local_slave(CosimLocalSlave(fmu_path=sys.argv[1], instance_name="check"))
observer = CosimObserver.create_last_value()
execution.add_observer(observer)
if not execution.step(steps):
    raise SystemExit("libcosim could not step the FMU")
read = {CosimVariableType.REAL.value: observer.last_real_values,
        CosimVariableType.INTEGER.value: observer.last_integer_values,
        CosimVariableType.BOOLEAN.value: observer.last_boolean_values}
out = {}
for v in execution.slave_variables(index):
    if v.type in read:
        out[v.name.decode()] = float(read[v.type](index, [v.reference])[0])
json.dump(out, open(sys.argv[2], "w"))
"""


def _compare(host: str, got: dict, expected: dict, rtol: float) -> Outcome:
    """PASS when every output of the fmpy short run is there and equal to ``rtol``; else FAIL naming them."""
    missing = [n for n in expected if n not in got]
    if missing:
        return Outcome(FAIL, [f"{host}: no value for output(s) {', '.join(missing[:5])}"])
    bad = [f"{n} {got[n]!r} != {x!r}" for n, x in expected.items()
           if not (got[n] == x or math.isclose(got[n], x, rel_tol=rtol, abs_tol=1e-300)
                   or (math.isnan(got[n]) and math.isnan(x)))]
    if bad:
        return Outcome(FAIL, [f"{host}: after {STEPS} steps the outputs differ from fmpy's: {', '.join(bad[:3])}"])
    return Outcome(PASS)


def _ended(host: str, proc: subprocess.CompletedProcess) -> str:
    if proc.returncode < 0:
        return f"{host}: crashed ({signal.strsignal(-proc.returncode) or f'signal {-proc.returncode}'})"
    said = proc.stderr.decode(errors="replace").strip().splitlines()[-1:]
    return f"{host}: ended with exit status {proc.returncode}{': ' if said else ''}{''.join(said)}"


def c_host(fmu_dir: Path, md, expected: dict, scratch: Path, timeout: float) -> Outcome:
    """The FMU in ``check_host.c`` (module docstring of ``orchestrator.check.compliance``), stopped after
    ``timeout`` seconds."""
    cc = compiler()
    if cc is None:
        return Outcome(SKIP, ["not run: no C compiler (cc, or $CC) to build the C host"])
    exe = scratch / "check_host"
    proc = subprocess.run(compile_command(cc, SOURCE, exe), capture_output=True)
    if proc.returncode:
        return Outcome(SKIP, [f"not run: the C host did not compile: {proc.stderr.decode(errors='replace')}"])
    outputs = [v for v in md.modelVariables if v.causality == "output" and v.type in _TYPE]
    args = [f"{_TYPE[v.type]}:{v.valueReference}" for v in outputs]
    try:
        proc = subprocess.run([*empty_environment(), str(exe), str(fmu_dir.resolve()), str(STEPS), repr(STEP), *args],
                              capture_output=True, timeout=timeout, cwd=scratch)
    except subprocess.TimeoutExpired:
        return Outcome(FAIL, [f"C host: did not end within {timeout:g} s and was stopped"])
    lines = proc.stdout.decode(errors="replace").splitlines()
    if proc.returncode or "DONE" not in lines:
        return Outcome(FAIL, [_ended("C host", proc).replace(f"{fmu_dir.resolve()}/", "")])
    values = next(line for line in lines if line.startswith("VALUES")).split()[1:]
    return _compare("C host", {v.name: float(x) for v, x in zip(outputs, values)}, expected, 1e-12)


def libcosim(fmu_dir: Path, expected: dict, scratch: Path, timeout: float) -> Outcome:
    """The FMU in libcosim (libcosimpy), in a child process stopped after ``timeout`` seconds."""
    if importlib.util.find_spec("libcosimpy") is None:
        return Outcome(SKIP, ["not run: libcosimpy is not installed"])
    archive = scratch / "for-libcosim.fmu"  # libcosim loads archives: the unpacked parts, zipped again
    with zipfile.ZipFile(archive, "w") as zf:
        for p in sorted(fmu_dir.rglob("*")):
            if p.is_file() and (p.name == "modelDescription.xml" or p.relative_to(fmu_dir).parts[0] in
                                ("resources", "binaries")):
                zf.write(p, p.relative_to(fmu_dir).as_posix())
    result = scratch / "libcosim.json"
    try:
        proc = subprocess.run([sys.executable, "-c", _LIBCOSIM, str(archive), str(result), str(STEPS), repr(STEP)],
                              capture_output=True, timeout=timeout, cwd=scratch)
    except subprocess.TimeoutExpired:
        return Outcome(FAIL, [f"libcosimpy: did not end within {timeout:g} s and was stopped"])
    if proc.returncode or not result.is_file():
        return Outcome(FAIL, [_ended("libcosimpy", proc)])
    # libcosim's time is integer nanoseconds, converted to seconds its own way: equal to rounding
    return _compare("libcosimpy", json.loads(result.read_text()), expected, 1e-9)

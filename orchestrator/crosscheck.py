"""``unicycle-cosim build --cross-check DIR``: fmi-cross-check artifacts of the built FMUs.

The layout of the modelica/fmi-cross-check repository: ``DIR/fmus/2.0/cs/linux64/unicycle-cosim/<version>/<Model>/``
holding, for each FMU (the three of the loop and the container ``UnicycleLoop``):

* ``<Model>.fmu``;
* ``<Model>_in.csv`` (FMUs with inputs): the inputs the FMU gets in the orchestrator's Gauss-Seidel run of the
  scenario, at every 1 ms communication point (the value set before the step from that time);
* ``<Model>_ref.csv``: the FMU's outputs (all but the measured ``mpc_solve_time``, a wall time) every 10 ms, from
  the FMU driven with those inputs by the orchestrator's own ctypes master (``orchestrator.cosim.Slave``): the
  value at t is the output after the step that ends at t (row 0: after initialisation);
* ``<Model>_ref.opt``: start 0, stop ``STOP_TIME`` (4 s: the MPC phase and the switch to state feedback at
  3.6 s; the repository's 1 MB limit on a CSV rules out 40 s of 1 ms inputs), step 1 ms, RelTol 1e-4;
* ``ReadMe.txt``: how the files were made;
* ``passed``: only where our own replay validated (in a child process): fmpy's ``simulate_fmu`` from ``_in.csv``
  checked against ``_ref.csv`` with fmpy's cross-check validation (``fmpy.cross_check.validate_result``), and the
  folder passes fmpy's checks of a vendor repository (``validate_test_fmu``: file sizes, the description, the CSVs,
  the options).

The folder is written through ``fmu_src.outputs.Staged``: a folder the tool did not write is never replaced.
"""

from __future__ import annotations

import shutil
from importlib.metadata import version
from pathlib import Path

import numpy as np

from fmu_src.outputs import Staged
from fmu_src.interface import MODELS

TOOL = "unicycle-cosim"
STOP_TIME, STEP, OUTPUT_INTERVAL, REL_TOL = 4.0, 1e-3, 1e-2, 1e-4
#: model -> its inputs (the interface table's, in value-reference order), taken from the closed-loop run's columns;
#: the loop FMU has none
INPUTS = {**{name: tuple(v.name for v in model.variables if v.causality == "input") for name, model in MODELS.items()},
          "UnicycleLoop": ()}
#: outputs left out of the reference (measured wall time)
MEASURED = ("mpc_solve_time",)
_TYPES = ("Real", "Integer", "Boolean")


def model_dir(root: str | Path, model: str) -> Path:
    """``root/fmus/2.0/cs/linux64/unicycle-cosim/<version>/<model>``."""
    return Path(root) / "fmus" / "2.0" / "cs" / "linux64" / TOOL / version(TOOL) / model


def write_cross_check(scenario, variant: str, fmu_dir: str | Path, out: str | Path,
                      kind: str = "python") -> dict[str, bool]:
    """Write the artifacts of the FMUs in ``fmu_dir`` (built for ``scenario``, ``variant``, of ``kind``; the
    container only where the build made one) into the folder ``out``; return {model: whether our replay validated
    (``passed`` written)}."""
    from orchestrator import cosim

    fmu_dir = Path(fmu_dir)
    verdicts = {}
    with Staged(out, "cross-check folder") as tmp:  # a refused folder is refused before the run
        signals, _ = cosim.simulate(scenario, variant, STOP_TIME, STEP, master="gauss-seidel", fmu_dir=fmu_dir,
                                    kind=kind)
        for model, names in INPUTS.items():
            if not (fmu_dir / f"{model}.fmu").is_file():
                continue
            folder = model_dir(tmp, model)
            folder.mkdir(parents=True)
            fmu = shutil.copy2(fmu_dir / f"{model}.fmu", folder / f"{model}.fmu")
            inputs = None
            if names:
                inputs = np.zeros(len(signals), dtype=[("time", float), *((n, float) for n in names)])
                for n in ("time", *names):
                    inputs[n] = signals[n]
                _write_csv(folder / f"{model}_in.csv", inputs)
            reference = _reference(Path(fmu), inputs, folder.parent / f".{model}-work")
            _write_csv(folder / f"{model}_ref.csv", reference)
            (folder / f"{model}_ref.opt").write_text(f"StartTime, 0.0\nStopTime, {STOP_TIME!r}\n"
                                                     f"StepSize, {STEP!r}\nRelTol, {REL_TOL!r}\n")
            (folder / "ReadMe.txt").write_text(_readme(model, scenario, variant, bool(names)))
            problems = replay_problems(folder)
            verdicts[model] = not problems
            if not problems:
                (folder / "passed").write_text("")
    return verdicts


def _reference(fmu: Path, inputs, workdir: Path) -> np.ndarray:
    """The outputs of ``fmu`` driven by ``inputs`` (one row per step, or None) in the orchestrator's master."""
    from orchestrator.cosim import Slave

    workdir.mkdir()
    slave = Slave(fmu, "reference", workdir)
    try:
        slave.start(0.0)
        outputs = [v.name for v in slave.md.modelVariables
                   if v.causality == "output" and v.type in _TYPES and v.name not in MEASURED]
        out_port = slave.port(outputs, "out")
        in_port = slave.port(inputs.dtype.names[1:], "in") if inputs is not None else None
        for p in (out_port, in_port):
            if p is not None:
                p.bind()
        n, every = round(STOP_TIME / STEP), round(OUTPUT_INTERVAL / STEP)
        rows = [(0.0, *out_port.get())]
        for k in range(n):
            if in_port is not None:
                in_port.set(list(inputs[k])[1:])
            slave.step(k * STEP, STEP)
            if (k + 1) % every == 0:
                rows.append(((k + 1) * STEP, *out_port.get()))
    finally:
        slave.close()
        shutil.rmtree(workdir)
    return np.array(rows, dtype=[("time", float), *((n, float) for n in outputs)])


def replay_problems(folder: str | Path) -> list[str]:
    """Our replay of the artifact folder (``_replay``) in a child process, so that an FMU that crashes fails its
    own replay only; the problems found."""
    import json
    import subprocess
    import sys

    proc = subprocess.run([sys.executable, "-m", "orchestrator.crosscheck", str(folder)], capture_output=True,
                          text=True, timeout=1800)
    if proc.returncode:
        said = proc.stderr.strip().splitlines()[-1:] or [f"exit status {proc.returncode}"]
        return [f"the replay in fmpy ended with exit status {proc.returncode}: {said[0]}"]
    return json.loads(proc.stdout.strip().splitlines()[-1])


def _replay(folder: str | Path) -> list[str]:
    """fmpy's vendor-repository checks of ``folder``, then ``simulate_fmu`` from ``_in.csv`` validated against
    ``_ref.csv`` with fmpy's cross-check validation; the problems found."""
    from fmpy import simulate_fmu
    from fmpy.cross_check import validate_result
    from fmpy.cross_check.validate_vendor_repo import validate_test_fmu
    from fmpy.util import read_csv, read_ref_opt_file

    folder = Path(folder)
    model = folder.name
    problems = list(validate_test_fmu(str(folder)))
    if problems:
        return problems
    opts = read_ref_opt_file(str(folder / f"{model}_ref.opt"))
    inputs = folder / f"{model}_in.csv"
    reference = read_csv(str(folder / f"{model}_ref.csv"))
    result = simulate_fmu(str(folder / f"{model}.fmu"), start_time=opts["StartTime"], stop_time=opts["StopTime"],
                          step_size=opts["StepSize"], output_interval=opts["StepSize"],  # fmpy's CS step
                          input=read_csv(str(inputs)) if inputs.is_file() else None,
                          output=list(reference.dtype.names[1:]))
    problem = validate_result(result, reference, opts["StartTime"], opts["StopTime"])
    return [problem] if problem else []


def _write_csv(path: Path, table: np.ndarray) -> None:
    """The cross-check CSV format: quoted names, the time first, numbers with 17 significant digits."""
    with open(path, "w") as fh:
        fh.write(",".join(f'"{n}"' for n in table.dtype.names) + "\n")
        for row in table.tolist():
            fh.write(",".join(f"{x:.17g}" for x in row) + "\n")


def _readme(model: str, scenario, variant: str, has_inputs: bool) -> str:
    source = ("the inputs of _in.csv (the Gauss-Seidel closed loop's, at every 1 ms step)" if has_inputs
              else "no inputs")
    return (f"{model}: FMI 2.0 co-simulation FMU (linux64) exported by {TOOL} {version(TOOL)} for the scenario "
            f"'{scenario.name}', controller variant '{variant}'.\n"
            f"{model}_ref.csv: the FMU's outputs every {OUTPUT_INTERVAL:g} s over [0, {STOP_TIME:g}] s with "
            f"{source}, stepped at {STEP:g} s by {TOOL}'s own master; mpc_solve_time (a measured wall time) is "
            "left out.\n"
            "The FMU needs the CPython 3.11 installation that built it (see the project's docs/other-tools.md, 'What the "
            "target machine needs').\n")


if __name__ == "__main__":
    import json
    import sys

    print(json.dumps(_replay(sys.argv[1])))

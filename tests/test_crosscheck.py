"""``build --cross-check DIR`` (``orchestrator.crosscheck``): the fmi-cross-check layout, and each FMU replayed
from its ``_in.csv`` in fmpy and validated against its ``_ref.csv`` with fmpy's cross-check validation."""
from __future__ import annotations

import json
import shutil
import subprocess
import sys

import pytest
from fmpy.util import read_ref_opt_file

from fmu_src.outputs import MARKER, OutputError
from orchestrator.crosscheck import INPUTS, STEP, STOP_TIME, model_dir, replay_problems, write_cross_check

MODELS = tuple(INPUTS)


@pytest.fixture(scope="module")
def artifacts(tmp_path_factory, scenario, product_fmu_dir):
    out = tmp_path_factory.mktemp("xc") / "cross-check"
    verdicts = write_cross_check(scenario, "corrected", product_fmu_dir, out)
    return out, verdicts


def test_layout(artifacts, product_fmu_dir):
    out, verdicts = artifacts
    assert verdicts == {m: True for m in MODELS}
    assert (out / MARKER).is_file()
    for model in MODELS:
        folder = model_dir(out, model)
        assert folder.relative_to(out).parts[:6] == ("fmus", "2.0", "cs", "linux64", "unicycle-cosim", "0.1.0")
        expected = {f"{model}.fmu", f"{model}_ref.csv", f"{model}_ref.opt", "ReadMe.txt", "passed"}
        if INPUTS[model]:
            expected.add(f"{model}_in.csv")
        assert {p.name for p in folder.iterdir()} == expected
        assert (folder / f"{model}.fmu").read_bytes() == (product_fmu_dir / f"{model}.fmu").read_bytes()
        assert read_ref_opt_file(str(folder / f"{model}_ref.opt")) == {
            "StartTime": 0.0, "StopTime": STOP_TIME, "StepSize": STEP, "RelTol": 1e-4}


#: the test's own replay, in a child process (several pythonfmu FMUs and the container loaded and freed one after
#: another in one pytest process crashed once): ``python -c REPLAY FOLDER`` prints fmpy's verdict and the largest
#: difference of each reference column
REPLAY = """\
import json, sys
from pathlib import Path
import numpy as np
from fmpy import simulate_fmu
from fmpy.cross_check import validate_result
from fmpy.util import read_csv, read_ref_opt_file

folder = Path(sys.argv[1])
model = folder.name
opts = read_ref_opt_file(str(folder / f"{model}_ref.opt"))
reference = read_csv(str(folder / f"{model}_ref.csv"))
inputs = folder / f"{model}_in.csv"
result = simulate_fmu(str(folder / f"{model}.fmu"), stop_time=opts["StopTime"], step_size=opts["StepSize"],
                      output_interval=opts["StepSize"], input=read_csv(str(inputs)) if inputs.is_file() else None,
                      output=list(reference.dtype.names[1:]))
rows = np.searchsorted(result["time"], reference["time"] - opts["StepSize"] / 2)
print(json.dumps({"problem": validate_result(result, reference, opts["StartTime"], opts["StopTime"]),
                  "time": float(np.max(np.abs(result["time"][rows] - reference["time"]))),
                  "diff": {n: float(np.max(np.abs(result[n][rows].astype(float) - reference[n])))
                           for n in reference.dtype.names[1:]}}))
"""


@pytest.mark.parametrize("model", MODELS)
def test_replay_from_the_input_file_validates(artifacts, model):
    """fmpy replays the FMU from ``_in.csv``; fmpy's cross-check validation accepts it, and (far stricter) it
    equals the reference to 1e-9 at every reference row (the controller's MPC turns the last-bit differences of
    fmpy's communication times into up to 5e-12 in v)."""
    proc = subprocess.run([sys.executable, "-c", REPLAY, str(model_dir(artifacts[0], model))], capture_output=True,
                          text=True, timeout=1800)
    assert proc.returncode == 0, proc.stderr[-2000:]
    got = json.loads(proc.stdout.strip().splitlines()[-1])
    assert got["problem"] is None and got["time"] < 1e-9
    assert max(got["diff"].values()) <= 1e-9, got["diff"]
    assert "mpc_solve_time" not in got["diff"]  # a measured wall time is no reference


def test_a_wrong_reference_does_not_validate(artifacts, tmp_path):
    """The validation can fail: a reference whose pose is shifted by 0.5 m is outside fmpy's band."""
    folder = model_dir(tmp_path, "UnicyclePlant")  # fmpy reads the FMI version and type from the layout
    shutil.copytree(model_dir(artifacts[0], "UnicyclePlant"), folder)
    ref = folder / "UnicyclePlant_ref.csv"
    lines = ref.read_text().splitlines()
    header = lines[0].split(",")
    at = header.index('"x"')
    shifted = [lines[0]] + [",".join(str(float(c) + 0.5) if i == at else c for i, c in enumerate(line.split(",")))
                            for line in lines[1:]]
    ref.write_text("\n".join(shifted) + "\n")
    assert replay_problems(folder) == ['More than 10% of the samples outside epsilon band for variable "x"']


def test_a_folder_the_tool_did_not_write_is_refused(scenario, product_fmu_dir, tmp_path):
    out = tmp_path / "mine"
    out.mkdir()
    (out / "notes.txt").write_text("keep me\n")
    with pytest.raises(OutputError):
        write_cross_check(scenario, "corrected", product_fmu_dir, out)
    assert [p.name for p in out.iterdir()] == ["notes.txt"]

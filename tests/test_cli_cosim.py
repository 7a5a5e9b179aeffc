"""The ``unicycle-cosim`` command line with the FMU co-simulation: exit codes, messages and result folders.

Short runs (--stop-time 2).  Most calls go through ``orchestrator.cli.main`` in-process; the exit status and
stderr a user sees are also checked through the installed entry point in a subprocess.
"""
from __future__ import annotations

import json
import random
import re
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

from fmu_src.fmi.package import STAMP, build_all, ensure_built, fmu_digests, is_current
from fmu_src.outputs import MARKER, marker_text
from fmu_src.scenario import Scenario
from fmu_src.systems.write import FILES as SYSTEM_FILES
from orchestrator import cli
from orchestrator.campaign import toml_text

EXE = Path(sys.executable).parent / "unicycle-cosim"
NAMES = ("UnicycleReference.fmu", "UnicycleController.fmu", "UnicyclePlant.fmu")
#: accepted by the validator but violated: start 5 cm inside a 1.05 m workspace, heading away from the reference
TIGHT = {"name": "tight", "workspace": {"x": [-1.05, 1.05], "y": [-1.05, 1.05]},
         "initial": {"pose": [1.0, 1.0, -1.5]}}


# ----------------------------------------------------------------------------------------------- helpers
def main(capsys, *argv):
    """Run the CLI in-process; return (exit status, stdout, stderr)."""
    try:
        code = cli.main([str(a) for a in argv])
    except SystemExit as exc:  # argparse
        code = exc.code
    out, err = capsys.readouterr()
    return code, out, err


def visible_lines(err: str) -> list[str]:
    """stderr as a terminal shows it (the text after each line's last carriage return), without progress bars."""
    lines = [seg.split("\r")[-1].rstrip() for seg in err.split("\n")]
    return [ln for ln in lines if ln.strip() and "%|" not in ln]


def shell(*argv) -> subprocess.CompletedProcess:
    return subprocess.run([str(EXE), *map(str, argv)], capture_output=True, text=True, timeout=300)


def assert_no_results(out: Path) -> None:
    """Neither the results folder nor a partial one exists."""
    assert not out.exists(), sorted(p.name for p in out.iterdir())
    assert not list(out.parent.glob(f".{out.name}.partial-*"))


def corrupt_bytes() -> bytes:
    return random.Random(99).randbytes(4096)


def vouch_for(folder: Path) -> None:
    """Make the build stamp in ``folder`` record the FMU files as they are now (a forged stamp: a real build never
    records a corrupt FMU), so that a run loads them instead of rebuilding them."""
    stamp = json.loads((folder / STAMP).read_text())
    stamp["fmus"] = fmu_digests(folder)
    (folder / STAMP).write_text(json.dumps(stamp))


# ----------------------------------------------------------------------------------------------- fixtures
@pytest.fixture(scope="module")
def paper(scenario) -> Scenario:
    return scenario


@pytest.fixture(scope="module")
def built(product_fmu_dir) -> Path:
    """The paper scenario's FMUs, built once."""
    return product_fmu_dir


@pytest.fixture(scope="module")
def tight(tmp_path_factory, paper) -> Path:
    """The tight scenario as a TOML file (its FMUs are built on first use by ``run``)."""
    path = tmp_path_factory.mktemp("scenario") / "tight.toml"
    path.write_text(toml_text(paper.replace(**TIGHT).to_dict()))
    return path


#: the corrected variant keeps the tight scenario; the paper variant (its equations, frozen) leaves it within 0.5 s,
#: which makes it a deterministic constraint violation for the orchestrator's checks
VIOLATING = "paper"


@pytest.fixture(scope="module")
def tight_fmus(tmp_path_factory, tight) -> Path:
    out = tmp_path_factory.mktemp("fmus_tight")
    build_all(Scenario.from_toml(tight), VIOLATING, out)
    return out


@pytest.fixture
def corrupt_dir(built, paper, tmp_path) -> Path:
    """A folder the tool wrote (marker) with real reference and controller FMUs, a corrupt UnicyclePlant.fmu and a
    build stamp forged to vouch for it (``vouch_for``), so that ``run`` loads the corrupt FMU."""
    d = tmp_path / "corrupt-fmus"
    d.mkdir()
    ensure_built(paper, "corrected", built)  # refresh the stamp if the sources changed meanwhile
    for name in (MARKER, STAMP, *NAMES[:2]):
        shutil.copy2(built / name, d / name)
    (d / "UnicyclePlant.fmu").write_bytes(corrupt_bytes())
    assert not is_current(paper, "corrected", d)  # the real stamp's SHA-256 does not match
    vouch_for(d)
    assert is_current(paper, "corrected", d)
    return d


def test_to_toml_round_trip(tight):
    assert Scenario.from_toml(tight).to_dict() == Scenario.preset("paper").replace(**TIGHT).to_dict()


# ----------------------------------------------------------------------------------------------- run
def test_run_ok(capsys, built, tmp_path):
    out = tmp_path / "res"
    code, stdout, err = main(capsys, "run", "--stop-time", 2, "--fmu-dir", built, "--out", out)
    assert code == 0, err
    summary = json.loads((out / "summary.json").read_text())
    assert summary["engine"] == "fmpy" and summary["master"] == "gauss-seidel" and summary["samples"] == 2001
    assert summary["constraints"]["satisfied"] is True
    assert "constraint violated" not in err
    assert "engine fmpy (gauss-seidel)" in stdout and f"results in {out}/" in stdout


def test_tight_scenario_is_kept_by_the_corrected_variant(capsys, tight, tmp_path):
    code, _, err = main(capsys, "run", "--in-process", "--scenario", tight, "--stop-time", 2, "--out",
                        tmp_path / "res", "--quiet")
    assert code == 0 and "constraint violated" not in err


def test_run_violation_exits_3(tight, tight_fmus, tmp_path):
    out = tmp_path / "res"
    proc = shell("run", "--scenario", tight, "--variant", VIOLATING, "--stop-time", 2, "--fmu-dir", tight_fmus,
                 "--out", out, "--quiet")
    assert proc.returncode == 3, proc.stderr
    c = json.loads((out / "summary.json").read_text())["constraints"]
    assert c["satisfied"] is False
    assert c["x"]["violations"] > 0 and 0.0 < c["x"]["first_violation_time"] < 2.0 and c["x"]["max_violation"] > 0
    assert max(-c["x"]["min"], c["x"]["max"]) > 1.05
    broken = [k for k in ("x", "y", "v", "omega") if c[k]["violations"]]
    lines = proc.stderr.strip().splitlines()
    assert lines == ["unicycle-cosim: constraint violated: " + "; ".join(
        f"{k} ({c[k]['violations']} samples, first at t = {c[k]['first_violation_time']:.3f} s, by up to "
        f"{c[k]['max_violation']:.4g})" for k in broken)], lines
    assert proc.stdout == ""
    assert {"results.csv", "summary.json", "design.json"} <= {p.name for p in out.iterdir()}


def test_allow_violations_exits_0_and_still_reports(capsys, tight, tight_fmus, tmp_path):
    out = tmp_path / "res"
    code, stdout, err = main(capsys, "run", "--scenario", tight, "--variant", VIOLATING, "--stop-time", 2,
                             "--fmu-dir", tight_fmus, "--out", out, "--allow-violations")
    assert code == 0
    summary = json.loads((out / "summary.json").read_text())
    c = summary["constraints"]
    assert c["satisfied"] is False and c["x"]["violations"] > 0 and c["x"]["first_violation_time"] is not None
    assert "unicycle-cosim: constraint violated: x (" in err
    assert "constraints VIOLATED" in stdout


def test_tight_scenario_is_violated_in_process_too(capsys, tight, tmp_path):
    out = tmp_path / "res"
    code, _, err = main(capsys, "run", "--in-process", "--scenario", tight, "--variant", VIOLATING, "--stop-time", 2,
                        "--out", out, "--quiet")
    assert code == 3 and "constraint violated: x (" in err


# ----------------------------------------------------------------------------------------------- bad input
def _bad_scenarios(paper):
    good = toml_text(paper.to_dict())
    assert 'd_max = 0.6' in good
    return {
        "bad-toml": (good.replace("[ismc]", "[ismc"), "not valid TOML"),
        "unknown-key": (good.replace("gamma = 0.5", "gamma = 0.5\ncolour = 1"), "ismc: unknown key(s) 'colour'"),
        "d-max": (good.replace("d_max = 0.6", "d_max = 1.5"), "perturbations.d_max: must satisfy 0 < d_max < 1"),
    }


@pytest.mark.parametrize("case", ["bad-toml", "unknown-key", "d-max"])
def test_malformed_scenario_exits_2(capsys, paper, built, tmp_path, case):
    text, expected = _bad_scenarios(paper)[case]
    path = tmp_path / f"{case}.toml"
    path.write_text(text)
    out = tmp_path / "res"
    code, stdout, err = main(capsys, "run", "--scenario", path, "--stop-time", 2, "--fmu-dir", built, "--out", out)
    assert code == 2
    assert err.startswith("unicycle-cosim: error: bad scenario: ") and expected in err, err
    if case == "bad-toml":
        assert str(path) in err
    assert len(err.strip().splitlines()) == 1
    assert_no_results(out)


def test_malformed_scenario_exits_2_from_the_shell(paper, built, tmp_path):
    path = tmp_path / "d-max.toml"
    path.write_text(_bad_scenarios(paper)["d-max"][0])
    proc = shell("run", "--scenario", path, "--stop-time", 2, "--fmu-dir", built, "--out", tmp_path / "res")
    assert proc.returncode == 2
    assert "perturbations.d_max" in proc.stderr


@pytest.mark.parametrize("args, expected", [
    (("--step", -1), "step_size: must be > 0"),
    (("--stop-time", 0), "stop_time: must be > 0"),
    (("--step", 5), "step_size: must not exceed stop_time"),
    (("--step", 0.1), "mpc.application_time: h must be >= step_size"),
    (("--master", "newton"), "invalid choice"),
    (("--variant", "nope"), "invalid choice"),
    (("--stop-time", "soon"), "invalid float value"),
    (("--scenario", "no-such-preset"), "unknown scenario preset 'no-such-preset'"),
])
def test_bad_arguments_exit_2(capsys, built, tmp_path, args, expected):
    out = tmp_path / "res"
    argv = ["run", "--fmu-dir", built, "--out", out, "--quiet", *args]
    if "--stop-time" not in args:
        argv += ["--stop-time", 2]
    code, _, err = main(capsys, *argv)
    assert code == 2
    assert expected in err, err
    assert_no_results(out)


# ----------------------------------------------------------------------------------------------- FMU errors
def test_corrupt_fmu_exits_1_with_one_line(corrupt_dir, tmp_path):
    out = tmp_path / "res"
    proc = shell("run", "--stop-time", 2, "--fmu-dir", corrupt_dir, "--out", out, "--quiet")
    assert proc.returncode == 1
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr
    assert lines[0].startswith("unicycle-cosim: error: FMUError: plant: cannot read "), lines[0]
    assert str(corrupt_dir / "UnicyclePlant.fmu") in lines[0]
    assert (corrupt_dir / "UnicyclePlant.fmu").read_bytes() == corrupt_bytes()  # not silently rebuilt
    assert_no_results(out)


def test_corrupt_fmu_exits_1_without_quiet(capsys, corrupt_dir, tmp_path):
    out = tmp_path / "res"
    code, stdout, err = main(capsys, "run", "--stop-time", 2, "--fmu-dir", corrupt_dir, "--out", out)
    assert code == 1
    errors = [ln for ln in err.splitlines() if ln.startswith("unicycle-cosim: error:")]
    assert len(errors) == 1 and "FMUError: plant: cannot read" in errors[0]
    assert stdout == ""
    assert_no_results(out)


def test_corrupt_fmu_under_a_current_stamp_is_rebuilt(capsys, built, paper, tmp_path):
    """A corrupt FMU swapped into a folder whose stamp is current otherwise: stale by its SHA-256, so ``run``
    rebuilds the folder and succeeds."""
    d = tmp_path / "fmus"
    shutil.copytree(built, d)
    ensure_built(paper, "corrected", d)  # current for the sources as they are now
    stamp = json.loads((d / STAMP).read_text())
    assert set(stamp["fmus"]) == set(NAMES)
    (d / "UnicyclePlant.fmu").write_bytes(corrupt_bytes())
    assert not is_current(paper, "corrected", d)
    out = tmp_path / "res"
    code, _, err = main(capsys, "run", "--stop-time", 0.2, "--fmu-dir", d, "--out", out, "--quiet")
    assert code == 0 and err == "", err  # --quiet: not even the build step
    assert zipfile.ZipFile(d / "UnicyclePlant.fmu").testzip() is None
    assert is_current(paper, "corrected", d)
    assert json.loads((d / STAMP).read_text())["fmus"] == fmu_digests(d) == stamp["fmus"]  # the same build again


def test_missing_fmu_is_rebuilt(capsys, corrupt_dir, tmp_path):
    """A valid stamp but no UnicyclePlant.fmu: the folder is stale, ``run`` rebuilds it and succeeds; the build is
    shown as its own step, before the simulation's progress bar."""
    (corrupt_dir / "UnicyclePlant.fmu").unlink()
    out = tmp_path / "res"
    code, _, err = main(capsys, "run", "--stop-time", 2, "--fmu-dir", corrupt_dir, "--out", out)
    assert code == 0, err
    lines = visible_lines(err)
    assert len(lines) == 1 and re.fullmatch(rf"building the FMUs into {re.escape(str(corrupt_dir))}/ \(missing or "
                                            r"stale\) \.\.\. done in \d+\.\d s", lines[0]), err
    assert err.index("building the FMUs") < err.index("co-simulation paper/corrected: ") < err.index("| t = ")
    assert zipfile.ZipFile(corrupt_dir / "UnicyclePlant.fmu").testzip() is None
    assert json.loads((out / "summary.json").read_text())["constraints"]["satisfied"] is True


def test_fmu_folder_that_is_a_file_exits_2(capsys, tmp_path):
    """--fmu-dir names a regular file: the user's input, refused before anything is built."""
    blocker = tmp_path / "not-a-folder"
    blocker.write_text("")
    out = tmp_path / "res"
    code, _, err = main(capsys, "run", "--stop-time", 2, "--fmu-dir", blocker, "--out", out, "--quiet")
    assert code == 2
    assert err.strip().splitlines() == [f"unicycle-cosim: error: FMU folder '{blocker}' exists and is not a folder; "
                                        "nothing was written"]
    assert_no_results(out)
    assert blocker.read_text() == ""


def test_stale_fmu_folder_of_the_tool_is_rebuilt_in_one_swap(capsys, built, paper, tmp_path):
    """A folder the tool built for another variant is stale: run rebuilds it beside the old one and swaps it in."""
    d = tmp_path / "fmus"
    shutil.copytree(built, d)
    assert not is_current(paper, VIOLATING, d)
    out = tmp_path / "res"
    code, _, err = main(capsys, "run", "--variant", VIOLATING, "--stop-time", 0.2, "--fmu-dir", d, "--out", out,
                        "--quiet")
    assert code in (0, 3), err
    assert is_current(paper, VIOLATING, d)
    assert sorted(p.name for p in d.iterdir()) == sorted([MARKER, STAMP, *NAMES, *SYSTEM_FILES])
    assert sorted(p.name for p in tmp_path.iterdir()) == ["fmus", "res"]


def test_failure_while_writing_leaves_no_partial_results(capsys, built, tmp_path, monkeypatch):
    """A failure in the middle of Result.write (plots) removes the partial folder and keeps an older result."""
    from orchestrator import plots

    def broken(signals, scenario, out_dir, title):
        (Path(out_dir) / "fig1_trajectory.png").write_bytes(b"half")
        raise RuntimeError("disk full")

    monkeypatch.setattr(plots, "plot_all", broken)
    out = tmp_path / "res"
    code, _, err = main(capsys, "run", "--stop-time", 2, "--fmu-dir", built, "--out", out, "--quiet")
    assert code == 1 and "RuntimeError: disk full" in err
    assert_no_results(out)
    # an existing results folder the tool wrote survives a failed rewrite untouched
    out.mkdir()
    (out / MARKER).write_text(marker_text(["summary.json"]))  # as the tool writes it: listing its files
    (out / "summary.json").write_text("{}")
    code, _, _ = main(capsys, "run", "--stop-time", 2, "--fmu-dir", built, "--out", out, "--quiet")
    assert code == 1
    assert sorted(p.name for p in out.iterdir()) == [MARKER, "summary.json"]
    assert (out / "summary.json").read_text() == "{}"
    assert not list(tmp_path.glob(".res.partial-*"))


# ----------------------------------------------------------------------------------------------- check
def test_check_built_fmus_ok(capsys, built):
    paths = [built / n for n in NAMES]
    code, out, err = main(capsys, "check", *paths)
    assert code == 0, out + err
    assert out.split("\n\n")[0].splitlines() == [f"{p}: OK" for p in paths]  # the matrix of checks follows


def test_check_counts_problems(capsys, built, tmp_path):
    bad1, bad2 = tmp_path / "a.fmu", tmp_path / "b.fmu"
    bad1.write_bytes(corrupt_bytes())
    bad2.write_bytes(corrupt_bytes()[:100])
    missing = tmp_path / "missing.fmu"
    code, out, err = main(capsys, "check", bad1)
    assert code == 1 and f"{bad1}: not a readable zip archive, so not an FMU" in out
    assert err.strip() == "1 of 1 FMU(s) with problems"
    code, out, err = main(capsys, "check", built / "UnicyclePlant.fmu", bad1, bad2, missing)
    assert code == 1, out  # one or more FMUs with problems; how many is stderr's line
    assert f"{built / 'UnicyclePlant.fmu'}: OK" in out and f"{missing}: no such file or folder" in out
    assert err.strip() == "3 of 4 FMU(s) with problems"


def test_check_from_the_shell(built, tmp_path):
    bad = tmp_path / "UnicyclePlant.fmu"
    bad.write_bytes(corrupt_bytes())
    proc = shell("check", built / "UnicycleController.fmu", bad)
    assert proc.returncode == 1, proc.stdout + proc.stderr
    assert f"{built / 'UnicycleController.fmu'}: OK" in proc.stdout


# ----------------------------------------------------------------------------------------------- build
def test_build_writes_three_fmus_and_stamp(capsys, paper, tmp_path):
    d = tmp_path / "out" / "fmus"
    code, out, err = main(capsys, "build", "--out-dir", d, "--variant", "paper")
    assert code == 0, err
    assert re.fullmatch(rf"building the FMUs into {re.escape(str(d))}/ \.\.\. done in \d+\.\d s\n", err), err
    assert sorted(p.name for p in d.iterdir()) == sorted([*NAMES, STAMP, MARKER, *SYSTEM_FILES])
    assert out.splitlines() == [str(d / n) for n in NAMES]
    for n in NAMES:
        with zipfile.ZipFile(d / n) as zf:
            assert zf.testzip() is None and "modelDescription.xml" in zf.namelist()
    stamp = json.loads((d / STAMP).read_text())
    assert stamp["variant"] == "paper" and stamp["scenario"] == json.loads(json.dumps(paper.to_dict()))
    assert stamp["allow_unverified"] is False
    assert is_current(paper, "paper", d) and not is_current(paper, "corrected", d)
    with zipfile.ZipFile(d / "UnicycleController.fmu") as zf:
        for v in ("paper", "paper-published", "corrected"):
            doc = json.loads(zf.read(f"resources/design-{v}.json"))
            assert doc["verification"] == {"passed": True, "failed": [], "allowed_unverified": False}, v
    # building again replaces the folder the tool wrote; a sibling of the user's is never touched
    (tmp_path / "out" / "mine.txt").write_text("mine")
    code, out2, err = main(capsys, "build", "--out-dir", d, "--quiet")
    assert code == 0 and err == "", err
    assert out2 == out
    assert is_current(paper, "corrected", d)
    assert sorted(p.name for p in (tmp_path / "out").iterdir()) == sorted([MARKER, "fmus", "mine.txt"])


def test_build_bad_scenario_exits_2(capsys, tmp_path):
    d = tmp_path / "fmus"
    code, _, err = main(capsys, "build", "--out-dir", d, "--scenario", tmp_path / "absent.toml", "--quiet")
    assert code == 2 and "scenario file not found" in err
    assert list(tmp_path.iterdir()) == []

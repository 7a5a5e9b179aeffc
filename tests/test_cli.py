"""Tests of the unicycle-cosim command line (orchestrator/cli.py): design, run --in-process, exit codes, output files."""

from __future__ import annotations

import argparse
import json
import re
import shlex
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import check_whole_steps_message

from fmu_src import lmi
from fmu_src.fmi import package
from fmu_src.law import LawInputError
from fmu_src.outputs import MARKER
from fmu_src.scenario import Scenario
from orchestrator import api
from orchestrator.campaign import toml_text
from orchestrator.cli import EXIT_FAILURE, EXIT_OK, EXIT_USAGE, EXIT_VIOLATION, main
from orchestrator.results import COLUMNS, read_csv

EXE = Path(sys.executable).parent / "unicycle-cosim"
PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
RUN_FILES = {"summary.json", "results.csv", "design.json", "fig1_trajectory.png", "fig2_commands.png",
             "error_norm.png"}


def _scenario_file(tmp_path: Path, name: str, **changes) -> Path:
    data = Scenario.preset("paper").to_dict()
    for key, value in changes.items():
        if isinstance(value, dict):
            data[key].update(value)
        else:
            data[key] = value
    path = tmp_path / f"{name}.toml"
    path.write_text(toml_text(data))
    return path


def _check_design_doc(doc: dict, variant: str):
    assert doc["variant"] == variant
    assert set(doc["reference_bounds"]) >= {"v_d_min", "v_d_max", "omega_d_max"}
    assert doc["reference_bounds"]["v_d_max"] == pytest.approx(0.4696, abs=1e-4)
    assert doc["e0"] == pytest.approx([0.0708, -1.5316, 0.3926], abs=1e-4)
    assert set(doc["ismc"]) >= {"F_max", "A_max", "lemma1_holds", "lemma1_reason"}
    assert set(doc["lmi"]) >= {"solver", "status", "solve_time_s", "check", "beta"}
    assert isinstance(doc["lmi"]["check"]["passed"], bool)
    for key in ("scenario", "z0", "polytope", "predictor", "switching", "mpc", "limits"):
        assert key in doc


def _strip_timing(doc: dict) -> dict:
    doc = json.loads(json.dumps(doc))
    doc.pop("design_time_s")
    doc["lmi"].pop("solve_time_s")
    return doc


# ----------------------------------------------------------------------------------------------- design
def test_design_in_process(tmp_path, capsys):
    out = tmp_path / "sub" / "d.json"
    out.parent.mkdir()  # design --out creates no folder (issue 17)
    assert main(["design", "--variant", "paper", "--out", str(out)]) == EXIT_OK
    doc = json.loads(out.read_text())
    _check_design_doc(doc, "paper")
    assert doc["ismc"]["F_max"] == pytest.approx(6.177, abs=1e-3)
    assert doc["lmi"]["check"]["passed"] is True
    captured = capsys.readouterr()
    assert str(out) in captured.out
    assert "Lemma 1 does not hold" in captured.err  # the warnings are reported, not lost


def test_design_via_the_console_script(tmp_path):
    out = tmp_path / "d.json"
    proc = subprocess.run([str(EXE), "design", "--variant", "paper", "--out", str(out)], capture_output=True,
                          text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    doc = json.loads(out.read_text())
    _check_design_doc(doc, "paper")
    # the same document as the in-process call, apart from the timings
    inproc = tmp_path / "inproc.json"
    assert main(["design", "--variant", "paper", "--out", str(inproc), "--quiet"]) == EXIT_OK
    assert _strip_timing(doc) == _strip_timing(json.loads(inproc.read_text()))


def test_design_rejects_an_unknown_variant(tmp_path, capsys):
    with pytest.raises(SystemExit) as info:
        main(["design", "--variant", "magic", "--out", str(tmp_path / "d.json")])
    assert info.value.code == EXIT_USAGE
    assert "magic" in capsys.readouterr().err
    assert not (tmp_path / "d.json").exists()


# ----------------------------------------------------------------------------------------------- run
@pytest.fixture(scope="module")
def short_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("cli") / "r"
    code = main(["run", "--in-process", "--stop-time", "2", "--out", str(out), "--quiet"])
    return code, out


def test_run_writes_every_file(short_run):
    code, out = short_run
    assert code == EXIT_OK
    assert {p.name for p in out.iterdir()} == RUN_FILES | {MARKER}
    assert not [p for p in out.parent.iterdir() if ".partial-" in p.name]


def test_run_summary_and_csv(short_run):
    _, out = short_run
    summary = json.loads((out / "summary.json").read_text())
    assert summary["variant"] == "corrected" and summary["engine"] == "in-process"
    assert summary["stop_time"] == pytest.approx(2.0) and summary["samples"] == 2001
    assert summary["constraints"]["satisfied"] is True and summary["finite"] is True
    header = (out / "results.csv").read_text().splitlines()[0]
    assert header == ",".join(f'"{c}"' for c in COLUMNS)
    data = read_csv(out / "results.csv")
    assert data.shape == (2001,)
    assert data["time"][0] == 0.0 and data["time"][-1] == pytest.approx(2.0)
    for name in ("x", "y", "v", "omega", "e1"):
        assert np.all(np.isfinite(data[name]))
    assert data["x"][0] == 1.5 and data["y"][0] == 1.5
    design = json.loads((out / "design.json").read_text())
    assert design["variant"] == "corrected" and design["lmi"]["check"]["passed"] is True


@pytest.mark.parametrize("png", sorted(f for f in RUN_FILES if f.endswith(".png")))
def test_run_figures_are_real_pngs(short_run, png):
    import matplotlib.image as mpimg

    _, out = short_run
    path = out / png
    raw = path.read_bytes()
    assert raw[:8] == PNG_SIGNATURE
    assert len(raw) > 10_000
    img = mpimg.imread(path)
    assert img.ndim == 3 and img.shape[0] > 200 and img.shape[1] > 200
    assert float(np.std(img[..., :3])) > 0.01  # not a blank image


# ----------------------------------------------------------------------------------------------- start-up
HEAVY = ("cvxpy", "casadi", "scipy", "matplotlib", "fmpy")
PROBE = """
import sys
from orchestrator import cli
try:
    cli.main(sys.argv[1:])
except SystemExit as exc:
    print("exit", exc.code)
print("heavy:", [m for m in {heavy!r} if m in sys.modules])
"""


@pytest.mark.parametrize("argv, code", [
    (["--help"], 0),
    (["run", "--help"], 0),
    (["run", "--stop-time", "soon"], 2),
    (["design", "--variant", "magic"], 2),
    (["frobnicate"], 2),
])
def test_help_and_argument_errors_import_no_heavy_module(argv, code):
    """--help and argument errors need neither cvxpy, casadi, scipy, matplotlib nor fmpy (a fresh interpreter)."""
    proc = subprocess.run([sys.executable, "-c", PROBE.format(heavy=HEAVY), *argv], capture_output=True, text=True,
                          timeout=120)
    lines = proc.stdout.splitlines()
    assert f"exit {code}" in lines, proc.stdout + proc.stderr
    assert lines[-1] == "heavy: []", lines[-1]


#: the exit statuses each sub-command's --help must list (issue 17)
HELP_EXIT_STATUSES = {"design": ("0", "1", "2", "130"), "build": ("0", "1", "2", "130"),
                      "run": ("0", "1", "2", "3", "130"), "sweep": ("0", "1", "2", "3", "130"),
                      "check": ("0", "1", "2", "125", "130")}


def _sub_help(sub: str, capsys) -> tuple[str, argparse.ArgumentParser]:
    from orchestrator import cli

    parser = cli._parser()
    with pytest.raises(SystemExit) as info:
        parser.parse_args([sub, "--help"])
    assert info.value.code == 0
    sub_parser = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction)).choices[sub]
    return capsys.readouterr().out, sub_parser


@pytest.mark.parametrize("sub", sorted(HELP_EXIT_STATUSES))
def test_help_gives_the_defaults_exit_statuses_and_examples_that_parse(sub, capsys):
    """Every option that takes a value says its default in its help (the exact value when it has one, e.g.
    ``--variant``'s corrected); the help lists the exit statuses and examples, and each example parses."""
    from orchestrator import cli

    text, sub_parser = _sub_help(sub, capsys)
    flat = "".join(text.split())  # argparse wraps the help, also at hyphens
    for action in sub_parser._actions:
        if not action.option_strings or action.nargs == 0:  # positionals, flags and --help
            continue
        said = action.help % vars(action)
        assert "".join(said.split()) in flat, said
        assert "(default: " in said, f"{sub} {action.option_strings[0]}: no default in its help: {said}"
        if action.default is not None:
            assert f"(default: {action.default}" in said, said
    status = text.split("exit status:\n", 1)[1].split("\n\n", 1)[0]
    assert [line.split()[0] for line in status.splitlines() if not line.startswith("    ")] == \
        list(HELP_EXIT_STATUSES[sub])
    examples = text.split("examples:\n", 1)[1].rstrip().splitlines()
    assert examples and all(e.startswith(f"  unicycle-cosim {sub}") for e in examples), examples
    for example in examples:
        args = cli._parser().parse_args(shlex.split(example)[1:])
        assert args.command == sub


def test_help_names_the_presets_and_the_options_that_exclude_each_other(capsys):
    from fmu_src.scenario import preset_names
    from orchestrator.campaign import preset_names as campaigns

    def flat(text: str) -> str:  # argparse wraps the help, also at hyphens
        return "".join(text.split())

    assert preset_names() == ["lap", "paper"]
    for sub in ("design", "build", "run"):
        text = flat(_sub_help(sub, capsys)[0])
        assert flat(f"a preset ({', '.join(preset_names())}) or a scenario TOML file (default: paper)") in text
    text = flat(_sub_help("run", capsys)[0])
    assert flat("instead of the FMUs (not with --kind native)") in text and flat("so not with --in-process") in text
    assert flat(f"a shipped campaign ({', '.join(campaigns())})") in flat(_sub_help("sweep", capsys)[0])


def test_the_package_imports_run_on_first_use():
    probe = ("import sys, orchestrator; light = 'cvxpy' not in sys.modules; from orchestrator import Result, run; "
             "import orchestrator.api as api; print(light, run is api.run, Result is api.Result, "
             "orchestrator.MASTERS == api.MASTERS)")
    proc = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, timeout=120)
    assert proc.stdout.split() == ["True"] * 4, proc.stdout + proc.stderr
    import orchestrator

    with pytest.raises(AttributeError, match="no attribute 'nothing'"):
        orchestrator.nothing  # noqa: B018


# ----------------------------------------------------------------------------------------------- progress
def _visible(err: str) -> list[str]:
    """stderr as a terminal shows it: the text after each line's last carriage return."""
    return [ln for ln in (seg.split("\r")[-1].rstrip() for seg in err.split("\n")) if ln.strip()]


def test_progress_bar_shows_the_simulated_time_rate_and_eta(tmp_path, capsys):
    assert main(["run", "--in-process", "--stop-time", "4", "--out", str(tmp_path / "r")]) == EXIT_OK
    err = capsys.readouterr().err
    frames = re.findall(r"in-process paper/corrected: +\d+%\|[^|]*\| t = ([0-9.]+)/4 s "
                        r"\[\d\d:\d\d<(?:\?|\d\d:\d\d), +(?:\?|[0-9.]+)s/s\]", err)
    assert len(frames) >= 2 and frames[0] == "0.0", err
    assert re.search(r"\d\d:\d\d<\d\d:\d\d, +[0-9.]+s/s\]", err), err  # an estimate and a rate once running
    assert _visible(err) == [], err  # the bar is cleared at the end


def test_quiet_writes_nothing_on_stderr(tmp_path, capsys):
    assert main(["run", "--in-process", "--stop-time", "0.2", "--out", str(tmp_path / "r"), "--quiet"]) == EXIT_OK
    assert main(["design", "--out", str(tmp_path / "d.json"), "--quiet"]) == EXIT_OK
    assert capsys.readouterr().err == ""


# ----------------------------------------------------------------------------------------------- bad scenarios
def test_malformed_scenario_value_exits_2_naming_the_field(tmp_path, capsys):
    path = _scenario_file(tmp_path, "bad_dmax", perturbations={"d_max": 1.5})
    out = tmp_path / "r"
    assert main(["run", "--in-process", "--scenario", str(path), "--out", str(out), "--quiet"]) == EXIT_USAGE
    err = capsys.readouterr().err
    assert "perturbations.d_max" in err
    assert not out.exists()


def test_malformed_toml_exits_2(tmp_path, capsys):
    path = tmp_path / "broken.toml"
    path.write_text("name = 'broken'\n[mpc\nhorizon = 5\n")
    assert main(["design", "--scenario", str(path), "--out", str(tmp_path / "d.json"), "--quiet"]) == EXIT_USAGE
    err = capsys.readouterr().err
    assert "broken.toml" in err and "TOML" in err
    assert not (tmp_path / "d.json").exists()


def test_missing_scenario_file_exits_2(tmp_path, capsys):
    missing = tmp_path / "nowhere.toml"
    out = tmp_path / "r"
    assert main(["run", "--in-process", "--scenario", str(missing), "--out", str(out), "--quiet"]) == EXIT_USAGE
    assert "nowhere.toml" in capsys.readouterr().err
    assert not out.exists()


def test_malformed_scenario_via_the_console_script(tmp_path):
    path = _scenario_file(tmp_path, "bad_horizon", mpc={"horizon": 2.5})
    proc = subprocess.run([str(EXE), "run", "--in-process", "--scenario", str(path), "--out", str(tmp_path / "r"),
                           "--quiet"], capture_output=True, text=True, timeout=300)
    assert proc.returncode == EXIT_USAGE
    assert "mpc.horizon" in proc.stderr
    assert not (tmp_path / "r").exists()


# ----------------------------------------------------------------------------------------------- violations
TIGHT = {"x": [-1.2, 1.2], "y": [-1.2, 1.2]}


def test_tight_workspace_with_the_suggested_start_is_kept(tmp_path, capsys):
    """(1.1, 1.1, 1.5) in [-1.2, 1.2]^2: the corrected law keeps the robot inside, so the run exits 0."""
    path = _scenario_file(tmp_path, "tight_ok", workspace=TIGHT, initial={"pose": [1.1, 1.1, 1.5]})
    out = tmp_path / "r"
    assert main(["run", "--in-process", "--scenario", str(path), "--stop-time", "4", "--out", str(out),
                 "--quiet"]) == EXIT_OK
    assert json.loads((out / "summary.json").read_text())["constraints"]["satisfied"] is True
    assert "violated" not in capsys.readouterr().err


def test_tight_workspace_heading_outward_is_kept_by_the_corrected_variant(tmp_path, capsys):
    """(1.15, 1.15, 0) heads out of [-1.2, 1.2]^2; the corrected MPC ranks the workspace first and keeps it."""
    path = _scenario_file(tmp_path, "tight_out", workspace=TIGHT, initial={"pose": [1.15, 1.15, 0.0]})
    out = tmp_path / "r"
    assert main(["run", "--in-process", "--scenario", str(path), "--stop-time", "2", "--out", str(out),
                 "--quiet"]) == EXIT_OK
    data = read_csv(out / "results.csv")
    assert np.all(np.abs(data["x"]) <= 1.2) and np.all(np.abs(data["y"]) <= 1.2)


def test_tight_workspace_heading_outward_exits_3(tmp_path, capsys):
    """The same start with the paper variant (its equations): it leaves [-1.2, 1.2]^2 within 0.3 s."""
    path = _scenario_file(tmp_path, "tight_out", workspace=TIGHT, initial={"pose": [1.15, 1.15, 0.0]})
    out = tmp_path / "r"
    code = main(["run", "--in-process", "--scenario", str(path), "--variant", "paper", "--stop-time", "2",
                 "--out", str(out), "--quiet"])
    err = capsys.readouterr().err
    summary = json.loads((out / "summary.json").read_text())
    # the exit status follows the summary, which follows the signals
    data = read_csv(out / "results.csv")
    really_violated = bool(np.any(np.abs(data["x"]) > 1.2) or np.any(np.abs(data["y"]) > 1.2))
    assert really_violated
    assert summary["constraints"]["satisfied"] is False
    assert code == EXIT_VIOLATION
    assert "constraint violated" in err and "x (" in err
    # the results of a violating run are still written completely, never partially, with every violation listed
    assert {p.name for p in out.iterdir()} == RUN_FILES | {"violations.csv", MARKER}
    listed = read_csv(out / "violations.csv")
    c = summary["constraints"]
    assert listed.size == sum(c[k]["violations"] for k in ("x", "y", "v", "omega")) > 0
    assert float(np.min(listed["time"])) == pytest.approx(min(c[k]["first_violation_time"] for k in ("x", "y")
                                                              if c[k]["violations"]))
    assert np.all(listed["excess"] > 0)
    # with --allow-violations the same run exits 0
    code = main(["run", "--in-process", "--scenario", str(path), "--variant", "paper", "--stop-time", "2",
                 "--out", str(tmp_path / "r2"), "--quiet", "--allow-violations"])
    assert code == EXIT_OK
    assert "constraint violated" in capsys.readouterr().err


# ----------------------------------------------------------------------------------------------- failures
def test_failure_while_writing_leaves_no_partial_directory(tmp_path, monkeypatch, capsys):
    def broken_plots(signals, scenario, out_dir, title):
        (Path(out_dir) / "fig1_trajectory.png").write_bytes(PNG_SIGNATURE)
        raise RuntimeError("disk full while plotting")

    monkeypatch.setattr(api.plots, "plot_all", broken_plots)
    out = tmp_path / "r"
    code = main(["run", "--in-process", "--stop-time", "0.2", "--out", str(out), "--quiet"])
    assert code == EXIT_FAILURE
    assert "disk full while plotting" in capsys.readouterr().err
    assert not out.exists()
    assert list(tmp_path.iterdir()) == []


def test_failure_keeps_the_previous_results(tmp_path, monkeypatch):
    """A results folder this tool wrote survives, complete, a failed rewrite."""
    out = tmp_path / "r"
    assert main(["run", "--in-process", "--stop-time", "0.2", "--out", str(out), "--quiet"]) == EXIT_OK
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    assert set(before) == RUN_FILES | {MARKER}

    def broken_plots(*args, **kwargs):
        raise RuntimeError("boom")

    monkeypatch.setattr(api.plots, "plot_all", broken_plots)
    assert main(["run", "--in-process", "--stop-time", "0.3", "--out", str(out), "--quiet"]) == EXIT_FAILURE
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["r"]


def test_failure_during_the_simulation_writes_nothing(tmp_path, monkeypatch, capsys):
    def exploding(*args, **kwargs):
        raise RuntimeError("solver exploded")

    monkeypatch.setattr(api.inprocess, "simulate", exploding)
    out = tmp_path / "r"
    assert main(["run", "--in-process", "--stop-time", "0.2", "--out", str(out), "--quiet"]) == EXIT_FAILURE
    assert "solver exploded" in capsys.readouterr().err
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("stop_time", ["40.00001", "40.0000015", "12.3456789"])
def test_a_stop_time_that_is_not_a_whole_number_of_steps_is_named_at_full_precision(capsys, stop_time):
    assert main(["run", "--in-process", "--stop-time", stop_time, "--quiet", "--out", "never"]) == EXIT_USAGE
    line = capsys.readouterr().err.strip()
    assert "\n" not in line and line.startswith(f"unicycle-cosim: error: bad scenario: the run's stop_time = "
                                                 f"{stop_time}: "), line
    check_whole_steps_message(line, stop_time)


@pytest.mark.parametrize("command", ["design", "run", "build"])
def test_an_empty_scenario_is_a_clear_error(capsys, tmp_path, monkeypatch, command):
    monkeypatch.chdir(tmp_path)
    assert main([command, "--scenario", "", "--quiet"]) == EXIT_USAGE
    assert capsys.readouterr().err == ("unicycle-cosim: error: bad scenario: the scenario is empty (''); give a "
                                       "preset (lap, paper) or a scenario TOML file\n")
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("args, expected", [
    (["--stop-time", "-1"], "stop_time: must be > 0"),
    (["--stop-time", "nan"], "stop_time: must be finite"),
    (["--stop-time", "inf"], "stop_time: must be finite, got inf"),
    (["--stop-time", "1e9"], "steps exceeds the limit of 10000000 (MAX_SAMPLES)"),
    (["--step", "0"], "step_size: must be > 0"),
    (["--stop-time", "0.2", "--step", "0.5"], "step_size: must not exceed stop_time"),
    # h = 0.05 in the paper scenario; the TOML refuses a step above it, so must the command line
    (["--stop-time", "0.2", "--step", "0.1"], "mpc.application_time: h must be >= step_size (0.1)"),
    (["--step", "0.1"], "mpc.application_time: h must be >= step_size (0.1)"),
    (["--step", "0.0015"], "stop_time: 40 s is not a whole number of steps of step_size = 0.0015 s"),
])
def test_bad_stop_time_or_step_exits_2_by_the_scenario_rules(tmp_path, capsys, monkeypatch, args, expected):
    def must_not_run(*a, **k):
        raise AssertionError("the design or the simulation ran")

    monkeypatch.setattr(api, "make_design", must_not_run)
    monkeypatch.setattr(api.inprocess, "simulate", must_not_run)
    out = tmp_path / "r"
    assert main(["run", "--in-process", *args, "--out", str(out), "--quiet"]) == EXIT_USAGE
    err = capsys.readouterr().err
    assert err.startswith("unicycle-cosim: error: bad scenario: the run's ") and expected in err, err
    assert len(err.splitlines()) == 1
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("changes, expected", [
    ({"mpc": {"horizon": 100000}}, "mpc.horizon: N must lie in [1, 50] (MAX_HORIZON), got 100000"),
    ({"reference": {"wx": 0.0, "wy": 0.0}}, "reference: a figure_eight with ax*wx = ay*wy = 0 stands still"),
])
def test_scenario_beyond_the_limits_exits_2_before_any_work(tmp_path, capsys, monkeypatch, changes, expected):
    def must_not_run(*a, **k):
        raise AssertionError("the design or the simulation ran")

    monkeypatch.setattr(api, "make_design", must_not_run)
    monkeypatch.setattr(api.inprocess, "simulate", must_not_run)
    path = _scenario_file(tmp_path, "beyond", **changes)
    out = tmp_path / "r"
    assert main(["run", "--in-process", "--scenario", str(path), "--out", str(out), "--quiet"]) == EXIT_USAGE
    err = capsys.readouterr().err
    assert err.startswith("unicycle-cosim: error: bad scenario: ") and expected in err, err
    assert len(err.splitlines()) == 1
    assert sorted(p.name for p in tmp_path.iterdir()) == ["beyond.toml"]


def test_the_step_is_applied(tmp_path):
    out = tmp_path / "r"
    assert main(["run", "--in-process", "--stop-time", "0.2", "--step", "0.002", "--out", str(out),
                 "--quiet"]) == EXIT_OK
    summary = json.loads((out / "summary.json").read_text())
    assert summary["step_size"] == 0.002 and summary["samples"] == 101


# ----------------------------------------------------------------------------------------------- exit 1 vs 2
@pytest.mark.parametrize("error", [np.linalg.LinAlgError("Singular matrix"),
                                   LawInputError("x must be finite, got nan"), ValueError("a numpy ValueError")])
def test_numpy_and_law_errors_are_failures_not_bad_arguments(tmp_path, capsys, monkeypatch, error):
    """ValueError subclasses raised while the loop runs are failures (exit 1), not the user's input (exit 2)."""
    def failing(*args, **kwargs):
        raise error

    monkeypatch.setattr(api.inprocess, "simulate", failing)
    out = tmp_path / "r"
    assert main(["run", "--in-process", "--stop-time", "0.2", "--out", str(out), "--quiet"]) == EXIT_FAILURE
    err = capsys.readouterr().err
    assert err == f"unicycle-cosim: error: {type(error).__name__}: {error}\n"
    assert list(tmp_path.iterdir()) == []


def test_api_raises_usage_error_for_bad_choices():
    with pytest.raises(api.UsageError, match="engine must be one of"):
        api.run("paper", engine="simulink")
    with pytest.raises(api.UsageError, match="master must be one of"):
        api.run("paper", master="newton")
    assert issubclass(api.UsageError, api.USER_ERRORS)


def test_multi_line_failure_is_reported_on_one_line(tmp_path, capsys, monkeypatch):
    def failing(*args, **kwargs):
        raise RuntimeError("solver log:\nline 1\nline 2")

    monkeypatch.setattr(api.inprocess, "simulate", failing)
    assert main(["run", "--in-process", "--stop-time", "0.2", "--out", str(tmp_path / "r"), "--quiet"]) == 1
    assert capsys.readouterr().err == "unicycle-cosim: error: RuntimeError: solver log: line 1 line 2\n"


def test_workspace_without_room_around_the_reference_exits_2(tmp_path, capsys):
    """Workspace [-1, 1]^2 touches the figure-eight (|x_d|, |y_d| reach 1): the corrected design has no E_f that keeps
    the workspace, which is a scenario problem (exit 2 naming it), not an FMU error."""
    path = _scenario_file(tmp_path, "no_room", workspace={"x": [-1.0, 1.0], "y": [-1.0, 1.0]},
                          initial={"pose": [0.9, 0.9, 1.5]})
    code = main(["run", "--in-process", "--scenario", str(path), "--stop-time", "1", "--out", str(tmp_path / "r")])
    err = capsys.readouterr().err
    assert code == 2
    assert "not designable" in err and "no room to the workspace boundary" in err
    assert not (tmp_path / "r").exists()



# ----------------------------------------------------------------------------------------------- unverified designs
#: the corrected E_f must keep 1 mm inside each of its bounds: the LMI optimum touches them (max log det), so the
#: numpy check of the real solution fails on the input and state bounds; the paper variants are not affected
STRICT_BOUNDS = -1e-3
FAILED = ("VerificationError: [corrected] the design's a-posteriori check failed: lmi.check.input_bound_slack_max = ")


@pytest.fixture
def strict_check(monkeypatch):
    """The corrected design's check fails for real (stricter bound tolerance); nothing may be simulated or built."""
    def must_not_run(*args, **kwargs):
        raise AssertionError("an unverified design was used")

    monkeypatch.setattr(lmi, "BOUND_TOL", STRICT_BOUNDS)
    monkeypatch.setattr(api.inprocess, "simulate", must_not_run)
    monkeypatch.setattr(package, "build_fmu", must_not_run)


def _one_error_line(err: str) -> str:
    lines = [ln for ln in err.splitlines() if ln.startswith("unicycle-cosim: error: ")]
    assert len(lines) == 1, err
    return lines[0]


def _check_refusal(line: str) -> None:
    """The message names the failing entries of the check and by how much they miss their bounds."""
    assert line.startswith("unicycle-cosim: error: " + FAILED), line
    assert f"must be <= {STRICT_BOUNDS:.4g} (misses it by " in line
    assert "lmi.check.state_bound_slack_max = " in line and "--allow-unverified" in line


def test_design_with_a_failing_check_exits_1_and_writes_nothing(tmp_path, capsys, strict_check):
    out = tmp_path / "d.json"
    assert main(["design", "--out", str(out)]) == EXIT_FAILURE
    _check_refusal(_one_error_line(capsys.readouterr().err))
    assert list(tmp_path.iterdir()) == []


def test_run_refuses_an_unverified_design_before_simulating(tmp_path, capsys, strict_check):
    assert main(["run", "--in-process", "--stop-time", "0.2", "--out", str(tmp_path / "r"), "--quiet"]) == 1
    _check_refusal(_one_error_line(capsys.readouterr().err))
    assert list(tmp_path.iterdir()) == []


def test_run_with_fmus_refuses_an_unverified_design_before_building(tmp_path, capsys, strict_check):
    fmus = tmp_path / "fmus"
    assert main(["run", "--stop-time", "0.2", "--fmu-dir", str(fmus), "--out", str(tmp_path / "r"), "--quiet"]) == 1
    _check_refusal(_one_error_line(capsys.readouterr().err))
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("variant", ["corrected", "paper"])
def test_build_refuses_an_unverified_design_requested_or_not(tmp_path, capsys, strict_check, variant):
    """The controller FMU carries every variant's design (its ``variant`` parameter picks one at run time), so a
    failing corrected design refuses a build of the paper variant too."""
    out = tmp_path / "fmus"
    assert main(["build", "--out-dir", str(out), "--variant", variant, "--quiet"]) == EXIT_FAILURE
    _check_refusal(_one_error_line(capsys.readouterr().err))
    assert list(tmp_path.iterdir()) == []


def test_design_allow_unverified_records_it(tmp_path, capsys, strict_check):
    out = tmp_path / "d.json"
    assert main(["design", "--out", str(out), "--allow-unverified"]) == EXIT_OK
    err = capsys.readouterr().err
    assert "check failed" in err and "used anyway (--allow-unverified)" in err
    ver = json.loads(out.read_text())["verification"]
    assert ver["passed"] is False and ver["allowed_unverified"] is True
    assert [f["name"] for f in ver["failed"]] == ["input_bound_slack_max", "state_bound_slack_max"]
    for f in ver["failed"]:
        assert f["bound"] == STRICT_BOUNDS and f["margin"] == pytest.approx(f["bound"] - f["value"]) and f["margin"] < 0


def test_run_allow_unverified_records_it_in_the_results(tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(lmi, "BOUND_TOL", STRICT_BOUNDS)
    out = tmp_path / "r"
    assert main(["run", "--in-process", "--stop-time", "0.2", "--out", str(out), "--quiet",
                 "--allow-unverified"]) == EXIT_OK
    assert "unverified design used (--allow-unverified): lmi.check.input_bound_slack_max" in capsys.readouterr().err
    assert json.loads((out / "design.json").read_text())["verification"]["allowed_unverified"] is True


def test_build_allow_unverified_records_it_in_the_fmu(tmp_path, monkeypatch):
    """The controller FMU gets the design JSONs with their verification; the build stamp records the permission,
    so FMUs built with --allow-unverified are stale for a run without it (which then refuses)."""
    monkeypatch.setattr(lmi, "BOUND_TOL", STRICT_BOUNDS)
    names = {script: name for name, script in package.MODELS.items()}
    seen = {}

    def fake_build_fmu(script, out_dir, resources=None, start_values=None):
        path = Path(out_dir) / f"{names[script]}.fmu"
        path.write_bytes(b"not an FMU")
        seen[names[script]] = dict(resources or {})
        return path

    monkeypatch.setattr(package, "build_fmu", fake_build_fmu)
    monkeypatch.setattr(package, "write_system_files", lambda out_dir, scenario: None)  # made from real FMUs only
    out = tmp_path / "fmus"
    assert main(["build", "--out-dir", str(out), "--quiet", "--allow-unverified"]) == EXIT_OK
    designs = {k: json.loads(v) for k, v in seen["UnicycleController"].items() if k.startswith("design-")}
    assert set(designs) == {"design-paper.json", "design-paper-published.json", "design-corrected.json"}
    assert designs["design-corrected.json"]["verification"]["allowed_unverified"] is True
    assert designs["design-paper.json"]["verification"] == {"passed": True, "failed": [], "allowed_unverified": False}
    sc = Scenario.preset("paper")
    assert package.is_current(sc, "corrected", out, allow_unverified=True)
    assert not package.is_current(sc, "corrected", out)

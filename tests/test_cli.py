"""Tests of the unicycle-cosim command line (orchestrator/cli.py): design, run --in-process, exit codes, output files."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from fmu_src.scenario import Scenario
from orchestrator import api
from orchestrator.cli import EXIT_FMU, EXIT_OK, EXIT_USAGE, EXIT_VIOLATION, main
from orchestrator.results import COLUMNS, read_csv

EXE = Path(sys.executable).parent / "unicycle-cosim"
PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
RUN_FILES = {"summary.json", "results.csv", "design.json", "fig1_trajectory.png", "fig2_commands.png",
             "error_norm.png"}


def _toml(data: dict) -> str:
    """A minimal TOML writer for the scenario layout."""
    def val(v):
        if isinstance(v, str):
            return json.dumps(v)
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, (int, float)):
            return repr(v)
        if isinstance(v, list):
            return "[" + ", ".join(val(x) for x in v) + "]"
        return "{ " + ", ".join(f"{k} = {val(x)}" for k, x in v.items()) + " }"

    lines = [f"{k} = {val(v)}" for k, v in data.items() if not isinstance(v, dict)]
    for section, table in data.items():
        if isinstance(table, dict):
            lines += [f"\n[{section}]"] + [f"{k} = {val(v)}" for k, v in table.items()]
    return "\n".join(lines) + "\n"


def _scenario_file(tmp_path: Path, name: str, **changes) -> Path:
    data = Scenario.preset("paper").to_dict()
    for key, value in changes.items():
        if isinstance(value, dict):
            data[key].update(value)
        else:
            data[key] = value
    path = tmp_path / f"{name}.toml"
    path.write_text(_toml(data))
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
    assert {p.name for p in out.iterdir()} == RUN_FILES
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
    assert {p.name for p in out.iterdir()} == RUN_FILES | {"violations.csv"}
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
    assert code == EXIT_FMU
    assert "disk full while plotting" in capsys.readouterr().err
    assert not out.exists()
    assert list(tmp_path.iterdir()) == []


def test_failure_keeps_the_previous_results(tmp_path, monkeypatch):
    out = tmp_path / "r"
    out.mkdir()
    (out / "summary.json").write_text('{"previous": true}\n')

    def broken_plots(*args, **kwargs):
        raise RuntimeError("boom")

    monkeypatch.setattr(api.plots, "plot_all", broken_plots)
    assert main(["run", "--in-process", "--stop-time", "0.2", "--out", str(out), "--quiet"]) == EXIT_FMU
    assert json.loads((out / "summary.json").read_text()) == {"previous": True}
    assert sorted(p.name for p in tmp_path.iterdir()) == ["r"]


def test_failure_during_the_simulation_writes_nothing(tmp_path, monkeypatch, capsys):
    def exploding(*args, **kwargs):
        raise RuntimeError("solver exploded")

    monkeypatch.setattr(api.inprocess, "simulate", exploding)
    out = tmp_path / "r"
    assert main(["run", "--in-process", "--stop-time", "0.2", "--out", str(out), "--quiet"]) == EXIT_FMU
    assert "solver exploded" in capsys.readouterr().err
    assert list(tmp_path.iterdir()) == []


def test_bad_stop_time_exits_2(tmp_path, capsys):
    out = tmp_path / "r"
    assert main(["run", "--in-process", "--stop-time", "-1", "--out", str(out), "--quiet"]) == EXIT_USAGE
    assert "stop_time" in capsys.readouterr().err
    assert not out.exists()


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


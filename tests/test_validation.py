"""Every rule of ``fmu_src.validation`` walked with a violating value through each command that reads the document
(issue 18): ``design``, ``build`` and ``run`` read the scenario, ``sweep`` the campaign and, through it, its base
scenario; each refusal is exit status 2, exactly one line on stderr naming the problem, and nothing written (no
results, design or FMU folder: the working folder holds only the inputs afterwards).

The three defects the issue reproduced are among them: a campaign with ``cases`` of 401 digits (an OverflowError,
exit 1), ``sweep`` with a campaign name of 300 characters (an OSError, exit 1, while ``run --scenario`` gave 2), and a
scenario seed of 2^40 (accepted, every variant designed and the FMUs built, then exit 1 in the packager).
"""

from __future__ import annotations

import copy
import ctypes
import os
import re
import tomllib
from pathlib import Path

import pytest

from fmu_src.scenario import Scenario
from fmu_src.validation import FMI_INTEGER, MAX_FILE_BYTES, MAX_HORIZON, MAX_SAMPLES, MAX_SEED
from orchestrator import campaign as C
from orchestrator.campaign import toml_text
from orchestrator.cli import EXIT_USAGE, main

PAPER = Scenario.preset("paper").to_dict()
DEFAULT_CAMPAIGN = tomllib.loads((Path(C.__file__).parent / "campaigns" / "default.toml").read_text())
SCENARIO_COMMANDS = ("design", "build", "run", "sweep")


def _random_profile(seed) -> dict:
    return {"kind": "piecewise_random", "low": 0.0, "high": 0.1, "hold": 1.0, "seed": seed}


#: rule -> (change to the paper scenario's TOML layout, the problem the line must name)
SCENARIO_VALUES = {
    "number-not-a-number": (lambda d: d.update(stop_time="40"), r"stop_time: expected a number, got '40'"),
    "number-not-finite": (lambda d: d["ismc"].update(gamma=float("nan")), r"ismc\.gamma: must be finite, got nan"),
    "number-of-401-digits": (lambda d: d.update(stop_time=10 ** 400),
                             r"stop_time: magnitude must be at most 1e\+09, got <an integer of 1329 bits>"),
    "number-not-an-integer": (lambda d: d["mpc"].update(horizon=2.5), r"mpc\.horizon: must be an integer, got 2\.5"),
    "number-not-positive": (lambda d: d["ismc"].update(gamma=0.0), r"ismc\.gamma: must be > 0 \(Lemma 1\), got 0"),
    "name-too-long": (lambda d: d.update(name="n" * 65), r"name: must be 1 to 64 letters"),
    "name-not-a-string": (lambda d: d.update(name=7), r"name: must be 1 to 64 letters.*got 7"),
    "name-a-folder-path": (lambda d: d.update(name="a/b"), r"name: must be 1 to 64 letters.*got 'a/b'"),
    "name-dot-dot": (lambda d: d.update(name=".."), r"name: .*not '\.' or '\.\.'"),
    "seed-2-to-the-40": (lambda d: d["perturbations"].update(d1=_random_profile(2 ** 40)),
                         r"perturbations\.d1\.seed: must be an integer in \[0, 2\*\*31\).*FMI Integer.*1099511627776"),
    "seed-just-beyond-the-fmi-integer": (lambda d: d["perturbations"].update(d2=_random_profile(MAX_SEED + 1)),
                                         r"perturbations\.d2\.seed: must be an integer in \[0, 2\*\*31\)"),
    "seed-negative": (lambda d: d["perturbations"].update(d1=_random_profile(-1)),
                      r"perturbations\.d1\.seed: must be an integer in \[0, 2\*\*31\)"),
    "d-max-at-1": (lambda d: d["perturbations"].update(d_max=1.0),
                   r"perturbations\.d_max: must satisfy 0 < d_max < 1, got 1"),
    "d-max-at-0": (lambda d: d["perturbations"].update(d_max=0.0),
                   r"perturbations\.d_max: must satisfy 0 < d_max < 1, got 0"),
    "horizon-above-the-limit": (lambda d: d["mpc"].update(horizon=MAX_HORIZON + 1),
                                rf"mpc\.horizon: N must lie in \[1, {MAX_HORIZON}\]"),
    "samples-above-the-limit": (lambda d: d.update(stop_time=(MAX_SAMPLES + 1000) * 1e-3),
                                rf"stop_time: .* exceeds the limit of {MAX_SAMPLES} \(MAX_SAMPLES\)"),
}


#: a scenario name in Latin-1: the byte of its 'é' is no UTF-8
LATIN_1 = 'name = "café"\n'.encode("latin-1")


def _fifo(path: Path) -> None:
    os.mkfifo(path)


#: rule -> (make the file in a folder: None for a file that must not exist, bytes, or a callable; its name;
#: the problem the line must name, {what} the document's kind)
FILES = {
    "file-missing": (None, "absent.toml", r"{what} file not found: .*absent\.toml"),
    "file-a-directory": (Path.mkdir, "folder.toml", r"folder\.toml: is a directory, not a {what} file"),
    "file-not-utf-8": (LATIN_1, "latin.toml", rf"latin\.toml: is not UTF-8 text \(byte 0xe9 at offset "
                                              rf"{LATIN_1.index(0xE9)}\), as TOML requires"),
    "file-too-large": (b"#" * (MAX_FILE_BYTES + 1), "big.toml",
                       rf"big\.toml: is larger than {MAX_FILE_BYTES} bytes \(MAX_FILE_BYTES\)"),
    "file-a-fifo": (_fifo, "pipe.toml", r"pipe\.toml: is not a regular file \(a FIFO, socket or device\)"),
    "file-not-toml": (b"name = \n", "broken.toml", r"broken\.toml: not valid TOML"),
    "file-integer-too-long-for-tomllib": (b"a = " + b"9" * 5000, "long.toml",
                                          r"long\.toml: cannot be read as TOML \(an integer has too many digits\)"),
    "file-name-of-300-characters": (None, "x" * 300, r"cannot be read as a {what} file \(File name too long\)"),
    "preset-unknown": (None, "no-such-preset", r"unknown {what} preset 'no-such-preset'; available: "),
    "preset-empty": (None, "", r"the {what} is empty \(''\); give a preset \("),
}


def _make(folder: Path, make, name: str) -> None:
    if isinstance(make, bytes):
        (folder / name).write_bytes(make)
    elif make is not None:
        make(folder / name)


def _argv(command: str, scenario: str) -> list[str]:
    """The command reading the scenario ``scenario``; ``sweep`` reads it as the base scenario of a campaign file."""
    if command == "sweep":
        return ["sweep", "campaign.toml"]
    return [command, "--scenario", scenario]


def _write_campaign(folder: Path, **changes) -> None:
    data = copy.deepcopy(DEFAULT_CAMPAIGN)
    data.update(changes)
    (folder / "campaign.toml").write_text(toml_text(data))


def _refused(capsys, folder: Path, argv: list[str], problem: str, inputs: set[str]) -> None:
    """``argv`` exits 2 with one line on stderr naming ``problem``, nothing on stdout, and writes nothing."""
    assert main(argv) == EXIT_USAGE
    out, err = capsys.readouterr()
    lines = err.splitlines()
    assert out == "" and len(lines) == 1 and err.endswith("\n"), err
    assert lines[0].startswith("unicycle-cosim: error: ") and re.search(problem, lines[0]), lines[0]
    assert {p.name for p in folder.iterdir()} == inputs, "the refused command wrote something"


# ----------------------------------------------------------------------------------------------- the scenario
@pytest.mark.parametrize("command", SCENARIO_COMMANDS)
@pytest.mark.parametrize("rule", sorted(SCENARIO_VALUES))
def test_a_scenario_value_breaking_a_rule_is_refused_before_any_work(tmp_path, monkeypatch, capsys, rule, command):
    monkeypatch.chdir(tmp_path)
    change, problem = SCENARIO_VALUES[rule]
    data = copy.deepcopy(PAPER)
    change(data)
    (tmp_path / "bad.toml").write_text(toml_text(data))
    inputs = {"bad.toml"}
    if command == "sweep":
        _write_campaign(tmp_path, scenario="bad.toml")
        inputs.add("campaign.toml")
    _refused(capsys, tmp_path, _argv(command, "bad.toml"), problem, inputs)


@pytest.mark.parametrize("command", SCENARIO_COMMANDS)
@pytest.mark.parametrize("rule", sorted(FILES))
def test_a_scenario_file_or_preset_breaking_a_rule_is_refused(tmp_path, monkeypatch, capsys, rule, command):
    monkeypatch.chdir(tmp_path)
    make, name, problem = FILES[rule]
    _make(tmp_path, make, name)
    inputs = {p.name for p in tmp_path.iterdir()}
    if command == "sweep":  # the campaign names the scenario file relative to its own folder
        _write_campaign(tmp_path, scenario=name)
        inputs.add("campaign.toml")
    _refused(capsys, tmp_path, _argv(command, name), problem.format(what="scenario"), inputs)


# ----------------------------------------------------------------------------------------------- the campaign
#: rule -> (changes to the default campaign, the problem the line must name)
CAMPAIGN_VALUES = {
    "cases-of-401-digits": ({"cases": 10 ** 400}, r"cases: magnitude must be at most 1e\+09"),
    "cases-not-an-integer": ({"cases": 2.5}, r"cases: must be an integer, got 2\.5"),
    "cases-zero": ({"cases": 0}, r"cases: must lie in \[1, 1000000\], got 0"),
    "case-timeout-not-positive": ({"case_timeout": -1.0}, r"case_timeout: must be > 0 \[s\], got -1"),
    "stop-time-not-finite": ({"stop_time": float("inf")}, r"stop_time: must be finite, got inf"),
    "stop-time-not-a-number": ({"stop_time": "long"}, r"stop_time: expected a number, got 'long'"),
    "name-too-long": ({"name": "n" * 41}, r"name: must be 1 to 40 letters.*results/campaign-<name>"),
    "name-a-folder-path": ({"name": "a/b"}, r"name: must be 1 to 40 letters.*got 'a/b'"),
    "seed-negative": ({"seed": -1}, r"seed: must be an integer in \[0, 2\*\*63\), got -1"),
    "seed-not-an-integer": ({"seed": 1.5}, r"seed: must be an integer in \[0, 2\*\*63\), got 1\.5"),
    "a-range-beyond-d-max": ({"perturbations": {"constant": {"value": [-0.7, 0.0]}}},
                             r"perturbations\.constant\.value: must lie in \[-0\.6, 0\.6\] \(\|d_i\| <= d_max"),
    "scenario-not-a-name": ({"scenario": 5}, r"scenario: expected a preset name, a scenario file or a table, got 5"),
}


@pytest.mark.parametrize("rule", sorted(CAMPAIGN_VALUES))
def test_a_campaign_value_breaking_a_rule_is_refused_before_any_case(tmp_path, monkeypatch, capsys, rule):
    monkeypatch.chdir(tmp_path)
    changes, problem = CAMPAIGN_VALUES[rule]
    _write_campaign(tmp_path, **changes)
    _refused(capsys, tmp_path, ["sweep", "campaign.toml"], rf"bad campaign: {problem}", {"campaign.toml"})


@pytest.mark.parametrize("rule", sorted(FILES))
def test_a_campaign_file_or_preset_breaking_a_rule_is_refused(tmp_path, monkeypatch, capsys, rule):
    """The same file and preset rules as the scenario's (a name of 300 characters: issue 18, was an OSError)."""
    monkeypatch.chdir(tmp_path)
    make, name, problem = FILES[rule]
    _make(tmp_path, make, name)
    inputs = {p.name for p in tmp_path.iterdir()}
    _refused(capsys, tmp_path, ["sweep", name], "bad campaign: .*" + problem.format(what="campaign"), inputs)


def test_a_name_of_300_characters_is_refused_alike_by_run_and_sweep(tmp_path, monkeypatch, capsys):
    """Issue 18: ``sweep`` exited 1 with an OSError where ``run --scenario`` exited 2."""
    monkeypatch.chdir(tmp_path)
    lines = []
    for argv in (["run", "--scenario", "x" * 300], ["sweep", "x" * 300]):
        assert main(argv) == EXIT_USAGE
        lines.append(capsys.readouterr().err)
    assert [line.split(": ", 3)[2:] for line in lines] == [
        ["bad scenario", f"'{'x' * 12}...{'x' * 13}': cannot be read as a scenario file (File name too long)\n"],
        ["bad campaign", f"'{'x' * 12}...{'x' * 13}': cannot be read as a campaign file (File name too long)\n"]]
    assert list(tmp_path.iterdir()) == []


# ----------------------------------------------------------------------------------------------- command-line values
CLI_VALUES = {
    "run-stop-time-not-finite": (["run", "--stop-time", "nan"], r"bad scenario: the run's stop_time = nan: "
                                                               r"stop_time: must be finite, got nan"),
    "run-stop-time-beyond-the-float-range": (["run", "--stop-time", "1e400"], r"stop_time: must be finite, got inf"),
    "run-step-zero": (["run", "--step", "0"], r"bad scenario: the run's step_size = 0\.0: step_size: must be > 0"),
    "run-too-many-samples": (["run", "--step", "1e-6"], r"stop_time / step_size = .* exceeds the limit of "
                                                       rf"{MAX_SAMPLES}"),
    "sweep-cases-zero": (["sweep", "default", "--cases", "0"], r"bad option: cases: must lie in \[1, 1000000\]"),
    "sweep-cases-of-401-digits": (["sweep", "default", "--cases", "1" + "0" * 400],
                                  r"bad option: cases: magnitude must be at most 1e\+09"),
    "sweep-seed-negative": (["sweep", "default", "--seed", "-1"], r"bad option: seed: must be an integer in \[0, "),
    "sweep-stop-time-not-finite": (["sweep", "default", "--stop-time", "inf"],
                                   r"bad option: stop_time: must be finite, got inf"),
    "sweep-workers-zero": (["sweep", "default", "--workers", "0"], r"bad campaign: --workers: must lie in \[1, "),
}


@pytest.mark.parametrize("rule", sorted(CLI_VALUES))
def test_a_command_line_value_breaking_a_rule_is_refused_before_any_work(tmp_path, monkeypatch, capsys, rule):
    monkeypatch.chdir(tmp_path)
    argv, problem = CLI_VALUES[rule]
    _refused(capsys, tmp_path, argv, problem, set())


# ----------------------------------------------------------------------------------------------- the limits
def test_the_seed_limit_is_the_range_of_the_fmi_integer():
    """``fmi2Integer`` is a C ``int``: the FMI Integer range is its range, and the largest seed fits it."""
    bits = 8 * ctypes.sizeof(ctypes.c_int)
    assert FMI_INTEGER == (-2 ** (bits - 1), 2 ** (bits - 1) - 1)
    assert ctypes.c_int(MAX_SEED).value == MAX_SEED and ctypes.c_int(MAX_SEED + 1).value != MAX_SEED + 1


def test_a_seed_at_the_limit_is_accepted_and_one_beyond_refused():
    data = copy.deepcopy(PAPER)
    data["perturbations"]["d1"] = _random_profile(MAX_SEED)
    assert Scenario.from_dict(data).d1.seed == MAX_SEED
    data["perturbations"]["d1"] = _random_profile(MAX_SEED + 1)
    with pytest.raises(ValueError, match=r"^perturbations\.d1\.seed: "):
        Scenario.from_dict(data)

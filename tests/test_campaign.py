"""Campaign files (orchestrator/campaign.py, issue 9 item 1) and the pure parts of the campaign report: validation
with one-line errors, sampling as a pure function of (seed, case), the admissible set of the default campaign, the
Wilson intervals, outcomes, and the table written and read back in both formats."""

from __future__ import annotations

import math
import os
import re
import subprocess
import sys
import tomllib
from pathlib import Path

import numpy as np
import pytest
from conftest import check_whole_steps_message

from fmu_src.scenario import Scenario
from orchestrator import campaign as C
from orchestrator import sweep_report as R
from orchestrator.cli import EXIT_USAGE, main

EXE = Path(sys.executable).parent / "unicycle-cosim"
SMALL = """
name = "small"
scenario = "paper"
cases = 30
seed = 7
stop_time = 5.0

[initial]
x = [-1.5, 1.5]
y = [-1.5, 1.5]
heading_error = [-1.0, 1.0]

[perturbations.sinusoid]
offset = [-0.3, 0.3]
amplitude = [0.0, 0.6]
frequency = [0.1, 5.0]

[reference.circle]
radius = [0.5, 1.0]
speed = [0.2, 0.4]
direction = "clockwise"
"""


@pytest.fixture(scope="module")
def default():
    return C.load("default")


def _doc(text: str = SMALL) -> dict:
    return tomllib.loads(text)


def test_the_default_campaign(default):
    assert (default.name, default.cases, default.variants, default.engine) == ("default", 1000, ("corrected",),
                                                                                 "in-process")
    assert default.base.name == "paper" and default.stop_time == 40.0
    assert default.criteria == ((0.05, 20.0), (0.01, 30.0))
    assert set(default.perturbations) == {"constant", "sinusoid", "piecewise_random"}
    assert set(default.reference) == {"figure_eight", "circle"}


def test_sampling_is_a_pure_function_of_seed_and_case(default):
    again = C.load("default")
    assert [again.sample(i) for i in (999, 3, 0)] == [default.sample(i) for i in (999, 3, 0)]
    assert default.sample(3) != default.sample(4)
    other = default.with_overrides(seed=default.seed + 1)
    assert other.sample(3) != default.sample(3)
    assert default.with_overrides(cases=5).sample(3) == default.sample(3)  # the case count changes nothing drawn
    with pytest.raises(IndexError):
        default.sample(1000)


def test_default_cases_lie_in_the_admissible_set(default):
    """Start poses in |x|, |y| <= 1.5 with the whole circle of headings, |d_i(t)| <= d_max = 0.6 for each of the
    three kinds, figure-eights and circles inside the workspace; each case is a valid scenario."""
    from plant_model.perturbations import perturbation_from_dict

    kinds, refs, poses = set(), set(), []
    for i in range(300):
        s = default.sample(i)
        poses.append(s["pose"])
        for d in ("d1", "d2"):
            kinds.add(s[d]["kind"])
            lo, hi = perturbation_from_dict(s[d]).bounds()
            assert -0.6 <= lo <= hi <= 0.6, s[d]
        refs.add(s["reference"]["kind"])
    poses = np.array(poses)
    assert np.all(np.abs(poses[:, :2]) <= 1.5)
    assert poses[:, 2].min() < -3.0 and poses[:, 2].max() > 3.0
    assert kinds == {"constant", "sinusoid", "piecewise_random"} and refs == {"figure_eight", "circle"}
    for i in range(0, 300, 15):
        sc = Scenario.from_dict(default.scenario_dict(i))
        assert sc.reference_bounds["x_d_abs_max"] < 1.6 and sc.reference_bounds["y_d_abs_max"] < 1.6
        assert sc.pose0 == tuple(default.sample(i)["pose"])


def test_heading_error_and_fixed_choices():
    c = C.Campaign.from_dict(_doc())
    for i in range(c.cases):
        s = c.sample(i)
        ref = Scenario.from_dict(c.scenario_dict(i)).reference().sample(0.0)
        assert -1.0 <= ref.theta - s["pose"][2] <= 1.0
        assert s["reference"]["kind"] == "circle" and s["reference"]["omega"] < 0  # clockwise
        assert 0.2 <= s["reference"]["radius"] * -s["reference"]["omega"] <= 0.4 + 1e-12
        for d in ("d1", "d2"):
            p = s[d]
            assert p["kind"] == "sinusoid" and abs(p["offset"]) + p["amplitude"] <= 0.6 + 1e-12
            assert p["phase"] == 0.0


def test_the_toml_round_trip(default, tmp_path):
    """The resolved campaign (base scenario as a table) written as TOML reads back as the same campaign, and a
    reproducer scenario written the same way is the case's scenario."""
    text = C.toml_text(default.to_dict(), header="a header\nof two lines")
    assert text.startswith("# a header\n# of two lines\n")
    assert C.Campaign.from_dict(tomllib.loads(text)) == default
    case = default.scenario_dict(17)
    assert tomllib.loads(C.toml_text(case)) == case
    assert tomllib.loads(C.toml_text({"s": 'a"b\\c\n\x01\x7f\té'}))["s"] == 'a"b\\c\n\x01\x7f\té'


def test_a_campaign_file_names_its_scenario_relative_to_itself(tmp_path):
    (tmp_path / "sub").mkdir()
    data = Scenario.preset("paper").to_dict()
    data["name"] = "mine"
    (tmp_path / "sub" / "mine.toml").write_text(C.toml_text(data))
    (tmp_path / "sub" / "c.toml").write_text(SMALL.replace('scenario = "paper"', 'scenario = "mine.toml"'))
    assert C.load(tmp_path / "sub" / "c.toml").base.name == "mine"


@pytest.mark.parametrize("change, message", [
    (lambda d: d.update(cases=0), r"^cases: must lie in \[1, 1000000\]"),
    (lambda d: d.update(cases=2.5), r"^cases: must be an integer"),
    (lambda d: d.update(seed=-1), r"^seed: must be an integer in \[0, 2\*\*63\)"),
    (lambda d: d.update(seed=True), r"^seed: "),
    (lambda d: d.update(name="a/b"), r"^name: must be 1 to 40 letters"),
    (lambda d: d.update(variants=["nope"]), r"^variants: expected a list of distinct variants"),
    (lambda d: d.update(variants=[]), r"^variants: "),
    (lambda d: d.update(engine="native"), r"^engine: must be one of in-process, fmpy"),
    (lambda d: d.update(stop_time=5.0005), r"^stop_time: stop_time: 5.0005 s is not a whole number of steps"),
    (lambda d: d.update(stop_time=float("nan")), r"^stop_time: must be finite, got nan$"),
    (lambda d: d.update(case_timeout=0), r"^case_timeout: must be > 0"),
    (lambda d: d.update(scenario="no-such-preset"), r"^scenario: unknown scenario preset"),
    (lambda d: d.update(extra=1), r"^campaign: unknown key\(s\) 'extra'"),
    (lambda d: d.pop("seed"), r"^campaign: missing key\(s\) seed"),
    (lambda d: d["initial"].update(x=[-1.7, 0.0]), r"^initial.x: must lie in \[-1.6, 1.6\] \(the workspace\)"),
    (lambda d: d["initial"].update(y=[1.0, 0.5]), r"^initial.y: the range is empty or inverted"),
    (lambda d: d["initial"].update(theta=0.0), r"^initial: give exactly one of theta"),
    (lambda d: d["initial"].update(x=[0, 1, 2]), r"^initial.x: expected a number or \[lower, upper\]"),
    (lambda d: d["initial"].update(x="far"), r"^initial.x: expected a number"),
    (lambda d: d.update(perturbations={}), r"^perturbations: give at least one of"),
    (lambda d: d["perturbations"].update(constant={"value": [-0.7, 0.0]}),
     r"^perturbations.constant.value: must lie in \[-0.6, 0.6\] \(\|d_i\| <= d_max = 0.6\)"),
    (lambda d: d["perturbations"]["sinusoid"].update(amplitude=[0.4, 0.5]),
     r"^perturbations.sinusoid.amplitude: its lower end 0.4 exceeds d_max - \|offset\| = 0.3"),
    (lambda d: d["perturbations"].update(piecewise_random={"range": [-0.6, 0.6], "hold": [0.0, 1.0]}),
     r"^perturbations.piecewise_random.hold: must be > 0"),
    (lambda d: d["perturbations"].update(piecewise_random={"range": [-0.6, 0.6]}),
     r"^perturbations.piecewise_random: missing key\(s\) hold"),
    (lambda d: d["perturbations"].update(gaussian={}), r"^perturbations: unknown key\(s\) 'gaussian'"),
    (lambda d: d["reference"]["circle"].update(radius=[0.5, 1.6]),
     r"^reference.circle: the reference can reach \|x_d\| = 1.6, .* does not fit inside the workspace"),
    (lambda d: d["reference"]["circle"].update(speed=[0.0, 0.4]), r"^reference.circle.speed: must be > 0"),
    (lambda d: d["reference"]["circle"].update(direction="up"), r"^reference.circle.direction: must be one of"),
    (lambda d: d["reference"].update(figure_eight={"ax": 1.0, "ay": 1.0, "wx": 0.2}),
     r"^reference.figure_eight: give exactly one of wy and wy_over_wx"),
    (lambda d: d["reference"].update(figure_eight={"ax": 1.0, "ay": 1.0, "wx": 0.0, "wy": 0.4}),
     r"^reference.figure_eight.wx: must be > 0"),
    (lambda d: d.update(criteria={"settling": [{"threshold": 0.02, "by": 3.0}]}),
     r"^criteria.settling\[0\].threshold: must be one of the summary's settling thresholds 0.05, 0.01"),
    (lambda d: d.update(criteria={"settling": [{"threshold": 0.05}]}), r"^criteria.settling\[0\]: needs both"),
])
def test_bad_campaigns_are_refused_with_one_line(change, message):
    data = _doc()
    change(data)
    with pytest.raises(C.CampaignError, match=message) as err:
        C.Campaign.from_dict(data)
    assert "\n" not in str(err.value)


@pytest.mark.parametrize("content, message", [
    (b"name = ", r"not valid TOML"),
    (b"\xff\xfe", r"is not UTF-8 text"),
    (SMALL.replace("cases = 30", "cases = -3").encode(), r"cases: must lie in"),
])
def test_the_cli_refuses_a_bad_campaign_file_with_exit_2(tmp_path, capsys, content, message):
    path = tmp_path / "bad.toml"
    path.write_bytes(content)
    assert main(["sweep", str(path), "--quiet"]) == EXIT_USAGE
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("unicycle-cosim: error: bad campaign: ") and re.search(message, err[0])
    assert list(tmp_path.iterdir()) == [path]


@pytest.mark.parametrize("args, message", [
    (["default", "--cases", "0"], r"bad option: cases: must lie in \[1, 1000000\], got 0"),
    (["default", "--stop-time", "-1"], r"bad option: stop_time: "),
    (["default", "--workers", "0", "--out", "o"], r"bad campaign: --workers: must lie in \[1, 256\]"),
    (["default", "--workers", "2", "--scheduler", "tcp://h:1"], r"--workers and --scheduler exclude each other"),
    (["default", "--scheduler", "http://h:1"], r"bad campaign: --scheduler: expected an address"),
    (["nope"], r"bad campaign: unknown campaign preset 'nope'; available: default \(or give a campaign TOML file\)$"),
    (["missing.toml"], r"bad campaign: campaign file not found: missing.toml"),
])
def test_the_cli_refuses_bad_options_with_exit_2(tmp_path, monkeypatch, capsys, args, message):
    monkeypatch.chdir(tmp_path)
    assert main(["sweep", *args, "--quiet"]) == EXIT_USAGE
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and re.search(message, err[0]), err
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("where", ["file", "option"])
def test_a_stop_time_that_is_not_a_whole_number_of_steps_is_named_at_full_precision(tmp_path, monkeypatch, capsys,
                                                                                     where):
    """In a campaign file and as ``sweep --stop-time`` (issue 17): the value as typed, suggestions that work."""
    monkeypatch.chdir(tmp_path)
    if where == "file":
        data = tomllib.loads((Path(C.__file__).parent / "campaigns" / "default.toml").read_text())
        data["stop_time"] = 40.00001
        (tmp_path / "c.toml").write_text(C.toml_text(data))
        args, prefix = ["c.toml"], "bad campaign: stop_time: "
    else:
        args, prefix = ["default", "--stop-time", "40.00001"], "bad option: stop_time: "
    assert main(["sweep", *args, "--quiet"]) == EXIT_USAGE
    line = capsys.readouterr().err.strip()
    assert "\n" not in line and line.startswith(f"unicycle-cosim: error: {prefix}stop_time: 40.00001 s "), line
    check_whole_steps_message(line, "40.00001")


def test_a_campaign_file_that_is_a_fifo_is_named_as_such(tmp_path, monkeypatch, capsys):
    """Never opened (reading would wait for a writer), never called missing."""
    monkeypatch.chdir(tmp_path)
    os.mkfifo(tmp_path / "c.toml")
    assert main(["sweep", "c.toml", "--quiet"]) == EXIT_USAGE
    assert capsys.readouterr().err == ("unicycle-cosim: error: bad campaign: c.toml: is not a regular file (a FIFO, "
                                       "socket or device), so it cannot be a campaign file\n")


def test_an_empty_campaign_is_a_clear_error(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    assert main(["sweep", "", "--quiet"]) == EXIT_USAGE
    assert capsys.readouterr().err == ("unicycle-cosim: error: bad campaign: the campaign is empty (''); give a "
                                       "preset (default) or a campaign TOML file\n")
    assert list(tmp_path.iterdir()) == []


def test_a_foreign_folder_is_refused_before_any_work(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "mine").mkdir()
    (tmp_path / "mine" / "notes.txt").write_text("keep")
    assert main(["sweep", "default", "--out", "mine", "--quiet"]) == EXIT_USAGE
    assert "holds files unicycle-cosim did not write" in capsys.readouterr().err
    assert [p.name for p in (tmp_path / "mine").iterdir()] == ["notes.txt"]


def test_sweep_help_is_fast_to_start():
    """--help of the sweep sub-command imports neither dask nor the controller (lazy imports in the CLI)."""
    code = ("import sys; from orchestrator.cli import main\n"
            "try:\n    main(['sweep', '--help'])\nexcept SystemExit:\n    pass\n"
            "print(sorted(m for m in ('distributed', 'dask', 'casadi', 'cvxpy', 'matplotlib') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip().splitlines()[-1] == "[]"
    assert "--scheduler ADDRESS" in out and "--resume" in out


# ----------------------------------------------------------------------------------------------- report parts
def test_wilson_intervals_match_published_values():
    """Wilson (1927) score intervals at 95 %: 0/10 -> [0, 0.2775], 10/10 -> [0.7225, 1], 5/10 -> [0.2366, 0.7634],
    81/263 -> [0.2553, 0.3662] (Newcombe 1998, Table I, example with 81 of 263)."""
    assert R.wilson(0, 10) == pytest.approx((0.0, 0.2775), abs=1e-4)
    assert R.wilson(10, 10) == pytest.approx((0.7225, 1.0), abs=1e-4)
    assert R.wilson(5, 10) == pytest.approx((0.2366, 0.7634), abs=1e-4)
    assert R.wilson(81, 263) == pytest.approx((0.2553, 0.3662), abs=1e-4)
    assert R.wilson(0, 0) == (0.0, 1.0)


def _summary(satisfied=True, finite=True, s05=3.0, s01=4.0, tracked=True):
    return {"constraints": {"satisfied": satisfied}, "finite": finite,
            "tracking": {"tracked": tracked, "settling_time_0.05": s05, "settling_time_0.01": s01}}


@pytest.mark.parametrize("summary, criteria, expected", [
    (None, (), "error"),
    (_summary(satisfied=False), (), "violated"),
    (_summary(finite=False), (), "violated"),
    (_summary(), (), "ok"),
    (_summary(s05=None, s01=None, tracked=False), (), "not settled"),
    (_summary(s01=None), ((0.05, 20.0),), "ok"),
    (_summary(s01=None), ((0.05, 20.0), (0.01, 30.0)), "not settled"),
    (_summary(s05=21.0, s01=22.0), ((0.05, 20.0),), "not settled"),
    (_summary(s05=4.5, s01=4.9), ((0.05, 20.0), (0.01, 30.0)), "ok"),   # by clipped to the 5 s stop time
])
def test_outcomes(summary, criteria, expected):
    assert R.outcome(summary, criteria, 5.0) == expected


ROWS = [
    {"case": 0, "variant": "corrected", "outcome": "ok", "x": 0.1, "n": 3, "flag": True, "error": 'a, "b"\nc',
     "maybe": None, "big": 2 ** 63 - 1},
    {"case": 1, "variant": "paper", "outcome": "error", "x": 1e-300, "n": 4, "flag": False, "error": "1",
     "maybe": 2.5, "extra": "only here"},
    {"case": 2, "variant": "paper", "outcome": "12", "x": -0.0, "n": 5, "flag": None, "d1.kind": "2",
     "maybe": 3},
]


@pytest.mark.parametrize("fmt", ["parquet", "csv"])
def test_the_table_reads_back_exactly(tmp_path, fmt):
    """Every value type of a row (bool, int up to 2**63-1, float to the last bit, text with commas, quotes and
    newlines, numbers in text columns, missing) comes back from the table file; CSV is the fallback without pyarrow."""
    path = tmp_path / R.TABLE_NAMES[fmt]
    R.write_table(ROWS, path, fmt)
    back = [{k: v for k, v in r.items() if v is not None} for r in R.read_table(path)]
    expected = [{k: v for k, v in r.items() if v is not None} for r in ROWS]
    expected[2]["maybe"] = 3.0
    for got, want in zip(back, expected):
        assert got == want
        assert all(type(got[k]) is type(want[k]) for k in want)
    assert math.copysign(1.0, back[2]["x"]) == -1.0


def test_without_pyarrow_the_table_is_csv(monkeypatch):
    monkeypatch.setitem(sys.modules, "pyarrow.parquet", None)
    assert R.table_format() == "csv"


# ----------------------------------------------------------------------------------------------- table references
TABLE = """
name = "laps"
scenario = "lap"
cases = 8
seed = 3
stop_time = 10.0

[initial]
x = [-1.0, 1.0]
y = [-1.0, 1.0]
heading_error = [-1.0, 1.0]

[perturbations.constant]
value = [-0.6, 0.6]

[reference.table]
file = "lap.csv"
periodic = true
scale = [0.8, 1.0]
time_scale = [1.0, 1.5]
"""


@pytest.fixture
def lap_folder(tmp_path):
    from importlib import resources

    (tmp_path / "lap.csv").write_text(resources.files("fmu_src").joinpath("scenarios/lap.csv").read_text())
    return tmp_path


def test_a_table_reference_campaign_scales_the_waypoints(lap_folder):
    """[reference.table]: the waypoints of a CSV next to the campaign file, positions times ``scale`` and times
    times ``time_scale``, both drawn per case and recorded as parameters; each case is a valid scenario."""
    (lap_folder / "c.toml").write_text(TABLE)
    c = C.load(lap_folder / "c.toml")
    lap = Scenario.preset("lap").reference_spec
    for i in range(c.cases):
        p, ref = c.parameters(i), c.scenario_dict(i)["reference"]
        assert p["reference.kind"] == "table" and 0.8 <= p["reference.scale"] <= 1.0
        assert 1.0 <= p["reference.time_scale"] <= 1.5
        assert ref["t"] == [t * p["reference.time_scale"] for t in lap["t"]]
        assert ref["x"] == [x * p["reference.scale"] for x in lap["x"]] and ref["periodic"] is True
        Scenario.from_dict(c.scenario_dict(i))
    assert C.Campaign.from_dict(tomllib.loads(C.toml_text(c.to_dict()))).sample(5) == c.sample(5)


@pytest.mark.parametrize("changes, message", [
    ({"scale = [0.8, 1.0]": "scale = [0.8, 1.4]"},
     "at scale = 1.4, time_scale = 1: reference: the trajectory leaves the workspace"),
    ({'file = "lap.csv"': 'file = "none.csv"'}, "waypoint file"),
    ({"periodic = true": "periodic = false", "stop_time = 10.0": "stop_time = 25.0"},
     "at scale = 0.8, time_scale = 1: reference: "),
])
def test_a_table_campaign_is_checked_at_the_corners_of_its_ranges(lap_folder, changes, message):
    """The largest scale leaves the workspace; a missing file; a lap that is not periodic and, at the smallest
    time scale, ends (20 s) before the 25 s stop time."""
    text = TABLE
    for old, new in changes.items():
        text = text.replace(old, new)
    (lap_folder / "c.toml").write_text(text)
    with pytest.raises(C.CampaignError, match=r"^reference.table: ") as err:
        C.load(lap_folder / "c.toml")
    assert message in str(err.value) and "\n" not in str(err.value)

"""Tests of the table reference (``kind = "table"``, issue 9 item 4): waypoints (t, x, y) interpolated by C2 cubic
splines, in-process (fmu_src.reference.Table), in a scenario (a waypoint CSV next to the scenario file) and in the
reference FMU (the waypoints carried as a resource).

Expected values come from an independent evaluation of the splines (scipy's own ``CubicSpline`` object, its
derivatives by ``nu``, v_d and w_d written out here from eq. (3)) or from finite differences, never from the
module's formulas.
"""

from __future__ import annotations

import copy
import math
import warnings
from pathlib import Path

import numpy as np
import pytest
from conftest import fmi2_callbacks
from scipy.interpolate import CubicSpline

from fmu_src.reference import MAX_WAYPOINTS, parse_waypoints, reference_from_dict
from fmu_src.scenario import Scenario, ScenarioError
from fmu_src.validation import MAX_FILE_BYTES
from orchestrator.campaign import toml_text

# an open path (natural ends) and a closed lap (periodic), both inside |x|, |y| <= 1.6 at speeds like the paper's
OPEN = {"kind": "table", "t": [0.0, 3.0, 5.5, 9.0, 12.0, 16.0, 20.0],
        "x": [-1.2, -0.6, 0.1, 0.7, 1.1, 0.6, -0.2], "y": [-0.9, -0.2, 0.1, -0.3, 0.4, 1.0, 1.2]}
LAP = {"kind": "table", "t": [0.0, 2.5, 5.0, 7.5, 10.0, 12.5, 15.0, 17.5, 20.0],
       "x": [1.2, 0.8, 0.0, -0.9, -1.2, -0.9, 0.0, 0.8, 1.2], "y": [0.0, 0.8, 1.0, 0.6, 0.0, -0.6, -1.0, -0.8, 0.0],
       "periodic": True}
TABLES = {"open": OPEN, "periodic": LAP}


def _independent(spec):
    """scipy's spline object for the table and (v_d, w_d) from its derivatives by eq. (3)."""
    cs = CubicSpline(spec["t"], np.column_stack([spec["x"], spec["y"]]),
                     bc_type="periodic" if spec.get("periodic") else "natural")

    def signals(t):
        t = np.mod(t, spec["t"][-1]) if spec.get("periodic") else t
        d1, d2 = cs(t, 1), cs(t, 2)
        speed2 = d1[..., 0] ** 2 + d1[..., 1] ** 2
        return np.sqrt(speed2), (d1[..., 0] * d2[..., 1] - d1[..., 1] * d2[..., 0]) / speed2

    return cs, signals


def _base() -> dict:
    return copy.deepcopy(Scenario.preset("paper").to_dict())


def _with(reference: dict, stop_time: float = 20.0) -> dict:
    data = _base()
    data["reference"] = copy.deepcopy(reference)
    data["stop_time"] = stop_time
    return data


# ----------------------------------------------------------------------------------------------- the splines
@pytest.mark.parametrize("kind", TABLES)
def test_the_reference_passes_through_the_waypoints_on_scipys_spline(kind):
    spec = TABLES[kind]
    ref = reference_from_dict(spec)
    cs, signals = _independent(spec)
    t = np.linspace(0.0, 2.5 * spec["t"][-1] if kind == "periodic" else spec["t"][-1], 2001)
    xy = cs(np.mod(t, spec["t"][-1]) if kind == "periodic" else t)
    v, w = signals(t)
    for k in range(0, len(t), 7):
        s = ref.sample(float(t[k]))
        assert (s.x, s.y) == pytest.approx(tuple(xy[k]), abs=1e-12)
        assert (s.v, s.omega) == pytest.approx((v[k], w[k]), rel=1e-11, abs=1e-12)
    for ti, xi, yi in zip(spec["t"], spec["x"], spec["y"]):
        s = ref.sample(ti)
        assert (s.x, s.y) == pytest.approx((xi, yi), abs=1e-12)


@pytest.mark.parametrize("kind", TABLES)
def test_v_d_omega_d_and_theta_d_are_continuous_at_every_waypoint(kind):
    """Left and right of each waypoint (and of the lap's end, for the periodic table) the signals differ by
    O(h), while w_d' jumps there (a piecewise cubic): the test can tell a jump from continuity."""
    spec = TABLES[kind]
    ref = reference_from_dict(spec)
    knots = spec["t"][1:-1] + ([spec["t"][-1], 2 * spec["t"][-1]] if kind == "periodic" else [])
    h = 1e-7
    jumps = []
    for tk in knots:
        for t in (tk - 1e-3, tk - h):  # walk up to the knot, so that theta_d is unwrapped along the way
            ref.sample(t)
        left = ref.sample(tk - h)
        right = ref.sample(tk + h)
        for name in ("v", "omega", "theta"):
            assert abs(getattr(right, name) - getattr(left, name)) < 20 * h, (tk, name)
        dw = [(ref.sample(tk + s + 1e-5).omega - ref.sample(tk + s).omega) / 1e-5 for s in (-2e-5, 1e-5)]
        jumps.append(abs(dw[1] - dw[0]))
    assert max(jumps) > 1e-3  # w_d' does jump at the waypoints: a step of 1e-3 would have shown in the check above


def test_the_natural_ends_start_and_end_straight_at_constant_speed():
    """The end condition chosen (natural): x'' = y'' = 0 at both ends, so w_d = 0 and v_d' = 0 there."""
    ref = reference_from_dict(OPEN)
    for t, inward in ((0.0, 1.0), (OPEN["t"][-1], -1.0)):
        assert ref.sample(t).omega == pytest.approx(0.0, abs=1e-12)
        assert (ref.sample(t + inward * 1e-6).v - ref.sample(t).v) / 1e-6 == pytest.approx(0.0, abs=1e-5)


def test_a_lap_winds_theta_d_by_two_pi_each_time():
    ref = reference_from_dict(LAP)
    first = ref.sample(3.3).theta
    for lap in range(1, 4):
        for t in np.arange(0.0, 20.0, 0.5):
            ref.sample(lap * 20.0 - 20.0 + 3.3 + float(t))
        assert ref.sample(3.3 + 20.0 * lap).theta == pytest.approx(first + 2 * math.pi * lap, abs=1e-9)


@pytest.mark.parametrize("kind", TABLES)
def test_bounds_match_a_dense_sampling_of_scipys_spline(kind):
    spec = TABLES[kind]
    rb = reference_from_dict(spec).bounds(40.0 if kind == "periodic" else spec["t"][-1])
    cs, signals = _independent(spec)
    t = np.linspace(0.0, spec["t"][-1], 2_000_001)  # 1e-5 s apart
    v, w = signals(t)
    xy = cs(t)
    # the refined extrema lie beyond every sample, and within the sampling's error (v'' h^2 / 8 < 1e-9) of the best
    assert rb["v_d_min"] <= v.min() + 1e-12 and rb["v_d_min"] >= v.min() - 1e-9
    assert rb["v_d_max"] >= v.max() - 1e-12 and rb["v_d_max"] <= v.max() + 1e-9
    assert rb["omega_d_max"] >= np.abs(w).max() - 1e-12 and rb["omega_d_max"] <= np.abs(w).max() + 1e-8
    assert rb["t_v_d_min"] == pytest.approx(t[np.argmin(v)], abs=2e-5)
    assert rb["x_d_abs_max"] == pytest.approx(np.abs(xy[:, 0]).max(), abs=1e-6)
    assert rb["y_d_abs_max"] == pytest.approx(np.abs(xy[:, 1]).max(), abs=1e-6)


def test_an_extremum_at_a_waypoint_is_found_where_w_d_has_a_kink():
    """|w_d| has a corner at a waypoint where w_d' jumps; its largest value there is a grid value, not refined
    away: over an asymmetric open table the maximum of |w_d| sits at a waypoint or between them, and dense sampling
    agrees with the bound either way (here at the waypoint t = 1)."""
    spec = {"kind": "table", "t": [0.0, 1.0, 2.0], "x": [0.0, 0.5, 1.0], "y": [0.0, 0.3, 0.0]}
    rb = reference_from_dict(spec).bounds(2.0)
    _, signals = _independent(spec)
    t = np.linspace(0.0, 2.0, 400_001)
    assert rb["omega_d_max"] == pytest.approx(np.abs(signals(t)[1]).max(), rel=1e-9)
    assert rb["t_omega_d_max"] == 1.0


def test_an_open_table_is_defined_on_its_span_only():
    ref = reference_from_dict(OPEN)
    ref.sample(20.0)
    with pytest.raises(ValueError, match=r"^reference: t = 20.1 s lies outside .*\[0, 20\] s"):
        ref.sample(20.1)
    with pytest.raises(ValueError, match="outside"):
        ref.bounds(21.0)
    assert ref.end_time == 20.0 and reference_from_dict(LAP).end_time == math.inf


# ----------------------------------------------------------------------------------------------- refusals
@pytest.mark.parametrize("change, message", [
    ({"t": [0.0, 1.0, 1.0, 3.0]}, r"^reference\.t\[2\]: t = 1 s repeats .*\(a duplicate time\)"),
    ({"t": [0.0, 2.0, 1.0, 3.0]}, r"^reference\.t\[2\]: .*\(a decreasing time\)"),
    ({"t": [0.0, 1.0, math.nan, 3.0]}, r"^reference\.t\[2\]: must be a finite number, got nan"),
    ({"y": [0.0, 0.2, math.inf, 0.0]}, r"^reference\.y\[2\]: must be a finite number, got inf"),
    ({"x": [0.0, 0.5, 0.5, 1.0], "y": [0.0, 0.2, 0.2, 0.0]}, r"^reference\.x\[2\]: .* repeats the position .*a stop"),
    ({"x": [0.0, 0.5, 0.0, -0.5], "y": [0.0, 0.0, 0.0, 0.0]}, r"^reference: the spline .* stops: v_d falls to .* between the waypoints at 0 and 1 s"),
    ({"t": [1.0, 2.0, 3.0, 4.0]}, r"^reference\.t\[0\]: the first waypoint's time must be 0"),
    ({"t": [0.0], "x": [0.0], "y": [0.0]}, r"^reference: a table needs at least 2 waypoints"),
    ({"t": [0.0, 1.0, 2.0]}, r"^reference: the columns t, x, y must have the same length"),
    ({"t": "0 1 2 3"}, r"^reference\.t: expected a list of numbers, got '0 1 2 3'$"),
    ({"periodic": True}, r"^reference\.periodic: a periodic table must end on its first waypoint"),
    ({"periodic": 1}, r"^reference\.periodic: expected true or false, got 1$"),
    ({"file": "a.csv"}, r"^reference\.file: a waypoint file is read by Scenario\.from_toml"),
    ({"speed": 1.0}, r"^reference: unknown key\(s\) 'speed' for kind 'table'"),
    ({c: list(range(MAX_WAYPOINTS + 1)) for c in "txy"}, r"^reference: a table has at most 10000 waypoints"),
    ({"t": [0.0, 1e-300, 2e-300, 3e-300]}, r"^reference: the spline through the waypoints overflows"),
])
def test_bad_waypoints_are_refused_in_one_line_naming_the_waypoint(change, message):
    spec = {"kind": "table", "t": [0.0, 1.0, 2.0, 3.0], "x": [0.0, 0.5, 1.0, 1.5], "y": [0.0, 0.2, 0.0, 0.2],
            **change}
    with pytest.raises(ValueError, match=message) as info:
        reference_from_dict(spec)
    assert "\n" not in str(info.value)
    with pytest.raises(ScenarioError, match=message):  # the scenario refuses it with the same message
        Scenario.from_dict(_with(spec, 3.0))


@pytest.mark.parametrize("reference, message", [
    ({**OPEN, "x": [-1.2, -0.6, 0.1, 1.7, 1.1, 0.6, -0.2]},
     r"^reference: the trajectory leaves the workspace .*: the waypoint at t = 9 s, \(1\.7, -0\.3\), lies outside"),
    ({"kind": "table", "t": [0.0, 2.0, 4.0, 6.0], "x": [-0.5, 1.5, 1.2, -0.5], "y": [-1.0, -0.5, 0.0, 0.5]},
     r"^reference: the trajectory leaves the workspace .*: max \|x_d\| = 1\.65786 \(\|x\| <= 1\.6 allowed\)"),
    (OPEN, r"^reference: the waypoint table ends at t = 20 s, before stop_time = 30 s; .*periodic = true"),
])
def test_a_table_leaving_the_workspace_or_ending_early_is_refused(reference, message):
    """The second table has every waypoint inside; its spline overshoots |x| = 1.6 between 2 s and 4 s."""
    with pytest.raises(ScenarioError, match=message):
        Scenario.from_dict(_with(reference, 30.0 if reference is OPEN else reference["t"][-1]))


# ----------------------------------------------------------------------------------------------- waypoint files
def _lap_toml(folder: Path, csv_text: str | None, file_name: str = "lap.csv", **reference) -> Path:
    data = _base()
    data["reference"] = {"kind": "table", "file": file_name, "periodic": True, **reference}
    path = folder / "scenario.toml"
    path.write_text(toml_text(data))
    if csv_text is not None:
        (folder / "lap.csv").write_text(csv_text)
    return path


_LAP_CSV = "t,x,y\n" + "".join(f"{t},{x},{y}\n" for t, x, y in zip(LAP["t"], LAP["x"], LAP["y"]))


def test_a_waypoint_file_is_read_relative_to_the_scenario_and_copied_in(tmp_path, monkeypatch):
    path = _lap_toml(tmp_path, "# a comment, then the header\n\n" + _LAP_CSV.replace(",", " , "))
    monkeypatch.chdir("/")
    sc = Scenario.from_toml(path)
    assert sc.reference_spec == {k: LAP[k] for k in ("kind", "t", "x", "y", "periodic")}
    (tmp_path / "lap.csv").unlink()  # the scenario no longer needs the file
    assert Scenario.from_dict(sc.to_dict()) == sc
    assert Scenario.preset("lap").reference_spec == sc.reference_spec  # the shipped example is this lap


@pytest.mark.parametrize("csv_text, message", [
    (_LAP_CSV.replace("5.0,0.0,1.0", "5.0,nan,1.0"), r"lap\.csv: line 4: x must be a finite number, got 'nan'"),
    (_LAP_CSV.replace("7.5,", "5.0,"), r"lap\.csv: line 5, t: t = 5 s repeats .*\(a duplicate time\)"),
    (_LAP_CSV.replace("7.5,-0.9,0.6", "7.5,0.0,1.0"), r"lap\.csv: line 5, x: .*repeats the position.*a stop"),
    (_LAP_CSV.replace("10.0,-1.2,0.0", "10.0,-1.2"), r"lap\.csv: line 6: expected 3 comma-separated values"),
    (_LAP_CSV.replace("10.0", "ten"), r"lap\.csv: line 6: t = 'ten' is not a number"),
    (_LAP_CSV.replace("10.0", "1e12"), r"lap\.csv: line 6, t: magnitude must be at most 1e\+09"),
    ("t,x,y\n", r"lap\.csv: no waypoints"),
    ("\x00\x01binary", r"lap\.csv: line 1: expected 3 comma-separated values t, x, y, got 1"),
    ('t,x,y\n"0.0,1.2,0.0\n', r"lap\.csv: line 2: expected 3 comma-separated values t, x, y, got 1"),
    ("0,1," + "0" * 200_000 + "\n", r"lap\.csv: line 1: not CSV \(field larger than field limit"),
    ("0,1,0\n1,1.5,0\n2,1.5,1\n3,1,1\n",
     r"^reference\.periodic: a periodic table must end on its first waypoint .*\(reference\.file: .*lap\.csv\)$"),
    ("t,x,y\n0,1.2,0\n" + "".join(f"{k},{1.2 * math.cos(k / 40)},{math.sin(k / 40)}\n" for k in range(1, 99999)),
     rf"lap\.csv: is larger than {MAX_FILE_BYTES} bytes \(MAX_FILE_BYTES\)"),
])
def test_a_bad_waypoint_file_is_refused_naming_the_file_and_line(tmp_path, csv_text, message):
    path = _lap_toml(tmp_path, csv_text)
    with pytest.raises(ScenarioError, match=message) as info:
        Scenario.from_toml(path)
    text = str(info.value)
    assert "\n" not in text and text.startswith("reference"), text


def test_a_waypoint_file_that_is_not_utf_8_is_named(tmp_path):
    path = _lap_toml(tmp_path, None)
    (tmp_path / "lap.csv").write_bytes(b"t,x,y\n0,1.2,\xff\n")
    with pytest.raises(ScenarioError, match=r"^reference\.file: .*lap\.csv: is not UTF-8 text .* as CSV requires"):
        Scenario.from_toml(path)


@pytest.mark.parametrize("file_name, message", [
    ("/etc/passwd", "relative to the scenario file's folder"),
    ("../lap.csv", "no '..'"),
    ("lap.txt", r"the name of a \.csv file"),
    (3, r"got 3"),
    ("missing.csv", r"^reference\.file: waypoint file not found: .*missing\.csv"),
    ("sub.csv", r"^reference\.file: .*sub\.csv: is a directory, not a waypoint file"),
])
def test_a_waypoint_file_name_is_a_csv_beside_the_scenario(tmp_path, file_name, message):
    (tmp_path / "sub.csv").mkdir()
    path = _lap_toml(tmp_path, _LAP_CSV, file_name)
    with pytest.raises(ScenarioError, match=message):
        Scenario.from_toml(path)


def test_a_waypoint_file_and_inline_waypoints_together_are_refused(tmp_path):
    with pytest.raises(ScenarioError, match=r"^reference: give the waypoints either in reference\.file or inline"):
        Scenario.from_toml(_lap_toml(tmp_path, _LAP_CSV, t=[0.0, 1.0]))


def test_parse_waypoints_takes_a_header_only_first():
    assert parse_waypoints("0,1,2\n1,2,3\n", "f") == ([0.0, 1.0], [1.0, 2.0], [2.0, 3.0], [1, 2])
    assert parse_waypoints("\ufefft,x,y\r\n0,1,2\r\n", "f") == ([0.0], [1.0], [2.0], [2])  # a spreadsheet's CSV
    with pytest.raises(ValueError, match=r"^f: line 2: t = 't' is not a number"):
        parse_waypoints("0,1,2\nt,x,y\n", "f")


# ----------------------------------------------------------------------------------------------- closed loop
def test_the_corrected_variant_keeps_its_constraints_and_tracks_the_lap():
    from orchestrator.api import run

    sc = Scenario.preset("lap")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        result = run(sc, variant="corrected", engine="in-process")
    s = result.summary
    assert s["constraints"]["satisfied"], s["constraints"]
    for name, (lo, hi) in (("x", sc.x_set), ("y", sc.y_set), ("v", sc.v_set), ("omega", sc.omega_set)):
        values = result.signals[name]
        assert np.all((values >= lo) & (values <= hi)), name
    assert s["tracking"]["settling_time_0.05"] is not None and s["tracking"]["settling_time_0.05"] < 20.0
    assert s["tracking"]["final_error_norm"] < 0.01
    assert s["mpc"]["failures"] == 0


# ----------------------------------------------------------------------------------------------- the FMU
@pytest.fixture(scope="module")
def reference_fmus(tmp_path_factory) -> dict[str, Path]:
    """The reference FMU built as build_all builds it (its start values and resources) for the shipped lap, for
    an open table and for the paper's figure-eight; each extracted."""
    from fmpy import extract

    from fmu_src.fmi.build import build_fmu
    from fmu_src.fmi.package import MODELS, reference_resources, start_values

    scenarios = {"periodic": Scenario.preset("lap"), "open": Scenario.from_dict(_with(OPEN, 20.0)),
                 "paper": Scenario.preset("paper")}
    out = {}
    for name, sc in scenarios.items():
        folder = tmp_path_factory.mktemp(f"reference_{name}")
        fmu = build_fmu(MODELS["UnicycleReference"], folder, resources=reference_resources(sc),
                        start_values=start_values(sc, "corrected")["UnicycleReference"])
        out[name] = (sc, Path(extract(str(fmu), str(folder / "x"))))
    return out


class _Instance:
    OUTPUTS = ("x_d", "y_d", "theta_d", "v_d", "omega_d")

    def __init__(self, folder: Path, **strings):
        from fmpy import read_model_description
        from fmpy.fmi2 import FMU2Slave

        md = read_model_description(str(folder))
        self.vr = {v.name: v.valueReference for v in md.modelVariables}
        self.fmu = FMU2Slave(guid=md.guid, unzipDirectory=str(folder), modelIdentifier=md.coSimulation.modelIdentifier,
                             instanceName="reference")
        self.messages: list[str] = []
        self.callbacks = fmi2_callbacks(lambda env, instance, status, category, message:
                                        self.messages.append(message.decode()))
        self.fmu.instantiate(callbacks=self.callbacks, loggingOn=True)
        self.fmu.setupExperiment(startTime=0.0)
        self.fmu.enterInitializationMode()
        for name, value in strings.items():
            self.fmu.setString([self.vr[name]], [value])

    def outputs(self):
        return self.fmu.getReal([self.vr[n] for n in self.OUTPUTS])

    def close(self):
        self.fmu.terminate()
        self.fmu.freeInstance()


@pytest.mark.parametrize("kind, stop_time", [("periodic", 45.0), ("open", 20.0)])
def test_the_reference_fmu_equals_the_in_process_reference_to_1e_12(reference_fmus, kind, stop_time):
    """Stepped at 10 ms for 45 s (over two laps' ends) or over the open table's whole span."""
    sc, folder = reference_fmus[kind]
    fmu = _Instance(folder)
    fmu.fmu.exitInitializationMode()
    ref = sc.reference()
    h, n = 0.01, round(stop_time / 0.01)
    worst = 0.0
    try:
        for k in range(n + 1):
            r = ref.sample(k * h)
            worst = max(worst, max(abs(a - b) for a, b in zip(fmu.outputs(), (r.x, r.y, r.theta, r.v, r.omega))))
            if k < n:
                fmu.fmu.doStep(currentCommunicationPoint=k * h, communicationStepSize=h)
    finally:
        fmu.close()
    assert worst <= 1e-12
    assert abs(ref.sample(stop_time).theta - ref.sample(0.0).theta) > 1.0  # theta_d moved on: a real comparison


def test_the_open_table_fmu_refuses_a_step_beyond_the_table(reference_fmus):
    from fmpy.fmi1 import FMICallException

    _, folder = reference_fmus["open"]
    fmu = _Instance(folder)
    fmu.fmu.exitInitializationMode()
    fmu.fmu.doStep(currentCommunicationPoint=0.0, communicationStepSize=20.0)
    with pytest.raises(FMICallException):
        fmu.fmu.doStep(currentCommunicationPoint=20.0, communicationStepSize=0.5)
    assert any("t = 20.5 s lies outside the waypoint table's time range [0, 20] s" in m for m in fmu.messages)
    fmu.fmu.freeInstance()


def test_a_host_cannot_choose_a_table_the_fmu_was_not_built_with(reference_fmus):
    """The figure-eight FMU has no waypoints: kind = "table" is refused at initialisation (the host names no
    file; the waypoints exist only as the resource a table scenario's build writes)."""
    from fmpy.fmi1 import FMICallException

    _, folder = reference_fmus["paper"]
    assert not (folder / "resources" / "reference-table.json").exists()
    assert (reference_fmus["periodic"][1] / "resources" / "reference-table.json").is_file()
    fmu = _Instance(folder, kind="table")
    with pytest.raises(FMICallException):
        fmu.fmu.exitInitializationMode()
    assert any("this FMU carries no waypoint table" in m for m in fmu.messages), fmu.messages
    fmu.fmu.freeInstance()

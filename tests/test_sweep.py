"""Robustness campaigns on Dask (issue 9, "What it must show"): a 24-case campaign of the default distributions on
2 local workers, the same numbers as each case run alone through ``orchestrator.run``, the same table from a second
run, from a campaign stopped by Ctrl-C, resumed, killed (SIGKILL) and resumed again, and from a real ``dask
scheduler`` with two ``dask worker`` processes (one of them killed mid-campaign), and without pyarrow; a ``paper``-variant campaign whose
failing cases fail alike when their reproducer runs alone; and the fmpy engine on a worker.

Runs are short (5 s of simulated time, in-process engine) to keep CI cheap.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import procs
import pytest

from fmu_src.scenario import Scenario
from orchestrator import campaign as C
from orchestrator import run
from orchestrator.cli import EXIT_VIOLATION, main
from orchestrator.sweep import exit_status, sweep
from orchestrator.sweep_report import read_table

BIN = Path(sys.executable).parent
EXE, DASK = BIN / "unicycle-cosim", BIN / "dask"
CASES, STOP = 24, 5.0
OPTIONS = ["default", "--cases", str(CASES), "--stop-time", str(STOP), "--quiet"]
#: columns that hold wall-clock times or where a case ran
VOLATILE = {"wall_time_s", "mpc.solve_time_median_s", "mpc.solve_time_p95_s", "mpc.solve_time_max_s", "case_wall_s",
            "worker"}
PATIENCE = 600.0
PNG = b"\x89PNG\r\n\x1a\n"


def _flat(doc: dict, prefix: str = "") -> dict:
    out = {}
    for k, v in doc.items():
        out.update(_flat(v, f"{prefix}{k}.") if isinstance(v, dict) else {f"{prefix}{k}": v})
    return out


def _stable(rows, keep: bool = False) -> list[dict]:
    """Rows without empty cells and (unless ``keep``) without their wall-clock columns."""
    return [{k: v for k, v in r.items() if (keep or k not in VOLATILE) and v is not None} for r in rows]


@pytest.fixture(scope="module")
def campaign():
    return C.load("default").with_overrides(cases=CASES, stop_time=STOP)


@pytest.fixture(scope="module")
def first(campaign, tmp_path_factory):
    """The 24-case campaign through the API on a LocalCluster of 2 worker processes."""
    out = tmp_path_factory.mktemp("first") / "campaign"
    return sweep(campaign, out, workers=2)


def _rows(table: Path) -> list[dict]:
    try:
        return read_table(table)
    except (OSError, ValueError):  # not written yet (the file is replaced whole, never seen half-written)
        return []


def _start(args, cwd: Path) -> subprocess.Popen:
    return subprocess.Popen([str(EXE), "sweep", *args], cwd=cwd, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, start_new_session=True)


def _wait_rows(proc: subprocess.Popen, table: Path, n: int) -> list[dict]:
    """The table's rows once it holds at least ``n`` (``_until``)."""
    return _until(proc, lambda: rows if len(rows := _rows(table)) >= n else None, f"{n} rows")


def _leftovers(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir() if ".partial-" in p.name or ".work-" in p.name)


# ----------------------------------------------------------------------------------------------- 2 local workers
def test_a_24_case_campaign_on_two_local_workers(first, campaign):
    rows = first.rows
    assert [(r["case"], r["variant"]) for r in rows] == [(i, "corrected") for i in range(CASES)]
    counts = first.document["counts"]
    assert counts["total"] == CASES == sum(counts[k] for k in ("ok", "violated", "not settled", "error"))
    for outcome in ("ok", "violated", "not settled", "error"):
        assert counts[outcome] == sum(r["outcome"] == outcome for r in rows)
    for r in rows:
        assert r["attempts"] == 1 and r["error"] is None
        assert r["outcome"] == ("violated" if not r["constraints.satisfied"] else
                                "ok" if r["tracking.settling_time_0.01"] is not None else "not settled")
        s = campaign.sample(r["case"])
        assert [r["x0"], r["y0"], r["theta0"]] == s["pose"] and r["reference.kind"] == s["reference"]["kind"]
        assert r["d1.kind"] == s["d1"]["kind"] and r["d2.kind"] == s["d2"]["kind"] and r["seed"] == campaign.seed
    assert len({r["worker"] for r in rows}) == 2  # both worker processes ran cases
    # the file holds the same rows; campaign.json, reproducers and plots are there
    assert _stable(read_table(first.table), keep=True) == _stable(rows, keep=True)
    doc = json.loads((first.out / "campaign.json").read_text())
    assert doc["counts"] == counts and doc["written_by"] == "unicycle-cosim"
    assert doc["rates"]["constraints_held"]["n"] == CASES - counts["error"]
    failing = sorted(p.name for p in (first.out / "reproducers").glob("*.toml"))
    assert failing == [f"case-{r['case']:06d}-corrected.toml" for r in rows if r["outcome"] != "ok"]
    for name in ("histograms.png", "start_poses.png", "worst_case_trajectory.png", "worst_case_error_norm.png"):
        assert (first.out / name).read_bytes().startswith(PNG)
    assert _leftovers(first.out) == [] and _leftovers(first.out.parent) == []


def test_the_same_numbers_as_each_case_run_alone(first, campaign):
    """Every summary figure of every row is bit-identical to ``orchestrator.run`` of the case alone, wall-clock
    times apart."""
    for r in first.rows:
        alone = run(Scenario.from_dict(campaign.scenario_dict(r["case"])), variant="corrected", engine="in-process")
        flat = _flat(alone.summary)
        assert flat["scenario"] == f"default-case-{r['case']:06d}"
        checked = [k for k in flat if k not in VOLATILE | {"scenario", "variant", "tracking.verdict"}]
        assert len(checked) > 40
        assert {k: r[k] for k in checked} == {k: flat[k] for k in checked}, r["case"]


# ----------------------------------------------------------------------------------------------- stop, kill, resume
def test_a_stopped_then_killed_campaign_resumes_to_the_same_table(first, tmp_path):
    """Ctrl-C (SIGINT to the whole process group, as a terminal sends it): exit 130, one line, no traceback of the
    workers, the finished batches kept; --resume continues, SIGKILL (client and workers) mid-way; --resume again
    finishes without redoing a finished case, with the table of the uninterrupted run."""
    out = tmp_path / "c"
    table = out / "cases.parquet"
    proc = _start([*OPTIONS, "--workers", "2", "--out", str(out)], tmp_path)
    _wait_rows(proc, table, 4)
    os.killpg(proc.pid, signal.SIGINT)
    code = proc.wait(PATIENCE)
    err = proc.stderr.read()
    assert code == 130 and "Traceback" not in err and "KeyboardInterrupt" not in err, err
    lines = [ln for ln in err.splitlines() if ln.strip()]
    match = re.fullmatch(r"unicycle-cosim: interrupted after (\d+) of 24 cases \(kept in .*cases\.parquet; "
                         r"--resume continues\) \(SIGINT\)", lines[-1])
    assert match, err
    stopped = _rows(table)
    assert len(stopped) == int(match.group(1)) and 4 <= len(stopped) < CASES
    assert _leftovers(out) == [] and not (out / "campaign.json").exists()

    proc = _start([*OPTIONS, "--workers", "2", "--out", str(out), "--resume"], tmp_path)
    _wait_rows(proc, table, len(stopped) + 3)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait(PATIENCE)
    killed = _rows(table)
    assert len(killed) < CASES, "the campaign finished before the kill; nothing left to resume"
    by_case = {r["case"]: r for r in killed}
    assert all(by_case[r["case"]] == r for r in stopped)  # what was kept stays, wall times included
    assert _leftovers(tmp_path) == []  # a killed process's staging file may stay in out/ until the next run

    done = subprocess.run([str(EXE), "sweep", *OPTIONS, "--workers", "2", "--out", str(out), "--resume"],
                          cwd=tmp_path, capture_output=True, text=True, timeout=PATIENCE)
    assert done.returncode == exit_status(first.document["counts"]), done.stderr
    final = read_table(table)
    assert _stable(final) == _stable(first.rows)
    kept = {r["case"]: r for r in killed}
    assert [r for r in final if r["case"] in kept] == list(kept.values())  # not redone: same wall times
    doc = json.loads((out / "campaign.json").read_text())
    assert (doc["run"]["resumed_with"], doc["run"]["ran"]) == (len(killed), CASES - len(killed))
    assert doc["counts"] == first.document["counts"]
    assert _leftovers(out) == [] and _leftovers(tmp_path) == []


def test_resume_refuses_another_campaign_and_takes_fewer_cases(first, tmp_path, capsys):
    """--resume with a different seed: exit 2, the folder untouched; with --cases 20: the first 20 rows, none run
    again, and a report of those 20."""
    out = tmp_path / "copy"
    shutil.copytree(first.out, out)
    before = {p.name: p.read_bytes() for p in out.iterdir() if p.is_file()}
    code = main(["sweep", *OPTIONS, "--seed", "1", "--out", str(out), "--resume"])
    assert code == 2
    err = capsys.readouterr().err.strip()
    assert re.fullmatch(r"unicycle-cosim: error: bad campaign: --resume: the campaign in '.*' differs from the one "
                        r"given in seed; give the same campaign file and options as when it started \(only --cases "
                        r"may change\)", err), err
    assert {p.name: p.read_bytes() for p in out.iterdir() if p.is_file()} == before
    fewer = [r for r in first.rows if r["case"] < 20]
    code = main(["sweep", "default", "--cases", "20", "--stop-time", str(STOP), "--quiet", "--out", str(out),
                 "--resume", "--workers", "1"])
    assert code == exit_status({k: sum(r["outcome"] == k for r in fewer) for k in ("error", "violated")})
    assert _stable(read_table(out / "cases.parquet"), keep=True) == _stable(fewer, keep=True)
    doc = json.loads((out / "campaign.json").read_text())
    assert (doc["counts"]["total"], doc["run"]["ran"], doc["campaign"]["cases"]) == (20, 0, 20)


# ----------------------------------------------------------------------------------------------- interrupts (issue 17)
#: a campaign whose cases last long enough (20 s simulated each) that none can finish around the moment a signal
#: is sent, and whose folder never holds a finished case when it was stopped in time
LONG_CASES = ["default", "--cases", "4", "--stop-time", "20", "--quiet"]


def _until(proc: subprocess.Popen, reached, what: str):
    """Poll ``reached()`` every 20 ms (reading /proc costs the machine: the moments waited for last seconds) until
    it gives something true, which is returned; fail if the sweep ends first or takes too long."""
    deadline = time.monotonic() + PATIENCE
    while not (found := reached()):
        if proc.poll() is not None:
            pytest.fail(f"the sweep ended (exit {proc.returncode}) before {what}:\n{proc.stderr.read()}")
        if time.monotonic() > deadline:
            os.killpg(proc.pid, signal.SIGKILL)
            pytest.fail(f"the sweep did not reach {what} in {PATIENCE:.0f} s")
        time.sleep(0.02)
    return found


def _stopped(proc: subprocess.Popen, workers=()) -> str:
    """The one line of a sweep stopped by SIGINT: exit 130, nothing else on stderr (no Dask log line, no
    traceback), and none of its worker processes left running."""
    code = proc.wait(PATIENCE)
    err = proc.stderr.read()
    assert code == 130, err
    assert "distributed" not in err and "Traceback" not in err, err
    lines = err.splitlines()
    assert len(lines) == 1, err
    assert not [pid for pid in workers if procs.alive(pid)]
    return lines[0]


def test_a_ctrl_c_while_the_local_cluster_starts_is_not_lost(tmp_path):
    """Ctrl-C (SIGINT to the process group) as soon as a worker process exists, while the local cluster starts:
    the campaign stops before any case runs (the signal used to be ignored then, and every case ran)."""
    out = tmp_path / "c"
    proc = _start([*LONG_CASES, "--workers", "2", "--out", str(out)], tmp_path)
    workers = _until(proc, lambda: procs.local_workers(proc.pid), "a worker process")
    os.killpg(proc.pid, signal.SIGINT)
    line = _stopped(proc, workers)
    assert line == "unicycle-cosim: interrupted before the campaign started (0 of 4 cases) (SIGINT)"
    assert not out.exists()


def test_a_ctrl_c_while_the_workers_warm_up_is_one_line_claiming_no_table(tmp_path):
    """Ctrl-C once a worker imports the law (casadi: the warm-up, before any case runs): one line, no Dask error
    about the closed scheduler, and no claim of a table that was never written.  One worker: it is enough to be
    busy when the scheduler closes."""
    out = tmp_path / "c"
    proc = _start([*LONG_CASES, "--workers", "1", "--out", str(out)], tmp_path)
    workers = _until(proc, lambda: [w for w in procs.local_workers(proc.pid) if procs.loaded(w, "_casadi")],
                     "a worker importing casadi")
    os.killpg(proc.pid, signal.SIGINT)
    line = _stopped(proc, procs.local_workers(proc.pid) or workers)
    assert line == ("unicycle-cosim: interrupted after 0 of 4 cases (none had finished, so there is no "
                    "cases.parquet) (SIGINT)")
    assert sorted(p.name for p in out.iterdir()) == [".unicycle-cosim", "campaign.toml"]


def test_the_signal_handlers_come_before_the_slow_imports(tmp_path):
    """SIGINT as soon as the command has its handlers (its SIGTERM handler is in place): it stops before the
    campaign module, Dask and the cluster are even loaded, no worker process ever starts."""
    out = tmp_path / "c"
    proc = _start([*LONG_CASES, "--workers", "2", "--out", str(out)], tmp_path)
    _until(proc, lambda: procs.catches(proc.pid, signal.SIGTERM), "the signal handlers")
    os.killpg(proc.pid, signal.SIGINT)
    started = []
    while proc.poll() is None:
        started += procs.local_workers(proc.pid)
        time.sleep(0.02)
    assert _stopped(proc) == "unicycle-cosim: interrupted before the campaign started (0 of 4 cases) (SIGINT)"
    assert started == [] and not out.exists()


# ----------------------------------------------------------------------------------------------- a real cluster
def test_a_running_scheduler_with_two_worker_processes(first, tmp_path):
    """``dask scheduler`` and two ``dask worker`` processes started here; one worker is killed (SIGKILL, with its
    nanny) after the first cases: the campaign still gives the rows of the local run."""
    info = tmp_path / "scheduler.json"
    procs = []

    def start(args):
        procs.append(subprocess.Popen([str(DASK), *args], cwd=tmp_path, stdout=subprocess.DEVNULL,
                                      stderr=subprocess.DEVNULL, start_new_session=True))
        return procs[-1]

    try:
        start(["scheduler", "--host", "127.0.0.1", "--port", "0", "--no-dashboard", "--scheduler-file", str(info)])
        deadline = time.monotonic() + 120
        while not info.exists() or not info.read_text().strip():
            assert time.monotonic() < deadline, "the scheduler did not start"
            time.sleep(0.1)
        address = json.loads(info.read_text())["address"]
        workers = [start(["worker", address, "--nthreads", "1", "--nworkers", "1", "--no-dashboard"])
                   for _ in range(2)]
        from distributed import Client

        with Client(address, timeout=60) as client:
            client.wait_for_workers(2, timeout=120)
        out = tmp_path / "cluster"
        n = 12
        proc = _start(["default", "--cases", str(n), "--stop-time", str(STOP), "--quiet", "--scheduler", address,
                       "--out", str(out)], tmp_path)
        _wait_rows(proc, out / "cases.parquet", 2)
        os.killpg(workers[0].pid, signal.SIGKILL)
        assert proc.wait(PATIENCE) == exit_status({k: sum(r["outcome"] == k for r in first.rows[:n])
                                                  for k in ("error", "violated")}), proc.stderr.read()
        rows = read_table(out / "cases.parquet")
        assert _stable(rows) == _stable(first.rows[:n])
        doc = json.loads((out / "campaign.json").read_text())
        assert doc["run"]["scheduler"] == address and doc["run"]["workers"] == 2
    finally:
        for p in reversed(procs):
            if p.poll() is None:
                os.killpg(p.pid, signal.SIGTERM)
        for p in procs:
            try:
                p.wait(30)
            except subprocess.TimeoutExpired:
                os.killpg(p.pid, signal.SIGKILL)
                p.wait(30)


# ----------------------------------------------------------------------------------------------- failing cases
def test_a_paper_campaign_has_reproducers_that_fail_alone(tmp_path):
    out = tmp_path / "paper"
    done = subprocess.run([str(EXE), "sweep", "default", "--variant", "paper", "--cases", "3", "--stop-time", "3",
                           "--workers", "2", "--out", str(out), "--quiet"], cwd=tmp_path, capture_output=True,
                          text=True, timeout=PATIENCE)
    assert done.returncode == EXIT_VIOLATION, done.stderr
    rows = read_table(out / "cases.parquet")
    failing = [r for r in rows if r["outcome"] != "ok"]
    assert any(r["outcome"] == "violated" for r in failing)
    for r in failing:
        repro = out / "reproducers" / f"case-{r['case']:06d}-paper.toml"
        text = repro.read_text()
        assert f"unicycle-cosim run --scenario {repro} --variant paper --in-process" in text
        alone = tmp_path / f"alone-{r['case']}"
        code = main(["run", "--scenario", str(repro), "--variant", "paper", "--in-process", "--out", str(alone),
                     "--quiet"])
        flat = _flat(json.loads((alone / "summary.json").read_text()))
        assert code == (EXIT_VIOLATION if r["outcome"] == "violated" else 0)
        same = [k for k in flat if k not in VOLATILE | {"scenario", "variant", "tracking.verdict"}]
        assert {k: r.get(k) for k in same} == {k: flat[k] for k in same}
        if r["outcome"] == "violated":
            assert (alone / "violations.csv").is_file()


# ----------------------------------------------------------------------------------------------- the fmpy engine
def test_the_fmpy_engine_on_a_worker_gives_the_in_process_numbers(campaign, tmp_path):
    """One case co-simulated as three FMUs built on the worker equals the in-process loop (Gauss-Seidel)."""
    fmpy = campaign.with_overrides(engine="fmpy", cases=1, stop_time=0.5)
    result = sweep(fmpy, tmp_path / "fmpy", workers=1)
    (row,) = result.rows
    assert row["engine"] == "fmpy" and row["master"] == "gauss-seidel" and row["error"] is None
    alone = _flat(run(Scenario.from_dict(fmpy.scenario_dict(0)), variant="corrected", engine="in-process").summary)
    same = [k for k in alone if k not in VOLATILE | {"scenario", "variant", "engine", "tracking.verdict"}]
    assert {k: row[k] for k in same} == {k: alone[k] for k in same}
    assert _leftovers(tmp_path) == []


def test_without_pyarrow_the_table_is_csv_and_resumes(campaign, monkeypatch, tmp_path):
    """With pyarrow absent (as the client sees it) the rows go to cases.csv, read back exactly by --resume."""
    from orchestrator import sweep_report

    monkeypatch.setattr(sweep_report, "table_format", lambda: "csv")
    small = campaign.with_overrides(cases=2, stop_time=0.5)
    first = sweep(small, tmp_path / "csv", workers=1)
    assert first.table.name == "cases.csv" and not (tmp_path / "csv" / "cases.parquet").exists()
    more = sweep(small.with_overrides(cases=3), tmp_path / "csv", workers=1, resume=True)
    assert more.ran == 1
    rows = read_table(tmp_path / "csv" / "cases.csv")
    assert _stable(rows[:2], keep=True) == _stable(first.rows, keep=True)
    assert [r["case"] for r in rows] == [0, 1, 2] and rows[2]["tracking.final_error_norm"] > 0


# ----------------------------------------------------------------------------------------------- failing cases on a worker
def test_a_case_that_raises_or_times_out_is_tried_twice_then_recorded(campaign):
    """``run_batch`` as a worker runs it: a scenario that cannot be built raises at each of its two attempts, a case
    longer than its timeout is stopped at each; both come back as errors with their traceback, and the next case of
    the batch still runs."""
    from orchestrator.sweep import run_batch

    bad = campaign.scenario_dict(0)
    bad["initial"]["pose"] = [9.0, 0.0, 0.0]  # outside the workspace
    tasks = [{"case": 0, "variant": "corrected", "engine": "in-process", "scenario": bad, "timeout": 60.0},
             {"case": 1, "variant": "corrected", "engine": "in-process",  # 40,000 steps: over 0.5 s on any machine
              "scenario": {**campaign.scenario_dict(1), "stop_time": 40.0}, "timeout": 0.05},
             {"case": 2, "variant": "corrected", "engine": "in-process",
              "scenario": {**campaign.scenario_dict(2), "stop_time": 0.2}, "timeout": 60.0}]
    raised, slow, fine = run_batch(tasks)
    assert raised["summary"] is None and raised["attempts"] == 2
    assert raised["error"].startswith("ScenarioError: initial.pose: (x0, y0) = (9, 0) lies outside the workspace")
    assert "Traceback (most recent call last)" in raised["traceback"]
    assert slow["summary"] is None and slow["attempts"] == 2
    assert re.fullmatch(r"timed out: longer than case_timeout = 0.05 s of wall time \(stopped (at t = [0-9.]+ s of "
                        r"40 s|while designing the controller)\)", slow["error"]), slow["error"]
    assert fine["summary"]["stop_time"] == 0.2 and fine["attempts"] == 1


def test_a_scheduler_that_does_not_answer_is_refused_and_nothing_written(tmp_path, monkeypatch, capsys):
    import socket

    from orchestrator import sweep as sweep_module

    monkeypatch.setattr(sweep_module, "CONNECT_TIMEOUT", 1.0)
    with socket.socket() as s:  # a port nothing listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    out = tmp_path / "none"
    assert main(["sweep", "default", "--cases", "2", "--scheduler", f"tcp://127.0.0.1:{port}", "--out", str(out),
                 "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert re.fullmatch(rf"unicycle-cosim: error: --scheduler tcp://127.0.0.1:{port}: no Dask scheduler answers "
                        r"there in 1 s \(.*\)", err), err
    assert list(tmp_path.iterdir()) == []

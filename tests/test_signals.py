"""Ctrl-C (SIGINT) and SIGTERM stop the command line cleanly (issue 10, item 2; ``check`` too, issue 17), and a
killed run leaves nothing behind for long (item 3).

Each test runs ``.venv/bin/unicycle-cosim`` as a child process, waits for a moment of its work by watching its
stderr (the build step line, the simulated time of the progress bar) or the files it makes (the FMU scratch folder,
``results.csv`` in the staging folder), sends the signal with ``os.kill`` and checks: exit status 130 (SIGINT) or 143
(SIGTERM), never death by a signal; exactly one stderr line about the interruption, the last, saying where; no
traceback; no staging, scratch or output folder left, nothing in the child's ``TMPDIR``.  The co-simulation runs use
the FMUs built once per session (``product_fmu_dir``); ``--step 0.0001`` makes the paper scenario's MPC phase
(t < 3.5 s) last long enough in wall-clock time to be hit.
"""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import procs
import pytest

from fmu_src.outputs import HOST

EXE = Path(sys.executable).parent / "unicycle-cosim"
EXIT = {signal.SIGINT: 130, signal.SIGTERM: 143}
#: the last simulated time the progress bar shows
BAR_TIME = re.compile(r"t = ([0-9.]+)/")
#: how long a child may take to reach a moment (start-up with cvxpy, a build, a loaded machine)
PATIENCE = 120.0


class Child:
    """The command line as a child process, its stderr collected as it comes (by a thread)."""

    def __init__(self, argv, cwd: Path, tmpdir: Path):
        env = dict(os.environ, TMPDIR=str(tmpdir))
        self.proc = subprocess.Popen([str(EXE), *map(str, argv)], cwd=cwd, env=env, stdin=subprocess.DEVNULL,
                                     stdout=subprocess.PIPE, stderr=subprocess.PIPE)
        self._err = bytearray()
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        while chunk := self.proc.stderr.read1(65536):
            self._err += chunk

    @property
    def stderr(self) -> str:
        return bytes(self._err).decode(errors="replace")

    def wait_for(self, reached, what: str) -> None:
        """Poll ``reached()`` every 5 ms until it is true; fail if the child ends first or takes too long."""
        deadline = time.monotonic() + PATIENCE
        while not reached():
            if self.proc.poll() is not None:
                pytest.fail(f"the child ended (exit {self.proc.returncode}) before {what}:\n{self.stderr}")
            if time.monotonic() > deadline:
                self.proc.kill()
                pytest.fail(f"the child did not reach {what} in {PATIENCE:.0f} s:\n{self.stderr}")
            time.sleep(0.005)

    def simulated_time(self) -> float:
        times = BAR_TIME.findall(self.stderr)
        return float(times[-1]) if times else -1.0

    def finish(self, timeout: float = PATIENCE) -> tuple[int, str]:
        code = self.proc.wait(timeout)
        self._reader.join(timeout)
        return code, self.stderr


def visible_lines(err: str) -> list[str]:
    """stderr as a terminal shows it: the text after each line's last carriage return, progress bars left out."""
    lines = [seg.split("\r")[-1].rstrip() for seg in err.split("\n")]
    return [ln for ln in lines if ln.strip() and "%|" not in ln]


def leftovers(*folders: Path) -> list[str]:
    """Staging and scratch folders or files of the tool in ``folders``."""
    return sorted(p.name for f in folders if f.is_dir() for p in f.iterdir()
                  if ".partial-" in p.name or ".work-" in p.name)


def check_clean_stop(child: Child, sig: signal.Signals, where: str, folders, outputs, tmpdir: Path) -> str:
    """The child stopped cleanly (module docstring); returns the text after "interrupted " of its one line."""
    code, err = child.finish()
    assert code >= 0, f"the child died by signal {-code}:\n{err}"
    assert code == EXIT[sig], f"exit {code}:\n{err}"
    assert "Traceback" not in err, err
    lines = visible_lines(err)
    about = [ln for ln in lines if "interrupted" in ln]
    assert len(about) == 1 and lines[-1] == about[0], err
    match = re.fullmatch(rf"unicycle-cosim: interrupted (.+) \({sig.name}\)", about[0])
    assert match and re.fullmatch(where, match.group(1)), about[0]
    assert leftovers(*folders) == []
    for out in outputs:
        assert not out.exists(), f"{out} was written: {sorted(p.name for p in out.iterdir())}"
    assert list(tmpdir.iterdir()) == [], "left in TMPDIR"
    return match.group(1)


@pytest.fixture
def work(tmp_path) -> tuple[Path, Path]:
    """A working directory and the child's TMPDIR."""
    (tmp_path / "work").mkdir()
    (tmp_path / "tmp").mkdir()
    return tmp_path / "work", tmp_path / "tmp"


def staged_file(folder: Path, out: Path, name: str):
    """A predicate: ``name`` exists in the staging folder of ``out``."""
    return lambda: any((p / name).exists() for p in folder.glob(f".{out.name}.partial-*"))


# ----------------------------------------------------------------------------------------------- the build
def test_sigint_during_the_build_command(work):
    cwd, tmpdir = work
    child = Child(["build", "--out-dir", "fmus"], cwd, tmpdir)
    child.wait_for(lambda: "building the FMUs into fmus/ ... " in child.stderr, "the build step")
    child.proc.send_signal(signal.SIGINT)
    check_clean_stop(child, signal.SIGINT, "while building the FMUs", [cwd], [cwd / "fmus"], tmpdir)
    assert "building the FMUs into fmus/ ... stopped" in visible_lines(child.stderr)


def test_sigterm_during_the_build_of_a_run(work):
    cwd, tmpdir = work
    child = Child(["run", "--fmu-dir", "fmus", "--out", "res"], cwd, tmpdir)
    child.wait_for(lambda: "building the FMUs into fmus/ (missing or stale) ... " in child.stderr, "the build step")
    os.kill(child.proc.pid, signal.SIGTERM)
    check_clean_stop(child, signal.SIGTERM, "while building the FMUs", [cwd], [cwd / "fmus", cwd / "res"], tmpdir)


# ----------------------------------------------------------------------------------------------- the co-simulation
def test_sigint_while_the_fmus_load(work, product_fmu_dir):
    """The scratch folder appears beside the results just before the FMUs are extracted and instantiated."""
    cwd, tmpdir = work
    child = Child(["run", "--fmu-dir", product_fmu_dir, "--out", "res", "--stop-time", 10], cwd, tmpdir)
    child.wait_for(lambda: any(cwd.glob(".res.work-*")), "the FMU scratch folder")
    os.kill(child.proc.pid, signal.SIGINT)
    check_clean_stop(child, signal.SIGINT, "while loading the FMUs", [cwd], [cwd / "res"], tmpdir)


#: engine -> extra arguments; phase -> (stop time, simulated time at which the signal is sent, accepted times: the
#: bar shows t to 0.1 s, so from 0.05 s before)
ENGINES = {"fmpy": [], "in-process": ["--in-process"]}
PHASES = {"mpc": (10, 0.5, (0.45, 3.5)), "feedback": (20, 5.0, (4.95, 20.0))}


@pytest.mark.parametrize("engine, phase, sig", [
    ("fmpy", "mpc", signal.SIGINT),
    ("fmpy", "feedback", signal.SIGTERM),
    ("in-process", "mpc", signal.SIGTERM),
    ("in-process", "feedback", signal.SIGINT),
])
def test_signal_during_the_simulation(work, product_fmu_dir, engine, phase, sig):
    cwd, tmpdir = work
    stop_time, send_at, (low, high) = PHASES[phase]
    child = Child(["run", *ENGINES[engine], "--fmu-dir", product_fmu_dir, "--out", "res", "--stop-time", stop_time,
                   "--step", 0.0001], cwd, tmpdir)
    child.wait_for(lambda: child.simulated_time() >= send_at, f"t = {send_at} s")
    os.kill(child.proc.pid, sig)
    where = check_clean_stop(child, sig, rf"at t = [0-9.]+ s of {stop_time} s", [cwd], [cwd / "res"], tmpdir)
    t = float(re.match(r"at t = ([0-9.]+) s", where).group(1))
    assert low <= t < high, where


@pytest.mark.parametrize("engine, sig", [("in-process", signal.SIGINT), ("fmpy", signal.SIGTERM)])
def test_signal_while_the_results_are_written(work, product_fmu_dir, engine, sig):
    cwd, tmpdir = work
    child = Child(["run", *ENGINES[engine], "--fmu-dir", product_fmu_dir, "--out", "res", "--stop-time", 20], cwd,
                  tmpdir)
    child.wait_for(staged_file(cwd, cwd / "res", "results.csv"), "results.csv in the staging folder")
    os.kill(child.proc.pid, sig)
    check_clean_stop(child, sig, "while writing the results", [cwd], [cwd / "res"], tmpdir)


def test_an_earlier_complete_result_survives_an_interrupted_rewrite(work):
    cwd, tmpdir = work
    first = subprocess.run([str(EXE), "run", "--in-process", "--stop-time", "0.2", "--out", "res", "--quiet"],
                           cwd=cwd, capture_output=True, text=True, timeout=PATIENCE)
    assert first.returncode == 0, first.stderr
    before = {p.name: p.read_bytes() for p in (cwd / "res").iterdir()}
    child = Child(["run", "--in-process", "--stop-time", 20, "--out", "res"], cwd, tmpdir)
    child.wait_for(lambda: child.simulated_time() >= 1.0, "t = 1 s")
    os.kill(child.proc.pid, signal.SIGINT)
    code, err = child.finish()
    assert code == 130 and "Traceback" not in err, err
    assert {p.name: p.read_bytes() for p in (cwd / "res").iterdir()} == before
    assert leftovers(cwd) == []


# ----------------------------------------------------------------------------------------------- killed runs
def test_a_killed_run_leaves_nothing_in_tmp_and_the_next_start_cleans_up(work, product_fmu_dir):
    """SIGKILL cannot be handled: the staging and scratch folders stay, beside the results (none in TMPDIR), named
    after the dead process; the next run into the same folder removes them, and nothing of a live process."""
    cwd, tmpdir = work
    child = Child(["run", "--fmu-dir", product_fmu_dir, "--out", "res", "--stop-time", 20], cwd, tmpdir)
    child.wait_for(lambda: child.simulated_time() >= 0.5, "t = 0.5 s")
    child.proc.kill()
    assert child.finish()[0] == -signal.SIGKILL
    left = leftovers(cwd)
    pid = child.proc.pid
    assert sorted(re.sub(r"-[0-9a-f]{8}$", "", n) for n in left) == [f".res.partial-{pid}-{HOST}",
                                                                      f".res.work-{pid}-{HOST}"], left
    assert list(tmpdir.iterdir()) == []
    live = cwd / f".res.partial-{os.getpid()}-{HOST}-0123abcd"  # this test's own: a live process
    live.mkdir()
    again = subprocess.run([str(EXE), "run", "--in-process", "--stop-time", "0.2", "--out", "res", "--quiet"],
                           cwd=cwd, capture_output=True, text=True, timeout=PATIENCE)
    assert again.returncode == 0, again.stderr
    assert leftovers(cwd) == [live.name]
    assert (cwd / "res" / "summary.json").is_file()


# ----------------------------------------------------------------------------------------------- check (issue 17)
@pytest.mark.parametrize("sig, to_group", [(signal.SIGINT, True), (signal.SIGTERM, False)])
def test_a_signal_during_check_hosts_is_one_line(work, product_fmu_dir, sig, to_group):
    """Ctrl-C (SIGINT to the process group, as a terminal sends it) or SIGTERM (to the command alone) while
    ``check --hosts`` runs its child process: one line, no traceback, the child gone, its temporary folder too."""
    cwd, tmpdir = work
    proc = subprocess.Popen([str(EXE), "check", str(product_fmu_dir / "UnicyclePlant.fmu"), "--hosts"], cwd=cwd,
                            env=dict(os.environ, TMPDIR=str(tmpdir)), stdin=subprocess.DEVNULL,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, start_new_session=True)
    deadline = time.monotonic() + PATIENCE
    while not (runs := [c for c in procs.children(proc.pid) if "orchestrator.check.runs" in procs.cmdline(c)]):
        assert proc.poll() is None, f"check ended (exit {proc.returncode}) first:\n{proc.stderr.read()}"
        assert time.monotonic() < deadline, "check did not start its child process"
        time.sleep(0.02)
    if to_group:
        os.killpg(proc.pid, sig)
    else:
        os.kill(proc.pid, sig)
    code = proc.wait(PATIENCE)
    err = proc.stderr.read()
    assert code == EXIT[sig], err
    assert visible_lines(err) == [f"unicycle-cosim: interrupted while checking the FMUs ({sig.name})"], err
    assert not [pid for pid in runs if procs.alive(pid)]
    assert list(tmpdir.iterdir()) == []

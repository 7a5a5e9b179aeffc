"""A file system that refuses a write (issue 17): ``design``, ``run``, ``build`` and ``check --junit`` on a full
disk, or into a folder where the file cannot be created, end with one line naming the output and the file, never
a traceback, and leave nothing behind.

Each case runs twice: on a real full file system (a 1 MiB tmpfs mounted in the test's folder and filled up; skipped
only where no file system can be mounted, e.g. without root) and with the write call made to fail with ``ENOSPC``
(always).  Exit status: 1 for ``design``, ``run`` and ``build`` (a failure, not the user's input);
``EXIT_REPORT_UNWRITTEN`` (125) for ``check``, whose 1 means FMUs with problems (``orchestrator.check``).
"""

from __future__ import annotations

import errno
import os
import subprocess
from pathlib import Path
from xml.etree import ElementTree

import pytest
from test_outputs import main as run_main  # the CLI in-process: (exit status, stderr)
from test_outputs import one_line

from fmu_src.design_document import Design
from fmu_src.fmi import package
from orchestrator import api
from orchestrator.cli import EXIT_FAILURE, EXIT_REPORT_UNWRITTEN, EXIT_USAGE

FILLER = "filler"
NO_SPACE = os.strerror(errno.ENOSPC)  # "No space left on device"


def _mount(folder: Path, options: str) -> None:
    folder.mkdir()
    proc = subprocess.run(["mount", "-t", "tmpfs", "-o", options, "tmpfs", str(folder)], capture_output=True,
                          text=True)
    if proc.returncode:
        pytest.skip(f"no tmpfs can be mounted here ({' '.join(proc.stderr.split())}); the injected variant runs")


@pytest.fixture
def mounted(tmp_path):
    """``mount(name, options)`` mounts a tmpfs on ``tmp_path/name`` (unmounted after the test)."""
    done = []

    def mount(name: str, options: str) -> Path:
        folder = tmp_path / name
        _mount(folder, options)
        done.append(folder)
        return folder

    yield mount
    for folder in done:
        subprocess.run(["umount", "-l", str(folder)], check=True)


@pytest.fixture(params=["tmpfs", "injected"])
def full(request, mounted, tmp_path, monkeypatch):
    """(folder, inject): a folder with no room left, and ``inject(module, name)`` which makes that write call
    raise ``ENOSPC`` instead (no file system can tell). With ``tmpfs`` a real full file system, ``inject`` does
    nothing; with ``injected`` a plain folder and the failing call."""
    if request.param == "injected":
        def inject(owner, name: str) -> None:
            def no_space(*args, **kwargs):
                raise OSError(errno.ENOSPC, NO_SPACE)

            monkeypatch.setattr(owner, name, no_space)

        folder = tmp_path / "full"
        folder.mkdir()
        (folder / FILLER).write_bytes(b"")
        return folder, inject
    folder = mounted("full", "size=1m")
    fd = os.open(folder / FILLER, os.O_WRONLY | os.O_CREAT)
    try:
        while True:
            os.write(fd, b"\0" * 65536)
    except OSError as exc:
        assert exc.errno == errno.ENOSPC
    finally:
        os.close(fd)
    return folder, lambda owner, name: None


def left(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir() if p.name != FILLER)


@pytest.mark.parametrize("command, where, what, name", [
    (("design", "--out", "{out}", "--quiet"), (Design, "to_json"), "the design file", "design.json"),
    (("run", "--in-process", "--stop-time", "0.2", "--quiet", "--out", "{out}"), (api, "write_csv"),
     "the results folder", "res"),
    (("build", "--out-dir", "{out}", "--quiet"), (package, "build_fmu"), "the FMU folder", "fmus"),
], ids=["design", "run", "build"])
def test_a_full_disk_is_one_line_naming_the_output(full, capsys, command, where, what, name):
    """Design, run and build on a full disk: exit 1, one line naming the output and the cause, nothing left."""
    folder, inject = full
    inject(*where)
    out = folder / name
    code, err = run_main(capsys, *(str(out) if a == "{out}" else a for a in command))
    assert code == EXIT_FAILURE
    assert one_line(err).startswith(f"unicycle-cosim: error: cannot write {what} '{out}': {NO_SPACE}")
    assert left(folder) == []


def test_check_junit_on_a_full_disk(full, capsys, tmp_path):
    """The checks run (their lines printed), the report cannot be written: 125, not 1 (FMUs with problems)."""
    folder, inject = full
    inject(ElementTree.ElementTree, "write")
    bad = tmp_path / "bad.fmu"
    bad.write_bytes(b"not a zip archive")
    report = folder / "r.xml"
    code, err = run_main(capsys, "check", bad, "--junit", report)
    assert code == EXIT_REPORT_UNWRITTEN == 125
    lines = err.strip().splitlines()
    assert lines[0] == "1 of 1 FMU(s) with problems"
    assert lines[1:] == [f"unicycle-cosim: error: cannot write the JUnit file '{report}': {NO_SPACE}; nothing was "
                         "written, what was there before is left as it was"]
    assert left(folder) == []


@pytest.fixture(params=["read-only tmpfs", "injected"])
def unwritable(request, mounted, tmp_path, monkeypatch):
    """(folder, reason): a folder where no file can be created."""
    if request.param == "injected":
        from fmu_src import outputs

        def denied(*args, **kwargs):
            raise PermissionError(errno.EACCES, os.strerror(errno.EACCES))

        monkeypatch.setattr(outputs, "_create", denied)
        return tmp_path, "permission denied"
    return mounted("ro", "ro,size=64k"), "read-only file system"


def test_check_junit_where_no_file_can_be_created_is_refused_before_the_checks(unwritable, capsys, monkeypatch):
    from orchestrator.check import compliance

    def forbidden(*args, **kwargs):
        raise AssertionError("the checks ran before the JUnit file was refused")

    monkeypatch.setattr(compliance, "check_matrix", forbidden)
    folder, reason = unwritable
    report = folder / "r.xml"
    code, err = run_main(capsys, "check", "any.fmu", "--junit", report)
    assert code == EXIT_USAGE
    assert one_line(err) == (f"unicycle-cosim: error: JUnit file '{report}' cannot be created there ({reason}); "
                             "nothing was written")
    assert list(folder.iterdir()) == []

"""Output safety (fmu_src/outputs.py) and every command that writes: run --out, design --out, build --out-dir and
the FMUs run --fmu-dir rebuilds.  Nothing a user wrote is ever replaced, refusals are exit 2 with one line before
any design or simulation, and a folder the tool wrote is replaced only once its successor is complete.  Also: the
modes follow the umask, leftovers of killed runs go at the next start, an interrupted staging is discarded."""

from __future__ import annotations

import dataclasses
import json
import os
import re
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from fmu_src import design, packaging
from fmu_src.fmi import package
from fmu_src.outputs import (HOST, MARKER, TOOL, Interrupted, OutputError, Staged, Stop, owns_file, owns_folder,
                             remove_stale, scratch)
from fmu_src.scenario import Scenario
from orchestrator import api, cli
from orchestrator.cli import EXIT_OK, EXIT_USAGE

SHORT = ["--in-process", "--stop-time", "0.2", "--quiet"]


def snapshot(folder: Path) -> dict:
    """Every file under ``folder`` (hidden ones included) with its bytes."""
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


def user_folder(path: Path) -> Path:
    """A folder holding a user's own files, one of them named like a file the tool writes."""
    path.mkdir(parents=True)
    (path / "notes.txt").write_text("my notes\n")
    (path / "summary.json").write_text('{"mine": true}\n')
    return path


def main(capsys, *argv) -> tuple[int, str]:
    """The CLI in-process; returns (exit status, stderr)."""
    code = cli.main([str(a) for a in argv])
    return code, capsys.readouterr().err


def one_line(err: str) -> str:
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("unicycle-cosim: error: "), err
    return lines[0]


@pytest.fixture
def nothing_runs(monkeypatch):
    """Any design, simulation or FMU build fails the test: a refused output must be refused before them."""
    def forbidden(*args, **kwargs):
        raise AssertionError("work started before the output was checked")

    monkeypatch.setattr(api, "make_design", forbidden)
    monkeypatch.setattr(design, "design", forbidden)  # the CLI's design command imports it when it runs
    monkeypatch.setattr(packaging, "design", forbidden)  # both FMU kinds design through the packaging base
    monkeypatch.setattr(package, "build_fmu", forbidden)


# ----------------------------------------------------------------------------------------------- the mechanism
def test_new_folder_is_written_complete_with_the_marker(tmp_path):
    target = tmp_path / "a" / "b"
    with Staged(target, "results folder") as tmp:
        assert tmp.parent == target.parent and tmp.name.startswith(".b.partial-")
        assert not target.exists()
        (tmp / "x.txt").write_text("new")
    assert snapshot(target).keys() == {"x.txt", MARKER}
    assert (target / MARKER).read_text().startswith(TOOL) and owns_folder(target)
    assert owns_folder(tmp_path / "a")  # the parent the tool created is marked too
    assert sorted(p.name for p in target.parent.iterdir()) == [MARKER, "b"]
    umask = os.umask(0)
    os.umask(umask)
    assert target.stat().st_mode & 0o777 == 0o777 & ~umask  # not mkdtemp's 0700


def test_a_folder_the_tool_wrote_is_replaced_only_when_the_new_one_is_complete(tmp_path):
    target = tmp_path / "r"
    with Staged(target, "results folder") as tmp:
        (tmp / "old.txt").write_text("old")
    old = snapshot(target)
    with Staged(target, "results folder") as tmp:
        (tmp / "new.txt").write_text("new")
        assert snapshot(target) == old  # still the complete old folder while the new one is written
    assert snapshot(target).keys() == {"new.txt", MARKER}
    assert sorted(p.name for p in tmp_path.iterdir()) == ["r"]  # no staging or backup left


def test_failure_while_writing_keeps_the_old_folder_and_removes_the_staging(tmp_path):
    target = tmp_path / "r"
    with Staged(target, "results folder") as tmp:
        (tmp / "old.txt").write_text("old")
    old = snapshot(target)
    with pytest.raises(RuntimeError, match="disk full"):
        with Staged(target, "results folder") as tmp:
            (tmp / "half.txt").write_text("half")
            raise RuntimeError("disk full")
    assert snapshot(target) == old
    assert sorted(p.name for p in tmp_path.iterdir()) == ["r"]


def test_failed_swap_puts_the_old_folder_back(tmp_path, monkeypatch):
    """The swap is old -> backup, new -> target; if the second rename fails the backup goes back."""
    target = tmp_path / "r"
    with Staged(target, "results folder") as tmp:
        (tmp / "old.txt").write_text("old")
    old = snapshot(target)
    real_rename = os.rename

    def rename(src, dst):
        if Path(src).name.startswith(".r.partial-"):
            raise OSError(28, "No space left on device")
        real_rename(src, dst)

    monkeypatch.setattr(os, "rename", rename)
    with pytest.raises(OSError, match="No space left"):
        with Staged(target, "results folder") as tmp:
            (tmp / "new.txt").write_text("new")
    assert snapshot(target) == old
    assert sorted(p.name for p in tmp_path.iterdir()) == ["r"]


def test_an_empty_existing_folder_may_be_used(tmp_path):
    target = tmp_path / "empty"
    target.mkdir()
    with Staged(target, "results folder") as tmp:
        (tmp / "x.txt").write_text("x")
    assert snapshot(target).keys() == {"x.txt", MARKER}


@pytest.mark.parametrize("marker_text", [None, "", "someone else's tool\n"])
def test_a_folder_without_the_tool_marker_is_refused(tmp_path, marker_text):
    target = user_folder(tmp_path / "mine")
    if marker_text is not None:
        (target / MARKER).write_text(marker_text)
    before = snapshot(tmp_path)
    with pytest.raises(OutputError, match=r"results folder '.*mine' holds files unicycle-cosim did not write"):
        with Staged(target, "results folder"):
            raise AssertionError("entered")
    assert snapshot(tmp_path) == before and len(list(tmp_path.iterdir())) == 1


@pytest.mark.parametrize("where", [".", "..", "cwd-absolute", "/", "home"])
def test_working_directory_its_parents_home_and_root_are_refused(tmp_path, monkeypatch, where):
    work = tmp_path / "home" / "work"
    work.mkdir(parents=True)
    monkeypatch.chdir(work)
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    target = {"cwd-absolute": str(work), "home": str(Path.home())}.get(where, where)
    with pytest.raises(OutputError, match="working directory, one of its parents or the home folder"):
        with Staged(target, "results folder"):
            raise AssertionError("entered")
    assert sorted(p.relative_to(tmp_path).as_posix() for p in tmp_path.rglob("*")) == ["home", "home/work"]


def test_the_home_folder_is_refused_even_when_empty_and_elsewhere(tmp_path, monkeypatch):
    home = tmp_path / "elsewhere" / "me"
    home.mkdir(parents=True)
    monkeypatch.setenv("HOME", str(home))
    monkeypatch.chdir(tmp_path)
    with pytest.raises(OutputError, match="home folder"):
        with Staged(home, "results folder"):
            raise AssertionError("entered")


def test_a_path_outside_the_root_is_refused(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    for target in ("results/../../escape", "results/../escape", "results", "/tmp/escape"):
        with pytest.raises(OutputError, match="does not lie inside results/"):
            with Staged(target, "results folder", root="results"):
                raise AssertionError("entered")
    assert list(tmp_path.iterdir()) == []
    with Staged("results/a/b-corrected", "results folder", root="results") as tmp:
        (tmp / "x").write_text("x")
    assert (tmp_path / "results" / "a" / "b-corrected" / "x").is_file()


@pytest.mark.parametrize("case, rule", [
    ("file-for-folder", "exists and is not a folder"),
    ("under-a-file", "which is not a folder"),
    ("proc", "cannot be created there"),
])
def test_impossible_folders_are_refused_before_anything_is_written(tmp_path, case, rule):
    blocker = tmp_path / "blocker"
    blocker.write_text("a user's file\n")
    target = {"file-for-folder": blocker, "under-a-file": blocker / "sub" / "r", "proc": "/proc/unicycle/r"}[case]
    with pytest.raises(OutputError, match=rule):
        with Staged(target, "results folder"):
            raise AssertionError("entered")
    assert snapshot(tmp_path) == {"blocker": b"a user's file\n"}


LONG = "n" * 300  # longer than a file name may be (255 bytes)


@pytest.mark.parametrize("case, rule", [
    ("loop", "lies in a loop of symbolic links"),
    ("under-a-loop", "lies in a loop of symbolic links"),
    ("too-long", "cannot be created there (file name too long)"),
    ("under-too-long", "cannot be created there (file name too long)"),
])
@pytest.mark.parametrize("file", [False, True])
def test_unusable_names_are_refused(tmp_path, case, rule, file):
    (tmp_path / "loop").symlink_to("loop")
    target = {"loop": tmp_path / "loop", "under-a-loop": tmp_path / "loop" / "r", "too-long": tmp_path / LONG,
              "under-too-long": tmp_path / LONG / "r"}[case]
    with pytest.raises(OutputError, match=re.escape(rule)):
        with Staged(target, "results folder", file=file):
            raise AssertionError("entered")
    assert [p.name for p in tmp_path.iterdir()] == ["loop"]


@pytest.mark.parametrize("option, value", [("--out", LONG), ("--out", "loop/r"), ("--fmu-dir", LONG),
                                           ("--fmu-dir", "loop")])
def test_run_with_an_unusable_name_is_exit_2(tmp_path, capsys, monkeypatch, nothing_runs, option, value):
    monkeypatch.chdir(tmp_path)
    Path("loop").symlink_to("loop")
    argv = ["run", "--stop-time", "0.2", "--quiet", "--out", "r", "--fmu-dir", "fmus", option, value]
    code, err = main(capsys, *argv)
    assert code == EXIT_USAGE and ("loop of symbolic links" in err or "file name too long" in one_line(err)), err
    assert [p.name for p in tmp_path.iterdir()] == ["loop"]


def test_a_read_only_folder_is_refused(tmp_path, monkeypatch):
    """A folder the user may not write into.  Root writes into a 0555 folder, so where the tests run as root
    (CI here) the operating system's refusal is made by the one call that creates the staging folder."""
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o555)
    if os.geteuid() == 0:
        real_mkdir = os.mkdir

        def mkdir(path, mode=0o777, *args, **kwargs):
            if Path(path).parent == ro:
                raise PermissionError(13, "Permission denied", str(path))
            return real_mkdir(path, mode, *args, **kwargs)

        monkeypatch.setattr(os, "mkdir", mkdir)
    try:
        with pytest.raises(OutputError, match="cannot be created there"):
            with Staged(ro / "r", "results folder"):
                raise AssertionError("entered")
    finally:
        ro.chmod(0o755)
    assert list(ro.iterdir()) == []


def test_parent_folders_created_for_a_failed_write_are_removed(tmp_path):
    with pytest.raises(RuntimeError):
        with Staged(tmp_path / "a" / "b" / "r", "results folder"):
            raise RuntimeError("failed")
    assert list(tmp_path.iterdir()) == []


def test_files_replace_only_the_tools_own_json(tmp_path):
    target = tmp_path / "d.json"
    with Staged(target, "design file", file=True) as tmp:
        assert tmp.parent == tmp_path and tmp.name.startswith(".d.json.partial-")
        tmp.write_text(json.dumps({"written_by": TOOL, "n": 1}))
    umask = os.umask(0)
    os.umask(umask)
    assert owns_file(target) and target.stat().st_mode & 0o777 == 0o666 & ~umask  # not mkstemp's 0600
    with Staged(target, "design file", file=True) as tmp:
        tmp.write_text(json.dumps({"written_by": TOOL, "n": 2}))
    assert json.loads(target.read_text())["n"] == 2
    with pytest.raises(RuntimeError):
        with Staged(target, "design file", file=True) as tmp:
            tmp.write_text("half")
            raise RuntimeError("failed")
    assert json.loads(target.read_text())["n"] == 2
    assert sorted(p.name for p in tmp_path.iterdir()) == ["d.json"]


@pytest.mark.parametrize("content", ["my own notes\n", '{"written_by": "someone"}', "[1, 2]", ""])
def test_a_file_the_tool_did_not_write_needs_force(tmp_path, content):
    target = tmp_path / "d.json"
    target.write_text(content)
    with pytest.raises(OutputError, match="did not write.*--force replaces it"):
        with Staged(target, "design file", file=True):
            raise AssertionError("entered")
    assert target.read_text() == content and len(list(tmp_path.iterdir())) == 1
    with Staged(target, "design file", file=True, force=True) as tmp:
        tmp.write_text("{}")
    assert target.read_text() == "{}"


def test_a_folder_where_a_file_is_wanted_is_refused_even_with_force(tmp_path):
    with pytest.raises(OutputError, match="exists and is not a file"):
        with Staged(tmp_path, "design file", file=True, force=True):
            raise AssertionError("entered")


# ----------------------------------------------------------------------------------------------- run --out
def test_run_out_refuses_a_folder_holding_a_users_files(tmp_path, capsys, nothing_runs):
    mine = user_folder(tmp_path / "mine")
    before = snapshot(tmp_path)
    code, err = main(capsys, "run", *SHORT, "--out", mine)
    assert code == EXIT_USAGE
    assert one_line(err) == (f"unicycle-cosim: error: results folder '{mine}' holds files unicycle-cosim did not "
                             f"write (no {MARKER} marker in it), so it is not replaced; choose a new or empty folder; "
                             "nothing was written")
    assert snapshot(tmp_path) == before


@pytest.mark.parametrize("where", [".", "..", "~"])
def test_run_out_refuses_the_working_directory_its_parent_and_home(tmp_path, capsys, monkeypatch, nothing_runs,
                                                                   where):
    work = tmp_path / "home" / "work"
    work.mkdir(parents=True)
    (work / "keep.txt").write_text("keep")
    monkeypatch.chdir(work)
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    before = snapshot(tmp_path)
    code, err = main(capsys, "run", *SHORT, "--out", os.path.expanduser(where))
    assert code == EXIT_USAGE and "working directory, one of its parents or the home folder" in one_line(err)
    assert snapshot(tmp_path) == before


def test_run_replaces_its_own_results_and_keeps_them_through_a_failure(tmp_path, capsys, monkeypatch):
    out = tmp_path / "r"
    assert main(capsys, "run", *SHORT, "--out", out)[0] == EXIT_OK
    assert main(capsys, "run", "--in-process", "--stop-time", "0.3", "--quiet", "--out", out)[0] == EXIT_OK
    assert json.loads((out / "summary.json").read_text())["stop_time"] == 0.3
    complete = snapshot(out)

    def broken(*args, **kwargs):
        raise RuntimeError("disk full while plotting")

    monkeypatch.setattr(api.plots, "plot_all", broken)
    code, err = main(capsys, "run", *SHORT, "--out", out)
    assert code == 1 and "disk full while plotting" in one_line(err)
    assert snapshot(out) == complete
    assert sorted(p.name for p in tmp_path.iterdir()) == ["r"]


@pytest.mark.parametrize("case, rule", [
    ("proc", "cannot be created there (no such file or directory)"),
    ("under-a-file", "which is not a folder"),
    ("file-for-folder", "exists and is not a folder"),
])
def test_run_out_impossible_is_exit_2_before_the_design(tmp_path, capsys, nothing_runs, case, rule):
    blocker = tmp_path / "blocker"
    blocker.write_text("x")
    out = {"proc": "/proc/unicycle/r", "under-a-file": blocker / "r", "file-for-folder": blocker}[case]
    code, err = main(capsys, "run", *SHORT, "--out", out)
    assert code == EXIT_USAGE
    line = one_line(err)
    assert line.startswith(f"unicycle-cosim: error: results folder '{out}' ") and rule in line, line
    assert snapshot(tmp_path) == {"blocker": b"x"}


def test_default_results_folder_stays_inside_results_for_any_scenario_name(tmp_path, capsys, monkeypatch,
                                                                            nothing_runs):
    """A scenario name that slipped through validation cannot make the default output escape results/."""
    work = tmp_path / "a" / "b"
    work.mkdir(parents=True)
    monkeypatch.chdir(work)
    evil = dataclasses.replace(Scenario.preset("paper"), name="../../escape")
    monkeypatch.setattr(api, "resolve_scenario", lambda *_args, **_kwargs: evil)  # the CLI imports it when a command runs
    for argv in (["run", *SHORT], ["design", "--quiet"]):
        code, err = main(capsys, *argv)
        assert code == EXIT_USAGE and "does not lie inside results/" in one_line(err), err
    assert sorted(p.relative_to(tmp_path).as_posix() for p in tmp_path.rglob("*")) == ["a", "a/b"]


def test_default_results_folder_is_under_results(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert main(capsys, "run", *SHORT)[0] == EXIT_OK
    assert owns_folder(tmp_path / "results") and owns_folder(tmp_path / "results" / "paper-corrected")
    assert (tmp_path / "results" / "paper-corrected" / "summary.json").is_file()
    # the design command writes into the same folder, which a later run replaces as a whole
    assert main(capsys, "design", "--quiet")[0] == EXIT_OK
    assert main(capsys, "run", *SHORT)[0] == EXIT_OK


# ----------------------------------------------------------------------------------------------- design --out
def test_design_out_never_overwrites_a_users_file_without_force(tmp_path, capsys, nothing_runs):
    mine = tmp_path / "design.json"
    mine.write_text('{"my": "own design"}\n')
    code, err = main(capsys, "design", "--out", mine, "--quiet")
    assert code == EXIT_USAGE and "is a file unicycle-cosim did not write" in one_line(err)
    assert mine.read_text() == '{"my": "own design"}\n' and len(list(tmp_path.iterdir())) == 1


def test_design_out_replaces_its_own_file_and_with_force_a_users(tmp_path, capsys):
    out = tmp_path / "d.json"
    out.write_text("my notes\n")
    assert main(capsys, "design", "--out", out, "--quiet", "--force")[0] == EXIT_OK
    assert owns_file(out) and json.loads(out.read_text())["variant"] == "corrected"
    assert main(capsys, "design", "--out", out, "--quiet", "--variant", "paper")[0] == EXIT_OK
    assert json.loads(out.read_text())["variant"] == "paper"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["d.json"]


@pytest.mark.parametrize("case, rule", [
    ("folder", "exists and is not a file"),
    ("under-a-file", "which is not a folder"),
    ("proc", "cannot be created there"),
])
def test_design_out_impossible_is_exit_2_before_the_design(tmp_path, capsys, nothing_runs, case, rule):
    blocker = tmp_path / "blocker"
    blocker.write_text("x")
    out = {"folder": tmp_path, "under-a-file": blocker / "d.json", "proc": "/proc/d.json"}[case]  # (issue 17: an
    # existing folder, as design --out creates none)
    code, err = main(capsys, "design", "--out", out, "--quiet")
    assert code == EXIT_USAGE and rule in one_line(err) and f"design file '{out}'" in err
    assert snapshot(tmp_path) == {"blocker": b"x"}


# ----------------------------------------------------------------------------------------------- build --out-dir and --fmu-dir
def test_build_refuses_a_folder_holding_a_users_fmu(tmp_path, capsys, nothing_runs):
    mine = tmp_path / "fmus"
    mine.mkdir()
    (mine / "UnicycleController.fmu").write_bytes(b"my own controller")
    code, err = main(capsys, "build", "--out-dir", mine, "--quiet")
    assert code == EXIT_USAGE and f"FMU folder '{mine}' holds files unicycle-cosim did not write" in one_line(err)
    assert snapshot(tmp_path) == {"fmus/UnicycleController.fmu": b"my own controller"}


@pytest.mark.parametrize("case, rule", [
    ("proc", "cannot be created there"),
    ("under-a-file", "which is not a folder"),
    ("file-for-folder", "exists and is not a folder"),
])
def test_build_out_dir_impossible_is_exit_2_before_the_design(tmp_path, capsys, nothing_runs, case, rule):
    blocker = tmp_path / "blocker"
    blocker.write_text("x")
    out = {"proc": "/proc/unicycle/fmus", "under-a-file": blocker / "fmus", "file-for-folder": blocker}[case]
    code, err = main(capsys, "build", "--out-dir", out, "--quiet")
    assert code == EXIT_USAGE and rule in one_line(err)
    assert snapshot(tmp_path) == {"blocker": b"x"}


def test_run_never_rebuilds_into_a_stale_folder_holding_a_users_fmu(tmp_path, capsys, monkeypatch):
    """--fmu-dir with the user's own UnicycleController.fmu (no build stamp, so stale): refused, not rebuilt."""
    def forbidden(*args, **kwargs):
        raise AssertionError("an FMU was built")

    monkeypatch.setattr(package, "build_fmu", forbidden)
    mine = tmp_path / "fmus"
    mine.mkdir()
    (mine / "UnicycleController.fmu").write_bytes(b"my own controller")
    out = tmp_path / "r"
    code, err = main(capsys, "run", "--stop-time", "0.2", "--quiet", "--fmu-dir", mine, "--out", out)
    assert code == EXIT_USAGE and f"FMU folder '{mine}' holds files unicycle-cosim did not write" in one_line(err)
    assert snapshot(tmp_path) == {"fmus/UnicycleController.fmu": b"my own controller"}


# ----------------------------------------------------------------------------------------------- issue 17: nothing lost
def tool_folder(path: Path, *files: str) -> Path:
    """A folder written by the tool (through ``Staged``, as every command writes) holding ``files``."""
    with Staged(path, "folder") as tmp:
        for name in files:
            (tmp / name).parent.mkdir(parents=True, exist_ok=True)
            (tmp / name).write_text(f"the tool's {name}\n")
    return path


def test_a_file_of_the_users_in_a_folder_the_tool_wrote_is_named_and_nothing_replaced(tmp_path):
    target = tool_folder(tmp_path / "r", "summary.json", "sub/a.csv")
    (target / "my-notes.txt").write_text("keep me\n")
    (target / "sub" / "mine.csv").write_text("mine\n")
    before = snapshot(tmp_path)
    with pytest.raises(OutputError) as info:
        with Staged(target, "results folder"):
            raise AssertionError("entered")
    assert str(info.value) == (f"results folder '{target}' holds '{target}/my-notes.txt', '{target}/sub/mine.csv', "
                               "which unicycle-cosim did not write; replacing the folder would delete them, so it is "
                               "not replaced: move them out of the folder, or choose another folder; nothing was "
                               "written")
    assert snapshot(tmp_path) == before
    (target / "my-notes.txt").unlink()
    (target / "sub" / "mine.csv").unlink()
    with Staged(target, "results folder") as tmp:  # the tool's own files alone: replaced as before
        (tmp / "new.txt").write_text("new")
    assert snapshot(target).keys() == {"new.txt", MARKER}


def test_outputs_written_into_a_folder_of_the_tools_are_its_own(tmp_path):
    """A file or folder written into a folder the tool wrote is added to its list (the campaign folder's files,
    the reproducers folder, a design JSON in a results folder): replacing the folder does not refuse them, while a
    file of the user's inside such a subfolder is still found."""
    target = tool_folder(tmp_path / "c", "campaign.toml")
    with Staged(target / "cases.csv", "table", file=True, force=True) as tmp:
        tmp.write_text("case\n0\n")
    tool_folder(target / "reproducers", "case-0.toml")
    Staged(target, "campaign folder").check()  # accepted: every entry is the tool's
    (target / "reproducers" / "mine.toml").write_text("mine\n")
    with pytest.raises(OutputError, match=rf"holds '{re.escape(str(target))}/reproducers/mine.toml', which"):
        Staged(target, "campaign folder").check()


def test_a_folder_of_an_earlier_version_without_a_list_is_refused_unless_empty(tmp_path):
    old = tmp_path / "old"
    old.mkdir()
    (old / MARKER).write_text("unicycle-cosim\nThis folder was written by unicycle-cosim; its next run or build "
                              "replaces it as a whole.\n")
    Staged(old, "results folder").check()  # the marker alone: nothing to lose
    (old / "summary.json").write_text("{}")
    with pytest.raises(OutputError, match=r"was written by an earlier version of unicycle-cosim, which kept no "
                                          r"list of the files it wrote.*remove or rename that folder once"):
        Staged(old, "results folder").check()


def test_run_out_refuses_a_results_folder_with_a_users_note(tmp_path, capsys):
    out = tmp_path / "r"
    assert main(capsys, "run", *SHORT, "--out", out)[0] == EXIT_OK
    (out / "my-notes.txt").write_text("what I saw\n")
    before = snapshot(tmp_path)
    code, err = main(capsys, "run", *SHORT, "--out", out)
    assert code == EXIT_USAGE
    assert one_line(err).startswith(f"unicycle-cosim: error: results folder '{out}' holds '{out}/my-notes.txt', "
                                    "which unicycle-cosim did not write"), err
    assert snapshot(tmp_path) == before


def test_build_out_dir_refuses_an_fmu_folder_with_a_users_note(tmp_path, capsys, nothing_runs):
    fmus = tool_folder(tmp_path / "fmus", "UnicycleController.fmu", package.STAMP)
    (fmus / "my-notes.txt").write_text("what I saw\n")
    before = snapshot(tmp_path)
    code, err = main(capsys, "build", "--out-dir", fmus, "--quiet")
    assert code == EXIT_USAGE and f"FMU folder '{fmus}' holds '{fmus}/my-notes.txt', which" in one_line(err), err
    assert snapshot(tmp_path) == before


@pytest.mark.parametrize("resume", [False, True])
def test_sweep_out_refuses_a_campaign_folder_with_a_users_note(tmp_path, capsys, monkeypatch, resume):
    from orchestrator import sweep

    def forbidden(*args, **kwargs):
        raise AssertionError("the cluster started before the folder was checked")

    monkeypatch.setattr(sweep, "cluster", forbidden)
    out = tool_folder(tmp_path / "c", "campaign.toml", "cases.csv")
    (out / "my-notes.txt").write_text("what I saw\n")
    before = snapshot(tmp_path)
    code, err = main(capsys, "sweep", "default", "--cases", "2", "--out", out, "--quiet", *(["--resume"] * resume))
    assert code == EXIT_USAGE and f"campaign folder '{out}' holds '{out}/my-notes.txt', which" in one_line(err), err
    assert snapshot(tmp_path) == before


@pytest.mark.parametrize("out_dir, cross_check", [("D", "D"), ("D", "D/cc"), ("D/fmus", "D")])
def test_build_refuses_overlapping_out_dir_and_cross_check(tmp_path, capsys, nothing_runs, out_dir, cross_check):
    tool_folder(tmp_path / "D", "UnicycleController.fmu")  # FMUs of an earlier build: the cross-check must not eat them
    before = snapshot(tmp_path)
    out_dir, cross_check = tmp_path / out_dir, tmp_path / cross_check
    code, err = main(capsys, "build", "--out-dir", out_dir, "--cross-check", cross_check, "--quiet")
    assert code == EXIT_USAGE
    line = one_line(err)
    assert f"FMU folder (--out-dir) '{out_dir}' and the cross-check folder (--cross-check) '{cross_check}'" in line
    assert line.endswith("each is replaced as a whole, so writing one would delete the other: give two separate "
                         "folders; nothing was written")
    assert snapshot(tmp_path) == before


@pytest.mark.parametrize("out, fmu_dir", [("D", "D"), ("D/res", "D"), ("D", "D/fmus"), ("build", None)])
def test_run_refuses_overlapping_out_and_fmu_dir(tmp_path, capsys, monkeypatch, nothing_runs, out, fmu_dir):
    """Also with the default --fmu-dir (build/fmus) inside --out."""
    monkeypatch.chdir(tmp_path)
    tool_folder(tmp_path / "D", "UnicycleController.fmu")
    tool_folder(tmp_path / "build" / "fmus", "UnicycleController.fmu")
    before = snapshot(tmp_path)
    code, err = main(capsys, "run", "--stop-time", "0.2", "--quiet", "--out", out,
                     *(["--fmu-dir", fmu_dir] if fmu_dir else []))
    assert code == EXIT_USAGE
    line = one_line(err)
    assert f"the results folder (--out) '{out}' and the FMU folder (--fmu-dir) '{fmu_dir or 'build/fmus'}'" in line
    assert snapshot(tmp_path) == before


def test_run_explains_why_it_does_not_use_fmus_copied_by_hand(tmp_path, capsys, nothing_runs, product_fmu_dir):
    """Valid FMUs copied into a folder without the build stamp: the message says that run would rebuild them,
    why, and how to run FMUs one built; copied with their build stamp, they are used as they are."""
    mine = tmp_path / "mine"
    mine.mkdir()
    for fmu in package.fmu_paths(product_fmu_dir).values():
        (mine / fmu.name).write_bytes(fmu.read_bytes())
    before = snapshot(tmp_path)
    code, err = main(capsys, "run", "--stop-time", "0.2", "--quiet", "--fmu-dir", mine, "--out", tmp_path / "r")
    assert code == EXIT_USAGE
    line = one_line(err)
    for said in (f"FMU folder '{mine}' holds files unicycle-cosim did not write", "there is no build-stamp.json beside "
                 "them", "scenario paper, variant corrected", "it would rebuild them, but never over files it did not "
                 "write", "copy them with the build-stamp.json of their build folder"):
        assert said in line, line
    assert snapshot(tmp_path) == before
    (mine / package.STAMP).write_bytes((product_fmu_dir / package.STAMP).read_bytes())
    assert package.is_current(Scenario.preset("paper"), "corrected", mine)  # as the message says: used as they are


def test_design_out_creates_no_folder_for_a_typo(tmp_path, capsys, nothing_runs):
    out = tmp_path / "nonexistent" / "a" / "b" / "design.json"
    code, err = main(capsys, "design", "--out", out, "--quiet")
    assert code == EXIT_USAGE
    assert one_line(err) == (f"unicycle-cosim: error: design file '{out}' cannot be written: its folder "
                             f"'{out.parent}' does not exist (no folder is created for it: create it first, or "
                             "correct the path); nothing was written")
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("argv", [["design", "--out", ""], ["run", *SHORT, "--out", ""],
                                  ["build", "--out-dir", ""], ["run", "--fmu-dir", ""],
                                  ["build", "--cross-check", ""], ["check", "x.fmu", "--junit", ""]])
def test_an_empty_path_is_refused_not_taken_for_the_default(tmp_path, capsys, monkeypatch, nothing_runs, argv):
    monkeypatch.chdir(tmp_path)
    code, err = main(capsys, *argv)
    option = argv[argv.index("") - 1]
    assert code == EXIT_USAGE
    assert one_line(err) == (f"unicycle-cosim: error: {option}: the path is empty; give a file or folder name, or "
                             f"leave {option} out (see --help for its default)")
    assert list(tmp_path.iterdir()) == []


# ----------------------------------------------------------------------------------------------- umask
@pytest.mark.parametrize("umask", [0o022, 0o077])
def test_every_folder_and_file_written_follows_the_umask(tmp_path, capsys, umask):
    """build --out-dir (a real build), design --out (into the folder the build created: a typo in --out creates no
    folder), run with the FMUs and run --in-process, into folders created on the way: folders 0777 and files 0666
    less the umask (tempfile's 0700/0600 would fail with umask 022, fixed modes with 077), and no staging or scratch
    folder left."""
    old = os.umask(umask)
    try:
        assert main(capsys, "build", "--out-dir", tmp_path / "b" / "fmus", "--quiet")[0] == EXIT_OK
        assert main(capsys, "design", "--out", tmp_path / "b" / "design.json", "--quiet")[0] == EXIT_OK
        assert main(capsys, "run", "--stop-time", "0.2", "--quiet", "--fmu-dir", tmp_path / "b" / "fmus",
                    "--out", tmp_path / "r" / "fmpy")[0] == EXIT_OK
        assert main(capsys, "run", *SHORT, "--out", tmp_path / "r" / "in-process")[0] == EXIT_OK
    finally:
        os.umask(old)
    written = sorted(tmp_path.rglob("*"))
    assert {p.name for p in written} >= {"design.json", "UnicycleController.fmu", package.STAMP, "summary.json",
                                         "results.csv", "fig1_trajectory.png", MARKER, "fmpy", "in-process"}
    modes = {str(p.relative_to(tmp_path)): p.stat().st_mode & 0o777 for p in written}
    expected = {str(p.relative_to(tmp_path)): (0o777 if p.is_dir() else 0o666) & ~umask for p in written}
    assert modes == expected
    assert not [p for p in written if ".partial-" in p.name or ".work-" in p.name]


# ----------------------------------------------------------------------------------------------- killed runs
def dead_pid() -> int:
    """The PID of a process that has ended."""
    proc = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True,
                          check=True)
    return int(proc.stdout)


def leftovers_of(pid: int, host: str = HOST) -> dict[str, bool]:
    """Names of a staging folder, a staging file and a scratch folder of process ``pid`` -> is a folder."""
    return {f".r.partial-{pid}-{host}-0123abcd": True, f".d.json.partial-{pid}-{host}-89abcdef": False,
            f".r.work-{pid}-{host}-00ff00ff": True}


def make(folder: Path, entries: dict[str, bool]) -> None:
    for name, is_dir in entries.items():
        if is_dir:
            (folder / name).mkdir()
            (folder / name / "UnicyclePlant.fmu").write_bytes(b"half")
        else:
            (folder / name).write_text("{")


def test_staging_and_scratch_names_carry_the_pid_and_host(tmp_path):
    with Staged(tmp_path / "r", "results folder") as folder, scratch(tmp_path / "r") as work:
        assert re.fullmatch(rf"\.r\.partial-{os.getpid()}-{re.escape(HOST)}-[0-9a-f]{{8}}", folder.name)
        assert re.fullmatch(rf"\.r\.work-{os.getpid()}-{re.escape(HOST)}-[0-9a-f]{{8}}", work.name)
        assert work.parent == tmp_path and work.is_dir()
    with Staged(tmp_path / "d.json", "design file", file=True) as staged:
        assert re.fullmatch(rf"\.d\.json\.partial-{os.getpid()}-{re.escape(HOST)}-[0-9a-f]{{8}}", staged.name)
        staged.write_text("{}")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["d.json", "r"]


@pytest.mark.parametrize("enter", ["staged-folder", "staged-file", "scratch", "remove_stale"])
def test_leftovers_of_dead_processes_are_removed_at_the_next_start(tmp_path, enter):
    gone = leftovers_of(dead_pid())
    kept = {**leftovers_of(os.getpid()),                             # this process: alive
            **leftovers_of(1),                                       # alive (init), maybe another user's
            **leftovers_of(dead_pid(), host="elsewhere.example"),   # another machine's: its PID means nothing here
            ".r.partial-abc123": True, "r.partial-1-x-0123abcd": True, ".r.partial-2-h-0123abc": False,
            "notes.txt": False}
    make(tmp_path, gone)
    make(tmp_path, kept)
    if enter == "remove_stale":
        assert sorted(p.name for p in remove_stale(tmp_path)) == sorted(gone)
    elif enter == "scratch":
        with scratch(tmp_path / "other"):
            pass
    else:
        with Staged(tmp_path / ("d.json" if enter == "staged-file" else "out"), "x", file=enter == "staged-file"):
            pass
    outputs = {"staged-folder": ["out"], "staged-file": ["d.json"]}.get(enter, [])
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted([*kept, *outputs])


def test_scratch_is_removed_after_a_failure_and_follows_the_umask(tmp_path):
    with pytest.raises(RuntimeError):
        with scratch(tmp_path / "r") as work:
            (work / "plant").mkdir()
            raise RuntimeError("failed")
    assert list(tmp_path.iterdir()) == []
    old = os.umask(0o027)
    try:
        with scratch(tmp_path / "r") as work:
            assert work.stat().st_mode & 0o777 == 0o750
    finally:
        os.umask(old)


def test_scratch_that_cannot_be_created_is_an_output_error(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("")
    with pytest.raises(OutputError, match="no temporary folder can be created in"):
        with scratch(blocker / "r"):
            raise AssertionError("entered")


# ----------------------------------------------------------------------------------------------- interruption
def test_stop_raises_interrupted_once_requested():
    stop = Stop()
    stop.check("anywhere")  # not requested: nothing
    stop.request(signal.SIGTERM)
    stop.request(signal.SIGINT)  # the first request is kept
    with pytest.raises(Interrupted) as info:
        stop.check("at t = 1 s")
    assert (info.value.where, info.value.signum, str(info.value)) == ("at t = 1 s", signal.SIGTERM,
                                                                      "interrupted at t = 1 s")
    assert not isinstance(info.value, Exception)  # no "except Exception" takes it for a failure


def test_an_interrupted_staging_is_discarded_and_the_old_folder_kept(tmp_path):
    target = tmp_path / "r"
    with Staged(target, "results folder") as tmp:
        (tmp / "old.txt").write_text("old")
    old = snapshot(target)
    stop = Stop()
    with pytest.raises(Interrupted):
        with Staged(target, "results folder") as tmp:
            (tmp / "half.txt").write_text("half")
            stop.request()
            stop.check("while writing")
    assert snapshot(target) == old
    assert sorted(p.name for p in tmp_path.iterdir()) == ["r"]


def test_build_stops_between_fmus_and_writes_nothing(tmp_path, monkeypatch):
    """A stop requested while the first FMU builds: the build stops before the second one, the folder is not
    written."""
    stop = Stop()
    built = []

    def fake_build_fmu(script, out_dir, resources=None, start_values=None):
        built.append(script)
        stop.request(signal.SIGINT)
        return Path(out_dir) / "x.fmu"

    monkeypatch.setattr(package, "build_fmu", fake_build_fmu)
    with pytest.raises(Interrupted, match="interrupted while building the FMUs"):
        package.build_all(Scenario.preset("paper"), "corrected", tmp_path / "fmus", stop=stop)
    assert len(built) == 1 and list(tmp_path.iterdir()) == []

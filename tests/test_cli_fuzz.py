"""Fuzz campaign of the command line (issue 11, CLI part): random argument lists for ``design``, ``build``, ``run`` and
``check``, each run in a fresh working directory holding a user's files (``make_tree``).

Generation (``Picker``): each option has values the product should accept and values it should refuse (presets,
TOML files good and broken, a folder, a non-UTF-8 file, missing paths; variants; output paths new, existing with a
user's file, empty, the tool's own, ``.``, ``..``, under a regular file, ``/proc/x``, through a symlink, outside the
working directory; stop times and steps valid, zero, negative, nan, inf, huge, text, not a whole number of steps;
masters; flags; unknown options).  An example has every value valid, or all valid but one option's, or any values;
the options come in a random order, sometimes as ``--opt=value``.  Explicit examples pin the main refusals.

For every example (``run_example``):

* the exit status is 0, 1, 2 or 3 for ``design``, ``build`` and ``run`` (``orchestrator/cli.py``: 0 ok, 1 a failure,
  2 the user's input, 3 a violated constraint; argparse's usage errors are 2 as well); ``check`` exits 1 when it
  reports problems, its documented contract (``orchestrator.check``, cli.py; see ``_check_check``);
* no exception escapes ``main`` and stderr never holds a traceback; a refusal or failure (1 or 2) is exactly one
  ``unicycle-cosim: error: ...`` line, the last (progress bars aside; argparse: its ``usage:`` lines and
  ``unicycle-cosim ...: error: ...``); a violation (3) is reported as ``unicycle-cosim: constraint violated: ...``;
* the user's files and folders are unchanged (type, content, mtime), also inside a folder given as an output (the
  only exception: ``design --out FILE --force`` replaces that one file); the tool's own (``tool_dir``, ``own.json``)
  may change only when they are the output;
* nothing new appears except at or under the output path the command was given (``design --out``, ``build
  --out-dir``, ``run --out`` and, for a co-simulation run, ``--fmu-dir``) or its default when none was given
  (``results/<scenario>-<variant>/design.json``, ``build/fmus``, ``results/<scenario>-<variant>`` and
  ``build/fmus``), besides the folders created on the way to it and the tool's ``.unicycle-cosim`` marker in them;
  the snapshot covers the *parent* of the working directory, so a write outside it is seen too (``../outside`` asks
  for exactly that);
* a refusal or failure (exit 1 or 2) leaves everything as it was, except the FMUs a co-simulation run built before
  failing; the working directory, its parents and ``/`` are always refused;
* a success wrote what it promises (the design JSON, the results folder with its marker, the three FMUs and the
  build stamp) and ``run`` exits 3 exactly when its summary has a violated constraint (0 with
  ``--allow-violations``);
* ``main`` leaves the process's working directory where it was.

Which option a token means is decided by the product's own argparse parser (``cli._parser``: e.g. ``build --out``
is argparse's abbreviation of ``--out-dir``); everything else (default folders, scenario names, expected files) is
written out here.

Speed: ``run`` examples are ``--in-process`` with a stop time of at most 0.2 s or refused before the simulation; a
co-simulation example is refused, or builds its FMUs with a stand-in for ``package.build_fmu`` (pythonfmu and the
compiler; ``build_all`` and its ``Staged`` folder around it are the real ones) and then fails to load them (exit 1).
Real builds: one explicit ``build`` example and the conftest fixture ``product_fmu_dir`` (one explicit co-simulation
``run`` of 0.2 s, one explicit ``check`` of a product FMU).  ``test_console_script_fuzz`` runs a few examples
through ``.venv/bin/unicycle-cosim`` for the real exit status and stderr (none of them builds).

Counts per sub-command and exit status are printed at the end of each test (visible without ``-s``).
"""

from __future__ import annotations

import collections
import contextlib
import hashlib
import io
import json
import os
import re
import shutil
import stat
import subprocess
import sys
import traceback
import zipfile
from dataclasses import dataclass
from pathlib import Path

import pytest
from conftest import FUZZ_SCALE
from hypothesis import example, given, settings
from hypothesis import strategies as st

from fmu_src.fmi import package
from fmu_src.outputs import MARKER, TOOL, marker_text
from fmu_src.scenario import Scenario
from fmu_src.systems.write import FILES as SYSTEM_FILES
from orchestrator import cli
from orchestrator.campaign import toml_text

EXE = Path(sys.executable).parent / "unicycle-cosim"
FUZZ = dict(derandomize=True, database=None, deadline=None)

# ----------------------------------------------------------------------------------------------- the user's files
_PAPER = Scenario.preset("paper").to_dict()


def _scenario(**changes) -> str:
    data = json.loads(json.dumps(_PAPER))
    for key, value in changes.items():
        if isinstance(value, dict):
            data[key].update(value)
        else:
            data[key] = value
    return toml_text(data)


GOOD_NAME = "fuzz-good"
NO_ROOM_NAME = "fuzz-noroom"
#: the scenario files of the sentinel tree: relative path -> (content, its name if the product may accept it)
SCENARIO_FILES = {
    # valid, 0.1 s long, so a run without --stop-time stays short
    "scen/good.toml": (_scenario(name=GOOD_NAME, stop_time=0.1), GOOD_NAME),
    # valid TOML and values, but the corrected design has no room to the workspace boundary (exit 2, DesignError)
    "scen/no_room.toml": (_scenario(name=NO_ROOM_NAME, stop_time=0.1, workspace={"x": [-1.0, 1.0], "y": [-1.0, 1.0]},
                                    initial={"pose": [0.9, 0.9, 1.5]}), NO_ROOM_NAME),
    "scen/syntax.toml": ('name = "broken\nstop_time = = 1\n', None),
    "scen/unknown_key.toml": (_scenario(name="fuzz-unknown", stop_time=0.1, colour="red"), None),
    "scen/bad_value.toml": (_scenario(name="fuzz-dmax", stop_time=0.1, perturbations={"d_max": 1.5}), None),
    "scen/wrong_type.toml": (_scenario(name="fuzz-type", stop_time="long"), None),
    "scen/bad_name.toml": (_scenario(name="../escape", stop_time=0.1), None),
    "scen/empty.toml": ("", None),
    "scen/latin1.toml": (_scenario(name="fuzz-latin", stop_time=0.1, description="caf\u00e9").encode("latin-1"), None),
}


def _zip(entries: dict[str, str]) -> bytes:
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as zf:
        for name, text in entries.items():
            zf.writestr(name, text)
    return buf.getvalue()


_MINIMAL_MD = ('<?xml version="1.0" encoding="UTF-8"?>\n<fmiModelDescription fmiVersion="2.0" modelName="m" '
               'guid="{00000000-0000-0000-0000-000000000000}"><CoSimulation modelIdentifier="m"/><ModelVariables/>'
               '<ModelStructure/></fmiModelDescription>\n')

#: the user's files, relative path -> bytes or str; folders are created on the way
USER_FILES = {
    "notes.txt": "a user's notes\n",
    "plain.txt": "a regular file: paths under it cannot be created\n",
    "user_dir/keep.txt": "a user's file inside a folder that may be passed as an output folder\n",
    "user_dir/sub/deep.txt": "deeper\n",
    "tool_dir/" + MARKER: marker_text(["summary.json"]),    # a folder the tool wrote: it may replace it
    "tool_dir/summary.json": '{"old": true}\n',
    "own.json": json.dumps({"written_by": TOOL, "variant": "corrected"}) + "\n",   # a design JSON the tool wrote
    "fmus/x.fmu": "a text file named like an FMU\n",
    "fmus/nomd.fmu": _zip({"readme.txt": "a zip without modelDescription.xml\n"}),
    "fmus/badxml.fmu": _zip({"modelDescription.xml": "<fmiModelDescription fmiVersion='2.0'"}),
    "fmus/minimal.fmu": _zip({"modelDescription.xml": _MINIMAL_MD}),
    "fmus/emptymd.fmu": _zip({"modelDescription.xml": ""}),
    **{path: content for path, (content, _) in SCENARIO_FILES.items()},
}
USER_DIRS = ("empty_dir", "scen/dir.toml", "fmus/dir.fmu")
#: optional parts of the tree: a 'results' and a 'build' folder holding a user's file (the defaults go inside)
OPTIONAL_FILES = {"results": {"results/old-notes.txt": "a user's file in results/\n"},
                  "build": {"build/readme.txt": "a user's file in build/\n"}}


def make_tree(work: Path, optional=()) -> None:
    """The sentinel tree: the user's files, empty folders, symlinks ``alias -> user_dir``, ``dangling -> nowhere``,
    ``loop -> loop`` and the optional ``results/``, ``build/`` folders with a user's file in each."""
    files = dict(USER_FILES)
    for part in optional:
        files.update(OPTIONAL_FILES[part])
    for rel, content in files.items():
        path = work / rel
        path.parent.mkdir(parents=True, exist_ok=True)
        if isinstance(content, bytes):
            path.write_bytes(content)
        else:
            path.write_text(content)
    for rel in USER_DIRS:
        (work / rel).mkdir(parents=True, exist_ok=True)
    (work / "alias").symlink_to("user_dir")
    (work / "dangling").symlink_to("nowhere")   # a symlink to a path that does not exist (yet)
    (work / "loop").symlink_to("loop")          # a symlink loop


def snapshot(root: Path) -> dict[str, tuple]:
    """Every path under ``root`` (symlinks not followed): a file's size, mtime and SHA-256, a folder, a link's
    target."""
    out = {}
    for dirpath, dirnames, filenames in os.walk(root):
        for name in dirnames + filenames:
            path = os.path.join(dirpath, name)
            info = os.lstat(path)
            if stat.S_ISLNK(info.st_mode):
                out[path] = ("link", os.readlink(path))
            elif stat.S_ISDIR(info.st_mode):
                out[path] = ("dir",)
            else:
                with open(path, "rb") as f:
                    digest = hashlib.sha256(f.read()).hexdigest()
                out[path] = ("file", info.st_size, info.st_mtime_ns, digest)
    return out


# ----------------------------------------------------------------------------------------------- the vocabulary
# Each option has values the product should accept and values it should refuse.  An example is "clean" (about one in
# three: valid values only, so that runs and designs really happen) or "dirty" (any value, the valid ones weighted).
W = "{work}"  # replaced by the example's working directory (absolute paths)
LONG = "n" * 300  # longer than a file name may be (255 bytes)

GOOD = ["scen/good.toml", "./scen/good.toml", W + "/scen/good.toml", "scen//good.toml"]
#: --scenario values (None: the option is not given, the default 'paper')
SCENARIOS_OK = [None, "paper", *GOOD, "scen/no_room.toml"]     # no_room: valid, designable by the paper variants only
SCENARIOS_BAD = ["nosuch", "Paper", "", "-", "paper.toml", "missing/none.toml", "scen", "scen/dir.toml",
                 *[p for p in SCENARIO_FILES if p not in ("scen/good.toml", "scen/no_room.toml")], "notes.txt",
                 "/proc/x", "/dev/null", "loop", "dangling", LONG + ".toml"]
#: the scenario name of each --scenario value the product may accept (the default output folders are named after it)
SCENARIO_NAME = {None: "paper", "paper": "paper", **{p: GOOD_NAME for p in GOOD},
                 **{p: name for p, (_, name) in SCENARIO_FILES.items() if name}}
#: the scenarios whose stop time is 40 s: a run of them is always given a --stop-time
LONG_SCENARIOS = (None, "paper")
VARIANTS_OK = [None, "corrected", "paper", "paper-published"]
VARIANTS_BAD = ["Paper", "", "corrected,paper"]                        # argparse: invalid choice
MASTERS_OK = [None, "gauss-seidel", "jacobi"]
MASTERS_BAD = ["GS", ""]
STOP_OK = ["0.05", "0.1", "0.2", "2e-1", "0.002", "0.001"]
STOP_BAD = ["0", "-0", "-1", "-0.1", "nan", "inf", "1e9", "1e400",   # the scenario's rules (exit 2)
            "ten", "-inf", "0,1"]                                    # argparse
STEP_OK = [None, "0.001", "0.002", "0.05", "1e-4"]
STEP_BAD = ["0.003", "0.07", "0.051", "0", "-0.001", "nan", "inf", "1e9", "1e-9",  # 0.003, 0.07: not a whole number
            "x", "1/1000"]                                                          # argparse
#: output folders that are refused before anything is written
REFUSED_DIRS = ["user_dir", "user_dir/", "alias", ".", "..", "./", W, "plain.txt", "plain.txt/out", "notes.txt",
                "own.json", "/proc/x", "/proc/x/y", "/", "scen", "fmus", "loop", "loop/sub", LONG, LONG + "/out"]
#: output folders that may be written (None: the default)
FREE_DIRS = [None, "out", "fresh/nested/out", "empty_dir", "tool_dir", "alias/new", "user_dir/new", "../outside",
             W + "/abs_out", "~", "results/paper-corrected", "build/fmus", "out with space", "r\u00e9sultats",
             "dangling"]
#: design --out values (a file)
DESIGN_OUTS_OK = [None, "d.json", "fresh/nested/d.json", "own.json", "user_dir/new.json", "alias/new.json",
                  "../outside.json", W + "/abs.json", "~", "results/paper-corrected/design.json", "dangling"]
DESIGN_OUTS_BAD = ["notes.txt", "user_dir/keep.txt", "empty_dir", "tool_dir", "user_dir", ".", "..", "plain.txt/d.json",
                   "/proc/x", "/proc/x/d.json", "", "results", "scen/good.toml", "/", "loop", "loop/d.json", LONG,
                   LONG + "/d.json"]   # "" (the default, see _targets) and results (a new file) may be written
#: check paths
CHECK_PATHS = ["fmus/x.fmu", "fmus/nomd.fmu", "fmus/badxml.fmu", "fmus/emptymd.fmu", "fmus/minimal.fmu",
               "fmus/dir.fmu", "missing.fmu",
               "fmus", "notes.txt", "", "/proc/x", "alias", W + "/fmus/x.fmu", "fmus/x.fmu/inner.fmu", "loop",
               LONG + ".fmu"]
#: tokens no sub-command accepts, or options without their value (argparse usage errors), and --help
JUNK = [["--bogus"], ["--bogus=1"], ["-z"], ["extra"], ["--stop_time", "1"], ["--"], ["--scenario"], ["--variant"],
        ["--quiet=yes"], ["-h"]]


@dataclass
class Case:
    """One generated command line (``{work}`` in a token stands for the working directory)."""

    argv: list
    optional: tuple = ()          # optional parts of the sentinel tree (results/, build/)
    real: bool = False            # an explicit example allowed to really build FMUs
    needs_built: bool = False     # copy the product FMUs (conftest ``product_fmu_dir``) to ``fmus_built/``
    via: str | None = None        # "subprocess": always through the console script (an FMU crash is an exit status)


class Picker:
    """Draws option values for one example in one of three modes: every value valid (``fault`` None), every value
    valid but one option's, which is invalid (``fault`` names it), or any value (``fault`` "any", the valid ones
    weighted).  One-fault examples are what make each refusal rule visible on its own."""

    def __init__(self, draw, options, clean=3):
        self.draw = draw
        self.fault = draw(st.sampled_from([None] * clean + list(options) + ["junk", "any", "any"]))

    def __call__(self, name, ok, bad, weight=2):
        if self.fault == name and bad:
            return self.draw(st.sampled_from(bad))
        if self.fault == "any":
            return self.draw(st.sampled_from(ok * weight + bad))
        return self.draw(st.sampled_from(ok))

    def tokens(self, name, value):
        """The tokens of ``name value`` (sometimes ``name=value``), none when ``value`` is None."""
        if value is None:
            return []
        return [f"{name}={value}"] if self.draw(st.integers(0, 5)) == 0 else [name, value]

    def flag(self, name, weight=3):
        return [name] if self.draw(st.integers(0, weight)) == 0 else []

    def common(self, scenario):
        """--scenario ``scenario``, --variant, --quiet, --allow-unverified."""
        return [self.tokens("--scenario", scenario), self.tokens("--variant", self("variant", VARIANTS_OK,
                                                                                   VARIANTS_BAD, 6)),
                self.flag("--quiet", 1), self.flag("--allow-unverified")]

    def assemble(self, command, groups):
        """``command`` and the option groups in a random order, with a junk group if that is the fault (or sometimes
        with any values)."""
        groups = [g for g in groups if g]
        if self.fault == "junk" or (self.fault == "any" and self.draw(st.integers(0, 3)) == 0):
            groups.append(self.draw(st.sampled_from(JUNK)))
        groups = self.draw(st.permutations(groups)) if groups else []
        return [command] + [tok for g in groups for tok in g]


def _optional_tree(draw):
    return tuple(p for p in ("results", "build") if draw(st.booleans()))


@st.composite
def design_case(draw):
    pick = Picker(draw, ["scenario", "variant", "out"])
    groups = pick.common(pick("scenario", SCENARIOS_OK, SCENARIOS_BAD)) + [
        pick.tokens("--out", pick("out", DESIGN_OUTS_OK, DESIGN_OUTS_BAD)), pick.flag("--force")]
    return Case(pick.assemble("design", groups), _optional_tree(draw))


#: --fmu-dir of a co-simulation run (None: the default build/fmus; "" too, see _targets)
FMU_DIRS = [None, "", "fmus_new", "empty_dir", "tool_dir", "../outside_fmus"]


@st.composite
def run_case(draw, no_build=False):
    """A ``run``: mostly --in-process; a --stop-time of at most 0.2 s (none only with a scenario of 0.1 s or an
    invalid one); a co-simulation run builds its FMUs (stand-in build) and then fails to load them, or
    (``no_build``) is refused before building (a refused --fmu-dir)."""
    pick = Picker(draw, ["scenario", "variant", "stop", "step", "master", "out", "out"], clean=5)
    scenario = pick("scenario", SCENARIOS_OK, SCENARIOS_BAD)
    stop = pick("stop", STOP_OK + ([] if scenario in LONG_SCENARIOS else [None]), STOP_BAD)
    groups = pick.common(scenario) + [
        pick.tokens("--stop-time", stop), pick.tokens("--step", pick("step", STEP_OK, STEP_BAD)),
        pick.tokens("--master", pick("master", MASTERS_OK, MASTERS_BAD, 6)),
        pick.tokens("--out", pick("out", FREE_DIRS, REFUSED_DIRS + [""])), pick.flag("--allow-violations")]
    if draw(st.integers(0, 5)) > 0:
        fmu_dir = draw(st.sampled_from([None, "fmus_new", "user_dir", "/proc/x"]))  # not used in-process
        groups += [["--in-process"], pick.tokens("--fmu-dir", fmu_dir)]
    else:
        fmu_dir = draw(st.sampled_from(REFUSED_DIRS if no_build else FMU_DIRS + REFUSED_DIRS))
        groups.append(pick.tokens("--fmu-dir", fmu_dir))
    return Case(pick.assemble("run", groups), _optional_tree(draw))


@st.composite
def build_case(draw, no_build=False):
    """A ``build`` (its FMUs from the stand-in build), or (``no_build``) one refused before building."""
    pick = Picker(draw, ["scenario", "variant", "out", "out"])
    scenario = pick("scenario", SCENARIOS_OK, SCENARIOS_BAD)
    out_dir = draw(st.sampled_from(REFUSED_DIRS)) if no_build else pick("out", FREE_DIRS, REFUSED_DIRS + [""])
    name = draw(st.sampled_from(["--out-dir", "--out-dir", "--out-dir", "--out"]))  # --out: argparse abbreviation
    groups = pick.common(scenario) + [pick.tokens(name, out_dir)]
    return Case(pick.assemble("build", groups), _optional_tree(draw))


@st.composite
def check_case(draw):
    paths = draw(st.lists(st.sampled_from(CHECK_PATHS), min_size=1, max_size=5))
    groups = [[p] for p in paths]
    if draw(st.integers(0, 9)) == 0:
        groups.append(draw(st.sampled_from([[], ["--quiet"], ["--scenario", "paper"], ["--bogus"]])))
    groups = draw(st.permutations(groups))
    return Case(["check"] + [tok for g in groups for tok in g])


# ----------------------------------------------------------------------------------------------- running one example
COUNTS: collections.Counter = collections.Counter()
#: the error lines of the failures (exit 1), shortened, for the report: a user's error must not be among them
FAILURES: collections.Counter = collections.Counter()


def _parse(argv):
    """What argparse makes of ``argv`` (the product's parser): ("ok", namespace), ("help", None), ("usage", None)."""
    with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
        try:
            return "ok", cli._parser().parse_args(argv)
        except SystemExit as exc:
            return ("help" if exc.code == 0 else "usage"), None


def _call_in_process(argv, work: Path):
    """``cli.main(argv)`` with cwd = ``work``; returns (exit status, stdout, stderr, cwd after the call)."""
    out, err = io.StringIO(), io.StringIO()
    old = os.getcwd()
    os.chdir(work)
    try:
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            try:
                code = cli.main(argv)
            except SystemExit as exc:  # argparse (usage error 2, --help 0)
                code = exc.code
            except BaseException:  # would be a traceback from the console script
                code = "uncaught"
                err.write(traceback.format_exc())
        after = os.getcwd()
    finally:
        os.chdir(old)
    return code, out.getvalue(), err.getvalue(), after


def _call_console_script(argv, work: Path):
    proc = subprocess.run([str(EXE), *argv], cwd=work, capture_output=True, text=True, timeout=600,
                          stdin=subprocess.DEVNULL)
    return proc.returncode, proc.stdout, proc.stderr, str(work)


def _visible_lines(err: str) -> list[str]:
    """stderr as a terminal shows it: the text after each line's last carriage return, without the progress bars."""
    lines = [seg.split("\r")[-1].rstrip() for seg in err.split("\n")]
    return [ln for ln in lines if ln.strip() and "%|" not in ln]


def _resolve(work: Path, value: str) -> Path:
    return Path(os.path.realpath(os.path.join(work, value)))


def _targets(ns, work: Path) -> list:
    """The output paths of a parsed command line, with the defaults of cli.py when an option is not given (an
    empty ``--out`` counts as not given: cli.py tests ``if args.out``)."""
    name = SCENARIO_NAME.get(None if ns.command == "check" else _unformat(ns.scenario, work))
    variant = getattr(ns, "variant", None)
    default = None if name is None else f"results/{name}-{variant}"
    if ns.command == "design":
        out = ns.out or (default and f"{default}/design.json")
        return [] if out is None else [(_resolve(work, out), "file", "out")]
    if ns.command == "build":
        return [(_resolve(work, ns.out_dir), "dir", "out")]
    if ns.command == "run":
        out = ns.out or default
        found = [] if out is None else [(_resolve(work, out), "dir", "out")]
        if not ns.in_process:
            found.append((_resolve(work, ns.fmu_dir or "build/fmus"), "dir", "fmu"))
        return found
    return []


def _unformat(value, work: Path):
    return value if value is None else value.replace(str(work), W)


def _allowed(path: Path, targets, before: dict) -> bool:
    """May ``path`` (new, changed or gone) differ: at or under a target, a folder created on the way to one, or the
    marker inside such a folder."""
    for target, _, _ in targets:
        if path == target or target in path.parents:
            return True
        new_ancestor = lambda p: p in target.parents and str(p) not in before  # noqa: E731
        if new_ancestor(path) or (path.name == MARKER and new_ancestor(path.parent)):
            return True
    return False


#: the tool's own files in the sentinel tree (it may replace them when they are its output); all others are the user's
TOOL_OWNED = ("tool_dir", "own.json", "fmus_built")


def _check_tree(before: dict, after: dict, work: Path, targets, code, in_process_run: bool, forced: Path | None):
    """The user's files are intact, even inside an output folder (only ``design --force`` replaces one, its
    target), and every difference lies where the command may write."""
    changed = sorted(p for p in set(before) | set(after) if before.get(p) != after.get(p))
    owned = [str(work / name) for name in TOOL_OWNED]
    users = [p for p in changed if p in before and not any(p == o or p.startswith(o + os.sep) for o in owned)
             and not (forced is not None and p == str(forced) and before[p][0] == "file")]
    assert not users, "the user's files were changed or removed:\n" \
        + "\n".join(f"  {p}: {before.get(p)} -> {after.get(p)}" for p in users)
    if code in (1, 2):  # a refusal or a failure writes nothing, except FMUs a co-simulation run built first
        targets = [t for t in targets if t[2] == "fmu" and code == 1 and not in_process_run]
    stray = [p for p in changed if not _allowed(Path(p), targets, before)]
    assert not stray, "written or changed outside the output path(s) " + repr([str(t[0]) for t in targets]) + ":\n" \
        + "\n".join(f"  {p}: {before.get(p)} -> {after.get(p)}" for p in stray)


def _check_outputs(ns, targets, code: int, stdout: str) -> None:
    """A success wrote what it promises."""
    for target, kind, role in targets:
        if role == "fmu":
            continue
        if ns.command == "design":
            doc = json.loads(target.read_text())
            assert doc.get("written_by") == TOOL and doc["variant"] == ns.variant, target
        elif ns.command == "run":
            names = {p.name for p in target.iterdir()}
            assert {MARKER, "summary.json", "results.csv", "design.json"} <= names, names
            summary = json.loads((target / "summary.json").read_text())
            satisfied = summary["constraints"]["satisfied"]
            assert ("violations.csv" in names) == (not satisfied), names
            assert code == (0 if satisfied or ns.allow_violations else 3), (code, satisfied)
            assert summary["engine"] == ("in-process" if ns.in_process else "fmpy")
        elif ns.command == "build":
            names = {p.name for p in target.iterdir()}
            assert {MARKER, package.STAMP, *(f"{m}.fmu" for m in package.MODELS)} <= names, names


def _check_stderr(state: str, code, err: str) -> None:
    """No traceback; a refusal or failure is one error line; a violation is reported (``state``: ``_parse``)."""
    assert "Traceback" not in err, f"exit {code} with a traceback on stderr:\n{err}"
    lines = _visible_lines(err)
    errors = [ln for ln in lines if ln.startswith("unicycle-cosim: error: ")]
    if state == "usage":
        assert lines and lines[0].startswith("usage: unicycle-cosim"), err
        assert re.match(r"unicycle-cosim( \w+)?: error: ", lines[-1]), err
    elif code in (1, 2):
        assert len(errors) == 1 and lines[-1] == errors[0], f"exit {code}: not one error line:\n{err}"
        others = [ln for ln in lines if ln not in errors and not ln.startswith("building the FMUs into ")]
        assert not others, f"exit {code}: other lines on stderr:\n{err}"
    else:
        assert not errors, err
        if code == 3:
            assert any(ln.startswith("unicycle-cosim: constraint violated: ") for ln in lines), err


def _check_check(argv, code, stdout: str, err: str) -> None:
    """``check``: every path given gets its verdict on stdout (lines ``PATH: ...``, exactly ``PATH: OK`` when it
    passed), also after a malformed FMU; the exit status is 0 exactly when every FMU passed, else 1 (one or more FMUs
    with problems: ``orchestrator.check``); no error line (a crash of the check)."""
    lines = stdout.splitlines()
    failed = 0
    for path in argv[1:]:
        verdict = [ln for ln in lines if ln.startswith(f"{path}: ")]
        assert verdict, f"no verdict for {path!r}"
        failed += verdict != [f"{path}: OK"]
    assert code == (0 if failed == 0 else 1), f"check exit {code}, {failed} FMU(s) with problems"
    assert not any(ln.startswith("unicycle-cosim: error: ") for ln in _visible_lines(err)), "the check crashed"


def run_example(case: Case, base: Path, via: str, built: Path | None = None) -> None:
    """Run one example in a fresh working directory ``base/work`` and check everything (module docstring)."""
    if base.exists():
        shutil.rmtree(base)
    work = base / "work"
    work.mkdir(parents=True)
    make_tree(work, case.optional)
    if case.needs_built:
        shutil.copytree(built, work / "fmus_built", symlinks=True)
    argv = [tok.replace(W, str(work)) for tok in case.argv]
    state, ns = _parse(argv)
    before = snapshot(base)
    via = case.via or via
    code, stdout, err, cwd_after = (_call_in_process if via == "in-process" else _call_console_script)(argv, work)
    COUNTS[(via, argv[0], "2 (argparse)" if state == "usage" and code == 2 else str(code))] += 1
    if code == 1 and argv[0] != "check":
        FAILURES[(argv[0], re.sub(r"'[^']*'", "'...'", (_visible_lines(err) or [""])[-1])[:110])] += 1
    after = snapshot(base)
    where = f"\ncommand line: {argv!r}\ncwd: {work}\nexit: {code}\nstdout: {stdout[-2000:]}\nstderr: {err[-3000:]}"
    try:
        assert code != "uncaught", "an exception escaped main"
        assert cwd_after == str(work), f"main changed the working directory to {cwd_after}"
        if state == "usage":
            assert code == 2, "argparse refused the command line"
        if state != "ok":
            targets = []
        else:
            targets = _targets(ns, work)
        if argv[0] == "check" and state == "ok":
            _check_check(argv, code, stdout, err)
            assert "Traceback" not in err, err
        else:
            assert code in (0, 1, 2, 3), f"exit status {code}"
            _check_stderr(state, code, err)
            if code == 1:  # nothing in the vocabulary fails but the stand-in FMUs: any other exit 1 is a user error
                cosim = state == "ok" and ns.command == "run" and not ns.in_process
                assert cosim and _visible_lines(err)[-1].startswith("unicycle-cosim: error: FMUError: "), \
                    "exit 1 (a failure) for the user's input: cli.py gives exit 2 for a bad argument or a refused " \
                    "output path"
        for target, _, _ in targets:  # the working directory, its parents and / are never output folders
            if work == target or target in work.parents:
                assert code == 2, f"{target} contains the working directory and was not refused"
        in_process_run = state == "ok" and ns.command == "run" and ns.in_process
        forced = targets[0][0] if state == "ok" and ns.command == "design" and ns.force and targets else None
        _check_tree(before, after, work, targets, code if state == "ok" else 2, in_process_run, forced)
        if state == "ok" and code in (0, 3) and argv[0] != "check":
            _check_outputs(ns, targets, code, stdout)
    except AssertionError as exc:
        first = str(exc).splitlines()[0] if str(exc) else "assertion failed"
        last = (_visible_lines(err) or [""])[-1]
        kind = " | ".join(re.sub(r"'[^']*'", "'...'", text.replace(str(work), W).replace(LONG, "LONG"))[:160]
                          for text in (argv[0], first, last))
        raise ExampleFailure(kind, f"{exc}{where}") from None
    shutil.rmtree(base)


class ExampleFailure(AssertionError):
    """A failed example; ``kind`` (command, broken rule, last stderr line, paths shortened) groups alike ones."""

    def __init__(self, kind: str, text: str):
        super().__init__(text)
        self.kind = kind


#: the failed examples of the running fuzz test: kind -> [count, first example's report]
FOUND: dict = {}


def fuzz_one(case: Case, base: Path, via: str, built: Path | None = None) -> None:
    """``run_example``, recording a failure in ``FOUND`` instead of stopping the campaign: every example runs (the
    counts are complete, no shrinking on a busy machine) and every distinct defect is reported at the end."""
    try:
        run_example(case, base, via, built)
    except ExampleFailure as exc:
        entry = FOUND.setdefault(exc.kind, [0, str(exc)])
        entry[0] += 1


def _print_counts(capsys, title: str) -> int:
    rows = sorted(COUNTS.items())
    total = sum(n for _, n in rows)
    with capsys.disabled():
        print(f"\n{title}: {total} examples")
        per_command = collections.Counter()
        for (v, command, code), n in rows:
            per_command[(v, command)] += n
        for (v, command), n in sorted(per_command.items()):
            codes = ", ".join(f"exit {c}: {m}" for (v2, c2, c), m in rows if (v2, c2) == (v, command))
            print(f"  {v:10s} {command:6s} {n:4d}  ({codes})")
        for (command, line), n in sorted(FAILURES.items()):
            print(f"  exit 1 of {command}, {n} x: {line}")
    return total


@pytest.fixture
def fake_builds(monkeypatch):
    """``package.build_fmu`` (pythonfmu and the C compiler) replaced by a stand-in that writes a file that is not an
    FMU, unless ``state["on"]`` (the explicit real build); counts both.  The loop's system files (SSP, OSP,
    container), which are made from the FMUs, get stand-ins alike."""
    real_build, real_systems = package.build_fmu, package.write_system_files
    names = {script: name for name, script in package.MODELS.items()}
    state = {"on": False, "real": 0, "fake": 0}

    def build_fmu(script, out_dir, **kwargs):
        if state["on"]:
            state["real"] += 1
            return real_build(script, out_dir, **kwargs)
        state["fake"] += 1
        path = Path(out_dir) / f"{names[script]}.fmu"
        path.write_bytes(b"not an FMU: stand-in build of tests/test_cli_fuzz.py\n")
        return path

    def write_system_files(out_dir, scenario):
        if state["on"]:
            return real_systems(out_dir, scenario)
        paths = [Path(out_dir) / name for name in SYSTEM_FILES]
        for path in paths:
            path.write_bytes(b"stand-in system file of tests/test_cli_fuzz.py\n")
        return paths

    monkeypatch.setattr(package, "build_fmu", build_fmu)
    monkeypatch.setattr(package, "write_system_files", write_system_files)
    return state


def _real(path: Path) -> Path:
    return Path(os.path.realpath(path))


def _counted(capsys, name, minimum, body):
    """Run the fuzz test ``body``, print its counts, fail with every distinct kind of failed example."""
    COUNTS.clear()
    FAILURES.clear()
    FOUND.clear()
    try:
        body()
    finally:
        total = _print_counts(capsys, name)
    if FOUND:
        report = "\n\n".join(f"[{n} example(s)] {kind}\nfirst: {text}" for kind, (n, text) in FOUND.items())
        pytest.fail(f"{sum(n for n, _ in FOUND.values())} of {total} examples failed, {len(FOUND)} kind(s):\n\n"
                    f"{report}", pytrace=False)
    assert total >= minimum, f"only {total} examples ran"


# ----------------------------------------------------------------------------------------------- the tests
def test_design_fuzz(tmp_path, capsys):
    """``design`` with random options: exit 0/1/2/3, one error line, the design JSON only at --out (or
    results/<scenario>-<variant>/design.json), the user's files intact."""
    @settings(max_examples=120 * FUZZ_SCALE, **FUZZ)
    @given(design_case())
    @example(Case(["design", "--out", "user_dir/keep.txt", "--quiet"]))      # a user's file, no --force
    @example(Case(["design", "--out", "tool_dir"]))                          # a folder where a file is wanted
    @example(Case(["design", "--scenario", "scen/no_room.toml"]))  # refused after staging (results/... created)
    @example(Case(["design", "--out", "notes.txt", "--force", "--quiet"]))   # --force replaces the user's file
    def example_(case):
        fuzz_one(case, _real(tmp_path) / "ex", "in-process")

    _counted(capsys, "design fuzz", 110 * FUZZ_SCALE, example_)


def test_run_fuzz(tmp_path, capsys, fake_builds, product_fmu_dir):
    """``run`` with random options: in-process runs of at most 0.2 s, co-simulation runs refused or failing on
    stand-in FMUs, explicit violations (exit 3, and 0 with --allow-violations) and one explicit co-simulation run
    of 0.2 s with the product FMUs (through the console script: a crash of an FMU is an exit status)."""
    @settings(max_examples=50 * FUZZ_SCALE, **FUZZ)
    @given(run_case())
    @example(Case(["run", "--fmu-dir", "fmus_built", "--stop-time", "0.2", "--out", "res", "--quiet"],
                  needs_built=True, via="subprocess"))
    @example(Case(["run", "--in-process", "--variant", "paper", "--stop-time", "0.05", "--out", "v", "--quiet"]))
    @example(Case(["run", "--in-process", "--variant", "paper", "--stop-time", "0.05", "--allow-violations"]))
    @example(Case(["run", "--in-process", "--stop-time", "0.05", "--out", "user_dir", "--quiet"]))
    @example(Case(["run", "--in-process", "--stop-time", "0.05", "--out", "alias"]))
    @example(Case(["run", "--in-process", "--stop-time", "0.05", "--out", "tool_dir", "--quiet"]))
    @example(Case(["run", "--in-process", "--scenario", "scen/no_room.toml", "--out", "a/b"]))  # refused in staging
    @example(Case(["run", "--stop-time", "0.05", "--fmu-dir", "user_dir", "--out", "out"]))  # after results staged
    @example(Case(["run", "--stop-time", "0.05", "--fmu-dir", "fresh/fmus", "--out", "out", "--quiet"]))  # exit 1
    def example_(case):
        fuzz_one(case, _real(tmp_path) / "ex", "in-process", built=product_fmu_dir)

    _counted(capsys, "run fuzz", 50 * FUZZ_SCALE, example_)
    with capsys.disabled():
        print(f"  stand-in FMU builds: {fake_builds['fake']}, real builds: {fake_builds['real']}")
    assert fake_builds["real"] == 0


def test_build_fuzz(tmp_path, capsys, fake_builds):
    """``build`` with random options (stand-in FMU builds) and one explicit real build into a fresh folder."""
    real = Case(["build", "--out-dir", "fmus_real", "--quiet"], real=True)

    @settings(max_examples=35 * FUZZ_SCALE, **FUZZ)
    @given(build_case())
    @example(real)
    @example(Case(["build", "--out-dir", "user_dir", "--quiet"]))
    @example(Case(["build", "--out", "alias"]))
    @example(Case(["build", "--out-dir", "tool_dir", "--quiet"]))
    @example(Case(["build", "--scenario", "scen/no_room.toml", "--out-dir", "fresh/fmus"]))  # refused in staging
    def example_(case):
        fake_builds["on"] = case.real
        try:
            fuzz_one(case, _real(tmp_path) / "ex", "in-process")
        finally:
            fake_builds["on"] = False

    _counted(capsys, "build fuzz", 35 * FUZZ_SCALE, example_)
    with capsys.disabled():
        print(f"  stand-in FMU builds: {fake_builds['fake']}, real builds: {fake_builds['real']}")
    assert fake_builds["real"] == len(package.MODELS)  # the explicit example, once


def test_check_fuzz(tmp_path, capsys, product_fmu_dir):
    """``check`` on random paths (missing, folders, a text file named x.fmu, zips that are not FMUs, one with a
    malformed modelDescription.xml, one with an incomplete one): exit status 1 when problems are reported, a verdict
    for every path, nothing written; one explicit example checks a product FMU (exit 0)."""
    @settings(max_examples=45 * FUZZ_SCALE, **FUZZ)
    @given(check_case())
    @example(Case(["check"]))
    @example(Case(["check", "fmus_built/UnicycleReference.fmu"], needs_built=True, via="subprocess"))
    def example_(case):
        fuzz_one(case, _real(tmp_path) / "ex", "in-process", built=product_fmu_dir)

    _counted(capsys, "check fuzz", 40 * FUZZ_SCALE, example_)


def test_console_script_fuzz(tmp_path, capsys):
    """A few examples through ``.venv/bin/unicycle-cosim`` (the real exit status and stderr); none builds FMUs."""
    assert EXE.is_file(), EXE

    @settings(max_examples=8 * FUZZ_SCALE, **FUZZ)
    @given(st.one_of(design_case(), run_case(no_build=True), build_case(no_build=True), check_case()))
    @example(Case(["run", "--in-process", "--stop-time", "nan", "--out", "out"]))
    def example_(case):
        fuzz_one(case, _real(tmp_path) / "ex", "subprocess")

    _counted(capsys, "console script fuzz", 8 * FUZZ_SCALE, example_)


#: the defects the campaign found, one reproduction each (they fail until the product is fixed): a user's error
#: reported as a failure (exit 1) instead of exit 2, and ``check`` aborting on a malformed FMU instead of counting it
DEFECTS = {
    "design-out-symlink-loop": ["design", "--out", "loop", "--quiet"],
    "run-out-under-symlink-loop": ["run", "--in-process", "--stop-time", "0.05", "--out", "loop/sub", "--quiet"],
    "build-out-dir-symlink-loop": ["build", "--out-dir", "loop", "--quiet"],
    "design-out-under-too-long-name": ["design", "--out", LONG + "/d.json", "--quiet"],
    "run-out-under-too-long-name": ["run", "--in-process", "--stop-time", "0.05", "--out", LONG + "/out", "--quiet"],
    "build-out-dir-under-too-long-name": ["build", "--out-dir", LONG + "/out", "--quiet"],
    "run-fmu-dir-too-long-name": ["run", "--stop-time", "0.05", "--fmu-dir", LONG, "--out", "out", "--quiet"],
    "check-malformed-model-description": ["check", "fmus/badxml.fmu", "fmus/x.fmu"],
    "check-empty-model-description": ["check", "fmus/emptymd.fmu"],
    "check-too-long-name": ["check", LONG + ".fmu"],
}


@pytest.mark.parametrize("argv", DEFECTS.values(), ids=DEFECTS.keys())
def test_found_defect(argv, tmp_path, fake_builds):
    """Each defect the fuzz campaign found, on its own, with the same checks as every fuzz example."""
    run_example(Case(argv), _real(tmp_path) / "ex", "in-process")

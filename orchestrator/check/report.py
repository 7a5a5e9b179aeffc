"""The reports of ``unicycle-cosim check``: the matrix of checks by FMU as a text table, and as JUnit XML (one
testcase per FMU and check, the format CI services read)."""

from __future__ import annotations

import contextlib
from pathlib import Path
from xml.etree import ElementTree

from fmu_src.outputs import Staged

from .outcome import FAIL, SKIP, printable

#: the name of the test suite; a JUnit file whose suite has another name was not written by this tool
SUITE = "unicycle-cosim check"


class ReportFileError(ValueError):
    """The JUnit file may not be written (the user's input); the message names it and the rule."""


def table(reports) -> str:
    """The matrix: one row per FMU (its file name, unprintable characters escaped), one column per check, each
    cell ``pass``, ``FAIL`` or ``skip``."""
    if not reports:
        return ""
    checks = list(reports[0].outcomes)
    rows = [["FMU", *checks]]
    rows += [[printable(Path(r.path).name or r.path), *(o.status for o in r.outcomes.values())] for r in reports]
    widths = [max(len(row[i]) for row in rows) for i in range(len(rows[0]))]
    return "\n".join("  ".join(cell.ljust(w) for cell, w in zip(row, widths)).rstrip() for row in rows)


def junit(reports) -> ElementTree.Element:
    """The JUnit document: one ``testsuite``, one ``testcase`` per FMU (``classname``) and check (``name``); a
    failing check has a ``failure`` whose message is its first problem and whose text lists them all, a skipped
    one a ``skipped`` with the reason, a pass with a note the note as ``system-out``."""
    cases = [(r, name, o) for r in reports for name, o in r.outcomes.items()]
    counts = {"tests": str(len(cases)), "failures": str(sum(o.status == FAIL for _, _, o in cases)),
              "errors": "0", "skipped": str(sum(o.status == SKIP for _, _, o in cases))}
    root = ElementTree.Element("testsuites", {"name": SUITE, **counts})
    suite = ElementTree.SubElement(root, "testsuite", {"name": SUITE, **counts})
    for report, name, outcome in cases:
        case = ElementTree.SubElement(suite, "testcase", {"classname": report.path, "name": name})
        if outcome.status == FAIL:
            ElementTree.SubElement(case, "failure", {"message": outcome.messages[0], "type": "FMU problem"}).text = \
                "\n".join(outcome.messages)
        elif outcome.status == SKIP:
            ElementTree.SubElement(case, "skipped", {"message": outcome.messages[0]})
        elif outcome.messages:  # a pass with a note
            ElementTree.SubElement(case, "system-out").text = "\n".join(outcome.messages)
    return root


def check_target(path: str | Path) -> None:
    """Refuse (``ReportFileError``) a JUnit target that is a folder, or an existing file that is not a JUnit
    report of this tool: nothing of the user's is overwritten."""
    path = Path(path)
    if path.is_dir():
        raise ReportFileError(f"--junit {path}: is a folder; give a file name")
    if path.exists() or path.is_symlink():
        try:
            ours = ElementTree.parse(path).getroot().get("name") == SUITE
        except (OSError, ElementTree.ParseError):
            ours = False
        if not ours:
            raise ReportFileError(f"--junit {path}: exists and is not a JUnit report written by {SUITE}; "
                                  "refusing to replace it")
    if not path.parent.is_dir():
        raise ReportFileError(f"--junit {path}: the folder {path.parent} does not exist")


@contextlib.contextmanager
def junit_file(path: str | Path):
    """The JUnit target ``path``, checked (``check_target``) and staged (``fmu_src.outputs.Staged``): yields
    ``write(reports)``, whose report is renamed over ``path`` when the block ends without an exception.  Entered
    before the checks run, so a file that cannot be created there is refused (``OutputError``) before any check;
    a write the file system refuses raises ``WriteError`` naming the file; either way ``path`` is left as it was."""
    check_target(path)
    with Staged(path, "JUnit file", file=True, force=True) as tmp:  # force: check_target vouched for an old one
        def write(reports) -> None:
            tree = ElementTree.ElementTree(junit(reports))
            ElementTree.indent(tree)
            tree.write(tmp, encoding="utf-8", xml_declaration=True)

        yield write


def write_junit(reports, path: str | Path) -> None:
    """Write the JUnit document of ``reports`` to ``path`` (see ``junit_file``)."""
    with junit_file(path) as write:
        write(reports)

"""The vocabulary every part of ``unicycle-cosim check`` speaks: a check's ``Outcome`` (``PASS``, ``FAIL`` or
``SKIP`` with its lines), the ``Report`` of one FMU, and the one-line, printable form of any text it shows."""

from __future__ import annotations

from dataclasses import dataclass, field

PASS, FAIL, SKIP = "pass", "FAIL", "skip"


@dataclass
class Outcome:
    """One check of one FMU: ``PASS`` (``messages``: notes, if any), ``FAIL`` (``messages``: the problems, one line
    each) or ``SKIP`` (``messages``: the reason)."""

    status: str
    messages: list = field(default_factory=list)


@dataclass
class Report:
    """The checks of one FMU, {check name: Outcome} in the order of ``compliance.CHECKS`` (+ ``HOST_CHECKS``)."""

    path: str
    outcomes: dict

    @property
    def problems(self) -> list[str]:
        """Every problem, one line each, in the order of the checks."""
        return [m for o in self.outcomes.values() if o.status == FAIL for m in o.messages]


def printable(text: str) -> str:
    """``text`` with unprintable characters (line breaks, undecodable bytes of file names) escaped."""
    return "".join(c if c.isprintable() else c.encode("unicode_escape", "backslashreplace").decode() for c in text)


def one_line(text: str) -> str:
    """``text`` as one printable line: its runs of white space (line breaks included) as one blank."""
    return printable(" ".join(text.split()))

"""The code examples of the README and of the docs/ pages work as shown, and their links lead somewhere.

- Every fenced code block carries a language: ``python`` blocks are run, each on its own in a fresh temporary
  working directory (with the product FMUs already in ``build/fmus``, so that the example does not spend a
  minute building them), after the replacements of ``REPLACEMENTS`` that only shorten the simulated time;
  ``sh`` blocks are command lines, checked like the inline ones below; other languages (``text``, ``toml``,
  ``json``) are shown, not run.
- Every command line of the pages, in an ``sh`` block or an inline code span, parses: ``unicycle-cosim ...`` with
  the command line's own argparse parser (the sub-command and every option exist, choices are valid), and
  ``python DIR/X.py [--opt ...]`` names a script of the repository that defines each option.  A synopsis
  (``unicycle-cosim build [--kind K] ...``) names a sub-command and only options it has.
- Each row of the README's command table names a sub-command and only options that sub-command has, on one line
  of at most ``MAX_ROW`` characters.
- The README's test command is the one ``.ci/run`` runs; the README is at most ``MAX_README`` bytes.
- Every relative link and image of every page names a file of the repository, and every ``#anchor`` a heading of
  the page it points to.

No timing is asserted.
"""

from __future__ import annotations

import contextlib
import io
import os
import re
import shlex
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
README = ROOT / "README.md"
#: the pages checked: the README and every page of docs/
PAGES = [README, *sorted((ROOT / "docs").glob("*.md"))]
#: the README is a guide; the reference is in docs/
MAX_README = 15_000
#: the longest row of the README's command table (one line per command)
MAX_ROW = 160

#: text of a python block -> what the test runs instead; each must match somewhere, so a stale one fails.  They
#: only shorten the simulated time (40 s -> 0.5 s or 1 s); everything else runs as written.
REPLACEMENTS = {
    'run("paper", variant="corrected", engine="fmpy"': 'run("paper", stop_time=0.5, variant="corrected", engine="fmpy"',
    "range(int(round(scenario.stop_time / dt)))": "range(int(round(1.0 / dt)))",
}
#: languages of blocks that are shown, not run
SHOWN = {"text", "toml", "json"}

_FENCE = re.compile(r"^```([^\n`]*)\n(.*?)^```[ \t]*$", re.M | re.S)
_INLINE = re.compile(r"(?<!`)`([^`\n]+)`(?!`)")


def _name(page: Path) -> str:
    return str(page.relative_to(ROOT))


def _blocks(page: Path = README) -> list[tuple[int, str, str]]:
    """(line number, language, text) of every fenced block of ``page``."""
    text = page.read_text(encoding="utf-8")
    return [(text.count("\n", 0, m.start()) + 1, m.group(1).strip(), m.group(2)) for m in _FENCE.finditer(text)]


def _prose(page: Path = README) -> str:
    """``page`` without its fenced blocks."""
    return _FENCE.sub("", page.read_text(encoding="utf-8"))


def _python_blocks():
    return [pytest.param(text, id=f"{_name(page)}-line-{line}")
            for page in PAGES for line, lang, text in _blocks(page) if lang == "python"]


def _shell_commands(text: str) -> list[list[str]]:
    """The simple commands of a shell command line (split at ``&&``, ``||``, ``;``, ``|`` and new lines)."""
    commands, current = [], []
    for line in text.splitlines():
        lexer = shlex.shlex(line, posix=True, punctuation_chars=";&|")
        lexer.whitespace_split = True
        lexer.commenters = "#"
        for token in lexer:
            if token in {"&&", "||", ";", "|", "&"}:
                commands.append(current)
                current = []
            else:
                current.append(token)
        commands.append(current)
        current = []
    return [c for c in commands if c]


def _checked(argv: list[str]) -> bool:
    """Whether ``argv`` is a command line of this project: ``unicycle-cosim ...`` or ``python SCRIPT.py ...``."""
    if Path(argv[0]).name == "unicycle-cosim":
        return True
    return Path(argv[0]).name in {"python", "python3"} and len(argv) > 1 and argv[1].endswith(".py")


def _synopsis(span: str) -> bool:
    """Whether an inline span is a synopsis (``unicycle-cosim build [--kind K] ...``) rather than a command line."""
    return span.startswith("unicycle-cosim ") and (any(c in span for c in "[]|") or span.endswith("..."))


def _readme_commands() -> list[tuple[str, list[str]]]:
    """(where, argv) of every command line of the pages that the test checks (the first place each is shown)."""
    found = []
    for page in PAGES:
        for line, lang, text in _blocks(page):
            if lang == "sh":
                found += [(f"{_name(page)}: sh block at line {line}", argv) for argv in _shell_commands(text)]
        for span in _INLINE.findall(_prose(page)):
            if span.startswith(("unicycle-cosim ", "python ")) and not _synopsis(span):
                found.append((f"{_name(page)}: inline `{span}`", shlex.split(span)))
    out, seen = [], set()
    for where, argv in found:
        if _checked(argv) and tuple(argv) not in seen:
            seen.add(tuple(argv))
            out.append((where, argv))
    return out


# ----------------------------------------------------------------------------------------------- blocks
def test_every_fenced_block_says_what_it_is():
    assert _blocks(), "no fenced block found in README.md"
    for page in PAGES:
        unmarked = [line for line, lang, _ in _blocks(page) if lang not in {"python", "sh", *SHOWN}]
        assert not unmarked, (f"{_name(page)} blocks at lines {unmarked} need a language: python (run by this test), "
                              f"sh (command lines, parsed) or one of {sorted(SHOWN)} (shown only)")


def test_every_replacement_is_used():
    code = "\n".join(text for page in PAGES for _, lang, text in _blocks(page) if lang == "python")
    stale = [old for old in REPLACEMENTS if old not in code]
    assert not stale, f"REPLACEMENTS no longer match a python block of the pages: {stale}"


@pytest.mark.parametrize("code", _python_blocks())
def test_python_block_runs(code, product_fmu_dir, tmp_path):
    for old, new in REPLACEMENTS.items():
        code = code.replace(old, new)
    shutil.copytree(product_fmu_dir, tmp_path / "build" / "fmus")
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(filter(None, [str(ROOT), os.environ.get("PYTHONPATH")])),
               MPLBACKEND="Agg")
    proc = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, env=env, capture_output=True, text=True,
                          timeout=600)
    assert proc.returncode == 0, f"python block failed (exit {proc.returncode}):\n{code}\n--- stderr:\n{proc.stderr}"


# ----------------------------------------------------------------------------------------------- commands
def _cli_parser():
    from orchestrator import cli

    return cli._parser()


def _parse(argv: list[str]) -> tuple[int, str]:
    """Exit status of argparse on ``argv`` (0 if it parsed) and what it printed."""
    err, out = io.StringIO(), io.StringIO()
    try:
        with contextlib.redirect_stderr(err), contextlib.redirect_stdout(out):
            _cli_parser().parse_args(argv)
    except SystemExit as exc:
        return int(exc.code or 0), out.getvalue() + err.getvalue()
    return 0, ""


def test_readme_shows_command_lines():
    names = {Path(argv[0]).name for _, argv in _readme_commands()}
    assert names == {"unicycle-cosim", "python"}, names


@pytest.mark.parametrize("where, argv", [pytest.param(w, a, id=" ".join(a)) for w, a in _readme_commands()])
def test_command_line_parses(where, argv):
    program = argv[0]
    if Path(program).name == "unicycle-cosim":
        status, said = _parse(argv[1:])
        assert status == 0, f"{where}: `{shlex.join(argv)}` does not parse:\n{said}"
    else:
        script = ROOT / argv[1]
        assert script.is_file(), f"{where}: no script {argv[1]}"
        source = script.read_text(encoding="utf-8")
        for opt in (a.split("=", 1)[0] for a in argv[2:] if a.startswith("--")):
            assert f'"{opt}"' in source, f"{where}: {argv[1]} defines no option {opt}"


def _help(sub: str) -> str:
    status, text = _parse([sub, "--help"])
    assert status == 0, f"`unicycle-cosim {sub} --help` failed:\n{text}"
    return text


def _command_table() -> list[str]:
    lines = _prose().splitlines()
    start = next((i for i, line in enumerate(lines) if re.match(r"^\|\s*command\s*\|\s*what it does\s*\|", line)), None)
    assert start is not None, "README.md has no '| command | what it does |' table"
    rows = []
    for line in lines[start + 2:]:
        if not line.startswith("|"):
            break
        rows.append(line)
    return rows


def _options_exist(sub: str, text: str, where: str) -> None:
    """Every ``--option`` of ``text`` is an option of ``unicycle-cosim SUB``."""
    usage = _help(sub)
    for opt in sorted(set(re.findall(r"(?<![\w-])--[a-z][a-z-]*", text))):
        assert re.search(rf"(?<![\w-]){re.escape(opt)}(?![\w-])", usage), \
            f"{where}: `unicycle-cosim {sub}` has no option {opt}:\n{usage}"


def _synopses() -> list[tuple[str, str]]:
    return [(f"{_name(page)}: `{span}`", span) for page in PAGES for span in _INLINE.findall(_prose(page))
            if _synopsis(span)]


@pytest.mark.parametrize("where, span", _synopses())
def test_synopsis_names_a_sub_command_and_its_options(where, span):
    _options_exist(span.split()[1], span, where)


def test_command_table_names_existing_sub_commands_and_options():
    rows = _command_table()
    assert rows
    for row in rows:
        assert len(row) <= MAX_ROW, f"README command table: a row of {len(row)} characters (at most {MAX_ROW}): {row}"
        first = _INLINE.search(row.split("|")[1])
        assert first, f"command table row without a command: {row}"
        _options_exist(first.group(1).split()[0], row, "README command table")


def test_readme_test_command_is_what_ci_runs():
    sh = [text.strip() for _, lang, text in _blocks() if lang == "sh"]
    tests = [c for c in sh if "pytest" in c]
    assert len(tests) == 1, f"expected one test command among the README's sh blocks, found {tests}"
    ci = (ROOT / ".ci" / "run").read_text(encoding="utf-8").splitlines()
    assert tests[0] in ci, f"the README's test command is not a line of .ci/run: {tests[0]}"


def test_readme_is_a_guide_of_at_most_15_kb():
    size = len(README.read_bytes())
    assert size <= MAX_README, f"README.md is {size} bytes, more than {MAX_README}: move reference text to docs/"


# ----------------------------------------------------------------------------------------------- links
_LINK = re.compile(r"!?\[[^\]]*\]\(([^)\s]+)\)")
_HEADING = re.compile(r"^#{1,6}[ \t]+(.+?)[ \t]*#*[ \t]*$", re.M)


def anchors(text: str) -> set[str]:
    """The anchors GitHub gives the headings of a Markdown text: lower case, punctuation but ``-`` and ``_``
    dropped, spaces as ``-``, ``-1``, ``-2``, ... after a repeated one."""
    seen: dict[str, int] = {}
    out = set()
    for m in _HEADING.finditer(_FENCE.sub("", text)):
        slug = re.sub(r"[^\w\- ]", "", m.group(1).strip().lower()).replace(" ", "-")
        n = seen.get(slug, 0)
        seen[slug] = n + 1
        out.add(slug if n == 0 else f"{slug}-{n}")
    return out


@pytest.mark.parametrize("text, expected", [
    ("# A title\n## 3. The corrections, each with its reason\n", {"a-title", "3-the-corrections-each-with-its-reason"}),
    ("## Speed\n```sh\n# not a heading\n```\n## Speed\n### The toolbox's `check`\n",
     {"speed", "speed-1", "the-toolboxs-check"}),
])
def test_anchors_are_githubs(text, expected):
    assert anchors(text) == expected


def _links(page: Path) -> list[str]:
    return [t for t in _LINK.findall(_prose(page)) if not re.match(r"^[a-z]+:", t)]


@pytest.mark.parametrize("page", PAGES, ids=_name)
def test_relative_links_point_into_the_repository(page):
    """Every relative link and image of the page names a file of the repository (nothing outside it, such as the
    paper, which is cited by its title), and every anchor a heading of its target page."""
    links = _links(page)
    assert links, f"{_name(page)}: no relative link found"
    for link in links:
        path, _, anchor = link.partition("#")
        target = (page.parent / path).resolve() if path else page
        assert target.is_relative_to(ROOT), f"{_name(page)}: the link {link} leaves the repository"
        assert target.exists(), f"{_name(page)}: the link {link} names nothing ({target})"
        if anchor:
            assert target.suffix == ".md", f"{_name(page)}: the link {link}: an anchor into a file that is no page"
            assert anchor in anchors(target.read_text(encoding="utf-8")), \
                f"{_name(page)}: the link {link}: {target.relative_to(ROOT)} has no heading #{anchor}"


def test_every_page_is_linked_from_the_readme():
    linked = {(ROOT / link.partition("#")[0]).resolve() for link in _links(README) if link.partition("#")[0]}
    missing = [_name(p) for p in PAGES[1:] if p.resolve() not in linked]
    assert not missing, f"README.md links none of {missing}"

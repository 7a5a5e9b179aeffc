"""``unicycle-cosim check`` (``orchestrator.check``) on the product FMUs and on hostile inputs.

Every hostile input is built in a temporary folder: each gives exactly one line naming the file and the problem
in words, the temporary folder of the check is removed, and the FMUs given after it are still checked.
"""
from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
import tempfile
import zipfile
from pathlib import Path

import pytest

from orchestrator.check import EXIT_PROBLEMS, EXIT_REPORT_UNWRITTEN, compliance
from orchestrator.check.compliance import check_fmus

PLANT = "UnicyclePlant"
BINARY = f"binaries/linux64/{PLANT}.so"
#: the bad inputs of the ``hostile`` fixture
BAD = ("missing", "symlink-loop", "fifo", "folder", "extracted-broken", "empty", "text", "truncated", "damaged",
       "no-description", "broken-xml", "not-utf8", "not-fmi", "fmi1", "fmi3", "no-version", "no-binaries",
       "binary-missing", "binary-garbage", "segfault", "exits", "wrong-guid", "huge-description", "bomb",
       "traversal", "traversal-inside", "absolute", "backslash")
OTHER_GUID = b'guid="{00000000-0000-0000-0000-000000000000}"'
#: big enough for every cap, and zeros compress to about 200 kB
BOMB = 200 * 2**20

FMI1 = b"""<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="1.0" modelName="inc" modelIdentifier="inc"
    guid="{8c4e810f-3df3-4a00-8276-176fa3c9f008}" numberOfContinuousStates="0" numberOfEventIndicators="0">
  <ModelVariables>
    <ScalarVariable name="counter" valueReference="0" variability="discrete" causality="output">
      <Integer start="1"/>
    </ScalarVariable>
  </ModelVariables>
  <Implementation>
    <CoSimulation_StandAlone><Capabilities canHandleVariableCommunicationStepSize="true"/></CoSimulation_StandAlone>
  </Implementation>
</fmiModelDescription>
"""
FMI3 = b"""<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="3.0" modelName="inc" instantiationToken="{8c4e810f-3df3-4a00-8276-176fa3c9f008}">
  <CoSimulation modelIdentifier="inc"/>
  <ModelVariables>
    <Float64 name="time" valueReference="0" causality="independent" variability="continuous"/>
  </ModelVariables>
  <ModelStructure/>
</fmiModelDescription>
"""
#: fmiVersion 2.0 without the required modelName, guid and a variable: three XSD problems
FMI2_NO_NAMES = b'<?xml version="1.0" encoding="UTF-8"?>\n<fmiModelDescription fmiVersion="2.0"><ModelVariables/>' \
                b'<ModelStructure/></fmiModelDescription>\n'


# ----------------------------------------------------------------------------------------------- helpers
def rezip(src: Path, dst: Path, changes: dict, *, stored: bool = False) -> Path:
    """A copy of the archive ``src`` at ``dst`` with entries replaced or added (name -> bytes, or a callable
    writing the entry to a binary file) or removed (name -> None)."""
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dst, "w", zipfile.ZIP_DEFLATED) as zout:
        for name in zin.namelist():
            if name not in changes:
                zout.writestr(name, zin.read(name))
        for name, data in changes.items():
            kind = zipfile.ZIP_STORED if stored else zipfile.ZIP_DEFLATED
            if callable(data):
                with zout.open(zipfile.ZipInfo(name), "w", force_zip64=True) as f:
                    data(f)
            elif data is not None:
                zout.writestr(zipfile.ZipInfo(name), data, compress_type=kind)
    return dst


def zeros(f) -> None:
    """Write ``BOMB`` zero bytes to ``f`` in chunks."""
    chunk = bytes(2**20)
    for _ in range(BOMB // len(chunk)):
        f.write(chunk)


def lines_of(capsys, paths) -> tuple[int, list[str], str]:
    """Run ``check_fmus``; return the number of FMUs with problems, the problem lines (stdout before the matrix)
    and stderr."""
    failed = sum(bool(r.problems) for r in check_fmus(paths))
    out, err = capsys.readouterr()
    return failed, out.split("\n\n")[0].splitlines(), err


def assert_in_words(line: str) -> None:
    """A message for a user: one line, not an exception class name, no traceback, no schema dump."""
    assert "\n" not in line and "Traceback" not in line and "Schema component" not in line
    assert not re.search(r"\b\w+(Error|Exception)\b", line), line


# ----------------------------------------------------------------------------------------------- fixtures
@pytest.fixture(scope="module")
def good(fmus) -> list[Path]:
    """The three product FMUs (paper scenario, corrected variant)."""
    return list(fmus.values())


@pytest.fixture(scope="module")
def c_library(tmp_path_factory):
    """``make(name, body)``: a shared library whose constructor runs the C statements ``body``."""
    cc = shutil.which(os.environ.get("CC") or "cc")
    if cc is None:
        pytest.fail("no C compiler (set CC): the crashing-binary tests cannot run")
    folder = tmp_path_factory.mktemp("clib")

    def make(name: str, body: str) -> bytes:
        src, lib = folder / f"{name}.c", folder / f"{name}.so"
        src.write_text("#include <signal.h>\n#include <unistd.h>\n"
                       f"__attribute__((constructor)) static void on_load(void) {{ {body} }}\n")
        subprocess.run([cc, "-shared", "-fPIC", "-o", str(lib), str(src)], check=True)
        return lib.read_bytes()

    return make


@pytest.fixture(scope="module")
def hostile(fmus, c_library, tmp_path_factory) -> dict[str, tuple[Path, str]]:
    """Name -> (a bad input, words its one problem line must contain)."""
    d = tmp_path_factory.mktemp("hostile")
    plant = fmus[PLANT]
    with zipfile.ZipFile(plant) as zf:
        xml = zf.read("modelDescription.xml")
    text = d / "x.fmu"
    text.write_text("this is not an FMU\n")
    (d / "empty.fmu").write_bytes(b"")
    (d / "truncated.fmu").write_bytes(plant.read_bytes()[: plant.stat().st_size // 2])
    (d / "folder").mkdir()
    extracted = d / "extracted-broken"
    with zipfile.ZipFile(plant) as zf:
        zf.extractall(extracted)
    (extracted / "modelDescription.xml").write_bytes(xml[:200])
    os.mkfifo(d / "fifo.fmu")
    (d / "loop.fmu").symlink_to(d / "loop.fmu")
    changed = {
        "no-description": {"modelDescription.xml": None},
        "broken-xml": {"modelDescription.xml": xml[:200]},
        "not-utf8": {"modelDescription.xml": xml.replace(b"unicycle", "unicycle \xe9".encode("latin-1"), 1)},
        "not-fmi": {"modelDescription.xml": b"<html><body>hello</body></html>"},
        "fmi1": {"modelDescription.xml": FMI1},
        "fmi3": {"modelDescription.xml": FMI3},
        "no-version": {"modelDescription.xml": FMI3.replace(b'fmiVersion="3.0" ', b"")},
        "no-binaries": {n: None for n in (BINARY, f"binaries/linux64/{PLANT}_pythonfmu.so")},
        "binary-missing": {BINARY: None},
        "binary-garbage": {BINARY: bytes(range(256)) * 16},
        "segfault": {BINARY: c_library("segv", "raise(SIGSEGV);")},
        "exits": {BINARY: c_library("exits", "_exit(7);")},
        "wrong-guid": {"modelDescription.xml": re.sub(rb'guid="[^"]*"', OTHER_GUID, xml)},
        "huge-description": {"modelDescription.xml": zeros},
        "bomb": {"resources/bomb.bin": zeros},
        "traversal": {"../evil": b"evil"},
        "traversal-inside": {"resources/../../evil": b"evil"},
        "absolute": {"/tmp/evil": b"evil"},
        "backslash": {"resources\\evil": b"evil"},
    }
    made = {name: rezip(plant, d / f"{name}.fmu", c) for name, c in changed.items()}
    # a stored description with one byte flipped: the archive's checksum no longer matches
    damaged = rezip(plant, d / "damaged.fmu", {"modelDescription.xml": xml}, stored=True)
    blob = bytearray(damaged.read_bytes())
    at = blob.index(b"<fmiModelDescription")
    blob[at + 1] ^= 0x20
    damaged.write_bytes(blob)
    return {
        "missing": (d / "missing.fmu", "no such file or folder"),
        "symlink-loop": (d / "loop.fmu", "cannot be read: Too many levels of symbolic links"),
        "fifo": (d / "fifo.fmu", "not a regular file or folder"),
        "folder": (d / "folder", "a folder without modelDescription.xml: neither an FMU nor an extracted FMU"),
        "extracted-broken": (extracted, "modelDescription.xml is not well-formed XML:"),
        "empty": (d / "empty.fmu", "an empty file, not an FMU"),
        "text": (text, "not a readable zip archive, so not an FMU (File is not a zip file)"),
        "truncated": (d / "truncated.fmu", "not a readable zip archive, so not an FMU"),
        "damaged": (damaged, "the archive cannot be unpacked: Bad CRC-32 for file 'modelDescription.xml'"),
        "no-description": (made["no-description"], "no modelDescription.xml at the top of the archive"),
        "broken-xml": (made["broken-xml"], "modelDescription.xml is not well-formed XML: "),
        "not-utf8": (made["not-utf8"], "modelDescription.xml is not UTF-8 text (byte 0xe9 at offset"),
        "not-fmi": (made["not-fmi"], "modelDescription.xml is XML but not an FMI model description (its root "
                                     "element is <html>, not <fmiModelDescription>)"),
        "fmi1": (made["fmi1"], "an FMI 1.0 FMU: this check covers FMI 2.0 only"),
        "fmi3": (made["fmi3"], "an FMI 3.0 FMU: this check covers FMI 2.0 only"),
        "no-version": (made["no-version"], "modelDescription.xml has no fmiVersion attribute"),
        "no-binaries": (made["no-binaries"], "10-step run in fmpy failed: The current platform (linux64) is not "
                                             "supported by the FMU."),
        "binary-missing": (made["binary-missing"], f"10-step run in fmpy failed: Cannot find shared library {BINARY}"),
        "binary-garbage": (made["binary-garbage"], f"{BINARY}: invalid ELF header"),
        "segfault": (made["segfault"], "crashed while loading or running the FMU for 10 steps in fmpy "
                                       "(Segmentation fault)"),
        "exits": (made["exits"], "the 10-step run in fmpy ended with exit status 7"),
        "wrong-guid": (made["wrong-guid"], "10-step run in fmpy failed: Failed to instantiate model (the FMU "
                                           "logged: GUID does not match modelDescription.xml"),
        "huge-description": (made["huge-description"], "modelDescription.xml is 200.0 MiB, more than the 8 MiB "
                                                       "this check reads"),
        "bomb": (made["bomb"], "MiB, more than the 100 MiB this check unpacks; not checked further"),
        "traversal": (made["traversal"], "unsafe file name '../evil' in the archive"),
        "traversal-inside": (made["traversal-inside"], "unsafe file name 'resources/../../evil' in the archive"),
        "absolute": (made["absolute"], "unsafe file name '/tmp/evil' in the archive"),
        "backslash": (made["backslash"], "unsafe file name 'resources\\evil' in the archive"),
    }


@pytest.fixture
def scratch(tmp_path, monkeypatch) -> Path:
    """Where the check's temporary folders go during the test (empty again after each check)."""
    folder = tmp_path / "scratch"
    folder.mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(folder))
    return folder


# ----------------------------------------------------------------------------------------------- good FMUs
def test_product_fmus_pass(capsys, good, scratch):
    failed, lines, err = lines_of(capsys, good)
    assert failed == 0 and err == ""
    assert lines == [f"{p}: OK" for p in good]
    assert list(scratch.iterdir()) == []


def test_extracted_fmu_folder_is_checked_like_the_archive(capsys, fmus, tmp_path, scratch, monkeypatch):
    folder = tmp_path / PLANT
    with zipfile.ZipFile(fmus[PLANT]) as zf:
        zf.extractall(folder)
    monkeypatch.chdir(tmp_path)
    assert lines_of(capsys, [PLANT]) == (0, [f"{PLANT}: OK"], "")
    (folder / BINARY).unlink()
    failed, lines, _ = lines_of(capsys, [folder])
    assert failed == 1 and lines == [f"{folder}: 10-step run in fmpy failed: Cannot find shared library {BINARY}."]


def test_a_description_of_a_few_mib_is_read(capsys, fmus, tmp_path, scratch):
    with zipfile.ZipFile(fmus[PLANT]) as zf:
        xml = zf.read("modelDescription.xml")
    head, _, rest = xml.partition(b"?>")
    padded = head + b"?>\n<!-- " + b"x" * (3 * 2**20) + b" -->" + rest
    big = rezip(fmus[PLANT], tmp_path / "big.fmu", {"modelDescription.xml": padded})
    assert lines_of(capsys, [big]) == (0, [f"{big}: OK"], "")


def test_entries_the_check_does_not_need_are_never_read(capsys, fmus, tmp_path, scratch, monkeypatch):
    docs = rezip(fmus[PLANT], tmp_path / "docs.fmu", {"documentation/bomb.bin": zeros})
    opened = []
    real_open = zipfile.ZipFile.open
    monkeypatch.setattr(zipfile.ZipFile, "open", lambda self, name, *a, **k: (opened.append(str(name)),
                                                                             real_open(self, name, *a, **k))[1])
    assert lines_of(capsys, [docs]) == (0, [f"{docs}: OK"], "")
    assert opened and not [n for n in opened if "bomb" in n]


# ----------------------------------------------------------------------------------------------- bad inputs
@pytest.mark.parametrize("name", BAD)
def test_each_bad_input_is_one_line_in_words(capsys, hostile, scratch, name):
    path, words = hostile[name]
    failed, lines, err = lines_of(capsys, [path])
    assert failed == 1 and len(lines) == 1, lines
    assert lines[0].startswith(f"{path}: ") and words in lines[0], lines[0]
    assert_in_words(lines[0])
    assert err == "1 of 1 FMU(s) with problems\n"
    assert list(scratch.iterdir()) == []


def test_nothing_is_unpacked_outside_the_temporary_folder(capsys, hostile, scratch):
    for name in ("traversal", "traversal-inside"):  # "evil" would land in the scratch folder or beside it
        assert lines_of(capsys, [hostile[name][0]])[0] == 1
    assert not list(scratch.parent.rglob("evil"))


def test_schema_problems_are_one_line_each(capsys, tmp_path, fmus):
    bad = rezip(fmus[PLANT], tmp_path / "xsd.fmu", {"modelDescription.xml": FMI2_NO_NAMES})
    failed, lines, _ = lines_of(capsys, [bad])
    assert failed == 1
    assert lines == [f"{bad}: FMI 2.0 XSD: line 2, /fmiModelDescription: missing required attribute 'modelName'",
                     f"{bad}: FMI 2.0 XSD: line 2, /fmiModelDescription: missing required attribute 'guid'",
                     f"{bad}: FMI 2.0 XSD: line 2, /fmiModelDescription/ModelVariables: The content of element "
                     "'ModelVariables' is not complete. Tag 'ScalarVariable' expected."]


def test_a_hanging_binary_is_stopped_and_the_next_fmu_checked(capsys, fmus, c_library, hostile, tmp_path, scratch,
                                                            monkeypatch):
    hangs = rezip(fmus[PLANT], tmp_path / "hangs.fmu", {BINARY: c_library("hangs", "for (;;) pause();")})
    monkeypatch.setattr(compliance, "RUN_TIMEOUT", 2.0)
    broken = hostile["broken-xml"][0]
    failed, lines, _ = lines_of(capsys, [hangs, broken])
    assert failed == 2 and len(lines) == 2
    assert lines[0] == f"{hangs}: the 10-step run in fmpy did not end within 2 s and was stopped"
    assert lines[1].startswith(f"{broken}: modelDescription.xml is not well-formed XML")
    assert list(scratch.iterdir()) == []


def test_every_fmu_of_one_call_is_checked(capsys, good, hostile, scratch):
    assert tuple(hostile) == BAD
    bad = [path for path, _ in hostile.values()]
    paths = [good[0], *bad, good[1], good[2]]
    failed, lines, err = lines_of(capsys, paths)
    assert failed == len(bad)
    assert lines[0] == f"{good[0]}: OK" and lines[-2:] == [f"{good[1]}: OK", f"{good[2]}: OK"]
    assert len(lines) == len(paths)
    for line, (path, words) in zip(lines[1:-2], hostile.values()):
        assert line.startswith(f"{path}: ") and words in line, line
    assert err == f"{len(bad)} of {len(paths)} FMU(s) with problems\n"
    assert list(scratch.iterdir()) == []


def test_a_model_identifier_that_is_a_path_is_not_run(capsys, fmus, tmp_path, scratch):
    with zipfile.ZipFile(fmus[PLANT]) as zf:
        xml = zf.read("modelDescription.xml")
    bad = rezip(fmus[PLANT], tmp_path / "ident.fmu", {"modelDescription.xml": xml.replace(
        f'modelIdentifier="{PLANT}"'.encode(), b'modelIdentifier="../../../evil"')})
    assert lines_of(capsys, [bad])[:2] == (1, [f"{bad}: CoSimulation modelIdentifier '../../../evil' is not a C "
                                               "name, as FMI 2.0 requires (it names the binary); not run"])


def test_file_names_are_printed_on_one_line(capsys, tmp_path):
    odd = [tmp_path / "two\nlines.fmu", Path(os.fsdecode(bytes(tmp_path) + b"/not-utf8-\xff.fmu"))]
    failed, lines, _ = lines_of(capsys, odd)
    assert failed == 2
    assert lines == [f"{tmp_path}/two\\nlines.fmu: no such file or folder",
                     f"{tmp_path}/not-utf8-\\udcff.fmu: no such file or folder"]


def test_a_defect_of_the_check_is_one_line_and_the_next_fmu_is_checked(capsys, good, tmp_path, monkeypatch):
    def defect(*args, **kwargs):
        raise ValueError("boom")

    monkeypatch.setattr(compliance, "read_model_description", defect)
    failed, lines, _ = lines_of(capsys, [good[0], tmp_path / "missing.fmu"])
    assert failed == 2
    assert lines == [f"{good[0]}: the check itself failed (ValueError: boom); please report this",
                     f"{tmp_path / 'missing.fmu'}: no such file or folder"]


# ----------------------------------------------------------------------------------------------- the matrix
@pytest.fixture(scope="module")
def plain(tmp_path_factory) -> dict[str, Path]:
    """FMUs this project did not build: ``tests/fmus/plain_gain.py`` and the deliberately broken
    ``tests/fmus/plain_broken.py``, built with pythonfmu's own builder."""
    out = tmp_path_factory.mktemp("plain")
    for script in ("plain_gain.py", "plain_broken.py"):
        proc = subprocess.run([sys.executable, "-m", "pythonfmu", "build", "-f",
                               str(Path(__file__).parent / "fmus" / script), "-d", str(out)],
                              capture_output=True, text=True)
        assert proc.returncode == 0, proc.stderr
    return {"gain": out / "PlainGain.fmu", "broken": out / "PlainBroken.fmu"}


def cells(stdout: str) -> dict[tuple[str, str], str]:
    """The matrix printed after the problem lines: {(FMU file name, check): status}."""
    table = stdout.split("\n\n", 1)[1].strip().splitlines()
    header = re.split(r"\s{2,}", table[0].strip())
    return {(row[0], check): status for row in (re.split(r"\s{2,}", line.strip()) for line in table[1:])
            for check, status in zip(header[1:], row[1:])}


def test_a_plain_pythonfmu_fmu_and_a_broken_one_as_a_matrix_and_junit(capsys, plain, tmp_path, scratch):
    from xml.etree import ElementTree

    from orchestrator.cli import main

    report = tmp_path / "report.xml"
    code = main(["check", str(plain["gain"]), str(plain["broken"]), "--hosts", "--junit", str(report)])
    out, err = capsys.readouterr()
    assert code == EXIT_PROBLEMS and err == "2 of 2 FMU(s) with problems\n"
    matrix = cells(out)
    checks = compliance.CHECKS + compliance.HOST_CHECKS
    assert len(matrix) == 2 * len(checks)
    # the plain FMU: what pythonfmu 0.7.0 gives without the project's shim
    gain = {c: matrix["PlainGain.fmu", c] for c in checks}
    assert [c for c, s in gain.items() if s == "FAIL"] == ["fmpy validation", "bad-input refusal", "C host"]
    assert [c for c, s in gain.items() if s == "skip"] == ["state round trip"]
    # the broken FMU: each problem is one failing check, the rest skipped with the reason
    broken = {c: matrix["PlainBroken.fmu", c] for c in checks}
    assert [c for c, s in broken.items() if s == "FAIL"] == ["fmpy validation", "short run"]
    assert [c for c, s in broken.items() if s == "pass"] == ["FMU file", "FMI 2.0 XSD"]
    problems = out.split("\n\n")[0].splitlines()
    assert problems == [
        f"{plain['gain']}: fmpy validation: ModelStructure/InitialUnknowns does not contain the expected set of "
        "variables. Expected {y, z} but was {}.",
        f"{plain['gain']}: bad-input refusal failed: NaN set on input u was accepted: fmi2SetReal and the next "
        "fmi2DoStep returned fmi2OK",
        f"{plain['gain']}: C host: ended with exit status 2: dlopen failed: binaries/linux64/PlainGain.so: undefined "
        "symbol: _Py_NoneStruct",
        f"{plain['broken']}: fmpy validation: ModelStructure/InitialUnknowns does not contain the expected set of "
        "variables. Expected {y} but was {}.",
        f"{plain['broken']}: 10-step run in fmpy failed: the run ended at t = 0.003 s, before 0.01 s: an fmi2DoStep "
        "did not complete its step"]
    # the JUnit XML parsed back: one testcase per FMU and check, its counts those of the matrix
    root = ElementTree.parse(report).getroot()
    cases = root.findall("testsuite/testcase")
    assert len(cases) == int(root.get("tests")) == len(matrix)
    failures = [c for c in cases if c.find("failure") is not None]
    skipped = [c for c in cases if c.find("skipped") is not None]
    assert len(failures) == int(root.get("failures")) == list(matrix.values()).count("FAIL") == len(problems) == 5
    assert len(skipped) == int(root.get("skipped")) == list(matrix.values()).count("skip")
    for case in cases:
        status = matrix[Path(case.get("classname")).name, case.get("name")]
        assert status == ("FAIL" if case in failures else "skip" if case in skipped else "pass")
    for case in failures:
        message = case.find("failure").get("message")
        assert "\n" not in message and "Traceback" not in case.find("failure").text
        assert any(line.endswith(message) for line in problems)
    for case in skipped:
        assert case.find("skipped").get("message").startswith("not run: ")
    assert list(scratch.iterdir()) == []


def test_junit_never_replaces_a_file_it_did_not_write(capsys, good, tmp_path):
    from orchestrator.cli import main

    mine = tmp_path / "mine.xml"
    mine.write_text("<notes>keep</notes>\n")
    assert main(["check", str(good[0]), "--junit", str(mine)]) == 2
    out, err = capsys.readouterr()
    assert out == "" and "exists and is not a JUnit report written by unicycle-cosim check" in err
    assert mine.read_text() == "<notes>keep</notes>\n"
    ours = tmp_path / "ours.xml"
    for _ in range(2):  # its own report is replaced
        assert main(["check", str(good[0]), "--junit", str(ours)]) == 0
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".")] == []


# ----------------------------------------------------------------------------------------------- exit status
def test_two_fmus_with_problems_and_a_refused_junit_file_exit_differently(capsys, tmp_path, scratch):
    """Issue 18: exit 2 meant both "two FMUs with problems" and "a refused --junit file".  Now FMUs with problems,
    however many, are 1 (their number on stderr) and a refused JUnit file is 2, every command's user error; the
    other statuses of ``orchestrator.check`` are apart from both."""
    from orchestrator.cli import EXIT_OK, EXIT_USAGE, STOP_SIGNALS, main

    missing = [tmp_path / "a.fmu", tmp_path / "b.fmu"]
    for count in (1, 2):
        assert main(["check", *map(str, missing[:count])]) == EXIT_PROBLEMS == 1
        assert capsys.readouterr().err == f"{count} of {count} FMU(s) with problems\n"
    mine = tmp_path / "mine.xml"
    mine.write_text("<notes>keep</notes>\n")
    assert main(["check", *map(str, missing), "--junit", str(mine)]) == EXIT_USAGE == 2
    out, err = capsys.readouterr()
    assert out == "" and err.startswith("unicycle-cosim: error: --junit ")
    statuses = [EXIT_OK, EXIT_PROBLEMS, EXIT_USAGE, EXIT_REPORT_UNWRITTEN, *(128 + s for s in STOP_SIGNALS)]
    assert len(set(statuses)) == len(statuses)

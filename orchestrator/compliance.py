"""``unicycle-cosim check``: FMI 2.0 compliance checks on any FMU, one line per problem.

An FMU is an ``.fmu`` archive or, as fmpy accepts, a folder holding an extracted FMU.  Its check goes through
stages; a problem in one of the first three ends the check of that FMU:

1. the file: it exists and is a folder with ``modelDescription.xml`` or a zip archive whose entry names are safe
   (relative, ``/``, no ``..``, no ``:``).  At most ``MAX_DESCRIPTION`` bytes of ``modelDescription.xml`` and
   ``MAX_UNPACKED`` bytes of resources and binaries for this platform are read, by the sizes the archive declares
   (zipfile never reads more than declared), into a temporary folder that is always removed; nothing else is read;
2. the description: UTF-8, well-formed XML, an ``fmiModelDescription`` of FMI 2.0 (FMI 1.0 and 3.0 FMUs are named
   as such), then the FMI 2.0 XSD (xmlschema), then fmpy's validation (names, model structure, start values);
3. co-simulation, with a ``modelIdentifier`` that is a C name (it names the binary);
4. ``canGetAndSetFMUstate`` and ``canSerializeFMUstate``, a description on every variable;
5. a 10-step run in fmpy in a child process working in the temporary folder, so that a binary that crashes or
   hangs (``RUN_TIMEOUT``) takes only that process down.
"""

from __future__ import annotations

import functools
import re
import signal
import stat
import subprocess
import sys
import tempfile
import zipfile
import zlib
from pathlib import Path

import fmpy
from fmpy import read_model_description
from fmpy.validation import validate_fmu
from lxml import etree

#: The largest ``modelDescription.xml`` read [bytes].
MAX_DESCRIPTION = 8 * 2**20
#: The most that is unpacked from an archive for the run: its resources and binaries for this platform [bytes].
MAX_UNPACKED = 100 * 2**20
#: The longest the 10-step run may take [s].
RUN_TIMEOUT = 300.0

#: The child's program, ``python -c _RUN <FMU folder> <error file>``: a 10-step fmpy run; writes why it failed, with
#: the FMU's first logged error, to the error file (an absolute path: fmpy leaves the working folder in the FMU's
#: binaries when loading them fails).
_RUN = """\
import sys
from fmpy import simulate_fmu

logged = []

def log(env, instance, status, category, message):
    if status >= 3:  # fmi2Error, fmi2Fatal
        logged.append(message.decode(errors="replace"))

try:
    simulate_fmu(sys.argv[1], validate=False, remote_platform=None, logger=log,
                 stop_time=0.01, step_size=1e-3, output_interval=1e-3)
except Exception as exc:
    said = f" (the FMU logged: {logged[0]})" if logged else ""
    with open(sys.argv[2], "w") as f:
        f.write(f"{exc}{said}")
"""
#: What zipfile raises on a damaged archive or an entry it cannot decompress (or on a failed write).
_ZIP_ERRORS = (OSError, EOFError, RuntimeError, NotImplementedError, zipfile.BadZipFile, zlib.error)


class _Stop(Exception):
    """A problem that ends the check of one FMU; its message is the line reported."""


def check_fmus(paths) -> int:
    """Check each FMU; print ``<path>: OK`` or one line ``<path>: <problem>`` per problem.

    Parameters
    ----------
    paths : iterable of str or Path
        FMU archives or folders holding extracted FMUs.

    Returns
    -------
    int
        The number of FMUs with problems (also printed on stderr when not 0).
    """
    paths = list(paths)
    failed = 0
    for p in paths:
        problems = check_fmu(p)
        failed += bool(problems)
        for line in problems or ["OK"]:
            print(f"{_printable(str(p))}: {line}")
    if failed:
        print(f"{failed} of {len(paths)} FMU(s) with problems", file=sys.stderr)
    return failed


def check_fmu(path: str | Path) -> list[str]:
    """Problems found in one FMU (stages in the module docstring), each one line in words.

    Parameters
    ----------
    path : str or Path
        An FMU archive or a folder holding an extracted FMU.

    Returns
    -------
    list of str
        The problems, without the path; empty if the FMU passed every check.
    """
    try:
        with tempfile.TemporaryDirectory(prefix="unicycle-cosim-check-") as scratch:
            return [_one_line(p) for p in _check(Path(path), Path(scratch))]
    except _Stop as stop:
        return [_one_line(str(stop))]
    except Exception as exc:  # a defect of this checker: still one line, and the next FMU is still checked
        return [_one_line(f"the check itself failed ({type(exc).__name__}: {exc}); please report this")]


def _check(path: Path, scratch: Path) -> list[str]:
    fmu_dir, xml = _unpack(path, scratch / "unpacked")
    root = _fmi2_root(xml)
    problems = _xsd_problems(root) or [f"fmpy validation: {p}" for p in validate_fmu(str(fmu_dir))]
    if problems:
        return problems
    md = read_model_description(str(fmu_dir), validate=False)
    if md.coSimulation is None:
        return ["no CoSimulation element: not a co-simulation FMU"]
    if not re.fullmatch(r"[A-Za-z_]\w*", md.coSimulation.modelIdentifier, re.ASCII):
        return [f"CoSimulation modelIdentifier '{md.coSimulation.modelIdentifier}' is not a C name, as FMI 2.0 "
                "requires (it names the binary); not run"]
    for flag in ("canGetAndSetFMUstate", "canSerializeFMUstate"):
        if not getattr(md.coSimulation, flag):
            problems.append(f"CoSimulation/{flag} is false")
    problems += [f"variable {v.name} has no description" for v in md.modelVariables if not v.description]
    return problems + _run(fmu_dir, scratch)


def _unpack(path: Path, target: Path) -> tuple[Path, bytes]:
    """The FMU's folder and its ``modelDescription.xml``: ``path`` itself if it is a folder, else ``target`` with
    what the check needs unpacked from the archive ``path``."""
    try:
        mode = path.stat().st_mode
    except FileNotFoundError:
        raise _Stop("no such file or folder") from None
    except OSError as exc:
        raise _Stop(f"cannot be read: {exc.strerror}") from None
    if stat.S_ISDIR(mode):
        description = path / "modelDescription.xml"
        if not description.is_file():
            raise _Stop("a folder without modelDescription.xml: neither an FMU nor an extracted FMU")
        _limit_description(description.stat().st_size)
        return path, description.read_bytes()
    if not stat.S_ISREG(mode):
        raise _Stop("not a regular file or folder")
    if path.stat().st_size == 0:
        raise _Stop("an empty file, not an FMU (an FMU is a zip archive)")
    try:
        archive = zipfile.ZipFile(path)
    except OSError as exc:
        raise _Stop(f"cannot be read: {exc.strerror}") from None
    except _ZIP_ERRORS as exc:
        raise _Stop(f"not a readable zip archive, so not an FMU ({exc})") from None
    with archive:
        return target, _unpack_archive(archive, target)


def _unpack_archive(archive: zipfile.ZipFile, target: Path) -> bytes:
    """Unpack the description, resources and binaries for this platform into ``target``; return the description."""
    entries = archive.infolist()
    unsafe = [e.orig_filename for e in entries if not _safe_name(e.orig_filename)]
    if unsafe:
        more = f" (and {len(unsafe) - 1} more)" if len(unsafe) > 1 else ""
        raise _Stop(f"unsafe file name '{unsafe[0]}'{more} in the archive: an FMU's paths are relative, with '/', "
                    "no '..' and no ':'; nothing was unpacked")
    try:
        description = archive.getinfo("modelDescription.xml")
    except KeyError:
        raise _Stop("no modelDescription.xml at the top of the archive, so not an FMU") from None
    _limit_description(description.file_size)
    needed = [e for e in entries if e.filename.startswith(("resources/", f"binaries/{fmpy.platform}/"))]
    size = sum(e.file_size for e in needed)
    if size > MAX_UNPACKED:
        raise _Stop(f"its resources and {fmpy.platform} binaries unpack to {size / 2**20:.1f} MiB, more than the "
                    f"{MAX_UNPACKED / 2**20:.0f} MiB this check unpacks; not checked further")
    target.mkdir()
    try:
        xml = archive.read(description)
        for e in needed:
            archive.extract(e, target)
    except _ZIP_ERRORS as exc:
        raise _Stop(f"the archive cannot be unpacked: {exc}") from None
    (target / "modelDescription.xml").write_bytes(xml)
    return xml


def _safe_name(name: str) -> bool:
    """Whether an archive entry name stays inside the folder it is unpacked into (fmpy's rules, and no ``..``)."""
    return not (name.startswith("/") or any(c in name for c in "\\:\0") or ".." in name.split("/"))


def _limit_description(size: int) -> None:
    if size > MAX_DESCRIPTION:
        raise _Stop(f"modelDescription.xml is {size / 2**20:.1f} MiB, more than the "
                    f"{MAX_DESCRIPTION / 2**20:.0f} MiB this check reads")


def _fmi2_root(xml: bytes):
    """The root element of ``xml`` if it is a UTF-8, well-formed FMI 2.0 model description."""
    try:
        xml.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise _Stop(f"modelDescription.xml is not UTF-8 text (byte 0x{xml[exc.start]:02x} at offset {exc.start}); "
                    "FMI requires UTF-8") from None
    try:
        root = etree.fromstring(xml, etree.XMLParser(resolve_entities=False, no_network=True))
    except etree.XMLSyntaxError as exc:
        raise _Stop(f"modelDescription.xml is not well-formed XML: {exc.msg}") from None
    if root.tag != "fmiModelDescription":
        raise _Stop(f"modelDescription.xml is XML but not an FMI model description (its root element is "
                    f"<{root.tag}>, not <fmiModelDescription>)")
    version = root.get("fmiVersion")
    if version is None:
        raise _Stop("modelDescription.xml has no fmiVersion attribute")
    if version == "1.0" or version.startswith("3."):
        raise _Stop(f"an FMI {version} FMU: this check covers FMI 2.0 only")
    if version != "2.0":
        raise _Stop(f"modelDescription.xml has fmiVersion {version!r}, not an FMI version (this check covers 2.0)")
    return root


def _xsd_problems(root) -> list[str]:
    try:
        schema = _fmi2_schema()
    except ImportError:
        return ["FMI 2.0 XSD check not done: the Python package xmlschema is not installed"]
    return [f"FMI 2.0 XSD: line {e.sourceline}, {e.path}: {e.reason}" for e in schema.iter_errors(root)]


@functools.cache
def _fmi2_schema():
    import xmlschema

    from fmu_src.fmi.model_description import xsd_path

    return xmlschema.XMLSchema(str(xsd_path()))


def _run(fmu_dir: Path, scratch: Path) -> list[str]:
    """The problem, if any, of a 10-step fmpy run of ``fmu_dir`` in a child process working in ``scratch``; paths
    inside the FMU are given relative to it."""
    fmu_dir, error = fmu_dir.resolve(), scratch.resolve() / "run-error.txt"
    try:
        proc = subprocess.run([sys.executable, "-c", _RUN, str(fmu_dir), str(error)], cwd=scratch,
                              capture_output=True, timeout=RUN_TIMEOUT)
    except subprocess.TimeoutExpired:
        return [f"the 10-step run in fmpy did not end within {RUN_TIMEOUT:g} s and was stopped"]
    if proc.returncode < 0:
        return [f"crashed while loading or running the FMU for 10 steps in fmpy "
                f"({signal.strsignal(-proc.returncode) or f'signal {-proc.returncode}'})"]
    if error.is_file():
        return ["10-step run in fmpy failed: " + error.read_text(errors="replace").replace(f"{fmu_dir}/", "")]
    if proc.returncode:
        said = proc.stderr.decode(errors="replace").strip().splitlines()[-1:]
        return [f"the 10-step run in fmpy ended with exit status {proc.returncode}{': ' if said else ''}"
                f"{''.join(said)}"]
    return []


def _printable(text: str) -> str:
    """``text`` with unprintable characters (line breaks, undecodable bytes of file names) escaped."""
    return "".join(c if c.isprintable() else c.encode("unicode_escape", "backslashreplace").decode() for c in text)


def _one_line(text: str) -> str:
    return _printable(" ".join(text.split()))

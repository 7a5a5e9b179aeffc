"""The checks of ``unicycle-cosim check`` (``orchestrator.check``): FMI 2.0 compliance of any FMU, as a matrix of
checks by FMU.

An FMU is an ``.fmu`` archive or, as fmpy accepts, a folder holding an extracted FMU.  Each FMU gets every check
of ``CHECKS`` (and of ``HOST_CHECKS`` with ``hosts``), each ending ``pass``, ``FAIL`` with one line per problem,
or ``skip`` with the reason (a check that does not apply, or that an earlier failure makes impossible: never
silent).  ``check_matrix`` returns them; ``check_fmu`` the problems alone, one line each.

``FMU file``
    it exists and is a folder with ``modelDescription.xml`` or a zip archive whose entry names are safe (relative,
    ``/``, no ``..``, no ``:``); its description is UTF-8, well-formed XML, an ``fmiModelDescription`` of FMI 2.0
    (FMI 1.0 and 3.0 FMUs are named as such), with a ``CoSimulation`` element whose ``modelIdentifier`` is a C
    name (it names the binary).  At most ``MAX_DESCRIPTION`` bytes of ``modelDescription.xml`` and ``MAX_UNPACKED``
    bytes of resources and binaries for this platform are read, by the sizes the archive declares (zipfile never
    reads more than declared), into a temporary folder that is always removed; nothing else is read.  A failure
    here skips every other check;
``FMI 2.0 XSD``
    the description against the FMI 2.0 XSD (xmlschema), one line per problem;
``fmpy validation``
    fmpy's ``validate_fmu`` (names, model structure, start values); not run when the XSD fails;
``short run``, ``state round trip``, ``reset``, ``bad-input refusal``
    run with fmpy in one child process (``orchestrator.check.runs``, which describes them) working in the
    temporary folder, so that a binary that crashes, exits or hangs (``RUN_TIMEOUT`` for them all) takes only that
    process down: the check it interrupted fails with the reason, the later ones are skipped;
``C host`` (``hosts``)
    ``check_host.c`` (shipped with this package, with the host helper ``fmi_host.c``), compiled with the
    system's C compiler, loads the FMU with
    dlopen in a process started with an empty environment (``env -i PATH=/usr/bin:/bin`` and the CPU-feature
    settings of this machine, ``hosts.empty_environment``), runs the short run's
    10 steps and must give the short run's outputs (relative 1e-12);
``libcosimpy`` (``hosts``)
    libcosim (OSP) runs the same 10 steps in a child process and must give the same outputs (relative 1e-9:
    libcosim's time is integer nanoseconds).
"""

from __future__ import annotations

import functools
import json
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

from .hosts import c_host, libcosim
from .outcome import FAIL, PASS, SKIP, Outcome, Report, one_line, printable
from .report import table

#: The largest ``modelDescription.xml`` read [bytes].
MAX_DESCRIPTION = 8 * 2**20
#: The most that is unpacked from an archive for the run: its resources and binaries for this platform [bytes].
MAX_UNPACKED = 100 * 2**20
#: The longest the run checks (and each host check) may take [s].
RUN_TIMEOUT = 300.0
#: The checks every FMU gets, in order (module docstring).
CHECKS = ("FMU file", "FMI 2.0 XSD", "fmpy validation", "short run", "state round trip", "reset",
          "bad-input refusal")
#: The checks ``--hosts`` adds.
HOST_CHECKS = ("C host", "libcosimpy")
RUN_CHECKS = CHECKS[3:]
#: What zipfile raises on a damaged archive or an entry it cannot decompress (or on a failed write).
_ZIP_ERRORS = (OSError, EOFError, RuntimeError, NotImplementedError, zipfile.BadZipFile, zlib.error)


class _Stop(Exception):
    """A problem of the FMU file that ends its check; its message is the line reported."""


def check_fmus(paths, hosts: bool = False) -> list[Report]:
    """Check each FMU; print ``<path>: OK`` or one line ``<path>: <problem>`` per problem, then the matrix of
    checks by FMU (``report.table``).

    Parameters
    ----------
    paths : iterable of str or Path
        FMU archives or folders holding extracted FMUs.
    hosts : bool
        Also run the host checks (``HOST_CHECKS``).

    Returns
    -------
    list of Report
        One per FMU; the number with problems is also printed on stderr when not 0.
    """
    reports = []
    for p in paths:
        report = check_matrix(p, hosts)
        reports.append(report)
        for line in report.problems or ["OK"]:
            print(f"{printable(str(p))}: {line}")
    print()
    print(table(reports))
    failed = sum(bool(r.problems) for r in reports)
    if failed:
        print(f"{failed} of {len(reports)} FMU(s) with problems", file=sys.stderr)
    return reports


def check_fmu(path: str | Path) -> list[str]:
    """The problems found in one FMU (``CHECKS``), each one line in words, without the path; empty if it passed."""
    return check_matrix(path).problems


def check_matrix(path: str | Path, hosts: bool = False) -> Report:
    """Every check of one FMU (module docstring); a defect of this checker is reported as a failure of the
    check it happened in, in one line, never raised."""
    names = CHECKS + (HOST_CHECKS if hosts else ())
    outcomes: dict = {}
    try:
        with tempfile.TemporaryDirectory(prefix="unicycle-cosim-check-") as scratch:
            _check(Path(path), Path(scratch), names, outcomes)
    except Exception as exc:
        at = next((n for n in names if n not in outcomes), names[-1])
        outcomes[at] = Outcome(FAIL, [one_line(f"the check itself failed ({type(exc).__name__}: {exc}); "
                                                "please report this")])
    for n in names:
        outcomes.setdefault(n, Outcome(SKIP, ["not run: the check of this FMU stopped earlier"]))
    for o in outcomes.values():
        o.messages = [one_line(m) for m in o.messages]
    return Report(str(path), {n: outcomes[n] for n in names})


def _skip_rest(names, outcomes: dict, reason: str) -> None:
    for n in names:
        outcomes.setdefault(n, Outcome(SKIP, [reason]))


def _check(path: Path, scratch: Path, names, outcomes: dict) -> None:
    try:
        fmu_dir, xml = _unpack(path, scratch / "unpacked")
        root = _fmi2_root(xml)
    except _Stop as stop:
        outcomes["FMU file"] = Outcome(FAIL, [str(stop)])
        return _skip_rest(names, outcomes, "not run: the FMU file is not a readable FMI 2.0 FMU")
    xsd = _xsd_problems(root)
    outcomes["FMI 2.0 XSD"] = Outcome(FAIL, xsd) if xsd else Outcome(PASS)
    if xsd:
        outcomes["fmpy validation"] = Outcome(SKIP, ["not run: the description fails the FMI 2.0 XSD"])
    else:
        found = [f"fmpy validation: {p}" for p in validate_fmu(str(fmu_dir))]
        outcomes["fmpy validation"] = Outcome(FAIL, found) if found else Outcome(PASS)
    if xsd:  # the description is not one fmpy can be trusted to read
        outcomes["FMU file"] = Outcome(PASS)
        return _skip_rest(names, outcomes, "not run: the description fails the FMI 2.0 XSD")
    md = read_model_description(str(fmu_dir), validate=False)
    if md.coSimulation is None:
        problem = "no CoSimulation element: not a co-simulation FMU"
    elif not re.fullmatch(r"[A-Za-z_]\w*", md.coSimulation.modelIdentifier, re.ASCII):
        problem = (f"CoSimulation modelIdentifier '{md.coSimulation.modelIdentifier}' is not a C name, as FMI 2.0 "
                   "requires (it names the binary); not run")
    else:
        problem = None
    outcomes["FMU file"] = Outcome(FAIL, [problem]) if problem else Outcome(PASS)
    if problem:
        return _skip_rest(names, outcomes, "not run: the FMU cannot be run as a co-simulation FMU")
    outputs = _run(fmu_dir, scratch, outcomes)
    if "C host" in names or "libcosimpy" in names:
        if outputs is None:
            return _skip_rest(names, outcomes, "not run: the short run in fmpy failed, nothing to compare with")
        outcomes["C host"] = c_host(fmu_dir, md, outputs, scratch, RUN_TIMEOUT)
        outcomes["libcosimpy"] = libcosim(fmu_dir, outputs, scratch, RUN_TIMEOUT)


def _run(fmu_dir: Path, scratch: Path, outcomes: dict):
    """The run checks (``RUN_CHECKS``) in a child process working in ``scratch`` (paths inside the FMU are given
    relative to it); their outcomes go into ``outcomes``; returns the short run's final outputs, or None."""
    fmu_dir, result_file = fmu_dir.resolve(), scratch.resolve() / "run-result.json"
    crash = None
    try:
        proc = subprocess.run([sys.executable, "-m", "orchestrator.check.runs", str(fmu_dir), str(result_file)],
                              cwd=scratch, capture_output=True, timeout=RUN_TIMEOUT)
    except subprocess.TimeoutExpired:
        proc, crash = None, "timeout"
    try:
        result = json.loads(result_file.read_text())
    except (OSError, ValueError):  # killed before it wrote anything
        result = {"checks": {}, "running": "short run"}
    for name, r in result["checks"].items():
        message = r["message"].replace(f"{fmu_dir}/", "")
        if name == "short run" and r["status"] == "fail":
            message = f"10-step run in fmpy failed: {message}"
        elif r["status"] == "fail":
            message = f"{name} failed: {message}"
        if r["status"] == "pass" and name in ("state round trip", "reset") and result.get("unreproducible"):
            message = ("passed; not compared, as two fresh runs of the FMU differ in them: "
                       f"{', '.join(result['unreproducible'])}")
        outcomes[name] = Outcome({"pass": PASS, "fail": FAIL, "skip": SKIP}[r["status"]],
                                 [message] if message else [])
    running = result.get("running")
    if running is None and proc is not None and proc.returncode and not result["checks"]:
        running = "short run"
    if running is not None:
        what = "the 10-step run in fmpy" if running == "short run" else f"the {running} check in fmpy"
        if crash == "timeout":
            message = f"{what} did not end within {RUN_TIMEOUT:g} s and was stopped"
        elif proc.returncode < 0:
            during = ("while loading or running the FMU for 10 steps in fmpy" if running == "short run"
                      else f"during the {running} check in fmpy")
            message = f"crashed {during} ({signal.strsignal(-proc.returncode) or f'signal {-proc.returncode}'})"
        else:
            said = proc.stderr.decode(errors="replace").strip().splitlines()[-1:]
            message = f"{what} ended with exit status {proc.returncode}{': ' if said else ''}{''.join(said)}"
        outcomes[running] = Outcome(FAIL, [message])
        for name in RUN_CHECKS:
            outcomes.setdefault(name, Outcome(SKIP, [f"not run: the child process ended during the {running} "
                                                     "check"]))
    if outcomes.get("short run", Outcome(FAIL)).status != PASS:
        return None
    unreproducible = set(result.get("unreproducible", ()))  # e.g. a measured wall time: not compared by hosts
    return {n: v for n, v in result.get("outputs", {}).items() if n not in unreproducible}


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

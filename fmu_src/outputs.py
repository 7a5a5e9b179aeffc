"""Output paths that never destroy a user's files: the one mechanism every command that writes goes through.

``Staged`` writes a folder (results, FMUs) or a file (a design JSON) beside its target and swaps it in when it is
complete:

* the staging folder (or file) is a hidden sibling of the target (same file system, so renames are atomic),
  created before any work starts, so an unusable path is refused up front;
* a folder is swapped in by renames: the old folder to a sibling backup name, the new one to the target, then the
  backup is removed, so there is never a moment with neither; a file is renamed over the target;
* on any failure the staging folder (or file) and the parent folders it created are removed and the old content
  stays;
* every folder the tool creates carries the marker file ``.unicycle-cosim``, which lists every entry (file or
  folder, by its path relative to the folder) the tool put there; an output written into a folder the tool wrote
  is added to its list; every design JSON it writes carries ``"written_by": "unicycle-cosim"``.

Refused with an ``OutputError`` naming the path and the rule, before anything is written: an existing folder
that is not empty and has no marker; a folder of the tool's that holds an entry its marker does not list (a file of
the user's: replacing the folder would delete it, so the message names it and nothing is moved or deleted; an entry
of a name the tool wrote is the tool's, whatever its content) or whose marker lists nothing (written by an earlier
version of the tool, which kept no list); an existing file that is not a JSON document written by the tool (unless
``force``); a folder where a file is wanted or the reverse; with ``parents=False``, a target whose folder does not
exist (a typo in a path creates no folders); the working directory, any of its parents, the home folder and ``/``;
with ``root``, a path that does not lie strictly under ``root``; a path that cannot be created (under a regular
file, on a read-only or virtual file system).  ``check_apart`` refuses two outputs of one command at the same path
or one inside the other (each is replaced as a whole, so writing one would delete the other).

A write the file system refuses for want of room (``ENOSPC``, ``EDQUOT``), or any failure to write inside the
staging folder or to swap it in, raises ``WriteError`` naming the output and the file (a full disk is no defect of
the user's input, nor of the tool); the previous content stays, as for any failure.

Folders and files are created with the modes the user's umask gives (``0o777``/``0o666`` masked, never
``tempfile``'s private ``0o700``/``0o600``), so others on a shared machine read the outputs when the umask lets them.

Killed runs: every staging folder or file, and every ``scratch`` folder (temporary work that is no output, such as
the FMUs extracted for a run), is named ``.<name>.partial-<pid>-<host>-<hex>`` or ``.<name>.work-<pid>-<host>-<hex>``
after the process that made it; the next ``Staged`` or ``scratch`` in the same folder removes those whose process is
gone (same host, dead PID), so a run killed with SIGKILL leaves nothing behind for long.

Interruption: ``Stop`` is a request to stop (a signal handler sets it; see ``orchestrator.cli``), checked by the
long-running work at safe points (between FMU builds, at each simulation step, between result files), which then
raises ``Interrupted``; the ``with`` blocks unwind as for any failure, so the staging and scratch folders go and the
previous outputs stay.

This module lives in ``fmu_src`` (standard library only) because both the FMU build (``fmu_src.fmi.package``) and
the orchestrator write through it, and the data flow goes one way, from ``fmu_src`` to the orchestrator.
"""

from __future__ import annotations

import contextlib
import errno
import json
import os
import re
import secrets
import shutil
import socket
import tempfile
from pathlib import Path

TOOL = "unicycle-cosim"
MARKER = f".{TOOL}"
MARKER_TEXT = (f"{TOOL}\nThis folder was written by {TOOL}, which lists below everything it put here. Its next run "
               f"or build replaces the folder as a whole, unless something in it is not on the list (a file of yours): "
               f"then it refuses, naming it, and changes nothing.\n")
#: the line of the marker that lists the entries the tool wrote (JSON, paths relative to the folder, ``/`` between)
_ENTRIES = "entries: "
#: the errors of a file system that refuses a write for want of room, whatever the file
_FULL = (errno.ENOSPC, errno.EDQUOT)
#: this machine's name as it appears in the names of staging and scratch folders
HOST = re.sub(r"[^A-Za-z0-9.-]", "_", socket.gethostname()) or "localhost"
_OWNED_NAME = re.compile(r"^\..+\.(?:partial|work)-(?P<pid>\d+)-(?P<host>[A-Za-z0-9.-]+)-[0-9a-f]{8}$")


class OutputError(Exception):
    """An output path the tool refuses to write (the user's input); the message names the path and the rule."""


class WriteError(OSError):
    """Writing an output failed in the file system (a full disk, a quota, an I/O error): neither the user's input
    nor a defect of the tool.  ``str()`` is the one-line message, naming the output and the file; ``errno`` is the
    file system's."""

    def __init__(self, code: int | None, message: str):
        super().__init__(code, message)

    def __str__(self) -> str:
        return self.strerror


class Interrupted(BaseException):
    """The work stopped at a ``Stop`` request.

    A ``BaseException``, like ``KeyboardInterrupt``, so that no ``except Exception`` takes it for a failure.

    Attributes
    ----------
    where : str
        Where the work stopped, e.g. ``"at t = 1.234 s of 40 s"`` or ``"while building the FMUs"``.
    signum : int or None
        The signal that asked for the stop, if one did.
    """

    def __init__(self, where: str, signum: int | None = None):
        super().__init__(f"interrupted {where}")
        self.where, self.signum = where, signum


class Stop:
    """A request to stop the work cleanly at its next check.

    ``request`` only records the request, so it is safe in a signal handler and from another thread; the work calls
    ``check`` (or tests ``requested``, for a loop that should not format its message at every step) at points where
    stopping leaves nothing half-done, and ``check`` raises ``Interrupted``.
    """

    def __init__(self):
        self.requested = False
        self.signum: int | None = None

    def request(self, signum: int | None = None) -> None:
        """Ask the work to stop; the first request's ``signum`` is kept."""
        if not self.requested:
            self.signum, self.requested = signum, True

    def check(self, where: str) -> None:
        """Raise ``Interrupted(where, signum)`` if a stop was requested."""
        if self.requested:
            raise Interrupted(where, self.signum)


def _alive(pid: int) -> bool:
    """True unless no process ``pid`` exists on this machine (a process of another user counts as alive)."""
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except (PermissionError, OverflowError):
        return True
    return True


def remove_stale(folder: str | Path) -> list[Path]:
    """Remove from ``folder`` the staging and scratch folders and files of processes that are gone (named after a
    PID of this host that no longer runs, see the module docstring); return what was removed."""
    removed = []
    try:
        entries = list(Path(folder).iterdir())
    except OSError:
        return removed
    for path in entries:
        match = _OWNED_NAME.match(path.name)
        if match is None or match["host"] != HOST or _alive(int(match["pid"])):
            continue
        if path.is_dir() and not path.is_symlink():
            shutil.rmtree(path, ignore_errors=True)
        else:
            with contextlib.suppress(OSError):
                path.unlink()
        removed.append(path)
    return removed


def _create(parent: Path, prefix: str, file: bool = False) -> Path:
    """Create a new folder (or empty file) ``parent/<prefix><pid>-<host>-<hex>`` with the modes the umask gives."""
    while True:
        path = parent / f"{prefix}{os.getpid()}-{HOST}-{secrets.token_hex(4)}"
        try:
            if file:
                os.close(os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666))
            else:
                os.mkdir(path, 0o777)
            return path
        except FileExistsError:
            continue


@contextlib.contextmanager
def scratch(beside: str | Path):
    """A temporary folder ``.<name>.work-<pid>-<host>-<hex>`` beside ``beside``, for work that is no output (e.g. the
    FMUs extracted for a run), removed on leaving; entering first removes those of killed runs (``remove_stale``).

    Raises ``OutputError`` if it cannot be created there.
    """
    beside = Path(beside)
    parent = beside.parent
    remove_stale(parent)
    try:
        path = _create(parent, f".{beside.name}.work-")
    except OSError as exc:
        raise OutputError(f"no temporary folder can be created in '{parent}' "
                          f"({(exc.strerror or str(exc)).lower()})") from None
    try:
        yield path
    finally:
        shutil.rmtree(path, ignore_errors=True)


def owns_folder(path: str | Path) -> bool:
    """True when the folder ``path`` carries the tool's marker file."""
    try:
        return (Path(path) / MARKER).read_text().startswith(TOOL)
    except (OSError, UnicodeDecodeError):
        return False


def marker_text(entries) -> str:
    """The text of a marker file listing ``entries`` (paths relative to its folder, ``/`` between the parts)."""
    return f"{MARKER_TEXT}{_ENTRIES}{json.dumps(sorted(set(entries)))}\n"


def listed_entries(folder: str | Path) -> set[str] | None:
    """The entries the marker of ``folder`` lists; None without a marker, or with one that lists nothing (written by
    an earlier version of the tool)."""
    try:
        lines = (Path(folder) / MARKER).read_text().splitlines()
    except (OSError, UnicodeDecodeError):
        return None
    listed = next((line[len(_ENTRIES):] for line in lines if line.startswith(_ENTRIES)), None)
    if not lines or not lines[0].startswith(TOOL) or listed is None:
        return None
    try:
        entries = json.loads(listed)
    except ValueError:
        return None
    return set(entries) if isinstance(entries, list) and all(isinstance(e, str) for e in entries) else None


def foreign_entries(folder: str | Path) -> list[Path] | None:
    """What the folder ``folder`` holds that the tool did not write: each entry its marker does not list (the
    topmost of such a tree), where a listed subfolder whose own marker lists entries answers for its content; the
    marker files and the staging and scratch entries of the tool's processes aside.  None when the marker lists
    nothing (no marker, or one of an earlier version): then nothing in it can be told to be the tool's.
    ``OSError`` if a folder cannot be read."""
    folder = Path(folder)
    listed = listed_entries(folder)
    if listed is None:
        return None
    found = []

    def walk(here: Path, prefix: str) -> None:
        for entry in sorted(here.iterdir()):
            if entry.name == MARKER or _OWNED_NAME.match(entry.name):
                continue
            rel = prefix + entry.name
            if rel not in listed:
                found.append(entry)
            elif entry.is_dir() and not entry.is_symlink():
                inner = foreign_entries(entry)
                if inner is None:
                    walk(entry, f"{rel}/")
                else:
                    found.extend(inner)

    walk(folder, "")
    return found


def _entries(folder: Path) -> list[str]:
    """Every entry under ``folder`` (its marker aside), as paths relative to it with ``/`` between the parts."""
    return [p.relative_to(folder).as_posix() for p in folder.rglob("*") if p.name != MARKER]


def _write_marker(folder: Path, entries) -> None:
    """Write the marker of ``folder`` listing ``entries``, replacing an existing one by a rename (never seen
    half-written)."""
    tmp = _create(folder, f"{MARKER}.partial-", file=True)
    try:
        tmp.write_text(marker_text(entries))
        os.replace(tmp, folder / MARKER)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def _record(folder: Path, name: str) -> None:
    """Add ``name`` to the list of the marker of ``folder`` if it has one (an output written into a folder the tool
    wrote is the tool's too); a folder without a list is left as it is."""
    listed = listed_entries(folder)
    if listed is not None and name not in listed:
        _write_marker(folder, listed | {name})


def _named(exc: OSError) -> Path | None:
    """The file an ``OSError`` names, if it names one by its path."""
    name = exc.filename
    return Path(os.fsdecode(name)) if isinstance(name, (str, bytes, os.PathLike)) else None


def check_apart(a: str | Path, a_what: str, b: str | Path, b_what: str) -> None:
    """Refuse (``OutputError``) two outputs of one command at the same path or one inside the other: each is written
    through ``Staged`` and replaced as a whole, so writing one would delete the other.  Paths that cannot be
    resolved are left to ``Staged`` to refuse."""
    try:
        ra, rb = Path(a).resolve(), Path(b).resolve()
    except (OSError, RuntimeError):
        return
    if ra == rb:
        rule = "are the same folder"
    elif ra.is_relative_to(rb):
        rule = f"overlap: the {a_what} lies inside the {b_what}"
    elif rb.is_relative_to(ra):
        rule = f"overlap: the {b_what} lies inside the {a_what}"
    else:
        return
    raise OutputError(f"the {a_what} '{a}' and the {b_what} '{b}' {rule}; each is replaced as a whole, so writing "
                      "one would delete the other: give two separate folders; nothing was written")


def owns_file(path: str | Path) -> bool:
    """True when ``path`` is a JSON document written by the tool (``"written_by": "unicycle-cosim"``)."""
    try:
        doc = json.loads(Path(path).read_text())
    except (OSError, ValueError):
        return False
    return isinstance(doc, dict) and doc.get("written_by") == TOOL


class Staged:
    """A folder, or with ``file=True`` a file, written beside ``target`` and swapped in when complete.

    A context manager: entering checks ``target``, removes the staging and scratch leftovers of killed runs beside it
    (``remove_stale``) and creates the staging folder (or empty file), which it returns; leaving without an exception
    swaps it in, leaving with one (``Interrupted`` included) removes it (see the module docstring).

    Parameters
    ----------
    target : str or Path
        The folder (or file) to write.
    what : str
        How messages name the target, e.g. ``"results folder"``.
    root : str or Path, optional
        A folder ``target`` must lie strictly under (checked on the resolved paths).
    file : bool
        Stage a file instead of a folder.
    force : bool
        Replace an existing file that the tool did not write (files only).
    parents : bool
        Create the missing folders on the way to ``target`` (each then carries the marker); False refuses a target
        whose folder does not exist.
    """

    def __init__(self, target: str | Path, what: str, root: str | Path | None = None, file: bool = False,
                 force: bool = False, parents: bool = True):
        self.shown = Path(target)
        self.what, self.root, self.file, self.force, self.parents = what, root, file, force, parents
        self.path: Path | None = None
        self._created: list[Path] = []
        try:
            self.target = self.shown.resolve()
        except RuntimeError:  # Python 3.11 and 3.12 report a loop of symbolic links so
            raise self._refuse("lies in a loop of symbolic links") from None
        except OSError as exc:
            raise self._refuse(f"cannot be resolved ({(exc.strerror or str(exc)).lower()})") from None

    def _refuse(self, rule: str) -> OutputError:
        return OutputError(f"{self.what} '{self.shown}' {rule}; nothing was written")

    def check(self) -> None:
        """Raise ``OutputError`` if the target must not be written (see the module docstring)."""
        t = self.target
        if Path.cwd().resolve().is_relative_to(t) or t == Path.home().resolve():
            raise self._refuse("is the working directory, one of its parents or the home folder, which are never "
                               "replaced")
        if self.root is not None:
            root = Path(self.root).resolve()
            if t == root or not t.is_relative_to(root):
                raise self._refuse(f"does not lie inside {self.root}/, where the default outputs go")
        above = next((p for p in t.parents if os.path.lexists(p)), None)
        if above is not None and not above.is_dir():
            raise self._refuse(f"lies under '{above}', which is not a folder")
        if not self.parents and not os.path.isdir(t.parent):  # (isdir: False for a name too long, too)
            raise self._refuse(f"cannot be written: its folder '{self.shown.parent}' does not exist (no folder is "
                               "created for it: create it first, or correct the path)")
        if not os.path.lexists(t):
            return
        if self.file:
            if not t.is_file():
                raise self._refuse("exists and is not a file")
            if not self.force and not owns_file(t):
                raise self._refuse(f"is a file {TOOL} did not write (not one of its design JSONs); --force "
                                   "replaces it")
        else:
            if not t.is_dir():
                raise self._refuse("exists and is not a folder")
            try:
                names = [p.name for p in t.iterdir()]
                foreign = foreign_entries(t)
            except OSError as exc:
                raise self._refuse(f"cannot be read ({exc.strerror})") from None
            if names and not owns_folder(t):
                raise self._refuse(f"holds files {TOOL} did not write (no {MARKER} marker in it), so it is not "
                                   "replaced; choose a new or empty folder")
            if foreign is None and any(n != MARKER for n in names):
                raise self._refuse(f"was written by an earlier version of {TOOL}, which kept no list of the files it "
                                   "wrote, so a file of yours in it cannot be told from the tool's and it is not "
                                   "replaced; remove or rename that folder once, or choose another")
            if foreign:
                shown = [f"'{self.shown / p.relative_to(t)}'" for p in foreign]
                listing = ", ".join(shown[:3]) + (f" and {len(shown) - 3} more" if len(shown) > 3 else "")
                it = "it" if len(shown) == 1 else "them"
                raise self._refuse(f"holds {listing}, which {TOOL} did not write; replacing the folder would delete "
                                   f"{it}, so it is not replaced: move {it} out of the folder, or choose another "
                                   "folder")

    def __enter__(self) -> Path:
        self.check()
        parent = self.target.parent
        self._created = [p for p in (parent, *parent.parents) if not os.path.exists(p)]  # False on any error
        try:
            parent.mkdir(parents=True, exist_ok=True)
            remove_stale(parent)
            self.path = _create(parent, f".{self.target.name}.partial-", self.file)
        except OSError as exc:
            self._discard()
            raise self._refuse(f"cannot be created there ({(exc.strerror or str(exc)).lower()})") from None
        return self.path

    def __exit__(self, exc_type, exc, tb) -> bool:
        try:
            if exc_type is None:
                try:
                    self._commit()
                except OSError as error:
                    raise self._write_error(error) from None
        finally:
            self._discard()
        if isinstance(exc, OSError) and not isinstance(exc, WriteError) and self._about_this(exc):
            raise self._write_error(exc) from None
        return False

    def _about_this(self, exc: OSError) -> bool:
        """Whether an error raised while the content was written is a failed write of this output: the file system
        is full, or the file is in the staging folder (any other OSError, e.g. of an FMU binary, is not)."""
        path = _named(exc)
        return exc.errno in _FULL or (path is not None and self.path is not None and path.is_relative_to(self.path))

    def _write_error(self, exc: OSError) -> WriteError:
        """The one-line ``WriteError`` of a failed write: the output, the file system's reason and the file."""
        at = ""
        path = _named(exc)
        if path is not None:
            if self.path is not None and path.is_relative_to(self.path):  # the staging name means nothing to the user
                path = self.shown / path.relative_to(self.path) if not self.file else self.shown
            at = f" (at '{path}')"
        reason = exc.strerror or str(exc)
        return WriteError(exc.errno, f"cannot write the {self.what} '{self.shown}': {reason}{at}; nothing was "
                                     "written, what was there before is left as it was")

    def _commit(self) -> None:
        self.check()  # the target may have changed while the content was being written
        t = self.target
        chain = [t, *self._created]
        for child, folder in zip(chain, self._created):  # the folders created on the way list the next one
            _write_marker(folder, [child.name])
        if self.file:
            os.replace(self.path, t)
        else:
            self._swap(t)
        self._created = []
        try:  # an existing folder of the tool's lists what was written into it
            _record(chain[-1].parent, chain[-1].name)
        except OSError:  # unlisted, the output only makes a later replacement of that folder refuse: the safe side
            pass

    def _swap(self, t: Path) -> None:
        """Rename the staging folder, its entries listed in its marker, to ``t``; an existing ``t`` goes to a
        backup first, removed once the new folder is in place (put back if the rename fails)."""
        _write_marker(self.path, _entries(self.path))
        if not os.path.lexists(t):
            os.rename(self.path, t)
            return
        backup = Path(tempfile.mkdtemp(prefix=f".{t.name}.old-", dir=t.parent))
        os.rename(t, backup)  # onto the empty backup folder
        try:
            os.rename(self.path, t)
        except BaseException:
            os.rename(backup, t)
            raise
        shutil.rmtree(backup)

    def _discard(self) -> None:
        """Remove what is left of the staging and, after a failure, the parent folders it created."""
        if self.path is not None and os.path.lexists(self.path):
            if self.file:
                self.path.unlink()
            else:
                shutil.rmtree(self.path)
        for folder in self._created:  # deepest first
            try:
                (folder / MARKER).unlink(missing_ok=True)
                folder.rmdir()
            except OSError:
                break

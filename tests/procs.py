"""What /proc says about the processes a test starts: their children, command lines, loaded libraries and the
signals they catch, so that a signal test can wait for a moment of the work (a worker process started, a library
loaded, a handler installed) instead of a delay."""

from __future__ import annotations

import signal
from pathlib import Path


def _read(pid: int, name: str, binary: bool = False):
    try:
        path = Path(f"/proc/{pid}/{name}")
        return path.read_bytes() if binary else path.read_text()
    except (OSError, UnicodeDecodeError):  # gone meanwhile
        return b"" if binary else ""


def status(pid: int) -> dict[str, str]:
    """The fields of ``/proc/<pid>/status`` (empty when the process is gone)."""
    return dict(line.split(":\t", 1) for line in _read(pid, "status").splitlines() if ":\t" in line)


def children(pid: int) -> list[int]:
    """The processes whose parent is ``pid``."""
    found = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit() and status(int(entry.name)).get("PPid", "").strip() == str(pid):
            found.append(int(entry.name))
    return found


def cmdline(pid: int) -> str:
    """The command line of ``pid``, its arguments separated by spaces."""
    return _read(pid, "cmdline", binary=True).replace(b"\0", b" ").decode(errors="replace")


def loaded(pid: int, library: str) -> bool:
    """Whether ``pid`` has a file whose path contains ``library`` mapped (a shared library it imported)."""
    return library in _read(pid, "maps")


def catches(pid: int, sig: signal.Signals) -> bool:
    """Whether ``pid`` has a handler installed for ``sig`` (its ``SigCgt`` mask)."""
    mask = status(pid).get("SigCgt", "0").strip()
    return bool(int(mask, 16) >> (sig - 1) & 1)


def alive(pid: int) -> bool:
    """Whether ``pid`` runs (a zombie, which only waits to be reaped, does not)."""
    state = status(pid).get("State", "")
    return bool(state) and not state.startswith(("Z", "X"))


def local_workers(pid: int) -> list[int]:
    """The Dask worker processes a sweep ``pid`` started on its local cluster (multiprocessing's spawn)."""
    return [c for c in children(pid) if "spawn_main" in cmdline(c)]


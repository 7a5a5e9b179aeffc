"""The one way native sources are compiled: ``compile_shared`` runs the system C compiler (``$CC``, else ``cc``)
with ``-std=c99 -O2 -ffp-contract=off -fPIC -shared -Wall -Wextra -Werror`` and links against libm only.

A failure or any warning raises ``CompileError`` with the compiler's output, so that every native source of the
product stays warning-free.  Symbols are exported with the default visibility (the FMI functions must be).
``-ffp-contract=off`` keeps every multiply and add rounded on its own (no fused multiply-add, whatever the compiler
or target), so that the native law computes what the Python law computes, to the last bit.

Sources listed in ``quick`` (the casadi-generated MPC: some 56,000 lines for the three variants) are compiled with
``-O1`` instead of ``-O2`` (a third of the compile time, the same numbers: neither level changes IEEE rounding
here), each into an object kept in a cache (``object_cache``) under the SHA-256 of what determines it: the
compiler's identity (``cc --version``), the flags and the preprocessed source (so every header it includes counts
too).  A build whose generated MPC has not changed links the cached object instead of compiling it again.
"""

from __future__ import annotations

import hashlib
import os
import shlex
import subprocess
import tempfile
from collections.abc import Iterable, Mapping
from pathlib import Path

FLAGS = ("-std=c99", "-O2", "-ffp-contract=off", "-fPIC", "-shared", "-Wall", "-Wextra", "-Werror")
#: the flags of the ``quick`` sources: ``FLAGS`` with -O1
QUICK_FLAGS = tuple("-O1" if f == "-O2" else f for f in FLAGS)


#: the environment variable naming the object cache folder (``object_cache``)
CACHE_VARIABLE = "UNICYCLE_COSIM_CACHE"


class CompileError(RuntimeError):
    """The C compiler failed or warned; the message holds its command line and output."""


def object_cache() -> Path:
    """The folder of cached objects: ``$UNICYCLE_COSIM_CACHE``, else ``$XDG_CACHE_HOME/unicycle-cosim/objects``,
    else ``~/.cache/unicycle-cosim/objects``.  It holds only files this module writes, named by their key; remove
    it at any time."""
    named = os.environ.get(CACHE_VARIABLE, "").strip()
    if named:
        return Path(named)
    base = os.environ.get("XDG_CACHE_HOME", "").strip() or Path.home() / ".cache"
    return Path(base) / "unicycle-cosim" / "objects"


def compiler() -> list[str]:
    """The compiler command: ``$CC`` split like a shell would (e.g. ``"ccache gcc"``), else ``cc``."""
    words = shlex.split(os.environ.get("CC", "").strip())
    return words or ["cc"]


def compile_shared(sources: Iterable[str | os.PathLike], output: str | os.PathLike,
                   include_dirs: Iterable[str | os.PathLike] = (),
                   defines: Mapping[str, str | int | None] | None = None,
                   quick: Iterable[str | os.PathLike] = (),
                   link: Iterable[str | os.PathLike] = ()) -> Path:
    """Compile ``sources`` into the shared library ``output``.

    Parameters
    ----------
    sources : iterable of paths
        The ``.c`` files (at least one).
    output : path
        The shared library to write; its folder must exist.
    include_dirs : iterable of paths
        Folders searched for headers (``-I``), in order.
    defines : mapping, optional
        Preprocessor macros: ``{"NAME": value}`` gives ``-DNAME=value``, ``{"NAME": None}`` gives ``-DNAME``.
    quick : iterable of paths
        Those of ``sources`` to compile with ``QUICK_FLAGS`` (-O1), into objects linked with the others, taken from
        the object cache when their preprocessed text, flags and compiler are those of a cached object.
    link : iterable of paths
        Objects or static libraries linked in after the sources (e.g. a QP solver's ``.a``).

    Returns
    -------
    Path
        ``output``.

    Raises
    ------
    CompileError
        When there is no source, the compiler cannot be started, fails, or prints anything (a warning).
    """
    quick_srcs = [str(Path(s)) for s in quick]
    srcs = [str(Path(s)) for s in sources]
    if not srcs:
        raise CompileError("compile_shared needs at least one source file")
    out = Path(output)
    options = [f"-I{Path(d)}" for d in include_dirs]
    for name, value in (defines or {}).items():
        if not name.isidentifier():
            raise CompileError(f"bad macro name {name!r}")
        options.append(f"-D{name}" if value is None else f"-D{name}={value}")
    if not set(quick_srcs) <= set(srcs):
        raise CompileError("the quick sources must be among the sources")
    srcs = [s for s in srcs if s not in quick_srcs]
    objects = [str(_cached_object(src, options)) for src in quick_srcs]
    _run([*compiler(), *FLAGS, *options, *srcs, *objects, *map(str, link), "-o", str(out), "-lm"])
    return out


def _cached_object(src: str, options: list[str]) -> Path:
    """The object of ``src`` compiled with ``QUICK_FLAGS`` and ``options``, from the cache or compiled into it
    (written under a temporary name and renamed, so that concurrent builds never see half an object)."""
    cc = compiler()
    preprocessed = _output([*cc, *QUICK_FLAGS, *options, "-E", "-P", src])
    key = hashlib.sha256()
    for part in (_output([*cc, "--version"]), " ".join(QUICK_FLAGS), preprocessed):
        data = part.encode()
        key.update(len(data).to_bytes(8, "little") + data)
    folder = object_cache()
    obj = folder / f"{key.hexdigest()}.o"
    if obj.is_file():
        return obj
    try:
        folder.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=".partial-", suffix=".o", dir=folder)
        os.close(fd)
    except OSError as exc:
        raise CompileError(f"cannot write the object cache {folder} ({exc.strerror}); set {CACHE_VARIABLE} to a "
                           f"writable folder") from None
    try:
        _run([*cc, *QUICK_FLAGS, *options, "-c", src, "-o", tmp])
        os.replace(tmp, obj)
    finally:
        Path(tmp).unlink(missing_ok=True)
    return obj


def _run(cmd: list[str]) -> None:
    """Run one compiler command; ``CompileError`` when it cannot start, fails or prints anything."""
    proc = _start(cmd)
    output_text = (proc.stdout + proc.stderr).strip()
    if proc.returncode != 0 or output_text:
        what = "failed" if proc.returncode != 0 else "warned"
        raise CompileError(f"the C compiler {what} (exit {proc.returncode}): {shlex.join(cmd)}\n{output_text}")


def _output(cmd: list[str]) -> str:
    """The standard output of a compiler command; ``CompileError`` when it cannot start, fails or warns."""
    proc = _start(cmd)
    if proc.returncode != 0 or proc.stderr.strip():
        raise CompileError(f"the C compiler failed (exit {proc.returncode}): {shlex.join(cmd)}\n{proc.stderr.strip()}")
    return proc.stdout


def _start(cmd: list[str]) -> subprocess.CompletedProcess:
    try:
        return subprocess.run(cmd, check=False, capture_output=True, text=True, errors="replace")
    except OSError as exc:
        raise CompileError(f"cannot run the C compiler {cmd[0]!r}: {exc}") from None

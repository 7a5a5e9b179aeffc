"""The one way native sources are compiled: ``compile_shared`` runs the system C compiler (``$CC``, else ``cc``)
with ``-std=c99 -O2 -ffp-contract=off -fPIC -shared -Wall -Wextra -Werror`` and links against libm only.

A failure or any warning raises ``CompileError`` with the compiler's output, so that every native source of the
product stays warning-free.  Symbols are exported with the default visibility (the FMI functions must be).
``-ffp-contract=off`` keeps every multiply and add rounded on its own (no fused multiply-add, whatever the compiler
or target), so that the native law computes what the Python law computes, to the last bit.

Sources listed in ``quick`` (the casadi-generated MPC: some 80,000 lines for the three variants) are compiled with
``-O1`` instead of ``-O2``: a third of the compile time (25 s against 70 s on a busy 2-core machine), the same solve
times (``benchmarks/bench_mpc_solvers.py``), and the same numbers, since neither level changes IEEE rounding here.
"""

from __future__ import annotations

import os
import shlex
import subprocess
from collections.abc import Iterable, Mapping
from pathlib import Path

FLAGS = ("-std=c99", "-O2", "-ffp-contract=off", "-fPIC", "-shared", "-Wall", "-Wextra", "-Werror")
#: the flags of the ``quick`` sources: ``FLAGS`` with -O1
QUICK_FLAGS = tuple("-O1" if f == "-O2" else f for f in FLAGS)


class CompileError(RuntimeError):
    """The C compiler failed or warned; the message holds its command line and output."""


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
        Those of ``sources`` to compile with ``QUICK_FLAGS`` (-O1), into objects linked with the others.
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
    objects = []
    for i, src in enumerate(quick_srcs):
        obj = out.with_name(f"{out.name}.quick{i}.o")
        _run([*compiler(), *QUICK_FLAGS, *options, "-c", src, "-o", str(obj)])
        objects.append(str(obj))
    try:
        _run([*compiler(), *FLAGS, *options, *srcs, *objects, *map(str, link), "-o", str(out), "-lm"])
    finally:
        for obj in objects:
            Path(obj).unlink(missing_ok=True)
    return out


def _run(cmd: list[str]) -> None:
    """Run one compiler command; ``CompileError`` when it cannot start, fails or prints anything."""
    try:
        proc = subprocess.run(cmd, check=False, capture_output=True, text=True, errors="replace")
    except OSError as exc:
        raise CompileError(f"cannot run the C compiler {cmd[0]!r}: {exc}") from None
    output_text = (proc.stdout + proc.stderr).strip()
    if proc.returncode != 0 or output_text:
        what = "failed" if proc.returncode != 0 else "warned"
        raise CompileError(f"the C compiler {what} (exit {proc.returncode}): {shlex.join(cmd)}\n{output_text}")

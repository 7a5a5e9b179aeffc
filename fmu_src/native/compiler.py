"""The one way native sources are compiled: ``compile_shared`` runs the system C compiler (``$CC``, else ``cc``)
with ``-std=c99 -O2 -ffp-contract=off -fPIC -shared -Wall -Wextra -Werror`` and links against libm only.

A failure or any warning raises ``CompileError`` with the compiler's output, so that every native source of the
product stays warning-free.  Symbols are exported with the default visibility (the FMI functions must be).
``-ffp-contract=off`` keeps every multiply and add rounded on its own (no fused multiply-add, whatever the compiler
or target), so that the native law computes what the Python law computes, to the last bit.
"""

from __future__ import annotations

import os
import shlex
import subprocess
from collections.abc import Iterable, Mapping
from pathlib import Path

FLAGS = ("-std=c99", "-O2", "-ffp-contract=off", "-fPIC", "-shared", "-Wall", "-Wextra", "-Werror")


class CompileError(RuntimeError):
    """The C compiler failed or warned; the message holds its command line and output."""


def compiler() -> list[str]:
    """The compiler command: ``$CC`` split like a shell would (e.g. ``"ccache gcc"``), else ``cc``."""
    words = shlex.split(os.environ.get("CC", "").strip())
    return words or ["cc"]


def compile_shared(sources: Iterable[str | os.PathLike], output: str | os.PathLike,
                   include_dirs: Iterable[str | os.PathLike] = (),
                   defines: Mapping[str, str | int | None] | None = None) -> Path:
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

    Returns
    -------
    Path
        ``output``.

    Raises
    ------
    CompileError
        When there is no source, the compiler cannot be started, fails, or prints anything (a warning).
    """
    srcs = [str(Path(s)) for s in sources]
    if not srcs:
        raise CompileError("compile_shared needs at least one source file")
    out = Path(output)
    cmd = [*compiler(), *FLAGS]
    cmd += [f"-I{Path(d)}" for d in include_dirs]
    for name, value in (defines or {}).items():
        if not name.isidentifier():
            raise CompileError(f"bad macro name {name!r}")
        cmd.append(f"-D{name}" if value is None else f"-D{name}={value}")
    cmd += [*srcs, "-o", str(out), "-lm"]
    try:
        proc = subprocess.run(cmd, capture_output=True, text=True, errors="replace")
    except OSError as exc:
        raise CompileError(f"cannot run the C compiler {cmd[0]!r}: {exc}") from None
    output_text = (proc.stdout + proc.stderr).strip()
    if proc.returncode != 0 or output_text:
        what = "failed" if proc.returncode != 0 else "warned"
        raise CompileError(f"the C compiler {what} (exit {proc.returncode}): {shlex.join(cmd)}\n{output_text}")
    return out

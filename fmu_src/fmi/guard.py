"""The C checks of what a host passes that both FMU kinds compile in: ``fmi2_guard.c`` and ``fmi2_guard.h`` beside
this module (package data), linked into the shim of the pythonfmu FMUs (``fmu_src.fmi.shim``) and into every
native FMU (``fmu_src.native.package``).  The header says what they check."""

from pathlib import Path

__all__ = ["GUARD_DIR", "GUARD_SOURCE", "GUARD_HEADER"]

#: the folder of the guard's C files (an include folder of both builds)
GUARD_DIR = Path(__file__).resolve().parent
GUARD_SOURCE = GUARD_DIR / "fmi2_guard.c"
GUARD_HEADER = GUARD_DIR / "fmi2_guard.h"

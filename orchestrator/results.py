"""Result signals as a structured numpy array with a time column, and the fmi-cross-check CSV format.

The columns are the time and what a master records of the loop (``fmu_src.interface.RECORDED``): the pose, the
reference, the commands and the law's diagnostics, under the FMU variable names; a diagnostic of FMI type Integer
or Boolean is an integer column.
"""

from __future__ import annotations

import csv
from itertools import chain
from pathlib import Path

import numpy as np

from fmu_src.interface import COMMANDS, DIAGNOSTICS, POSE, RECORDED, REFERENCE

__all__ = ["COLUMNS", "COMMANDS", "POSE", "REFERENCE", "dtype", "read_csv", "row", "to_array", "write_csv",
           "write_violations"]

#: Columns of every result, in order; names are the FMU variable names.
COLUMNS = ("time", *(name for names in RECORDED.values() for name in names))
_INTEGER = frozenset(d.name for d in DIAGNOSTICS if d.type in ("Integer", "Boolean"))


def dtype() -> np.dtype:
    return np.dtype([(name, np.int64 if name in _INTEGER else np.float64) for name in COLUMNS])


def row(t: float, recorded) -> tuple:
    """One row of ``COLUMNS`` at time ``t`` from the values at t of each element of ``RECORDED``, in that order
    (each in the order of ``RECORDED[element]``)."""
    return (t, *chain.from_iterable(recorded))


def to_array(rows: list[tuple]) -> np.ndarray:
    """Rows ordered as ``COLUMNS`` to a structured array."""
    return np.array([tuple(r) for r in rows], dtype=dtype())


def write_csv(signals: np.ndarray, path: str | Path) -> None:
    """fmi-cross-check convention: first column "time", quoted headers equal to the variable names, commas."""
    with open(path, "w", newline="") as fh:
        fh.write(",".join(f'"{n}"' for n in signals.dtype.names) + "\n")
        writer = csv.writer(fh, lineterminator="\n")
        writer.writerows([repr(v) if isinstance(v, float) else v for v in row] for row in signals.tolist())


def read_csv(path: str | Path) -> np.ndarray:
    """Read a CSV written by ``write_csv`` back into a structured array."""
    return np.genfromtxt(path, delimiter=",", names=True, deletechars="", dtype=None, encoding="utf-8")


def write_violations(signals: np.ndarray, limits: dict, path: str | Path) -> int:
    """Write every sample outside its set as a row (time, variable, value, lower, upper, excess); return the count.

    ``limits`` maps a signal name to its (lower, upper) bounds.
    """
    rows = []
    t = signals["time"]
    for name, (lo, hi) in limits.items():
        values = signals[name]
        excess = np.maximum(values - hi, lo - values)
        for k in np.nonzero(excess > 0.0)[0]:
            rows.append((float(t[k]), name, float(values[k]), lo, hi, float(excess[k])))
    rows.sort(key=lambda r: (r[0], r[1]))
    with open(path, "w", newline="") as fh:
        fh.write('"time","variable","value","lower","upper","excess"\n')
        csv.writer(fh, lineterminator="\n").writerows(rows)
    return len(rows)

"""Closed-loop runs of the controller with the plant: in-process, or as FMUs co-simulated with fmpy.

``run`` and ``Result`` live in ``orchestrator.api``, imported on first use: importing the package (as the command
line does before it parses its arguments) costs neither cvxpy, casadi, scipy, matplotlib nor fmpy.
"""

#: the co-simulation master algorithms (``orchestrator.cosim``)
MASTERS = ("gauss-seidel", "jacobi")
#: the engines of a run: the plain Python loop (``orchestrator.inprocess``) or the FMUs in fmpy (``orchestrator.cosim``)
ENGINES = ("in-process", "fmpy")
#: the kinds of FMUs a co-simulation runs: pythonfmu FMUs (``fmu_src.fmi``) or native C ones (``fmu_src.native``)
FMU_KINDS = ("python", "native")

__all__ = ["MASTERS", "Result", "run"]


def __getattr__(name):
    if name in ("Result", "run"):
        from . import api

        return getattr(api, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")

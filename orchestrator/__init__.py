"""Closed-loop runs of the controller with the plant: in-process, or as FMUs co-simulated with fmpy.

``run`` and ``Result`` live in ``orchestrator.api``, imported on first use: importing the package (as the command
line does before it parses its arguments) costs neither cvxpy, casadi, scipy, matplotlib nor fmpy.
"""

#: the co-simulation master algorithms (``orchestrator.cosim``)
MASTERS = ("gauss-seidel", "jacobi")

__all__ = ["MASTERS", "Result", "run"]


def __getattr__(name):
    if name in ("Result", "run"):
        from . import api

        return getattr(api, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")

"""Closed-loop runs of the controller with the plant: in-process, or as FMUs co-simulated with fmpy."""

from .api import Result, run

__all__ = ["Result", "run"]

"""The design document: every number the run-time law uses, as JSON (written by ``design.design``).

This module needs only the standard library and numpy, so that the run-time law and the controller FMU can read a
design without the offline tools (cvxpy, scipy).  A document records its verification (the verdict of the LMI
check, whether a failed one was allowed) and ``"written_by": "unicycle-cosim"``, by which the tool recognises
the files it may replace (``fmu_src.outputs``).
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .interface import VARIANTS
from .outputs import TOOL

DEFAULT_VARIANT = "corrected"
#: the MPC's NLP solvers (``mpc.solver`` of the scenario and of the design; ``fmu_src.mpc``): the real-time
#: iteration (the default, and what the native controller FMU runs as generated C), or IPOPT solved to convergence
MPC_SOLVERS = ("rti", "ipopt")


class DesignError(RuntimeError):
    """The design cannot be carried out, or a design document is unusable."""


class VerificationError(RuntimeError):
    """The design's a-posteriori check failed and an unverified design was not allowed; the message names the
    failing inequalities and their margins."""


def _jsonable(obj):
    if isinstance(obj, dict):
        return {k: _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return _jsonable(obj.tolist())
    if isinstance(obj, (np.floating, float)):
        return float(obj) + 0.0  # no negative zeros in the JSON
    if isinstance(obj, np.integer):
        return int(obj)
    return obj


@dataclass(eq=False)
class Design:
    """The offline design: every number the run-time law uses, with the checks that back them.

    Attributes mirror the JSON document (``to_dict``/``from_dict``); see the README for the field list.
    """

    variant: str
    scenario: dict
    reference_bounds: dict
    e0: list
    z0: dict
    polytope: dict
    ismc: dict
    predictor: dict
    lmi: dict
    switching: dict
    mpc: dict
    limits: dict
    corrections: list = field(default_factory=list)
    published: dict = field(default_factory=dict)
    verification: dict = field(default_factory=dict)
    design_time_s: float = 0.0

    def to_dict(self) -> dict:
        """The JSON document: every field, after ``"written_by": "unicycle-cosim"``."""
        return _jsonable({"written_by": TOOL, **{k: getattr(self, k) for k in self.__dataclass_fields__}})

    @classmethod
    def from_dict(cls, data: dict) -> "Design":
        missing = [k for k in cls.__dataclass_fields__ if k not in data and k not in
                   ("corrections", "published", "verification", "design_time_s")]
        if missing:
            raise DesignError(f"design document lacks field(s) {', '.join(missing)}")
        if data["variant"] not in VARIANTS:
            raise DesignError(f"unknown variant {data['variant']!r}; expected one of {', '.join(VARIANTS)}")
        return cls(**{k: data[k] for k in cls.__dataclass_fields__ if k in data})

    def to_json(self, path: str | Path | None = None) -> str:
        text = json.dumps(self.to_dict(), indent=2)
        if path is not None:
            Path(path).write_text(text + "\n")
        return text

    @classmethod
    def from_json(cls, path_or_text: str | Path) -> "Design":
        text = str(path_or_text)
        if not text.lstrip().startswith("{"):
            text = Path(path_or_text).read_text()
        return cls.from_dict(json.loads(text))

    def scenario_object(self):
        """The scenario the design was made for, as a validated ``Scenario``."""
        from .scenario import Scenario

        return Scenario.from_dict(self.scenario)

"""Perturbed unicycle kinematics, eq. (1) of the paper, shared by the in-process loop and the plant FMU."""

from .kinematics import UnicyclePlant, unicycle_rhs
from .perturbations import Constant, PiecewiseConstantRandom, Sinusoid, perturbation_from_dict

__all__ = [
    "UnicyclePlant",
    "unicycle_rhs",
    "Constant",
    "Sinusoid",
    "PiecewiseConstantRandom",
    "perturbation_from_dict",
]

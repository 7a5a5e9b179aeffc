"""Shared FMI 2.0 plumbing: model base class and FMU build.

* :class:`~fmu_src.fmi.slave.BaseSlave`, :class:`~fmu_src.fmi.slave.Var` --
  write a model as a variable table plus ``model_step``/``internal_state``.
* :func:`~fmu_src.fmi.build.build_fmu` -- build a self-contained, validated
  FMU from a model script (imported lazily: the FMU run time does not need it).
"""
from .slave import BaseSlave, Var

__all__ = ["BaseSlave", "Var", "build_fmu"]


def __getattr__(name):
    if name == "build_fmu":
        from .build import build_fmu

        return build_fmu
    raise AttributeError(name)

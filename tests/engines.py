"""Runs of the closed loop in engines other than the orchestrator, as result arrays in the orchestrator's layout.

The orchestrator's row k holds the pose and the reference at t_k and the command the controller computed from
them (held over [t_k, t_k + h)).  An engine records values after each communication step: after k + 1 steps a
sampled controller's outputs are the command computed at t_k, and its inputs are the pose and the reference the
engine gave it for t_k.  Both rows below are therefore built from what the engine itself did:

* ``libcosim_run`` reads the controller's inputs and outputs after each of N + 1 steps (row k after step k + 1);
* ``align`` takes a record of the system's outputs after 0..N+1 steps (fmpy records the initial values too):
  the pose and the reference after k steps with the controller's outputs after k + 1 steps.

Engines are run N + 1 steps, one past the stop time, so that the command at t_N (which the orchestrator
computes) is recorded and the rows are the same t_0..t_N.
"""
from __future__ import annotations

import numpy as np

from fmu_src.interface import DIAGNOSTIC_NAMES
from orchestrator.results import COLUMNS, COMMANDS, POSE, REFERENCE, dtype

#: the columns that come from the controller (one step behind the plant's in an engine's record)
CONTROLLER_COLUMNS = (*COMMANDS, *DIAGNOSTIC_NAMES)
#: measured wall time: never compared for equality
WALL_TIME = "mpc_solve_time"


def align(time: np.ndarray, values) -> np.ndarray:
    """Orchestrator rows t_0..t_N from an engine's record after 0..N+1 steps (module docstring); ``values[name]``
    the record of each result column it has (the others stay 0), ``time[k]`` = t_k."""
    n = len(time) - 1
    out = np.zeros(n, dtype=dtype())
    out["time"] = time[:n]
    for name in COLUMNS[1:]:
        if name in values.dtype.names:
            column = np.asarray(values[name])
            out[name] = column[1:n + 1] if name in CONTROLLER_COLUMNS else column[:n]
    return out


def max_differences(got: np.ndarray, ref: np.ndarray, columns=COLUMNS) -> dict[str, float]:
    """Largest absolute difference per column of ``columns`` (the measured solve time excluded)."""
    assert got.shape == ref.shape, (got.shape, ref.shape)
    return {n: float(np.max(np.abs(got[n].astype(float) - ref[n].astype(float))))
            for n in columns if n != WALL_TIME}


def flat(summary: dict, prefix: str = "") -> dict:
    """A summary as {dotted key: value}, without what is measured (wall and solve times) or names the engine."""
    out = {}
    for key, value in summary.items():
        if isinstance(value, dict):
            out.update(flat(value, f"{prefix}{key}."))
        elif not (key.startswith(("wall_time", "solve_time")) or key in ("engine", "master")):
            out[prefix + key] = value
    return out


def libcosim_run(execution, steps: int, step: float) -> np.ndarray:
    """Step a libcosimpy ``execution`` whose simulator ``controller`` is the controller ``steps`` + 1 times; rows
    t_0..t_steps from the controller's inputs and outputs after each step (module docstring)."""
    from libcosimpy.CosimEnums import CosimVariableType
    from libcosimpy.CosimObserver import CosimObserver

    observer = CosimObserver.create_last_value()
    assert execution.add_observer(observer)
    index = execution.slave_index_from_instance_name("controller")
    assert index is not None, "libcosim has no simulator named controller"
    by_name = {v.name.decode(): v for v in execution.slave_variables(index)}
    columns = (*POSE, *REFERENCE, *CONTROLLER_COLUMNS)
    reads = []
    for typ, reader in ((CosimVariableType.REAL, observer.last_real_values),
                        (CosimVariableType.INTEGER, observer.last_integer_values),
                        (CosimVariableType.BOOLEAN, observer.last_boolean_values)):
        names = [n for n in columns if by_name[n].type == typ.value]
        reads.append((reader, [by_name[n].reference for n in names], [columns.index(n) for n in names]))
    rows = np.zeros((steps + 1, len(columns)))
    step_ns = round(step * 1e9)
    for k in range(steps + 1):
        assert execution.step(1), f"libcosim failed at step {k + 1}"
        assert execution.status().current_time == (k + 1) * step_ns  # libcosim's clock: integer nanoseconds
        for reader, refs, at in reads:
            rows[k, at] = reader(index, refs)
    out = np.zeros(steps + 1, dtype=dtype())
    out["time"] = np.arange(steps + 1) * step  # the orchestrator's grid, t_k = k * h
    for i, name in enumerate(columns):
        out[name] = rows[:, i]
    return out


def jacobi_on(fmu_paths: dict, times: np.ndarray, workdir) -> np.ndarray:
    """The orchestrator's Jacobi master (``orchestrator.cosim.simulate``, master "jacobi") on another clock: the
    same calls, in the same order, with ``fmi2DoStep(times[k], times[k + 1] - times[k])``; one row per point of
    ``times[:-1]`` (the last point only ends the last step).  ``fmu_paths``: {model name: FMU file}."""
    from orchestrator.cosim import Slave
    from orchestrator.results import to_array

    slaves = [Slave(fmu_paths[name], instance, workdir) for name, instance in
              (("UnicycleReference", "reference"), ("UnicycleController", "controller"), ("UnicyclePlant", "plant"))]
    try:
        for s in slaves:
            s.start(0.0)
        ref, ctrl, plant = slaves
        ports = ref_out, ctrl_in, ctrl_out, plant_in, plant_out = (
            ref.port(REFERENCE, "out"), ctrl.port((*POSE, *REFERENCE), "in"), ctrl.port(CONTROLLER_COLUMNS, "out"),
            plant.port(COMMANDS, "in"), plant.port(POSE, "out"))
        for p in ports:
            p.bind()
        pose, refv, cmd = plant_out.get(), ref_out.get(), ctrl_out.get()
        rows = []
        for t, h in zip(times[:-1].tolist(), np.diff(times).tolist()):
            ctrl_in.set(pose + refv)
            plant_in.set(cmd[:2])
            for s in (ctrl, plant, ref):
                s.step(t, h)
            cmd = ctrl_out.get()
            rows.append((t, *pose, *refv, *cmd))
            pose, refv = plant_out.get(), ref_out.get()
    finally:
        for s in slaves:
            s.close()
    return to_array(rows)

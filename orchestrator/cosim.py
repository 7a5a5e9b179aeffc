"""The fmpy master: reference, controller and plant FMUs stepped at a fixed communication step.

Master algorithms
-----------------
``gauss-seidel`` (default): at each communication point t_k the controller gets the pose and reference at t_k and
steps; its fresh command goes to the plant, which steps, then the reference steps.  No delay: the run equals the
in-process loop.
``jacobi``: every FMU gets the outputs of the previous communication point and all step "in parallel", as
parallel hosts such as libcosim do; the plant therefore applies each command one step (h) late.

The controller is evaluated at every point t_0..t_N (like the in-process loop), the plant and the reference are
stepped N times.  Both masters take the loop from ``fmu_src.interface``: the elements and their FMUs, the
connections, the sequential order, the sampled controller and what is recorded (``RECORDED``, the result
columns).  Values go through preallocated ctypes arrays: nothing is looked up or parsed per step.

FMU kinds
---------
``python`` (default): the pythonfmu FMUs of ``fmu_src.fmi.package``, in ``build/fmus``; ``native``: the C FMUs of
``fmu_src.native.package`` (no Python at run time), in ``build/fmus-native``.  Both have the same variables, so the
masters, the checks and the results are the same.

The FMUs are extracted into a ``fmu_src.outputs.scratch`` folder (hidden, named after this process, removed after
the run, or at the next start if the run was killed), beside the results where the caller says so.  A ``Stop``
request is honoured between two FMU loads and before each step, never during an FMU call: the FMUs are then
terminated and freed, the folder removed, and ``Interrupted`` raised.
"""

from __future__ import annotations

import ctypes
import tempfile
import time
from pathlib import Path

from fmpy import extract, read_model_description
from fmpy.fmi2 import (FMU2Slave, fmi2Boolean, fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE,
                       fmi2CallbackFunctions, fmi2CallbackLoggerTYPE, fmi2Integer, fmi2Real, fmi2ValueReference)
from fmpy import calloc, free
from fmpy.logging import addLoggerProxy

from fmu_src.interface import ELEMENTS, RECORDED, SAMPLED, SEQUENTIAL_ORDER, inputs_of
from fmu_src.outputs import TOOL, Stop, scratch

from . import FMU_KINDS
from .results import row, to_array


#: the folder the FMUs of each kind (``orchestrator.FMU_KINDS``) are built into by default
DEFAULT_FMU_DIRS = {"python": Path("build/fmus"), "native": Path("build/fmus-native")}


def packaging(kind: str):
    """The module that builds and stamps the FMUs of ``kind``: ``fmu_src.fmi.package`` (python) or
    ``fmu_src.native.package`` (native), both with ``is_current(scenario, variant, out_dir, allow_unverified)`` and
    ``ensure_built(scenario, variant, out_dir, allow_unverified, stop) -> {name: path}``."""
    if kind not in FMU_KINDS:
        raise ValueError(f"FMU kind must be one of {', '.join(FMU_KINDS)}, got {kind!r}")
    if kind == "native":
        from fmu_src.native import package
    else:
        from fmu_src.fmi import package
    return package


class FMUError(RuntimeError):
    """An FMU could not be loaded or returned an error; the message carries the FMU's own log."""


_CTYPES = {"Real": fmi2Real, "Integer": fmi2Integer, "Boolean": fmi2Boolean}


class Slave:
    """One extracted and instantiated FMU with typed, preallocated value ports."""

    def __init__(self, fmu_path: Path, instance_name: str, workdir: Path):
        self.path = Path(fmu_path)
        self.name = instance_name
        self.messages: list[str] = []
        if not self.path.is_file():
            raise FMUError(f"{instance_name}: FMU not found: {self.path}")
        try:
            self.md = read_model_description(str(self.path))
            self.unzipdir = extract(str(self.path), unzipdir=str(workdir / instance_name))
        except Exception as exc:
            raise FMUError(f"{instance_name}: cannot read {self.path}: {exc}") from None
        self.vars = {v.name: v for v in self.md.modelVariables}
        self._logger = fmi2CallbackLoggerTYPE(self._log)
        self._callbacks = fmi2CallbackFunctions()
        self._callbacks.logger = self._logger
        self._callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        self._callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        addLoggerProxy(ctypes.byref(self._callbacks))  # formats the variadic message before it reaches Python
        self.fmu = FMU2Slave(guid=self.md.guid, unzipDirectory=self.unzipdir,
                             modelIdentifier=self.md.coSimulation.modelIdentifier, instanceName=instance_name)
        self._instantiated = False
        self._do_step = self.fmu.dll.fmi2DoStep  # raw ctypes function (argument types set by fmpy)

    def _log(self, component, instance, status, category, message):
        self.messages.append(f"[{(category or b'').decode(errors='replace')}] "
                             f"{(message or b'').decode(errors='replace')}")

    def call(self, what: str, fn, *args):
        """Call an fmpy method, turning any failure into an FMUError with the FMU's last log lines."""
        try:
            return fn(*args)
        except Exception as exc:
            raise self.error(what, exc) from None

    def error(self, what: str, exc) -> "FMUError":
        log = "; ".join(self.messages[-3:]) or "no log message"
        return FMUError(f"{self.name}: {what} failed ({exc}): {log}")

    def start(self, start_time: float = 0.0, parameters: dict | None = None) -> None:
        """Instantiate and initialise; ``parameters`` ({name: value}) are set in initialization mode."""
        self.call("fmi2Instantiate", self.fmu.instantiate, False, self._callbacks, False)
        self._instantiated = True
        self.call("fmi2SetupExperiment", self.fmu.setupExperiment, None, start_time, None)
        self.call("fmi2EnterInitializationMode", self.fmu.enterInitializationMode)
        for name, value in (parameters or {}).items():
            if name not in self.vars:
                raise FMUError(f"{self.name}: the FMU has no variable {name}")
            var = self.vars[name]
            setter = getattr(self.fmu, f"set{var.type}")
            self.call(f"fmi2Set{var.type} of {name}", setter, [var.valueReference], [value])
        self.call("fmi2ExitInitializationMode", self.fmu.exitInitializationMode)

    def port(self, names, direction: str) -> "Port":
        missing = [n for n in names if n not in self.vars]
        if missing:
            raise FMUError(f"{self.name}: the FMU has no variable(s) {', '.join(missing)}")
        return Port(self, [self.vars[n] for n in names], direction)

    def step(self, t: float, h: float) -> None:
        status = self._do_step(self.fmu.component, t, h, 1)
        if status > 1:
            raise self.error(f"fmi2DoStep(t={t:g}, h={h:g})", f"status {status}")

    def close(self) -> None:
        if self._instantiated:
            try:
                self.fmu.terminate()
            finally:
                self.fmu.freeInstance()
            self._instantiated = False


class Port:
    """Preallocated ctypes buffers for a fixed list of variables (grouped by type)."""

    def __init__(self, slave: Slave, variables, direction: str):
        self.slave = slave
        self.order = []  # (group index, position) per variable, in the caller's order
        groups: dict[str, list] = {}
        for v in variables:
            if v.type not in _CTYPES:
                raise FMUError(f"{slave.name}: variable {v.name} has unsupported type {v.type}")
            groups.setdefault(v.type, []).append(v)
        self.groups = []
        fmu = slave.fmu
        for gi, (typ, vs) in enumerate(groups.items()):
            vr = (fmi2ValueReference * len(vs))(*[v.valueReference for v in vs])
            buf = (_CTYPES[typ] * len(vs))()
            fn = getattr(fmu.dll, f"fmi2{'Get' if direction == 'out' else 'Set'}{typ}")  # raw ctypes function
            self.groups.append((fn, vr, len(vs), buf, typ))
        pos = {id(v): (gi, k) for gi, (typ, vs) in enumerate(groups.items()) for k, v in enumerate(vs)}
        self.order = [pos[id(v)] for v in variables]
        self.component = fmu.component

    def bind(self) -> None:
        """Pick up the component handle after instantiation."""
        self.component = self.slave.fmu.component

    def get(self) -> list:
        g = self.groups
        for fn, vr, n, buf, typ in g:
            if fn(self.component, vr, n, buf) > 1:
                raise self.slave.error(f"fmi2Get{typ}", "error status")
        return [g[gi][3][k] for gi, k in self.order]

    def set(self, values) -> None:
        g = self.groups
        for (gi, k), value in zip(self.order, values):
            g[gi][3][k] = value
        for fn, vr, n, buf, typ in g:
            if fn(self.component, vr, n, buf) > 1:
                raise self.slave.error(f"fmi2Set{typ}", "error status")


def _run_loop(slaves: dict[str, Slave], gauss_seidel: bool, n: int, step: float, stop_time: float, rows: list,
              progress, stop: Stop) -> float:
    """Step the started ``slaves`` ({element: Slave}) through the points t_0..t_N (N = ``n``), appending one result
    row per point to ``rows``; return the wall time of the loop.

    At each point t_k the elements are stepped in ``SEQUENTIAL_ORDER`` (the sampled ones, ``SAMPLED``, come first
    in it: the controller), each after its inputs are set from the loop's connections (``inputs_of``): Gauss-Seidel
    takes the outputs as they are at that moment (the controller's fresh command into the plant), Jacobi the
    outputs of the previous point.  The row of t_k is taken once the sampled elements have stepped (their outputs
    over [t_k, t_k + h), the others' at t_k); the others are then stepped to t_k + h, except at t_N."""
    at = {element: i for i, element in enumerate(RECORDED)}  # an element's outputs: latest[at[element]]
    ins, outs = {}, {}
    for element, slave in slaves.items():  # inputs first: a wrong FMU in a slot is named by what it cannot take
        if inputs_of(element):
            ins[element] = slave.port([c.target_var for c in inputs_of(element)], "in")
        outs[element] = slave.port(RECORDED[element], "out")
    for p in (*outs.values(), *ins.values()):
        p.bind()
    plan = {e: (at[e], slaves[e].step, ins[e].set if e in ins else None, _runs(inputs_of(e), at), outs[e].get)
            for e in SEQUENTIAL_ORDER}
    sampled = [plan[e] for e in SEQUENTIAL_ORDER if e in SAMPLED]
    others = [plan[e] for e in SEQUENTIAL_ORDER if e not in SAMPLED]
    every = max(1, n // 1000)
    t0 = time.perf_counter()
    latest = [outs[e].get() for e in RECORDED]
    for k in range(n + 1):
        t = k * step
        if stop.requested:
            stop.check(f"at t = {t:.6g} s of {stop_time:g} s")
        source = latest if gauss_seidel else latest.copy()
        _advance(sampled, source, latest, t, step)
        rows.append(row(t, latest))
        if k < n:
            _advance(others, source, latest, t, step)
        if progress is not None and k % every == 0:
            progress(t, stop_time)
    return time.perf_counter() - t0


def _advance(plan, source: list, latest: list, t: float, step: float) -> None:
    """Step each element of ``plan`` from ``t`` by ``step`` in order: its inputs set from the outputs in ``source``,
    its new outputs into ``latest`` (``source is latest``: Gauss-Seidel, each sees the ones stepped before it)."""
    for i, step_to, set_inputs, runs, get_outputs in plan:
        if set_inputs is not None:
            values = []
            for e, a, b in runs:
                values += source[e][a:b]
            set_inputs(values)
        step_to(t, step)
        latest[i] = get_outputs()


def _runs(connections, at: dict) -> list[tuple[int, int, int]]:
    """The values ``connections`` carry (in their order), as runs of consecutive outputs of one element:
    (``at[source]``, start, stop) into the source's ``RECORDED`` outputs."""
    runs = []
    for c in connections:
        e, j = at[c.source], RECORDED[c.source].index(c.source_var)
        if runs and runs[-1][0] == e and runs[-1][2] == j:
            runs[-1] = (e, runs[-1][1], j + 1)
        else:
            runs.append((e, j, j + 1))
    return runs


def simulate(scenario, variant: str, stop_time: float, step: float, master: str = "gauss-seidel",
             fmu_dir=None, progress=None, allow_unverified: bool = False, stop: Stop | None = None,
             scratch_beside=None, kind: str = "python"):
    """Co-simulate the three FMUs; returns (signals, wall_time_s) like ``inprocess.simulate``.

    Parameters
    ----------
    scenario, variant, stop_time, step, master
        The run (``master``: ``"gauss-seidel"`` or ``"jacobi"``, see the module docstring).
    fmu_dir : str or Path, optional
        The FMUs (default ``DEFAULT_FMU_DIRS[kind]``), rebuilt first when missing or stale (``ensure_built`` of the
        kind's ``packaging``: a folder holding files the tool did not write is refused, never overwritten).
    progress : callable, optional
        ``progress(t, stop_time)`` as the simulated time t advances, and once at the end.
    allow_unverified : bool
        Passed to the build.
    stop : fmu_src.outputs.Stop, optional
        Checked during the build, between FMU loads and before every step (``Interrupted``).
    scratch_beside : str or Path, optional
        The FMUs are extracted into a hidden folder beside this path (default: in the system's temporary folder).
    kind : str
        ``"python"`` (pythonfmu FMUs) or ``"native"`` (C FMUs), see ``FMU_KINDS``.
    """
    stop = stop or Stop()
    if master not in ("gauss-seidel", "jacobi"):
        raise ValueError(f"unknown master {master!r}")
    package = packaging(kind)
    fmu_dir = Path(fmu_dir or DEFAULT_FMU_DIRS[kind])
    paths = package.ensure_built(scenario, variant, fmu_dir, allow_unverified=allow_unverified, stop=stop)
    n = int(round(stop_time / step))
    rows = []
    with scratch(scratch_beside or Path(tempfile.gettempdir()) / TOOL) as workdir:
        slaves = []
        try:
            for element, model in ELEMENTS.items():
                stop.check("while loading the FMUs")
                slaves.append(Slave(paths[model], element, workdir))
            for s in slaves:
                stop.check("while loading the FMUs")
                s.start(0.0)
            wall = _run_loop(dict(zip(ELEMENTS, slaves)), master == "gauss-seidel", n, step, stop_time, rows,
                             progress, stop)
        finally:
            for s in slaves:
                try:
                    s.close()
                except Exception:
                    pass
    if progress is not None:
        progress(stop_time, stop_time)
    return to_array(rows), wall

"""The run checks of ``unicycle-cosim check``, in a child process: ``python -m orchestrator.check.runs FMU_DIR
RESULT_JSON``.

The parent (``orchestrator.check.compliance``) runs this module in a child process working in a temporary folder, so
that an FMU that crashes, exits or hangs takes only the child down.  Each check below runs in turn on the extracted
FMU ``FMU_DIR`` with fmpy, at a 1 ms step from t = 0, the inputs left at their start values:

``short run``
    10 steps with ``fmpy.simulate_fmu``, which must reach t = 0.01 s (fmpy ends a run quietly when a step answers
    fmi2Discard); its final outputs are kept for the host checks;
``state round trip``
    (first, two fresh instances make 10 steps each: outputs that differ between them, such as a measured wall
    time, are left out of this check and of ``reset``, and listed in the result as ``unreproducible``)
    5 steps, ``fmi2GetFMUstate`` (and ``fmi2SerializeFMUstate``), 5 steps; restore the state and step again:
    the outputs must be the same (also in a second instance from the serialised state); not run if the FMU does
    not declare ``canGetAndSetFMUstate`` (optional in FMI 2.0);
``reset``
    10 steps, ``fmi2Reset``, a new initialisation and 10 steps: the outputs must be those of the first run;
``bad-input refusal``
    NaN set on the first Real input: ``fmi2SetReal`` or the next ``fmi2DoStep`` must answer fmi2Error or
    fmi2Discard; not run for an FMU without Real inputs.

``RESULT_JSON`` is rewritten before each check starts (``running``) and after it ends, with each check's status
(``pass``, ``fail``, ``skip``) and message, so the parent knows which check a crash interrupted.  When the short
run fails the other checks are not run (skipped with that reason): an FMU that cannot make 10 steps has one
problem, not four.
"""

from __future__ import annotations

import json
import math
import sys

STEP = 1e-3
ORDER = ("short run", "state round trip", "reset", "bad-input refusal")


class Skip(Exception):
    """The check does not apply to this FMU; the message says why."""


class Session:
    """The FMU's description, its outputs by type and the FMU's logged errors."""

    def __init__(self, fmu_dir: str):
        from fmpy import read_model_description

        self.dir = fmu_dir
        self.md = read_model_description(fmu_dir, validate=False)
        self.outputs = [v for v in self.md.modelVariables
                        if v.causality == "output" and v.type in ("Real", "Integer", "Boolean")]
        self.logged: list[str] = []
        self.count = 0
        self.unreproducible: list[str] = []
        self.callbacks: list = []  # one set per instance, kept alive as long as the process

    def _callbacks(self):
        """fmi2CallbackFunctions whose logger keeps the FMU's error messages (fmpy's proxy formats them)."""
        import ctypes

        from fmpy import calloc, free
        from fmpy.fmi2 import (fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE, fmi2CallbackFunctions,
                               fmi2CallbackLoggerTYPE)
        from fmpy.logging import addLoggerProxy

        callbacks = fmi2CallbackFunctions()
        callbacks.logger = fmi2CallbackLoggerTYPE(self.log)
        callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        addLoggerProxy(ctypes.byref(callbacks))
        return callbacks

    def log(self, env, instance, status, category, message):
        if status >= 3:  # fmi2Error, fmi2Fatal
            self.logged.append(message.decode(errors="replace"))

    def said(self) -> str:
        return f" (the FMU logged: {self.logged[0]})" if self.logged else ""

    def start(self):
        """A new instance, set up and initialised at t = 0."""
        from fmpy.fmi2 import FMU2Slave

        self.count += 1
        fmu = FMU2Slave(guid=self.md.guid, unzipDirectory=self.dir, instanceName=f"check{self.count}",
                        modelIdentifier=self.md.coSimulation.modelIdentifier)
        self.callbacks.append(self._callbacks())
        fmu.instantiate(callbacks=self.callbacks[-1], loggingOn=False)
        fmu.setupExperiment(startTime=0.0)
        fmu.enterInitializationMode()
        fmu.exitInitializationMode()
        return fmu

    def values(self, fmu) -> list:
        out = []
        for v in self.outputs:
            get = {"Real": fmu.getReal, "Integer": fmu.getInteger, "Boolean": fmu.getBoolean}[v.type]
            out.append(get([v.valueReference])[0])
        return out

    def differing(self, a: list, b: list) -> list:
        """The outputs whose values differ between ``a`` and ``b`` (NaN equals NaN)."""
        return [v for v, x, y in zip(self.outputs, a, b)
                if not (x == y or (isinstance(x, float) and math.isnan(x) and math.isnan(y)))]

    def differences(self, a: list, b: list) -> str:
        """The reproducible outputs that differ, as text ('' if none)."""
        at = {id(v): i for i, v in enumerate(self.outputs)}
        diff = [f"{v.name} {a[at[id(v)]]!r} != {b[at[id(v)]]!r}" for v in self.differing(a, b)
                if v.name not in self.unreproducible]
        return ", ".join(diff[:3]) + (f" and {len(diff) - 3} more" if len(diff) > 3 else "")


def steps(fmu, k0: int, n: int) -> None:
    for k in range(k0, k0 + n):
        fmu.doStep(currentCommunicationPoint=k * STEP, communicationStepSize=STEP)


def short_run(s: Session, result: dict) -> None:
    from fmpy import simulate_fmu

    res = simulate_fmu(s.dir, validate=False, remote_platform=None, logger=s.log, stop_time=10 * STEP,
                       step_size=STEP, output_interval=STEP, output=[v.name for v in s.outputs])
    if len(res) < 11 or res["time"][-1] < 10 * STEP - 1e-12:  # fmpy ends a run quietly on fmi2Discard
        raise AssertionError(f"the run ended at t = {res['time'][-1]:g} s, before {10 * STEP:g} s: an fmi2DoStep "
                             "did not complete its step")
    result["outputs"] = {v.name: float(res[v.name][-1]) for v in s.outputs}


def reproducible(s: Session) -> None:
    """Two fresh instances, 10 steps each: the outputs that differ between them (a measured wall time, say) are
    not compared by the state and reset checks (``Session.unreproducible``, reported with the result)."""
    runs = []
    for _ in range(2):
        a = s.start()
        steps(a, 0, 10)
        runs.append(s.values(a))
        a.terminate()
        a.freeInstance()
    s.unreproducible = [v.name for v in s.differing(*runs)]


def state_round_trip(s: Session, result: dict) -> None:
    cs = s.md.coSimulation
    if not cs.canGetAndSetFMUstate:
        raise Skip("not run: the FMU does not declare canGetAndSetFMUstate (optional in FMI 2.0)")
    a = s.start()
    steps(a, 0, 5)
    state = a.getFMUstate()
    blob = a.serializeFMUstate(state) if cs.canSerializeFMUstate else None
    steps(a, 5, 5)
    first = s.values(a)
    a.setFMUstate(state)
    steps(a, 5, 5)
    if diff := s.differences(first, s.values(a)):
        raise AssertionError(f"after fmi2SetFMUstate the same 5 steps gave other outputs: {diff}")
    a.freeFMUstate(state)
    if blob is not None:
        b = s.start()
        restored = b.deSerializeFMUstate(blob)
        b.setFMUstate(restored)
        steps(b, 5, 5)
        if diff := s.differences(first, s.values(b)):
            raise AssertionError(f"a second instance set from the serialised state gave other outputs: {diff}")
        b.freeFMUstate(restored)
        b.terminate()
        b.freeInstance()
    a.terminate()
    a.freeInstance()


def reset(s: Session, result: dict) -> None:
    a = s.start()
    steps(a, 0, 10)
    first = s.values(a)
    a.reset()
    a.setupExperiment(startTime=0.0)
    a.enterInitializationMode()
    a.exitInitializationMode()
    steps(a, 0, 10)
    if diff := s.differences(first, s.values(a)):
        raise AssertionError(f"after fmi2Reset the same 10 steps gave other outputs: {diff}")
    a.terminate()
    a.freeInstance()


def bad_input(s: Session, result: dict) -> None:
    inputs = [v for v in s.md.modelVariables if v.causality == "input" and v.type == "Real"]
    if not inputs:
        raise Skip("not run: the FMU has no Real input")
    a = s.start()
    steps(a, 0, 1)
    try:
        a.setReal([inputs[0].valueReference], [math.nan])
        steps(a, 1, 1)
    except Exception:  # fmi2Error or fmi2Discard: refused, as it must be
        s.logged.clear()
        return
    raise AssertionError(f"NaN set on input {inputs[0].name} was accepted: fmi2SetReal and the next fmi2DoStep "
                         "returned fmi2OK")


CHECKS = {"short run": short_run, "state round trip": state_round_trip, "reset": reset,
          "bad-input refusal": bad_input}


def main(fmu_dir: str, result_path: str) -> None:
    result: dict = {"checks": {}}

    def save():
        with open(result_path, "w") as f:
            json.dump(result, f)

    session = Session(fmu_dir)
    result["unreproducible"] = session.unreproducible
    for name in ORDER:
        if name != "short run" and result["checks"]["short run"]["status"] != "pass":
            result["checks"][name] = {"status": "skip", "message": "not run: the short run failed"}
            continue
        result["running"] = name
        save()
        session.logged.clear()
        try:
            if name == "state round trip":
                reproducible(session)
                result["unreproducible"] = session.unreproducible
            CHECKS[name](session, result)
            result["checks"][name] = {"status": "pass", "message": ""}
        except Skip as skip:
            result["checks"][name] = {"status": "skip", "message": str(skip)}
        except Exception as exc:
            result["checks"][name] = {"status": "fail", "message": f"{exc}{session.said()}"}
        result.pop("running")
        save()


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2])

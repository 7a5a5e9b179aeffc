"""Shared FMI 2.0 co-simulation base class over :class:`pythonfmu.Fmi2Slave`.

A model states its variables in a compact table and implements a few hooks;
the base does registration, input validation, time-continuity checks, FMU
state save/restore/serialisation and FMI error reporting::

    class Gain(BaseSlave):
        description = "y' = k * u"
        VARIABLES = (
            Var("k", "parameter", "fixed", "Real", "1/s", "Gain", 2.0, min=0.0),
            Var("u", "input", "continuous", "Real", "m/s", "Input", 0.0),
            Var("y", "output", "continuous", "Real", "m", "Integral of k*u"),
        )

        def setup(self):                      # at exitInitializationMode
            self.acc = 0.0

        def model_step(self, t, dt):
            self.acc += self.k * self.u * dt
            self.y = self.acc

        def internal_state(self):
            return {"acc": self.acc}

        def restore_internal_state(self, state):
            self.acc = state["acc"]

Variable values live in instance attributes named after the variable (dots
replaced by underscores).  fmi2Get*/fmi2SetReal/fmi2DoStep take fast paths
over per-value-reference tables built at construction and fall back to the
general code (which reports every error) for anything unusual.  Hooks:

``setup()``
    Build the run-time objects from the parameters (exitInitializationMode).
``validate_parameters()``
    Raise ``ValueError`` naming the parameter and the violated rule.
``model_step(t, dt)``
    Advance from ``t`` to ``t + dt`` and set the outputs.
``internal_state() -> dict`` / ``restore_internal_state(dict)``
    All state that is not a registered variable, as plain JSON data of a
    fixed shape (tables, lists of fixed length, numbers, strings, booleans).
``teardown()``
    Optional: release run-time objects explicitly (fmi2FreeInstance/Reset).

No ``reset()`` hook is needed: on ``fmi2Reset`` pythonfmu's wrapper
constructs a new instance of the class (after the shim made the old one drop
its run-time objects), so a run after a reset equals a fresh instance.

FMU state.  ``fmi2GetFMUstate`` captures phase, times, every registered
variable and ``internal_state()`` in the format of :mod:`.state` (a
versioned, checksummed JSON document naming the model and its GUID); the
handle is that blob, so serialising it is a copy and every way back in
(``fmi2SetFMUstate`` of a handle or of a deserialised blob) goes through the
same strict check: frame, checksum, model, GUID, each variable's type and
range, the parameters through the model's own checks, and the internal state
against the live instance's own as a template.  Nothing is applied before
the check passes, and a failure while applying rolls the instance back: a
refused state gives ``fmi2Error`` with the reason and leaves the instance as
it was.

Error semantics.  A Python exception that escapes into pythonfmu 0.7.0's C++
wrapper is reported as ``fmi2Fatal`` with the text "unknown error", and
``do_step`` returning ``False`` becomes ``fmi2Discard``; neither is what the
FMI standard asks for an invalid input.  Therefore no method of this class
lets an exception escape: every problem is logged (``self.log``, delivered
to the host's logger callback by the wrapper after the call) and recorded
as a *pending status*.  The C shim that build.py puts in front of the
pythonfmu binary reads it after every call and returns it to the host, so
that e.g. ``fmi2SetReal`` with NaN returns ``fmi2Error``.  Each instance
owns a C ``int`` (an ``array('i')``) in which it keeps the pending status
once the shim has read its address through the read-only hidden String
:data:`STATUS_CELL_VR`; until then (and for the static state hooks) the
shim asks through the hidden Integer :data:`STATUS_VR`.  No value a host
sets is ever taken for an address.  After an error the instance refuses
``fmi2DoStep`` until ``fmi2SetFMUstate`` or ``fmi2Reset``.  Run in a
pythonfmu binary without the shim, the same model still never crashes:
errors then surface as ``fmi2Discard`` from the next ``fmi2DoStep``.
"""
from __future__ import annotations

import gc
import json
import math
import operator
import sys
import threading
import traceback
from array import array
from pathlib import Path
from typing import Any, Dict, List, Optional, Sequence

from pythonfmu import Fmi2Slave
from pythonfmu.enums import Fmi2Causality, Fmi2Initial, Fmi2Status, Fmi2Variability
from pythonfmu.variables import Boolean, Integer, Real, String

from fmu_src.interface import Var

from . import state

__all__ = [
    "BaseSlave",
    "Var",
    "STATUS_VR",
    "CONTROL_VR",
    "CONTROL_RELEASE",
    "STATUS_CELL_VR",
    "HIDDEN_VR_MIN",
    "PARAMETERS_FILE",
]

#: Hidden Integer value reference: reading it returns (and clears) the
#: pending FMI status.  Not listed in modelDescription.xml.
STATUS_VR = 2147483000
#: Hidden Integer value reference: writing CONTROL_RELEASE drops run-time objects.
CONTROL_VR = 2147483001
CONTROL_RELEASE = 1
#: Hidden String value reference, read-only: the address (decimal text) of the C ``int`` that this instance owns
#: and keeps its pending status in, so that the shim reads the status without a call into Python.  The
#: instance never takes an address from anyone: writing this reference is refused like any unknown one.
STATUS_CELL_VR = 2147483002
#: Value references from here up are the shim's own; the shim refuses them in every call a host makes.
HIDDEN_VR_MIN = 2147483000
#: Resource file with start values that override the table (written by build_fmu).
PARAMETERS_FILE = "fmu_parameters.json"

_INF = math.inf
_isfinite = math.isfinite
_COMPUTED = ("output", "local", "calculatedParameter")
_CAUSALITIES = {"parameter", "calculatedParameter", "input", "output", "local"}
_VARIABILITIES = {"constant", "fixed", "tunable", "discrete", "continuous"}
_TYPES = {"Real": (Real, float), "Integer": (Integer, int), "Boolean": (Boolean, bool), "String": (String, str)}
_DEFAULTS = {"Real": 0.0, "Integer": 0, "Boolean": False, "String": ""}
_PHASES = ("instantiated", "initialization", "step", "terminated", "error")


def check_table(table: Sequence[Var]) -> None:
    """Validate a variable table; raise ``ValueError`` naming the offending row."""
    seen = set()
    names = {w.name for w in table}
    for v in table:
        where = f"variable {v.name!r}"
        if v.name in seen:
            raise ValueError(f"{where}: duplicate name")
        seen.add(v.name)
        if v.causality not in _CAUSALITIES:
            raise ValueError(f"{where}: unknown causality {v.causality!r}")
        if v.variability not in _VARIABILITIES:
            raise ValueError(f"{where}: unknown variability {v.variability!r}")
        if v.type not in _TYPES:
            raise ValueError(f"{where}: unknown type {v.type!r}")
        if v.type != "Real" and v.variability == "continuous":
            raise ValueError(f"{where}: type {v.type} cannot be continuous")
        if v.type != "Real" and (v.unit or v.min is not None or v.max is not None):
            raise ValueError(f"{where}: unit/min/max only for Real")
        if not v.description:
            raise ValueError(f"{where}: a description is required")
        if v.causality == "parameter" and v.variability not in ("fixed", "tunable"):
            raise ValueError(f"{where}: parameters must be fixed or tunable")
        if v.causality == "input" and v.variability not in ("discrete", "continuous"):
            raise ValueError(f"{where}: inputs must be discrete or continuous")
        if v.causality == "output" and v.variability in ("fixed", "tunable"):
            raise ValueError(f"{where}: outputs cannot be fixed or tunable")
        if v.needs_start() and v.start is None:
            raise ValueError(f"{where}: a start value is required")
        if v.effective_initial() == "calculated" and v.start is not None:
            raise ValueError(f"{where}: initial='calculated' forbids a start value")
        if v.depends and v.causality != "output":
            raise ValueError(f"{where}: depends is only meaningful for outputs")
        for dep in tuple(v.depends) + tuple(v.init_depends or ()):
            if dep not in names:
                raise ValueError(f"{where}: unknown dependency {dep!r}")


_parked = threading.local()


def _park(message: str) -> None:
    """Remember an error raised where no instance is at hand (static hooks)."""
    if not hasattr(_parked, "messages"):
        _parked.messages = []
    _parked.messages.append(message)


def _drain_parked() -> List[str]:
    messages = getattr(_parked, "messages", [])
    _parked.messages = []
    return messages


def _finite(value: Any) -> bool:
    try:
        return math.isfinite(float(value))
    except (TypeError, ValueError):
        return False


def _tuple_getter(keys: Sequence[str]):
    """``f(mapping) -> tuple`` of the values of ``keys`` (a C-level itemgetter for two or more keys)."""
    keys = tuple(keys)
    if len(keys) >= 2:
        return operator.itemgetter(*keys)
    if len(keys) == 1:
        key = keys[0]
        return lambda d: (d[key],)
    return lambda d: ()


class BaseSlave(Fmi2Slave):
    """Base class of all project FMUs (see the module docstring).

    Subclasses set ``VARIABLES`` (a sequence of :class:`Var`) and optionally
    ``description``, ``author``, ``version``, ``license``.
    """

    VARIABLES: Sequence[Var] = ()
    #: Relative tolerance for "currentCommunicationPoint continues the last step".
    TIME_TOLERANCE = 1e-9
    #: The model is defined for times in [-MAX_TIME, MAX_TIME]; a start time or a step beyond is an error (a model
    #: whose cost grows with the time jumped sets it, so that no call can keep the host waiting).
    MAX_TIME = math.inf

    log_categories = {
        "logStatusWarning": "Log messages with fmi2Warning status.",
        "logStatusDiscard": "Log messages with fmi2Discard status.",
        "logStatusError": "Log messages with fmi2Error status.",
        "logStatusFatal": "Log messages with fmi2Fatal status.",
        "logAll": "Log all messages.",
    }

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.modelName = type(self).__name__
        self._table: Dict[str, Var] = {}
        self._by_vr: Dict[int, Var] = {}
        self._pending = Fmi2Status.ok
        #: the pending status lives in this C int once the shim has asked for its address (see STATUS_CELL_VR)
        self._cell = array("i", [0])
        self._status_cell = None  # self._cell once handed out
        self._guid: Optional[str] = None
        self._setup_parameters: tuple = ()
        self._phase = "instantiated"  # -> initialization -> step (-> error)
        self._time: Optional[float] = None
        self._start_time = 0.0
        self._stop_time: Optional[float] = None
        self._runtime_attrs: List[str] = []
        self._set_up = False
        check_table(self.VARIABLES)
        overrides = self._read_parameter_file()
        for var in self.VARIABLES:
            start = overrides.get(var.name, var.start)
            value = _DEFAULTS[var.type] if start is None else _TYPES[var.type][1](start)
            setattr(self, var.attr, value)
            self._register(var)
        self._precompute()

    def _precompute(self) -> None:
        """Per-value-reference tables for the hot paths (get/set/doStep); the general code handles the rest.

        Only variables held in the instance ``__dict__`` (no class attribute or property of that name) are on
        the fast paths, which read and write ``self.__dict__`` directly.
        """
        cls = type(self)
        plain = {vr: var for vr, var in self._by_vr.items() if not hasattr(cls, var.attr)}
        self._get_attrs = {kind: {vr: var.attr for vr, var in plain.items() if var.type == kind} for kind in _TYPES}
        #: Real inputs that may be set in every phase: vr -> (attr, min, max)
        self._real_inputs = {vr: (var.attr, var.min, var.max) for vr, var in plain.items()
                             if var.type == "Real" and var.causality == "input"}
        computed = [var.attr for var in self.VARIABLES if var.causality in _COMPUTED]
        reals = [var.attr for var in self.VARIABLES if var.causality in _COMPUTED and var.type == "Real"]
        self._computed_attrs = tuple(computed)
        self._snapshot = _tuple_getter(computed) if all(not hasattr(cls, a) for a in computed) else None
        self._real_outputs = _tuple_getter(reals) if all(not hasattr(cls, a) for a in reals) else None

    # ------------------------------------------------------------------ setup
    def _read_parameter_file(self) -> Dict[str, Any]:
        if not self.resources:
            return {}
        path = Path(self.resources) / PARAMETERS_FILE
        if not path.is_file():
            return {}
        return json.loads(path.read_text(encoding="utf-8"))

    def _register(self, var: Var) -> None:
        cls, _ = _TYPES[var.type]
        initial = var.initial and Fmi2Initial[var.initial]
        attr = var.attr
        sv = cls(
            var.name,
            causality=Fmi2Causality[var.causality],
            variability=Fmi2Variability[var.variability],
            initial=initial,
            description=var.description,
            getter=lambda: getattr(self, attr),
            setter=lambda value: setattr(self, attr, value),
        )
        self.register_variable(sv, nested=False)
        self._table[var.name] = var
        self._by_vr[sv.value_reference] = var

    def resource_path(self, name: str) -> Path:
        """Absolute path of a file shipped in the FMU's ``resources`` folder."""
        return Path(self.resources) / name

    # ------------------------------------------------------------ model hooks
    def setup(self) -> None:
        """Build run-time objects from the parameters (override)."""

    def validate_parameters(self) -> None:
        """Raise ``ValueError`` if a parameter is out of its domain (override)."""

    def model_step(self, t: float, dt: float) -> None:
        """Advance the model from ``t`` to ``t + dt`` (override)."""
        raise NotImplementedError

    def internal_state(self) -> Dict[str, Any]:
        """Return all non-variable state as plain JSON data of a fixed shape (override)."""
        return {}

    def restore_internal_state(self, state: Dict[str, Any]) -> None:
        """Restore what :meth:`internal_state` returned (override)."""

    def teardown(self) -> None:
        """Release run-time objects explicitly (override if needed)."""

    # --------------------------------------------------------- error handling
    def report(self, status: Fmi2Status, message: str, *, keep_phase: bool = False) -> None:
        """Log ``message`` to the host and raise the pending status to ``status``; an error puts the instance in
        its error phase (fmi2DoStep refused until fmi2SetFMUstate or fmi2Reset) unless ``keep_phase``: the call
        was refused without touching the instance."""
        self.log(message, status)
        cell = self._status_cell
        if cell is None:
            if status > self._pending:
                self._pending = Fmi2Status(status)
        elif status > cell[0]:
            cell[0] = int(status)
        if status >= Fmi2Status.error and not keep_phase:
            self._phase = "error"

    def _exception(self, where: str, exc: BaseException) -> None:
        tb = traceback.extract_tb(exc.__traceback__)
        loc = f" ({Path(tb[-1].filename).name}:{tb[-1].lineno})" if tb else ""
        self.report(Fmi2Status.error, f"{where}: {type(exc).__name__}: {exc}{loc}")

    # ------------------------------------------------------ FMI life cycle
    def setup_experiment(self, start_time: float, stop_time: Optional[float], tolerance: Optional[float]):
        try:
            if not _finite(start_time):
                self.report(Fmi2Status.error, f"fmi2SetupExperiment: startTime={start_time} must be finite")
                return
            if abs(float(start_time)) > self.MAX_TIME:
                self.report(Fmi2Status.error, f"fmi2SetupExperiment: startTime={start_time} lies outside the "
                                              f"model's time range [-{self.MAX_TIME:g}, {self.MAX_TIME:g}] s")
                return
            if stop_time is not None and not (float(stop_time) >= float(start_time)):
                self.report(Fmi2Status.error,
                            f"fmi2SetupExperiment: stopTime={stop_time} must be >= startTime={start_time}")
                return
            self._start_time = float(start_time)
            self._stop_time = None if stop_time is None else float(stop_time)
        except Exception as exc:  # noqa: BLE001 - never let it reach the C++ wrapper
            self._exception("fmi2SetupExperiment", exc)

    def enter_initialization_mode(self):
        if self._phase == "instantiated":
            self._phase = "initialization"

    def exit_initialization_mode(self):
        try:
            if self._phase == "error":
                self.report(Fmi2Status.error, "fmi2ExitInitializationMode: instance is in error state")
                return
            self._check_parameter_ranges()
            self.validate_parameters()
        except ValueError as exc:
            self.report(Fmi2Status.error, f"fmi2ExitInitializationMode: invalid parameter: {exc}")
            return
        except Exception as exc:  # noqa: BLE001
            self._exception("fmi2ExitInitializationMode: validate_parameters", exc)
            return
        try:
            self._do_setup()
        except Exception as exc:  # noqa: BLE001
            self._exception("fmi2ExitInitializationMode: setup", exc)
            return
        self._time = self._start_time
        self._phase = "step"

    def _do_setup(self) -> None:
        before = set(self.__dict__)
        self.setup()
        self._runtime_attrs = sorted(set(self.__dict__) - before)
        self._setup_parameters = self._parameter_values()
        self._set_up = True

    def _parameter_values(self) -> tuple:
        """The values of all parameters, which the run-time objects were (or would be) built from."""
        return tuple(getattr(self, v.attr) for v in self.VARIABLES if v.causality == "parameter")

    def _drop_runtime(self) -> None:
        """Tear the run-time objects down: the instance is as before ``setup()``."""
        if not self._set_up:
            return
        try:
            self.teardown()
        finally:
            for attr in self._runtime_attrs:
                self.__dict__.pop(attr, None)
            self._runtime_attrs = []
            self._set_up = False

    def _check_parameter_ranges(self) -> None:
        for var in self.VARIABLES:
            if var.causality != "parameter" or var.type != "Real":
                continue
            value = getattr(self, var.attr)
            if not _finite(value):
                raise ValueError(f"parameter {var.name!r} = {value} must be finite")
            if var.min is not None and value < var.min:
                raise ValueError(f"parameter {var.name!r} = {value} violates min = {var.min}")
            if var.max is not None and value > var.max:
                raise ValueError(f"parameter {var.name!r} = {value} violates max = {var.max}")

    def do_step(self, current_time: float, step_size: float) -> bool:
        try:
            t_end = self._time
            if not (self._phase == "step" and type(current_time) is float and type(step_size) is float
                    and 0.0 < step_size < _INF and t_end + step_size <= self.MAX_TIME and abs(current_time - t_end)
                    <= min(self.TIME_TOLERANCE * max(1.0, abs(t_end)), 1e-3 * step_size)):
                self._refuse_step(current_time, step_size)  # reports why, or (other number types) steps
                return True
            d = self.__dict__
            saved = self._snapshot(d) if self._snapshot is not None else self._snapshot_outputs()
            self.model_step(current_time, step_size)
            try:
                finite = _isfinite(sum(self._real_outputs(d)))
            except Exception:  # noqa: BLE001 - no fast getter or a non-number: the exact check names it
                finite = False
            if not finite and self._reject_non_finite(current_time, saved):
                return True
            self._time = current_time + step_size
        except Exception as exc:  # noqa: BLE001
            self._exception(f"fmi2DoStep at t={current_time}", exc)
        return True

    def _refuse_step(self, current_time: Any, step_size: Any) -> None:
        """The general checks of fmi2DoStep, in order; a step that passes them is taken."""
        if self._phase == "error":
            self.report(Fmi2Status.error,
                        "fmi2DoStep: instance is in error state; call fmi2SetFMUstate or fmi2Reset")
            return
        if self._phase != "step":
            self.report(Fmi2Status.error,
                        f"fmi2DoStep: not allowed in phase {self._phase!r} "
                        "(only between fmi2ExitInitializationMode and fmi2Terminate)")
            return
        if not _finite(step_size) or step_size <= 0.0:
            self.report(Fmi2Status.error,
                        f"fmi2DoStep: communicationStepSize={step_size} must be finite and > 0")
            return
        tol = min(self.TIME_TOLERANCE * max(1.0, abs(self._time)), 1e-3 * step_size)
        if not _finite(current_time) or abs(current_time - self._time) > tol:
            self.report(Fmi2Status.error,
                        f"fmi2DoStep: currentCommunicationPoint={current_time!r} does not continue "
                        f"the previous step, which ended at {self._time!r}")
            return
        current_time, step_size = float(current_time), float(step_size)
        if current_time + step_size > self.MAX_TIME:
            self.report(Fmi2Status.error,
                        f"fmi2DoStep: the step would end at t = {current_time + step_size:g} s, beyond the model's "
                        f"time range [-{self.MAX_TIME:g}, {self.MAX_TIME:g}] s")
            return
        saved = self._snapshot_outputs()
        self.model_step(current_time, step_size)
        if not self._outputs_finite() and self._reject_non_finite(current_time, saved):
            return
        self._time = current_time + step_size

    def _reject_non_finite(self, current_time: float, saved: tuple) -> bool:
        """If a Real computed variable is not finite: restore ``saved``, report, return True."""
        bad = self._non_finite_outputs()
        if not bad:
            return False
        self._restore_outputs(saved)
        self.report(Fmi2Status.error,
                    f"fmi2DoStep at t={current_time}: model produced non-finite value for "
                    f"{', '.join(bad)}; outputs kept at their previous values")
        return True

    def terminate(self):
        if self._phase != "error":
            self._phase = "terminated"

    def _snapshot_outputs(self) -> tuple:
        """Values of every computed variable (outputs, locals, calculated parameters), in table order."""
        if self._snapshot is not None:
            return self._snapshot(self.__dict__)
        return tuple(getattr(self, a) for a in self._computed_attrs)

    def _restore_outputs(self, saved: tuple) -> None:
        for attr, value in zip(self._computed_attrs, saved):
            setattr(self, attr, value)

    def _outputs_finite(self) -> bool:
        """Fast test that every Real computed variable is finite (a sum is finite only if all terms are;
        an overflowing sum or a non-number only sends the caller to the exact check)."""
        try:
            values = (self._real_outputs(self.__dict__) if self._real_outputs is not None else
                      tuple(getattr(self, v.attr) for v in self.VARIABLES
                            if v.causality in _COMPUTED and v.type == "Real"))
            return math.isfinite(sum(values))
        except Exception:  # noqa: BLE001 - e.g. a None or a str: let the exact check name it
            return False

    def _non_finite_outputs(self) -> List[str]:
        return [v.name for v in self.VARIABLES
                if v.type == "Real" and v.causality in _COMPUTED and not _finite(getattr(self, v.attr))]

    # ------------------------------------------------------------ release
    def _release(self) -> None:
        """Drop run-time objects (called by the shim at fmi2FreeInstance/fmi2Reset)."""
        try:
            self._drop_runtime()
        except Exception as exc:  # noqa: BLE001
            self._exception("teardown", exc)
        # The shim stops reading the cell now; the status query keeps working.
        self._status_cell = None
        # Break the instance <-> getter-closure cycles so that the instance is
        # freed by reference counting when the wrapper drops it.
        self.vars.clear()
        gc.collect()
        for stream in (sys.stdout, sys.stderr):
            try:
                stream.flush()
            except Exception:  # noqa: BLE001
                pass

    # ------------------------------------------------------------- getters
    def _get(self, vrs: List[int], kind: str, convert) -> List[Any]:
        out = []
        for vr in vrs:
            if kind == "Integer" and vr == STATUS_VR:
                out.append(self._take_status())
                continue
            var = self._by_vr.get(vr)
            if var is None or var.type != kind:
                self.report(Fmi2Status.error, f"fmi2Get{kind}: unknown {kind} value reference {vr}")
                out.append(convert(_DEFAULTS[kind]))
                continue
            try:
                out.append(convert(getattr(self, var.attr)))
            except Exception as exc:  # noqa: BLE001
                self._exception(f"fmi2Get{kind} {var.name!r}", exc)
                out.append(convert(_DEFAULTS[kind]))
        return out

    def _take_status(self) -> int:
        """The pending status (after reporting parked messages); clears it."""
        if getattr(_parked, "messages", None):
            for message in _drain_parked():  # refusals of the static state hooks: the instance is untouched
                self.report(Fmi2Status.error, message, keep_phase=True)
        cell = self._status_cell
        if cell is None:
            status = int(self._pending)
            self._pending = Fmi2Status.ok
        else:
            status, cell[0] = cell[0], 0
        return status

    def _clear_status(self) -> None:
        if self._status_cell is not None:
            self._status_cell[0] = 0
        self._pending = Fmi2Status.ok

    def _hand_out_status_cell(self) -> str:
        """The address of this instance's status cell, for the shim (only before initialisation, and only while
        no status is pending); from then on the pending status is kept in the cell."""
        if self._phase != "instantiated" or self._pending != Fmi2Status.ok:
            return ""
        self._status_cell = self._cell
        return str(self._cell.buffer_info()[0])

    def get_real(self, vrs):
        try:
            d, attrs = self.__dict__, self._get_attrs["Real"]
            return [float(d[attrs[vr]]) for vr in vrs]
        except Exception:  # noqa: BLE001 - unknown reference or bad value: the general path reports it
            return self._get(vrs, "Real", float)

    def get_integer(self, vrs):
        if len(vrs) == 1 and vrs[0] == STATUS_VR:  # the shim's status query after every call
            return [self._take_status()]
        try:
            d, attrs = self.__dict__, self._get_attrs["Integer"]
            return [int(d[attrs[vr]]) for vr in vrs]
        except Exception:  # noqa: BLE001
            return self._get(vrs, "Integer", int)

    def get_boolean(self, vrs):
        try:
            d, attrs = self.__dict__, self._get_attrs["Boolean"]
            return [bool(d[attrs[vr]]) for vr in vrs]
        except Exception:  # noqa: BLE001
            return self._get(vrs, "Boolean", bool)

    def get_string(self, vrs):
        if len(vrs) == 1 and vrs[0] == STATUS_CELL_VR:
            return [self._hand_out_status_cell()]
        return self._get(vrs, "String", str)

    # ------------------------------------------------------------- setters
    def _set(self, vrs: List[int], values: List[Any], kind: str) -> None:
        fn = f"fmi2Set{kind}"
        for vr, value in zip(vrs, values):
            if kind == "Integer" and vr == CONTROL_VR:
                if value == CONTROL_RELEASE:
                    self._release()
                continue
            var = self._by_vr.get(vr)
            if var is None or var.type != kind:
                self.report(Fmi2Status.error, f"{fn}: unknown {kind} value reference {vr}")
                continue
            rule = self._set_rule(var)
            if rule:
                self.report(Fmi2Status.error, f"{fn}: {var.causality} {var.name!r} rejected: {rule}")
                continue
            try:
                value = _TYPES[kind][1](value)
            except (TypeError, ValueError) as exc:
                self.report(Fmi2Status.error, f"{fn}: {var.name!r} = {value!r} rejected: {exc}")
                continue
            if kind == "Real":
                if not math.isfinite(value):
                    self.report(Fmi2Status.error,
                                f"{fn}: {var.causality} {var.name!r} = {value} rejected: value must be finite "
                                f"(NaN/inf not allowed); previous value {getattr(self, var.attr)!r} kept")
                    continue
                if var.causality == "input" and (
                        (var.min is not None and value < var.min) or (var.max is not None and value > var.max)):
                    self.report(Fmi2Status.error,
                                f"{fn}: input {var.name!r} = {value} rejected: outside [{var.min}, {var.max}]")
                    continue
            setattr(self, var.attr, value)

    def _set_rule(self, var: Var) -> Optional[str]:
        """Return why ``var`` may not be set now, or None."""
        if var.causality not in ("input", "parameter"):
            return "only inputs and parameters can be set"
        if var.causality == "parameter" and var.variability == "fixed" and self._phase not in (
                "instantiated", "initialization"):
            return "fixed parameters can only be set before fmi2ExitInitializationMode"
        return None

    def set_real(self, vrs, values):
        inputs, d = self._real_inputs, self.__dict__
        for vr, value in zip(vrs, values):
            spec = inputs.get(vr)
            if spec is not None and type(value) is float and math.isfinite(value):
                attr, lo, hi = spec
                if (lo is None or value >= lo) and (hi is None or value <= hi):
                    d[attr] = value
                    continue
            self._set([vr], [value], "Real")  # everything else, errors included, by the general rules

    def set_integer(self, vrs, values):
        self._set(vrs, values, "Integer")

    def set_boolean(self, vrs, values):
        self._set(vrs, values, "Boolean")

    def set_string(self, vrs, values):
        self._set(vrs, values, "String")

    # --------------------------------------------------------- FMU state
    # The state handle given to the host is the serialised blob itself (bytes, see ``fmu_src.fmi.state``): one
    # format for fmi2GetFMUstate and fmi2SerializeFMUstate, one strict check on every way back in.
    def _state_payload(self) -> Dict[str, Any]:
        """Everything that makes up the instance's state, as plain JSON data (see :mod:`.state`)."""
        return {
            "model": type(self).__name__,
            "guid": self._own_guid(),
            "phase": self._phase,
            "time": self._time,
            "start_time": self._start_time,
            "stop_time": self._stop_time,
            "variables": {v.name: _TYPES[v.type][1](getattr(self, v.attr)) for v in self.VARIABLES},
            "internal": state.plain(self.internal_state(), "internal_state()") if self._set_up else None,
        }

    def _own_guid(self) -> str:
        """The GUID of the modelDescription.xml beside ``resources`` ("" when there is none, e.g. at build time)."""
        if self._guid is None:
            self._guid = state.read_guid(self.resources)
        return self._guid

    def _get_fmu_state(self) -> Any:
        try:
            return state.encode(self._state_payload())
        except Exception as exc:  # noqa: BLE001
            self._exception("fmi2GetFMUstate", exc)
            return b""

    def _set_fmu_state(self, blob: Any) -> None:
        """Restore a state, all or nothing: the blob is decoded and checked (frame, checksum, model, GUID,
        every variable's type and range, the internal state against the live instance's own as a template)
        before it is applied, and a failure while applying rolls the instance back to where it was."""
        try:
            payload = state.decode(blob, type(self).__name__)
            problem = self._state_problem(payload)
        except state.StateError as exc:
            problem = str(exc)
        except Exception as exc:  # noqa: BLE001
            problem = f"{type(exc).__name__}: {exc}"
        if problem:
            self._refuse_state(problem)
            return
        try:
            saved = self._state_payload()
        except Exception:  # noqa: BLE001 - e.g. a step rejected for non-finite values left NaN inside
            saved = None  # nothing worth rolling back to: restoring a good state is how the instance recovers
        try:
            self._apply_state(payload)
            self._clear_status()
        except Exception as exc:  # noqa: BLE001
            message = f"{type(exc).__name__}: {exc}"
            try:
                if saved is None:
                    raise state.StateError("the instance's previous state was not valid either")
                self._apply_state(saved)
            except Exception as again:  # noqa: BLE001
                self.report(Fmi2Status.error, f"fmi2SetFMUstate: {message}; rolling back failed too: "
                                              f"{type(again).__name__}: {again}")
                return
            self._refuse_state(message)

    def _refuse_state(self, why: str) -> None:
        """Report a refused state as fmi2Error; the instance stays as it was, phase included (it keeps working)."""
        self.report(Fmi2Status.error, f"fmi2SetFMUstate: state refused, instance unchanged: {why}", keep_phase=True)

    def _state_problem(self, payload: Dict[str, Any]) -> Optional[str]:
        """Why ``payload`` (already decoded) cannot be this instance's state, or None."""
        if payload["guid"] != self._own_guid():
            return f"it belongs to the FMU with GUID {payload['guid']!r}, not {self._own_guid()!r}"
        if payload["phase"] not in _PHASES:
            return f"unknown phase {payload['phase']!r}"
        for key in ("time", "start_time", "stop_time"):
            value = payload[key]
            if value is None and key != "start_time":
                continue
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
                return f"{key} = {value!r} is not a finite number"
        if (payload["time"] is None) != (payload["internal"] is None):
            return "time and internal state must be given together"
        if payload["internal"] is not None and payload["phase"] in ("instantiated", "initialization"):
            return f"an internal state cannot belong to phase {payload['phase']!r}"
        variables = payload["variables"]
        if not isinstance(variables, dict) or set(variables) != set(self._table):
            return "the variables are not those of this model"
        for var in self.VARIABLES:
            problem = state.variable_problem(var, variables[var.name])
            if problem:
                return problem
        return None

    def _apply_state(self, payload: Dict[str, Any]) -> None:
        """Set variables, time and phase from a checked ``payload``, set up the run-time objects when the state
        has them (with the state's parameters, which must pass the model's checks) and restore them."""
        for var in self.VARIABLES:
            setattr(self, var.attr, _TYPES[var.type][1](payload["variables"][var.name]))
        self._time = None if payload["time"] is None else float(payload["time"])
        self._start_time = float(payload["start_time"])
        self._stop_time = None if payload["stop_time"] is None else float(payload["stop_time"])
        self._phase = payload["phase"] if payload["phase"] != "error" else "step"
        internal = payload["internal"]
        if internal is None:
            self._drop_runtime()
            return
        self._check_parameter_ranges()
        self.validate_parameters()
        if self._set_up and self._setup_parameters != self._parameter_values():
            self._drop_runtime()
        if not self._set_up:
            self._do_setup()
        template = state.plain(self.internal_state(), "internal_state()", finite=False)
        problem = state.shape_problem(internal, template, "internal")
        if problem:
            raise state.StateError(problem)
        self.restore_internal_state(internal)

    # pythonfmu calls these two on the *class*; a failure is parked in a thread-local and reported by the
    # status query that the shim makes right after the call, on the same thread.
    @staticmethod
    def _fmu_state_to_bytes(blob: Any) -> bytes:
        if isinstance(blob, bytes) and blob:
            return blob
        _park("fmi2SerializeFMUstate: not an FMU state of this product")
        return b""

    @classmethod
    def _fmu_state_from_bytes(cls, data: Any) -> bytes:
        """Check the frame, checksum and model name now; the rest is checked by fmi2SetFMUstate."""
        try:
            state.decode(data, cls.__name__)
            return bytes(data)
        except Exception as exc:  # noqa: BLE001
            _park(f"fmi2DeSerializeFMUstate: state refused: {exc}")
            return b""

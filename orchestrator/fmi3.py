"""An FMI 3.0 co-simulation FMU as a master's slave, on fmpy's ``FMU3Slave``.

The slave keeps the life cycle of :class:`~orchestrator.slaves.Slave` and maps it onto FMI 3.0's state
machine::

    setup            fmi3InstantiateCoSimulation, parameters (Instantiated), fmi3EnterInitializationMode
    exit_initialization
                     the bound clocked outputs read (Initialization Mode), fmi3ExitInitializationMode
    do_step(t, h)    [Event Mode at t] fmi3DoStep ... until t + h [Event Mode on the FMU's events]
    terminate, free  fmi3Terminate, fmi3FreeInstance

Plain co-simulation
    An FMU without clocks is instantiated with ``eventModeUsed = false``: FMI 3.0 then has the FMU
    handle its events inside ``fmi3DoStep``, and a step is one ``fmi3DoStep(t, h)``.

Clocks and Event Mode
    An FMU that declares clocks needs ``eventModeUsed = true`` (FMI 3.0, 2.3 "eventModeUsed"); this
    master drives input clocks whose timing the description gives, the periodic time-based clocks of
    ``intervalVariability = "constant"`` (its interval from ``intervalDecimal`` or ``intervalCounter``,
    else from ``fmi3GetIntervalDecimal`` in Initialization Mode); any other clock is refused at load time,
    naming it. Activation j of a clock is at ``start + shift + j * interval`` (computed so, never
    accumulated). A step from ``t`` first handles what falls on ``t``, in one Event Mode: the clocks that
    activate at ``t`` (``fmi3SetClock``), the clocked inputs the master set for this step, the clocked
    outputs read while their clocks are active, then ``fmi3UpdateDiscreteStates`` until no update is
    needed, ``fmi3EnterStepMode``. So a sampled controller whose clock activates at every
    communication point computes its outputs from the inputs of that point, as an FMI 2.0 controller
    does in its ``fmi2DoStep``. ``fmi3DoStep`` then runs to the next activation inside the step, where
    the same happens with the inputs held, and on to ``t + h``. An FMU's own events (``eventHandlingNeeded``
    from ``fmi3DoStep``, a ``nextEventTime`` from ``fmi3UpdateDiscreteStates``) are handled in an Event
    Mode at the time they are due (the step is cut there); activations at ``t + h`` wait for the next
    step, whose inputs they need. An FMU that asks to terminate (``terminateSimulation``) ends the run
    with an error naming the time.

Values
    Float64 is the master's Real, Int32 its Integer, Boolean its Boolean and an Enumeration (Int64) an
    Integer; they cross :meth:`set_inputs` / :meth:`get_outputs` as float64 arrays as for FMI 2.0. FMI 3.0
    forbids ``fmi3Get*`` after ``fmi3Set*`` in Step Mode without a ``fmi3DoStep`` between them, and a
    clocked variable can be read only while its clock is active: :meth:`get_outputs` therefore gives
    the outputs read last (after the last step, event or initialisation) when the inputs were set since
    in Step Mode, and the clocked outputs as read at their clock's last activation.

The fast paths of the FMI 2.0 slave (:meth:`FMUSlave.hot_calls`) are not offered: the master steps an
FMI 3.0 member with its generic stepper.

Model Exchange
    :class:`~orchestrator.model_exchange.FMI3ModelExchangeSlave` is this slave (variables, exchange,
    log, parameters, initialisation, FMU states, tear-down) with the master's integration on top; it
    replaces the interface's element (``_capabilities``), fmpy's class (``_fmpy_class``) and the
    instantiation (``_instantiate``).
"""

from __future__ import annotations

import contextlib
import ctypes
import math
import shutil
from collections import deque
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from .errors import FMULoadError, LogMessage, SlaveCallError
from .interface import ClockDeclaration, FMUInterface, typed_start
from .slaves import MAX_WARNINGS, FMUSlaveBase, StateCalls, Variable
from .system import Value

__all__ = ["EXCHANGED_TYPES", "MAX_EVENT_ITERATIONS", "FMI3Slave", "PeriodicClock"]

#: the master's type -> (FMI 3.0 type of the get/set functions, ctypes type of the values)
EXCHANGED_TYPES: Mapping[str, tuple[str, Any]] = {
    "Real": ("Float64", ctypes.c_double),
    "Integer": ("Int32", ctypes.c_int32),
    "Enumeration": ("Int64", ctypes.c_int64),
    "Boolean": ("Boolean", ctypes.c_bool),
}
#: the most fmi3UpdateDiscreteStates calls in one Event Mode (an FMU that always needs another update)
MAX_EVENT_ITERATIONS = 100
_FATAL = 4
#: FMI 3.0's FMU-state functions (:class:`FMI3Slave`)
FMI3_STATE_CALLS = StateCalls(
    get=("fmi3GetFMUState", "getFMUState"),
    set=("fmi3SetFMUState", "setFMUState"),
    free=("fmi3FreeFMUState", "freeFMUState"),
    serialize=("fmi3SerializeFMUState", "serializeFMUState"),
    deserialize=("fmi3DeserializeFMUState", "deserializeFMUState"),
)


@dataclass(frozen=True)
class PeriodicClock:
    """An input clock the master activates: activation j at ``start + shift + j * interval`` [s]."""

    name: str
    value_reference: int
    interval: float
    shift: float = 0.0

    def index_at(self, t: float, start: float, tol: float) -> int | None:
        """The activation at ``t`` (within ``tol`` [s]), or None."""
        j = round((t - start - self.shift) / self.interval)
        if j >= 0 and abs(self.time(j, start) - t) <= tol:
            return j
        return None

    def next_after(self, t: float, start: float, tol: float) -> float:
        """The first activation later than ``t + tol`` [s]."""
        j = max(0, math.floor((t - start - self.shift) / self.interval))
        while self.time(j, start) <= t + tol:
            j += 1
        return self.time(j, start)

    def time(self, j: int, start: float) -> float:
        """The time of activation ``j`` [s]."""
        return start + self.shift + j * self.interval


def _time_tolerance(t: float, scale: float) -> float:
    """Two times closer than this are one instant [s]: far below a step or an interval ``scale``, far
    above the rounding of ``t``."""
    return min(1e-9 * max(1.0, abs(t)), 1e-6 * scale)


class _Group:
    """The bound variables of one FMI 3.0 type: value references, a ctypes buffer, its numpy view."""

    def __init__(self, kind: str, positions: list[int], vrs: list[int]) -> None:
        self.kind = kind
        self.fmi_type, ctype = EXCHANGED_TYPES[kind]
        self.n = len(vrs)
        self.pos = np.array(positions, dtype=np.intp)
        self.vr = (ctypes.c_uint32 * self.n)(*vrs)
        self.buffer = (ctype * self.n)()
        self.view = np.ctypeslib.as_array(self.buffer)


def _groups(slave: FMI3Slave, names: Sequence[str], clocked: bool) -> list[_Group]:
    """The groups of the names that are (``clocked``) or are not clocked, by type; without Event Mode
    no variable counts as clocked (the FMU runs its clocks itself)."""
    by_kind: dict[str, tuple[list[int], list[int]]] = {}
    for pos, name in enumerate(names):
        if (slave.event_mode and bool(slave.clocks_of.get(name))) != clocked:
            continue
        var = slave.variables[name]
        entry = by_kind.setdefault(var.type, ([], []))
        entry[0].append(pos)
        entry[1].append(var.value_reference)
    return [_Group(kind, pos, vrs) for kind, (pos, vrs) in by_kind.items()]


class FMI3Slave(FMUSlaveBase):
    """An FMI 3.0 co-simulation FMU driven through fmpy (see the module docstring for the calls).

    Parameters
    ----------
    path
        The ``.fmu`` file.
    name
        Instance name.
    validate
        Run ``fmpy.validation.validate_fmu`` and refuse the FMU if it reports problems.
    logging_on
        Passed to ``fmi3InstantiateCoSimulation``.
    max_log
        Number of log messages kept (the most recent) in :attr:`log`.
    event_mode
        ``eventModeUsed``: None (default) uses Event Mode exactly when the FMU declares clocks; False
        steps a clocked FMU as plain co-simulation (FMI 3.0 requires Event Mode of an FMU with clocks;
        an FMU may still accept it), True uses Event Mode also without clocks (``hasEventMode``).

    Attributes
    ----------
    variables
        By name, as for FMI 2.0 (:class:`~orchestrator.slaves.Variable`); the Clock variables are not
        among them (the master activates clocks, it does not connect them) and are left out of the
        outputs' ``depends_on``.
    clocks_of
        Variable name -> the value references of its clocks (FMI 3.0's ``clocks``), for clocked variables.
    periodic_clocks
        The input clocks the slave activates (their intervals known once :meth:`setup` ran).
    event_mode
        Whether the instance runs with ``eventModeUsed = true``.

    Raises
    ------
    FMULoadError
        Not FMI 3.0, no co-simulation interface, validation problems (all listed), a variable without a
        value reference, Event Mode asked of an FMU without it, or a clock this master cannot activate.
    """

    def __init__(
        self,
        path: str | Path,
        name: str,
        *,
        validate: bool = True,
        logging_on: bool = True,
        max_log: int = 200,
        event_mode: bool | None = None,
        unpacked: str | Path | None = None,
    ) -> None:
        super().__init__(
            path, name, validate=validate, logging_on=logging_on, max_log=max_log, unpacked=unpacked
        )
        interface = self.interface
        self.event_mode = bool(interface.clocks) if event_mode is None else bool(event_mode)
        if self.event_mode and not self._element.has_event_mode:
            raise FMULoadError(
                f"{self.path}: Event Mode is needed (it declares clocks) but the FMU declares "
                'hasEventMode="false"; FMI 3.0 requires hasEventMode of an FMU with clocks'
            )
        self.periodic_clocks = _periodic_clocks(self.path, interface) if self.event_mode else ()
        self.variables = _variables(interface)
        self.clocks_of = {v.name: v.clocks for v in interface.variables.values() if v.clocks}
        self._callback: Any = None
        self._inputs: tuple[str, ...] = ()
        self._outputs: tuple[str, ...] = ()
        self._in: list[_Group] = []
        self._in_clocked: list[_Group] = []
        self._out: list[_Group] = []
        self._out_clocked: list[_Group] = []
        self._latest = np.zeros(0)  # the bound outputs as read last
        self._pending = np.zeros(0)  # the bound inputs as set last (the clocked ones wait for a tick)
        self._mode = "instantiated"  # instantiated, initialization, event, step, terminated
        self._set_since_step = False
        self._start = 0.0
        self._next_event: float | None = None  # a nextEventTime the FMU announced

    #: the functions of FMUSlaveBase's FMU-state methods (get_state ... restore_state)
    _state_calls = FMI3_STATE_CALLS

    def _capabilities(self, interface: FMUInterface) -> Any:
        """The FMU's element of the interface this slave runs; FMULoadError if it has none."""
        if not interface.fmi3 or interface.co_simulation is None:
            kinds = " and ".join(interface.kinds) or "no interface"
            hint = (
                " (the master integrates a model-exchange FMU itself: "
                "orchestrator.model_exchange.FMI3ModelExchangeSlave)"
                if interface.fmi3 and interface.model_exchange is not None
                else ""
            )
            raise FMULoadError(
                f"{self.path}: is an FMI {interface.fmi_version} FMU ({kinds}); this slave runs FMI 3.0 "
                f"co-simulation FMUs{hint}"
            )
        return interface.co_simulation

    def _fmpy_class(self) -> Any:
        """fmpy's class of an instance of this interface."""
        from fmpy.fmi3 import FMU3Slave

        return FMU3Slave

    def _instantiate(self) -> None:
        """fmi3InstantiateCoSimulation, with the log callback and ``eventModeUsed``."""
        self._checked(
            "fmi3InstantiateCoSimulation",
            self._fmu.instantiate,
            loggingOn=self._logging_on,
            eventModeUsed=self.event_mode,
            logMessage=self._callback,
        )

    def _tolerance(self) -> float | None:
        """The tolerance given to fmi3EnterInitializationMode (None: not defined)."""
        return None

    # -- set-up ---------------------------------------------------------------------------
    def bind(self, inputs: Sequence[str], outputs: Sequence[str]) -> None:
        for name in (*inputs, *outputs):
            var = self.variables[name]
            if var.type not in EXCHANGED_TYPES:
                raise FMULoadError(
                    f"{self.path}: {name} is a {var.type} variable; this master exchanges FMI 3.0 Float64, "
                    "Int32, Boolean and Enumeration variables"
                )
        self._inputs, self._outputs = tuple(inputs), tuple(outputs)
        self._in, self._in_clocked = _groups(self, inputs, False), _groups(self, inputs, True)
        self._out, self._out_clocked = _groups(self, outputs, False), _groups(self, outputs, True)
        self._latest = np.zeros(len(outputs))
        self._pending = np.zeros(len(inputs))

    def setup(self, start_time: float, stop_time: float, parameters: Mapping[str, Value]) -> None:
        from fmpy import extract

        if self._unpacked is None:
            self._unzip = Path(extract(str(self.path)))
        try:
            self._fmu = self._fmpy_class()(
                guid=self._guid,
                unzipDirectory=str(self._unzip or self._unpacked),
                modelIdentifier=self._model_identifier,
                instanceName=self.name,
            )
        except Exception as exc:  # fmpy: missing or unloadable shared library
            raise FMULoadError(f"{self.path}: {exc}") from exc
        self._callback = self._logger()
        self._instantiate()
        self._start = float(start_time)
        for name, value in parameters.items():
            self._set_parameter(name, value)
        self._checked(
            "fmi3EnterInitializationMode",
            self._fmu.enterInitializationMode,
            tolerance=self._tolerance(),
            startTime=start_time,
            stopTime=stop_time,
        )
        self._mode = "initialization"
        if any(c.interval <= 0.0 for c in self.periodic_clocks):  # declared without an interval
            self.periodic_clocks = tuple(self._clock_in_initialization(c) for c in self.periodic_clocks)

    def exit_initialization(self) -> None:
        errors_before = _count_errors(self.log)
        # clocked variables can be read in Initialization Mode whatever their clock: the values they
        # start with (afterwards only while their clock is active)
        self._read(self._out_clocked, "Initialization Mode")
        self._checked("fmi3ExitInitializationMode", self._fmu.exitInitializationMode)
        self._mode = "event" if self.event_mode else "step"
        self._set_since_step = False
        if _count_errors(self.log) > errors_before:
            raise SlaveCallError("fmi3ExitInitializationMode (error logged)", 3)

    # -- stepping ----------------------------------------------------------------------------
    def set_inputs(self, values: np.ndarray) -> None:
        self._pending[:] = values
        self._write(self._in, values)
        if self._mode == "initialization":  # every input may be set there, clocked or not
            self._write(self._in_clocked, values)
        self._set_since_step = True

    def get_outputs(self, out: np.ndarray) -> None:
        if not (self._mode == "step" and self._set_since_step):  # a get is allowed: read
            self._read(self._out, self._mode)
        out[:] = self._latest

    def do_step(self, t: float, h: float) -> None:
        end = t + h
        now = t
        if self.event_mode:
            ticking = self._ticking(now, h)
            if self._mode == "event" or ticking or self._event_due(now, h):
                self._event(now, ticking, h)
        while True:
            stop = self._next_stop(now, end, h)
            # a whole step is (t, h) as given: (t + h) - t need not be h in floating point
            size = h if now == t and stop == end else stop - now
            handled, terminate, _, reached = self._checked_step(now, size)
            if terminate:
                self._terminate_requested(reached)
            now = stop
            if self.event_mode and (handled or self._event_due(now, h)):
                # the FMU's event at the end of this part: handled now (its outputs are those after it)
                self._event(now, (), h)
            if abs(now - end) <= _time_tolerance(end, h):
                break
            if self.event_mode:
                ticking = self._ticking(now, h)
                if ticking:
                    self._event(now, ticking, h)
        self._set_since_step = False
        self._read(self._out, "Step Mode")

    # -- FMU state (FMUSlaveBase's, with FMI3_STATE_CALLS) ------------------------------
    def host_record(self) -> dict[str, Any]:
        """What this slave keeps beside the FMU's state (its mode, the next event time the FMU
        announced, the values it holds between calls): a snapshot keeps it with the state."""
        return {
            "mode": self._mode,
            "next_event": self._next_event,
            "set_since_step": self._set_since_step,
            "latest": self._latest.tolist(),
            "pending": self._pending.tolist(),
        }

    def restore_host_record(self, record: Mapping[str, Any]) -> None:
        """This slave's records as :meth:`host_record` gave them (after :meth:`restore_state`)."""
        self._mode = str(record["mode"])
        self._next_event = None if record["next_event"] is None else float(record["next_event"])
        self._set_since_step = bool(record["set_since_step"])
        self._latest[:] = record["latest"]
        self._pending[:] = record["pending"]

    def set_values(self, values: Mapping[str, Value]) -> None:
        """Set variables by name (tunable parameters and inputs, in Step Mode)."""
        for name, value in values.items():
            self._set_parameter(name, value)

    # -- tear-down -----------------------------------------------------------------------
    def terminate(self) -> None:
        if self._fmu is not None and not self._fatal:
            self._checked("fmi3Terminate", self._fmu.terminate)
            self._mode = "terminated"

    def free(self) -> None:
        try:
            if self._fmu is not None:
                fmu, self._fmu = self._fmu, None
                with contextlib.suppress(Exception):
                    fmu.freeInstance()  # fmi3FreeInstance, then the library is unloaded
        finally:
            if self._unzip is not None:
                shutil.rmtree(self._unzip, ignore_errors=True)
                self._unzip = None

    # -- the calls ------------------------------------------------------------------------
    def _set_parameter(self, name: str, value: Value) -> None:
        var = self.variables[name]
        fmi_type = "String" if var.type == "String" else EXCHANGED_TYPES.get(var.type, ("", None))[0]
        if not fmi_type:
            raise FMULoadError(
                f"{self.path}: parameter {name} is a {var.type} variable; this master sets FMI 3.0 Float64, "
                "Int32, Boolean, Enumeration and String parameters"
            )
        setter = getattr(self._fmu, f"set{fmi_type}")
        self._checked(f"fmi3Set{fmi_type} ({name})", setter, [var.value_reference], [value])

    def _write(self, groups: list[_Group], values: np.ndarray) -> None:
        for g in groups:
            v = values[g.pos]
            g.view[:] = v if g.kind == "Real" else np.rint(v) if g.kind != "Boolean" else v != 0.0
            self._checked(
                f"fmi3Set{g.fmi_type}",
                getattr(self._fmu, f"fmi3Set{g.fmi_type}"),
                self._fmu.component,
                g.vr,
                g.n,
                g.buffer,
                g.n,
            )

    def _read(self, groups: list[_Group], where: str) -> None:
        for g in groups:
            self._checked(
                f"fmi3Get{g.fmi_type} ({where})",
                getattr(self._fmu, f"fmi3Get{g.fmi_type}"),
                self._fmu.component,
                g.vr,
                g.n,
                g.buffer,
                g.n,
            )
            self._latest[g.pos] = g.view

    def _checked_step(self, t: float, h: float) -> tuple[bool, bool, bool, float]:
        from fmpy.fmi1 import FMICallException

        try:
            return self._fmu.doStep(t, h, noSetFMUStatePriorToCurrentPoint=True)
        except FMICallException as exc:
            self._fatal = exc.status >= _FATAL
            raise SlaveCallError("fmi3DoStep", exc.status) from exc

    def _terminate_requested(self, t: float) -> None:
        raise SlaveCallError(f"fmi3DoStep (the FMU asked to terminate the simulation at t = {t:.9g} s)", 3)

    # -- events and clocks ---------------------------------------------------------------
    def _ticking(self, t: float, h: float) -> tuple[PeriodicClock, ...]:
        """The clocks that activate at ``t``."""
        return tuple(
            c
            for c in self.periodic_clocks
            if c.index_at(t, self._start, _time_tolerance(t, min(h, c.interval))) is not None
        )

    def _event_due(self, t: float, h: float) -> bool:
        return self._next_event is not None and self._next_event <= t + _time_tolerance(t, h)

    def _next_stop(self, now: float, end: float, h: float) -> float:
        """Where the next part of a step from ``now`` ends: ``end``, or an activation or an announced
        event before it."""
        stop = end
        for c in self.periodic_clocks:
            stop = min(stop, c.next_after(now, self._start, _time_tolerance(now, min(h, c.interval))))
        if self._next_event is not None and self._next_event > now + _time_tolerance(now, h):
            stop = min(stop, self._next_event)
        return end if abs(stop - end) <= _time_tolerance(end, h) else stop

    def _event(self, t: float, ticking: tuple[PeriodicClock, ...], h: float) -> None:
        """One Event Mode at ``t``: the ``ticking`` clocks activated with their clocked inputs set and
        their clocked outputs read, the discrete states updated until no update is needed, Step Mode."""
        if self._mode == "step":
            self._checked("fmi3EnterEventMode", self._fmu.enterEventMode)
            self._mode = "event"
        if ticking:
            active = {c.value_reference for c in ticking}
            self._checked(
                "fmi3SetClock",
                self._fmu.setClock,
                [c.value_reference for c in ticking],
                [True] * len(ticking),
            )
            self._write(self._active(self._in_clocked, self._inputs, active), self._pending)
            self._read(self._active(self._out_clocked, self._outputs, active), "Event Mode")
        self._next_event = None
        for _ in range(MAX_EVENT_ITERATIONS):
            update, terminate, _, _, defined, next_time = self._checked(
                "fmi3UpdateDiscreteStates", self._fmu.updateDiscreteStates
            )
            if terminate:
                self._terminate_requested(t)
            if not update:
                break
        else:
            raise SlaveCallError(
                f"fmi3UpdateDiscreteStates (still discreteStatesNeedUpdate after {MAX_EVENT_ITERATIONS} "
                f"calls at t = {t:.9g} s)",
                3,
            )
        self._next_event = float(next_time) if defined else None
        # the non-clocked outputs after the event (allowed in Event Mode), then on to Step Mode
        self._read(self._out, "Event Mode")
        self._checked("fmi3EnterStepMode", self._fmu.enterStepMode)
        self._mode = "step"

    def _active(self, groups: list[_Group], names: tuple[str, ...], active: set[int]) -> list[_Group]:
        """The part of ``groups`` (clocked variables among ``names``) whose clocks are all ``active``."""
        found = []
        for g in groups:
            keep = [i for i, p in enumerate(g.pos) if set(self.clocks_of[names[p]]) <= active]
            if len(keep) == g.n:
                found.append(g)
            elif keep:
                part = _Group(g.kind, [int(g.pos[i]) for i in keep], [int(g.vr[i]) for i in keep])
                found.append(part)
        return found

    def _clock_in_initialization(self, clock: PeriodicClock) -> PeriodicClock:
        """The clock with its interval (and shift) asked of the FMU (Initialization Mode)."""
        if clock.interval > 0.0:
            return clock
        vr = (ctypes.c_uint32 * 1)(clock.value_reference)
        interval, qualifier = (ctypes.c_double * 1)(), (ctypes.c_int * 1)()
        shift = (ctypes.c_double * 1)()
        self._checked("fmi3GetIntervalDecimal", self._fmu.getIntervalDecimal, vr, interval, qualifier)
        self._checked("fmi3GetShiftDecimal", self._fmu.getShiftDecimal, vr, shift)
        if not (interval[0] > 0.0 and math.isfinite(interval[0])):
            raise SlaveCallError(
                f"fmi3GetIntervalDecimal (clock {clock.name}: interval {interval[0]!r} s, expected > 0)", 3
            )
        return PeriodicClock(clock.name, clock.value_reference, float(interval[0]), float(shift[0]))

    def _logger(self) -> Any:
        """The log callback (fmpy's ``FMU3Slave.instantiate`` wraps it as ``fmi3LogMessageCallback``
        and keeps the wrapper; this object keeps the function)."""

        def logger(env: Any, status: int, category: bytes, message: bytes) -> None:
            with contextlib.suppress(Exception):  # never let an exception cross the C boundary
                entry = LogMessage.of_code(
                    self.name,
                    status,
                    (category or b"").decode(errors="replace"),
                    (message or b"").decode(errors="replace").rstrip(),
                )
                self.log.append(entry)
                if status >= 1:  # warning, discard, error, fatal
                    if len(self.warnings) < MAX_WARNINGS:
                        self.warnings.append(entry)
                    else:
                        self.warnings_dropped += 1

        return logger


def _count_errors(log: Sequence[LogMessage] | deque[LogMessage]) -> int:
    return sum(1 for m in log if m.status in ("ERROR", "FATAL"))


def _variables(interface: FMUInterface) -> dict[str, Variable]:
    """The slave's variables: every one but the Clocks, the clocks left out of the dependencies."""
    clock_names = set(interface.clocks) | {v.name for v in interface.variables.values() if v.type == "Clock"}
    deps = {
        u.name: None if u.dependencies is None else tuple(d for d in u.dependencies if d not in clock_names)
        for u in interface.outputs
    }
    base_units = {name: base.as_tuple() for name, base in interface.base_units.items()}
    found = {}
    for v in interface.variables.values():
        if v.name in clock_names:
            continue
        unit = interface.declared(v, "unit") if v.type == "Real" else None
        start = typed_start(v.start, v.type) if v.type in (*EXCHANGED_TYPES, "String") else v.start
        found[v.name] = Variable(
            v.name,
            int(v.value_reference or 0),
            v.causality,
            v.variability,
            v.type,
            unit,
            start,
            v.description,
            deps.get(v.name),
            base_units.get(unit) if unit else None,
        )
    return found


def _periodic_clocks(path: Path, interface: FMUInterface) -> tuple[PeriodicClock, ...]:
    """The input clocks of ``interface`` as :class:`PeriodicClock` (interval 0: to be asked of the
    FMU); any other clock refused."""
    refused = [c for c in interface.clocks.values() if not _drivable(c)]
    if refused:
        listed = ", ".join(
            f"{c.name} ({c.causality}, intervalVariability={c.interval_variability})" for c in refused
        )
        raise FMULoadError(
            f"{path}: declares clock(s) this master cannot activate: {listed}; it activates input clocks "
            'of intervalVariability="constant" (periodic, time-based) only'
        )
    return tuple(
        PeriodicClock(c.name, c.value_reference, c.interval if c.interval is not None else 0.0, c.shift)
        for c in interface.clocks.values()
    )


def _drivable(clock: ClockDeclaration) -> bool:
    return clock.causality == "input" and clock.interval_variability == "constant"

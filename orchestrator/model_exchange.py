"""A model-exchange FMU as a slave of the co-simulation master: the master integrates it itself.

:class:`ModelExchange` holds the integration, the same for both FMI versions; a slave of one version is
it over that version's slave, whose variables, exchange, log and life cycle it keeps:
:class:`ModelExchangeSlave` over :class:`~orchestrator.slaves.FMUSlave` (FMI 2.0, fmpy's
``FMU2Model``), :class:`FMI3ModelExchangeSlave` over :class:`~orchestrator.fmi3.FMI3Slave` (FMI 3.0,
fmpy's ``FMU3Model``). The FMI functions the integration calls differ between the versions in their
prefix and in two names, given by :class:`MECalls` (``fmi2GetDerivatives`` / ``fmi3GetContinuousState
Derivatives``, ``fmi2NewDiscreteStates`` / ``fmi3UpdateDiscreteStates``); their arguments and results are
the same. To the master the slave looks like a co-simulation slave: ``do_step(t, h)`` carries it from
communication point ``t`` to ``t + h`` with its inputs held, and its outputs are read at ``t + h``.
Inside, it follows FMI 2.0 section 3.2.3 and FMI 3.0 section 3.2 (the call order of fmpy's own
``simulateME``):

* ``setup``: instantiate (FMI 3.0: fmi3InstantiateModelExchange), the parameters, enter
  initialisation mode (FMI 2.0 after fmi2SetupExperiment; the solver's ``rtol`` is the tolerance given);
* ``exit_initialization``: exit initialisation mode (both versions are then in event mode), the event
  iteration (fmi2NewDiscreteStates / fmi3UpdateDiscreteStates until no update is needed), enter
  continuous-time mode;
* ``do_step(t, h)``: the states read from the FMU (GetContinuousStates: an FMU state set since the
  last step is followed), integrated over ``[t, t + h]`` by the component's integrator
  (:mod:`orchestrator.integrators`) through SetTime, SetContinuousStates and the derivatives, the
  accepted states set, CompletedIntegratorStep; then an event, if there is one (the FMU asks for it, an
  event indicator crossed zero, a time event is due), handled in event mode. A state event located by
  the integrator inside the step, or a time event there, ends a segment of the step; the rest of the
  step is integrated after the event.

Inputs change at communication points only, so the right-hand side is smooth within a step; a
multistep integrator is restarted when the inputs or the states changed. Discrete inputs are set in
event mode (FMI 2.0 and 3.0 allow setting them nowhere else), followed by an event iteration. Both
versions signal a state event by the same rule: an event indicator's domain ``z > 0`` changed.

The outputs are sampled at communication points: read once after initialisation and once at the end of
each step, with the inputs held over that step, and ``get_outputs`` returns that sample, as a
co-simulation FMU computes its outputs in its DoStep. Inputs set between two steps (the master's last
pass of the initialisation) take effect in the next step, not in the outputs already sampled; so a
model-exchange slave and a co-simulation FMU of the same model give the same rows.

:func:`run_as` chooses the interface of a component: the description's ``interface``, else
co-simulation when the FMU offers it, else model exchange; :func:`make_slave` makes the slave.
"""

from __future__ import annotations

import ctypes
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from .errors import FMULoadError, OrchestratorError, SlaveCallError, SystemDescriptionError
from .fmi3 import FMI3Slave
from .integrators import Integrator, make_integrator
from .interface import FMUInterface, fmu_interface
from .loader import FMI_VERSIONS, fmu_slave
from .slaves import FMUSlave, bare_function
from .system import Component, Solver, Value

__all__ = [
    "FMI2_CALLS",
    "FMI3_CALLS",
    "ME_HOT_FUNCTIONS",
    "FMI3ModelExchangeSlave",
    "MECalls",
    "ModelExchange",
    "ModelExchangeSlave",
    "TerminateSimulationError",
    "make_slave",
    "run_as",
]

#: the bare FMI functions of a model-exchange slave's exchange (no fmi2DoStep)
ME_HOT_FUNCTIONS = tuple(
    f"fmi2{op}{kind}" for kind in ("Real", "Integer", "Boolean") for op in ("Get", "Set")
)
_OK_OR_WARNING = 1
#: the most event iterations (NewDiscreteStates / UpdateDiscreteStates calls) at one event, and the
#: most events in one communication step, before the slave gives up
MAX_EVENT_ITERATIONS = 1000
#: a time event this close to the end of a step (relative to max(1, |t|)) falls on its end
TIME_EVENT_RTOL = 1e-12


@dataclass(frozen=True)
class MECalls:
    """What the integration's FMI calls are called in one FMI version (their arguments and results are
    the same in both).

    Attributes
    ----------
    version
        ``fmiVersion``: ``"2.0"`` or ``"3.0"``.
    prefix
        Of every C function: ``"fmi2"``, ``"fmi3"``.
    derivatives
        The derivatives' function, without the prefix.
    update
        The event iteration's function, without the prefix (fmpy's method: the same, lower-case first).
    needed
        Its result that asks for another call.
    """

    version: str
    prefix: str
    derivatives: str
    update: str
    needed: str

    def name(self, function: str) -> str:
        """The C name of ``function`` (without prefix, e.g. ``"EnterEventMode"``)."""
        return self.prefix + function

    @property
    def update_method(self) -> str:
        """fmpy's method of the event iteration's function."""
        return self.update[0].lower() + self.update[1:]


FMI2_CALLS = MECalls("2.0", "fmi2", "GetDerivatives", "NewDiscreteStates", "newDiscreteStatesNeeded")
FMI3_CALLS = MECalls(
    "3.0", "fmi3", "GetContinuousStateDerivatives", "UpdateDiscreteStates", "discreteStatesNeedUpdate"
)


class TerminateSimulationError(OrchestratorError):
    """A model-exchange FMU asked to end the simulation (``terminateSimulation``): the run cannot go on."""


class _Continuous:
    """The FMU's right-hand side for an integrator (:class:`~orchestrator.integrators.ContinuousModel`):
    bare calls on the component, a status above warning raised as :class:`SlaveCallError`."""

    def __init__(self, fmu: Any, nx: int, nz: int, calls: MECalls) -> None:
        pointer, size = ctypes.c_void_p, ctypes.c_size_t
        self.nx, self.nz = nx, nz
        self.component = fmu.component
        self._names = {
            key: calls.name(function)
            for key, function in (
                ("time", "SetTime"),
                ("set", "SetContinuousStates"),
                ("get", "GetContinuousStates"),
                ("dx", calls.derivatives),
                ("z", "GetEventIndicators"),
            )
        }
        names = self._names
        self._set_time = bare_function(fmu, names["time"], pointer, ctypes.c_double)
        self._set_states = bare_function(fmu, names["set"], pointer, pointer, size)
        self._get_states = bare_function(fmu, names["get"], pointer, pointer, size)
        self._get_derivatives = bare_function(fmu, names["dx"], pointer, pointer, size)
        self._get_indicators = bare_function(fmu, names["z"], pointer, pointer, size)

    def _ok(self, call: str, status: int) -> None:
        if status > _OK_OR_WARNING:
            raise SlaveCallError(self._names[call], status)

    def set_time(self, t: float) -> None:
        self._ok("time", self._set_time(self.component, t))

    def set_states(self, x: int) -> None:
        self._ok("set", self._set_states(self.component, x, self.nx))

    def get_states(self, x: int) -> None:
        self._ok("get", self._get_states(self.component, x, self.nx))

    def indicators(self, z: int) -> None:
        self._ok("z", self._get_indicators(self.component, z, self.nz))

    def derivatives(self, t: float, x: int, dx: int) -> None:
        c = self.component
        self._ok("time", self._set_time(c, t))
        self._ok("set", self._set_states(c, x, self.nx))
        self._ok("dx", self._get_derivatives(c, dx, self.nx))

    def event_indicators(self, t: float, x: int, z: int) -> None:
        c = self.component
        self._ok("time", self._set_time(c, t))
        self._ok("set", self._set_states(c, x, self.nx))
        self._ok("z", self._get_indicators(c, z, self.nz))


class ModelExchange:
    """The integration of a model-exchange FMU between communication points (see the module
    docstring), over the slave of an FMI version: the first base after it in a class's bases.

    The slave of the version gives the FMU (``_fmu``, fmpy's model class from ``_fmpy_class``), its
    checked calls (``_checked``), its life cycle (``setup``, ``exit_initialization``, ``set_state``,
    ``free``) and the exchange of the bound variables (``_write_inputs``, ``_read_outputs``); a
    subclass names the version's calls (``_calls``).

    Parameters
    ----------
    path, name, validate, logging_on, max_log
        As for the slave of the version.
    solver
        How the states are integrated; None: the default :class:`~orchestrator.system.Solver` (CVODE).

    Raises
    ------
    FMULoadError
        Not of the FMI version, no model-exchange interface, or validation problems (all listed).
    """

    kind = "model-exchange"
    #: the FMI calls of the version (set by each subclass)
    _calls: MECalls
    # given by the slave of the version
    name: str
    path: Path
    interface: FMUInterface
    _fmu: Any
    _fatal: bool

    def __init__(
        self,
        path: str | Path,
        name: str,
        *,
        solver: Solver | None = None,
        validate: bool = True,
        logging_on: bool = True,
        max_log: int = 200,
    ) -> None:
        super().__init__(path, name, validate=validate, logging_on=logging_on, max_log=max_log)  # type: ignore[call-arg]
        self.solver = Solver() if solver is None else solver
        self.nx = len(self.interface.derivatives)
        self.nz = self.interface.event_indicators
        self._x = np.zeros(self.nx)  # the states, as the integrator carries them
        self._x_end = np.full(self.nx, np.nan)  # the states the last step ended with
        self._z = np.zeros(max(self.nz, 1))
        self._z_start = np.zeros(max(self.nz, 1))
        self._inputs = np.zeros(0)  # the inputs as last set
        self._outputs = np.zeros(0)  # the outputs sampled at the last communication point
        self._sampled = False
        self._restart = True
        self._next_event = math.inf  # the time of the next time event [s]
        self._model: _Continuous | None = None
        self._integrator: Integrator | None = None
        self._discrete_inputs = False
        self._continuous_mode = False

    def _capabilities(self, interface: FMUInterface) -> Any:
        if interface.fmi_version != self._calls.version or interface.model_exchange is None:
            kinds = " and ".join(interface.kinds) or "no interface"
            raise FMULoadError(
                f"{self.path}: is an FMI {interface.fmi_version} FMU ({kinds}); it has no FMI "
                f"{self._calls.version} model-exchange interface to integrate"
            )
        return interface.model_exchange

    def _tolerance(self) -> float | None:
        return None if self.solver.fixed_step else self.solver.relative_tolerance

    def _write_inputs(self, values: np.ndarray) -> None:
        """Set the bound inputs (``values`` in the order given to ``bind``)."""
        raise NotImplementedError

    def _read_outputs(self, out: np.ndarray) -> None:
        """Get the bound outputs into ``out`` (in the order given to ``bind``)."""
        raise NotImplementedError

    def _fmi(self, function: str, method: Any, *args: Any) -> Any:
        """The FMI ``function`` (without prefix) through fmpy's ``method``, checked."""
        return self._checked(self._calls.name(function), method, *args)

    # -- set-up ---------------------------------------------------------------------------
    def bind(self, inputs: Sequence[str], outputs: Sequence[str]) -> None:
        super().bind(inputs, outputs)  # type: ignore[misc]
        variables = self.variables  # type: ignore[attr-defined]
        self._discrete_inputs = any(variables[n].variability == "discrete" for n in inputs)
        self._inputs = np.full(len(inputs), np.nan)
        self._outputs = np.zeros(len(outputs))
        self._sampled = False
        # not the version's own methods (see set_inputs and get_outputs)
        self.set_inputs = self._set_inputs
        self.get_outputs = self._get_outputs

    def setup(self, start_time: float, stop_time: float, parameters: Mapping[str, Value]) -> None:
        super().setup(start_time, stop_time, parameters)  # type: ignore[misc]
        self._model = _Continuous(self._fmu, self.nx, self.nz, self._calls)
        self._continuous_mode = False
        self._restart = True

    def exit_initialization(self) -> None:
        super().exit_initialization()  # type: ignore[misc]
        self._event_iteration()
        self._fmi("EnterContinuousTimeMode", self._fmu.enterContinuousTimeMode)
        self._continuous_mode = True
        nominals = np.ones(self.nx)
        if self.nx:
            self._fmi(
                "GetNominalsOfContinuousStates",
                self._fmu.getNominalsOfContinuousStates,
                nominals.ctypes.data_as(ctypes.POINTER(ctypes.c_double)),
                self.nx,
            )
            self._integrator = make_integrator(self.solver, self.nx, self.nz, nominals.tolist())
        self._restart = True
        self._sample()

    def _sample(self) -> None:
        """Read the outputs at the FMU's current time, states and inputs: the communication point's."""
        self._read_outputs(self._outputs)
        self._sampled = True

    def _get_outputs(self, out: np.ndarray) -> None:
        if not self._sampled:  # initialisation mode: what the FMU says now
            self._read_outputs(out)
            return
        out[:] = self._outputs

    def _set_inputs(self, values: np.ndarray) -> None:
        if np.array_equal(values, self._inputs):  # NaN never equals: set at least once
            self._write_inputs(values)
            return
        self._inputs[:] = values
        self._restart = True
        if self._discrete_inputs and self._continuous_mode:
            self._fmi("EnterEventMode", self._fmu.enterEventMode)
            self._write_inputs(values)
            self._event_iteration()
            self._fmi("EnterContinuousTimeMode", self._fmu.enterContinuousTimeMode)
        else:
            self._write_inputs(values)

    # -- events ---------------------------------------------------------------------------
    def _event_iteration(self) -> bool:
        """The event iteration (NewDiscreteStates / UpdateDiscreteStates until no update is needed);
        whether the continuous states changed. A request to end the simulation raises
        :class:`TerminateSimulationError`."""
        calls = self._calls
        update = getattr(self._fmu, calls.update_method)
        changed = False
        for _ in range(MAX_EVENT_ITERATIONS):
            needed, terminate, nominals_changed, values_changed, timed, time = self._fmi(calls.update, update)
            changed = changed or values_changed or nominals_changed
            if terminate:
                raise TerminateSimulationError(
                    f"{self.name}: the FMU asked to end the simulation (terminateSimulation)"
                )
            if not needed:
                self._next_event = time if timed else math.inf
                return changed
        raise TerminateSimulationError(
            f"{self.name}: the event iteration did not end after {MAX_EVENT_ITERATIONS} calls of "
            f"{calls.name(calls.update)} ({calls.needed} stays true)"
        )

    def _handle_event(self) -> None:
        """An event at the FMU's current time: event mode, the event iteration, continuous-time mode."""
        self._continuous_mode = False
        self._fmi("EnterEventMode", self._fmu.enterEventMode)
        self._event_iteration()
        self._fmi("EnterContinuousTimeMode", self._fmu.enterContinuousTimeMode)
        self._continuous_mode = True

    def _crossed(self) -> bool:
        """Whether an event indicator changed sign since the start of the step (integrators that do
        not locate the crossings); FMI 2.0 and 3.0: an event where ``z > 0`` changes."""
        if not self.nz:
            return False
        self._model.indicators(int(self._z.ctypes.data))  # type: ignore[union-attr]
        return bool(np.any((self._z > 0.0) != (self._z_start > 0.0)))

    # -- stepping -------------------------------------------------------------------------
    def hot_calls(self, inputs: np.ndarray, outputs: np.ndarray) -> None:
        """None: a step is the integration of the states, not one bare call (the generic stepper
        steps a run with a model-exchange member)."""
        return None

    def do_step(self, t: float, h: float) -> None:
        try:
            self._step(t, h)
        except SlaveCallError as exc:
            self._fatal = self._fatal or exc.status >= 4
            raise

    def _step(self, t: float, h: float) -> None:
        model, x = self._model, self._x
        px = int(x.ctypes.data)
        model.get_states(px)  # type: ignore[union-attr]  # set up before any step
        restart = self._restart or not np.array_equal(x, self._x_end)
        locates = self._integrator is None or self._integrator.locates_events
        if self.nz and not locates:
            model.set_time(t)  # type: ignore[union-attr]
            model.indicators(int(self._z_start.ctypes.data))  # type: ignore[union-attr]
        end = t + h
        time = t
        for _ in range(MAX_EVENT_ITERATIONS):
            span = h if time == t else end - time  # the first segment exactly h: the sub-steps' rule
            tolerance = TIME_EVENT_RTOL * max(1.0, abs(end))
            timed = self._next_event <= end + tolerance  # a time event in this step
            final = not timed or self._next_event >= end - tolerance  # ... at its end
            if not final:
                span = max(self._next_event - time, 0.0)
            if span > 0.0 and self._integrator is not None:
                reached = self._integrator.advance(model, time, span, x, restart)  # type: ignore[arg-type]
                located = reached.event
                time = reached.t if located else time + span
            else:  # no continuous states, or a time event due now
                located, time = False, time + span
            if located:  # a state event before the time event, or before the end
                timed = final = False
            restart = False
            model.set_time(end if final else time)  # type: ignore[union-attr]
            if self.nx:
                model.set_states(px)  # type: ignore[union-attr]  # the accepted states, not a stage's
            enter, terminate = self._fmi("CompletedIntegratorStep", self._fmu.completedIntegratorStep, True)
            if terminate:
                raise TerminateSimulationError(
                    f"{self.name}: the FMU asked to end the simulation at t = {time:.9g} s "
                    "(terminateSimulation)"
                )
            if enter or located or timed or (not locates and self._crossed()):
                self._handle_event()
                if self.nx:
                    model.get_states(px)  # type: ignore[union-attr]  # the event may have reset them
                restart = True
            if final:
                break
        else:
            raise TerminateSimulationError(
                f"{self.name}: more than {MAX_EVENT_ITERATIONS} events in the step [{t:.9g}, {end:.9g}] s"
            )
        self._x_end[:] = x
        self._restart = restart
        self._sample()

    # -- FMU state -----------------------------------------------------------------------
    def set_state(self, state: Any) -> None:
        super().set_state(state)  # type: ignore[misc]
        self._restart = True  # the integrator's history belongs to another state
        if self._sampled:
            self._sample()

    def host_record(self) -> dict[str, Any]:
        """What this slave keeps beside the FMU's state at a communication point (a snapshot keeps it
        with the state, :mod:`orchestrator.snapshot`): the inputs as last set (a change restarts the
        integrator), the states the last step ended with, whether the next step restarts the
        integrator, the next time event the FMU announced, the outputs sampled at the point; and the
        record of the slave of the FMI version, if it keeps one. Floats are written as ``float.hex``
        (exact, NaN and infinity included).

        The integrators keep nothing else between steps, except CVODE's history (its step size, order
        and Nordsieck array) over steps whose inputs and states did not change, which fmpy does not
        give access to: a run continued from the record restarts CVODE at its first step."""
        base = getattr(super(), "host_record", None)
        record = dict(base()) if base is not None else {}
        record["model_exchange"] = {
            "method": self.solver.method,
            "inputs": _hex(self._inputs),
            "x_end": _hex(self._x_end),
            "outputs": _hex(self._outputs),
            "sampled": self._sampled,
            "restart": self._restart,
            "next_event": float.hex(float(self._next_event)),
            "continuous_mode": self._continuous_mode,
        }
        return record

    def restore_host_record(self, record: Mapping[str, Any]) -> None:
        """This slave's records as :meth:`host_record` gave them (after ``restore_state``).

        Raises
        ------
        OrchestratorError
            A record of another solver, or of other numbers of inputs, states or outputs.
        """
        base = getattr(super(), "restore_host_record", None)
        if base is not None:
            base({k: v for k, v in record.items() if k != "model_exchange"})
        me = record.get("model_exchange")
        if not isinstance(me, Mapping):
            raise OrchestratorError(f"{self.name}: the snapshot has no record of its model-exchange slave")
        if me.get("method") != self.solver.method:
            raise OrchestratorError(
                f"{self.name}: the snapshot was taken with solver {me.get('method')!r}, this run "
                f"integrates with {self.solver.method!r}"
            )
        for key, array in (("inputs", self._inputs), ("x_end", self._x_end), ("outputs", self._outputs)):
            values = [float.fromhex(v) for v in me[key]]
            if len(values) != array.size:
                raise OrchestratorError(
                    f"{self.name}: the snapshot's {key} has {len(values)} values, this slave {array.size}"
                )
            array[:] = values
        self._sampled = bool(me["sampled"])
        self._restart = bool(me["restart"])
        self._next_event = float.fromhex(me["next_event"])
        self._continuous_mode = bool(me["continuous_mode"])

    # -- tear-down -----------------------------------------------------------------------
    def free(self) -> None:
        if self._integrator is not None:
            self._integrator.close()
            self._integrator = None
        self._model = None
        super().free()  # type: ignore[misc]


class ModelExchangeSlave(ModelExchange, FMUSlave):
    """An FMI 2.0 model-exchange FMU, integrated by the master between communication points (fmpy's
    ``FMU2Model``; see :class:`ModelExchange` for the parameters)."""

    _calls = FMI2_CALLS
    _hot_functions = ME_HOT_FUNCTIONS

    def _fmpy_class(self) -> Any:
        from fmpy.fmi2 import FMU2Model

        return FMU2Model

    def _write_inputs(self, values: np.ndarray) -> None:
        self._in.write(values)

    def _read_outputs(self, out: np.ndarray) -> None:
        self._out.read(out)


class FMI3ModelExchangeSlave(ModelExchange, FMI3Slave):
    """An FMI 3.0 model-exchange FMU, integrated by the master between communication points (fmpy's
    ``FMU3Model``; see :class:`ModelExchange` for the parameters). An FMU that declares clocks is
    refused (this master activates clocks of co-simulation FMUs only)."""

    _calls = FMI3_CALLS

    def _capabilities(self, interface: FMUInterface) -> Any:
        capabilities = super()._capabilities(interface)
        if interface.clocks:
            raise FMULoadError(
                f"{self.path}: declares clock(s) ({', '.join(interface.clocks)}); the master integrates "
                "FMI 3.0 model-exchange FMUs without clocks"
            )
        return capabilities

    def _fmpy_class(self) -> Any:
        from fmpy.fmi3 import FMU3Model

        return FMU3Model

    def _instantiate(self) -> None:
        self._checked(
            "fmi3InstantiateModelExchange",
            self._fmu.instantiate,
            loggingOn=self._logging_on,
            logMessage=self._callback,
        )

    def _write_inputs(self, values: np.ndarray) -> None:
        self._write(self._in, values)

    def _read_outputs(self, out: np.ndarray) -> None:
        self._read(self._out, "Model Exchange")
        out[:] = self._latest


def _hex(values: np.ndarray) -> list[str]:
    """Each float as ``float.hex``: exact, and NaN and infinity in JSON."""
    return [float.hex(float(v)) for v in values]


def run_as(component: Component, interface: FMUInterface) -> str:
    """How ``component`` runs: ``"co-simulation"`` or ``"model-exchange"`` (see the module docstring).

    Raises
    ------
    SystemDescriptionError
        The interface asked for is not the FMU's, or a solver is given for a co-simulation run.
    """
    key = f"components.{component.name}"
    offered = {"co-simulation": interface.co_simulation, "model-exchange": interface.model_exchange}
    if interface.fmi_version not in FMI_VERSIONS:
        chosen = component.interface or "co-simulation"  # the slave names the version
    elif component.interface is not None:
        chosen = component.interface
        if offered[chosen] is None:
            has = " and ".join(interface.kinds) or "no interface"
            raise SystemDescriptionError(
                f'{key}.interface = "{chosen}", but {component.fmu} has no {chosen.replace("-", " ")} '
                f"interface (it has {has})"
            )
    else:
        chosen = "co-simulation" if interface.co_simulation is not None else "model-exchange"
    if chosen == "co-simulation" and component.solver is not None:
        raise SystemDescriptionError(
            f"{key}.solver is given, but {component.name} runs as co-simulation (the FMU integrates "
            f'itself); set {key}.interface = "model-exchange" to have the master integrate it'
        )
    return chosen


def make_slave(component: Component, *, validate: bool = True) -> FMUSlave | FMI3Slave:
    """The slave of a component with an FMU: the model-exchange slave of its FMI version
    (:class:`ModelExchangeSlave`, :class:`FMI3ModelExchangeSlave`), or its co-simulation slave
    (:func:`~orchestrator.loader.fmu_slave`)."""
    path = Path(component.fmu)  # type: ignore[arg-type]  # the caller checked it is set
    interface = fmu_interface(path)
    if run_as(component, interface) == "model-exchange":
        kind = FMI3ModelExchangeSlave if interface.fmi3 else ModelExchangeSlave
        return kind(path, component.name, solver=component.solver, validate=validate)
    return fmu_slave(path, component.name, validate=validate)

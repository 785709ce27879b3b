"""A model-exchange FMU as a slave of the co-simulation master: the master integrates it itself.

:class:`ModelExchangeSlave` is an :class:`~orchestrator.slaves.FMUSlave` (the same variables, exchange
channels, log and life cycle) instantiated as FMI 2.0 Model Exchange (fmpy's ``FMU2Model``). To the
master it looks like a co-simulation slave: ``do_step(t, h)`` carries it from communication point ``t``
to ``t + h`` with its inputs held, and its outputs are read at ``t + h``. Inside, it follows FMI 2.0
section 3.2.3:

* ``exit_initialization``: fmi2ExitInitializationMode, the event iteration (fmi2NewDiscreteStates until
  no new discrete states are needed), fmi2EnterContinuousTimeMode;
* ``do_step(t, h)``: the states read from the FMU (fmi2GetContinuousStates: an FMU state set since the
  last step is followed), integrated over ``[t, t + h]`` by the component's integrator
  (:mod:`orchestrator.integrators`) through fmi2SetTime, fmi2SetContinuousStates and
  fmi2GetDerivatives, the accepted states set, fmi2CompletedIntegratorStep; then an event, if there is
  one (the FMU asks for it, an event indicator crossed zero, a time event is due), handled in event
  mode. A state event located by the integrator inside the step, or a time event there, ends a segment
  of the step; the rest of the step is integrated after the event.

Inputs change at communication points only, so the right-hand side is smooth within a step; a
multistep integrator is restarted when the inputs or the states changed. Discrete inputs are set in
event mode (FMI 2.0 allows setting them nowhere else), followed by an event iteration.

The outputs are sampled at communication points: read once after initialisation and once at the end of
each step, with the inputs held over that step, and ``get_outputs`` returns that sample, as a
co-simulation FMU computes its outputs in fmi2DoStep. Inputs set between two steps (the master's last
pass of the initialisation) take effect in the next step, not in the outputs already sampled; so a
model-exchange slave and a co-simulation FMU of the same model give the same rows.

:func:`run_as` chooses the interface of a component: the description's ``interface``, else
co-simulation when the FMU offers it, else model exchange; :func:`make_slave` makes the slave.
"""

from __future__ import annotations

import ctypes
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from .errors import FMULoadError, OrchestratorError, SlaveCallError, SystemDescriptionError
from .fmi3 import FMI3Slave
from .integrators import Integrator, make_integrator
from .interface import FMUInterface, fmu_interface
from .loader import fmu_slave
from .slaves import FMUSlave, bare_function
from .system import Component, Solver, Value

__all__ = ["ME_HOT_FUNCTIONS", "ModelExchangeSlave", "TerminateSimulationError", "make_slave", "run_as"]

#: the bare FMI functions of a model-exchange slave's exchange (no fmi2DoStep)
ME_HOT_FUNCTIONS = tuple(
    f"fmi2{op}{kind}" for kind in ("Real", "Integer", "Boolean") for op in ("Get", "Set")
)
_OK_OR_WARNING = 1
#: the most event iterations (fmi2NewDiscreteStates calls) at one event, and the most events in one
#: communication step, before the slave gives up
MAX_EVENT_ITERATIONS = 1000
#: a time event this close to the end of a step (relative to max(1, |t|)) falls on its end
TIME_EVENT_RTOL = 1e-12


class TerminateSimulationError(OrchestratorError):
    """A model-exchange FMU asked to end the simulation (``terminateSimulation``): the run cannot go on."""


class _Continuous:
    """The FMU's right-hand side for an integrator (:class:`~orchestrator.integrators.ContinuousModel`):
    bare calls on the component, a status above warning raised as :class:`SlaveCallError`."""

    def __init__(self, fmu: Any, nx: int, nz: int) -> None:
        pointer, size = ctypes.c_void_p, ctypes.c_size_t
        self.nx, self.nz = nx, nz
        self.component = fmu.component
        self._set_time = bare_function(fmu, "fmi2SetTime", pointer, ctypes.c_double)
        self._set_states = bare_function(fmu, "fmi2SetContinuousStates", pointer, pointer, size)
        self._get_states = bare_function(fmu, "fmi2GetContinuousStates", pointer, pointer, size)
        self._get_derivatives = bare_function(fmu, "fmi2GetDerivatives", pointer, pointer, size)
        self._get_indicators = bare_function(fmu, "fmi2GetEventIndicators", pointer, pointer, size)

    @staticmethod
    def _ok(call: str, status: int) -> None:
        if status > _OK_OR_WARNING:
            raise SlaveCallError(call, status)

    def set_time(self, t: float) -> None:
        self._ok("fmi2SetTime", self._set_time(self.component, t))

    def set_states(self, x: int) -> None:
        self._ok("fmi2SetContinuousStates", self._set_states(self.component, x, self.nx))

    def get_states(self, x: int) -> None:
        self._ok("fmi2GetContinuousStates", self._get_states(self.component, x, self.nx))

    def indicators(self, z: int) -> None:
        self._ok("fmi2GetEventIndicators", self._get_indicators(self.component, z, self.nz))

    def derivatives(self, t: float, x: int, dx: int) -> None:
        c = self.component
        self._ok("fmi2SetTime", self._set_time(c, t))
        self._ok("fmi2SetContinuousStates", self._set_states(c, x, self.nx))
        self._ok("fmi2GetDerivatives", self._get_derivatives(c, dx, self.nx))

    def event_indicators(self, t: float, x: int, z: int) -> None:
        c = self.component
        self._ok("fmi2SetTime", self._set_time(c, t))
        self._ok("fmi2SetContinuousStates", self._set_states(c, x, self.nx))
        self._ok("fmi2GetEventIndicators", self._get_indicators(c, z, self.nz))


class ModelExchangeSlave(FMUSlave):
    """An FMI 2.0 model-exchange FMU, integrated by the master between communication points.

    Parameters
    ----------
    path, name, validate, logging_on, max_log
        As for :class:`~orchestrator.slaves.FMUSlave`.
    solver
        How the states are integrated; None: the default :class:`~orchestrator.system.Solver` (CVODE).

    Raises
    ------
    FMULoadError
        Not FMI 2.0, no model-exchange interface, or validation problems (all listed).
    """

    kind = "model-exchange"
    _hot_functions = ME_HOT_FUNCTIONS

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
        super().__init__(path, name, validate=validate, logging_on=logging_on, max_log=max_log)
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
        if interface.fmi_version != "2.0" or interface.model_exchange is None:
            kinds = " and ".join(interface.kinds) or "no interface"
            raise FMULoadError(
                f"{self.path}: is an FMI {interface.fmi_version} FMU ({kinds}); it has no FMI 2.0 "
                "model-exchange interface to integrate"
            )
        return interface.model_exchange

    def _fmpy_class(self) -> Any:
        from fmpy.fmi2 import FMU2Model

        return FMU2Model

    def _tolerance(self) -> float | None:
        return None if self.solver.fixed_step else self.solver.relative_tolerance

    # -- set-up ---------------------------------------------------------------------------
    def bind(self, inputs: Sequence[str], outputs: Sequence[str]) -> None:
        super().bind(inputs, outputs)
        self._discrete_inputs = any(self.variables[n].variability == "discrete" for n in inputs)
        self._inputs = np.full(len(inputs), np.nan)
        self._outputs = np.zeros(len(outputs))
        self._sampled = False
        # not the channels' own methods (see set_inputs and get_outputs)
        self.set_inputs = self._set_inputs  # type: ignore[method-assign]
        self.get_outputs = self._get_outputs  # type: ignore[method-assign]

    def setup(self, start_time: float, stop_time: float, parameters: Mapping[str, Value]) -> None:
        super().setup(start_time, stop_time, parameters)
        self._model = _Continuous(self._fmu, self.nx, self.nz)
        self._continuous_mode = False
        self._restart = True

    def exit_initialization(self) -> None:
        super().exit_initialization()
        self._event_iteration()
        self._checked("fmi2EnterContinuousTimeMode", self._fmu.enterContinuousTimeMode)
        self._continuous_mode = True
        nominals = np.ones(self.nx)
        if self.nx:
            self._checked(
                "fmi2GetNominalsOfContinuousStates",
                self._fmu.getNominalsOfContinuousStates,
                nominals.ctypes.data_as(ctypes.POINTER(ctypes.c_double)),
                self.nx,
            )
            self._integrator = make_integrator(self.solver, self.nx, self.nz, nominals.tolist())
        self._restart = True
        self._sample()

    def _sample(self) -> None:
        """Read the outputs at the FMU's current time, states and inputs: the communication point's."""
        self._out.read(self._outputs)
        self._sampled = True

    def _get_outputs(self, out: np.ndarray) -> None:
        if not self._sampled:  # initialisation mode: what the FMU says now
            self._out.read(out)
            return
        out[:] = self._outputs

    def _set_inputs(self, values: np.ndarray) -> None:
        if np.array_equal(values, self._inputs):  # NaN never equals: set at least once
            self._in.write(values)
            return
        self._inputs[:] = values
        self._restart = True
        if self._discrete_inputs and self._continuous_mode:
            self._checked("fmi2EnterEventMode", self._fmu.enterEventMode)
            self._in.write(values)
            self._event_iteration()
            self._checked("fmi2EnterContinuousTimeMode", self._fmu.enterContinuousTimeMode)
        else:
            self._in.write(values)

    # -- events ---------------------------------------------------------------------------
    def _event_iteration(self) -> bool:
        """fmi2NewDiscreteStates until no new discrete states are needed; whether the continuous states
        changed. A request to end the simulation raises :class:`TerminateSimulationError`."""
        changed = False
        for _ in range(MAX_EVENT_ITERATIONS):
            needed, terminate, nominals_changed, values_changed, timed, time = self._checked(
                "fmi2NewDiscreteStates", self._fmu.newDiscreteStates
            )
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
            "fmi2NewDiscreteStates (newDiscreteStatesNeeded stays true)"
        )

    def _handle_event(self) -> None:
        """An event at the FMU's current time: event mode, the event iteration, continuous-time mode."""
        self._continuous_mode = False
        self._checked("fmi2EnterEventMode", self._fmu.enterEventMode)
        self._event_iteration()
        self._checked("fmi2EnterContinuousTimeMode", self._fmu.enterContinuousTimeMode)
        self._continuous_mode = True

    def _crossed(self) -> bool:
        """Whether an event indicator changed sign since the start of the step (integrators that do
        not locate the crossings); FMI 2.0: an event where ``z > 0`` changes."""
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
            enter, terminate = self._checked(
                "fmi2CompletedIntegratorStep", self._fmu.completedIntegratorStep, True
            )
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
        super().set_state(state)
        self._restart = True  # the integrator's history belongs to another state
        if self._sampled:
            self._sample()

    # -- tear-down -----------------------------------------------------------------------
    def free(self) -> None:
        if self._integrator is not None:
            self._integrator.close()
            self._integrator = None
        self._model = None
        super().free()


def run_as(component: Component, interface: FMUInterface) -> str:
    """How ``component`` runs: ``"co-simulation"`` or ``"model-exchange"`` (see the module docstring).

    Raises
    ------
    SystemDescriptionError
        The interface asked for is not the FMU's, or a solver is given for a co-simulation run.
    """
    key = f"components.{component.name}"
    offered = {"co-simulation": interface.co_simulation, "model-exchange": interface.model_exchange}
    if interface.fmi_version != "2.0":
        chosen = component.interface or "co-simulation"  # FMUSlave names the version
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
    """The slave of a component with an FMU: a :class:`ModelExchangeSlave`, or the co-simulation slave
    of its FMI version (:func:`~orchestrator.loader.fmu_slave`)."""
    path = Path(component.fmu)  # type: ignore[arg-type]  # the caller checked it is set
    if run_as(component, fmu_interface(path)) == "model-exchange":
        return ModelExchangeSlave(path, component.name, solver=component.solver, validate=validate)
    return fmu_slave(path, component.name, validate=validate)

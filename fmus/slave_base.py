"""FMI plumbing shared by the softarm FMUs: variable declaration with units, time guard, errors, state.

This module is bundled (byte-identical) into every softarm FMU as ``fmus/slave_base.py``; the model
math lives in ``plant/`` and ``controller/``. It imports pythonfmu and the standard library only.
"""

from __future__ import annotations

import math
from typing import Any
from xml.etree.ElementTree import Element

from pythonfmu import Boolean, Fmi2Causality, Fmi2Slave, Fmi2Variability, Integer, Real, String
from pythonfmu.enums import Fmi2Status

# relative tolerance when comparing a host's communication point with the FMU's own time
TIME_TOLERANCE = 1e-9


class SlaveCallError(Exception):
    """A communication step cannot be taken; the message is logged as fmi2Error."""


def _describe(err: BaseException) -> str:
    # expected failures carry a complete message; anything else is a bug and says what it is
    if isinstance(err, SlaveCallError | ValueError | ArithmeticError):
        return str(err)
    if isinstance(err, KeyboardInterrupt | SystemExit):
        return f"interrupted by the host process ({type(err).__name__})"
    return f"internal error {type(err).__name__}: {err}"


class UnitReal(Real):
    """A Real variable that also writes its ``unit`` attribute into the model description."""

    def __init__(self, name: str, unit: str | None = None, **kwargs: Any) -> None:
        super().__init__(name, **kwargs)
        self.unit = unit

    def to_xml(self) -> Element:
        node = super().to_xml()
        if self.unit:
            node[0].set("unit", self.unit)
        return node


class SoftArmSlave(Fmi2Slave):
    """Base of the softarm slaves: declaration helpers, checked time, logged errors, full FMU state.

    Subclasses implement :meth:`initialize` (called at exitInitializationMode) and :meth:`step`
    (called by doStep with the checked time); both may raise :class:`SlaveCallError` or a
    ``ValueError`` subclass. No exception ever reaches pythonfmu, whose 0.7 C++ layer corrupts the
    host's heap when one does (observed as segfaults in Python's garbage collector, much later): a
    failed step is logged with status fmi2Error and doStep returns fmi2Discard; a failed
    initialization is logged with status fmi2Error and every later doStep is refused with the same
    message. Subclasses list the attributes that
    complete the FMU state in :meth:`extra_state` / :meth:`restore_extra_state`.

    Contract with the FMU binary (``fmus/native/softarm_fmu.c``): the FMI methods (``get_real``,
    ``set_real``, ``get_integer``, ..., ``do_step``, ``setup_experiment``, ``enter_initialization_mode``,
    ``exit_initialization_mode``, ``terminate``, the state calls) may raise. The binary catches the
    exception, logs its ``str()`` (which must be a complete message) with status fmi2Error and returns
    fmi2Error; an exception with an integer attribute ``fmi2_status`` (1 warning, 2 discard, 3 error)
    gives that status instead. ``do_step`` returning False is fmi2Discard. pythonfmu's own binary (the
    fallback without a C compiler) has no such guard, hence the catching above.
    """

    #: output name -> names of the inputs it depends on directly (missing: depends on none)
    output_dependencies: dict[str, tuple[str, ...]] = {}  # noqa: RUF012  (read-only class data)

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self.start_time = 0.0
        self.time = 0.0
        self.step_count = 0
        self.initialized = False
        self.failure: str | None = None

    # ------------------------------------------------------------------ declarations
    def _declare(
        self,
        kind: type,
        name: str,
        value: Any,
        causality: Any,
        variability: Any,
        description: str,
        **extra: Any,
    ) -> None:
        setattr(self, name, value)
        self.register_variable(
            kind(name, causality=causality, variability=variability, description=description, **extra)
        )

    def parameter(
        self, name: str, start: float, unit: str | None, description: str, *, tunable: bool = False
    ) -> None:
        """Declare a Real parameter (fixed unless ``tunable``) and set its start value."""
        variability = Fmi2Variability.tunable if tunable else Fmi2Variability.fixed
        self._declare(
            UnitReal, name, float(start), Fmi2Causality.parameter, variability, description, unit=unit
        )

    def integer_parameter(self, name: str, start: int, description: str) -> None:
        """Declare a fixed Integer parameter."""
        self._declare(Integer, name, int(start), Fmi2Causality.parameter, Fmi2Variability.fixed, description)

    def boolean_parameter(self, name: str, start: bool, description: str) -> None:
        """Declare a fixed Boolean parameter (an on/off option)."""
        self._declare(Boolean, name, bool(start), Fmi2Causality.parameter, Fmi2Variability.fixed, description)

    def string_parameter(self, name: str, start: str, description: str) -> None:
        """Declare a fixed String parameter (an option such as ``stiffness_source``)."""
        self._declare(String, name, str(start), Fmi2Causality.parameter, Fmi2Variability.fixed, description)

    def real_input(self, name: str, start: float, unit: str | None, description: str) -> None:
        """Declare a continuous Real input."""
        self._declare(
            UnitReal,
            name,
            float(start),
            Fmi2Causality.input,
            Fmi2Variability.continuous,
            description,
            unit=unit,
        )

    def real_output(self, name: str, unit: str | None, description: str, *, discrete: bool = False) -> None:
        """Declare a Real output (``discrete`` for values that change only at communication points)."""
        variability = Fmi2Variability.discrete if discrete else Fmi2Variability.continuous
        self._declare(UnitReal, name, 0.0, Fmi2Causality.output, variability, description, unit=unit)

    def integer_output(self, name: str, description: str) -> None:
        """Declare a discrete Integer output (a counter)."""
        self._declare(Integer, name, 0, Fmi2Causality.output, Fmi2Variability.discrete, description)

    def register_variable(self, var: Any, nested: bool = True) -> None:
        super().register_variable(var, nested)
        # start values, for fmi2Reset (the helpers above set the attribute before registering)
        self.__dict__.setdefault("_start_values", {})[var.name] = getattr(self, var.name)

    def reset(self) -> None:
        """fmi2Reset: every variable back to its start value, time and counters to the instantiated state.

        pythonfmu calls this method but its base class has none (an AttributeError would reach the C++
        layer); the model state is rebuilt by the next exitInitializationMode.
        """
        for name, value in self._start_values.items():
            setattr(self, name, value)
        self.start_time = self.time = 0.0
        self.step_count = 0
        self.initialized = False
        self.failure = None

    # ------------------------------------------------------------------ fast Real/Integer access
    # A host asks for the same value references at every step. pythonfmu's own get/set go through one
    # getter or setter closure per variable; here each distinct request is resolved once to attribute
    # names (every variable is a plain instance attribute) and later answered from the instance dict.
    def _names(self, kind: type, vrs: list[int]) -> tuple[str, ...]:
        cache = self.__dict__.get("_access_cache")
        if cache is None:
            cache = self._access_cache = {}
        key = (kind, *vrs)
        names = cache.get(key)
        if names is None:
            try:
                names = tuple(self.vars[vr].local_name for vr in vrs if isinstance(self.vars[vr], kind))
            except KeyError as err:
                raise TypeError(f"no variable has valueReference={err.args[0]}") from None
            if len(names) != len(vrs):
                wrong = next(vr for vr in vrs if not isinstance(self.vars[vr], kind))
                raise TypeError(f"Variable with valueReference={wrong} is not of type {kind.__name__}!")
            cache[key] = names
        return names

    def get_real(self, vrs: list[int]) -> list[float]:
        """fmi2GetReal from the instance dict (see :meth:`_names`)."""
        if not self.initialized:
            self._preview_outputs()
        attributes = self.__dict__
        return [float(attributes[n]) for n in self._names(Real, vrs)]

    def set_real(self, vrs: list[int], values: list[float]) -> None:
        """fmi2SetReal, the counterpart of :meth:`get_real`."""
        self.__dict__.update(zip(self._names(Real, vrs), values, strict=True))

    def get_integer(self, vrs: list[int]) -> list[int]:
        """fmi2GetInteger from the instance dict (see :meth:`_names`)."""
        if not self.initialized:
            self._preview_outputs()
        attributes = self.__dict__
        return [int(attributes[n]) for n in self._names(Integer, vrs)]

    def values(self, names: tuple[str, ...]) -> tuple[Any, ...]:
        """Current values of the named variables."""
        attributes = self.__dict__
        return tuple([attributes[n] for n in names])

    def finite_inputs(self, names: tuple[str, ...]) -> tuple[float, ...]:
        """Values of the named Real inputs; :class:`SlaveCallError` names the first NaN or infinite one."""
        attributes = self.__dict__
        vals = tuple([float(attributes[n]) for n in names])
        if math.isfinite(sum(vals)):  # one test for the common case (a NaN or inf makes the sum non-finite)
            return vals
        for name, value in zip(names, vals, strict=True):
            if not math.isfinite(value):
                raise SlaveCallError(
                    f"input {name} = {value!r} at t = {self.time:.9g} s: inputs must be finite"
                )
        return vals

    # ------------------------------------------------------------------ FMI calls
    def setup_experiment(self, start_time: float, stop_time: float | None, tolerance: float | None) -> None:
        self.start_time = float(start_time)
        self.time = float(start_time)

    def exit_initialization_mode(self) -> None:
        self.step_count = 0
        self.time = self.start_time
        self.failure = None
        try:
            self.initialize()
        except BaseException as err:  # nothing may reach pythonfmu, not even Ctrl-C (class docstring)
            # pythonfmu 0.7 turns an exception here into fmi2Fatal and corrupts the host's heap (seen as
            # later segfaults in the garbage collector); so the error is logged and every later doStep
            # is refused with it instead
            self.failure = f"exitInitializationMode failed: {_describe(err)}"
            self.log(self.failure, Fmi2Status.error)
            return
        self.initialized = True

    def do_step(self, current_time: float, step_size: float) -> bool:
        if self.failure is not None:
            return self._refuse(f"doStep refused: {self.failure}")
        expected = self.time
        if not (step_size > 0.0 and math.isfinite(step_size)):
            return self._refuse(f"doStep at t = {current_time!r} s: step size {step_size!r} s must be > 0")
        if abs(current_time - expected) > TIME_TOLERANCE * max(1.0, abs(expected)):
            return self._refuse(
                f"doStep at t = {current_time!r} s, but this FMU is at t = {expected!r} s: "
                "communication points must follow each other (no rollback without fmi2SetFMUstate)"
            )
        try:
            self.step(current_time, step_size)
        except BaseException as err:  # nothing may reach pythonfmu, not even Ctrl-C (class docstring)
            return self._refuse(f"doStep({current_time:.9g} s, {step_size:.9g} s) failed: {_describe(err)}")
        self.step_count += 1
        self.time = current_time + step_size
        return True

    def _preview_outputs(self) -> None:
        # hosts such as libcosim and Ecos read outputs in initialization mode (InitialUnknowns) and
        # pass them on before exitInitializationMode: they must already follow the parameters and inputs
        if self.failure is not None:
            return
        try:
            self.initial_outputs()
        except BaseException:  # reported, with its reason, by exitInitializationMode
            pass

    def _refuse(self, message: str) -> bool:
        self.log(message, Fmi2Status.error)
        return False

    def warn(self, message: str) -> None:
        """Log a warning at the current time."""
        self.log(f"t = {self.time:.9g} s: {message}", Fmi2Status.warning)

    # ------------------------------------------------------------------ hooks
    def initialize(self) -> None:
        """Validate parameters and compute the initial outputs (exitInitializationMode)."""

    def initial_outputs(self) -> None:
        """Set the outputs from the current parameters and inputs, before initialization ends."""

    def step(self, current_time: float, step_size: float) -> None:  # pragma: no cover - abstract
        """Advance from ``current_time`` by ``step_size`` [s]."""
        raise NotImplementedError

    def extra_state(self) -> dict[str, Any]:
        """JSON-serialisable internal state that is not held in a registered variable."""
        return {}

    def restore_extra_state(self, state: dict[str, Any]) -> None:
        """Inverse of :meth:`extra_state`."""

    # ------------------------------------------------------------------ FMU state
    def _get_fmu_state(self) -> dict[str, Any]:
        state = super()._get_fmu_state()
        state["__base__"] = [self.start_time, self.time, self.step_count, self.initialized, self.failure]
        state["__extra__"] = self.extra_state()
        return state

    def _set_fmu_state(self, state: dict[str, Any]) -> None:
        state = dict(state)
        base = state.pop("__base__")
        extra = state.pop("__extra__")
        super()._set_fmu_state(state)
        self.start_time, self.time, self.step_count, self.initialized = (
            float(base[0]),
            float(base[1]),
            int(base[2]),
            bool(base[3]),
        )
        self.failure = base[4]
        self.restore_extra_state(extra)

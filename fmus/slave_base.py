"""FMI plumbing shared by the softarm FMUs: variable declaration with units, time guard, errors, state.

This module is bundled (byte-identical) into every softarm FMU as ``fmus/slave_base.py``; the model
math lives in ``plant/`` and ``controller/``. It imports pythonfmu and the standard library only.
"""

from __future__ import annotations

import json
import math
import sys
import zlib
from collections.abc import Callable
from operator import itemgetter
from typing import Any
from xml.etree.ElementTree import Element

from pythonfmu import Boolean, Fmi2Causality, Fmi2Slave, Fmi2Variability, Integer, Real, String
from pythonfmu.enums import Fmi2Status

# relative tolerance when comparing a host's communication point with the FMU's own time
TIME_TOLERANCE = 1e-9
#: The declared ``min`` of a value that must be > 0: the smallest positive normal double. FMI's min is
#: inclusive, so ``min="0"`` would claim that 0 is allowed; and a subnormal bound (the very smallest
#: positive double) is a range error to C's ``strtod``, which the XML readers of FMI tools use. The FMU
#: itself refuses only values <= 0: the declaration leaves out just the subnormal numbers below this.
POSITIVE_MIN = sys.float_info.min


def fmi_limits(bounds: tuple[float, float, bool] | None) -> tuple[float | None, float | None]:
    """FMI ``(min, max)`` of ``(low, high, low_included)`` (the ranges of :mod:`plant.parameters` and
    :mod:`controller.parameters`); None where there is no bound. An excluded lower bound is the next
    double above it, :data:`POSITIVE_MIN` above 0."""
    if bounds is None:
        return None, None
    low, high, included = bounds
    if low == -math.inf:
        lowest = None
    elif included:
        lowest = float(low)
    else:
        lowest = POSITIVE_MIN if low == 0.0 else math.nextafter(low, math.inf)
    return lowest, None if high == math.inf else float(high)


class SlaveCallError(Exception):
    """A communication step cannot be taken; the message is logged as fmi2Error."""


class FmiCallError(Exception):
    """An FMI call that is not allowed: bad argument or wrong state (the one exception the FMU raises).

    ``str()`` is the complete message, naming the call, the argument and why, e.g.
    ``"fmi2GetReal: value reference 99999 does not exist (this FMU has 0..73)"``. The FMU's C binary
    logs it through the host's logger and returns ``fmi2_status`` (3, fmi2Error).
    """

    def __init__(self, message: str, status: int = 3) -> None:
        super().__init__(message)
        #: the fmi2Status the C layer returns: 1 warning, 2 discard, 3 error
        self.fmi2_status = status


# The FMI 2.0 co-simulation states (as the Reference FMUs name them); one interned string each, so that
# the state check of a call is one comparison or one frozenset lookup.
INSTANTIATED = "instantiated"
INITIALIZATION_MODE = "initialization mode"
STEP_COMPLETE = "step complete"
STEP_FAILED = "step failed"
TERMINATED = "terminated"
ERROR = "error"
STATES = (INSTANTIATED, INITIALIZATION_MODE, STEP_COMPLETE, STEP_FAILED, TERMINATED, ERROR)

#: states in which a variable of this (causality, variability) may be set (FMI 2.0 CS, section 4.2.4)
_SETTABLE = {
    ("parameter", "fixed"): frozenset((INSTANTIATED, INITIALIZATION_MODE)),
    ("parameter", "tunable"): frozenset((INSTANTIATED, INITIALIZATION_MODE, STEP_COMPLETE)),
    ("input", "continuous"): frozenset((INSTANTIATED, INITIALIZATION_MODE, STEP_COMPLETE)),
    ("input", "discrete"): frozenset((INSTANTIATED, INITIALIZATION_MODE, STEP_COMPLETE)),
}
_ANY_STATE = frozenset(STATES)
_SETTING_STATES = frozenset((INSTANTIATED, INITIALIZATION_MODE, STEP_COMPLETE))
#: values are readable from initialisation mode on (FMI 2.0 CS state machine: not in 'instantiated')
_GETTING_STATES = frozenset((INITIALIZATION_MODE, STEP_COMPLETE, STEP_FAILED, TERMINATED, ERROR))
#: The one call-state table: the states in which each FMI call is allowed (FMI 2.0 co-simulation state
#: machine, section 4.2.4, as the Reference FMUs' masks). :meth:`SoftArmSlave._state_refusal` checks it;
#: a set is further limited per variable by :data:`_SETTABLE`. fmi2Reset and fmi2FreeInstance are allowed
#: in every state and handled by the C binary (fmi2Reset makes a new instance). Both C FMI layers
#: (``fmus/c/``) check the same table: ``softarm build`` writes it as a C header of masks
#: (:func:`fmus.c_sources.call_states_header`).
CALL_STATES: dict[str, frozenset[str]] = {
    "fmi2SetupExperiment": frozenset((INSTANTIATED,)),
    "fmi2EnterInitializationMode": frozenset((INSTANTIATED,)),
    "fmi2ExitInitializationMode": frozenset((INITIALIZATION_MODE,)),
    "fmi2DoStep": frozenset((STEP_COMPLETE,)),
    "fmi2Terminate": frozenset((STEP_COMPLETE, STEP_FAILED)),
    **{f"fmi2Get{t}": _GETTING_STATES for t in ("Real", "Integer", "Boolean", "String")},
    **{f"fmi2Set{t}": _SETTING_STATES for t in ("Real", "Integer", "Boolean", "String")},
    "fmi2GetFMUstate": _ANY_STATE,
    "fmi2SetFMUstate": _ANY_STATE,
}

#: The names the Python-hosting C binary (``fmus/c/python_host/``) reads on the Python side, and the
#: version of this set: (version, instance attributes it reads in the instance dict, methods it calls,
#: the attribute of a raised exception that carries its fmi2Status). The binary compares this value,
#: published as ``SoftArmSlave.softarm_c_abi``, with its own copy at fmi2Instantiate and checks that each
#: name exists; a mismatch is a logged error and a NULL instance. Renaming any of them is an edit of both
#: files and a new version.
C_BINARY_ABI: tuple[int, tuple[str, ...], tuple[str, ...], str] = (
    2,
    ("initialized", "fmi_state", "failure"),
    (
        "setup_experiment",
        "enter_initialization_mode",
        "exit_initialization_mode",
        "terminate",
        "do_step",
        "get_real",
        "set_real",
        "get_integer",
        "set_integer",
        "get_boolean",
        "set_boolean",
        "get_string",
        "set_string",
        "_get_log_queue",
        "_direct_names",
        "_get_fmu_state",
        "_set_fmu_state",
        "_fmu_state_to_bytes",
        "_fmu_state_from_bytes",
    ),
    "fmi2_status",
)
#: FMI type name of each pythonfmu variable class, for messages
_TYPE_NAMES = {Real: "Real", Integer: "Integer", Boolean: "Boolean", String: "String"}
#: what a refused getter returns when the host's binary cannot return fmi2Error (pythonfmu's own)
_PLACEHOLDER = {Real: math.nan, Integer: 0, Boolean: False, String: ""}
#: the FMI types the C binary reads and writes directly, by its kind code (see SoftArmSlave._direct_names)
_DIRECT_KINDS = (Real, Integer, Boolean)
#: Python types a value of each FMI type may have in an FMU state (JSON gives int for a whole Real)
_STATE_TYPES = {Real: (float, int), Integer: (int,), Boolean: (bool,), String: (str,)}


def _kind(var: Any) -> type:
    """The pythonfmu variable class (Real, Integer, Boolean, String) of ``var`` (UnitReal is a Real)."""
    return next(k for k in _TYPE_NAMES if isinstance(var, k))


def _tuple_getter(names: tuple[str, ...]) -> Callable[[dict[str, Any]], tuple[Any, ...]]:
    """``d -> (d[names[0]], d[names[1]], ...)``, always a tuple (``itemgetter`` of one name is not)."""
    if len(names) == 1:
        (name,) = names
        return lambda d: (d[name],)
    return itemgetter(*names) if names else lambda d: ()


def _describe(err: BaseException) -> str:
    # expected failures carry a complete message; anything else is a bug and says what it is
    if isinstance(err, SlaveCallError | FmiCallError | ValueError | ArithmeticError):
        return str(err)
    if isinstance(err, KeyboardInterrupt | SystemExit):
        return f"interrupted by the host process ({type(err).__name__})"
    return f"internal error {type(err).__name__}: {err}"


def _set_limits(node: Element, limits: tuple[float | int | None, float | int | None]) -> None:
    # repr: the shortest text that reads back as the same number
    for key, value in zip(("min", "max"), limits, strict=True):
        if value is not None:
            node.set(key, repr(value))


class UnitReal(Real):
    """A Real variable that also writes its ``unit`` and, when it has them, its ``min`` and ``max``
    attributes into the model description."""

    def __init__(
        self,
        name: str,
        unit: str | None = None,
        limits: tuple[float | None, float | None] = (None, None),
        **kwargs: Any,
    ) -> None:
        super().__init__(name, **kwargs)
        self.unit = unit
        self.limits = limits

    def to_xml(self) -> Element:
        node = super().to_xml()
        if self.unit:
            node[0].set("unit", self.unit)
        _set_limits(node[0], self.limits)
        return node


class RangedInteger(Integer):
    """An Integer variable that also writes its ``min`` and ``max`` attributes."""

    def __init__(
        self, name: str, limits: tuple[int | None, int | None] = (None, None), **kwargs: Any
    ) -> None:
        super().__init__(name, **kwargs)
        self.limits = limits

    def to_xml(self) -> Element:
        node = super().to_xml()
        _set_limits(node[0], self.limits)
        return node


class SoftArmSlave(Fmi2Slave):
    """Base of the softarm slaves: FMI 2.0 state machine, checked calls, logged errors, full FMU state.

    Subclasses implement :meth:`initialize` (called at exitInitializationMode) and :meth:`step`
    (called by doStep with the checked time); both may raise :class:`SlaveCallError` or a
    ``ValueError`` subclass. Subclasses list the attributes that complete the FMU state in
    :meth:`extra_state` / :meth:`restore_extra_state`.

    Every FMI call is checked against the FMI 2.0 co-simulation state machine (:data:`STATES`) and its
    arguments (value references, types, causality/variability of a set, FMU states). A violation
    raises one :class:`FmiCallError` whose message names the call, the argument and why, and leaves the
    instance as it was (usable), as the Reference FMUs do. A failed exitInitializationMode moves the
    instance to ``error`` (then only get, reset, setFMUstate and free are accepted); a failed step
    (doStep returning False, fmi2Discard) to ``step failed``.

    Contract with the C binary (``fmus/c/python_host/fmi2_python_host.c``): it catches every exception a slave
    method raises, logs its ``str()`` (a complete message) through the host's logger with status
    fmi2Error and returns fmi2Error, or the exception's integer attribute ``fmi2_status`` if it has one
    (1 warning, 2 discard, 3 error); a ``False`` from ``do_step`` is fmi2Discard. That binary
    constructs the slave with the keyword ``exceptions_caught=True``. pythonfmu 0.7's own C++ binary
    (the fallback without a C compiler) turns any exception into fmi2Fatal and corrupts the host's heap
    (later segfaults); without that keyword a violation is therefore logged with status fmi2Error and
    the call does nothing (getters answer placeholders: NaN, 0, False, ""), doStep returns fmi2Discard;
    that binary is not hardened (a garbage fmi2DeSerializeFMUstate still raises, as the class-level call
    has no instance to log through).
    """

    #: output name -> names of the inputs it depends on directly (missing: depends on none)
    output_dependencies: dict[str, tuple[str, ...]] = {}  # noqa: RUF012  (read-only class data)
    #: what the C binary reads here (checked by it at fmi2Instantiate, see :data:`C_BINARY_ABI`)
    softarm_c_abi = C_BINARY_ABI

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self.start_time = 0.0
        self.time = 0.0
        self.step_count = 0
        self.initialized = False
        self.failure: str | None = None
        self.fmi_state = INSTANTIATED
        # True only under the softarm C binary, which turns an exception into fmi2Error (class docstring)
        self.exceptions_caught = bool(kwargs.get("exceptions_caught", False))
        self._get_cache: dict[tuple[Any, ...], tuple[str, ...]] = {}
        self._set_cache: dict[tuple[Any, ...], tuple[str, ...]] = {}
        self._getters: dict[tuple[str, ...], Callable[[dict[str, Any]], tuple[Any, ...]]] = {}
        # True while pythonfmu writes the model description: it reads the start values through the
        # getters, in the instantiated state where a host may not read them
        self._describing = False

    def to_xml(self, model_options: dict[str, str] | None = None) -> Element:
        self._describing = True
        try:
            return super().to_xml(model_options or {})
        finally:
            self._describing = False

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
        self,
        name: str,
        start: float,
        unit: str | None,
        description: str,
        *,
        tunable: bool = False,
        bounds: tuple[float, float, bool] | None = None,
    ) -> None:
        """Declare a Real parameter (fixed unless ``tunable``) and set its start value; ``bounds``:
        the values it may take, ``(low, high, low_included)``, declared as min/max (:func:`fmi_limits`)."""
        variability = Fmi2Variability.tunable if tunable else Fmi2Variability.fixed
        self._declare(
            UnitReal,
            name,
            float(start),
            Fmi2Causality.parameter,
            variability,
            description,
            unit=unit,
            limits=fmi_limits(bounds),
        )

    def integer_parameter(
        self, name: str, start: int, description: str, *, values: tuple[int, int] | None = None
    ) -> None:
        """Declare a fixed Integer parameter; ``values``: its lowest and highest value (min, max)."""
        self._declare(
            RangedInteger,
            name,
            int(start),
            Fmi2Causality.parameter,
            Fmi2Variability.fixed,
            description,
            limits=values or (None, None),
        )

    def boolean_parameter(self, name: str, start: bool, description: str) -> None:
        """Declare a fixed Boolean parameter (an on/off option)."""
        self._declare(Boolean, name, bool(start), Fmi2Causality.parameter, Fmi2Variability.fixed, description)

    def string_parameter(self, name: str, start: str, description: str) -> None:
        """Declare a fixed String parameter (an option such as ``stiffness_source``)."""
        self._declare(String, name, str(start), Fmi2Causality.parameter, Fmi2Variability.fixed, description)

    def real_input(
        self,
        name: str,
        start: float,
        unit: str | None,
        description: str,
        *,
        bounds: tuple[float, float, bool] | None = None,
    ) -> None:
        """Declare a continuous Real input; ``bounds`` as for :meth:`parameter`."""
        self._declare(
            UnitReal,
            name,
            float(start),
            Fmi2Causality.input,
            Fmi2Variability.continuous,
            description,
            unit=unit,
            limits=fmi_limits(bounds),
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
        # start values: the variable list of an FMU state (the helpers above set the attribute first)
        self.__dict__.setdefault("_start_values", {})[var.name] = getattr(self, var.name)

    # ------------------------------------------------------------------ refusals
    def _refuse_call(self, message: str, fallback: Any = None) -> Any:
        """Raise :class:`FmiCallError` (C binary), or log it as fmi2Error and return ``fallback``."""
        if self.exceptions_caught:
            raise FmiCallError(message)
        self.log(message, Fmi2Status.error)
        return fallback

    def _state_refusal(self, call: str) -> str | None:
        """None if ``call`` is allowed in the current state (:data:`CALL_STATES`), else why not."""
        if self.fmi_state in CALL_STATES[call]:
            return None
        why = f" ({self.failure})" if self.fmi_state == ERROR and self.failure else ""
        return f"{call} is not allowed in state '{self.fmi_state}'{why}"

    def _enter_state(self, state: str) -> None:
        self.fmi_state = state
        self.initialized = state in (STEP_COMPLETE, STEP_FAILED, TERMINATED)

    # ------------------------------------------------------------------ fast, checked variable access
    # A host asks for the same value references at every step. pythonfmu's own get/set go through one
    # getter or setter closure per variable; here each distinct request is checked and resolved once to
    # attribute names (every variable is a plain instance attribute) and later answered from the
    # instance dict. A setter's check depends on the state, so the state is part of its cache key.
    def _check_request(self, call: str, kind: type, vrs: Any, state: str | None) -> tuple[str, ...]:
        variables = self.vars
        names = []
        for vr in vrs:
            var = variables.get(vr) if isinstance(vr, int) else None
            if var is None:
                raise FmiCallError(
                    f"{call}: value reference {vr!r} does not exist (this FMU has 0..{len(variables) - 1})"
                )
            if not isinstance(var, kind):
                raise FmiCallError(
                    f"{call}: value reference {vr} is {var.name}, a {_TYPE_NAMES[_kind(var)]} variable, "
                    f"not {_TYPE_NAMES[kind]}"
                )
            if state is not None:
                causality, variability = var.causality.name, var.variability.name
                allowed = _SETTABLE.get((causality, variability))
                if allowed is None:
                    raise FmiCallError(
                        f"{call}: {var.name} (value reference {vr}) has causality {causality}: "
                        "it cannot be set"
                    )
                if state not in allowed:
                    when = (
                        "only before fmi2ExitInitializationMode"
                        if variability == "fixed"
                        else "in states " + ", ".join(f"'{s}'" for s in STATES if s in allowed)
                    )
                    raise FmiCallError(
                        f"{call}: {var.name} (value reference {vr}) is a {variability} {causality} "
                        f"and can be set {when}, not in state '{state}'"
                    )
            names.append(var.local_name)
        return tuple(names)

    def _get_names(self, call: str, kind: type, vrs: list[int]) -> tuple[str, ...] | None:
        key = (kind, *vrs)
        names = self._get_cache.get(key)
        if names is None:
            try:
                names = self._get_cache[key] = self._check_request(call, kind, vrs, None)
            except FmiCallError as err:
                return self._refuse_call(str(err))
        return names

    def _set(self, call: str, kind: type, vrs: list[int], values: list[Any]) -> None:
        state = self.fmi_state
        key = (kind, state, *vrs)
        names = self._set_cache.get(key)
        if names is None:
            try:
                if len(values) != len(vrs):
                    raise FmiCallError(f"{call}: {len(vrs)} value references but {len(values)} values")
                # per variable first (its message says when that variable can be set), then the call
                names = self._check_request(call, kind, vrs, state)
                refusal = self._state_refusal(call)
                if refusal is not None:
                    raise FmiCallError(refusal)
                self._set_cache[key] = names
            except FmiCallError as err:
                return self._refuse_call(str(err))
        self.__dict__.update(zip(names, values, strict=True))
        return None

    def _get(self, call: str, kind: type, convert: Any, vrs: list[int]) -> list[Any]:
        # the fast paths (get_real, the C binary's direct access) answer only once initialised
        refusal = self._state_refusal(call)
        if refusal is not None and not self._describing:
            return self._refuse_call(refusal, [_PLACEHOLDER[kind]] * len(vrs))
        names = self._get_names(call, kind, vrs)
        if names is None:
            return [_PLACEHOLDER[kind]] * len(vrs)
        if not self.initialized:
            self._preview_outputs()
        attributes = self.__dict__
        return [convert(attributes[n]) for n in names]

    def get_real(self, vrs: list[int]) -> list[float]:
        """fmi2GetReal from the instance dict (see :meth:`_check_request`)."""
        names = self._get_cache.get((Real, *vrs))
        if names is None or not self.initialized:
            return self._get("fmi2GetReal", Real, float, vrs)
        attributes = self.__dict__
        return [float(attributes[n]) for n in names]

    def set_real(self, vrs: list[int], values: list[float]) -> None:
        """fmi2SetReal, the counterpart of :meth:`get_real`."""
        names = self._set_cache.get((Real, self.fmi_state, *vrs))
        if names is None:
            return self._set("fmi2SetReal", Real, vrs, values)
        self.__dict__.update(zip(names, values, strict=True))
        return None

    def get_integer(self, vrs: list[int]) -> list[int]:
        """fmi2GetInteger from the instance dict (see :meth:`_check_request`)."""
        return self._get("fmi2GetInteger", Integer, int, vrs)

    def set_integer(self, vrs: list[int], values: list[int]) -> None:
        """fmi2SetInteger (checked like :meth:`set_real`)."""
        if not all(type(v) is int for v in values):
            return self._refuse_call(f"fmi2SetInteger: values {values!r} must be integers")
        return self._set("fmi2SetInteger", Integer, vrs, values)

    def get_boolean(self, vrs: list[int]) -> list[bool]:
        """fmi2GetBoolean (checked like :meth:`get_real`)."""
        return self._get("fmi2GetBoolean", Boolean, bool, vrs)

    def set_boolean(self, vrs: list[int], values: list[bool]) -> None:
        """fmi2SetBoolean (checked like :meth:`set_real`); fmi2Boolean is an integer in C."""
        if not all(isinstance(v, int) for v in values):
            return self._refuse_call(f"fmi2SetBoolean: values {values!r} must be booleans")
        return self._set("fmi2SetBoolean", Boolean, vrs, [bool(v) for v in values])

    def get_string(self, vrs: list[int]) -> list[str]:
        """fmi2GetString (checked like :meth:`get_real`)."""
        return self._get("fmi2GetString", String, str, vrs)

    def set_string(self, vrs: list[int], values: list[str]) -> None:
        """fmi2SetString (checked like :meth:`set_real`)."""
        if not all(isinstance(v, str) for v in values):
            return self._refuse_call(f"fmi2SetString: values {values!r} must be strings (not NULL)")
        return self._set("fmi2SetString", String, vrs, values)

    def _direct_names(self, kind_code: int, setting: bool, vrs: list[int]) -> tuple[str, ...] | None:
        """The attribute names the softarm C binary may read (or write) in the instance dict itself for a
        request that :meth:`get_real` and the others have already checked.

        ``kind_code`` is 0 Real, 1 Integer, 2 Boolean. The binary answers a get this way only while
        ``initialized`` is True (as :meth:`get_real` does) and a set only while ``fmi_state`` is the state
        of this answer (a setter's check depends on the state), with exactly the values the methods
        would return or store. None: never for this request (a subclass overrides a method on the way,
        so it must see every request); ``()``: not checked yet, ask again after the next call.
        """
        kind = _DIRECT_KINDS[kind_code]
        op = "set" if setting else "get"
        for method in (f"{op}_{_TYPE_NAMES[kind].lower()}", f"_{op}", "_get_names", "_check_request"):
            if getattr(type(self), method) is not getattr(SoftArmSlave, method):
                return None
        if setting:
            return self._set_cache.get((kind, self.fmi_state, *vrs), ())
        return self._get_cache.get((kind, *vrs), ())

    def values(self, names: tuple[str, ...]) -> tuple[Any, ...]:
        """Current values of the named variables (one C-level getter per distinct ``names``)."""
        getter = self._getters.get(names)
        if getter is None:
            getter = self._getters[names] = _tuple_getter(names)
        return getter(self.__dict__)

    def finite_inputs(self, names: tuple[str, ...]) -> tuple[float, ...]:
        """Values of the named Real inputs; :class:`SlaveCallError` names the first NaN or infinite one."""
        vals = tuple(map(float, self.values(names)))
        if math.isfinite(sum(vals)):  # one test for the common case (a NaN or inf makes the sum non-finite)
            return vals
        for name, value in zip(names, vals, strict=True):
            if not math.isfinite(value):
                raise SlaveCallError(
                    f"input {name} = {value!r} at t = {self.time:.9g} s: inputs must be finite"
                )
        return vals

    # ------------------------------------------------------------------ FMI calls
    def setup_experiment(
        self, start_time: float, stop_time: float | None = None, tolerance: float | None = None
    ) -> None:
        refusal = self._state_refusal("fmi2SetupExperiment")
        if refusal is not None:
            return self._refuse_call(refusal)
        start = float(start_time)
        if not math.isfinite(start):
            return self._refuse_call(f"fmi2SetupExperiment: startTime = {start_time!r} s must be finite")
        if stop_time is not None and not float(stop_time) >= start:
            return self._refuse_call(
                f"fmi2SetupExperiment: stopTime = {stop_time!r} s must be >= startTime = {start!r} s"
            )
        self.start_time = self.time = start
        return None

    def enter_initialization_mode(self) -> None:
        refusal = self._state_refusal("fmi2EnterInitializationMode")
        if refusal is not None:
            return self._refuse_call(refusal)
        self._enter_state(INITIALIZATION_MODE)
        return None

    def exit_initialization_mode(self) -> None:
        refusal = self._state_refusal("fmi2ExitInitializationMode")
        if refusal is not None:
            return self._refuse_call(refusal)
        self.step_count = 0
        self.time = self.start_time
        self.failure = None
        try:
            self.initialize()
        except BaseException as err:  # nothing may reach pythonfmu, not even Ctrl-C (class docstring)
            self.failure = f"exitInitializationMode failed: {_describe(err)}"
            self._enter_state(ERROR)
            # under pythonfmu's binary an exception here is fmi2Fatal and corrupts the host's heap: the
            # error is logged and every later doStep is refused with it instead
            return self._refuse_call(self.failure)
        self._enter_state(STEP_COMPLETE)
        return None

    def terminate(self) -> None:
        refusal = self._state_refusal("fmi2Terminate")
        if refusal is not None:
            return self._refuse_call(refusal)
        self._enter_state(TERMINATED)
        return None

    def do_step(self, current_time: float, step_size: float) -> bool:
        refusal = self._state_refusal("fmi2DoStep")
        if refusal is not None:
            return self._refuse_step(refusal)
        expected = self.time
        if not (step_size > 0.0 and math.isfinite(step_size)):
            return self._refuse_step(
                f"fmi2DoStep at t = {current_time!r} s: communicationStepSize = {step_size!r} s must be "
                "finite and > 0"
            )
        if abs(current_time - expected) > TIME_TOLERANCE * max(1.0, abs(expected)):
            return self._refuse_step(
                f"fmi2DoStep at t = {current_time!r} s, but this FMU is at t = {expected!r} s: "
                "communication points must follow each other (no rollback without fmi2SetFMUstate)"
            )
        refusal = self.check_step(current_time, step_size)
        if refusal is not None:
            return self._refuse_step(f"fmi2DoStep at t = {current_time!r} s: {refusal}")
        try:
            self.step(current_time, step_size)
        except BaseException as err:  # nothing may reach pythonfmu, not even Ctrl-C (class docstring)
            self._enter_state(STEP_FAILED)
            self.log(
                f"doStep({current_time:.9g} s, {step_size:.9g} s) failed: {_describe(err)}", Fmi2Status.error
            )
            return False
        self.step_count += 1
        self.time = current_time + step_size
        return True

    def _refuse_step(self, message: str) -> bool:
        # a refused call (bad argument or state) leaves the instance as it was; under pythonfmu's binary
        # it can only be reported as fmi2Discard
        return self._refuse_call(message, False)

    def _preview_outputs(self) -> None:
        # hosts such as libcosim and Ecos read outputs in initialization mode (InitialUnknowns) and
        # pass them on before exitInitializationMode: they must already follow the parameters and inputs
        if self.fmi_state not in (INSTANTIATED, INITIALIZATION_MODE):
            return
        try:
            self.initial_outputs()
        except BaseException:  # reported, with its reason, by exitInitializationMode
            pass

    def warn(self, message: str) -> None:
        """Log a warning at the current time."""
        self.log(f"t = {self.time:.9g} s: {message}", Fmi2Status.warning)

    # ------------------------------------------------------------------ hooks
    def initialize(self) -> None:
        """Validate parameters and compute the initial outputs (exitInitializationMode)."""

    def initial_outputs(self) -> None:
        """Set the outputs from the current parameters and inputs, before initialization ends."""

    def check_step(self, current_time: float, step_size: float) -> str | None:
        """Why a step of ``step_size`` [s] is refused before any work (bounded work), or None."""
        return None

    def step(self, current_time: float, step_size: float) -> None:  # pragma: no cover - abstract
        """Advance from ``current_time`` by ``step_size`` [s]."""
        raise NotImplementedError

    def extra_state(self) -> dict[str, Any]:
        """JSON-serialisable internal state that is not held in a registered variable."""
        return {}

    def restore_extra_state(self, state: dict[str, Any]) -> None:
        """Inverse of :meth:`extra_state`; raises ``ValueError``/``KeyError``/``TypeError`` if malformed."""

    # ------------------------------------------------------------------ FMU state
    def _model_tag(self) -> list[Any]:
        # which FMU a state belongs to: the model and its variable list (not the instance: a state may
        # go into another instance of the same FMU)
        return [type(self).__name__, len(self.vars), zlib.crc32("\0".join(self._start_values).encode())]

    def _get_fmu_state(self) -> dict[str, Any]:
        # allowed in every state (CALL_STATES): no check needed
        attributes = self.__dict__
        state = {var.name: attributes[var.local_name] for var in self.vars.values()}
        state["__base__"] = [self.start_time, self.time, self.step_count, self.fmi_state, self.failure]
        state["__extra__"] = self.extra_state()
        state["__model__"] = self._model_tag()
        return state

    def _set_fmu_state(self, state: Any) -> None:
        try:
            values, base, extra = self._checked_state(state)
        except FmiCallError as err:
            return self._refuse_call(str(err))
        before = self._get_fmu_state()
        try:
            self._apply_state(values, base, extra)
        except (KeyError, TypeError, ValueError, IndexError) as err:
            self._apply_state(*self._checked_state(before))  # all or nothing
            return self._refuse_call(f"fmi2SetFMUstate: the FMU state is malformed ({_describe(err)})")
        return None

    def _checked_state(self, state: Any) -> tuple[dict[str, Any], list[Any], Any]:
        call = "fmi2SetFMUstate"
        if not isinstance(state, dict) or "__model__" not in state:
            raise FmiCallError(f"{call}: the argument is not an FMU state of a softarm FMU")
        tag = state["__model__"]
        if tag != self._model_tag():
            owner = tag[0] if isinstance(tag, list) and tag and isinstance(tag[0], str) else "another FMU"
            raise FmiCallError(
                f"{call}: the FMU state belongs to {owner} (a different variable list), "
                f"not to this {type(self).__name__}"
            )
        missing = [n for n in (*self._start_values, "__base__", "__extra__") if n not in state]
        if missing:
            raise FmiCallError(f"{call}: the FMU state is partial: {', '.join(missing[:5])} missing")
        base = state["__base__"]
        if not (
            isinstance(base, list)
            and len(base) == 5
            and base[3] in STATES
            and all(type(t) in (float, int) and math.isfinite(t) for t in base[:2])
            and type(base[2]) is int
            and base[2] >= 0
        ):
            raise FmiCallError(f"{call}: the FMU state's time and state record is malformed: {base!r}")
        values = {}
        for var in self.vars.values():
            value, kind = state[var.name], _kind(var)
            if type(value) not in _STATE_TYPES[kind]:
                raise FmiCallError(
                    f"{call}: the FMU state's {var.name} = {value!r} is not a {_TYPE_NAMES[kind]}"
                )
            # a state this FMU made holds finite Reals only (a NaN input is refused by the step that reads it)
            if kind is Real and not math.isfinite(value):
                raise FmiCallError(
                    f"{call}: the FMU state's {var.name} = {value!r} is not finite: nothing was changed"
                )
            values[var.local_name] = value
        return values, base, state["__extra__"]

    def _apply_state(self, values: dict[str, Any], base: list[Any], extra: Any) -> None:
        self.__dict__.update(values)
        self.start_time, self.time, self.step_count = float(base[0]), float(base[1]), int(base[2])
        self._enter_state(next(s for s in STATES if s == base[3]))  # the interned constant
        self.failure = None if base[4] is None else str(base[4])
        self.restore_extra_state(extra)

    @staticmethod
    def _fmu_state_from_bytes(state: bytes) -> dict[str, Any]:
        # called on the class (no instance to log through): a garbage state is refused here, always
        try:
            decoded = json.loads(bytes(state).decode("utf-8"))
        except (ValueError, TypeError) as err:
            raise FmiCallError(
                f"fmi2DeSerializeFMUstate: the {len(state)} bytes are not a serialized softarm FMU state "
                f"({type(err).__name__}: {err})"
            ) from None
        if not isinstance(decoded, dict) or "__model__" not in decoded:
            raise FmiCallError(
                f"fmi2DeSerializeFMUstate: the {len(state)} bytes are not a serialized softarm FMU state"
            )
        return decoded

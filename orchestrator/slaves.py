"""What the master needs from a co-simulation slave, an FMI 2.0 implementation on fmpy, and a fake.

The FMI 3.0 slave is :class:`orchestrator.fmi3.FMI3Slave`; :func:`orchestrator.loader.fmu_slave`
picks the slave of an FMU file by its FMI version.

Life cycle driven by the master (:mod:`orchestrator.master`)::

    bind(inputs, outputs)           # once: which variables are exchanged, in which order
    setup(start, stop, parameters)  # instantiate, setupExperiment, parameters, enterInitializationMode
    set_inputs(u)                   # initial inputs, still in initialisation mode
    exit_initialization(); get_outputs(y)
    set_inputs(u); get_outputs(y)   # once more, with every instance initialised
    loop: set_inputs(u); do_step(t, h); get_outputs(y)
    terminate(); free()             # terminate is skipped after a failure

Values cross this interface as float64 arrays in the order given to ``bind`` (Integer and Boolean
values are converted; an Integer is exact up to 2**53, a Boolean is 0.0 or 1.0). String variables
cannot be exchanged (the wiring check rejects them).
"""

from __future__ import annotations

import contextlib
import ctypes
import shutil
from collections import deque
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol, runtime_checkable

import numpy as np

from .errors import FMULoadError, LogMessage, SlaveCallError

# the declared interface is read by .interface; re-exported here, where it was first defined
from .interface import FMUInterface, FMUVariable, fmu_interface, inspect_fmu, typed_start
from .system import Value

__all__ = [
    "FMUInterface",
    "FMUSlave",
    "FMUSlaveBase",
    "FMUVariable",
    "FunctionSlave",
    "HotCalls",
    "LogMessage",
    "Slave",
    "Variable",
    "bare_function",
    "fmu_interface",
    "inspect_fmu",
    "typed_start",
]

MAX_WARNINGS = 1000  # warnings or worse kept per instance and run
_OK_OR_WARNING = 1  # fmi2Warning: any larger status stops the run (discard included: no step retries)


@dataclass(frozen=True)
class Variable:
    """Metadata of one variable of a slave.

    Attributes
    ----------
    name, value_reference
        FMU name and value reference.
    causality, variability
        FMI 2.0 strings (``"parameter"``, ``"input"``, ``"output"``, ``"local"`` ...; ``"fixed"``,
        ``"tunable"``, ``"continuous"`` ...).
    type
        ``"Real"``, ``"Integer"``, ``"Boolean"``, ``"String"`` or ``"Enumeration"``.
    unit
        Declared unit, or None.
    start
        Start value (converted to the type), or None.
    description
        Free text.
    depends_on
        Outputs only: names of the variables the output depends on directly (declared
        ``dependencies``); None when not declared, which FMI reads as "depends on all inputs".
    base_unit
        The unit's SI base-unit exponents and scaling from the FMU's UnitDefinitions, as
        ``(kg, m, s, A, K, mol, cd, rad, factor, offset)``; None when the FMU defines none.
    """

    name: str
    value_reference: int
    causality: str
    variability: str
    type: str = "Real"
    unit: str | None = None
    start: Value | None = None
    description: str = ""
    depends_on: tuple[str, ...] | None = None
    base_unit: tuple[float, ...] | None = None


@runtime_checkable
class Slave(Protocol):
    """The interface the master drives (see the module docstring for the call sequence)."""

    name: str
    variables: Mapping[str, Variable]
    log: Sequence[LogMessage]

    def bind(self, inputs: Sequence[str], outputs: Sequence[str]) -> None:
        """Fix the variables written by ``set_inputs`` and read by ``get_outputs`` (any causality)."""

    def setup(self, start_time: float, stop_time: float, parameters: Mapping[str, Value]) -> None:
        """Instantiate, set up the experiment, apply parameters and enter initialisation mode."""

    def exit_initialization(self) -> None:
        """Leave initialisation mode."""

    def set_inputs(self, values: np.ndarray) -> None:
        """Write the bound inputs (float64 array in ``bind`` order)."""

    def get_outputs(self, out: np.ndarray) -> None:
        """Read the bound outputs into ``out`` (float64 array in ``bind`` order)."""

    def do_step(self, t: float, h: float) -> None:
        """Advance from communication point ``t`` by ``h``."""

    def terminate(self) -> None:
        """End the simulation (the instance stays allocated)."""

    def free(self) -> None:
        """Release the instance and its resources (idempotent)."""


# ------------------------------------------------------------------------------------ FMI 2.0


def free_instance(fmu: Any) -> None:
    """fmi2FreeInstance on an fmpy ``FMU2Slave`` without unloading its shared library.

    fmpy's ``freeInstance`` also dlcloses the library. A pythonfmu library stays mapped anyway (its
    interpreter thread and C++ unique symbols pin it), so the dlclose only costs a reload of the
    handle; keeping the handle makes repeated runs in one process cheaper. Plain ``freeInstance`` is
    safe too: the exit-time double release of pythonfmu 0.7 is repaired in the FMU binaries
    (:mod:`fmus.unload_fix`).
    """
    fmu.fmi2FreeInstance(fmu.component)


def _count_errors(log: Iterable[LogMessage]) -> int:
    return sum(1 for m in log if m.status in ("ERROR", "FATAL"))


#: argument types of the bare fmi2DoStep through ctypes; the bare fmi2Get*/fmi2Set* through ctypes have
#: none: they are passed ready ctypes objects (component, value references, count, values), which ctypes
#: passes without converting
_DO_STEP_ARGS = (ctypes.c_void_p, ctypes.c_double, ctypes.c_double, ctypes.c_int)
#: exported by the softarm C binary (fmus/c/python_host/fmi2_python_host.c): every call takes the GIL itself
_KEEPS_GIL_SYMBOL = "softarm_fmu_keeps_gil"
#: exported by the softarm C binary: its hot FMI functions as Python built-ins
_PYTHON_API_SYMBOL = "softarm_fmu_python_api"
#: the FMI functions of the stepping hot path
HOT_FUNCTIONS = (
    *(f"fmi2{op}{kind}" for kind in ("Real", "Integer", "Boolean") for op in ("Get", "Set")),
    "fmi2DoStep",
)


def _symbol(fmu: Any, name: str) -> Any:
    try:
        return getattr(getattr(fmu, "dll", None), name, None)
    except AttributeError:  # ctypes raises it for a missing symbol
        return None


def keeps_gil(fmu: Any) -> bool:
    """Whether the FMU's binary takes Python's GIL for the whole of every call (the softarm binary).

    Calling such a binary without releasing the GIL first changes nothing for other threads (they could
    not run during the call anyway) and saves a release and a re-acquisition per call; any other binary
    is called as ctypes does by default, with the GIL released.
    """
    return _symbol(fmu, _KEEPS_GIL_SYMBOL) is not None


def _raw(fmu: Any, name: str, keep_gil: bool = False) -> Callable[..., int]:
    """The bare C function ``name`` of an fmpy FMU through ctypes: returns the status, no wrapper.

    ``fmi2DoStep`` takes ``(component, t, h, noSetFMUStatePriorToCurrentPoint)`` as Python numbers;
    ``fmi2Get*`` and ``fmi2Set*`` take ctypes objects only: ``(c_void_p component, c_uint array,
    c_size_t n, values array or c_void_p address)``.
    """
    function = _symbol(fmu, name)
    if function is None:
        raise FMULoadError(f"the FMU's binary has no function {name}")
    factory = ctypes.PYFUNCTYPE if keep_gil else ctypes.CFUNCTYPE
    if name == "fmi2DoStep":
        return factory(ctypes.c_int, *_DO_STEP_ARGS)(ctypes.cast(function, ctypes.c_void_p).value)
    bare = factory(ctypes.c_int)(ctypes.cast(function, ctypes.c_void_p).value)
    bare.argtypes = None  # the ctypes objects are passed as they are (no per-call conversion)
    return bare


def bare_function(fmu: Any, name: str, *argtypes: Any) -> Callable[..., int]:
    """The C function ``name`` of an fmpy FMU's binary, taking ``argtypes`` and returning the FMI
    status, without fmpy's wrapper (a function object of its own: fmpy's are not changed)."""
    function = _symbol(fmu, name)
    if function is None:
        raise FMULoadError(f"the FMU's binary has no function {name}")
    factory = ctypes.PYFUNCTYPE if keeps_gil(fmu) else ctypes.CFUNCTYPE
    return factory(ctypes.c_int, *argtypes)(ctypes.cast(function, ctypes.c_void_p).value)


@dataclass(frozen=True)
class BareFunctions:
    """The FMI functions of the hot path of one loaded FMU binary, and how their arguments are passed.

    For the softarm binary these are the binary's own built-ins (``softarm_fmu_python_api``): the same
    FMI functions, called as a compiled host calls them, without ctypes' libffi work per call; they take
    the component and the array addresses as ints. For any other binary they are ctypes functions
    (:func:`_raw`), whose value functions take ctypes objects.
    """

    functions: Mapping[str, Callable[..., int]]
    addresses: bool  # True: the value functions take ints (addresses), False: ctypes objects

    def values_args(self, component: int, vrs: Any, count: int, values: Any) -> tuple[Any, ...]:
        """The arguments of ``fmi2Get<T>``/``fmi2Set<T>``: ``vrs`` a ctypes ``c_uint`` array, ``values``
        a ctypes array or an address (int) of the values."""
        if self.addresses:
            address = values if isinstance(values, int) else ctypes.addressof(values)
            return (component, ctypes.addressof(vrs), count, address)
        return (
            ctypes.c_void_p(component),
            vrs,
            ctypes.c_size_t(count),
            ctypes.c_void_p(values) if isinstance(values, int) else values,
        )


def bare_functions(fmu: Any, names: Sequence[str] = HOT_FUNCTIONS) -> BareFunctions:
    """The :class:`BareFunctions` ``names`` (default: :data:`HOT_FUNCTIONS`) of an instantiated fmpy FMU
    (see there)."""
    api = _symbol(fmu, _PYTHON_API_SYMBOL)
    if api is not None:
        getter = ctypes.PYFUNCTYPE(ctypes.py_object)(ctypes.cast(api, ctypes.c_void_p).value)
        try:
            builtins = getter()
        except ValueError:  # NULL: no interpreter yet (not instantiated), the ctypes path then
            builtins = None
        if isinstance(builtins, dict) and all(name in builtins for name in names):
            return BareFunctions({name: builtins[name] for name in names}, addresses=True)
    gil = keeps_gil(fmu)
    return BareFunctions({name: _raw(fmu, name, gil) for name in names}, addresses=False)


@dataclass(frozen=True)
class HotCalls:
    """One exchange of an :class:`FMUSlave` as bare calls, for a master that makes them itself.

    Every call returns the FMI status; a status above warning is the error ``fail(call, status)``
    (what :meth:`FMUSlave.set_inputs`, :meth:`~FMUSlave.do_step` and :meth:`~FMUSlave.get_outputs`
    raise). The values go to and come from the arrays given to :meth:`FMUSlave.hot_calls`.
    """

    sets: tuple[tuple[Callable[..., int], tuple[Any, ...], str], ...]  # (function, arguments, call)
    do_step: Callable[..., int]  # do_step(component, t, h, 1)
    component: Any
    gets: tuple[tuple[Callable[..., int], tuple[Any, ...], str], ...]  # (function, arguments, call)
    #: after the gets: ``out[where] = view`` for the values read into a buffer (an Integer output)
    scatters: tuple[tuple[np.ndarray, Any, np.ndarray], ...]
    fail: Callable[[str, int], SlaveCallError]


@dataclass(frozen=True)
class StateCalls:
    """The FMU-state functions of one FMI version, each ``(C name, fmpy's method)``: the C name is the
    one an error names (:class:`~orchestrator.errors.SlaveCallError`)."""

    get: tuple[str, str]
    set: tuple[str, str]
    free: tuple[str, str]
    serialize: tuple[str, str]
    deserialize: tuple[str, str]


#: FMI 2.0's (:class:`FMUSlave`)
FMI2_STATE_CALLS = StateCalls(
    get=("fmi2GetFMUstate", "getFMUstate"),
    set=("fmi2SetFMUstate", "setFMUstate"),
    free=("fmi2FreeFMUstate", "freeFMUstate"),
    serialize=("fmi2SerializeFMUstate", "serializeFMUstate"),
    deserialize=("fmi2DeSerializeFMUstate", "deSerializeFMUstate"),
)


class FMUSlaveBase:
    """What the constructor of every slave of an FMU file does first, whatever its FMI version and
    interface (:class:`FMUSlave`, :class:`~orchestrator.fmi3.FMI3Slave` and their model-exchange
    subclasses): the description read, the interface checked (the subclass's ``_capabilities``), the
    FMU validated, every variable's value reference there, the log set up. The parameters are
    :class:`FMUSlave`'s. And what they share after it: the checked call of an FMI function, and the
    FMU-state methods over the functions of the slave's FMI version (``_state_calls``).

    Raises
    ------
    FMULoadError
        The interface is not the slave's (``_capabilities``), validation problems (all listed), or a
        variable without a value reference.
    """

    def __init__(
        self,
        path: str | Path,
        name: str,
        *,
        validate: bool,
        logging_on: bool,
        max_log: int,
        unpacked: str | Path | None,
    ) -> None:
        self.path = Path(path)
        #: the folder the FMU was unpacked into already (orchestrator.archive.unpack), used as it is and
        #: left in place; None: unpacked into a temporary folder by setup, removed when the slave is freed
        self._unpacked = Path(unpacked) if unpacked is not None else None
        self.name = name
        interface = fmu_interface(self.path)
        capabilities = self._capabilities(interface)
        if validate:
            from fmpy.validation import validate_fmu

            problems = validate_fmu(str(self.path))
            if problems:
                raise FMULoadError(
                    f"{self.path}: fmpy validation found {len(problems)} problem(s):\n"
                    + "\n".join(f"  - {p}" for p in problems)
                )
        unreferenced = [v.name for v in interface.variables.values() if v.value_reference is None]
        if unreferenced:
            raise FMULoadError(
                f"{self.path}: cannot read modelDescription.xml: no valueReference of {unreferenced[0]!r}"
            )
        self.interface = interface
        #: the FMU's element of the interface this slave runs (``_capabilities``)
        self._element = capabilities
        #: what fmpy's loader needs (FMU2Slave, FMU3Model ...): the GUID (FMI 3.0: the instantiation
        #: token) and the interface's model identifier
        self._guid = interface.guid
        self._model_identifier = capabilities.model_identifier
        self._logging_on = logging_on
        self.log: deque[LogMessage] = deque(maxlen=max_log)
        #: every warning or worse, apart from :attr:`log` (where chatty INFO lines would push them out)
        self.warnings: list[LogMessage] = []
        self.warnings_dropped = 0  # beyond MAX_WARNINGS
        self._fmu: Any = None
        self._unzip: Path | None = None
        self._fatal = False

    def _capabilities(self, interface: FMUInterface) -> Any:
        """The FMU's element of the interface this slave runs; FMULoadError if it has none."""
        raise NotImplementedError

    def _checked(self, call: str, fn: Callable[..., Any], *args: Any, **kwargs: Any) -> Any:
        """``fn(*args, **kwargs)``, fmpy's call of the FMI function ``call``; a refusal (or any error of
        fmpy's, e.g. "Failed to instantiate model") as the SlaveCallError naming ``call``."""
        from fmpy.fmi1 import FMICallException

        try:
            return fn(*args, **kwargs)
        except FMICallException as exc:
            self._fatal = self._fatal or exc.status >= 4
            raise SlaveCallError(call, exc.status) from exc
        except SlaveCallError:
            raise
        except Exception as exc:  # e.g. "Failed to instantiate model"
            raise SlaveCallError(call, 3) from exc

    # -- FMU state -----------------------------------------------------------------------
    #: the FMU-state functions of the slave's FMI version
    _state_calls: StateCalls

    def _state_call(self, function: tuple[str, str], *args: Any) -> Any:
        """Call the FMU-state ``function`` (of :attr:`_state_calls`) of the instance."""
        name, method = function
        return self._checked(name, getattr(self._fmu, method), *args)

    def get_state(self) -> Any:
        """fmi2GetFMUstate (fmi3GetFMUState): a copy of the instance's state (free it with
        :meth:`free_state`)."""
        return self._state_call(self._state_calls.get)

    def set_state(self, state: Any) -> None:
        """fmi2SetFMUstate (fmi3SetFMUState): the instance back in ``state`` (from :meth:`get_state`).
        The records of an FMI 3.0 slave (its mode, a next event time the FMU announced) are not part of
        an FMU state: set one taken at the same kind of point (after a step)."""
        self._state_call(self._state_calls.set, state)

    def free_state(self, state: Any) -> None:
        """fmi2FreeFMUstate (fmi3FreeFMUState)."""
        self._state_call(self._state_calls.free, state)

    def serialize_state(self) -> bytes:
        """The instance's state now as bytes (fmi2GetFMUstate, fmi2SerializeFMUstate, then
        fmi2FreeFMUstate; FMI 3.0's likewise): what a snapshot keeps (:mod:`orchestrator.snapshot`)."""
        state = self.get_state()
        try:
            return bytes(self._state_call(self._state_calls.serialize, state))
        finally:
            self.free_state(state)

    def restore_state(self, data: bytes) -> None:
        """The instance back in the state :meth:`serialize_state` gave (of an instance of the same FMU,
        in any process; of an FMI 3.0 slave, after a step): fmi2DeSerializeFMUstate, fmi2SetFMUstate,
        fmi2FreeFMUstate (FMI 3.0's likewise)."""
        state = self._state_call(self._state_calls.deserialize, bytes(data))
        try:
            self.set_state(state)
        finally:
            self.free_state(state)


class FMUSlave(FMUSlaveBase):
    """An FMI 2.0 co-simulation FMU driven through fmpy.

    Parameters
    ----------
    path
        The ``.fmu`` file.
    name
        Instance name.
    validate
        Run ``fmpy.validation.validate_fmu`` and refuse the FMU if it reports problems.
    logging_on
        Passed to ``fmi2Instantiate``.
    max_log
        Number of log messages kept (the most recent) in :attr:`log`. Messages are stored as the FMU
        passes them: printf-style arguments of C FMUs are not expanded (see ``_make_callbacks``).
    unpacked
        The folder the FMU was unpacked into already (:func:`orchestrator.archive.unpack`), used as it
        is and left in place; None: unpacked into a temporary folder by :meth:`setup`, removed by
        :meth:`free`.

    Raises
    ------
    FMULoadError
        Not FMI 2.0, no co-simulation interface (:class:`~orchestrator.model_exchange.ModelExchangeSlave`
        runs model exchange), or validation problems (all listed).
    """

    def __init__(
        self,
        path: str | Path,
        name: str,
        *,
        validate: bool = True,
        logging_on: bool = True,
        max_log: int = 200,
        unpacked: str | Path | None = None,
    ) -> None:
        super().__init__(
            path, name, validate=validate, logging_on=logging_on, max_log=max_log, unpacked=unpacked
        )
        interface = self.interface
        deps = {u.name: u.dependencies for u in interface.outputs}
        base_units = {name: base.as_tuple() for name, base in interface.base_units.items()}
        self.variables: dict[str, Variable] = {
            v.name: Variable(
                v.name,
                int(v.value_reference or 0),
                v.causality,
                v.variability,
                v.type,
                v.unit,
                typed_start(v.start, v.type),
                v.description,
                deps.get(v.name),
                base_units.get(v.unit) if v.unit else None,
            )
            for v in interface.variables.values()
        }
        self._bare: BareFunctions | None = None
        self._do_step: Callable[..., int] | None = None
        self._in = _Channel(self, ())
        self._out = _Channel(self, ())

    #: the FMI 2.0 interface this slave runs (the FMU's element ``CoSimulation``)
    kind = "co-simulation"
    #: the functions of FMUSlaveBase's FMU-state methods (get_state ... restore_state)
    _state_calls = FMI2_STATE_CALLS

    def _capabilities(self, interface: FMUInterface) -> Any:
        """The FMU's element of the interface this slave runs; FMULoadError if it has none."""
        if interface.fmi_version != "2.0" or interface.co_simulation is None:
            kinds = " and ".join(interface.kinds) or "no interface"
            hint = (
                " (the master runs a model-exchange FMU as a ModelExchangeSlave, integrating it itself)"
                if interface.fmi_version == "2.0" and interface.model_exchange is not None
                else ""
            )
            raise FMULoadError(
                f"{self.path}: is an FMI {interface.fmi_version} FMU ({kinds}); FMUSlave runs FMI 2.0 "
                f"co-simulation FMUs only (FMI 3.0 ones: orchestrator.fmi3.FMI3Slave){hint}"
            )
        return interface.co_simulation

    def _fmpy_class(self) -> Any:
        """fmpy's class of an instance of this interface."""
        from fmpy.fmi2 import FMU2Slave

        return FMU2Slave

    # -- set-up ---------------------------------------------------------------------------
    def bind(self, inputs: Sequence[str], outputs: Sequence[str]) -> None:
        self._in = _Channel(self, inputs)
        self._out = _Channel(self, outputs)
        # the hot path calls the channels directly (one Python call less per exchange)
        self.set_inputs = self._in.write  # type: ignore[method-assign]
        self.get_outputs = self._out.read  # type: ignore[method-assign]
        if self._bare is not None:
            self._in.attach(self._fmu.component, self._bare)
            self._out.attach(self._fmu.component, self._bare)

    def setup(self, start_time: float, stop_time: float, parameters: Mapping[str, Value]) -> None:
        if self._fmu is None:  # else an instance kept and reset (:meth:`reset`): set up again as it is
            self._instantiate()
        self._checked(
            "fmi2SetupExperiment",
            self._fmu.setupExperiment,
            tolerance=self._tolerance(),
            startTime=start_time,
            stopTime=stop_time,
        )
        self.set_values(parameters)
        self._checked("fmi2EnterInitializationMode", self._fmu.enterInitializationMode)
        if self._bare is None:  # kept over a reset: the same binary's functions, the same component
            self._bare = bare_functions(self._fmu, self._hot_functions)
        self._in.attach(self._fmu.component, self._bare)
        self._out.attach(self._fmu.component, self._bare)
        self._do_step = self._bare.functions.get("fmi2DoStep")
        self._component = self._fmu.component

    def _instantiate(self) -> None:
        """Unpack the FMU, load its binary and instantiate it."""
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
        self._callbacks = self._make_callbacks()
        self._checked(
            "fmi2Instantiate", self._fmu.instantiate, loggingOn=self._logging_on, callbacks=self._callbacks
        )

    def reset(self) -> None:
        """fmi2Reset: the instance as just instantiated, to serve another run (bind, setup ... again)
        without unpacking, loading and instantiating the FMU anew (:class:`~orchestrator.pool.SlavePool`).

        Its log and kept warnings start empty, as a new instance's do.

        Raises
        ------
        SlaveCallError
            The instance is not set up, or fmi2Reset failed (free it then).
        """
        if self._fmu is None or self._fatal:
            raise SlaveCallError("fmi2Reset (no live instance)", 3)
        self._checked("fmi2Reset", self._fmu.reset)
        self.log.clear()
        self.warnings.clear()
        self.warnings_dropped = 0

    #: the bare FMI functions of the exchange (:class:`BareFunctions`)
    _hot_functions = HOT_FUNCTIONS

    def _tolerance(self) -> float | None:
        """The tolerance given to fmi2SetupExperiment (None: not defined)."""
        return None

    def exit_initialization(self) -> None:
        errors_before = _count_errors(self.log)
        self._checked("fmi2ExitInitializationMode", self._fmu.exitInitializationMode)
        # an FMU that logs an error while returning OK (pythonfmu FMUs cannot return fmi2Error from
        # exitInitializationMode without crashing the process) has still failed to initialise
        if _count_errors(self.log) > errors_before:
            raise SlaveCallError("fmi2ExitInitializationMode (error logged)", 3)

    def _make_callbacks(self) -> Any:
        from fmpy import calloc, free
        from fmpy.fmi2 import (
            fmi2CallbackAllocateMemoryTYPE,
            fmi2CallbackFreeMemoryTYPE,
            fmi2CallbackFunctions,
            fmi2CallbackLoggerTYPE,
        )

        def logger(env: Any, instance: bytes, status: int, category: bytes, message: bytes) -> None:
            with contextlib.suppress(Exception):  # never let an exception cross the C boundary
                entry = LogMessage.of_code(
                    (instance or b"").decode(errors="replace"),
                    status,
                    (category or b"").decode(errors="replace"),
                    (message or b"").decode(errors="replace").rstrip(),
                )
                self.log.append(entry)
                if status >= 1:  # warning, discard, error, fatal, pending
                    if len(self.warnings) < MAX_WARNINGS:
                        self.warnings.append(entry)
                    else:
                        self.warnings_dropped += 1

        # fmpy's native logger proxy (fmpy.logging.addLoggerProxy) would expand printf-style arguments,
        # but it keeps one target per process: with two FMUs every message reaches the last registered
        # logger. Messages are therefore taken as passed (pythonfmu passes plain text).
        callbacks = fmi2CallbackFunctions()
        callbacks.logger = fmi2CallbackLoggerTYPE(logger)
        callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        return callbacks

    # -- stepping (hot path) -------------------------------------------------------------
    def set_inputs(self, values: np.ndarray) -> None:
        self._in.write(values)

    def get_outputs(self, out: np.ndarray) -> None:
        self._out.read(out)

    def do_step(self, t: float, h: float) -> None:
        status = self._do_step(self._component, t, h, 1)
        if status > _OK_OR_WARNING:
            self._fatal = status >= 4
            raise SlaveCallError("fmi2DoStep", status)

    def hot_calls(self, inputs: np.ndarray, outputs: np.ndarray) -> HotCalls | None:
        """The bare calls of one exchange for a master that makes them itself: the inputs are set from
        the memory of ``inputs``, the outputs read into ``outputs`` (the array the master passes to
        :meth:`get_outputs`). Both arrays must outlive the calls. None when an input needs a conversion
        on the way in (an Integer or Boolean input, positions that are not a slice), ``inputs`` is not a
        contiguous float64 array or the FMU is not set up."""
        if self._bare is None or self._do_step is None:
            return None
        sets: list[tuple[Callable[..., int], tuple[Any, ...], str]] = []
        if self._in.groups:
            if inputs.dtype != np.float64 or not inputs.flags.c_contiguous or not self._in.calls:
                return None
            plan = self._in._plan if inputs is self._in._bound else self._in._make_plan(inputs)
            for _, set_, args, kind, group in plan:
                if group is not None:
                    return None
                sets.append((set_, args, f"fmi2Set{kind}"))
        gets: list[tuple[Callable[..., int], tuple[Any, ...], str]] = []
        scatters: list[tuple[np.ndarray, Any, np.ndarray]] = []
        if self._out.groups:
            if not self._out._bind(outputs):
                return None
            for get, _, args, kind, group in self._out._plan:
                gets.append((get, args, f"fmi2Get{kind}"))
                if group is not None:
                    where = group.span if group.span is not None else group.pos
                    where = slice(None) if self._out.whole else where
                    scatters.append((outputs, where, group.view))
        return HotCalls(
            tuple(sets), self._do_step, self._component, tuple(gets), tuple(scatters), self._failed
        )

    def _failed(self, call: str, status: int) -> SlaveCallError:
        """The error of a bare ``call`` that returned ``status`` (the master's, see :meth:`hot_calls`)."""
        if call == "fmi2DoStep":
            self._fatal = status >= 4
        return SlaveCallError(call, status)

    def set_values(self, values: Mapping[str, Value]) -> None:
        """Set variables by name with fmi2Set<T> (parameters before initialisation, tunable parameters
        and inputs at any time)."""
        for name, value in values.items():
            var = self.variables[name]
            setter = {
                "Real": self._fmu.setReal,
                "Integer": self._fmu.setInteger,
                "Enumeration": self._fmu.setInteger,
                "Boolean": self._fmu.setBoolean,
                "String": self._fmu.setString,
            }[var.type]
            self._checked(f"fmi2Set{var.type} ({name})", setter, [var.value_reference], [value])

    # -- tear-down -----------------------------------------------------------------------
    def terminate(self) -> None:
        if self._fmu is not None and not self._fatal:
            self._checked("fmi2Terminate", self._fmu.terminate)

    def free(self) -> None:
        # the bare functions point into the binary: dropped before it is unloaded
        self._bare = self._do_step = None
        self.bind((), ())
        try:
            if self._fmu is not None:
                fmu, self._fmu = self._fmu, None
                with contextlib.suppress(Exception):
                    free_instance(fmu)
        finally:
            if self._unzip is not None:
                shutil.rmtree(self._unzip, ignore_errors=True)
                self._unzip = None


class _Group:
    """Value references and a ctypes buffer (with a numpy view) for the variables of one FMI type."""

    def __init__(self, kind: str, positions: list[int], vrs: list[int]) -> None:
        self.kind = kind
        self.n = len(vrs)
        self.pos = np.array(positions, dtype=np.intp)
        self.vr = (ctypes.c_uint * self.n)(*vrs)
        self.buffer = ((ctypes.c_double if kind == "Real" else ctypes.c_int) * self.n)()
        self.view = np.ctypeslib.as_array(self.buffer)
        # positions a, a+1, ..., a+n-1: a slice of the caller's array instead of a scatter
        contiguous = positions == list(range(positions[0], positions[0] + self.n)) if positions else False
        self.span = slice(positions[0], positions[0] + self.n) if contiguous else None


#: one call of a channel's plan: get, set, their arguments (component, value references, count, the
#: values: the group's buffer or the address in the bound array), the FMI type, the group if its values
#: go through its buffer (else None: in place)
_Step = tuple[Callable[..., int], Callable[..., int], tuple[Any, ...], str, "_Group | None"]


class _Channel:
    """Pre-computed groups for one direction of exchange of an FMUSlave: one bare ``fmi2Get<Type>`` /
    ``fmi2Set<Type>`` call per FMI type present, on cached arrays (one call in the usual all-Real case).

    The master passes the same array at every step. The first array seen is bound: a Real group whose
    positions form a slice of it is read and written by the FMU in place (its address in that memory,
    no copy); other groups go through the group's buffer. Each call on the bound array runs a plan made
    once; any other array takes the general path through the buffers.
    """

    def __init__(self, slave: FMUSlave, names: Sequence[str]) -> None:
        by_kind: dict[str, tuple[list[int], list[int]]] = {}
        for pos, name in enumerate(names):
            var = slave.variables[name]
            kind = "Integer" if var.type == "Enumeration" else var.type
            by_kind.setdefault(kind, ([], []))
            by_kind[kind][0].append(pos)
            by_kind[kind][1].append(var.value_reference)
        self.groups = [_Group(kind, pos, vrs) for kind, (pos, vrs) in by_kind.items()]
        self.whole = len(self.groups) == 1  # one group covering all positions in order: no scatter
        self.calls: list[tuple[_Group, Callable[..., int], Callable[..., int]]] = []
        self._bound: np.ndarray | None = None  # the array the in-place addresses below point into
        self._plan: tuple[_Step, ...] = ()  # for the bound array
        self._buffered: tuple[_Step, ...] = ()  # for any other array: every group through its buffer

    def attach(self, component: int, bare: BareFunctions) -> None:
        self.bare = bare
        self.component = component
        self.calls = [
            (g, bare.functions[f"fmi2Get{g.kind}"], bare.functions[f"fmi2Set{g.kind}"]) for g in self.groups
        ]
        self._buffered = tuple(
            (get, set_, bare.values_args(component, g.vr, g.n, g.buffer), g.kind, g)
            for g, get, set_ in self.calls
        )
        if self._bound is not None:
            self._plan = self._make_plan(self._bound)

    def _bind(self, values: np.ndarray) -> bool:
        """Bind ``values`` if no array is bound yet and the FMU is attached; whether ``values`` is bound."""
        if self._bound is not None or not self.calls or values.dtype != np.float64:
            return values is self._bound
        if not values.flags.c_contiguous:
            return False
        self._plan = self._make_plan(values)
        self._bound = values  # keeps the memory of the addresses in the plan alive
        return True

    def _make_plan(self, values: np.ndarray) -> tuple[_Step, ...]:
        plan = []
        for (g, get, set_), through_buffer in zip(self.calls, self._buffered, strict=True):
            if g.kind == "Real" and g.span is not None and g.span.stop <= values.size:
                address = values.ctypes.data + g.span.start * values.itemsize
                plan.append(
                    (get, set_, self.bare.values_args(self.component, g.vr, g.n, address), g.kind, None)
                )
            else:
                plan.append(through_buffer)
        return tuple(plan)

    def write(self, values: np.ndarray) -> None:
        plan = self._plan if values is self._bound or self._bind(values) else self._buffered
        for _, set_, args, kind, group in plan:
            if group is not None:
                self._fill(group, values)
            status = set_(*args)
            if status > _OK_OR_WARNING:
                raise SlaveCallError(f"fmi2Set{kind}", status)

    def read(self, out: np.ndarray) -> None:
        plan = self._plan if out is self._bound or self._bind(out) else self._buffered
        for get, _, args, kind, group in plan:
            status = get(*args)
            if status > _OK_OR_WARNING:
                raise SlaveCallError(f"fmi2Get{kind}", status)
            if group is not None:
                self._scatter(group, out)

    def _fill(self, g: _Group, values: np.ndarray) -> None:
        v = values if self.whole else values[g.pos]
        g.view[:] = v if g.kind == "Real" else np.rint(v) if g.kind == "Integer" else v != 0.0

    def _scatter(self, g: _Group, out: np.ndarray) -> None:
        if self.whole:
            out[:] = g.view
        elif g.span is not None:
            out[g.span] = g.view
        else:
            out[g.pos] = g.view


# --------------------------------------------------------------------------------------- fake


class FunctionSlave:
    """An in-process slave around a Python function (for tests and quick experiments).

    Parameters
    ----------
    name
        Instance name.
    outputs
        Output names and their values after initialisation.
    step
        ``step(t, h, inputs) -> outputs``: advance over [t, t + h) with ``inputs`` (all input values by
        name, held constant) and return the outputs at t + h (a subset may be returned; the others keep
        their values). Exceptions propagate to the master, which reports them.
    inputs
        Input names and start values (None: no start value).
    parameters
        Parameter names and default values; current values are in :attr:`parameters`.
    init
        Optional ``init(inputs) -> outputs``, called at ``exit_initialization`` with the inputs set
        during initialisation.
    units
        Unit per variable name.
    types
        Type per variable name (default ``"Real"``), to test type checks.
    feedthrough
        Whether the outputs depend directly on the inputs (declared dependencies: all inputs, or none).
    """

    def __init__(
        self,
        name: str,
        outputs: Mapping[str, float],
        step: Callable[[float, float, Mapping[str, float]], Mapping[str, float]],
        *,
        inputs: Mapping[str, float | None] | None = None,
        parameters: Mapping[str, Value] | None = None,
        init: Callable[[Mapping[str, float]], Mapping[str, float]] | None = None,
        units: Mapping[str, str] | None = None,
        types: Mapping[str, str] | None = None,
        feedthrough: bool = True,
    ) -> None:
        self.name = name
        self._step_fn = step
        self._init_fn = init
        inputs = dict(inputs or {})
        units = dict(units or {})
        types = dict(types or {})
        deps = tuple(inputs) if feedthrough else ()
        table = [(n, "input", "continuous", s) for n, s in inputs.items()]
        table += [(n, "output", "continuous", s) for n, s in outputs.items()]
        table += [(n, "parameter", "fixed", s) for n, s in (parameters or {}).items()]
        self.variables: dict[str, Variable] = {
            n: Variable(
                n, vr, c, v, types.get(n, "Real"), units.get(n), s, "", deps if c == "output" else None
            )
            for vr, (n, c, v, s) in enumerate(table)
        }
        self._inputs = tuple(inputs)
        self.values: dict[str, Any] = {n: v.start for n, v in self.variables.items()}
        self.parameters: dict[str, Value] = dict(parameters or {})
        self.log: list[LogMessage] = []
        self.calls: list[tuple[str, float]] = []  # ("do_step", t) ... for tests of the call sequence
        self._bound_in: tuple[str, ...] = ()
        self._bound_out: tuple[str, ...] = ()

    def bind(self, inputs: Sequence[str], outputs: Sequence[str]) -> None:
        self._bound_in, self._bound_out = tuple(inputs), tuple(outputs)

    def setup(self, start_time: float, stop_time: float, parameters: Mapping[str, Value]) -> None:
        self.parameters.update(parameters)
        self.values.update(parameters)
        self.calls.append(("setup", start_time))

    def exit_initialization(self) -> None:
        if self._init_fn is not None:
            self.values.update(self._init_fn({n: self.values[n] for n in self._inputs}))

    def set_inputs(self, values: np.ndarray) -> None:
        self.values.update(zip(self._bound_in, values.tolist(), strict=True))

    def get_outputs(self, out: np.ndarray) -> None:
        out[:] = [self.values[n] for n in self._bound_out]

    def do_step(self, t: float, h: float) -> None:
        self.calls.append(("do_step", t))
        self.values.update(self._step_fn(t, h, {n: self.values[n] for n in self._inputs}))

    def terminate(self) -> None:
        self.calls.append(("terminate", float("nan")))

    def free(self) -> None:
        self.calls.append(("free", float("nan")))

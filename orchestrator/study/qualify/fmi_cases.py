"""The cases of the ``fmi`` level, each played in a process of its own.

``python -m softarm.orchestrator.study.qualify.fmi_cases CASE FMU CONFIG_JSON`` plays one case on the FMU
through fmpy, as a host would, and prints one JSON line ``{"verdict", "value", "why"}`` last. Before each
FMI call it prints ``call NAME``, so that the parent can name the call during which the process died (a
signal) or stopped answering (a time-out). Inputs are held at their start values (0 without one), the
step is ``CONFIG_JSON["step"]`` [s]; the FMU is the one the parent unpacked once for the qualification
into ``CONFIG_JSON["unpacked"]`` (within the archive limits: :func:`orchestrator.archive.unpack`). A case
that stops on an unexpected error prints its verdict like the others (FAIL, naming the error), never a
traceback.

The cases of an FMI 3.0 FMU are :mod:`.fmi3_cases`: the cases both versions have are written once here,
over a host (:class:`Host`) whose :class:`CaseCalls` name the calls of its FMI version and whose methods
walk its state machine. Expected answers follow FMI 2.0: a value reference
the FMU does not have, a get of the wrong type and a fixed parameter set after initialisation are errors
the FMU must report (a status other than fmi2OK and fmi2Warning). Where the standard leaves the answer
to the FMU (a call in a state where it is not allowed, a NaN input), the case passes and says what the
FMU chose, unless it crashes, hangs or answers a wrong value with fmi2OK.
"""

from __future__ import annotations

import hashlib
import json
import math
import struct
import sys
from abc import ABC, abstractmethod
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

__all__ = ["CASES", "FMI3_NAMES", "CaseCalls", "Host", "play"]

_REFUSED = 2  # fmi2Discard or worse: the call was refused
_NAMES = {0: "fmi2OK", 1: "fmi2Warning", 2: "fmi2Discard", 3: "fmi2Error", 4: "fmi2Fatal", 5: "fmi2Pending"}
#: the same for FMI 3.0 (the cases of :mod:`.fmi3_cases`)
FMI3_NAMES = {0: "fmi3OK", 1: "fmi3Warning", 2: "fmi3Discard", 3: "fmi3Error", 4: "fmi3Fatal"}


@dataclass(frozen=True)
class CaseCalls:
    """What the cases' FMI calls and statuses are called in one FMI version (the cases make the same
    calls in both).

    Attributes
    ----------
    prefix
        Of every C function: ``"fmi2"``, ``"fmi3"``.
    standard
        The standard's name in a message: ``"FMI 2.0"``.
    real
        The type of the FMU's floats in the names of their get and set: ``"Real"``, ``"Float64"``.
    fmu_state
        How the FMU state is spelled in the names of its calls: ``"FMUstate"``, ``"FMUState"``.
    deserialize
        The name of the deserialization call, without the prefix.
    statuses
        The status names, by their number.
    """

    prefix: str
    standard: str
    real: str
    fmu_state: str
    deserialize: str
    statuses: Mapping[int, str]

    def name(self, function: str) -> str:
        """The C name of ``function`` (without prefix, e.g. ``"Terminate"``)."""
        return self.prefix + function

    def status(self, status: int) -> str:
        """The name of ``status`` (the number itself for one the version does not have)."""
        return self.statuses.get(status, str(status))


FMI2_CALLS = CaseCalls("fmi2", "FMI 2.0", "Real", "FMUstate", "DeSerializeFMUstate", _NAMES)


class Host(ABC):
    """One FMU opened by fmpy, its instances created with a logger that keeps every message; what the
    cases both FMI versions have need of it (the variables, the calls, the walk through the states)."""

    #: the names of the calls in the host's FMI version
    calls: CaseCalls

    def __init__(self, path: str, config: dict[str, Any]) -> None:
        from ...interface import fmu_interface

        self.interface = fmu_interface(path)
        self.variables = list(self.interface.variables.values())
        self.unzip = str(config["unpacked"])  # the copy the parent unpacked once (orchestrator.archive)
        self.step = float(config["step"])
        self.log: list[str] = []
        self.reals = [v for v in self.variables if v.type == "Real"]  # scalar Float64 in FMI 3.0
        self.inputs = [v for v in self.reals if v.causality == "input"]
        self.outputs = [v for v in self.reals if v.causality == "output"]

    def play(self, slave: Any, function: str, *args: Any, **kwargs: Any) -> Any:
        """Make the call ``function`` (without prefix) of fmpy's ``slave``, announced (:func:`call`)."""
        method = getattr(slave, function[0].lower() + function[1:])
        return call(self.calls.name(function), method, *args, **kwargs)

    def status_of(self, slave: Any, function: str, *args: Any) -> int:
        """The status of one call (:func:`status_of`)."""
        try:
            self.play(slave, function, *args)
        except _StatusError as exc:
            return exc.status
        return 0

    @abstractmethod
    def instance(self, name: str = "qualify") -> Any:
        """A new instance (fmpy's slave object)."""

    def _slave(self, fmpy_class: Any, name: str) -> Any:
        """fmpy's object of a co-simulation instance ``name`` of the unpacked FMU (not instantiated)."""
        return fmpy_class(
            guid=self.interface.guid,
            unzipDirectory=self.unzip,
            modelIdentifier=self.interface.co_simulation.model_identifier,
            instanceName=name,
        )

    @abstractmethod
    def start(self, slave: Any) -> None:
        """``slave`` initialised, the inputs at their start values."""

    @abstractmethod
    def run(self, slave: Any, steps: int, first: int = 0) -> list[float]:
        """Step ``steps`` times from step index ``first``; every output after each step, in order."""

    def free(self, slave: Any) -> None:
        self.play(slave, "FreeInstance")

    def whole_run(self, steps: int) -> list[float]:
        """A new instance initialised, stepped ``steps`` times, terminated and freed: its outputs
        (:meth:`run`)."""
        slave = self.instance()
        self.start(slave)
        values = self.run(slave, steps)
        self.play(slave, "Terminate")
        self.free(slave)
        return values

    def reset(self, slave: Any) -> None:
        """``slave`` back to the state it was instantiated in."""
        self.play(slave, "Reset")

    def get_state(self, slave: Any) -> Any:
        return self.play(slave, f"Get{self.calls.fmu_state}")

    def set_state(self, slave: Any, state: Any) -> None:
        self.play(slave, f"Set{self.calls.fmu_state}", state)

    def same(self, a: list[float], b: list[float]) -> bool:
        """Whether two runs' outputs are the same (:func:`_same`: bit for bit)."""
        return _same(a, b)

    @abstractmethod
    def lifecycle(self) -> str:
        """What the lifecycle case went through (its verdict's why)."""


class _Host(Host):
    """An FMI 2.0 FMU."""

    calls = FMI2_CALLS

    def __init__(self, path: str, config: dict[str, Any]) -> None:
        super().__init__(path, config)
        self._callbacks: list[Any] = []

    def instance(self, name: str = "qualify") -> Any:
        import fmpy
        from fmpy.fmi2 import (
            FMU2Slave,
            fmi2CallbackAllocateMemoryTYPE,
            fmi2CallbackFreeMemoryTYPE,
            fmi2CallbackFunctions,
            fmi2CallbackLoggerTYPE,
        )

        def logger(env: Any, inst: Any, status: int, category: Any, message: bytes) -> None:
            self.log.append(f"[{status}] {(message or b'').decode(errors='replace')}")

        callbacks = fmi2CallbackFunctions()
        callbacks.logger = fmi2CallbackLoggerTYPE(logger)
        callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(fmpy.calloc)
        callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(fmpy.free)
        self._callbacks.append(callbacks)  # alive as long as the process
        slave = self._slave(FMU2Slave, name)
        call("fmi2Instantiate", slave.instantiate, loggingOn=True, callbacks=callbacks)
        return slave

    def start(self, slave: Any) -> None:
        call("fmi2SetupExperiment", slave.setupExperiment, startTime=0.0)
        call("fmi2EnterInitializationMode", slave.enterInitializationMode)
        self.hold_inputs(slave)
        call("fmi2ExitInitializationMode", slave.exitInitializationMode)

    def hold_inputs(self, slave: Any) -> None:
        if self.inputs:
            values = [float(v.start) if v.start is not None else 0.0 for v in self.inputs]
            call("fmi2SetReal", slave.setReal, [v.value_reference for v in self.inputs], values)

    def run(self, slave: Any, steps: int, first: int = 0) -> list[float]:
        """Step ``steps`` times from step index ``first``; every output after each step, in order."""
        trace: list[float] = []
        vrs = [v.value_reference for v in self.outputs]
        for k in range(first, first + steps):
            self.hold_inputs(slave)
            call("fmi2DoStep", slave.doStep, k * self.step, self.step)
            if vrs:
                trace += call("fmi2GetReal", slave.getReal, vrs)
        return trace

    def lifecycle(self) -> str:
        return "setup, initialisation, steps, terminate, free in order"


def call(name: str, fn: Callable[..., Any], *args: Any, **kwargs: Any) -> Any:
    """Announce the call (for the parent, should it die here), make it; raise ``_StatusError`` if refused."""
    from fmpy.fmi1 import FMICallException

    print(f"call {name}", flush=True)
    try:
        return fn(*args, **kwargs)
    except FMICallException as exc:
        raise _StatusError(name, int(exc.status)) from None


def status_of(name: str, fn: Callable[..., Any], *args: Any, **kwargs: Any) -> int:
    """The status of one call (0 OK, 1 warning, 2 discard, 3 error, 4 fatal)."""
    try:
        call(name, fn, *args, **kwargs)
    except _StatusError as exc:
        return exc.status
    return 0


class _StatusError(Exception):
    """An FMI call answered with a status of discard or worse."""

    def __init__(self, call_name: str, status: int) -> None:
        names = FMI3_NAMES if call_name.startswith("fmi3") else _NAMES
        super().__init__(f"{call_name} returned {names.get(status, status)}")
        self.call_name, self.status = call_name, status


def _result(verdict: str, value: str, why: str) -> dict[str, str]:
    return {"verdict": verdict, "value": value, "why": why}


def _finite(values: list[float]) -> bool:
    return all(math.isfinite(v) for v in values)


def _bits(values: list[float]) -> bytes:
    return struct.pack(f"<{len(values)}d", *values)


def _same(a: list[float], b: list[float]) -> bool:
    """Bit for bit: a NaN equals the same NaN (``==`` never holds for one), 0.0 differs from -0.0."""
    return _bits(a) == _bits(b)


def _digest(values: list[float]) -> str:
    return hashlib.sha256(_bits(values)).hexdigest()[:16]


# ------------------------------------------------------------------------------------------- cases
# (the cases of both FMI versions; the names of the calls are the host's: Host.calls)
def instantiate_free(host: Host, config: dict[str, Any]) -> dict[str, str]:
    cycles = int(config.get("cycles", 3))
    for _ in range(cycles):
        host.free(host.instance())
    # two instances alive at once, freed in the order they were made
    first, second = host.instance("first"), host.instance("second")
    host.free(first)
    host.free(second)
    return _result("PASS", f"{cycles + 2} instances", "each instantiated and freed, two at once among them")


def smoke(host: Host, config: dict[str, Any]) -> dict[str, str]:
    slave = host.instance()
    host.start(slave)
    host.free(slave)
    return _result("PASS", "initialised", "instantiated, initialised and freed")


def lifecycle(host: Host, config: dict[str, Any]) -> dict[str, str]:
    trace = host.whole_run(int(config["steps"]))
    if not _finite(trace):
        return _result(
            "FAIL", "non-finite output", f"an output was NaN or infinite with {host.calls.status(0)}"
        )
    return _result("PASS", f"{config['steps']} steps", host.lifecycle())


def reset(host: Host, config: dict[str, Any]) -> dict[str, str]:
    steps = int(config["steps"])
    slave = host.instance()
    host.start(slave)
    first = host.run(slave, steps)
    host.reset(slave)
    host.start(slave)
    second = host.run(slave, steps)
    host.play(slave, "Terminate")
    host.free(slave)
    reset_call = host.calls.name("Reset")
    if not host.same(first, second):
        return _result(
            "FAIL", "outputs differ", f"a run after {reset_call} differs from the first ({steps} steps)"
        )
    return _result("PASS", "identical", f"a run after {reset_call} repeats the first bit for bit")


def out_of_order(host: Host, config: dict[str, Any]) -> dict[str, str]:
    names = host.calls
    slave = host.instance()
    found = []
    step = host.status_of(slave, "DoStep", 0.0, host.step)
    found.append(f"{names.name('DoStep')} before initialisation: {names.status(step)}")
    leave = host.status_of(slave, "ExitInitializationMode")
    found.append(
        f"{names.name('ExitInitializationMode')} before {names.name('EnterInitializationMode')}: "
        f"{names.status(leave)}"
    )
    host.free(slave)
    refused = step >= _REFUSED and leave >= _REFUSED
    chose = (
        "refused both"
        if refused
        else f"tolerated ({names.standard} calls these host errors; the FMU may choose)"
    )
    return _result("PASS", "refused" if refused else "tolerated", f"{chose}: {'; '.join(found)}")


def unknown_vr(host: Host, config: dict[str, Any]) -> dict[str, str]:
    names = host.calls
    used = {v.value_reference for v in host.variables if v.value_reference is not None}
    vr = max(used, default=0) + 1000
    slave = host.instance()
    host.start(slave)
    get = host.status_of(slave, f"Get{names.real}", [vr])
    put = host.status_of(slave, f"Set{names.real}", [vr], [1.0])
    host.free(slave)
    answers = (
        f"{names.name('Get' + names.real)}: {names.statuses[get]}, "
        f"{names.name('Set' + names.real)}: {names.statuses[put]}"
    )
    if get < _REFUSED or put < _REFUSED:
        return _result(
            "FAIL", answers, f"value reference {vr} does not exist, yet a call on it was not refused"
        )
    return _result("PASS", answers, f"value reference {vr} (none such) refused by get and set")


def fixed_after_init(host: Host, config: dict[str, Any]) -> dict[str, str]:
    names = host.calls
    fixed = [v for v in host.reals if v.causality == "parameter" and v.variability == "fixed"]
    if not fixed:
        return _result("N/A", "-", f"the FMU has no fixed {names.real} parameter")
    var = fixed[0]
    value = float(var.start) if var.start is not None else 0.0
    slave = host.instance()
    host.start(slave)
    status = host.status_of(slave, f"Set{names.real}", [var.value_reference], [value * 1.5 + 1.0])
    host.free(slave)
    if status < _REFUSED:
        return _result(
            "FAIL", names.statuses[status], f"the fixed parameter {var.name} was set after initialisation"
        )
    return _result(
        "PASS", names.statuses[status], f"setting the fixed parameter {var.name} after initialisation refused"
    )


def fmu_state(host: Host, config: dict[str, Any]) -> dict[str, str]:
    names = host.calls
    cs = host.interface.co_simulation
    if not cs.can_get_and_set_fmu_state:
        return _result("N/A", "-", f"canGetAndSet{names.fmu_state} is false")
    steps = int(config["steps"])
    slave = host.instance()
    host.start(slave)
    host.run(slave, steps)
    state = host.get_state(slave)
    ahead = host.run(slave, steps, steps)
    host.set_state(slave, state)
    again = host.run(slave, steps, steps)
    checked = "get/set"
    serialized = again
    if cs.can_serialize_fmu_state:
        data = host.play(slave, f"Serialize{names.fmu_state}", state)
        copy = host.play(slave, names.deserialize, data)
        host.set_state(slave, copy)
        serialized = host.run(slave, steps, steps)
        host.play(slave, f"Free{names.fmu_state}", copy)
        checked = "get/set and serialize/deserialize"
    host.play(slave, f"Free{names.fmu_state}", state)
    host.free(slave)
    if not (host.same(ahead, again) and host.same(ahead, serialized)):
        return _result("FAIL", "outputs differ", f"the steps after a restored state differ ({checked})")
    return _result("PASS", "identical", f"{checked}: the steps after a restored state repeat bit for bit")


def trace(host: Host, config: dict[str, Any]) -> dict[str, str]:
    values = host.whole_run(int(config["steps"]))
    return _result("PASS", _digest(values), f"{len(values)} output values")


# ------------------------------------------------------------------------------------------- FMI 2.0's own
def wrong_type(host: Host, config: dict[str, Any]) -> dict[str, str]:
    taken = {v.value_reference for v in host.variables if v.type in ("Integer", "Enumeration", "Boolean")}
    candidates = [v for v in host.outputs if v.value_reference not in taken]
    if not candidates:
        return _result("N/A", "-", "every Real output's value reference is also an Integer or Boolean one")
    var = candidates[0]
    slave = host.instance()
    host.start(slave)
    as_int = status_of("fmi2GetInteger", slave.getInteger, [var.value_reference])
    as_bool = status_of("fmi2GetBoolean", slave.getBoolean, [var.value_reference])
    host.free(slave)
    answers = f"fmi2GetInteger: {_NAMES[as_int]}, fmi2GetBoolean: {_NAMES[as_bool]}"
    if as_int < _REFUSED or as_bool < _REFUSED:
        return _result(
            "FAIL", answers, f"the Real output {var.name} was read as another type without an error"
        )
    return _result("PASS", answers, f"the Real output {var.name} cannot be read as Integer or Boolean")


def nan_input(host: Host, config: dict[str, Any]) -> dict[str, str]:
    if not host.inputs:
        return _result("N/A", "-", "the FMU has no Real input")
    var = host.inputs[0]
    slave = host.instance()
    host.start(slave)
    put = status_of("fmi2SetReal", slave.setReal, [var.value_reference], [math.nan])
    stepped = status_of("fmi2DoStep", slave.doStep, 0.0, host.step) if put < _REFUSED else None
    outputs: list[float] = []
    if stepped is not None and stepped < _REFUSED and host.outputs:
        outputs = call("fmi2GetReal", slave.getReal, [v.value_reference for v in host.outputs])
    host.free(slave)
    if put >= _REFUSED:
        return _result("PASS", "refused at set", f"NaN on {var.name}: fmi2SetReal returned {_NAMES[put]}")
    if stepped is not None and stepped >= _REFUSED:
        return _result("PASS", "refused at step", f"NaN on {var.name}: fmi2DoStep returned {_NAMES[stepped]}")
    if not _finite(outputs):
        return _result(
            "FAIL", "NaN output, fmi2OK", f"NaN on {var.name} accepted and passed on to the outputs"
        )
    return _result(
        "PASS", "accepted", f"NaN on {var.name} accepted; the outputs stay finite (the FMU's choice)"
    )


CASES: dict[str, Callable[[Host, dict[str, Any]], dict[str, str]]] = {
    "smoke": smoke,
    "instantiate-free": instantiate_free,
    "lifecycle": lifecycle,
    "reset": reset,
    "out-of-order": out_of_order,
    "unknown-vr": unknown_vr,
    "wrong-type": wrong_type,
    "fixed-after-init": fixed_after_init,
    "nan-input": nan_input,
    "fmu-state": fmu_state,
    "trace": trace,
}


def play(host_class: type[Host], cases: Mapping[str, Callable[..., dict[str, str]]], argv: list[str]) -> int:
    """Play the case ``argv[0]`` on the FMU ``argv[1]`` (config: the JSON ``argv[2]``) over a
    ``host_class`` host and print its verdict as one JSON line, with the last messages of the FMU's log:
    a refused call and an unexpected error too (FAIL, naming it), never a traceback. The ``main`` of
    both FMI versions' case modules."""
    case, path, config = argv[0], argv[1], json.loads(argv[2])
    names = host_class.calls
    host: Host | None = None
    try:
        host = host_class(path, config)
        result = cases[case](host, config)
    except _StatusError as exc:
        result = _result("FAIL", names.status(exc.status), f"{exc} (expected {names.status(0)})")
    except Exception as exc:  # fmpy or the FMU raised: the case's verdict, in one line (no traceback)
        text = " ".join(str(exc).split())[:300]
        result = _result("FAIL", type(exc).__name__, f"the case stopped: {type(exc).__name__}: {text}")
    result["log"] = host.log[-20:] if host is not None else []
    print(json.dumps(result), flush=True)
    return 0


def main(argv: list[str]) -> int:
    return play(_Host, CASES, argv)


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))

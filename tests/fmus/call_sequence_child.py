"""One bad FMI call sequence on a built softarm FMU, run by a host as users write one (fmpy, ctypes).

``python call_sequence_child.py FMU OTHER_FMU CASE`` plays ``CASE`` (a function below) on an instance of
``FMU`` and prints one JSON line: the status the offending call returned and what was logged during it.
Then it keeps the process busy the way hosts do after an error: more calls on the instance, fmi2Reset
and a complete run of it, a second instance, ``gc.collect()``, fmi2FreeInstance of both, and a normal
interpreter exit (``clean`` is the last line). Used by ``test_call_sequences.py``; each case runs in its
own process, so that a corrupted heap or a crash shows in that case alone.
"""

from __future__ import annotations

import gc
import json
import sys
from collections.abc import Callable
from typing import Any

import fmpy
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import (
    FMU2Slave,
    fmi2CallbackAllocateMemoryTYPE,
    fmi2CallbackFreeMemoryTYPE,
    fmi2CallbackFunctions,
    fmi2CallbackLoggerTYPE,
)

H = 1e-3  # the communication step both FMUs accept (the controller's T)


class Instance:
    """One FMU instance through fmpy's FMU2Slave, with its log kept and every call's status taken."""

    def __init__(self, path: str, name: str, guid: str | None = None) -> None:
        self.md = fmpy.read_model_description(path)
        self.vr = {v.name: v.valueReference for v in self.md.modelVariables}
        self.log: list[tuple[int, str]] = []

        def logger(env: Any, inst: Any, status: int, category: Any, message: bytes) -> None:
            self.log.append((status, (message or b"").decode(errors="replace")))

        callbacks = fmi2CallbackFunctions()
        callbacks.logger = fmi2CallbackLoggerTYPE(logger)
        callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(fmpy.calloc)
        callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(fmpy.free)
        self._callbacks = callbacks  # kept alive as long as the instance
        self.slave = FMU2Slave(
            guid=guid or self.md.guid,
            unzipDirectory=fmpy.extract(path),
            modelIdentifier=self.md.coSimulation.modelIdentifier,
            instanceName=name,
        )
        self.slave.instantiate(loggingOn=True, callbacks=callbacks)

    def call(self, fn: Callable[..., Any], *args: Any, **kwargs: Any) -> tuple[int, Any, list[str]]:
        """``(status, value, messages logged with status >= warning)`` of one call."""
        before = len(self.log)
        try:
            value, status = fn(*args, **kwargs), 0
        except FMICallException as exc:
            value, status = None, exc.status
        return status, value, [m for s, m in self.log[before:] if s >= 1]

    def start(self) -> None:
        self.slave.setupExperiment(startTime=0.0)
        self.slave.enterInitializationMode()
        self.slave.exitInitializationMode()

    def run(self, steps: int) -> list[float]:
        for k in range(steps):
            self.slave.doStep(k * H, H)
        return self.slave.getReal([self.a_real("output")])

    def a_real(self, causality: str) -> int:
        return next(
            v.valueReference for v in self.md.modelVariables if v.type == "Real" and v.causality == causality
        )


# ---------------------------------------------------------------------------------------- the cases
# Each returns (status, value, messages) of the offending call and may add facts to ``extra``.


def get_real_unknown_vr(fmu: Instance, other: str, extra: dict) -> tuple:
    fmu.start()
    return fmu.call(fmu.slave.getReal, [99999])


def set_real_unknown_vr(fmu: Instance, other: str, extra: dict) -> tuple:
    fmu.start()
    return fmu.call(fmu.slave.setReal, [99999], [1.0])


def get_integer_of_a_real(fmu: Instance, other: str, extra: dict) -> tuple:
    fmu.start()
    return fmu.call(fmu.slave.getInteger, [fmu.a_real("output")])


def get_boolean_of_a_real(fmu: Instance, other: str, extra: dict) -> tuple:
    fmu.start()
    return fmu.call(fmu.slave.getBoolean, [fmu.a_real("output")])


def get_string_of_a_real(fmu: Instance, other: str, extra: dict) -> tuple:
    fmu.start()
    return fmu.call(fmu.slave.getString, [fmu.a_real("output")])


def set_integer_of_a_real(fmu: Instance, other: str, extra: dict) -> tuple:
    fmu.start()
    return fmu.call(fmu.slave.setInteger, [fmu.a_real("input")], [1])


def set_real_of_an_output(fmu: Instance, other: str, extra: dict) -> tuple:
    fmu.start()
    vr = fmu.a_real("output")
    before = fmu.slave.getReal([vr])
    result = fmu.call(fmu.slave.setReal, [vr], [123.0])
    extra["unchanged"] = fmu.slave.getReal([vr]) == before
    return result


def _set_fixed_after_init(fmu: Instance, name: str, value: float, extra: dict) -> tuple:
    fmu.start()
    before = fmu.slave.getReal([fmu.vr[name]])
    result = fmu.call(fmu.slave.setReal, [fmu.vr[name]], [value])
    extra["unchanged"] = fmu.slave.getReal([fmu.vr[name]]) == before
    fmu.run(2)  # the model still steps, on the value it was initialised with
    return result


def set_m1_after_init(fmu: Instance, other: str, extra: dict) -> tuple:
    return _set_fixed_after_init(fmu, "m1", -1.0, extra)


def set_lambda1_after_init(fmu: Instance, other: str, extra: dict) -> tuple:
    return _set_fixed_after_init(fmu, "Lambda1", -1.0, extra)


def set_t_after_init(fmu: Instance, other: str, extra: dict) -> tuple:
    return _set_fixed_after_init(fmu, "T", 0.5, extra)


def set_string_option_after_init(fmu: Instance, other: str, extra: dict) -> tuple:
    fmu.start()
    return fmu.call(fmu.slave.setString, [fmu.vr["stiffness_source"]], ["no_such_option"])


def do_step_after_terminate(fmu: Instance, other: str, extra: dict) -> tuple:
    fmu.start()
    fmu.run(1)
    fmu.slave.terminate()
    return fmu.call(fmu.slave.doStep, H, H)


def second_exit_initialization_mode(fmu: Instance, other: str, extra: dict) -> tuple:
    fmu.start()
    return fmu.call(fmu.slave.exitInitializationMode)


def setup_experiment_after_init(fmu: Instance, other: str, extra: dict) -> tuple:
    fmu.start()
    result = fmu.call(fmu.slave.setupExperiment, startTime=5.0)
    fmu.run(2)  # still at t = 0: the time did not move
    return result


def do_step_before_exit_initialization(fmu: Instance, other: str, extra: dict) -> tuple:
    fmu.slave.setupExperiment(startTime=0.0)
    fmu.slave.enterInitializationMode()
    return fmu.call(fmu.slave.doStep, 0.0, H)


def do_step_before_initialization(fmu: Instance, other: str, extra: dict) -> tuple:
    return fmu.call(fmu.slave.doStep, 0.0, H)


def terminate_before_initialization(fmu: Instance, other: str, extra: dict) -> tuple:
    return fmu.call(fmu.slave.terminate)


def do_step_wrong_time(fmu: Instance, other: str, extra: dict) -> tuple:
    fmu.start()
    return fmu.call(fmu.slave.doStep, 0.5, H)


def do_step_negative_size(fmu: Instance, other: str, extra: dict) -> tuple:
    fmu.start()
    return fmu.call(fmu.slave.doStep, 0.0, -H)


def deserialize_garbage(fmu: Instance, other: str, extra: dict) -> tuple:
    fmu.start()
    return fmu.call(fmu.slave.deSerializeFMUstate, b"\x00garbage, not a state\xff" * 3)


def set_state_of_another_fmu(fmu: Instance, other: str, extra: dict) -> tuple:
    stranger = Instance(other, "stranger")
    stranger.start()
    state = stranger.slave.getFMUstate()
    fmu.start()
    result = fmu.call(fmu.slave.setFMUstate, state)
    stranger.slave.freeFMUstate(state)
    stranger.slave.terminate()
    stranger.slave.freeInstance()
    return result


def set_serialized_state_of_another_fmu(fmu: Instance, other: str, extra: dict) -> tuple:
    stranger = Instance(other, "stranger")
    stranger.start()
    state = stranger.slave.getFMUstate()
    blob = stranger.slave.serializeFMUstate(state)
    stranger.slave.freeFMUstate(state)
    fmu.start()
    foreign = fmu.slave.deSerializeFMUstate(blob)
    result = fmu.call(fmu.slave.setFMUstate, foreign)
    fmu.slave.freeFMUstate(foreign)
    stranger.slave.terminate()
    stranger.slave.freeInstance()
    return result


def set_partial_state(fmu: Instance, other: str, extra: dict) -> tuple:
    fmu.start()
    state = fmu.slave.getFMUstate()
    content = json.loads(bytes(fmu.slave.serializeFMUstate(state)))
    fmu.slave.freeFMUstate(state)
    first = next(iter(content))  # the first variable (m1 / R1) is missing
    del content[first]
    partial = fmu.slave.deSerializeFMUstate(json.dumps(content).encode())
    result = fmu.call(fmu.slave.setFMUstate, partial)
    fmu.slave.freeFMUstate(partial)
    return result


def _set_edited_state(fmu: Instance, edit) -> tuple:
    """fmi2SetFMUstate of this FMU's own serialized state, its JSON text edited by ``edit``."""
    fmu.start()
    state = fmu.slave.getFMUstate()
    text = bytes(fmu.slave.serializeFMUstate(state)).decode()
    fmu.slave.freeFMUstate(state)
    edited = fmu.slave.deSerializeFMUstate(edit(text).encode())
    result = fmu.call(fmu.slave.setFMUstate, edited)
    fmu.slave.freeFMUstate(edited)
    return result


def set_state_with_a_non_finite_real(fmu: Instance, other: str, extra: dict) -> tuple:
    def nan_first(text: str) -> str:
        content = json.loads(text)
        content[next(iter(content))] = float("nan")  # the first variable (m1 / R1); json writes NaN
        return json.dumps(content)

    return _set_edited_state(fmu, nan_first)


def set_state_with_a_repeated_key(fmu: Instance, other: str, extra: dict) -> tuple:
    def repeated(text: str) -> str:
        first = next(iter(json.loads(text)))
        return text.rstrip().removesuffix("}") + f', "{first}": NaN}}'  # the key again, last

    return _set_edited_state(fmu, repeated)


def controller_nan_measured_stiffness(fmu: Instance, other: str, extra: dict) -> tuple:
    fmu.slave.setupExperiment(startTime=0.0)
    fmu.slave.enterInitializationMode()
    fmu.slave.setString([fmu.vr["stiffness_source"]], ["measured"])
    fmu.slave.exitInitializationMode()
    fmu.slave.setReal([fmu.vr["S1"]], [float("nan")])
    return fmu.call(fmu.slave.doStep, 0.0, H)


def plant_huge_step(fmu: Instance, other: str, extra: dict) -> tuple:
    fmu.start()
    return fmu.call(fmu.slave.doStep, 0.0, 1e7)


def controller_huge_step(fmu: Instance, other: str, extra: dict) -> tuple:
    fmu.start()
    return fmu.call(fmu.slave.doStep, 0.0, 1e7)


def controller_tiny_sample_period(fmu: Instance, other: str, extra: dict) -> tuple:
    fmu.slave.setupExperiment(startTime=0.0)
    fmu.slave.enterInitializationMode()
    fmu.slave.setReal([fmu.vr["T"]], [1e-12])
    fmu.slave.exitInitializationMode()
    return fmu.call(fmu.slave.doStep, 0.0, H)


def plant_tiny_h_max(fmu: Instance, other: str, extra: dict) -> tuple:
    fmu.slave.setupExperiment(startTime=0.0)
    fmu.slave.enterInitializationMode()
    fmu.slave.setReal([fmu.vr["h_max"]], [1e-300])
    result = fmu.call(fmu.slave.exitInitializationMode)
    extra["then_do_step"] = fmu.call(fmu.slave.doStep, 0.0, H)[0::2]
    return result


def controller_huge_velocity(fmu: Instance, other: str, extra: dict) -> tuple:
    fmu.start()
    fmu.slave.setReal([fmu.vr["q1dot"]], [1e300])
    result = fmu.call(fmu.slave.doStep, 0.0, H)
    extra["pressures"] = fmu.slave.getReal([fmu.vr[n] for n in ("P1a", "P1b", "nu1")])
    return result


def wrong_guid(fmu: Instance, other: str, extra: dict) -> tuple:
    stranger = Instance.__new__(Instance)  # its log survives a failed fmi2Instantiate
    try:
        Instance.__init__(stranger, sys.argv[1], "wrong guid", guid="{00000000-0000-0000-0000-000000000000}")
    except Exception as exc:  # fmpy: "Failed to instantiate model" when fmi2Instantiate returns NULL
        extra["host_error"] = str(exc)
        return (3, None, [m for s, m in stranger.log if s >= 1])
    return (0, None, [m for s, m in stranger.log if s >= 1])


def main() -> None:
    path, other, case = sys.argv[1], sys.argv[2], sys.argv[3]
    fmu = Instance(path, "victim")
    extra: dict[str, Any] = {}
    status, value, messages = globals()[case](fmu, other, extra)
    report: dict[str, Any] = {"status": status, "messages": messages, **extra}
    if isinstance(value, list):
        report["value"] = [v.decode(errors="replace") if isinstance(v, bytes) else v for v in value]
    # keep the process busy: the instance again, reset and a whole run, a second instance, gc, free
    # (a call allowed in every state: a get is refused in the instantiated state some cases end in)
    report["after"] = fmu.call(fmu.slave.getFMUstate)[0]
    report["reset"] = fmu.call(fmu.slave.reset)[0]
    fmu.start()
    report["rerun"] = fmu.run(3)
    second = Instance(path, "second")
    second.start()
    report["second"] = second.run(3)
    gc.collect()
    second.slave.terminate()
    second.slave.freeInstance()
    fmu.slave.terminate()
    fmu.slave.freeInstance()
    gc.collect()
    print(json.dumps(report))
    print("clean")


if __name__ == "__main__":
    main()

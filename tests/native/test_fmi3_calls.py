"""The FMI 3.0 native FMUs' calls in every state of FMI 3.0's state machine (``fmus/fmi3_states.py``, the
table the C layer's masks are generated from), for co-simulation, co-simulation with event mode (the
controller) and Model Exchange (the plant); bad arguments, each refused with a message that names what is
wrong; FMI 3.0's end of an instance after an error; logging; and every path under valgrind."""

from __future__ import annotations

import ctypes
import math
import sys
from collections.abc import Callable
from pathlib import Path

import pytest
from fmpy.fmi3 import fmi3Float64, fmi3IntervalQualifier, fmi3ValueReference
from softarm.fmus.fmi3_states import CS_CALL_STATES, ME_CALL_STATES, STATES, STEP_MODE
from softarm.fmus.model_exchange_states import CONTINUOUS_TIME_MODE, EVENT_MODE
from softarm.fmus.slave_base import INITIALIZATION_MODE, INSTANTIATED, TERMINATED

OK, ERR, DISCARD = 0, 3, 2

#: (class, interface, eventModeUsed) and the states an instance of it can reach
CONFIGURATIONS = {
    "plant CS": (
        ("SoftArmPlant", "CoSimulation", False),
        (INSTANTIATED, INITIALIZATION_MODE, STEP_MODE, TERMINATED),
    ),
    "controller CS, event mode": (("SoftArmController", "CoSimulation", True), (*STATES[:4], TERMINATED)),
    "plant ME": (
        ("SoftArmPlant", "ModelExchange", False),
        (INSTANTIATED, INITIALIZATION_MODE, EVENT_MODE, CONTINUOUS_TIME_MODE, TERMINATED),
    ),
}
#: calls whose state check has its own tests (they need a state or seeds of the right kind)
OWN_TESTS = {
    "fmi3SetFMUState",
    "fmi3FreeFMUState",
    "fmi3SerializedFMUStateSize",
    "fmi3SerializeFMUState",
    "fmi3DeserializeFMUState",
}
#: the calls of a model without clocks (refused for any value reference: the bad-argument test)
CLOCK_CALLS = {"fmi3GetClock", "fmi3SetClock", "fmi3GetIntervalDecimal", "fmi3GetShiftDecimal"}


def _call(d, name: str) -> Callable[[], object]:
    """A well-formed call of ``name`` for the driver's FMU (the state check is all that can refuse it)."""
    f, x4 = d.fmu, (ctypes.c_double * 4)(0.85, 1.3, 0.0, 0.0)
    plant = "P1a" in d.vr and "m1" in d.vr
    an_input = d.vr["P1a"] if plant else d.vr["q1"]
    clock = (fmi3ValueReference * 1)(d.vr.get("sample_clock", 0))
    calls: dict[str, Callable[[], object]] = {
        "fmi3EnterInitializationMode": lambda: f.enterInitializationMode(startTime=0.0),
        "fmi3ExitInitializationMode": lambda: f.exitInitializationMode(),
        "fmi3Terminate": lambda: f.terminate(),
        "fmi3Reset": lambda: f.reset(),
        "fmi3SetDebugLogging": lambda: f.setDebugLogging(True, []),
        "fmi3GetFloat64": lambda: f.getFloat64([an_input]),
        "fmi3GetInt32": lambda: f.getInt32([]),
        "fmi3GetBoolean": lambda: f.getBoolean([]),
        "fmi3GetString": lambda: f.getString([]),
        "fmi3SetFloat64": lambda: f.setFloat64([an_input], [1.0e5 if plant else 0.85]),
        "fmi3SetInt32": lambda: f.setInt32([], []),
        "fmi3SetBoolean": lambda: f.setBoolean([], []),
        "fmi3SetString": lambda: f.setString([], []),
        "fmi3GetFMUState": lambda: f.freeFMUState(f.getFMUState()),
        "fmi3GetDirectionalDerivative": lambda: f.getDirectionalDerivative(
            [d.vr["S1"]], [d.vr["q1_0"]], [1.0]
        ),
        "fmi3UpdateDiscreteStates": lambda: f.updateDiscreteStates(),
        "fmi3GetClock": lambda: f.getClock(list(clock)),
        "fmi3SetClock": lambda: f.setClock(list(clock), [True]),
        "fmi3GetIntervalDecimal": lambda: f.getIntervalDecimal(
            clock, (fmi3Float64 * 1)(), (fmi3IntervalQualifier * 1)()
        ),
        "fmi3GetShiftDecimal": lambda: f.getShiftDecimal(clock, (fmi3Float64 * 1)()),
        "fmi3EnterEventMode": lambda: f.enterEventMode(),
        "fmi3EnterStepMode": lambda: f.enterStepMode(),
        "fmi3DoStep": lambda: f.doStep(0.0, 1e-3),
        "fmi3EnterContinuousTimeMode": lambda: f.enterContinuousTimeMode(),
        "fmi3CompletedIntegratorStep": lambda: f.completedIntegratorStep(),
        "fmi3SetTime": lambda: f.setTime(0.5),
        "fmi3SetContinuousStates": lambda: f.setContinuousStates(x4, 4),
        "fmi3GetContinuousStateDerivatives": lambda: f.getContinuousStateDerivatives(
            (ctypes.c_double * 4)(), 4
        ),
        "fmi3GetEventIndicators": lambda: f.getEventIndicators((ctypes.c_double * 4)(), 4),
        "fmi3GetContinuousStates": lambda: f.getContinuousStates((ctypes.c_double * 4)(), 4),
        "fmi3GetNominalsOfContinuousStates": lambda: f.getNominalsOfContinuousStates(
            (ctypes.c_double * 4)(), 4
        ),
        "fmi3GetNumberOfContinuousStates": lambda: f.getNumberOfContinuousStates(),
        "fmi3GetNumberOfEventIndicators": lambda: f.getNumberOfEventIndicators(),
    }
    return calls[name]


def _cases():
    for label, ((name, interface, _), states) in CONFIGURATIONS.items():
        table = ME_CALL_STATES if interface == "ModelExchange" else CS_CALL_STATES
        for call in table:
            if call in OWN_TESTS or (call in CLOCK_CALLS and name != "SoftArmController"):
                continue
            if call == "fmi3GetDirectionalDerivative" and name != "SoftArmPlant":
                continue
            for state in states:
                yield pytest.param(label, call, state, id=f"{label}-{call}-{state}".replace(" ", "_"))


@pytest.mark.parametrize(("config", "call", "state"), list(_cases()))
def test_each_call_is_allowed_exactly_in_the_states_of_the_table(
    config: str, call: str, state: str, open_fmi3
):
    (name, interface, event_mode), _ = CONFIGURATIONS[config]
    d = open_fmi3(name, interface, event_mode)
    d.to(state)
    table = ME_CALL_STATES if interface == "ModelExchange" else CS_CALL_STATES
    before = len(d.log)
    status = d.status(_call(d, call))
    refusal = f"{call} is not allowed in state '{state}'"
    # a setter checks its variables first: the variable's message says when it can be set
    variable_refusal = f"{call}: " if call.startswith("fmi3Set") else refusal
    refused = [
        m
        for m in d.messages()[before:]
        if m.startswith(refusal) or (m.startswith(variable_refusal) and m.endswith(f"not in state '{state}'"))
    ]
    without_event_mode = interface == "CoSimulation" and not event_mode and call == "fmi3EnterEventMode"
    if state in table[call] and without_event_mode:
        # the instance's own limit: no event mode unless instantiated with eventModeUsed
        assert status == ERR and d.messages()[before:] == [
            "fmi3EnterEventMode: this co-simulation instance was created with eventModeUsed = false"
        ]
    elif state in table[call]:
        assert refused == [] and status == OK, (status, d.messages()[before:])
    else:
        assert status == ERR and len(refused) == 1, (status, d.messages()[before:])
        # FMI 3.0 has no error state: an error ends the instance
        assert d.status(lambda: d.fmu.getFloat64([0])) == OK
        assert d.status(d.fmu.terminate) == ERR
        assert d.messages()[-1] == "fmi3Terminate is not allowed in state 'terminated'"


def test_the_table_covers_every_call_the_binaries_export(native3_fmus: dict[str, Path]) -> None:
    """Every FMI 3.0 call is in the table or refused as unsupported, whatever the state: the calls the
    header declares are all exported (fmpy loads each one) and the table names only real calls."""
    from fmpy.fmi3 import FMU3Model

    declared = {n for n in dir(FMU3Model) if n.startswith("fmi3") and n != "fmi3GetVersion"}
    in_table = set(CS_CALL_STATES) | set(ME_CALL_STATES)
    unsupported = {
        "fmi3InstantiateModelExchange",
        "fmi3InstantiateCoSimulation",
        "fmi3InstantiateScheduledExecution",
        "fmi3FreeInstance",
        "fmi3GetNumberOfVariableDependencies",
        "fmi3GetVariableDependencies",
        "fmi3GetAdjointDerivative",
        "fmi3EnterConfigurationMode",
        "fmi3ExitConfigurationMode",
        "fmi3EvaluateDiscreteStates",
        "fmi3GetOutputDerivatives",
        "fmi3ActivateModelPartition",
        "fmi3GetIntervalFraction",
        "fmi3GetShiftFraction",
        "fmi3SetIntervalDecimal",
        "fmi3SetIntervalFraction",
        "fmi3SetShiftDecimal",
        "fmi3SetShiftFraction",
        *(f"fmi3{x}{t}" for x in ("Get", "Set") for t in ("Float32", "Int8", "UInt8", "Int16", "UInt16")),
        *(f"fmi3{x}{t}" for x in ("Get", "Set") for t in ("UInt32", "Int64", "UInt64", "Binary")),
    }
    assert in_table <= declared, in_table - declared
    assert declared == in_table | unsupported, declared ^ (in_table | unsupported)


@pytest.mark.parametrize(
    ("call", "why"),
    [
        ("fmi3GetAdjointDerivative", "providesAdjointDerivatives = false"),
        ("fmi3EnterConfigurationMode", "it has no structural parameters"),
        ("fmi3EvaluateDiscreteStates", "providesEvaluateDiscreteStates = false"),
        ("fmi3GetOutputDerivatives", "maxOutputDerivativeOrder = 0"),
        ("fmi3SetIntervalDecimal", "the clock's interval is constant"),
    ],
)
def test_unsupported_calls_say_so_and_end_the_instance(call: str, why: str, open_fmi3) -> None:
    d = open_fmi3("SoftArmController", event_mode=True)
    d.to(EVENT_MODE)
    lib = d.fmu.dll
    function = getattr(lib, call)
    function.restype = ctypes.c_int
    argv = {
        "fmi3GetAdjointDerivative": (None, 0, None, 0, None, 0, None, 0),
        "fmi3EnterConfigurationMode": (),
        "fmi3EvaluateDiscreteStates": (),
        "fmi3GetOutputDerivatives": (None, 0, None, None, 0),
        "fmi3SetIntervalDecimal": (None, 0, None),
    }[call]
    assert function(ctypes.c_void_p(d.fmu.component), *argv) == ERR
    assert d.messages()[-1] == f"{call} is not supported by SoftArmControllerNative3 ({why})"
    assert d.status(d.fmu.enterStepMode) == ERR  # terminated


def test_interface_calls_are_refused_in_the_other_interface(open_fmi3) -> None:
    me = open_fmi3("SoftArmPlant", "ModelExchange")
    me.to(EVENT_MODE)
    lib = me.fmu.dll
    lib.fmi3EnterStepMode.restype = ctypes.c_int
    assert lib.fmi3EnterStepMode(ctypes.c_void_p(me.fmu.component)) == ERR
    assert me.messages()[-1] == (
        "fmi3EnterStepMode is not a call of Model Exchange: this instance is Model Exchange "
        "(fmi3InstantiateModelExchange)"
    )
    cs = open_fmi3("SoftArmPlant")
    cs.to(STEP_MODE)
    lib = cs.fmu.dll
    lib.fmi3GetNumberOfContinuousStates.restype = ctypes.c_int
    n = ctypes.c_size_t()
    assert lib.fmi3GetNumberOfContinuousStates(ctypes.c_void_p(cs.fmu.component), ctypes.byref(n)) == ERR
    assert cs.messages()[-1].startswith("fmi3GetNumberOfContinuousStates is not a call of co-simulation")
    # an FMU state of the co-simulation instance is refused by the Model Exchange one
    cs2 = open_fmi3("SoftArmPlant")
    cs2.to(STEP_MODE)
    state = cs2.fmu.getFMUState()
    me2 = open_fmi3("SoftArmPlant", "ModelExchange")
    me2.to(CONTINUOUS_TIME_MODE)
    assert me2.status(lambda: me2.fmu.setFMUState(state)) == ERR
    assert (
        "taken in state 'step mode' of a co-simulation instance; this one is Model Exchange"
        in me2.messages()[-1]
    )
    cs2.fmu.freeFMUState(state)


def test_instantiation_refusals_name_the_reason(native3_fmus, native3_unzipped) -> None:
    import fmpy
    from fmpy.fmi3 import FMU3Model, FMU3Slave

    log: list[str] = []

    def logger(env, status, category, message):
        log.append(message.decode())

    def slave(name: str, **kw):
        md = fmpy.read_model_description(str(native3_fmus[name]))
        args = {
            "guid": md.guid,
            "unzipDirectory": native3_unzipped[name],
            "modelIdentifier": f"{name}Native3",
        }
        return FMU3Slave(**{**args, "instanceName": "x", **kw})

    with pytest.raises(Exception, match="Failed to instantiate"):
        slave("SoftArmPlant", guid="{not-the-token}").instantiate(loggingOn=True, logMessage=logger)
    assert log[-1].startswith(
        "fmi3InstantiateCoSimulation: instantiationToken '{not-the-token}' does not match"
    )
    with pytest.raises(Exception, match="Failed to instantiate"):
        slave("SoftArmPlant").instantiate(loggingOn=True, eventModeUsed=True, logMessage=logger)
    assert log[-1] == (
        "fmi3InstantiateCoSimulation: eventModeUsed = true, but SoftArmPlantNative3 has no event mode "
        "(hasEventMode = false)"
    )
    with pytest.raises(Exception, match="Failed to instantiate"):
        slave("TorquePulse").instantiate(loggingOn=True, requiredIntermediateVariables=[0], logMessage=logger)
    assert "requiredIntermediateVariables given" in log[-1]
    md = fmpy.read_model_description(str(native3_fmus["SoftArmController"]))
    model = FMU3Model(
        guid=md.guid,
        unzipDirectory=native3_unzipped["SoftArmController"],
        modelIdentifier="SoftArmControllerNative3",
        instanceName="x",
    )
    with pytest.raises(Exception, match="Failed to instantiate"):
        model.instantiate(loggingOn=True, logMessage=logger)
    assert log[-1] == (
        "fmi3InstantiateModelExchange: SoftArmControllerNative3 is a co-simulation FMU "
        "(no ModelExchange element)"
    )
    with pytest.raises(Exception, match="Failed to instantiate"):
        slave("TorquePulse", instanceName=" ").instantiate(loggingOn=True, logMessage=logger)
    assert log[-1] == "fmi3InstantiateCoSimulation: instanceName must be a non-empty string"
    # with logging off the FMU says nothing (FMI 3.0: the logger only for enabled categories)
    n = len(log)
    with pytest.raises(Exception, match="Failed to instantiate"):
        slave("SoftArmPlant", guid="{x}").instantiate(loggingOn=False, logMessage=logger)
    assert len(log) == n


def _nvalues_mismatch(d):
    vr, values = (fmi3ValueReference * 1)(0), (fmi3Float64 * 2)()
    return d.fmu.fmi3SetFloat64(d.fmu.component, vr, 1, values, 2)


def _seed_count_mismatch(d):
    one = (fmi3ValueReference * 1)(d.vr["S1"])
    known = (fmi3ValueReference * 1)(d.vr["q1"])
    return d.fmu.fmi3GetDirectionalDerivative(
        d.fmu.component, one, 1, known, 1, (fmi3Float64 * 1)(1.0), 1, (fmi3Float64 * 2)(), 2
    )


PLANT_CS, PLANT_ME, CLOCKED = (
    ("SoftArmPlant", {}),
    ("SoftArmPlant", {"interface": "ModelExchange"}),
    (
        "SoftArmController",
        {"event_mode": True},
    ),
)
#: (FMU, state, the call, the start of its message; {name} is the value reference of variable name)
BAD_ARGUMENTS = [
    (
        PLANT_CS,
        INSTANTIATED,
        _nvalues_mismatch,
        "fmi3SetFloat64: nValues = 2, but the 1 value references are scalars",
    ),
    (
        PLANT_CS,
        STEP_MODE,
        lambda d: d.fmu.getFloat64([10_000]),
        "fmi3GetFloat64: value reference 10000 does not exist",
    ),
    (
        PLANT_CS,
        STEP_MODE,
        lambda d: d.fmu.getInt32([d.vr["m1"]]),
        "fmi3GetInt32: value reference {m1} is m1, a Float64",
    ),
    (
        PLANT_CS,
        STEP_MODE,
        lambda d: d.fmu.getInt64([d.vr["m1"]]),
        "fmi3GetInt64: SoftArmPlantNative3 has no Int64 variables (Float64, Int32, Boolean and String "
        "only): value reference {m1} is m1, a Float64 variable",
    ),
    (
        PLANT_CS,
        STEP_MODE,
        lambda d: d.fmu.setFloat64([d.vr["der(q1)"]], [1.0]),
        "fmi3SetFloat64: value reference {der_q1} is der(q1), a state derivative computed from the states "
        "and inputs: it cannot be set",
    ),
    (
        PLANT_CS,
        STEP_MODE,
        lambda d: d.fmu.setFloat64([d.vr["time"]], [1.0]),
        "fmi3SetFloat64: value reference {time} is time, the independent variable",
    ),
    (
        PLANT_CS,
        STEP_MODE,
        lambda d: d.fmu.setFloat64([d.vr["m1"]], [2.0]),
        "fmi3SetFloat64: m1 (value reference {m1}) is a fixed parameter and can be set only before "
        "fmi3ExitInitializationMode, not in state 'step mode'",
    ),
    (
        PLANT_CS,
        STEP_MODE,
        lambda d: d.fmu.setFloat64([d.vr["q1"]], [2.0]),
        "fmi3SetFloat64: q1 (value reference {q1}) has causality output: it cannot be set",
    ),
    (
        PLANT_CS,
        STEP_MODE,
        lambda d: d.fmu.doStep(0.0, 0.0),
        "fmi3DoStep at t = 0.0 s: communicationStepSize = 0.0 s must be finite and > 0",
    ),
    (
        PLANT_CS,
        STEP_MODE,
        lambda d: d.fmu.doStep(0.5, 1e-3),
        "fmi3DoStep at t = 0.5 s, but this FMU is at t = 0.0 s",
    ),
    (
        PLANT_CS,
        STEP_MODE,
        lambda d: d.fmu.getClock([0]),
        "fmi3GetClock: value reference 0 is not a clock (SoftArmPlantNative3 has no clocks)",
    ),
    (
        PLANT_CS,
        INSTANTIATED,
        lambda d: d.fmu.enterInitializationMode(startTime=1.0, stopTime=0.5),
        "fmi3EnterInitializationMode: stopTime = 0.5 s must be >= startTime = 1.0 s",
    ),
    (
        PLANT_CS,
        INSTANTIATED,
        lambda d: (
            d.fmu.enterInitializationMode(startTime=0.0, stopTime=1e-3),
            d.fmu.exitInitializationMode(),
            d.fmu.doStep(0.0, 2e-3),
        ),
        "fmi3DoStep at t = 0.0 s: the step ends past stopTime = 0.001 s",
    ),
    (
        PLANT_CS,
        STEP_MODE,
        lambda d: d.fmu.setDebugLogging(True, ["logNothing"]),
        "fmi3SetDebugLogging: category 'logNothing' is not one of the LogCategories",
    ),
    (
        PLANT_CS,
        STEP_MODE,
        lambda d: d.fmu.getDirectionalDerivative([d.vr["m1"]], [d.vr["q1"]], [1.0]),
        "fmi3GetDirectionalDerivative: unknown value reference {m1} (m1) is not allowed",
    ),
    (
        PLANT_CS,
        STEP_MODE,
        _seed_count_mismatch,
        "fmi3GetDirectionalDerivative: nSeed = 1 and nSensitivity = 2 must equal nKnowns = 1 and "
        "nUnknowns = 1",
    ),
    (
        PLANT_ME,
        CONTINUOUS_TIME_MODE,
        lambda d: d.fmu.getContinuousStateDerivatives((ctypes.c_double * 3)(), 3),
        "fmi3GetContinuousStateDerivatives: 3 derivatives given, this FMU has 4",
    ),
    (
        PLANT_ME,
        CONTINUOUS_TIME_MODE,
        lambda d: d.fmu.setContinuousStates((ctypes.c_double * 4)(0.8, math.nan, 0.0, 0.0), 4),
        "fmi3SetContinuousStates at t = 0.0 s: state q2 = nan must be finite",
    ),
    (PLANT_ME, EVENT_MODE, lambda d: d.fmu.setTime(math.inf), "fmi3SetTime: time = inf s must be finite"),
    (
        PLANT_ME,
        CONTINUOUS_TIME_MODE,
        lambda d: d.fmu.setFloat64([d.vr["m1"]], [1.0]),
        "fmi3SetFloat64: m1 (value reference {m1}) is a fixed parameter and can be set only before "
        "fmi3ExitInitializationMode, not in state 'continuous time mode'",
    ),
    (
        CLOCKED,
        EVENT_MODE,
        lambda d: d.fmu.setClock([d.vr["sample_clock"]], [False]),
        "fmi3SetClock: the clock sample_clock cannot be deactivated (canBeDeactivated = false)",
    ),
    (
        CLOCKED,
        EVENT_MODE,
        lambda d: d.fmu.getClock([d.vr["q1"]]),
        "fmi3GetClock: value reference {q1} is not a clock (the clock of SoftArmControllerNative3 is "
        "sample_clock, value reference {sample_clock})",
    ),
    (
        CLOCKED,
        EVENT_MODE,
        lambda d: d.fmu.getFloat64([d.vr["sample_clock"]]),
        "fmi3GetFloat64: value reference {sample_clock} is the clock sample_clock: use fmi3GetClock",
    ),
    (
        ("SoftArmController", {}),
        STEP_MODE,
        lambda d: d.fmu.enterEventMode(),
        "fmi3EnterEventMode: this co-simulation instance was created with eventModeUsed = false",
    ),
]


@pytest.mark.parametrize(("fmu", "state", "call", "expected"), BAD_ARGUMENTS, ids=lambda x: None)
def test_bad_arguments_are_refused_naming_what_is_wrong(
    fmu, state: str, call, expected: str, open_fmi3
) -> None:
    """Each refusal names the call, the variable or argument and what is allowed; each ends the instance
    (fmi3Error: state 'terminated')."""
    name, kw = fmu
    d = open_fmi3(name, **kw)
    d.to(state)
    vrs = {k.replace("(", "_").replace(")", ""): v for k, v in d.vr.items()}
    text = expected.format(**vrs)
    assert d.status(lambda: call(d)) == ERR, text
    assert any(m.startswith(text) for m in d.messages()), (text, d.messages())
    assert (
        d.status(d.fmu.terminate) == ERR
        and d.messages()[-1] == "fmi3Terminate is not allowed in state 'terminated'"
    )


#: the calls of the memcheck run, in a child process under valgrind: each FMU through its interfaces,
#: the clock's ticks, FMU states and their serialization, refusals with long messages and NULL arrays
_MEMCHECK_CHILD = """
import ctypes, sys
import fmpy
from fmpy.fmi1 import FMICallException
from fmpy.fmi3 import FMU3Model, FMU3Slave, fmi3ValueReference, fmi3Float64

messages = []
def logger(env, status, category, message):
    messages.append(message.decode())

def attempt(call):
    try:
        call()
    except FMICallException:
        pass

def open_(path, model=False, **kw):
    md = fmpy.read_model_description(path)
    part = md.modelExchange if model else md.coSimulation
    f = (FMU3Model if model else FMU3Slave)(guid=md.guid, unzipDirectory=fmpy.extract(path),
                                             modelIdentifier=part.modelIdentifier, instanceName="m")
    f.instantiate(loggingOn=True, logMessage=logger, **kw)
    return f, {v.name: v.valueReference for v in md.modelVariables}

plant, controller, pulse = sys.argv[1:4]
for path in (plant, controller, pulse):
    f, vr = open_(path)
    attempt(lambda: f.getFloat64(list(range(len(vr) + 3))))
    f.reset()  # an error ends an FMI 3.0 instance: reset brings it back
    f.enterInitializationMode(startTime=0.0, stopTime=1.0)
    f.getFloat64(list(range(min(len(vr), 30))))
    f.exitInitializationMode()
    for k in range(20):
        f.doStep(k * 1e-3, 1e-3)
    s = f.getFMUState(); data = f.serializeFMUState(s); r = f.deserializeFMUState(data)
    f.setFMUState(r); f.setFMUState(s); f.freeFMUState(s); f.freeFMUState(r)
    for bad in (lambda: f.deserializeFMUState(b"{not json"), lambda: f.setString([0], ["x" * 5000]),
                lambda: f.getInt64([0]), lambda: f.doStep(0.0, 1e-3)):
        attempt(bad)
        f.reset()
    f.fmi3FreeInstance(f.component)

f, vr = open_(controller, eventModeUsed=True)
f.enterInitializationMode(startTime=0.0)
f.exitInitializationMode()
for k in range(30):
    if k:
        f.enterEventMode()
    f.setFloat64([vr["q1"]], [0.85 + 1e-3 * k])
    f.setClock([vr["sample_clock"]], [True])
    f.getFloat64([vr["P1a"], vr["pihat1"]])
    f.updateDiscreteStates()
    f.enterStepMode()
    f.doStep(k * 1e-3, 1e-3)
s = f.getFMUState(); f.setFMUState(s); f.freeFMUState(s)
attempt(lambda: f.getFloat64([vr["P1a"]]))
f.fmi3FreeInstance(f.component)

f, vr = open_(plant, model=True)
f.enterInitializationMode(startTime=0.0)
f.exitInitializationMode()
f.updateDiscreteStates()
f.enterContinuousTimeMode()
x, dx, z = (ctypes.c_double * 4)(), (ctypes.c_double * 4)(), (ctypes.c_double * 4)()
for k in range(30):
    f.getContinuousStates(x, 4); f.getContinuousStateDerivatives(dx, 4); f.getEventIndicators(z, 4)
    f.setTime((k + 1) * 1e-3)
    f.setContinuousStates((ctypes.c_double * 4)(*[x[i] + 1e-3 * dx[i] for i in range(4)]), 4)
    f.completedIntegratorStep()
f.getDirectionalDerivative([vr["der(q1dot)"]], [vr["q1"], vr["P1a"]], [1.0, 1.0])
f.setContinuousStates((ctypes.c_double * 4)(9.0, 1.3, 0.0, 0.0), 4)
attempt(lambda: f.completedIntegratorStep())  # the joint beyond its range: terminated
f.getFloat64([vr["q1"]])
attempt(lambda: f.getContinuousStates(None, 4))
f.fmi3FreeInstance(f.component)
assert any("left its admissible range" in m for m in messages), messages[-3:]
print("clean")
"""


def test_every_path_under_valgrind(native3_fmus, memcheck, tmp_path: Path) -> None:
    import importlib.util

    spec = importlib.util.spec_from_file_location(
        "fmi3_call_sequences", Path(__file__).parents[1] / "fmus" / "test_call_sequences.py"
    )
    calls = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(calls)
    log = tmp_path / "memcheck.log"
    paths = [str(native3_fmus[name]) for name in ("SoftArmPlant", "SoftArmController", "TorquePulse")]
    proc = memcheck.run([sys.executable, "-c", _MEMCHECK_CHILD, *paths], log)
    assert proc.returncode == 0 and proc.stdout.strip().endswith("clean"), proc.stderr[-3000:]
    # no invalid read or write and no access to freed memory
    assert calls.invalid_accesses(log) + memcheck.freed_memory_reports(log) == [], log.read_text()[-3000:]


def test_the_fmu_logs_only_what_the_host_enabled(open_fmi3) -> None:
    """FMI 3.0 section 2.3.1: with logging off the logger is never called, not even for a refusal; the
    categories of fmi3SetDebugLogging switch one kind of message each."""
    quiet = open_fmi3("SoftArmPlant", logging=False)
    assert quiet.status(lambda: quiet.fmu.getFloat64([10_000])) == ERR
    assert quiet.log == []
    d = open_fmi3("SoftArmPlant")
    d.to(STEP_MODE)
    d.fmu.setDebugLogging(False, [])
    d.fmu.setDebugLogging(True, ["logStatusWarning"])
    d.fmu.setFloat64([d.vr["P1a"]], [7.0e5])  # above P_max: clipped, a warning
    d.fmu.doStep(0.0, 1e-3)
    assert [s for s, _ in d.log] == [1] and "is outside [0, 600000] Pa" in d.log[0][1]
    assert d.status(lambda: d.fmu.doStep(0.5, 1e-3)) == ERR
    assert len(d.log) == 1  # logStatusError is off

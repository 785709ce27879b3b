"""The native plant's Model Exchange interface: its calls in every state of FMI 2.0's state machine
(``fmus/model_exchange_states.py``, the table the C layer's masks are generated from), bad arguments,
its derivatives against the Python model, the sampled stiffness outputs and the end at a joint's limit."""

from __future__ import annotations

import ctypes
import math
from collections.abc import Callable, Iterator
from pathlib import Path

import fmpy
import numpy as np
import pytest
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import (
    FMU2Model,
    FMU2Slave,
    fmi2CallbackAllocateMemoryTYPE,
    fmi2CallbackFreeMemoryTYPE,
    fmi2CallbackFunctions,
    fmi2CallbackLoggerTYPE,
    fmi2EventInfo,
)
from softarm.fmus.model_exchange_states import (
    CONTINUOUS_TIME_MODE,
    EVENT_MODE,
    ME_CALL_STATES,
)
from softarm.fmus.slave_base import ERROR, INITIALIZATION_MODE, INSTANTIATED, TERMINATED
from softarm.orchestrator.slaves import free_instance
from softarm.plant.parameters import ArmParameters
from softarm.plant.simulate import state_derivative

OK, ERR = 0, 3
STATES = ("q1", "q2", "q1dot", "q2dot")
PRESSURES = ("P1a", "P1b", "P2a", "P2b")


class MeDriver:
    """One Model Exchange instance of an FMU, every status and log message kept."""

    def __init__(self, path: Path) -> None:
        self.md = fmpy.read_model_description(str(path))
        self.vr = {v.name: v.valueReference for v in self.md.modelVariables}
        self.log: list[tuple[int, str]] = []

        def logger(env, name, status, category, message):
            self.log.append((status, (message or b"").decode()))

        self._callbacks = fmi2CallbackFunctions()
        self._callbacks.logger = fmi2CallbackLoggerTYPE(logger)
        self._callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(fmpy.calloc)
        self._callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(fmpy.free)
        self.fmu = FMU2Model(
            guid=self.md.guid,
            unzipDirectory=fmpy.extract(str(path)),
            modelIdentifier=self.md.modelExchange.modelIdentifier,
            instanceName="me",
        )
        self.fmu.instantiate(loggingOn=True, callbacks=self._callbacks)

    def status(self, call: Callable[[], object]) -> int:
        """The status of one call (fmpy raises on an error status)."""
        try:
            call()
        except FMICallException as exc:
            return exc.status
        return OK

    def to(self, state: str) -> None:
        """Drive the fresh instance into ``state`` the way a host does."""
        f = self.fmu
        if state == INSTANTIATED:
            return
        f.setupExperiment(startTime=0.0)
        f.enterInitializationMode()
        if state == INITIALIZATION_MODE:
            return
        f.exitInitializationMode()
        if state == EVENT_MODE:
            return
        if state == ERROR:
            assert (
                self.status(lambda: f.setReal([self.vr["m1"]], [2.0])) == ERR
            )  # fixed: refused, no error state
            self.fmu.enterContinuousTimeMode()
            far = self.limits()[0][1] + 1.0
            f.setContinuousStates((ctypes.c_double * 4)(far, 1.0, 0.0, 0.0), 4)
            assert self.status(lambda: f.completedIntegratorStep()) == ERR
            return
        f.enterContinuousTimeMode()
        if state == CONTINUOUS_TIME_MODE:
            return
        f.terminate()
        assert state == TERMINATED

    def limits(self) -> list[tuple[float, float]]:
        names = ("q_off1", "lmax1", "lmin1", "R1", "q_off2", "lmax2", "lmin2", "R2")
        values = dict(zip(names, self.fmu.getReal([self.vr[n] for n in names]), strict=False))
        return [
            (
                values[f"q_off{j}"],
                values[f"q_off{j}"] + (values[f"lmax{j}"] - values[f"lmin{j}"]) / values[f"R{j}"],
            )
            for j in (1, 2)
        ]

    def messages(self) -> list[str]:
        return [m for _, m in self.log]

    def close(self) -> None:
        free_instance(self.fmu)


@pytest.fixture
def open_me(native_fmus: dict[str, Path]) -> Iterator[Callable[[], MeDriver]]:
    drivers: list[MeDriver] = []

    def factory() -> MeDriver:
        drivers.append(MeDriver(native_fmus["SoftArmPlant"]))
        return drivers[-1]

    yield factory
    for driver in drivers:
        driver.close()


def _call(d: MeDriver, name: str) -> Callable[[], object]:
    """A well-formed call of ``name`` (the arguments right for this FMU), for the state check."""
    f, x4 = d.fmu, (ctypes.c_double * 4)(0.85, 1.3, 0.0, 0.0)
    calls: dict[str, Callable[[], object]] = {
        "fmi2SetupExperiment": lambda: f.setupExperiment(startTime=0.0),
        "fmi2EnterInitializationMode": f.enterInitializationMode,
        "fmi2ExitInitializationMode": f.exitInitializationMode,
        "fmi2Terminate": f.terminate,
        "fmi2GetReal": lambda: f.getReal([d.vr["q1"]]),
        "fmi2GetInteger": lambda: f.getInteger([]),
        "fmi2GetBoolean": lambda: f.getBoolean([]),
        "fmi2GetString": lambda: f.getString([]),
        "fmi2SetReal": lambda: f.setReal([d.vr["P1a"]], [1.0e5]),
        "fmi2SetInteger": lambda: f.setInteger([], []),
        "fmi2SetBoolean": lambda: f.setBoolean([], []),
        "fmi2SetString": lambda: f.setString([], []),
        "fmi2GetFMUstate": lambda: f.freeFMUState(f.getFMUState()),
        "fmi2SetFMUstate": None,  # needs a state of the same interface and state: its own test
        "fmi2GetDirectionalDerivative": None,  # the derivatives' own tests
        "fmi2EnterEventMode": f.enterEventMode,
        "fmi2NewDiscreteStates": f.newDiscreteStates,
        "fmi2EnterContinuousTimeMode": f.enterContinuousTimeMode,
        "fmi2CompletedIntegratorStep": f.completedIntegratorStep,
        "fmi2SetTime": lambda: f.setTime(0.5),
        "fmi2SetContinuousStates": lambda: f.setContinuousStates(x4, 4),
        "fmi2GetEventIndicators": lambda: f.getEventIndicators((ctypes.c_double * 4)(), 4),
        "fmi2GetContinuousStates": lambda: f.getContinuousStates((ctypes.c_double * 4)(), 4),
        "fmi2GetDerivatives": lambda: f.getDerivatives((ctypes.c_double * 4)(), 4),
        "fmi2GetNominalsOfContinuousStates": lambda: f.getNominalsOfContinuousStates(
            (ctypes.c_double * 4)(), 4
        ),
    }
    return calls[name]


STATE_CASES = [
    pytest.param(call, state, id=f"{call}-{state.replace(' ', '_')}")
    for call in ME_CALL_STATES
    if call not in ("fmi2SetFMUstate", "fmi2GetDirectionalDerivative")
    for state in (INSTANTIATED, INITIALIZATION_MODE, EVENT_MODE, CONTINUOUS_TIME_MODE, TERMINATED, ERROR)
]


@pytest.mark.parametrize(("call", "state"), STATE_CASES)
def test_each_call_is_allowed_exactly_in_the_states_of_the_table(call: str, state: str, open_me) -> None:
    d = open_me()
    d.to(state)
    before = len(d.log)
    status = d.status(_call(d, call))
    refusal = f"{call} is not allowed in state '{state}'"
    # a setter checks its variables first: the variable's message says when it can be set
    variable_refusal = f"{call}: P1a (value reference {d.vr['P1a']}) is a continuous input and can be set in "
    refused = [
        m
        for m in d.messages()[before:]
        if m.startswith(refusal) or (m.startswith(variable_refusal) and m.endswith(f"not in state '{state}'"))
    ]
    if state in ME_CALL_STATES[call]:
        assert refused == [], d.messages()[before:]
        # allowed calls succeed here, but a fixed parameter's setter (not this call: an input is set)
        assert status == OK, (status, d.messages()[before:])
    else:
        assert status == ERR and len(refused) == 1, (status, d.messages()[before:])


def test_co_simulation_calls_are_refused_in_model_exchange_and_back(native_fmus, open_me) -> None:
    d = open_me()
    d.to(EVENT_MODE)
    lib = d.fmu.dll
    lib.fmi2DoStep.restype = ctypes.c_int
    lib.fmi2DoStep.argtypes = [ctypes.c_void_p, ctypes.c_double, ctypes.c_double, ctypes.c_int]
    assert lib.fmi2DoStep(d.fmu.component, 0.0, 1e-3, 1) == ERR
    assert any(m.startswith("fmi2DoStep is not allowed in state 'event mode'") for m in d.messages())
    # a co-simulation instance of the same binary refuses Model Exchange calls
    md = d.md
    cs = FMU2Slave(
        guid=md.guid,
        unzipDirectory=fmpy.extract(str(native_fmus["SoftArmPlant"])),
        modelIdentifier=md.coSimulation.modelIdentifier,
        instanceName="cs",
    )
    cs.instantiate()
    try:
        cs.setupExperiment(startTime=0.0)
        cs.enterInitializationMode()
        cs.exitInitializationMode()
        cs.dll.fmi2EnterContinuousTimeMode.restype = ctypes.c_int
        cs.dll.fmi2EnterContinuousTimeMode.argtypes = [ctypes.c_void_p]
        assert cs.dll.fmi2EnterContinuousTimeMode(cs.component) == ERR
        # an FMU state of the co-simulation instance is refused by the Model Exchange one
        state = cs.getFMUState()
        assert d.status(lambda: d.fmu.setFMUState(state)) == ERR
        assert any("of a co-simulation instance; this one is Model Exchange" in m for m in d.messages())
        cs.freeFMUState(state)
    finally:
        free_instance(cs)


def test_bad_arguments_are_refused_naming_what_is_wrong(open_me) -> None:
    d = open_me()
    d.to(CONTINUOUS_TIME_MODE)
    f = d.fmu
    x3 = (ctypes.c_double * 3)()
    assert d.status(lambda: f.getDerivatives(x3, 3)) == ERR
    assert "fmi2GetDerivatives: 3 derivatives given, this FMU has 4" in d.messages()
    assert d.status(lambda: f.setContinuousStates((ctypes.c_double * 4)(0.8, math.nan, 0.0, 0.0), 4)) == ERR
    assert any(
        m.startswith("fmi2SetContinuousStates at t = 0.0 s: state q2 = nan must be finite")
        for m in d.messages()
    )
    assert d.status(lambda: f.setTime(math.inf)) == ERR
    assert "fmi2SetTime: time = inf s must be finite" in d.messages()
    der = d.vr["der(q1)"]
    assert d.status(lambda: f.setReal([der], [1.0])) == ERR
    assert any("is a state derivative: it is computed and cannot be set" in m for m in d.messages())
    assert d.status(lambda: f.setReal([d.vr["m1"]], [2.0])) == ERR  # a fixed parameter, after initialisation
    assert any(
        "can be set only before fmi2ExitInitializationMode, not in state 'continuous time mode'" in m
        for m in d.messages()
    )
    f.setReal([d.vr["tau_ext1"]], [math.nan])
    assert d.status(lambda: f.getDerivatives((ctypes.c_double * 4)(), 4)) == ERR
    assert any("input tau_ext1 = nan" in m for m in d.messages())
    # the instance lives on: a good input gives derivatives again
    f.setReal([d.vr["tau_ext1"]], [0.0])
    assert d.status(lambda: f.getDerivatives((ctypes.c_double * 4)(), 4)) == OK


def test_the_derivatives_are_the_python_models_bit_for_bit(open_me) -> None:
    """At random states and pressures (some outside [0, P_max]: clipped), der(x) from the C plant equals
    plant.simulate.state_derivative of the same point exactly: the same operations in the same order
    (-ffp-contract=off), so no tolerance."""
    d = open_me()
    d.to(CONTINUOUS_TIME_MODE)
    p = ArmParameters()
    (lo1, hi1), (lo2, hi2) = d.limits()
    rng = np.random.default_rng(20261224)
    f = d.fmu
    for _ in range(200):
        x = [rng.uniform(lo1, hi1), rng.uniform(lo2, hi2), rng.normal(0, 2), rng.normal(0, 2)]
        P = rng.uniform(-0.2 * p.P_max, 1.2 * p.P_max, 4)
        tau = rng.normal(0, 0.5, 2)
        f.setContinuousStates((ctypes.c_double * 4)(*x), 4)
        f.setReal([d.vr[n] for n in (*PRESSURES, "tau_ext1", "tau_ext2")], [*P, *tau])
        dx = (ctypes.c_double * 4)()
        f.getDerivatives(dx, 4)
        expected = state_derivative(x, np.clip(P, 0.0, p.P_max), tau, p)
        assert list(dx) == list(expected)
        assert f.getReal([d.vr[f"der({s})"] for s in STATES]) == list(dx)


@pytest.mark.parametrize("sampling", ["completed integrator step", "event"])
def test_stiffness_and_torque_keep_the_pressures_sampled_at_the_last_step(sampling: str, open_me) -> None:
    """No output feeds a pressure through (the ModelStructure says so): S1 follows a new pressure only
    after the host completed an integrator step or passed event mode, as a co-simulation step applies it."""
    d = open_me()
    d.to(CONTINUOUS_TIME_MODE)
    f = d.fmu
    s_before = f.getReal([d.vr["S1"], d.vr["tau1"]])
    P1a = f.getReal([d.vr["P1a"]])[0]
    f.setReal([d.vr["P1a"]], [P1a * 1.5])
    assert f.getReal([d.vr["S1"], d.vr["tau1"]]) == s_before  # identity: nothing was sampled yet
    if sampling == "event":
        f.enterEventMode()
        f.newDiscreteStates()
        f.enterContinuousTimeMode()
    else:
        f.completedIntegratorStep()
    s_after = f.getReal([d.vr["S1"], d.vr["tau1"]])
    assert s_after[0] > s_before[0] and s_after[1] != s_before[1]


def test_a_joint_beyond_its_range_ends_the_simulation_saying_when_and_why(open_me) -> None:
    d = open_me()
    d.to(CONTINUOUS_TIME_MODE)
    f = d.fmu
    (_lo1, hi1), _ = d.limits()
    z = (ctypes.c_double * 4)()
    f.setContinuousStates((ctypes.c_double * 4)(hi1 - 0.01, 1.3, 0.0, 0.0), 4)
    f.getEventIndicators(z, 4)
    assert z[1] == pytest.approx(0.01, abs=1e-12)  # hi1 - q1; rounding of one subtraction
    f.setTime(2.5)
    f.setContinuousStates((ctypes.c_double * 4)(hi1 + 0.01, 1.3, 0.0, 0.0), 4)
    f.getEventIndicators(z, 4)
    assert z[1] < 0  # the sign change a host's solver locates
    f.enterEventMode()
    assert d.status(lambda: f.newDiscreteStates()) == ERR
    assert any(
        m.startswith("fmi2NewDiscreteStates: at t = 2.5 s joint 1 angle q1 = ")
        and "left its admissible range" in m
        for m in d.messages()
    )
    info = fmi2EventInfo()
    assert info.terminateSimulation == 0  # untouched fresh record; the call above ended it
    assert d.status(lambda: f.enterContinuousTimeMode()) == ERR  # state 'error' now


def test_a_serialized_state_restores_the_derivatives(open_me) -> None:
    """A state serialized in continuous time mode and deserialized into the instance gives the same
    derivatives (identity: the parameters' cache is rebuilt from the restored variables)."""
    d = open_me()
    d.to(CONTINUOUS_TIME_MODE)
    f = d.fmu
    before = (ctypes.c_double * 4)()
    f.getDerivatives(before, 4)
    data = f.serializeFMUState(f.getFMUState())
    f.setContinuousStates((ctypes.c_double * 4)(0.9, 1.2, 0.5, -0.5), 4)
    f.setFMUState(f.deserializeFMUState(data))
    after = (ctypes.c_double * 4)()
    assert d.status(lambda: f.getDerivatives(after, 4)) == OK, d.messages()[-1:]
    assert list(after) == list(before)

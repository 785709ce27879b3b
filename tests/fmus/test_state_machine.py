"""Bad calls (docs/reliability.md) on the slave classes directly (no FMI, fast): the FMI 2.0 state machine and
the argument checks.

``exceptions_caught=True`` is how the softarm C binary constructs a slave: a violation raises one
:class:`FmiCallError` (the binary logs it and returns fmi2Error). Without it (pythonfmu's own binary)
the same message is logged with status fmi2Error and the call does nothing.
"""

from __future__ import annotations

import json
import math
import re

import pytest
from pythonfmu.enums import Fmi2Status
from softarm.fmus.controller_fmu import SoftArmController
from softarm.fmus.plant_fmu import SoftArmPlant
from softarm.fmus.pulse_fmu import TorquePulse
from softarm.fmus.slave_base import (
    ERROR,
    INITIALIZATION_MODE,
    INSTANTIATED,
    STEP_COMPLETE,
    STEP_FAILED,
    TERMINATED,
    FmiCallError,
)
from softarm.plant.simulate import MAX_SUBSTEPS

CLASSES = (SoftArmPlant, SoftArmController, TorquePulse)
H = 1e-3


def new(cls, **kwargs):
    return cls(instance_name="t", resources=".", visible=False, exceptions_caught=True, **kwargs)


def started(cls):
    slave = new(cls)
    slave.setup_experiment(0.0, None, None)
    slave.enter_initialization_mode()
    slave.exit_initialization_mode()
    return slave


def vr(slave, name: str) -> int:
    return next(k for k, v in slave.vars.items() if v.name == name)


def errors(slave) -> list[str]:
    return [m.msg for m in slave.log_queue if m.status == Fmi2Status.error]


@pytest.mark.parametrize("cls", CLASSES)
def test_the_normal_life_cycle_walks_the_states(cls) -> None:
    slave = new(cls)
    assert slave.fmi_state == INSTANTIATED
    slave.setup_experiment(0.0, 1.0, None)
    slave.enter_initialization_mode()
    assert slave.fmi_state == INITIALIZATION_MODE
    slave.exit_initialization_mode()
    assert slave.fmi_state == STEP_COMPLETE
    assert slave.do_step(0.0, H) is True
    assert slave.fmi_state == STEP_COMPLETE
    slave.terminate()
    assert slave.fmi_state == TERMINATED and errors(slave) == []


# (state reached by the preparation, call, arguments); every pair FMI 2.0 forbids that the issue names
FORBIDDEN = [
    ("instantiated", "do_step", (0.0, H), "fmi2DoStep is not allowed in state 'instantiated'"),
    ("instantiated", "exit_initialization_mode", (), "fmi2ExitInitializationMode is not allowed in state"),
    ("instantiated", "terminate", (), "fmi2Terminate is not allowed in state 'instantiated'"),
    ("initialization mode", "do_step", (0.0, H), "fmi2DoStep is not allowed in state 'initialization mode'"),
    ("initialization mode", "setup_experiment", (1.0,), "fmi2SetupExperiment is not allowed in state"),
    ("initialization mode", "enter_initialization_mode", (), "fmi2EnterInitializationMode is not allowed"),
    (
        "step complete",
        "setup_experiment",
        (5.0,),
        "fmi2SetupExperiment is not allowed in state 'step complete'",
    ),
    (
        "step complete",
        "exit_initialization_mode",
        (),
        "fmi2ExitInitializationMode is not allowed in state 'step",
    ),
    ("step complete", "enter_initialization_mode", (), "fmi2EnterInitializationMode is not allowed in state"),
    ("terminated", "do_step", (H, H), "fmi2DoStep is not allowed in state 'terminated'"),
    ("terminated", "terminate", (), "fmi2Terminate is not allowed in state 'terminated'"),
]


def in_state(cls, state: str):
    slave = new(cls)
    if state != "instantiated":
        slave.setup_experiment(0.0)
        slave.enter_initialization_mode()
    if state in ("step complete", "terminated"):
        slave.exit_initialization_mode()
        slave.do_step(0.0, H)
    if state == "terminated":
        slave.terminate()
    assert slave.fmi_state == state
    return slave


@pytest.mark.parametrize("cls", CLASSES)
@pytest.mark.parametrize(("state", "method", "args", "message"), FORBIDDEN)
def test_a_call_the_state_forbids_raises_and_changes_nothing(cls, state, method, args, message) -> None:
    slave = in_state(cls, state)
    before = (slave.fmi_state, slave.time, slave.start_time, slave.step_count)
    with pytest.raises(FmiCallError, match=message) as info:
        getattr(slave, method)(*args)
    assert info.value.fmi2_status == 3
    assert (slave.fmi_state, slave.time, slave.start_time, slave.step_count) == before


@pytest.mark.parametrize("cls", CLASSES)
@pytest.mark.parametrize(("state", "method", "args", "message"), FORBIDDEN)
def test_under_pythonfmus_binary_the_same_violation_is_logged_and_does_nothing(
    cls, state, method, args, message
) -> None:
    slave = in_state(cls, state)
    slave.exceptions_caught = False  # as constructed by pythonfmu's binary
    before = (slave.fmi_state, slave.time, slave.start_time, slave.step_count)
    result = getattr(slave, method)(*args)
    assert result is (False if method == "do_step" else None)  # doStep: fmi2Discard
    assert [m for m in errors(slave) if message in m] != []
    assert (slave.fmi_state, slave.time, slave.start_time, slave.step_count) == before


def test_fixed_parameters_only_before_exit_initialization_and_inputs_any_time() -> None:
    plant = new(SoftArmPlant)
    plant.set_real([vr(plant, "m1")], [2.0])  # instantiated: allowed
    plant.setup_experiment(0.0)
    plant.enter_initialization_mode()
    plant.set_real([vr(plant, "m1")], [1.5])  # initialization mode: allowed
    plant.exit_initialization_mode()
    assert plant.arm.m1 == 1.5
    with pytest.raises(
        FmiCallError, match=r"m1 \(value reference 0\) is a fixed parameter and can be set only"
    ):
        plant.set_real([vr(plant, "m1")], [-1.0])
    assert plant.m1 == 1.5 and plant.get_real([vr(plant, "m1")]) == [1.5]
    plant.set_real([vr(plant, "P1a")], [2e5])  # an input: allowed in step complete
    assert plant.P1a == 2e5
    # a mixed request is refused as a whole: the input in it is not written either
    with pytest.raises(FmiCallError, match="m1"):
        plant.set_real([vr(plant, "P1a"), vr(plant, "m1")], [1e5, 3.0])
    assert plant.P1a == 2e5 and plant.m1 == 1.5


def test_outputs_cannot_be_set_in_any_state() -> None:
    plant = new(SoftArmPlant)
    for prepare in (lambda: None, lambda: plant.setup_experiment(0.0), plant.enter_initialization_mode):
        prepare()
        with pytest.raises(FmiCallError, match=r"q1 \(value reference \d+\) has causality output"):
            plant.set_real([vr(plant, "q1")], [0.3])


def test_a_string_option_after_initialization_is_refused() -> None:
    controller = started(SoftArmController)
    with pytest.raises(FmiCallError, match=r"stiffness_source .* fixed parameter"):
        controller.set_string([vr(controller, "stiffness_source")], ["no_such_option"])
    assert controller.get_string([vr(controller, "stiffness_source")]) == ["measured_corrected"]


def test_a_string_option_before_initialization_is_checked_at_exit() -> None:
    controller = new(SoftArmController)
    controller.setup_experiment(0.0)
    controller.enter_initialization_mode()
    controller.set_string([vr(controller, "stiffness_source")], ["no_such_option"])
    with pytest.raises(FmiCallError, match="exitInitializationMode failed: stiffness_source"):
        controller.exit_initialization_mode()
    assert controller.fmi_state == ERROR
    with pytest.raises(FmiCallError, match=r"fmi2DoStep is not allowed in state 'error' \(exitInit"):
        controller.do_step(0.0, H)
    controller = new(SoftArmController)  # fmi2Reset (allowed in error) makes a new instance: start values
    controller.setup_experiment(0.0)
    controller.enter_initialization_mode()
    controller.exit_initialization_mode()
    assert controller.do_step(0.0, H)


@pytest.mark.parametrize(
    ("method", "vrs", "message"),
    [
        ("get_real", [99999], r"fmi2GetReal: value reference 99999 does not exist \(this FMU has 0\.\.36\)"),
        ("get_real", [-1], r"fmi2GetReal: value reference -1 does not exist"),
        ("get_integer", [0], r"fmi2GetInteger: value reference 0 is m1, a Real variable, not Integer"),
        ("get_boolean", [0], r"fmi2GetBoolean: value reference 0 is m1, a Real variable, not Boolean"),
        ("get_string", [0], r"fmi2GetString: value reference 0 is m1, a Real variable, not String"),
    ],
)
def test_getters_name_the_bad_value_reference(method, vrs, message) -> None:
    plant = started(SoftArmPlant)
    assert len(plant.vars) == 37  # the range in the message above
    with pytest.raises(FmiCallError, match=message):
        getattr(plant, method)([0, *vrs])
    plant.exceptions_caught = False
    placeholder = {"get_real": math.nan, "get_integer": 0, "get_boolean": False, "get_string": ""}[method]
    got = getattr(plant, method)([0, *vrs])
    assert len(got) == 2 and (got[0] == placeholder or (math.isnan(got[0]) and math.isnan(placeholder)))
    assert any(re.search(message, m) for m in errors(plant))


@pytest.mark.parametrize(
    ("method", "values", "message"),
    [
        ("set_integer", [1.5], r"fmi2SetInteger: values \[1\.5\] must be integers"),
        ("set_string", [None], r"fmi2SetString: values \[None\] must be strings"),
        ("set_boolean", ["yes"], r"fmi2SetBoolean: values \['yes'\] must be booleans"),
        ("set_real", [1.0, 2.0], r"fmi2SetReal: 1 value references but 2 values"),
    ],
)
def test_setters_refuse_values_of_the_wrong_kind(method, values, message) -> None:
    controller = new(SoftArmController)
    target = {"set_integer": "geom_predict", "set_string": "delay_compensation", "set_boolean": "nu_clamp"}
    with pytest.raises(FmiCallError, match=message):
        getattr(controller, method)([vr(controller, target.get(method, "T"))], values)


def test_the_checks_are_cached_per_request_and_state() -> None:
    plant = started(SoftArmPlant)
    request = [vr(plant, "P1a"), vr(plant, "tau_ext1")]
    plant.set_real(request, [1.0, 2.0])
    plant.get_real(request)
    assert set(plant._set_cache) == {(type(plant.vars[request[0]]).__mro__[1], STEP_COMPLETE, *request)}
    assert len(plant._get_cache) == 1
    plant.set_real(request, [3.0, 4.0])
    assert len(plant._set_cache) == 1 and (plant.P1a, plant.tau_ext1) == (3.0, 4.0)
    plant.terminate()
    with pytest.raises(FmiCallError, match=r"P1a .* not in state 'terminated'"):
        plant.set_real(request, [5.0, 6.0])  # a new state: checked again, not answered from the cache


def test_a_failed_step_is_discard_and_then_only_terminate_reset_and_set_state() -> None:
    plant = started(SoftArmPlant)
    good = plant._get_fmu_state()
    plant.set_real([vr(plant, "tau_ext1")], [math.inf])
    assert plant.do_step(0.0, H) is False
    assert plant.fmi_state == STEP_FAILED
    assert "doStep(0 s, 0.001 s) failed: input tau_ext1 = inf" in errors(plant)[-1]
    with pytest.raises(FmiCallError, match="fmi2DoStep is not allowed in state 'step failed'"):
        plant.do_step(0.0, H)
    plant._set_fmu_state(good)  # FMI's way back from a failed step
    assert plant.fmi_state == STEP_COMPLETE and plant.tau_ext1 == 0.0
    assert plant.do_step(0.0, H) is True


def test_bounded_work_per_step_and_the_h_max_range() -> None:
    plant = started(SoftArmPlant)
    longest = MAX_SUBSTEPS * plant.h_max
    with pytest.raises(FmiCallError, match=r"step size h = 10000000\.0 s needs .* limit 100000 per doStep"):
        plant.do_step(0.0, 1e7)
    assert plant.fmi_state == STEP_COMPLETE and plant.time == 0.0  # refused before any work
    assert plant.do_step(0.0, H)
    for h_max in (1e-300, 0.0, -1e-3, math.nan, math.inf, 2.0):
        slave = new(SoftArmPlant)
        slave.setup_experiment(0.0)
        slave.enter_initialization_mode()
        slave.set_real([vr(slave, "h_max")], [h_max])
        with pytest.raises(
            FmiCallError, match=rf"h_max = {h_max!r} s is not allowed: it must lie in \[1e-07, 1\] s"
        ):
            slave.exit_initialization_mode()
    assert longest == 100.0  # the documented limit at the default h_max = 1 ms


@pytest.mark.parametrize("value", [1e300, -1e300, 1e7, math.inf, math.nan])
def test_controller_refuses_an_infeasible_velocity_naming_it(value) -> None:
    controller = started(SoftArmController)
    before = controller.get_real([vr(controller, n) for n in ("P1a", "P1b", "P2a", "P2b")])
    controller.set_real([vr(controller, "q1dot")], [value])
    assert controller.do_step(0.0, H) is False
    assert "controller input q1dot" in errors(controller)[-1]
    after = controller.get_real([vr(controller, n) for n in ("P1a", "P1b", "P2a", "P2b", "nu1")])
    assert after[:4] == before and all(math.isfinite(v) for v in after)


class TestFmuState:
    def test_round_trip_restores_the_state_machine_too(self) -> None:
        plant = started(SoftArmPlant)
        plant.do_step(0.0, H)
        blob = plant._fmu_state_to_bytes(plant._get_fmu_state())
        plant.terminate()
        plant._set_fmu_state(plant._fmu_state_from_bytes(blob))
        assert plant.fmi_state == STEP_COMPLETE and plant.time == H
        assert plant.do_step(H, H)

    @pytest.mark.parametrize("blob", [b"garbage", b"", b"[1, 2]", b"\xff\xfe", json.dumps({"a": 1}).encode()])
    def test_garbage_bytes_are_refused_at_deserialize(self, blob) -> None:
        with pytest.raises(
            FmiCallError, match=r"fmi2DeSerializeFMUstate: the \d+ bytes are not a serialized"
        ):
            SoftArmPlant._fmu_state_from_bytes(blob)

    def test_another_fmus_state_is_refused(self) -> None:
        plant, controller = started(SoftArmPlant), started(SoftArmController)
        with pytest.raises(FmiCallError, match=r"belongs to SoftArmController .* not to this SoftArmPlant"):
            plant._set_fmu_state(controller._get_fmu_state())
        with pytest.raises(FmiCallError, match=r"belongs to SoftArmPlant .* not to this SoftArmController"):
            controller._set_fmu_state(plant._get_fmu_state())

    @pytest.mark.parametrize(
        ("edit", "message"),
        [
            (lambda s: s.pop("q1"), "partial: q1 missing"),
            (lambda s: s.pop("__extra__"), "partial: __extra__ missing"),
            (lambda s: s.update(q1="one"), "q1 = 'one' is not a Real"),
            (lambda s: s.update(__base__=[0.0]), "time and state record is malformed"),
            (
                lambda s: s.update(__base__=[0.0, 0.0, 0, "flying", None]),
                "time and state record is malformed",
            ),
            (lambda s: s.update(__extra__={"applied": [1.0]}), "the FMU state is malformed"),
            (lambda s: s.update(__model__=["SoftArmPlant", 3, 0]), "belongs to SoftArmPlant"),
        ],
    )
    def test_partial_or_malformed_states_are_refused_and_change_nothing(self, edit, message) -> None:
        plant = started(SoftArmPlant)
        plant.do_step(0.0, H)
        state = json.loads(plant._fmu_state_to_bytes(plant._get_fmu_state()))
        edit(state)
        plant.do_step(H, H)
        before = plant._get_fmu_state()
        with pytest.raises(FmiCallError, match=message):
            plant._set_fmu_state(state)
        assert plant._get_fmu_state() == before

    def test_a_state_goes_into_another_instance_of_the_same_fmu(self) -> None:
        a, b = started(SoftArmController), started(SoftArmController)
        for k in range(5):
            a.do_step(k * H, H)
        b._set_fmu_state(a._fmu_state_from_bytes(a._fmu_state_to_bytes(a._get_fmu_state())))
        a.do_step(5 * H, H)
        b.do_step(5 * H, H)
        names = [
            v
            for v in a.vars
            if a.vars[v].causality.name == "output" and type(a.vars[v]).__name__ == "UnitReal"
        ]
        assert a.get_real(names) == b.get_real(names)  # identical arithmetic from an identical state

"""The contract between the C binary and the Python slaves, and the value references of the FMUs.

The binary (``fmus/c/python_host/fmi2_python_host.c``) reads names on the Python side; they are published as
``slave_base.C_BINARY_ABI`` and checked by the binary at fmi2Instantiate. The value references are the
FMUs' public interface (hosts and SSP files store them): the table below pins every one, so that a
change is a deliberate edit of it.
"""

from __future__ import annotations

import json
import math
import re
from pathlib import Path

import fmpy
import pytest
from fmpy.fmi2 import (
    FMU2Slave,
    fmi2CallbackAllocateMemoryTYPE,
    fmi2CallbackFreeMemoryTYPE,
    fmi2CallbackFunctions,
    fmi2CallbackLoggerTYPE,
)
from softarm.fmus import slave_base
from softarm.fmus.controller_fmu import SoftArmController
from softarm.fmus.plant_fmu import SoftArmPlant
from softarm.fmus.pulse_fmu import TorquePulse
from softarm.fmus.slave_base import C_BINARY_ABI, CALL_STATES, STATES, FmiCallError

PYTHON_HOST_SOURCE = Path(slave_base.__file__).parent / "c" / "python_host" / "fmi2_python_host.c"

#: every variable of each FMU, in value-reference order (value reference = position in this list)
VALUE_REFERENCES = {
    "SoftArmPlant": (
        "m1 m2 l1 l2 I1 I2 g P_max K1 lmax1 lmin1 R1 q_off1 K2 lmax2 lmin2 R2 q_off2 q1_0 q2_0 q1dot_0 "
        "q2dot_0 h_max P1a P1b P2a P2b tau_ext1 tau_ext2 q1 q2 q1dot q2dot S1 S2 tau1 tau2"
    ),
    "SoftArmController": (
        "R1 lmin1 lmax1 q_off1 R2 lmin2 lmax2 q_off2 P_max k_hat_S1 k_hat_S2 Lambda1 Lambda2 K_d1 K_d2 "
        "K_s1 K_s2 Gamma1 Gamma2 Gamma3 Gamma4 Gamma5 Gamma6 Gamma7 Gamma8 pihat0_1 pihat0_2 pihat0_3 "
        "pihat0_4 pihat0_5 pihat0_6 pihat0_7 pihat0_8 S_init1 S_init2 T q1d_offset q1d_amplitude "
        "q1d_frequency q1d_phase q2d_offset q2d_amplitude q2d_frequency q2d_phase Sd1_initial Sd2_initial "
        "Sd1_t1 Sd1_v1 Sd1_t2 Sd1_v2 Sd1_t3 Sd1_v3 Sd1_t4 Sd1_v4 Sd2_t1 Sd2_v1 Sd2_t2 Sd2_v2 Sd2_t3 "
        "Sd2_v3 Sd2_t4 Sd2_v4 stiffness_source delay_compensation reference_source geom_predict "
        "Sd1_switches Sd2_switches nu_clamp sd_feedforward q1 q2 q1dot q2dot S1 S2 q1_ref q2_ref "
        "q1dot_ref q2dot_ref q1ddot_ref q2ddot_ref S1_ref S2_ref P1a P1b P2a P2b q1d q2d Sd1 Sd2 pihat1 "
        "pihat2 pihat3 pihat4 pihat5 pihat6 pihat7 pihat8 nu1 nu2 S1hat S2hat n_nu_clamped n_saturated"
    ),
    "TorquePulse": "start duration period amplitude1 tau1 amplitude2 tau2",
}
CLASSES = (SoftArmPlant, SoftArmController, TorquePulse)


def new(cls, **kwargs):
    return cls(instance_name="t", resources=".", visible=False, exceptions_caught=True, **kwargs)


def vr(slave, name: str) -> int:
    return next(k for k, v in slave.vars.items() if v.name == name)


@pytest.mark.parametrize("cls", CLASSES)
def test_every_value_reference_is_pinned(cls) -> None:
    slave = new(cls)
    assert {k: v.name for k, v in slave.vars.items()} == dict(
        enumerate(VALUE_REFERENCES[cls.__name__].split())
    )


@pytest.mark.parametrize("fixture", ["plant_fmu", "controller_fmu"])
def test_the_built_model_descriptions_have_the_pinned_value_references(fixture, request) -> None:
    md = fmpy.read_model_description(str(request.getfixturevalue(fixture)))
    pinned = VALUE_REFERENCES[md.coSimulation.modelIdentifier].split()
    assert {v.name: v.valueReference for v in md.modelVariables} == {n: k for k, n in enumerate(pinned)}


def c_strings(block: str) -> tuple[str, ...]:
    return tuple(re.findall(r'"([^"]*)"', block))


def test_the_binary_reads_exactly_the_published_names() -> None:
    """Two independent copies of the contract: the C constants and the Python constant agree."""
    source = PYTHON_HOST_SOURCE.read_text(encoding="utf-8")
    version = int(re.search(r"#define ABI_VERSION (\d+)L", source).group(1))
    attributes = c_strings(re.search(r"ABI_ATTRIBUTES\[\] = \{([^}]*)\}", source).group(1))
    methods = c_strings(re.search(r"ABI_METHODS\[\] = \{([^}]*)\}", source).group(1))
    status = re.search(r'#define ABI_STATUS_ATTRIBUTE "(\w+)"', source).group(1)
    assert (version, attributes, methods, status) == C_BINARY_ABI
    index = int(re.search(r"#define ABI_DIRECT_NAMES (\d+)", source).group(1))
    assert methods[index] == "_direct_names"


@pytest.mark.parametrize("cls", CLASSES)
def test_every_published_name_exists_on_the_slaves(cls) -> None:
    slave = new(cls)
    assert slave.softarm_c_abi is C_BINARY_ABI
    _, attributes, methods, status = C_BINARY_ABI
    assert all(name in vars(slave) for name in attributes)
    assert all(callable(getattr(slave, name)) for name in methods)
    assert FmiCallError("x").__dict__.keys() == {status}


def test_the_call_state_table_names_only_known_states() -> None:
    assert all(states <= set(STATES) and states for states in CALL_STATES.values())
    # values may not be read before initialisation mode (FMI 2.0 CS state machine)
    assert "instantiated" not in CALL_STATES["fmi2GetReal"]
    assert "instantiated" in CALL_STATES["fmi2SetReal"]


@pytest.mark.parametrize("cls", CLASSES)
def test_values_are_refused_before_initialization_mode_and_readable_from_it(cls) -> None:
    slave = new(cls)
    first = next(iter(slave.vars))
    for getter in (slave.get_real, slave.get_integer, slave.get_boolean, slave.get_string):
        with pytest.raises(FmiCallError, match=r"fmi2Get\w+ is not allowed in state 'instantiated'"):
            getter([first])
    slave.setup_experiment(0.0)
    with pytest.raises(FmiCallError, match="fmi2GetReal is not allowed in state 'instantiated'"):
        slave.get_real([first])
    slave.enter_initialization_mode()
    name = slave.vars[first].name
    expected = getattr(slave, name)
    kind = type(expected)
    getter = {float: slave.get_real, int: slave.get_integer, bool: slave.get_boolean, str: slave.get_string}[
        kind
    ]
    assert getter([first]) == [expected]  # the start value, exactly (a copy of the attribute)


def test_the_model_description_still_carries_the_start_values() -> None:
    """pythonfmu reads the start values through the getters while it writes the model description."""
    slave = new(SoftArmPlant)
    starts = {v.get("name"): v[0].get("start") for v in slave.to_xml().iter("ScalarVariable")}
    assert float(starts["m1"]) == slave.m1  # exact: repr of a float round-trips
    assert slave.get_real.__self__ is slave and not slave._describing  # reset after writing


def started(cls):
    slave = new(cls)
    slave.setup_experiment(0.0)
    slave.enter_initialization_mode()
    slave.exit_initialization_mode()
    return slave


@pytest.mark.parametrize("cls", CLASSES)
def test_a_state_holding_nan_is_refused_and_changes_nothing(cls) -> None:
    slave = started(cls)
    state = json.loads(json.dumps(slave._get_fmu_state()))  # as a host would hand it over: bytes
    real = next(v.name for v in slave.vars.values() if isinstance(getattr(slave, v.local_name), float))
    before = slave._get_fmu_state()
    state[real] = math.nan
    with pytest.raises(FmiCallError, match=rf"fmi2SetFMUstate: the FMU state's {real} = nan is not finite"):
        slave._set_fmu_state(slave._fmu_state_from_bytes(json.dumps(state).encode()))
    assert slave._get_fmu_state() == before
    state[real] = before[real]
    state["__base__"][1] = math.inf  # the time
    with pytest.raises(FmiCallError, match="time and state record is malformed"):
        slave._set_fmu_state(state)
    state["__base__"][1] = before["__base__"][1]
    slave._set_fmu_state(state)  # the repaired state is accepted: the refusals above were the NaN and inf


@pytest.mark.parametrize("source", ["measured", "measured_corrected"])
def test_a_bad_measured_stiffness_is_refused_where_it_arrives(source) -> None:
    # before initialisation ends: refused by exitInitializationMode, as a bad q1 is
    controller = new(SoftArmController)
    controller.setup_experiment(0.0)
    controller.enter_initialization_mode()
    controller.set_string([vr(controller, "stiffness_source")], [source])
    controller.set_real([vr(controller, "S1")], [math.nan])
    with pytest.raises(FmiCallError, match="controller input S1 = nan is not finite"):
        controller.exit_initialization_mode()
    # between steps: refused by the first doStep after it (sample 0 uses S_init, not the input)
    controller = new(SoftArmController)
    controller.setup_experiment(0.0)
    controller.enter_initialization_mode()
    controller.set_string([vr(controller, "stiffness_source")], [source])
    controller.exit_initialization_mode()
    controller.set_real([vr(controller, "S2")], [math.inf])
    assert controller.do_step(0.0, controller.T) is False
    assert "controller input S2 = inf is not finite" in controller.log_queue[-1].msg


def test_the_estimate_ignores_the_measured_stiffness() -> None:
    """Negative control: with stiffness_source = estimate the S inputs are not read, so not refused."""
    controller = new(SoftArmController)
    controller.setup_experiment(0.0)
    controller.enter_initialization_mode()
    controller.set_string([vr(controller, "stiffness_source")], ["estimate"])
    controller.set_real([vr(controller, "S1")], [math.nan])
    controller.exit_initialization_mode()
    assert controller.do_step(0.0, controller.T) and controller.do_step(controller.T, controller.T)


# appended to a copy of the FMU's slave module: a class that publishes another contract, and one that
# lost a listed attribute
OTHER_CONTRACT = """

class SoftArmPlant(SoftArmPlant):
    softarm_c_abi = (SoftArmPlant.softarm_c_abi[0] + 1, *SoftArmPlant.softarm_c_abi[1:])
"""
LOST_ATTRIBUTE = """

class SoftArmPlant(SoftArmPlant):
    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        del self.__dict__["fmi_state"]
"""


@pytest.mark.parametrize(
    ("patch", "message"),
    [
        (OTHER_CONTRACT, f"this binary reads version {C_BINARY_ABI[0]} of that contract"),
        (LOST_ATTRIBUTE, "the slave instance has no attribute 'fmi_state' (softarm_c_abi lists it)"),
    ],
)
def test_the_binary_refuses_a_slave_that_breaks_the_contract(plant_fmu, tmp_path, patch, message) -> None:
    unzipped = Path(fmpy.extract(str(plant_fmu), str(tmp_path / "plant")))
    resources = unzipped / "resources"
    source = resources / f"{(resources / 'slavemodule.txt').read_text().strip()}.py"
    source.write_text(source.read_text(encoding="utf-8") + patch, encoding="utf-8")
    md = fmpy.read_model_description(str(unzipped / "modelDescription.xml"))
    messages: list[str] = []
    callbacks = fmi2CallbackFunctions()
    callbacks.logger = fmi2CallbackLoggerTYPE(
        lambda env, name, status, cat, msg: messages.append(msg.decode())
    )
    callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(fmpy.calloc)
    callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(fmpy.free)
    slave = FMU2Slave(
        guid=md.guid, unzipDirectory=str(unzipped), modelIdentifier="SoftArmPlant", instanceName="contract"
    )
    with pytest.raises(Exception, match="Failed to instantiate"):
        slave.instantiate(loggingOn=True, callbacks=callbacks)
    assert any(message in m and m.startswith("fmi2Instantiate of SoftArmPlant") for m in messages), messages

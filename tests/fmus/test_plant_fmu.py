"""SoftArmPlant FMU through fmpy: validity, equality with the plant math, state, steps and bad input."""

from __future__ import annotations

import math
import zipfile
from pathlib import Path

import numpy as np
import pytest
from fmpy.fmi1 import FMICallException
from fmpy.validation import validate_fmu
from softarm.fmus.build import bundle_files, bundle_name, c_compiler
from softarm.plant.actuator import joint_stiffness, joint_torque
from softarm.plant.parameters import ArmParameters
from softarm.plant.simulate import advance

STATE = ("q1", "q2", "q1dot", "q2dot")
OUTPUTS = (*STATE, "S1", "S2", "tau1", "tau2")
X0 = np.array([0.85, 1.339711, 1.256637, 0.989602])
PRESSURES = {"P1a": 2.0e5, "P1b": 1.5e5, "P2a": 2.2e5, "P2b": 1.0e5}
START = {"q1_0": X0[0], "q2_0": X0[1], "q1dot_0": X0[2], "q2dot_0": X0[3], **PRESSURES}
FMI_WARNING, FMI_ERROR = 1, 3
# the binary the session's build gave the FMUs: the softarm C binary returns fmi2Error for a refused call
# (slave_base.FmiCallError); pythonfmu's fallback binary (no C compiler) logs it and returns OK/discard
NATIVE = c_compiler() is not None
REFUSED = "error" if NATIVE else "discard"


def initialize_refused(fmu, **values) -> None:
    """``fmu.initialize(**values)`` whose exitInitializationMode fails (fmi2Error from the C binary)."""
    if NATIVE:
        with pytest.raises(FMICallException, match="fmi2ExitInitializationMode failed with status 3"):
            fmu.initialize(**values)
    else:
        fmu.initialize(**values)  # pythonfmu's binary: logged, and every later doStep refused


def test_validate_fmu_reports_nothing(plant_fmu: Path) -> None:
    assert validate_fmu(str(plant_fmu)) == []


def test_model_description_declares_units_dependencies_and_flags(plant_fmu: Path) -> None:
    import fmpy

    md = fmpy.read_model_description(str(plant_fmu))
    assert md.coSimulation.needsExecutionTool is False
    assert md.coSimulation.canGetAndSetFMUstate and md.coSimulation.canSerializeFMUstate
    by_name = {v.name: v for v in md.modelVariables}
    assert (
        by_name["P1a"].unit == "Pa" and by_name["S1"].unit == "N.m/rad" and by_name["tau_ext1"].unit == "N.m"
    )
    assert all(v.variability in ("fixed", "tunable") for v in md.modelVariables if v.causality == "parameter")
    assert all(o.dependencies == [] for o in md.outputs)  # no direct feedthrough from inputs
    assert {u.variable.name for u in md.initialUnknowns} == set(OUTPUTS)
    assert float(md.defaultExperiment.stopTime) == 40.0 and float(md.defaultExperiment.stepSize) == 1e-3
    names = zipfile.ZipFile(plant_fmu).namelist()
    bundle = bundle_name(bundle_files())  # the same code in every FMU of a build, under a name of its own
    assert f"resources/{bundle}/plant/simulate.py" in names
    assert not {n.split("/")[1] for n in names if n.startswith("resources/")} & {"plant", "softarm", "fmus"}
    assert not any(
        "scipy" in zipfile.ZipFile(plant_fmu).read(n).decode(errors="ignore")
        for n in names
        if n.startswith("resources/plant/")
    )


def test_open_loop_equals_plant_math(plant_fmu: Path, open_fmu) -> None:
    fmu = open_fmu(plant_fmu)
    fmu.initialize(**START)
    arm, P, x = ArmParameters(), np.array(list(PRESSURES.values())), X0.copy()
    h, worst = 1e-3, 0.0
    for k in range(1000):
        fmu.slave.doStep(k * h, h)
        x = advance(x, P, (0.0, 0.0), h, 1e-3, arm)
        got = np.array(fmu.get(*OUTPUTS))
        want = np.concatenate([x, joint_stiffness(x[:2], P, arm), joint_torque(x[:2], P, arm)])
        worst = max(worst, float(np.max(np.abs(got - want) / np.maximum(1.0, np.abs(want)))))
    # the FMU calls the same functions with the same floats: any difference is a wrapper bug
    assert worst <= 1e-12


def test_outputs_hold_pressures_of_the_last_interval(plant_fmu: Path, open_fmu) -> None:
    fmu = open_fmu(plant_fmu)
    fmu.initialize(**START)
    s_before = fmu.get("S1")[0]
    fmu.set(P1a=4e5)  # set but not yet stepped: S1 must not change (no direct feedthrough)
    assert fmu.get("S1")[0] == s_before
    fmu.slave.doStep(0.0, 1e-3)
    q = fmu.get("q1", "q2")
    P = [4e5, 1.5e5, 2.2e5, 1.0e5]
    # S_meas,k = k M(q_k) P_(k-1): same float operations as the plant math
    assert fmu.get("S1")[0] == pytest.approx(joint_stiffness(q, P, ArmParameters())[0], rel=1e-14)


def test_variable_communication_steps_and_sub_steps(plant_fmu: Path, open_fmu) -> None:
    fmu = open_fmu(plant_fmu)
    fmu.initialize(h_max=1e-3, **START)
    arm, P, x, t = ArmParameters(), np.array(list(PRESSURES.values())), X0.copy(), 0.0
    for dt in (0.5e-3, 2.5e-3, 1e-3, 3e-3, 0.25e-3):
        fmu.slave.doStep(t, dt)
        t += dt  # the host's own points; the FMU compares them with its own time
        x = advance(x, P, (0.0, 0.0), dt, 1e-3, arm)
    # same sub-step counts (1, 3, 1, 3, 1) and same operations as advance()
    np.testing.assert_allclose(fmu.get(*STATE), x, rtol=1e-12)


def test_external_torque_moves_the_arm(plant_fmu: Path, open_fmu) -> None:
    fmu = open_fmu(plant_fmu)
    fmu.initialize(tau_ext1=0.5, **START)
    fmu.slave.doStep(0.0, 1e-3)
    x = advance(X0, list(PRESSURES.values()), (0.5, 0.0), 1e-3, 1e-3, ArmParameters())
    np.testing.assert_allclose(fmu.get(*STATE), x, rtol=1e-12)  # same operations as the math


def test_state_round_trip_continues_bit_identically(plant_fmu: Path, open_fmu) -> None:
    fmu = open_fmu(plant_fmu)
    fmu.initialize(**START)
    h = 1e-3
    for k in range(50):
        fmu.slave.doStep(k * h, h)
    state = fmu.slave.getFMUstate()
    blob = fmu.slave.serializeFMUstate(state)

    def run_on() -> list[float]:
        for k in range(50, 120):
            fmu.set(P1a=2.0e5 + 1e3 * k)
            fmu.slave.doStep(k * h, h)
        return fmu.get(*OUTPUTS)

    first = run_on()
    fmu.slave.setFMUstate(state)
    second = run_on()
    fmu.slave.setFMUstate(fmu.slave.deSerializeFMUstate(blob))
    third = run_on()
    assert first == second == third  # exact: the whole integrator state is restored
    fmu.slave.freeFMUstate(state)


def test_wrong_communication_point_is_refused(plant_fmu: Path, open_fmu) -> None:
    fmu = open_fmu(plant_fmu)
    fmu.initialize(**START)
    fmu.slave.doStep(0.0, 1e-3)
    with pytest.raises(FMICallException, match=REFUSED):
        fmu.slave.doStep(0.005, 1e-3)
    assert any("this FMU is at t = 0.001 s" in m for m in fmu.messages(FMI_ERROR))
    fmu.slave.doStep(1e-3, 1e-3)  # a refused call changes nothing: the right time point still steps


@pytest.mark.parametrize(
    ("name", "value", "needle"),
    [
        ("m1", -1.0, "m1 = -1.0 is not allowed: it must be finite and > 0"),
        ("R2", 0.0, "R2 = 0.0 is not allowed"),
        ("lmin1", 0.35, "lmin1 = 0.35 m is not allowed: it must be < lmax1 = 0.3 m"),
        ("P_max", -1.0, "P_max = -1.0 is not allowed"),
        ("h_max", 0.0, "h_max = 0.0 s is not allowed: it must lie in [1e-07, 1] s"),
        ("q1_0", 2.5, "q1_0 = 2.5 rad is not allowed: it must lie in the joint's range [0, 1.875]"),
    ],
)
def test_non_physical_parameter_fails_initialization(plant_fmu: Path, open_fmu, name, value, needle) -> None:
    fmu = open_fmu(plant_fmu)
    initialize_refused(fmu, **{name: value})
    errors = fmu.messages(FMI_ERROR)
    assert any(m.startswith("exitInitializationMode failed") and needle in m for m in errors), errors
    with pytest.raises(FMICallException, match=REFUSED):  # the failed instance refuses to step
        fmu.slave.doStep(0.0, 1e-3)


@pytest.mark.parametrize("value", [math.nan, math.inf])
def test_non_finite_input_fails_the_step(plant_fmu: Path, open_fmu, value: float) -> None:
    fmu = open_fmu(plant_fmu)
    fmu.initialize(**START)
    fmu.slave.doStep(0.0, 1e-3)
    fmu.set(tau_ext2=value)
    with pytest.raises(FMICallException, match="discard"):
        fmu.slave.doStep(1e-3, 1e-3)
    assert any(f"input tau_ext2 = {value!r} at t = 0.001 s" in m for m in fmu.messages(FMI_ERROR))


def test_an_overflowing_torque_fails_the_step_naming_state_and_inputs(plant_fmu: Path, open_fmu) -> None:
    fmu = open_fmu(plant_fmu)
    fmu.initialize(**START)
    fmu.set(tau_ext1=1e308)  # finite, but the accelerations overflow within the first RK4 stage
    with pytest.raises(FMICallException, match="discard"):
        fmu.slave.doStep(0.0, 1e-3)
    errors = fmu.messages(FMI_ERROR)
    assert any(
        "the arm cannot be integrated over [0, 0.001] s" in m and "tau_ext1, tau_ext2 = (1e+308" in m
        for m in errors
    ), errors


def test_out_of_range_pressure_is_clipped_and_warned_once_per_episode(plant_fmu: Path, open_fmu) -> None:
    fmu = open_fmu(plant_fmu)
    fmu.initialize(**START)
    ref = open_fmu(plant_fmu, "reference")
    ref.initialize(**{**START, "P2b": 0.0})
    h = 1e-3
    for k in range(6):
        fmu.set(P2b=-5e4 if k < 3 else (1e5 if k == 3 else -1e4))
        ref.set(P2b=0.0 if k != 3 else 1e5)
        fmu.slave.doStep(k * h, h)
        ref.slave.doStep(k * h, h)
    assert fmu.get(*OUTPUTS) == ref.get(*OUTPUTS)  # a clipped -P is exactly a vented muscle (0 Pa)
    warnings = [m for m in fmu.messages(FMI_WARNING) if "P2b" in m]
    assert len(warnings) == 2, warnings  # two episodes out of range: k = 0..2 and k = 4..5
    assert "outside [0, 600000] Pa" in warnings[0]


def test_joint_leaving_its_range_fails_with_time(plant_fmu: Path, open_fmu) -> None:
    fmu = open_fmu(plant_fmu)
    fmu.initialize(P1a=6e5, P2a=6e5)  # agonists at full pressure drive both joints to their upper end
    h = 1e-3
    with pytest.raises(FMICallException, match="discard"):
        for k in range(2000):
            fmu.slave.doStep(k * h, h)
    errors = fmu.messages(FMI_ERROR)
    assert any("left its admissible range [0, 1.875] rad" in m and "at t = " in m for m in errors), errors


def test_reset_returns_to_the_instantiated_state(plant_fmu: Path, open_fmu) -> None:
    def run(fmu, **values) -> list[float]:
        fmu.initialize(**values)
        for k in range(20):
            fmu.slave.doStep(k * 1e-3, 1e-3)
        return fmu.get(*OUTPUTS)

    fresh = run(open_fmu(plant_fmu, "fresh"), **START)
    fmu = open_fmu(plant_fmu, "reused")
    heavier = run(fmu, m1=2.0, tau_ext1=0.3, **START)
    fmu.slave.reset()
    # exact: after reset m1 and tau_ext1 are back at their start values, so this is the fresh run again
    assert run(fmu, **START) == fresh != heavier


def test_outputs_follow_parameters_in_initialization_mode(plant_fmu: Path, open_fmu) -> None:
    fmu = open_fmu(plant_fmu)
    fmu.slave.setupExperiment(startTime=0.0)
    fmu.slave.enterInitializationMode()
    fmu.set(q1_0=0.5, P1a=2e5, P1b=0.0, P2a=0.0, P2b=0.0)
    # libcosim and Ecos read the outputs here and hand them to the controller before exiting
    q1, s1 = fmu.get("q1", "S1")
    assert q1 == 0.5
    # the FMU calls the same stiffness function on the same floats: rounding only
    assert s1 == pytest.approx(
        float(joint_stiffness([0.5, X0[1]], [2e5, 0, 0, 0], ArmParameters())[0]), rel=1e-14
    )
    fmu.slave.exitInitializationMode()
    assert fmu.get("q1")[0] == 0.5


def test_fmpy_simulate_fmu_equals_the_math(plant_fmu: Path) -> None:
    """The one-call way users test a component in fmpy: ``fmpy.simulate_fmu`` with start values."""
    import fmpy
    from softarm.plant.simulate import advance_state

    result = fmpy.simulate_fmu(
        str(plant_fmu), stop_time=0.5, output_interval=1e-3, start_values=START, output=["q1", "q2"]
    )
    np.testing.assert_allclose(result["time"], np.arange(501) * 1e-3, rtol=0, atol=1e-12)  # fmpy's own t += h
    x, arm = tuple(float(v) for v in X0), ArmParameters()
    q = [x[:2]]
    for _ in range(500):
        x = advance_state(x, tuple(PRESSURES.values()), (0.0, 0.0), 1e-3, 1e-3, arm)
        q.append(x[:2])
    # the same function, but fmpy forms each step as the difference of accumulated times, so h differs
    # from 1e-3 by an ulp now and then: rounding-level differences (4e-16 rad seen), 1e-12 is ample
    np.testing.assert_allclose(np.column_stack([result["q1"], result["q2"]]), np.array(q), rtol=0, atol=1e-12)


def test_fmpy_simulate_fmu_ends_a_failed_run_at_the_last_good_step(plant_fmu: Path, capsys) -> None:
    """fmi2Discard is the only failure status a pythonfmu doStep can return without corrupting the host
    (see fmus/slave_base.py); fmpy then stops at fmi2LastSuccessfulTime and does not raise. With
    ``debug_logging=True`` it prints the reason (pythonfmu forwards no message with logging off)."""
    import fmpy

    # no pressure at all: the arm falls out of its range within a fraction of a second
    vented = dict.fromkeys(PRESSURES, 0.0)
    result = fmpy.simulate_fmu(
        str(plant_fmu), stop_time=1.0, output_interval=1e-3, start_values=vented, debug_logging=True
    )
    assert 0.05 < result["time"][-1] < 0.5
    out = capsys.readouterr().out
    assert "[ERROR] doStep(" in out and "left its admissible range" in out

"""SoftArmController FMU through fmpy: validity, equality with the pure step, state and bad input."""

from __future__ import annotations

import math
from pathlib import Path

import fmpy
import numpy as np
import pytest
from fmpy.fmi1 import FMICallException
from fmpy.validation import validate_fmu
from softarm.controller.parameters import ControllerParameters
from softarm.controller.step import Measurement, controller_step, initial_state
from softarm.fmus.build import c_compiler
from softarm.plant.actuator import joint_stiffness
from softarm.plant.parameters import ArmParameters
from softarm.plant.simulate import advance

MEASUREMENTS = ("q1", "q2", "q1dot", "q2dot", "S1", "S2")
PRESSURES = ("P1a", "P1b", "P2a", "P2b")
DIAGNOSTICS = (
    "q1d",
    "q2d",
    "Sd1",
    "Sd2",
    *(f"pihat{j}" for j in range(1, 9)),
    "nu1",
    "nu2",
    "S1hat",
    "S2hat",
)
X0 = (0.85, 1.339711, 1.256637, 0.989602)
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


H = 1e-3


def recorded_loop(
    n: int, params: ControllerParameters | None = None
) -> tuple[list[Measurement], list[tuple]]:
    """Plant outputs and pressures of ``n`` samples of the closed loop run on the pure functions."""
    params = params or ControllerParameters()
    arm, state, x = ArmParameters(), initial_state(params), np.array(X0)
    S, measurements, pressures = (5.0, 3.0), [], []
    for _ in range(n):
        m = Measurement(*x, *S)
        P, _, state = controller_step(state, m, None, params)
        measurements.append(m)
        pressures.append(P)
        x = advance(x, P, (0.0, 0.0), H, H, arm)
        S = tuple(joint_stiffness(x[:2], P, arm))
    return measurements, pressures


def test_validate_fmu_reports_nothing(controller_fmu: Path) -> None:
    assert validate_fmu(str(controller_fmu)) == []


def test_pressures_depend_directly_on_measurements(controller_fmu: Path) -> None:
    md = fmpy.read_model_description(str(controller_fmu))
    by_name = {o.variable.name: {d.name for d in o.dependencies} for o in md.outputs}
    assert set(MEASUREMENTS) <= by_name["P1a"]
    units = {v.name: v.unit for v in md.modelVariables}
    assert (
        units["P1a"] == "Pa"
        and units["q1"] == "rad"
        and units["S1"] == "N.m/rad"
        and units["K_d1"] == "N.s/rad"
    )


def test_fmu_returns_the_pure_step_pressures(controller_fmu: Path, open_fmu) -> None:
    measurements, pressures = recorded_loop(1500)
    fmu = open_fmu(controller_fmu)
    fmu.initialize(**dict(zip(MEASUREMENTS, measurements[0], strict=True)))
    worst = 0.0
    for k, (m, P) in enumerate(zip(measurements, pressures, strict=True)):
        fmu.set(**dict(zip(MEASUREMENTS, m, strict=True)))
        fmu.slave.doStep(k * H, H)
        got = np.array(fmu.get(*PRESSURES))
        worst = max(worst, float(np.max(np.abs(got - P) / np.abs(P))))
    # the FMU calls controller_step with the same floats: any difference is a wrapper bug
    assert worst <= 1e-12


def test_outputs_are_valid_after_initialization(controller_fmu: Path, open_fmu) -> None:
    measurements, pressures = recorded_loop(1)
    fmu = open_fmu(controller_fmu)
    fmu.initialize(**dict(zip(MEASUREMENTS, measurements[0], strict=True)))
    # sample 0 computed from the initial inputs: what a Jacobi host holds on [t0, t1)
    assert fmu.get(*PRESSURES) == list(pressures[0])
    fmu.slave.doStep(0.0, H)
    assert fmu.get(*PRESSURES) == list(pressures[0])  # doStep(t0) computes the same sample and advances


def test_state_round_trip_continues_bit_identically(controller_fmu: Path, open_fmu) -> None:
    measurements, _ = recorded_loop(300)
    fmu = open_fmu(controller_fmu)
    fmu.initialize(**dict(zip(MEASUREMENTS, measurements[0], strict=True)))
    for k in range(100):
        fmu.set(**dict(zip(MEASUREMENTS, measurements[k], strict=True)))
        fmu.slave.doStep(k * H, H)
    state = fmu.slave.getFMUstate()
    blob = fmu.slave.serializeFMUstate(state)

    def run_on() -> list[float]:
        rows = []
        for k in range(100, 300):
            fmu.set(**dict(zip(MEASUREMENTS, measurements[k], strict=True)))
            fmu.slave.doStep(k * H, H)
            rows.append(fmu.get(*PRESSURES, *DIAGNOSTICS))
        return rows

    first = run_on()
    fmu.slave.setFMUstate(state)
    second = run_on()
    fmu.slave.setFMUstate(fmu.slave.deSerializeFMUstate(blob))
    third = run_on()
    assert first == second == third  # exact: estimates, nu, tau_prev and counters are all restored
    fmu.slave.freeFMUstate(state)


def test_reference_inputs_drive_the_controller(controller_fmu: Path, open_fmu) -> None:
    measurements, _ = recorded_loop(50)
    internal = open_fmu(controller_fmu, "internal")
    external = open_fmu(controller_fmu, "external")
    m0 = dict(zip(MEASUREMENTS, measurements[0], strict=True))
    internal.initialize(**m0)
    external.initialize(reference_source="input", **m0)
    from softarm.controller.references import reference_at

    params = ControllerParameters()
    for k, m in enumerate(measurements):
        (qd1, qd2), (vd1, vd2), (ad1, ad2), (sd1, sd2) = reference_at(params, k)
        for fmu in (internal, external):
            fmu.set(**dict(zip(MEASUREMENTS, m, strict=True)))
        external.set(
            q1_ref=qd1,
            q2_ref=qd2,
            q1dot_ref=vd1,
            q2dot_ref=vd2,
            q1ddot_ref=ad1,
            q2ddot_ref=ad2,
            S1_ref=sd1,
            S2_ref=sd2,
        )
        internal.slave.doStep(k * H, H)
        external.slave.doStep(k * H, H)
        # the same references reach the same arithmetic: identical pressures
        assert external.get(*PRESSURES) == internal.get(*PRESSURES)


@pytest.mark.parametrize(
    ("values", "needle"),
    [
        # every message names the FMU parameter the user set, with its unit, as the plant's do
        ({"K_d1": 0.0}, "K_d1 = 0.0 N.s/rad is not allowed: it must be > 0"),
        ({"Lambda2": -1.0}, "Lambda2 = -1.0 1/s is not allowed: it must be > 0"),
        ({"Gamma3": 0.0}, "Gamma3 = 0.0 is not allowed: it must be > 0"),
        ({"K_s1": -5.0}, "K_s1 = -5.0 1/s is not allowed: it must be > 0"),
        ({"pihat0_8": math.nan}, "pihat0_8 = nan N is not allowed: it must be finite"),
        ({"lmax2": 0.2}, "lmax2 = 0.2 m is not allowed: it must be > lmin2 = 0.225"),
        ({"q2d_frequency": -0.1}, "q2d_frequency = -0.1 Hz is not allowed: it must be >= 0 Hz"),
        ({"T": 0.0}, "T = 0.0 s is not allowed: it must be > 0"),
        ({"stiffness_source": "magic"}, "stiffness_source = 'magic' is not allowed: it must be one of"),
        ({"delay_compensation": "psychic"}, "delay_compensation = 'psychic' is not allowed"),
        ({"q1d_offset": 1.7}, "q1d_offset ± q1d_amplitude = (1.7, 0.4) is not allowed: reference spans"),
        ({"Sd1_switches": 9}, "Sd1_switches = 9 is not allowed: it must be in [0, 4]"),
        ({"Sd1_v1": -1.0}, "Sd1_v1 = -1.0 N.m/rad is not allowed: it must be > 0"),
        ({"Sd2_t2": 1.0}, "Sd2_t2 = 1.0 s is not allowed: it must be >= the previous switch time 15.0 s"),
    ],
)
def test_invalid_parameter_fails_initialization(controller_fmu: Path, open_fmu, values, needle) -> None:
    fmu = open_fmu(controller_fmu)
    initialize_refused(fmu, **values)
    errors = fmu.messages(FMI_ERROR)
    assert any(m.startswith("exitInitializationMode failed") and needle in m for m in errors), errors
    with pytest.raises(FMICallException, match=REFUSED):  # the failed instance refuses to step
        fmu.slave.doStep(0.0, H)


def test_reference_outside_range_names_the_range(controller_fmu: Path, open_fmu) -> None:
    fmu = open_fmu(controller_fmu)
    initialize_refused(fmu, q2d_amplitude=1.0)
    assert any("admissible range" in m and "q2d_offset ± q2d_amplitude" in m for m in fmu.messages(FMI_ERROR))


@pytest.mark.parametrize("value", [math.nan, math.inf])
def test_non_finite_measurement_fails_the_step(controller_fmu: Path, open_fmu, value: float) -> None:
    fmu = open_fmu(controller_fmu)
    fmu.initialize()
    fmu.slave.doStep(0.0, H)
    fmu.set(q2dot=value)
    with pytest.raises(FMICallException, match="discard"):
        fmu.slave.doStep(H, H)
    assert any(
        f"q2dot = {value!r} is not finite" in m and "doStep(0.001 s" in m for m in fmu.messages(FMI_ERROR)
    )


@pytest.mark.parametrize("h", [1.5e-3, 0.5e-3, 2.0000001e-3])
def test_step_size_not_a_whole_number_of_samples_is_refused(controller_fmu: Path, open_fmu, h: float) -> None:
    fmu = open_fmu(controller_fmu)
    fmu.initialize()
    with pytest.raises(FMICallException, match="discard"):
        fmu.slave.doStep(0.0, h)
    assert any("differs from the sample period T = 0.001 s" in m for m in fmu.messages(FMI_ERROR))


OUTPUTS = (*PRESSURES, *DIAGNOSTICS)


def test_a_step_of_5t_equals_five_steps_of_t_with_the_inputs_held(controller_fmu: Path, open_fmu) -> None:
    # the measurements of a real loop at sample 3, held over samples 3..7 (a state off the start values)
    measurements, _ = recorded_loop(4)
    held = dict(zip(MEASUREMENTS, measurements[3], strict=True))
    one_step, five_steps = open_fmu(controller_fmu, "a"), open_fmu(controller_fmu, "b")
    for fmu in (one_step, five_steps):
        fmu.initialize()
        for k, m in enumerate(measurements[:3]):  # the same three samples of history
            fmu.set(**dict(zip(MEASUREMENTS, m, strict=True)))
            fmu.slave.doStep(k * H, H)
        fmu.set(**held)
    one_step.slave.doStep(3 * H, 5 * H)
    for k in range(3, 8):
        five_steps.slave.doStep(k * H, H)
    # bit for bit: the same samples run on the same inputs (no tolerance)
    assert one_step.get(*OUTPUTS) == five_steps.get(*OUTPUTS)
    # and the states agree: the next ordinary sample is the same in both
    one_step.slave.doStep(8 * H, H)
    five_steps.slave.doStep(8 * H, H)
    assert one_step.get(*OUTPUTS) == five_steps.get(*OUTPUTS)
    # a different count of samples gives a different state (the comparison can fail)
    four_steps = open_fmu(controller_fmu, "c")
    four_steps.initialize()
    for k, m in enumerate(measurements[:3]):
        four_steps.set(**dict(zip(MEASUREMENTS, m, strict=True)))
        four_steps.slave.doStep(k * H, H)
    four_steps.set(**held)
    four_steps.slave.doStep(3 * H, 4 * H)
    assert four_steps.get(*OUTPUTS) != five_steps.get(*OUTPUTS)


def test_a_step_of_n_samples_matches_the_pure_steps(controller_fmu: Path, open_fmu) -> None:
    # an independent computation: controller_step called n times on the same measurement
    params = ControllerParameters()
    fmu = open_fmu(controller_fmu)
    fmu.initialize()
    measurement = Measurement(*fmu.get(*MEASUREMENTS))
    state = initial_state(params)
    n = 64  # fmpy's step for the 40 s default experiment: 0.064 s
    for _ in range(n):
        pressures, _, state = controller_step(state, measurement, None, params)
    fmu.slave.doStep(0.0, n * H)
    # the same float operations in the same order: equal to rounding, rtol 1e-12 is margin
    np.testing.assert_allclose(fmu.get(*PRESSURES), pressures, rtol=1e-12, atol=0.0)


def test_infeasible_stiffness_is_clamped_counted_and_logged_once(controller_fmu: Path, open_fmu) -> None:
    # S_d1 = 1 N m/rad from t = 0.1 s is below S_min (the null-space clamp (docs/model.md) demo): clamp, not
    # an error
    n = 400
    params = ControllerParameters()
    fmu = open_fmu(controller_fmu)
    measurements, _ = recorded_loop(n)
    fmu.initialize(
        Sd1_switches=1, Sd1_t1=0.1, Sd1_v1=1.0, **dict(zip(MEASUREMENTS, measurements[0], strict=True))
    )
    for k in range(n):
        fmu.set(**dict(zip(MEASUREMENTS, measurements[k], strict=True)))
        fmu.slave.doStep(k * H, H)
    clamped = fmu.slave.getInteger([fmu.vr["n_nu_clamped"]])[0]
    assert clamped > 0
    warnings = [m for m in fmu.messages(FMI_WARNING) if "nu clamped" in m]
    assert len(warnings) == 1, warnings
    assert params.P_max == 6e5 and min(fmu.get(*PRESSURES)) >= 0.0


@pytest.mark.parametrize(
    ("name", "value", "needle"),
    [
        ("q1_ref", 2.0, "q1d = 2.0 rad is outside the joint's admissible range (0, 1.875) rad"),
        ("q2_ref", -0.1, "q2d = -0.1 rad is outside"),
        ("S2_ref", 0.0, "Sd2 = 0.0 N.m/rad must be > 0"),
    ],
)
def test_reference_input_outside_range_fails_the_step(
    controller_fmu: Path, open_fmu, name, value, needle
) -> None:
    fmu = open_fmu(controller_fmu)
    fmu.initialize(reference_source="input")
    fmu.set(**{name: value})
    with pytest.raises(FMICallException, match="discard"):
        fmu.slave.doStep(0.0, H)
    assert any(needle in m for m in fmu.messages(FMI_ERROR)), fmu.messages(FMI_ERROR)


def test_measurement_at_the_end_of_the_range_names_the_input(controller_fmu: Path, open_fmu) -> None:
    fmu = open_fmu(controller_fmu)
    fmu.initialize()
    fmu.slave.doStep(0.0, H)
    fmu.set(q1=0.0)  # q_lo: muscle b has no lever there, the kernel basis degenerates
    with pytest.raises(FMICallException, match="discard"):
        fmu.slave.doStep(H, H)
    assert any(
        "q1 = 0.0 rad is not inside the joint's admissible range (0, 1.875)" in m
        for m in fmu.messages(FMI_ERROR)
    )


def test_a_first_step_without_a_plant_state_takes_the_inputs_start_values(
    controller_fmu: Path, open_fmu
) -> None:
    """A host that passes nothing before the first step (fmpy's simulate_ssp writes 0.0 into every
    input) gives joint angles outside the joints' ranges: that sample takes the inputs' start values,
    with one warning, and equals the sample of a host that left the inputs alone (identity: the same
    inputs through the same code, so the same bits). From the second step on such inputs are refused."""
    md = fmpy.read_model_description(str(controller_fmu))
    outputs = [v.name for v in md.modelVariables if v.causality == "output" and v.type == "Real"]
    untouched = open_fmu(controller_fmu, "untouched")
    untouched.initialize()
    untouched.slave.doStep(0.0, 10 * H)  # fmpy's default step: 10 samples on the inputs of t = 0
    zeroed = open_fmu(controller_fmu, "zeroed")
    zeroed.initialize()
    zeroed.set(**{v.name: 0.0 for v in md.modelVariables if v.causality == "input"})
    zeroed.slave.doStep(0.0, 10 * H)
    assert zeroed.get(*outputs) == untouched.get(*outputs)
    (warning,) = [m for m in zeroed.messages(FMI_WARNING) if "no plant state at the first step" in m]
    assert "(q1 = 0.0 rad, q2 = 0.0 rad are outside the joints' ranges" in warning
    assert "sample 0 uses the inputs' start values (q1 = 0.85 rad, q2 = 1.33971 rad" in warning
    assert not untouched.messages(FMI_WARNING)
    with pytest.raises(FMICallException, match="discard"):
        zeroed.slave.doStep(10 * H, H)
    assert any("controller input q1 = 0.0 rad is not inside" in m for m in zeroed.messages(FMI_ERROR))


@pytest.mark.parametrize(("name", "value"), [("q2", math.nan), ("q2dot", math.inf), ("S1", 2e6)])
def test_a_bad_input_at_the_first_step_is_still_refused(controller_fmu: Path, open_fmu, name, value) -> None:
    # the start values stand in only for finite inputs of no plant state, never for a NaN or a huge value
    fmu = open_fmu(controller_fmu)
    fmu.initialize()
    fmu.set(**{"q1": 0.0, "q2": 0.0, name: value})
    with pytest.raises(FMICallException, match="discard"):
        fmu.slave.doStep(0.0, H)
    assert any(f"controller input {name} = " in m for m in fmu.messages(FMI_ERROR)), fmu.messages(FMI_ERROR)

"""The native FMUs on their own behave as the pythonfmu FMUs do: the plant holds its initial posture with
the holding pressures (recomputed at initialisation, or the host's pressures obeyed), and the controller
takes a communication step of n*T as n samples with the inputs held and refuses any other step.

Every comparison is between two independent computations: the C code of the native FMU on one side, the
pythonfmu FMU or the pure Python functions (the closed-form 2 x 2 solve for the holding pressures) on the
other. The native FMUs mirror the Python operation by operation, so the tolerance is 0 (bit for bit)
unless stated.
"""

from __future__ import annotations

import random
from pathlib import Path

import fmpy
import numpy as np
import pytest
from fmpy.fmi1 import FMICallException
from softarm.plant.equilibrium import HOLD_STIFFNESS, holding_pressures
from softarm.plant.parameters import ArmParameters

PRESSURES = ("P1a", "P1b", "P2a", "P2b")
PLANT_OUTPUTS = ("q1", "q2", "q1dot", "q2dot", "S1", "S2", "tau1", "tau2")
MEASUREMENTS = ("q1", "q2", "q1dot", "q2dot", "S1", "S2")
CONTROLLER_OUTPUTS = (
    *PRESSURES,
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
FMI_WARNING, FMI_ERROR = 1, 3
T = 1e-3


@pytest.fixture(scope="module")
def plants(plant_fmu: Path, native_fmus: dict[str, Path]) -> dict[str, Path]:
    """``kind -> plant FMU`` for the pythonfmu and the native plant."""
    return {"python": plant_fmu, "native": native_fmus["SoftArmPlant"]}


@pytest.fixture(scope="module")
def controllers(controller_fmu: Path, native_fmus: dict[str, Path]) -> dict[str, Path]:
    """``kind -> controller FMU`` for the pythonfmu and the native controller."""
    return {"python": controller_fmu, "native": native_fmus["SoftArmController"]}


def start_values(path: Path) -> dict[str, float]:
    """The Real start values the model description of ``path`` declares."""
    md = fmpy.read_model_description(str(path))
    return {v.name: float(v.start) for v in md.modelVariables if v.start is not None and v.type == "Real"}


# ------------------------------------------------------------------ the plant


def test_the_native_plant_alone_stays_at_rest_as_the_python_plant(plants: dict[str, Path]) -> None:
    results = {kind: fmpy.simulate_fmu(str(path)) for kind, path in plants.items()}
    python, native = results["python"], results["native"]
    assert python["time"][-1] == pytest.approx(40.0, abs=1e-9) and len(native) == len(python)
    # bit for bit: the same holding pressures and the same 40 000 RK4 steps (tolerance 0)
    for name in ("time", *PLANT_OUTPUTS):
        assert np.array_equal(python[name], native[name]), name
    # and at rest with the stated stiffness, as the Python plant's own test requires (rounding only:
    # 1e-9 rad, rad/s; rtol 1e-12 in S)
    q0 = (native["q1"][0], native["q2"][0])
    assert np.max(np.abs(native["q1"] - q0[0])) < 1e-9 and np.max(np.abs(native["q2"] - q0[1])) < 1e-9
    assert np.max(np.abs(native["q1dot"])) < 1e-9 and np.max(np.abs(native["q2dot"])) < 1e-9
    np.testing.assert_allclose(native["S1"], HOLD_STIFFNESS[0], rtol=1e-12)
    np.testing.assert_allclose(native["S2"], HOLD_STIFFNESS[1], rtol=1e-12)


def test_the_native_plant_declares_the_python_plants_start_values(plants: dict[str, Path]) -> None:
    python, native = (start_values(plants[k]) for k in ("python", "native"))
    assert native == python
    assert (native["q1dot_0"], native["q2dot_0"]) == (0.0, 0.0)


def _postures(n: int) -> list[tuple[float, float]]:
    """``n`` postures spread over the default joints' range (both pivot orders of the 2 x 2 solve)."""
    rng = random.Random(20261218)
    lo, hi = ArmParameters().joint1.q_lo, ArmParameters().joint1.q_hi
    return [(rng.uniform(lo, hi), rng.uniform(lo, hi)) for _ in range(n)]


@pytest.mark.parametrize(
    "values",
    [
        pytest.param({}, id="start-values"),
        pytest.param({"q1_0": 0.6, "q2_0": 1.0}, id="other-angles"),
        pytest.param({"m2": 0.35, "g": 9.7, "R1": 0.021}, id="other-parameters"),
    ],
)
def test_native_held_pressures_are_the_pure_functions(
    plants: dict[str, Path], open_fmu, values: dict[str, float]
) -> None:
    from softarm.fmus.plant_fmu import PARAMETER_NAMES, arm_from_values

    held = {}
    for kind, path in plants.items():
        fmu = open_fmu(path, kind)
        fmu.initialize(**values)
        held[kind] = fmu.get(*PRESSURES)
        angles = tuple(fmu.get("q1_0", "q2_0"))
        parameters = dict(zip(PARAMETER_NAMES, fmu.get(*PARAMETER_NAMES), strict=True))
    # C against plant.equilibrium on the same floats, the same operations in the same order: tolerance 0
    assert held["native"] == [float(v) for v in holding_pressures(angles, arm_from_values(parameters))]
    assert held["native"] == held["python"]


def test_native_held_pressures_over_the_joint_range(plants: dict[str, Path], open_fmu) -> None:
    # 40 postures over the joint range: the C 2 x 2 solve gives the Python one to the last bit
    fmu = open_fmu(plants["native"])
    for q1, q2 in _postures(40):
        fmu.slave.reset()
        fmu.initialize(q1_0=q1, q2_0=q2)
        assert fmu.get(*PRESSURES) == [float(v) for v in holding_pressures((q1, q2), ArmParameters())]


def test_the_native_plant_obeys_the_pressures_a_host_sets(plants: dict[str, Path], open_fmu) -> None:
    start = start_values(plants["native"])
    moved = {}
    for kind, path in plants.items():
        fmu = open_fmu(path, kind)
        # one pressure set, to another posture: nothing is recomputed, the other three keep their start
        fmu.initialize(q1_0=0.6, P1a=1.0e5)
        assert fmu.get(*PRESSURES) == [1.0e5, start["P1b"], start["P2a"], start["P2b"]]
        fmu.slave.doStep(0.0, 0.1)
        moved[kind] = fmu.get(*PLANT_OUTPUTS)
    assert abs(moved["native"][0] - 0.6) > 1e-3  # not held: it moves
    assert moved["native"] == moved["python"]


def test_a_posture_that_cannot_be_held_warns_and_clips_as_the_python_plant(
    plants: dict[str, Path], open_fmu
) -> None:
    # g = 60 m/s2: joint 1's b muscle would need a negative pressure
    outputs, warnings = {}, {}
    for kind, path in plants.items():
        fmu = open_fmu(path, kind)
        fmu.initialize(g=60.0)
        outputs[kind] = fmu.get(*PRESSURES, *PLANT_OUTPUTS)
        warnings[kind] = [m for m in fmu.messages(FMI_WARNING) if "cannot be held" in m or "outside" in m]
    assert outputs["native"] == outputs["python"]
    assert outputs["native"][1] < 0.0  # the input holds the unclipped value
    assert len(warnings["native"]) == 2, warnings  # the posture, then the clipped input
    assert warnings["native"] == warnings["python"]


def test_native_preview_before_initialisation_is_the_python_ones(plants: dict[str, Path], open_fmu) -> None:
    outputs = {}
    for kind, path in plants.items():
        fmu = open_fmu(path, kind)
        fmu.slave.setupExperiment(startTime=0.0)
        fmu.slave.enterInitializationMode()
        fmu.set(q1_0=0.7, m1=0.6)
        outputs[kind] = fmu.get(*PLANT_OUTPUTS)
        fmu.slave.exitInitializationMode()
    assert outputs["native"] == outputs["python"]


# ------------------------------------------------------------------ the controller


def _controller_after_three_samples(open_fmu, path: Path, name: str):
    """A controller that ran three samples on varying measurements, then holds a fourth one."""
    fmu = open_fmu(path, name)
    fmu.initialize()
    base = fmu.get(*MEASUREMENTS)
    for k in range(3):
        fmu.set(
            **{
                n: v + 1e-3 * (k + 1) * (j + 1)
                for j, (n, v) in enumerate(zip(MEASUREMENTS, base, strict=True))
            }
        )
        fmu.slave.doStep(k * T, T)
    fmu.set(**{n: v + 5e-3 * (j + 1) for j, (n, v) in enumerate(zip(MEASUREMENTS, base, strict=True))})
    return fmu


def test_a_native_step_of_5t_equals_five_steps_of_t_and_the_python_step(
    controllers: dict[str, Path], open_fmu
) -> None:
    native = controllers["native"]
    one_step = _controller_after_three_samples(open_fmu, native, "one")
    five_steps = _controller_after_three_samples(open_fmu, native, "five")
    python = _controller_after_three_samples(open_fmu, controllers["python"], "python")
    one_step.slave.doStep(3 * T, 5 * T)
    python.slave.doStep(3 * T, 5 * T)
    for k in range(3, 8):
        five_steps.slave.doStep(k * T, T)
    # bit for bit (tolerance 0): the same five samples on the same held inputs, in C and in Python
    assert one_step.get(*CONTROLLER_OUTPUTS) == five_steps.get(*CONTROLLER_OUTPUTS)
    assert one_step.get(*CONTROLLER_OUTPUTS) == python.get(*CONTROLLER_OUTPUTS)
    # the states agree too: the next ordinary sample is the same in all three
    for fmu in (one_step, five_steps, python):
        fmu.slave.doStep(8 * T, T)
    assert one_step.get(*CONTROLLER_OUTPUTS) == five_steps.get(*CONTROLLER_OUTPUTS)
    assert one_step.get(*CONTROLLER_OUTPUTS) == python.get(*CONTROLLER_OUTPUTS)
    # four samples differ from five (the comparison can fail)
    four = _controller_after_three_samples(open_fmu, native, "four")
    four.slave.doStep(3 * T, 4 * T)
    four.slave.doStep(7 * T, T)
    assert four.get(*CONTROLLER_OUTPUTS) != five_steps.get(*CONTROLLER_OUTPUTS)


@pytest.mark.parametrize("h", [1.5e-3, 0.5e-3, 2.0000001e-3])
def test_a_native_step_not_a_whole_number_of_samples_is_refused_as_the_python_one(
    controllers: dict[str, Path], open_fmu, h: float
) -> None:
    refused = {}
    for kind, path in controllers.items():
        fmu = open_fmu(path, kind)
        fmu.initialize()
        with pytest.raises(FMICallException) as info:
            fmu.slave.doStep(0.0, h)
        refused[kind] = (str(info.value), [m for m in fmu.messages(FMI_ERROR) if "sample period" in m])
    assert refused["native"] == refused["python"]
    assert len(refused["native"][1]) == 1
    assert (
        f"step size {h!r} s differs from the sample period T = 0.001 s (a communication step must be"
        in (refused["native"][1][0])
    )

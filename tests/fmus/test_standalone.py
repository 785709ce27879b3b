"""Each FMU on its own in fmpy, as a user first tries it: ``fmpy.simulate_fmu(path)`` with no arguments."""

from __future__ import annotations

from pathlib import Path

import fmpy
import numpy as np
import pytest
from softarm.fmus.plant_fmu import INITIAL_VALUES
from softarm.plant.equilibrium import HOLD_STIFFNESS, holding_pressures
from softarm.plant.parameters import ArmParameters

PRESSURES = ("P1a", "P1b", "P2a", "P2b")


@pytest.fixture(scope="module")
def pulse_fmu(fmu_dir: Path) -> Path:
    from softarm.fmus.build import build_fmu, fmu_spec

    return build_fmu(fmu_spec("TorquePulse"), fmu_dir)


def default_run(path: Path, **kwargs) -> tuple[np.ndarray, float]:
    """fmpy's run of the FMU's default experiment, and that experiment's stop time [s]."""
    stop = float(fmpy.read_model_description(str(path)).defaultExperiment.stopTime)
    return fmpy.simulate_fmu(str(path), **kwargs), stop


@pytest.mark.parametrize("name", ["plant_fmu", "controller_fmu", "pulse_fmu"])
def test_simulate_fmu_with_no_arguments_runs_to_the_default_stop_time(name: str, request) -> None:
    result, stop = default_run(request.getfixturevalue(name))
    # fmpy stops at the last successful step when a doStep fails: reaching the stop time means none did
    # (its time grid is n * h, so the last point is the stop time to rounding: 1e-9 s)
    assert stop == 40.0
    assert result["time"][-1] == pytest.approx(stop, abs=1e-9)
    assert len(result) > 2


def test_the_plant_alone_stays_at_rest(plant_fmu: Path) -> None:
    result, _ = default_run(plant_fmu)
    q0 = (result["q1"][0], result["q2"][0])
    # the holding pressures balance gravity to rounding (~1e-15 N.m): 40 s move the arm by ~1e-13 rad
    assert np.max(np.abs(result["q1"] - q0[0])) < 1e-9
    assert np.max(np.abs(result["q2"] - q0[1])) < 1e-9
    assert np.max(np.abs(result["q1dot"])) < 1e-9 and np.max(np.abs(result["q2dot"])) < 1e-9
    # with the stated stiffness (the same float operations as the pure function: rtol 1e-12 is margin)
    np.testing.assert_allclose(result["S1"], HOLD_STIFFNESS[0], rtol=1e-12)
    np.testing.assert_allclose(result["S2"], HOLD_STIFFNESS[1], rtol=1e-12)


def test_the_pressure_start_values_are_the_holding_pressures(plant_fmu: Path) -> None:
    md = fmpy.read_model_description(str(plant_fmu))
    start = {v.name: float(v.start) for v in md.modelVariables if v.start is not None}
    # the angles as the FMU holds them (the XML's 16 digits of q2_0 round its last bit away)
    held = holding_pressures(INITIAL_VALUES[:2], ArmParameters())
    assert [start[n] for n in ("q1_0", "q2_0")] == [float(f"{v:.16g}") for v in INITIAL_VALUES[:2]]
    assert (start["q1dot_0"], start["q2dot_0"]) == (0.0, 0.0)
    # the same function, written with the 16 significant digits of pythonfmu's model description
    assert [start[n] for n in PRESSURES] == [float(f"{v:.16g}") for v in held]


def test_a_host_that_sets_the_written_start_values_gets_the_held_posture(plant_fmu: Path, open_fmu) -> None:
    # hosts such as the FMU Compliance Checker set every input to its start value from the XML
    md = fmpy.read_model_description(str(plant_fmu))
    start = {v.name: float(v.start) for v in md.modelVariables if v.start is not None}
    fmu = open_fmu(plant_fmu)
    fmu.initialize(q1_0=0.6, **{n: start[n] for n in PRESSURES})
    q2_0 = fmu.get("q2_0")[0]
    assert fmu.get(*PRESSURES) == [float(v) for v in holding_pressures((0.6, q2_0), ArmParameters())]


def test_other_initial_angles_move_the_equilibrium(plant_fmu: Path, open_fmu) -> None:
    q0 = (0.6, 1.0)
    result = fmpy.simulate_fmu(
        str(plant_fmu), stop_time=5.0, output_interval=1e-2, start_values={"q1_0": q0[0], "q2_0": q0[1]}
    )
    # at rest at the new posture (rounding only, as above)
    assert np.max(np.abs(result["q1"] - q0[0])) < 1e-9 and np.max(np.abs(result["q2"] - q0[1])) < 1e-9
    # the FMU's input values after initialisation are the pure function's pressures at the new posture
    fmu = open_fmu(plant_fmu)
    fmu.initialize(q1_0=q0[0], q2_0=q0[1])
    held = holding_pressures(q0, ArmParameters())
    assert fmu.get(*PRESSURES) == [float(v) for v in held]  # the same function on the same floats


def test_pressures_the_host_sets_are_obeyed(plant_fmu: Path, open_fmu) -> None:
    fmu = open_fmu(plant_fmu)
    md = fmpy.read_model_description(str(plant_fmu))
    start = {v.name: float(v.start) for v in md.modelVariables if v.start is not None}
    # one pressure set, to another posture: nothing is recomputed, the other three keep their start
    fmu.initialize(q1_0=0.6, P1a=1.0e5)
    assert fmu.get(*PRESSURES) == [1.0e5, start["P1b"], start["P2a"], start["P2b"]]
    fmu.slave.doStep(0.0, 0.1)
    assert abs(fmu.get("q1")[0] - 0.6) > 1e-3  # not held: it moves

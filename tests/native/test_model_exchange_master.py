"""The master integrating the native plant as a model-exchange component: short runs against the same
plant in co-simulation (the 40 s study: test_model_exchange_study.py)."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest
from fmpy.validation import validate_fmu
from softarm.orchestrator.errors import FMULoadError, SystemDescriptionError
from softarm.orchestrator.interface import fmu_interface
from softarm.orchestrator.master import simulate
from softarm.orchestrator.model_exchange import FMI3ModelExchangeSlave, ModelExchangeSlave, make_slave
from softarm.orchestrator.slaves import FMUSlave
from softarm.orchestrator.stopping import StopToken
from softarm.orchestrator.study.runs import load_scenario
from softarm.orchestrator.system import Component, Solver, apply_overrides

RK4 = Solver("rk4")
CVODE = Solver("cvode", rtol=1e-10, atol=1e-12)
RK45 = Solver("rk45", rtol=1e-8, atol=1e-10)


def _native(fmu_dir: Path, to_native, scenario: str, *overrides: str):
    system, _ = load_scenario(scenario, fmu_dir)
    return to_native(apply_overrides(system, list(overrides)))


def test_the_interface_is_the_descriptions_or_else_the_fmus(native_fmus, me_plant: Path) -> None:
    both = Component("plant", native_fmus["SoftArmPlant"])
    assert type(make_slave(both, validate=False)) is FMUSlave  # co-simulation when the FMU offers it
    only = make_slave(Component("plant", me_plant))  # validated by fmpy on the way
    assert isinstance(only, ModelExchangeSlave) and only.solver == Solver()  # the default: CVODE
    asked = make_slave(dataclasses.replace(both, interface="model-exchange", solver=RK4), validate=False)
    assert isinstance(asked, ModelExchangeSlave) and asked.solver == RK4
    assert (asked.nx, asked.nz) == (4, 4)  # q1, q2, q1dot, q2dot; the joints' range ends
    # the copy is the same FMU without its CoSimulation element
    assert fmu_interface(me_plant).kinds == ("model exchange",)
    assert fmu_interface(me_plant).guid == fmu_interface(native_fmus["SoftArmPlant"]).guid
    assert validate_fmu(str(me_plant)) == []
    with pytest.raises(FMULoadError, match=r"co-simulation FMUs only .*ModelExchangeSlave"):
        FMUSlave(me_plant, "plant", validate=False)


def test_model_exchange_asked_of_a_co_simulation_only_fmu_is_refused(
    fmu_dir: Path, plant_fmu: Path, controller_fmu: Path, with_plant, tmp_path: Path
) -> None:
    from softarm.orchestrator.preflight import PreflightError
    from softarm.orchestrator.study.preflight import prepare_system

    system, _ = load_scenario("default", fmu_dir)  # the pythonfmu plant: co-simulation only
    expected = (
        f'components.plant.interface = "model-exchange", but {plant_fmu} has no model exchange interface '
        "(it has co-simulation)"
    )
    with pytest.raises(SystemDescriptionError) as info:
        simulate(with_plant(system, "model-exchange"))
    assert str(info.value) == expected
    with pytest.raises(
        SystemDescriptionError, match=r"components\.plant\.solver is given, but plant runs as co"
    ):
        simulate(with_plant(system, None, RK4))
    # softarm run says so before anything runs
    scenario = tmp_path / "me.toml"
    scenario.write_text(
        (Path(__file__).parents[2] / "orchestrator/study/scenarios/default.toml")
        .read_text()
        .replace('fmu = "{fmus}/SoftArmPlant.fmu"', f'fmu = "{plant_fmu}"\ninterface = "model-exchange"')
        .replace("{fmus}", str(fmu_dir))
    )
    with pytest.raises(PreflightError) as refused:
        prepare_system(str(scenario), build=False)
    assert any(expected in line for line in refused.value.problems), refused.value.problems


@pytest.mark.parametrize("h_max", [1e-3, 2.5e-4])
def test_rk4_sub_steps_give_the_co_simulation_plants_rows_bit_for_bit(
    fmu_dir: Path, native_fmus, to_native, with_plant, h_max: float
) -> None:
    system = _native(fmu_dir, to_native, "default", "experiment.stop=2.0", f"plant.h_max={h_max}")
    cs = simulate(system, validate=False)
    me = simulate(with_plant(system, "model-exchange", Solver("rk4", max_step=h_max)), validate=False)
    assert me.columns == cs.columns
    # the same arithmetic in the same order (integrators.RK4, plant.c rk4): identity, every value
    np.testing.assert_array_equal(me.data, cs.data)
    # negative control: another sub-step count is another table
    other = simulate(with_plant(system, "model-exchange", Solver("rk4", max_step=h_max / 2)), validate=False)
    assert not np.array_equal(other.data, cs.data)


@pytest.mark.parametrize("version", ["2.0", "3.0"])
def test_a_joint_leaving_its_range_stops_the_run_in_the_same_step(
    fmu_dir: Path, native_fmus, native3_fmus, to_native, with_plant, version: str
) -> None:
    # a 40 N.m pulse at 0.2 s throws joint 1 out of its range (the CS plant fails at t = 0.3 s); the
    # FMI 2.0 CS plant is the reference of the model-exchange plant of either FMI version
    system = _native(
        fmu_dir,
        to_native,
        "disturbance",
        "experiment.stop=1.0",
        "pulse.start=0.2",
        "pulse.duration=0.2",
        "pulse.amplitude1=40",
    )
    cs = simulate(system, raise_on_error=False, validate=False)
    assert (
        cs.status == "error"
        and cs.error.instance == "plant"
        and "left its admissible range" in str(cs.error.log)
    )
    plant = native_fmus["SoftArmPlant"] if version == "2.0" else native3_fmus["SoftArmPlant"]
    runs = {}
    for key, solver in (("rk4", RK4), ("rk45", RK45), ("cvode", CVODE)):
        me = simulate(
            with_plant(system, "model-exchange", solver, plant), raise_on_error=False, validate=False
        )
        error = runs[key] = me.error
        assert me.status == "error", solver
        # where and when: the same communication step; why: the plant's own message
        assert (error.instance, error.call, error.time) == ("plant", cs.error.call, cs.error.time), solver
        assert me.time_reached == cs.time_reached and len(me.data) == len(cs.data)
        line = error.one_line()
        assert f"fmi{version[0]}CompletedIntegratorStep" in line and "joint 1 angle q1" in line, line
        assert "left its admissible range [0, 1.875] rad" in line, line
        if key == "rk4":
            np.testing.assert_array_equal(me.data, cs.data)  # the rows before the failure, bit for bit
    # CVODE locates the crossing inside the step (its root finding on the event indicators)
    at = float(runs["cvode"].one_line().split("at t = ")[-1].split(" s")[0])
    assert cs.error.time < at < cs.error.time + system.experiment.step


def test_a_stop_request_ends_a_model_exchange_run_as_a_co_simulation_run(
    fmu_dir: Path, native_fmus, to_native, with_plant
) -> None:
    system = _native(fmu_dir, to_native, "default", "experiment.stop=1.0")

    def stopped(run_system):
        token = StopToken()

        def progress(k: int, n: int, t: float) -> None:
            if k == 300:
                token.request()

        return simulate(
            run_system,
            progress=progress,
            progress_every=100,
            raise_on_error=False,
            stop=token,
            validate=False,
        )

    cs, me = stopped(system), stopped(with_plant(system, "model-exchange", RK4))
    assert me.status == cs.status == "interrupted"
    # the step after the progress call at k = 300 is not made: t_301 is the last point reached
    assert me.time_reached == cs.time_reached == pytest.approx(0.301, abs=1e-12)  # 1e-12 s: rounding
    np.testing.assert_array_equal(me.data, cs.data)  # the same rows, bit for bit (RK4: identity)


@pytest.mark.parametrize("version", ["2.0", "3.0"])
@pytest.mark.parametrize("solver", [RK4, CVODE], ids=["rk4", "cvode"])
def test_fmu_state_set_back_repeats_the_steps_bit_for_bit(
    me_plant: Path, native3_fmus: dict[str, Path], solver: Solver, version: str
) -> None:
    # the slave keeps nothing between steps that the FMU state does not hold: states are read from the
    # FMU at each step, and a set state restarts the integrator; the same inputs give the same bits
    # (both FMI versions: the one integration, ModelExchange)
    if version == "2.0":
        slave = ModelExchangeSlave(me_plant, "plant", solver=solver, validate=False)
    else:
        slave = FMI3ModelExchangeSlave(native3_fmus["SoftArmPlant"], "plant", solver=solver, validate=False)
    slave.bind(["P1a", "P1b", "P2a", "P2b"], ["q1", "q2", "q1dot", "q2dot", "S1"])
    slave.setup(0.0, 1.0, {})
    pressures = np.array([2.2e5, 1.3e5, 1.6e5, 1.0e5])
    slave.set_inputs(pressures)
    slave.exit_initialization()
    out = np.zeros(5)
    h = 1e-3

    def steps(k0: int, k1: int) -> np.ndarray:
        rows = []
        for k in range(k0, k1):
            slave.set_inputs(pressures * (1.0 + 0.1 * np.sin(0.05 * k)))  # new inputs every step
            slave.do_step(k * h, h)
            slave.get_outputs(out)
            rows.append(out.copy())
        return np.array(rows)

    try:
        steps(0, 50)
        state = slave.get_state()
        first = steps(50, 100)
        slave.set_state(state)
        slave.get_outputs(out)
        again = steps(50, 100)
        slave.free_state(state)
    finally:
        slave.terminate()
        slave.free()
    assert not np.array_equal(first[0], first[-1])  # the arm moved
    np.testing.assert_array_equal(again, first)  # identity: the same computation from the same state

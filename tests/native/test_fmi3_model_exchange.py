"""The master integrating the FMI 3.0 native plant as a model-exchange component, against the FMI 2.0
native co-simulation pair.

The FMI 3.0 plant (``SoftArmPlantNative3.fmu``) is the same C model as the FMI 2.0 one behind another FMI
layer; :class:`~orchestrator.model_exchange.FMI3ModelExchangeSlave` integrates it with the integration
of the FMI 2.0 model-exchange slave (the same class, :class:`~orchestrator.model_exchange.ModelExchange`,
calling fmi3 functions). With ``rk4`` at one sub-step per 1 ms step its right-hand side is evaluated at
the same stages, in the same order, as the co-simulation plant's own RK4 (``plant.c``), so the exchange
table is the FMI 2.0 pair's bit for bit; with CVODE it is the FMI 2.0 model-exchange plant's bit for bit
(the same C functions under the same solver) and within 1e-6 rad of the co-simulation plant. The runs
last 1 s or 2 s, but for one 40 s comparison of the whole default study.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest
from softarm.orchestrator.errors import FMULoadError, SystemDescriptionError
from softarm.orchestrator.fmi3 import FMI3Slave
from softarm.orchestrator.master import simulate
from softarm.orchestrator.model_exchange import FMI3ModelExchangeSlave, ModelExchangeSlave, make_slave
from softarm.orchestrator.study.runs import exchange_from_results, load_scenario
from softarm.orchestrator.system import Component, Solver, apply_overrides, replace_fmu

RK4 = Solver("rk4")
CVODE = Solver("cvode", rtol=1e-10, atol=1e-12)
#: the issue's bound on the joint angles of a variable-step solver against the CS plant [rad]
Q_BOUND = 1e-6
#: the FMI 2.0 native pair: the reference of every comparison here
FMI2 = {"plant": "SoftArmPlantNative", "controller": "SoftArmControllerNative", "pulse": "TorquePulseNative"}


def _system(fmu_dir: Path, scenario: str, models: dict[str, str], *overrides: str):
    """``scenario`` with those components' FMUs replaced by the native ones named (same folder)."""
    system, _ = load_scenario(scenario, fmu_dir)
    system = apply_overrides(system, list(overrides))
    for comp in system.components:
        model = models.get(comp.name, FMI2.get(comp.name))
        if model is not None:
            path = fmu_dir / f"{model}.fmu"
            assert path.is_file(), path
            system = replace_fmu(system, comp.name, path)
    return system


def _me_plant3(fmu_dir: Path, scenario: str, controller: str, solver: Solver, *overrides: str):
    """``scenario`` with the FMI 3.0 plant as model exchange by ``solver`` beside ``controller``."""
    system = _system(
        fmu_dir, scenario, {"plant": "SoftArmPlantNative3", "controller": controller}, *overrides
    )
    return _as_me(system, solver)


def _as_me(system, solver: Solver):
    def changed(comp):
        if comp.name != "plant":
            return comp
        return dataclasses.replace(comp, interface="model-exchange", solver=solver)

    return dataclasses.replace(system, components=tuple(changed(c) for c in system.components))


def _q(results) -> np.ndarray:
    return np.column_stack([results["plant.q1"], results["plant.q2"]])


@pytest.fixture(scope="module")
def short_cs(fmu_dir: Path, native_fmus, native3_fmus):
    """The FMI 2.0 native co-simulation pair over 2 s of the default study: (system, results)."""
    system = _system(fmu_dir, "default", {}, "experiment.stop=2.0")
    return system, simulate(system, validate=False)


def test_the_fmi3_plant_runs_as_model_exchange_when_asked(
    native3_fmus: dict[str, Path], tmp_path: Path
) -> None:
    from softarm.fmus.native_build import model_exchange_only

    plant = native3_fmus["SoftArmPlant"]
    both = Component("plant", plant)
    assert type(make_slave(both, validate=False)) is FMI3Slave  # co-simulation when the FMU offers it
    asked = make_slave(dataclasses.replace(both, interface="model-exchange", solver=RK4), validate=False)
    assert type(asked) is FMI3ModelExchangeSlave and asked.solver == RK4
    assert (asked.nx, asked.nz) == (4, 4)  # q1, q2, q1dot, q2dot; the joints' range ends
    only = model_exchange_only(plant, tmp_path / "PlantME3.fmu")
    default = make_slave(Component("plant", only))  # validated by fmpy on the way
    assert type(default) is FMI3ModelExchangeSlave and default.solver == Solver()  # the default: CVODE
    with pytest.raises(
        FMULoadError, match=r"this slave runs FMI 3\.0 co-simulation FMUs .*FMI3ModelExchange"
    ):
        FMI3Slave(only, "plant", validate=False)
    # each version's slave refuses the other's FMU, naming both versions
    with pytest.raises(FMULoadError, match=r"is an FMI 3\.0 FMU .* no FMI 2\.0 model-exchange interface"):
        ModelExchangeSlave(plant, "plant", validate=False)


def test_model_exchange_asked_of_an_fmi3_fmu_without_it_is_refused(
    fmu_dir: Path, native3_fmus: dict[str, Path], tmp_path: Path
) -> None:
    from softarm.orchestrator.preflight import PreflightError
    from softarm.orchestrator.study.preflight import prepare_system

    controller = native3_fmus["SoftArmController"]  # FMI 3.0 co-simulation only
    system = _system(fmu_dir, "default", {"controller": "SoftArmControllerNative3"}, "experiment.stop=0.1")
    asked = dataclasses.replace(
        system,
        components=tuple(
            dataclasses.replace(c, interface="model-exchange") if c.name == "controller" else c
            for c in system.components
        ),
    )
    expected = (
        f'components.controller.interface = "model-exchange", but {controller} has no model exchange '
        "interface (it has co-simulation)"
    )
    with pytest.raises(SystemDescriptionError) as info:
        simulate(asked, validate=False)
    assert str(info.value) == expected
    with pytest.raises(
        FMULoadError, match=r"is an FMI 3\.0 FMU \(co-simulation\); it has no FMI 3\.0 model-ex"
    ):
        FMI3ModelExchangeSlave(controller, "controller", validate=False)
    # softarm run says so before anything runs
    scenario = tmp_path / "me.toml"
    scenario.write_text(
        (Path(__file__).parents[2] / "orchestrator/study/scenarios/default.toml")
        .read_text()
        .replace(
            'fmu = "{fmus}/SoftArmController.fmu"', f'fmu = "{controller}"\ninterface = "model-exchange"'
        )
        .replace("{fmus}", str(fmu_dir))
    )
    with pytest.raises(PreflightError) as refused:
        prepare_system(str(scenario), build=False)
    assert any(expected in line for line in refused.value.problems), refused.value.problems


def test_the_preflight_and_the_contract_take_an_fmi3_model_exchange_only_fmu(
    native3_fmus: dict[str, Path], tmp_path: Path
) -> None:
    import fmpy
    from softarm.fmus.native_build import model_exchange_only
    from softarm.orchestrator.preflight import check_fmu_file
    from softarm.orchestrator.study.contract import check_fmu

    only = model_exchange_only(native3_fmus["SoftArmPlant"], tmp_path / "PlantME3.fmu")
    problems, binary = check_fmu_file(only)  # its binary loaded, the model-exchange functions found
    expected = f"binaries/{fmpy.platform_tuple}/SoftArmPlantNative3{fmpy.sharedLibraryExtension}"
    assert problems == [] and binary == expected, (problems, binary)
    report = check_fmu(only, "plant")  # as for an FMI 2.0 one: a note, no error
    assert report.ok, report.format()
    assert any(n.startswith("model exchange only: the master integrates it") for n in report.notes), report


@pytest.mark.parametrize("controller", ["SoftArmControllerNative", "SoftArmControllerNative3"])
def test_rk4_gives_the_fmi2_pairs_rows_bit_for_bit(fmu_dir: Path, short_cs, controller: str) -> None:
    system, cs = short_cs
    me = simulate(_me_plant3(fmu_dir, "default", controller, RK4, "experiment.stop=2.0"), validate=False)
    assert me.status == "ok" and me.columns == cs.columns
    # the same arithmetic in the same order (integrators.RK4, plant.c rk4): identity, every value
    np.testing.assert_array_equal(exchange_from_results(me, system), exchange_from_results(cs, system))
    np.testing.assert_array_equal(me.data, cs.data)
    assert np.ptp(np.asarray(me["plant.q1"])) > 1e-3  # the arm moved: not a comparison of constants
    # negative control: two sub-steps per step are another table
    halved = Solver("rk4", max_step=5e-4)
    other = simulate(
        _me_plant3(fmu_dir, "default", controller, halved, "experiment.stop=2.0"), validate=False
    )
    assert not np.array_equal(other.data, cs.data)


def test_cvode_follows_the_co_simulation_plant_and_is_the_fmi2_model_exchange_plant(
    fmu_dir: Path, short_cs
) -> None:
    system, cs = short_cs
    system3 = _me_plant3(fmu_dir, "default", "SoftArmControllerNative3", CVODE, "experiment.stop=2.0")
    me3 = simulate(system3, validate=False)
    dq = np.abs(_q(me3) - _q(cs)).max()
    print(f"\nFMI 3.0 ME plant, CVODE {CVODE}, 2 s: max|dq| = {dq:.3g} rad against the FMI 2.0 CS pair")
    assert me3.status == "ok" and len(me3.data) == len(cs.data) == 2001
    # the bound; the difference is the CS plant's RK4 error at 1 ms plus CVODE's (its rtol)
    assert dq <= Q_BOUND
    # the FMI 2.0 plant as model exchange under the same solver: the same C functions, the same
    # integrator, the same calls in the same order: identity
    me2 = simulate(_as_me(system, CVODE), validate=False)
    np.testing.assert_array_equal(me3.data, me2.data)


@pytest.mark.slow
def test_the_40_s_default_study_with_the_fmi3_model_exchange_plant_is_the_fmi2_pairs(
    fmu_dir: Path, native_fmus, native3_fmus, same_exchange
) -> None:
    reference = _system(fmu_dir, "default", {})  # the whole 40 s study
    assert reference.experiment.stop == 40.0
    cs = simulate(reference, validate=False)
    me = simulate(_me_plant3(fmu_dir, "default", "SoftArmControllerNative3", RK4), validate=False)
    a, b = exchange_from_results(me, reference), exchange_from_results(cs, reference)
    same_exchange(a, b)  # the SPEC's tolerances (implied by the identity below)
    np.testing.assert_array_equal(a, b)  # identity: the same arithmetic in the same order
    np.testing.assert_array_equal(me.data, cs.data)
    assert np.ptp(np.asarray(me["plant.q1"])) > 0.1  # the arm moved: not a comparison of constants

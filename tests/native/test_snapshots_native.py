"""Snapshots with the native FMUs: cut at 1 s and continued, the runs give the uninterrupted run's table.

The FMI 2.0 native pair runs in the master's compiled loop, which the cut must stop at the snapshot's
step and restart there; the FMI 3.0 pair (the controller in Event Mode) goes through the generic
stepper and fmi3SerializeFMUState. Every comparison is ``np.array_equal`` (identity): the same calls on
FMUs restored to the same state leave no room for any difference.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest


@pytest.fixture(scope="module")
def short(fmu_dir: Path, native_fmus: dict[str, Path], to_native):
    """The default study cut to 2 s, with the FMI 2.0 native FMUs."""
    from softarm.orchestrator.study.runs import load_scenario
    from softarm.orchestrator.system import apply_overrides

    system, _ = load_scenario("default", fmu_dir)
    return to_native(apply_overrides(system, ["experiment.stop=2.0"]))


def _fmi3(system, fmu_dir: Path):
    from softarm.orchestrator.system import replace_fmu

    for comp in system.components:
        system = replace_fmu(system, comp.name, fmu_dir / f"{Path(comp.fmu).stem}3.fmu")
    return system


def test_the_compiled_loop_is_cut_and_continued(short) -> None:
    from softarm.orchestrator.master import create_slaves, simulate
    from softarm.orchestrator.plan import build_plan
    from softarm.orchestrator.stepping import CompiledStepper, GenericStepper, choose_stepper
    from softarm.orchestrator.wiring import resolve

    slaves = create_slaves(short, validate=False)
    try:  # the native FMUs were compiled here, so the run is made by the compiled loop, which the cut splits
        plan = build_plan(short, resolve(short, slaves), slaves)
        generic = GenericStepper(plan)
        started: list = []
        assert generic.initialize(started).completed
        assert isinstance(choose_stepper(plan, generic), CompiledStepper)
    finally:
        for slave in slaves.values():
            slave.free()
    whole = simulate(short, validate=False)
    cut = simulate(short, validate=False, snapshot_at=[1.0])
    assert np.array_equal(whole.data, cut.data)
    (snap,) = cut.snapshots
    continued = simulate(short, validate=False, resume=snap)
    assert np.array_equal(continued.data, whole.data)


def test_fmi3_native_pair(short, fmu_dir: Path, native3_fmus: dict[str, Path]) -> None:
    from softarm.orchestrator.master import simulate

    system = _fmi3(short, fmu_dir)
    whole = simulate(system, validate=False)
    cut = simulate(system, validate=False, snapshot_at=[1.0])
    assert np.array_equal(whole.data, cut.data)
    (snap,) = cut.snapshots
    assert {c.fmi_version for c in snap.components} == {"3.0"}
    continued = simulate(system, validate=False, resume=snap)
    assert continued.error is None, continued.error
    assert np.array_equal(continued.data, whole.data)


def test_a_python_fmu_snapshot_is_refused_for_the_native_fmus(short, fmu_dir: Path) -> None:
    from softarm.orchestrator.master import simulate
    from softarm.orchestrator.snapshot import SnapshotError
    from softarm.orchestrator.study.runs import load_scenario
    from softarm.orchestrator.system import apply_overrides

    python, _ = load_scenario("default", fmu_dir)
    (snap,) = simulate(
        apply_overrides(python, ["experiment.stop=2.0"]), validate=False, snapshot_at=[1.0]
    ).snapshots
    with pytest.raises(SnapshotError, match="is another FMU"):
        simulate(short, validate=False, resume=snap)


#: the model-exchange plant's solvers: rk4 fixed, the others adaptive (tolerances of the ME tests)
ME_SOLVERS = {
    "rk4": {"method": "rk4"},
    "rk45": {"method": "rk45", "rtol": 1e-8, "atol": 1e-10},
    "bdf": {"method": "bdf", "rtol": 1e-8, "atol": 1e-10},
    "cvode": {"method": "cvode", "rtol": 1e-10, "atol": 1e-12},
}


@pytest.mark.parametrize("solver", list(ME_SOLVERS))
def test_a_model_exchange_plant_is_cut_and_continued_bit_for_bit(short, with_plant, solver: str) -> None:
    # the plant integrated by the master: its FMU state plus the slave's record (inputs, states the
    # last step ended with, the restart flag, the next time event, the sampled outputs). rk4 and
    # solve_ivp's rk45 and bdf start afresh at every step, so nothing else is kept; CVODE is restarted
    # whenever the plant's inputs change, which the controller's pressures do at every step here, so
    # it restarts at the snapshot's step in the uninterrupted run as well. Identity throughout.
    from softarm.orchestrator.master import simulate
    from softarm.orchestrator.system import Solver

    system = with_plant(short, "model-exchange", Solver(**ME_SOLVERS[solver]))
    whole = simulate(system, validate=False)
    cut = simulate(system, validate=False, snapshot_at=[1.0])
    assert whole.error is None and cut.error is None, (whole.error, cut.error)
    assert np.array_equal(whole.data, cut.data)  # taking the snapshot changes nothing
    (snap,) = cut.snapshots
    assert snap.component("plant").host["model_exchange"]["method"] == solver
    continued = simulate(system, validate=False, resume=snap)
    assert continued.error is None, continued.error
    assert not np.array_equal(whole.data[snap.rows], whole.data[-1])  # the arm moved after the cut
    assert np.array_equal(continued.data, whole.data)


def test_an_fmi3_model_exchange_plant_is_cut_and_continued_bit_for_bit(
    short, fmu_dir: Path, native3_fmus: dict[str, Path], with_plant
) -> None:
    from softarm.orchestrator.master import simulate
    from softarm.orchestrator.system import Solver

    system = with_plant(_fmi3(short, fmu_dir), "model-exchange", Solver("rk4"))
    whole = simulate(system, validate=False)
    cut = simulate(system, validate=False, snapshot_at=[1.0])
    assert np.array_equal(whole.data, cut.data)
    (snap,) = cut.snapshots
    assert snap.component("plant").fmi_version == "3.0"
    continued = simulate(system, validate=False, resume=snap)
    assert continued.error is None, continued.error
    assert np.array_equal(continued.data, whole.data)  # identity


def test_cvode_with_inputs_held_restarts_at_the_snapshot_to_its_tolerance(short, with_plant) -> None:
    # the plant alone, its pressures held at their start values: no input changes, so the
    # uninterrupted run carries CVODE's history (step size, order, Nordsieck array) across the
    # communication points, which fmpy gives no access to; the continued run restarts CVODE at 1 s
    import dataclasses

    from softarm.orchestrator.master import simulate
    from softarm.orchestrator.system import Solver

    solver = Solver(**ME_SOLVERS["cvode"])
    alone = with_plant(short, "model-exchange", solver)
    alone = dataclasses.replace(
        alone,
        experiment=dataclasses.replace(alone.experiment, order=None),
        components=(alone.component("plant"),),
        connections=(),
        record=("plant.*",),
    )
    cut = simulate(alone, validate=False, snapshot_at=[1.0])
    assert cut.error is None, cut.error
    (snap,) = cut.snapshots
    continued = simulate(alone, validate=False, resume=snap)
    assert continued.error is None, continued.error
    # the rows before the cut are the snapshot's own; those stepped after it are CVODE's again
    assert np.array_equal(continued.data[: snap.rows], cut.data[: snap.rows])
    stepped, after = continued.data[snap.rows :], cut.data[snap.rows :]
    assert not np.array_equal(stepped, after)  # the restart is seen: not bit for bit
    # each run is a CVODE solution to rtol = 1e-10 (atol 1e-12); the two differ by their error after
    # the restart, which stays within 100 rtol of each column's largest magnitude over the second
    # (measured: 5.7e-10, in q2dot; 1.1e-11 in q1, i.e. 1.6e-11 rad)
    scale = np.abs(after).max(axis=0)
    assert np.all(np.abs(stepped - after) <= 100 * solver.rtol * scale)


@pytest.mark.parametrize("version", ["2.0", "3.0"])
def test_a_model_exchange_slaves_record_goes_with_its_state(
    me_plant: Path, native3_fmus: dict[str, Path], version: str
) -> None:
    # another instance, restored from the bytes and the record of the first after 50 steps, has the
    # first's record (the inputs it compares the next ones with, the states the last step ended with,
    # the sampled outputs, the next time event) and makes the same next steps; identity
    from softarm.orchestrator.errors import OrchestratorError
    from softarm.orchestrator.model_exchange import FMI3ModelExchangeSlave, ModelExchangeSlave
    from softarm.orchestrator.system import Solver

    def made(solver: Solver):
        if version == "2.0":
            slave = ModelExchangeSlave(me_plant, "plant", solver=solver, validate=False)
        else:
            fmu = native3_fmus["SoftArmPlant"]
            slave = FMI3ModelExchangeSlave(fmu, "plant", solver=solver, validate=False)
        slave.bind(["P1a", "P1b", "P2a", "P2b"], ["q1", "q2", "q1dot", "q2dot", "S1"])
        slave.setup(0.0, 1.0, {})
        slave.set_inputs(pressures)
        slave.exit_initialization()
        return slave

    pressures = np.array([2.2e5, 1.3e5, 1.6e5, 1.0e5])
    h, out = 1e-3, np.zeros(5)

    def steps(slave, k0: int, k1: int) -> np.ndarray:
        rows = []
        for k in range(k0, k1):
            slave.set_inputs(pressures * (1.0 + 0.1 * np.sin(0.05 * k)))
            slave.do_step(k * h, h)
            slave.get_outputs(out)
            rows.append(out.copy())
        return np.array(rows)

    first, second, other = made(Solver("rk4")), made(Solver("rk4")), made(Solver("rk45"))
    try:
        steps(first, 0, 50)
        state, record = first.serialize_state(), first.host_record()
        assert record["model_exchange"]["method"] == "rk4"
        second.restore_state(state)
        second.restore_host_record(record)
        assert second.host_record() == record
        np.testing.assert_array_equal(steps(second, 50, 60), steps(first, 50, 60))
        other.restore_state(state)
        with pytest.raises(
            OrchestratorError, match="taken with solver 'rk4', this run integrates with 'rk45'"
        ):
            other.restore_host_record(record)
    finally:
        for slave in (first, second, other):
            slave.terminate()
            slave.free()


def test_a_model_exchange_fmu_that_cannot_serialize_its_state_is_refused(
    short, with_plant, me_plant: Path, tmp_path: Path
) -> None:
    import zipfile

    from softarm.orchestrator.snapshot import SnapshotError, check_snapshot_times
    from softarm.orchestrator.system import Solver

    system = with_plant(short, "model-exchange", Solver("rk4"), me_plant)
    assert check_snapshot_times(system, [1.0]) == (round(1.0 / system.experiment.step),)
    flagless = tmp_path / "PlantME.fmu"  # the same FMU, its ModelExchange element without the flag
    with zipfile.ZipFile(me_plant) as src, zipfile.ZipFile(flagless, "w") as dst:
        for item in src.infolist():
            data = src.read(item)
            if item.filename == "modelDescription.xml":
                text = data.decode("utf-8")
                assert 'canSerializeFMUstate="true"' in text
                data = text.replace('canSerializeFMUstate="true"', 'canSerializeFMUstate="false"').encode()
            dst.writestr(item, data)
    with pytest.raises(SnapshotError, match=r"plant: .* cannot serialize its FMU state as model exchange"):
        check_snapshot_times(with_plant(short, "model-exchange", Solver("rk4"), flagless), [1.0])


def test_verify_judges_a_continued_default_run_as_the_uninterrupted_one(
    native_fmus: dict[str, Path], tmp_path: Path
) -> None:
    # the whole 40 s default study, cut at 20 s: the checks that look before the cut (AC1-AC3's
    # windows from t0, AC5's stiffness steps at 10 s and 15 s, AC6's ideal response from S at t0,
    # AC9's estimates over the whole run) must see the rows before it, which the snapshot carries
    import softarm

    whole = softarm.run(native=True, companion=False, snapshot_at=20.0)
    (snap,) = whole.snapshots
    continued = softarm.run(from_snapshot=snap, native=True, out=tmp_path / "B")  # read back from disk
    assert continued.metadata["rows_from_snapshot"] == snap.rows == 20000
    assert np.array_equal(continued.table.to_numpy(), whole.table.to_numpy())  # identity
    assert np.array_equal(continued.exchange.to_numpy(), whole.exchange.to_numpy())
    got, want = continued.verify(), whole.verify()
    assert [c.id for c in got] == [c.id for c in want] == [f"AC{i}" for i in range(1, 11)]
    for mine, theirs in zip(got, want, strict=True):
        # identity: the same rows give the same numbers (AC7 is N/A in both: no run B)
        assert (mine.verdict, mine.detail, mine.not_applicable) == (
            theirs.verdict,
            theirs.detail,
            theirs.not_applicable,
        ), mine.id
        assert np.array_equal(mine.values, theirs.values, equal_nan=True), mine.id
    assert [c.verdict for c in got].count("PASS") == 9


@pytest.mark.parametrize(
    ("version", "deserialize"), [("2.0", "fmi2DeSerializeFMUstate"), ("3.0", "fmi3DeserializeFMUState")]
)
def test_the_state_methods_call_and_name_the_functions_of_the_slaves_version(
    native_fmus: dict[str, Path], native3_fmus: dict[str, Path], version: str, deserialize: str
) -> None:
    from softarm.orchestrator.errors import SlaveCallError
    from softarm.orchestrator.loader import fmu_slave

    fmu = (native3_fmus if version == "3.0" else native_fmus)["SoftArmPlant"]
    slave = fmu_slave(fmu, "plant", validate=False)
    try:
        slave.bind((), ("q1", "q2"))
        slave.setup(0.0, 1.0, {})
        slave.exit_initialization()
        slave.do_step(0.0, 1e-3)
        data = slave.serialize_state()
        slave.do_step(1e-3, 1e-3)
        after, again = np.zeros(2), np.zeros(2)
        slave.get_outputs(after)
        slave.restore_state(data)  # back to t = 1 ms: the same step gives the same outputs
        slave.do_step(1e-3, 1e-3)
        slave.get_outputs(again)
        assert np.array_equal(again, after)  # identity: the same calls from the same state
        with pytest.raises(SlaveCallError) as refused:
            slave.restore_state(b"not a state")
        assert refused.value.call == deserialize, refused.value
        assert str(refused.value).startswith(f"{deserialize} returned status"), refused.value
    finally:
        slave.free()

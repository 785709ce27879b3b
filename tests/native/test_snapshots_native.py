"""Snapshots with the native FMUs: cut at 1 s and continued, the runs give the uninterrupted run's rows.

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
    assert np.array_equal(continued.data, whole.data[snap.rows :])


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
    assert np.array_equal(continued.data, whole.data[snap.rows :])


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

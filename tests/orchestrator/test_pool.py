"""FMU instances kept between runs (:class:`orchestrator.pool.SlavePool`): instantiated once, reset
between runs, and every run's numbers those of fresh instances.

Each comparison is bit for bit (``np.array_equal``, no tolerance): ``fmi2Reset`` puts an instance back
in the state of a fresh one, so a run of a kept instance is the same computation as a run of a new
one. The runs interleave different parameter sets, so that a state left over from the run before
would show.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest
from softarm.orchestrator import master
from softarm.orchestrator.pool import SlavePool
from softarm.orchestrator.slaves import FMUSlave, FunctionSlave


@pytest.fixture(scope="module")
def native_dir(fmu_dir: Path, native_builds: list[Path]) -> Path:
    """The tests' FMU folder with the native FMUs built beside the pythonfmu ones (once per session)."""
    return fmu_dir


def _system(fmu_dir: Path, native: bool, *overrides: str):
    from softarm.orchestrator.study.runs import load_scenario
    from softarm.orchestrator.system import apply_overrides, replace_fmu

    system, _ = load_scenario("default", fmu_dir)
    if native:
        for comp in system.components:
            path = Path(comp.fmu)
            system = replace_fmu(system, comp.name, path.with_name(f"{path.stem}Native.fmu"))
    return apply_overrides(system, list(overrides))


#: parameter sets that change the plant, the controller and the stiffness source
SETS = (
    ("plant.m1=1.1", "controller.Lambda1=9.0"),
    ("plant.K2=0.04", "controller.stiffness_source=estimate"),
    ("plant.m2=0.7", "controller.stiffness_source=measured_corrected"),
)


@pytest.mark.parametrize(("native", "stop"), [(True, "1.5"), (False, "0.3")], ids=["native", "pythonfmu"])
def test_kept_instances_give_the_numbers_of_fresh_ones(native_dir, native, stop) -> None:
    systems = [_system(native_dir, native, f"experiment.stop={stop}", *s) for s in SETS]
    fresh = [master.simulate(s, validate=False) for s in systems]
    with SlavePool() as pool:
        kept = [master.simulate(s, validate=False, pool=pool) for s in (*systems, *reversed(systems))]
        assert (pool.created, pool.reused) == (2, 2 * len(SETS) * 2 - 2)  # one instance per component
    for a, b in zip((*fresh, *reversed(fresh)), kept, strict=True):
        assert b.status == "ok" and a.columns == b.columns and a.messages == b.messages
        assert np.array_equal(a.data, b.data)


def test_a_failed_run_frees_its_instances(native_dir) -> None:
    """A run that fails (the plant leaves its range: joint 1's muscles 750 times as strong) does not
    give its instances back to be kept; the next run gets new ones, with the numbers of fresh ones."""
    good = _system(native_dir, True, "experiment.stop=0.5")
    bad = _system(native_dir, True, "experiment.stop=1.0", "plant.K1=30")
    with SlavePool() as pool:
        master.simulate(good, validate=False, pool=pool)
        failed = master.simulate(bad, validate=False, pool=pool, raise_on_error=False)
        assert failed.status == "error"
        again = master.simulate(good, validate=False, pool=pool)
        assert pool.created == 4  # two for the first run, two after the failed one freed its own
    assert np.array_equal(again.data, master.simulate(good, validate=False).data)


def test_an_fmu_changed_on_disk_is_instantiated_anew(native_dir, tmp_path) -> None:
    import shutil

    from softarm.orchestrator.system import replace_fmu

    copy = tmp_path / "SoftArmPlantNative.fmu"
    shutil.copy2(native_dir / "SoftArmPlantNative.fmu", copy)
    system = replace_fmu(_system(native_dir, True, "experiment.stop=0.2"), "plant", copy)
    with SlavePool() as pool:
        master.simulate(system, validate=False, pool=pool)
        stat = copy.stat()
        os.utime(copy, ns=(stat.st_atime_ns, stat.st_mtime_ns + 10**9))  # rewritten, as a rebuild does
        master.simulate(system, validate=False, pool=pool)
        assert (pool.created, pool.reused) == (3, 1)  # the controller kept, the plant made again


def test_only_co_simulation_fmu_slaves_are_kept_and_given_slaves_are_left_alone(native_dir) -> None:
    system = _system(native_dir, True, "experiment.stop=0.1")
    with SlavePool() as pool:
        slaves = master.create_slaves(system, pool=pool)
        assert all(type(s) is FMUSlave and pool.lent(s) for s in slaves.values())
        fake = FunctionSlave("other", {"y": 0.0}, lambda t, h, u: {})
        assert not pool.give_back(fake, keep=True)  # not the pool's: not freed, not kept
        assert fake.calls == []
        for slave in slaves.values():
            assert pool.give_back(slave, keep=False)  # never set up: freed
        assert not any(pool.lent(s) for s in slaves.values())


def test_a_reset_instance_starts_with_an_empty_log(native_dir) -> None:
    """What the instance logged in its run before belongs to that run: a reset one starts empty."""
    from softarm.orchestrator.errors import LogMessage

    slave = FMUSlave(native_dir / "SoftArmPlantNative.fmu", "plant", validate=False)
    slave.bind((), ())
    slave.setup(0.0, 1.0, {})
    entry = LogMessage.of_code("plant", 1, "logStatusWarning", "from the run before")
    slave.log.append(entry)
    slave.warnings.append(entry)
    slave.warnings_dropped = 2
    try:
        slave.reset()
        assert (list(slave.log), slave.warnings, slave.warnings_dropped) == ([], [], 0)
        slave.setup(0.0, 1.0, {})  # set up again on the same instance
        slave.exit_initialization()
    finally:
        slave.free()
    with pytest.raises(Exception, match="fmi2Reset"):
        slave.reset()  # freed: nothing to reset

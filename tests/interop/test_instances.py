"""Both FMUs in one process: several instances, reset, state round trips, instantiate/free cycles, memory.

All runs here are the closed loop of the controller-first order (docs/model.md) through fmpy. Comparisons are
exact: the same FMU code runs
the same float operations in every instance, so any difference is state shared between instances or lost
by a reset or a state round trip.
"""

from __future__ import annotations

import sys
from collections.abc import Iterator

import numpy as np
import pytest

pytestmark = pytest.mark.interop

# Measured on the 2-core reference machine (pythonfmu 0.7.0, fmpy 0.3.x): every fmi2Instantiate of a
# pythonfmu FMU compiles and executes the slave script into a fresh namespace that is never released
# (one more class object per instantiation stays alive) and inserts resources/ into sys.path once more:
# about 28 kB per plant and 26 kB per controller instantiation; 47 kB per cycle measured below. Memory
# per *step* does not grow at all. The bound allows ~2x the known leak; a per-cycle leak of anything
# larger (a re-imported numpy, a retained FMU state per step, log buffers) fails it.
CYCLE_GROWTH_BOUND_KB = 100.0
# a long run must not grow: 8000 steps x 128 bytes = 1 MB would already be a per-step leak
LONG_RUN_GROWTH_BOUND_MB = 1.0


def rss_mb() -> float:
    """Resident set size of this process [MB] from /proc/self/status."""
    with open("/proc/self/status", encoding="ascii") as fh:
        for line in fh:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0
    raise RuntimeError("no VmRSS line in /proc/self/status")


@pytest.fixture
def restore_sys_path() -> Iterator[None]:
    """Undo pythonfmu's one-``sys.path``-entry-per-instantiation for the rest of the session."""
    saved = list(sys.path)
    yield
    sys.path[:] = saved


def test_two_instances_of_each_fmu_do_not_share_state(
    plant_info, controller_info, instance_factory, closed_loop
) -> None:
    configs = {
        "a": ({}, {}),
        "b": ({"m2": 0.9, "q1_0": 0.86}, {"Sd1_initial": 7.0, "Lambda1": 15.0}),
    }
    loops = {}
    for tag, (plant_values, controller_values) in configs.items():
        plant = instance_factory(plant_info, f"plant_{tag}")
        controller = instance_factory(controller_info, f"controller_{tag}")
        plant.initialize(**plant_values)
        controller.initialize(**controller_values)
        loops[tag] = closed_loop(plant, controller)
    together = {tag: [] for tag in loops}
    for k0 in range(0, 300, 50):  # interleaved: 50 steps of a, 50 of b, ...
        for tag, loop in loops.items():
            together[tag].append(loop.run(k0, k0 + 50))
    for tag, (plant_values, controller_values) in configs.items():
        plant = instance_factory(plant_info, f"solo_plant_{tag}")
        controller = instance_factory(controller_info, f"solo_controller_{tag}")
        plant.initialize(**plant_values)
        controller.initialize(**controller_values)
        alone = closed_loop(plant, controller).run(0, 300)
        np.testing.assert_array_equal(np.vstack(together[tag]), alone)
    assert not np.array_equal(np.vstack(together["a"]), np.vstack(together["b"]))


def test_reset_restarts_both_fmus_from_scratch(
    plant_info, controller_info, instance_factory, closed_loop
) -> None:
    plant = instance_factory(plant_info, "plant")
    controller = instance_factory(controller_info, "controller")
    plant.initialize(m2=0.9)
    controller.initialize(delay_compensation="euler")
    loop = closed_loop(plant, controller)
    first = loop.run(0, 200)
    for inst in (plant, controller):
        inst.slave.reset()  # back to the instantiated state with the start values
    plant.initialize(m2=0.9)
    controller.initialize(delay_compensation="euler")
    np.testing.assert_array_equal(loop.run(0, 200), first)


def test_state_round_trip_into_fresh_instances(
    plant_info, controller_info, instance_factory, closed_loop
) -> None:
    plant = instance_factory(plant_info, "plant")
    controller = instance_factory(controller_info, "controller")
    plant.initialize()
    controller.initialize()
    loop = closed_loop(plant, controller)
    loop.run(0, 150)
    blobs = []
    for inst in (plant, controller):
        state = inst.slave.getFMUstate()
        blobs.append(inst.slave.serializeFMUstate(state))
        inst.slave.freeFMUstate(state)
    reference = loop.run(150, 300)

    copies = []
    for info, blob, name in zip((plant_info, controller_info), blobs, ("plant2", "controller2"), strict=True):
        inst = instance_factory(info, name)
        inst.initialize()
        state = inst.slave.deSerializeFMUstate(blob)
        inst.slave.setFMUstate(state)
        inst.slave.freeFMUstate(state)
        copies.append(inst)
    np.testing.assert_array_equal(closed_loop(*copies).run(150, 300), reference)


def test_instantiate_free_cycles_keep_memory_bounded(
    plant_info, controller_info, instance_factory, closed_loop, restore_sys_path
) -> None:
    rss = []
    for cycle in range(300):
        plant = instance_factory(plant_info, f"plant{cycle}")
        controller = instance_factory(controller_info, f"controller{cycle}")
        plant.initialize()
        controller.initialize()
        loop = closed_loop(plant, controller)
        loop.run(0, 5)
        for inst in (plant, controller):
            state = inst.slave.getFMUstate()
            inst.slave.setFMUstate(state)
            inst.slave.freeFMUstate(state)
        loop.run(5, 10)
        controller.free()
        plant.free()
        rss.append(rss_mb())
    growth_kb = (rss[-1] - rss[99]) * 1024.0 / 200
    assert growth_kb < CYCLE_GROWTH_BOUND_KB, f"RSS grows {growth_kb:.1f} kB per cycle over cycles 100-300"


def test_long_closed_loop_does_not_grow(plant_info, controller_info, instance_factory, closed_loop) -> None:
    plant = instance_factory(plant_info, "plant")
    controller = instance_factory(controller_info, "controller")
    plant.initialize()
    controller.initialize()
    loop = closed_loop(plant, controller)
    loop.run(0, 2000)  # warm-up: caches, allocator pools
    before = rss_mb()
    loop.run(2000, 10000)
    growth = rss_mb() - before
    assert growth < LONG_RUN_GROWTH_BOUND_MB, f"RSS grew {growth:.2f} MB over 8000 closed-loop steps"

"""The C binary's direct access to the slave's variables, and its FMI functions as Python built-ins.

Once the slave's own getter or setter has checked a request, the binary answers the same request from
the instance dict without calling Python (``direct_get``/``direct_set`` in
``fmus/c/python_host/fmi2_python_host.c``, ``SoftArmSlave._direct_names``). These tests drive the real
binary through fmpy and compare with the Python classes called in-process (an independent path through
the same variables): the values must be identical (same floats, so exact equality), and every check of
the FMI rules must still apply to a request the binary has learned (a setter's check depends on the
state).

The master calls our binary's hot FMI functions through its Python built-ins
(``softarm_fmu_python_api``) instead of ctypes; a co-simulation through either path gives the same
rows bit for bit.
"""

from __future__ import annotations

import ctypes
import sys
from pathlib import Path

import numpy as np
import pytest
import softarm.orchestrator.slaves as slaves
from fmpy.fmi1 import FMICallException
from pythonfmu import Real
from softarm.fmus.build import bundle_files, bundle_name
from softarm.fmus.controller_fmu import SoftArmController
from softarm.fmus.plant_fmu import SoftArmPlant
from softarm.fmus.slave_base import SoftArmSlave
from softarm.orchestrator.master import simulate
from softarm.orchestrator.study.runs import load_scenario
from softarm.orchestrator.system import apply_overrides

FMI2_ERROR = 3
MEASUREMENTS = ("q1", "q2", "q1dot", "q2dot", "S1", "S2")


def in_process(cls: type[SoftArmSlave]) -> SoftArmSlave:
    slave = cls(instance_name="reference", resources=".", visible=False)
    slave.setup_experiment(0.0, None, None)
    return slave


def real_outputs(driver) -> list[str]:
    return [v.name for v in driver.md.modelVariables if v.causality == "output" and v.type == "Real"]


def test_a_learned_set_of_a_fixed_parameter_is_refused_after_initialisation(open_fmu, controller_fmu) -> None:
    controller = open_fmu(controller_fmu)
    slave, vr = controller.slave, [controller.vr["Lambda1"]]
    slave.setupExperiment(startTime=0.0)
    slave.enterInitializationMode()
    slave.setReal(vr, [11.0])  # checked by the slave's setter, then learned
    slave.setReal(vr, [12.5])  # the same request in the same state: the binary's direct path
    assert slave.getReal(vr) == [12.5]
    slave.exitInitializationMode()
    with pytest.raises(FMICallException) as refused:
        slave.setReal(vr, [13.0])  # the same request in another state: checked again, and refused
    assert refused.value.status == FMI2_ERROR
    assert any("Lambda1" in m and "fixed parameter" in m for m in controller.messages(FMI2_ERROR))
    assert slave.getReal(vr) == [12.5]  # unchanged


def test_outputs_before_initialisation_follow_the_inputs_at_every_get(open_fmu, controller_fmu) -> None:
    """Before exitInitializationMode a get must recompute the outputs from the inputs (hosts read
    InitialUnknowns there), so a learned get request is not answered from the dict."""
    controller = open_fmu(controller_fmu)
    reference = in_process(SoftArmController)
    outputs = real_outputs(controller)
    out_vrs = [controller.vr[n] for n in outputs]
    controller.slave.setupExperiment(startTime=0.0)
    controller.slave.enterInitializationMode()
    reference.enter_initialization_mode()
    ref_vrs = [next(vr for vr, v in reference.vars.items() if v.name == n) for n in outputs]
    before = controller.slave.getReal(out_vrs)
    assert before == reference.get_real(ref_vrs)  # identity: the same code on the same inputs
    q1_start = controller.get("q1")[0]
    for q1 in (q1_start + 2e-3, q1_start - 2e-3):  # small moves: the pressures stay inside [0, P_max]
        controller.set(q1=q1)
        reference.set_real([next(vr for vr, v in reference.vars.items() if v.name == "q1")], [q1])
        after = controller.slave.getReal(out_vrs)
        assert after == reference.get_real(ref_vrs)
        assert after != before  # the pressures moved with q1: the check above can fail
        before = after


def test_direct_reads_and_writes_equal_the_slave_methods_over_a_loop(
    open_fmu, plant_fmu, controller_fmu
) -> None:
    """200 steps of the S13 loop through the binary (every get and set after the first on the direct
    path) against the same loop on the Python classes: every Real and Integer output identical."""
    plant, controller = open_fmu(plant_fmu, "plant"), open_fmu(controller_fmu, "controller")
    ref_plant, ref_controller = in_process(SoftArmPlant), in_process(SoftArmController)
    for driver, ref in ((plant, ref_plant), (controller, ref_controller)):
        driver.slave.setupExperiment(startTime=0.0)
        driver.slave.enterInitializationMode()
        driver.slave.exitInitializationMode()
        ref.enter_initialization_mode()
        ref.exit_initialization_mode()
    names = {d: real_outputs(d) for d in (plant, controller)}
    counters = [controller.vr[n] for n in ("n_nu_clamped", "n_saturated")]
    h = 1e-3
    for k in range(200):
        t = k * h
        measured = plant.get(*MEASUREMENTS)
        assert measured == list(ref_plant.values(MEASUREMENTS))
        controller.set(**dict(zip(MEASUREMENTS, measured, strict=True)))
        ref_controller.__dict__.update(zip(MEASUREMENTS, measured, strict=True))
        controller.slave.doStep(t, h)
        assert ref_controller.do_step(t, h)
        pressures = controller.get("P1a", "P1b", "P2a", "P2b")
        plant.set(**dict(zip(("P1a", "P1b", "P2a", "P2b"), pressures, strict=True)))
        ref_plant.__dict__.update(zip(("P1a", "P1b", "P2a", "P2b"), pressures, strict=True))
        plant.slave.doStep(t, h)
        assert ref_plant.do_step(t, h)
        for driver, ref in ((plant, ref_plant), (controller, ref_controller)):
            assert driver.get(*names[driver]) == list(ref.values(tuple(names[driver])))
        expected = [ref_controller.n_nu_clamped, ref_controller.n_saturated]
        assert controller.slave.getInteger(counters) == expected


def test_boolean_and_integer_parameters_round_trip_on_the_direct_path(open_fmu, controller_fmu) -> None:
    controller = open_fmu(controller_fmu)
    slave = controller.slave
    slave.setupExperiment(startTime=0.0)
    slave.enterInitializationMode()
    bools = [controller.vr["nu_clamp"], controller.vr["sd_feedforward"]]
    ints = [controller.vr["geom_predict"]]
    for values in ([True, False], [False, True], [True, True]):  # the second and third set: direct
        slave.setBoolean(bools, values)
        assert slave.getBoolean(bools) == values
    for value in (0, 1, 0):
        slave.setInteger(ints, [value])
        assert slave.getInteger(ints) == [value]


def test_reset_forgets_the_learned_requests(open_fmu, plant_fmu) -> None:
    plant = open_fmu(plant_fmu)
    slave, vr = plant.slave, [plant.vr["m1"]]
    slave.setupExperiment(startTime=0.0)
    slave.enterInitializationMode()  # values are readable from here on
    start = slave.getReal(vr)
    slave.setReal(vr, [start[0] * 1.5])
    slave.setReal(vr, [start[0] * 2.0])  # direct
    slave.exitInitializationMode()
    slave.reset()
    slave.setupExperiment(startTime=0.0)
    slave.enterInitializationMode()
    assert slave.getReal(vr) == start  # a new slave object: the start value, not the dict of the old one
    slave.setReal(vr, [start[0] * 3.0])
    slave.exitInitializationMode()
    assert slave.getReal(vr) == [start[0] * 3.0]


def test_a_subclass_that_overrides_a_getter_or_setter_is_always_called() -> None:
    class Overriding(SoftArmPlant):
        def get_real(self, vrs: list[int]) -> list[float]:
            return [0.0] * len(vrs)

    base, overriding = in_process(SoftArmPlant), in_process(Overriding)
    vrs = [vr for vr, v in base.vars.items() if isinstance(v, Real)][:3]
    for slave in (base, overriding):
        slave.enter_initialization_mode()  # values are readable from here on
        slave.get_real(vrs)  # checked and cached
    assert base._direct_names(0, False, vrs) == tuple(base.vars[vr].local_name for vr in vrs)
    assert overriding._direct_names(0, False, vrs) is None  # its get_real must see every request
    assert base._direct_names(0, True, vrs[:1]) == ()  # never set: not checked yet, asked again later


def test_the_python_built_ins_check_their_arguments(open_fmu, plant_fmu) -> None:
    plant = open_fmu(plant_fmu)
    bare = slaves.bare_functions(plant.slave)
    assert bare.addresses  # the softarm binary offers its built-ins
    get = bare.functions["fmi2GetReal"]
    with pytest.raises(TypeError, match="takes 4 arguments"):
        get(plant.slave.component, 0)
    with pytest.raises(TypeError):
        get(plant.slave.component, "not an address", 1, 0)
    vrs = (ctypes.c_uint * 1)(plant.vr["q1"])
    values = (ctypes.c_double * 1)()
    plant.slave.setupExperiment(startTime=0.0)
    plant.slave.enterInitializationMode()  # values are readable from here on
    assert get(*bare.values_args(plant.slave.component, vrs, 1, values)) == 0
    assert [values[0]] == plant.get("q1")


def test_the_built_ins_stay_alive_over_repeated_requests(open_fmu, plant_fmu) -> None:
    """Each request of ``softarm_fmu_python_api`` hands out a reference of its own (ctypes' py_object
    takes it over): the dict asked for again after the first one was dropped is the same, whole one (it
    was freed with the first answer before, and the second request read freed memory)."""
    import gc

    plant = open_fmu(plant_fmu)
    first = slaves.bare_functions(plant.slave)
    names = sorted(first.functions)
    del first
    gc.collect()
    for _ in range(3):
        again = slaves.bare_functions(plant.slave)
        assert again.addresses and sorted(again.functions) == names
        assert all(callable(f) for f in again.functions.values())


def test_ctypes_and_built_in_paths_give_the_same_rows(
    monkeypatch: pytest.MonkeyPatch, plant_fmu: Path, controller_fmu: Path
) -> None:
    """The default loop for 0.5 s through the binary's built-ins and, with them hidden, through ctypes:
    identical rows (the same FMI functions, only the calling mechanism differs)."""
    system, _ = load_scenario("default", plant_fmu.parent)
    system = apply_overrides(system, ["experiment.stop=0.5"])
    with_built_ins = simulate(system, validate=False).data
    monkeypatch.setattr(slaves, "_PYTHON_API_SYMBOL", "no_such_symbol")
    through_ctypes = simulate(system, validate=False).data
    assert with_built_ins.shape == (501, through_ctypes.shape[1])
    np.testing.assert_array_equal(with_built_ins, through_ctypes)


def test_a_checked_request_is_answered_without_the_slave_methods(
    monkeypatch: pytest.MonkeyPatch, open_fmu, plant_fmu
) -> None:
    """The direct path is really taken: after the first get (set) of a request, the slave's
    ``get_real`` (``set_real``) is not called again for it. The FMU runs its bundled copy of
    ``slave_base`` (loaded by a first instance, shared by name in the process), so counting wrappers put
    on that copy see the binary's calls."""
    open_fmu(plant_fmu)  # loads the FMU's bundle into this process
    bundled = sys.modules[f"{bundle_name(bundle_files())}.fmus.slave_base"].SoftArmSlave
    calls = {"get_real": 0, "set_real": 0}
    for name in calls:
        original = getattr(bundled, name)

        def counted(self, *args, _original=original, _name=name):
            calls[_name] += 1
            return _original(self, *args)

        monkeypatch.setattr(bundled, name, counted)
    plant = open_fmu(plant_fmu)  # instantiated after the wrappers are in place: it binds them
    plant.initialize()
    for _ in range(5):
        plant.get("q1", "q2")
        plant.slave.setReal([plant.vr["P1a"]], [1.0e5])
    assert calls == {"get_real": 1, "set_real": 1}
    plant.get("q2", "q1")  # another request: checked by the slave once
    assert calls["get_real"] == 2


def test_fmu_states_do_not_carry_a_learned_set_into_another_state(open_fmu, controller_fmu) -> None:
    controller = open_fmu(controller_fmu)
    slave, vr = controller.slave, [controller.vr["Lambda1"]]
    slave.setupExperiment(startTime=0.0)
    slave.enterInitializationMode()
    slave.setReal(vr, [11.0])
    slave.setReal(vr, [12.0])  # learned in initialisation mode
    in_initialisation = slave.getFMUstate()
    slave.exitInitializationMode()
    stepping = slave.getFMUstate()
    with pytest.raises(FMICallException):
        slave.setReal(vr, [13.0])
    slave.setFMUstate(in_initialisation)  # back in initialisation mode: a fixed parameter may be set
    slave.setReal(vr, [14.0])
    assert slave.getReal(vr) == [14.0]
    serialized = slave.serializeFMUstate(stepping)
    slave.setFMUstate(slave.deSerializeFMUstate(serialized))  # a step-complete state again
    with pytest.raises(FMICallException):
        slave.setReal(vr, [15.0])
    assert slave.getReal(vr) == [12.0]  # the value of that state
    for state in (in_initialisation, stepping):
        slave.freeFMUstate(state)


def test_more_requests_than_the_binary_keeps_are_still_answered_right(open_fmu, plant_fmu) -> None:
    """The binary keeps 16 requests (VR_CACHE); 40 distinct ones, then the first again (evicted,
    checked and learned anew): every answer equals the slave's own variables."""
    plant = open_fmu(plant_fmu)
    plant.initialize()
    reference = in_process(SoftArmPlant)
    reference.enter_initialization_mode()
    reference.exit_initialization_mode()
    names = [v.name for v in plant.md.modelVariables if v.type == "Real"]
    requests = [names[i : i + 2] for i in range(40)]
    for _ in range(2):
        for request in requests:
            assert plant.get(*request) == list(reference.values(tuple(request)))


def test_a_freed_instance_takes_its_resources_off_sys_path(open_fmu, plant_fmu) -> None:
    """Each instantiation puts the FMU's resources/ first on sys.path (its bundled packages import from
    there); fmi2FreeInstance takes that entry off again, so that a process that loads FMUs again and
    again (a sweep's worker) does not collect dead folders on sys.path."""
    import sys

    from softarm.orchestrator.slaves import free_instance

    before = list(sys.path)
    drivers = [open_fmu(plant_fmu, f"instance{k}") for k in range(3)]
    resources = [str(Path(d.unzipped) / "resources") for d in drivers]
    assert all(r in sys.path for r in resources)
    for driver in drivers:
        free_instance(driver.slave)
        driver.close = lambda: None  # freed here already
    assert sys.path == before

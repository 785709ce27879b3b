"""fmi2Get/SetReal and fmi2GetInteger of the softarm slaves, on the Python classes (no FMI build).

The FMU classes answer each distinct request from attribute names resolved once; these tests compare
them with pythonfmu's own per-variable getters (an independent path through the registered variables).
"""

from __future__ import annotations

import pytest
from pythonfmu import Integer, Real
from softarm.fmus.controller_fmu import SoftArmController
from softarm.fmus.plant_fmu import SoftArmPlant
from softarm.fmus.slave_base import FmiCallError


def started(cls, **kwargs):
    slave = cls(instance_name="test", resources=".", visible=False, **kwargs)
    slave.setup_experiment(0.0, None, None)
    slave.enter_initialization_mode()
    slave.exit_initialization_mode()
    return slave


def vrs_of(slave, kind) -> list[int]:
    return [vr for vr, v in slave.vars.items() if isinstance(v, kind)]


@pytest.mark.parametrize("cls", [SoftArmPlant, SoftArmController])
def test_get_real_and_get_integer_equal_pythonfmus_getters(cls) -> None:
    slave = started(cls)
    slave.do_step(0.0, 1e-3)
    for kind, get in ((Real, slave.get_real), (Integer, slave.get_integer)):
        vrs = vrs_of(slave, kind)
        if not vrs:  # the plant has no Integer variable
            continue
        # distinct values in every variable, so that a swapped value reference cannot pass unseen
        for n, vr in enumerate(vrs):
            setattr(slave, slave.vars[vr].local_name, 0.5 + n if kind is Real else n + 1)
        expected = [slave.vars[vr].getter() for vr in vrs]
        assert len(set(expected)) == len(vrs)
        assert get(vrs) == expected  # identity: the same attributes, read two ways
        assert get(vrs[::-1]) == expected[::-1]  # a second, differently ordered request
        assert get(vrs) == expected  # served from the cache
        setattr(slave, slave.vars[vrs[0]].local_name, -7.25 if kind is Real else -7)
        assert get(vrs)[0] == slave.vars[vrs[0]].getter()  # the cache holds names, never values


def test_set_real_writes_the_named_inputs_and_a_later_request_sees_them() -> None:
    plant = started(SoftArmPlant)
    by_name = {v.name: vr for vr, v in plant.vars.items()}
    vrs = [by_name["P1a"], by_name["tau_ext2"]]
    plant.set_real(vrs, [1.5e5, -0.25])
    assert (plant.P1a, plant.tau_ext2) == (1.5e5, -0.25)
    assert plant.get_real(vrs) == [1.5e5, -0.25]


def test_a_value_reference_of_another_type_or_none_is_refused() -> None:
    controller = started(SoftArmController, exceptions_caught=True)
    integer_vr = vrs_of(controller, Integer)[0]
    real_vr = vrs_of(controller, Real)[0]
    with pytest.raises(FmiCallError, match=f"fmi2GetReal: value reference {integer_vr} is .*, a Integer"):
        controller.get_real([real_vr, integer_vr])
    with pytest.raises(FmiCallError, match=f"fmi2GetInteger: value reference {real_vr} is .* not Integer"):
        controller.get_integer([real_vr])
    with pytest.raises(FmiCallError, match=r"fmi2SetReal: value reference 99999 does not exist \(this FMU"):
        controller.set_real([99999], [1.0])

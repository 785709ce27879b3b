"""How the master calls a binary that is not softarm's: through ctypes, with the GIL released."""

from __future__ import annotations

import ctypes
from pathlib import Path

import softarm.orchestrator.slaves as slaves


def test_a_foreign_binary_is_called_through_ctypes_with_the_gil_released(armsim_fmu: Path, open_fmu) -> None:
    driver = open_fmu(armsim_fmu)
    foreign = driver.slave
    bare = slaves.bare_functions(foreign)
    assert not bare.addresses  # ArmSim has no softarm built-ins: its FMI functions through ctypes
    assert not slaves.keeps_gil(foreign)
    for name, function in bare.functions.items():
        # a CFUNCTYPE function (not PYFUNCTYPE): ctypes releases the GIL for the call
        assert type(function)._flags_ & ctypes._FUNCFLAG_PYTHONAPI == 0, name
    driver.initialize()
    name = next(v.name for v in driver.md.modelVariables if v.causality == "output" and v.type == "Real")
    vrs = (ctypes.c_uint * 1)(driver.vr[name])
    values = (ctypes.c_double * 1)()
    assert bare.functions["fmi2GetReal"](*bare.values_args(foreign.component, vrs, 1, values)) == 0
    assert [values[0]] == driver.get(name)  # the same value through fmpy's own call

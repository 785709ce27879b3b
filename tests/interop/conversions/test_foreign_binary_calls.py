"""How the master calls a binary that is not softarm's: through ctypes, with the GIL released."""

from __future__ import annotations

from pathlib import Path

import orchestrator.slaves as slaves


def test_a_foreign_binary_is_called_through_ctypes_with_the_gil_released(armsim_fmu: Path, open_fmu) -> None:
    foreign = open_fmu(armsim_fmu).slave
    bare = slaves.bare_functions(foreign)
    assert not bare.addresses  # ArmSim has no softarm built-ins: its FMI functions through ctypes
    assert not slaves.keeps_gil(foreign)  # and other Python threads run during its calls

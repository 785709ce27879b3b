"""Unit checks of connections: one unit spelled two ways is accepted by base units, a scaled unit converts.

The conversions themselves are tested in ``test_conversions.py``.
"""

from __future__ import annotations

from dataclasses import replace

import pytest
from softarm.orchestrator.errors import WiringError
from softarm.orchestrator.slaves import FunctionSlave
from softarm.orchestrator.system import system_from_dict
from softarm.orchestrator.wiring import resolve

NM = (1.0, 2.0, -2.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0)  # N.m: kg m2 s-2, factor 1, offset 0
RAD = (0.0,) * 7 + (1.0, 1.0, 0.0)
DEG = (0.0,) * 7 + (1.0, 0.017453292519943295, 0.0)


def _slaves(src_unit: str, src_base, dst_unit: str, dst_base) -> dict[str, FunctionSlave]:
    src = FunctionSlave("a", {"y": 0.0}, lambda t, h, u: {}, units={"y": src_unit})
    dst = FunctionSlave("b", {"z": 0.0}, lambda t, h, u: {}, inputs={"u": 0.0}, units={"u": dst_unit})
    src.variables["y"] = replace(src.variables["y"], base_unit=src_base)
    dst.variables["u"] = replace(dst.variables["u"], base_unit=dst_base)
    return {"a": src, "b": dst}


SYSTEM = system_from_dict(
    {
        "experiment": {"stop": 1.0, "step": 0.1},
        "components": {"a": {}, "b": {}},
        "connections": ["a.y -> b.u"],
    }
)


def test_same_unit_spelled_differently_is_accepted_by_base_units() -> None:
    resolve(SYSTEM, _slaves("N.m", NM, "N*m", NM))  # no WiringError


def test_different_spelling_without_unit_definitions_is_refused() -> None:
    with pytest.raises(WiringError, match=r"unit mismatch \('N.m' -> 'N\*m'\)"):
        resolve(SYSTEM, _slaves("N.m", None, "N*m", NM))


def test_scaled_unit_of_the_same_dimension_is_converted_with_a_note() -> None:
    wiring = resolve(SYSTEM, _slaves("deg", DEG, "rad", RAD))
    assert wiring.transforms[0].factor == DEG[8]  # deg -> rad: exactly the BaseUnit factor (f / 1)
    assert wiring.notes == ("connection a.y -> b.u: converts 'deg' -> 'rad': y = 0.0174532925199 * x",)

"""The wiring check: every problem has its message, and all problems are reported together."""

from __future__ import annotations

from typing import Any

import pytest
from softarm.orchestrator.errors import WiringError
from softarm.orchestrator.slaves import FunctionSlave
from softarm.orchestrator.system import system_from_dict
from softarm.orchestrator.wiring import derive_order, resolve


def _slaves() -> dict[str, FunctionSlave]:
    plant = FunctionSlave(
        "plant",
        outputs={"q1": 0.0, "mode": 0},
        inputs={"P1a": 0.0, "tau_ext1": 0.0, "brake": None},
        parameters={"m1": 1.0, "n_sub": 1},
        step=lambda t, h, i: {},
        units={"q1": "rad", "P1a": "Pa"},
        types={"mode": "Integer", "n_sub": "Integer"},
        feedthrough=False,
    )
    controller = FunctionSlave(
        "controller",
        outputs={"P1a": 0.0, "q1d": 0.0},
        inputs={"q1": 0.0, "imode": 0.0},
        step=lambda t, h, i: {},
        units={"q1": "deg", "P1a": "Pa"},
    )
    return {"plant": plant, "controller": controller}


def _problems(connections: list[str], **extra: Any) -> tuple[str, ...]:
    data: dict[str, Any] = {
        "experiment": {"stop": 1.0, "step": 0.5},
        "components": {
            "plant": {"parameters": extra.pop("parameters", {}), "rename": extra.pop("rename", {})},
            "controller": {},
        },
        "connections": connections,
        **extra,
    }
    with pytest.raises(WiringError) as info:
        resolve(system_from_dict(data), _slaves())
    return info.value.problems


OK = ["controller.P1a -> plant.P1a"]  # plant.brake (no start value) is left unconnected in every case


@pytest.mark.parametrize(
    ("connection", "expected"),
    [
        ("plnt.q1 -> controller.q1", "unknown instance 'plnt' (did you mean 'plant'?)"),
        ("plant.qq1 -> controller.q1", "instance 'plant' has no variable 'qq1' (did you mean 'q1'?)"),
        ("controller.q1 -> plant.tau_ext1", "'controller.q1' is not an output (causality input)"),
        ("plant.q1 -> controller.q1d", "'controller.q1d' is not an input (causality output)"),
        ("plant.mode -> controller.imode", "type mismatch (Integer -> Real)"),
        ("plant.q1 -> controller.q1", "unit mismatch ('rad' -> 'deg')"),
    ],
)
def test_each_connection_problem_has_its_message(connection, expected):
    problems = _problems([*OK, connection])
    assert any(expected in p for p in problems), problems


def test_unconnected_input_without_start_value():
    assert _problems(OK) == ("input 'plant.brake' is not connected and has no start value",)


def test_input_driven_twice():
    problems = _problems([*OK, "controller.q1d -> plant.P1a"])
    assert any("input 'plant.P1a' is driven 2 times" in p for p in problems)


@pytest.mark.parametrize(
    ("parameters", "expected"),
    [
        ({"m11": 1.0}, "plant.m11: instance 'plant' has no variable 'm11' (did you mean 'm1'?)"),
        ({"tau_ext1": 1.0}, "'tau_ext1' is not a parameter (causality input)"),
        ({"n_sub": 1.5}, "plant.n_sub = 1.5: an Integer parameter takes a whole number"),
        ({"m1": True}, "plant.m1 = True: a Real parameter takes a number"),
    ],
)
def test_parameter_override_problems(parameters, expected):
    problems = _problems(OK, parameters=parameters)
    assert any(expected in p for p in problems), problems


def test_unknown_recorded_variable_and_bad_rename():
    problems = _problems(OK, record={"variables": ["plant.q2", "ctrl.*"]}, rename={"q9": "joint.q9"})
    assert any("record 'plant.q2': instance 'plant' has no variable 'q2'" in p for p in problems)
    assert any("record 'ctrl.*': unknown instance 'ctrl'" in p for p in problems)
    assert any("rename.q9: the FMU has no variable 'joint.q9'" in p for p in problems)


def test_all_problems_are_reported_together():
    problems = _problems(
        [*OK, "plnt.q1 -> controller.q1", "plant.q1 -> controller.q1", "plant.mode -> controller.imode"],
        parameters={"m11": 1.0},
        record={"variables": ["plant.q2"]},
    )
    assert len(problems) == 6  # instance, unit, type, brake, parameter, record
    with pytest.raises(WiringError, match=r"6 wiring problem\(s\)"):
        raise WiringError(problems)


def test_valid_system_resolves_with_rename_and_derived_order():
    slaves = _slaves()
    system = system_from_dict(
        {
            "experiment": {"stop": 1.0, "step": 0.5},
            "components": {"plant": {"rename": {"angle": "q1"}, "parameters": {"m1": 2}}, "controller": {}},
            "connections": ["controller.P1a -> plant.P1a", "controller.q1d -> plant.brake"],
            "record": {"variables": ["plant.angle", "plant.*"]},
        }
    )
    wiring = resolve(system, slaves)
    assert wiring.order == ("controller", "plant")  # plant has no feedthrough: last
    assert wiring.parameters["plant"] == {"m1": 2.0}
    assert wiring.record[0].ref == "plant.angle" and wiring.record[0].fmu_name == "q1"
    assert [p.ref for p in wiring.record].count(
        "plant.angle"
    ) == 1  # wildcard maps q1 back to its contract name
    assert derive_order(("plant", "controller"), wiring.connections, slaves) == ("controller", "plant")

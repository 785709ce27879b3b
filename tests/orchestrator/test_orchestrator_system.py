"""Reading, checking and changing system descriptions."""

from __future__ import annotations

from pathlib import Path

import pytest
from softarm.orchestrator.errors import SystemDescriptionError
from softarm.orchestrator.system import (
    Connection,
    apply_overrides,
    load_system,
    loads_system,
    parse_value,
    replace_fmu,
    system_from_dict,
    system_to_dict,
)

TOML = """
[experiment]
start = 0.0
stop = 40.0
step = 1e-3
algorithm = "gauss-seidel"
order = ["controller", "plant"]
record_every = 10

[components.plant]
fmu = "{fmus}/SoftArmPlant.fmu"
[components.plant.parameters]
m1 = 1.2
stiffness_source = "estimate"
[components.plant.rename]
q1 = "joint1.angle"

[components.controller]
fmu = "fmus/SoftArmController.fmu"

[[connections]]
from = "plant.q1"
to = "controller.q1"

[[connections]]
from = "controller.P1a"
to = "plant.P1a"

[record]
variables = ["plant.q1", "controller.*"]
"""


def test_toml_is_read_with_placeholders_and_relative_paths(tmp_path):
    path = tmp_path / "system.toml"
    path.write_text(TOML)
    system = load_system(path, placeholders={"fmus": "/opt/fmus"})
    exp = system.experiment
    assert (exp.start, exp.stop, exp.step, exp.n_steps) == (0.0, 40.0, 1e-3, 40000)
    assert exp.order == ("controller", "plant") and exp.record_every == 10
    assert system.component("plant").fmu == Path("/opt/fmus/SoftArmPlant.fmu")
    assert system.component("controller").fmu == tmp_path / "fmus/SoftArmController.fmu"
    assert system.component("plant").parameters == {"m1": 1.2, "stiffness_source": "estimate"}
    assert system.component("plant").fmu_name("q1") == "joint1.angle"
    assert system.connections == (
        Connection("plant", "q1", "controller", "q1"),
        Connection("controller", "P1a", "plant", "P1a"),
    )
    assert system.record == ("plant.q1", "controller.*")


def test_compact_connection_list_and_defaults():
    system = loads_system("""
        connections = ["a.y -> b.u", "b.v->a.w"]
        [experiment]
        stop = 1
        step = 0.25
        [components.a]
        [components.b]
    """)
    assert [str(c) for c in system.connections] == ["a.y -> b.u", "b.v -> a.w"]
    exp = system.experiment
    assert (exp.algorithm, exp.order, exp.record_every, exp.final_row) == ("gauss-seidel", None, 1, "step")
    assert system.record == ("*",) and system.component("a").fmu is None


@pytest.mark.parametrize(
    ("experiment", "message"),
    [
        ({"stop": 1.0, "step": -1}, "experiment.step must be > 0, got -1"),
        ({"stop": 1.0, "step": "1ms"}, "experiment.step must be a number, got '1ms'"),
        ({"stop": 0.0, "step": 0.1}, "experiment.stop must be > experiment.start (0), got 0"),
        ({"stop": 1.0}, "experiment.step is required"),
        ({"stop": 1.0, "step": 0.3}, "experiment.step = 0.3 does not divide stop - start = 1"),
        ({"stop": 1.0, "step": 0.1, "algorithm": "newton"}, "experiment.algorithm must be one of"),
        ({"stop": 1.0, "step": 0.1, "record_every": 0}, "experiment.record_every must be an integer >= 1"),
        ({"stop": 1.0, "step": 0.1, "stpo": 1}, "unknown key experiment.stpo (did you mean 'stop'"),
        ({"stop": 1.0, "step": 0.1, "order": ["a", "x"]}, "unknown instance 'x'"),
    ],
)
def test_experiment_errors_name_the_key(experiment, message):
    with pytest.raises(SystemDescriptionError) as info:
        system_from_dict({"experiment": experiment, "components": {"a": {}}})
    assert message in str(info.value)


def test_divisibility_tolerance_accepts_rounding_of_decimal_steps():
    # (40 - 0) / 1e-3 is 40000 up to rounding (relative error ~1e-16, well inside 1e-9)
    assert (
        system_from_dict(
            {"experiment": {"stop": 40.0, "step": 1e-3}, "components": {"a": {}}}
        ).experiment.n_steps
        == 40000
    )


@pytest.mark.parametrize(
    ("data", "message"),
    [
        ({"components": {"a": {"fmu": 3}}}, "components.a.fmu must be a path string, got int"),
        ({"components": {"a": {"fmu": "{x}/a.fmu"}}}, "components.a.fmu: unknown placeholder {x}"),
        ({"components": {"a": {"parameters": {"k": [1]}}}}, "components.a.parameters.k must be a number"),
        ({"components": {"a": {"fmux": "a.fmu"}}}, "unknown key components.a.fmux (did you mean 'fmu'?)"),
        ({"components": {}}, "components must define at least one component"),
        ({"components": {"a": {}}, "connections": ["a.y => b.u"]}, "connections[0] must look like"),
        (
            {"components": {"a": {}}, "connections": [{"from": "a", "to": "b.u"}]},
            "connections[0].from must be 'instance.variable', got 'a'",
        ),
        (
            {"components": {"a": {}}, "record": {"variables": 3}},
            "record.variables must be a string or a list",
        ),
    ],
)
def test_component_and_connection_errors_name_the_key(data, message):
    with pytest.raises(SystemDescriptionError) as info:
        system_from_dict({"experiment": {"stop": 1.0, "step": 0.5}, **data})
    assert message in str(info.value)


def test_invalid_toml_is_reported():
    with pytest.raises(SystemDescriptionError, match="invalid TOML"):
        loads_system("[experiment\nstop = 1")


@pytest.mark.parametrize(
    ("text", "value"),
    [
        ("1.5", 1.5),
        ("3", 3),
        ("-2", -2),
        ("1e-3", 1e-3),
        ("true", True),
        ("False", False),
        ("model", "model"),
        ('"3"', "3"),
        ("'true'", "true"),
    ],
)
def test_parse_value(text, value):
    parsed = parse_value(text)
    assert parsed == value and type(parsed) is type(value)


def test_overrides_and_fmu_replacement():
    base = system_from_dict(
        {
            "experiment": {"stop": 1.0, "step": 0.5},
            "components": {"plant": {"fmu": "/a/p.fmu", "parameters": {"m1": 1.0}}},
        }
    )
    changed = apply_overrides(
        base, ["plant.m1=1.3", "plant.model= estimate", "experiment.stop=2", "experiment.algorithm=jacobi"]
    )
    assert changed.component("plant").parameters == {"m1": 1.3, "model": "estimate"}
    assert changed.experiment.stop == 2.0 and changed.experiment.algorithm == "jacobi"
    assert base.component("plant").parameters == {"m1": 1.0}  # the original is untouched
    swapped = replace_fmu(changed, "plant", "/b/other.fmu")
    assert swapped.component("plant").fmu == Path("/b/other.fmu")
    assert system_from_dict(system_to_dict(swapped)) == swapped


@pytest.mark.parametrize(
    ("override", "message"),
    [
        ("plnt.m1=1", "unknown instance 'plnt' (did you mean 'plant'?)"),
        ("plant.m1", "must look like 'instance.name=value'"),
        ("m1=1", "must look like 'instance.name=value'"),
        ("experiment.step=0", "experiment.step must be > 0, got 0"),
        ("experiment.stepsize=1", "unknown key experiment.stepsize"),
    ],
)
def test_override_errors(override, message):
    base = system_from_dict({"experiment": {"stop": 1.0, "step": 0.5}, "components": {"plant": {}}})
    with pytest.raises(SystemDescriptionError) as info:
        apply_overrides(base, [override])
    assert message in str(info.value)

"""One reader of an FMU's declared interface: ``fmu_interface`` equals fmpy's reading, cached per file."""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import pytest
from softarm.orchestrator.errors import FMULoadError
from softarm.orchestrator.slaves import fmu_interface, inspect_fmu, typed_start


@pytest.mark.parametrize("which", ["plant", "controller"])
def test_the_interface_equals_fmpys_reading(which: str, plant_fmu: Path, controller_fmu: Path) -> None:
    from fmpy import read_model_description

    path = plant_fmu if which == "plant" else controller_fmu
    mine, theirs = fmu_interface(path), read_model_description(str(path))
    assert (mine.fmi_version, mine.guid, mine.model_name, mine.generation_tool) == (
        theirs.fmiVersion,
        theirs.guid,
        theirs.modelName,
        theirs.generationTool,
    )
    assert list(mine.variables) == [v.name for v in theirs.modelVariables]  # same order
    for v in theirs.modelVariables:
        got = mine.variables[v.name]
        assert (got.value_reference, got.causality, got.variability, got.type) == (
            v.valueReference,
            v.causality,
            v.variability,
            v.type,
        ), v.name
        assert got.unit == v.unit and got.start == v.start, v.name
    assert inspect_fmu(path) == ("2.0", ("co-simulation",))


def test_it_is_read_once_per_file_version(tmp_path: Path, plant_fmu: Path, controller_fmu: Path) -> None:
    path = tmp_path / "x.fmu"
    shutil.copy(plant_fmu, path)
    first = fmu_interface(path)
    assert fmu_interface(path) is first  # cached
    shutil.copy(controller_fmu, path)  # a rebuilt FMU at the same path
    os.utime(path, ns=(1, 1))  # a different modification time, whatever the clock's resolution
    assert fmu_interface(path).model_name != first.model_name
    path.write_bytes(b"not a zip")
    with pytest.raises(FMULoadError, match="not a readable FMU"):
        fmu_interface(path)
    with pytest.raises(FMULoadError, match="no such file"):
        fmu_interface(tmp_path / "missing.fmu")


@pytest.mark.parametrize(
    ("text", "vtype", "value"),
    [
        ("0.25", "Real", 0.25),
        ("-3", "Integer", -3),
        ("2", "Enumeration", 2),
        ("true", "Boolean", True),
        (" 1 ", "Boolean", True),
        ("false", "Boolean", False),
        ("0", "Boolean", False),
        ("a b", "String", "a b"),
        (None, "Real", None),
    ],
)
def test_a_start_string_has_one_typed_value(text: str | None, vtype: str, value: object) -> None:
    got = typed_start(text, vtype)
    assert got == value and type(got) is type(value)  # exact: a parse, no arithmetic

"""One reader of an FMU's declared interface: ``fmu_interface`` equals fmpy's reading, cached per file,
and it is the package's only reader (fmpy's reading is asked for in one place, to validate)."""

from __future__ import annotations

import ast
import os
import re
import shutil
import zipfile
from pathlib import Path

import pytest
from softarm.orchestrator.errors import FMULoadError
from softarm.orchestrator.interface import fmu_interface, inspect_fmu, typed_start

ROOT = Path(__file__).resolve().parents[2]
#: the package's folders (installed as softarm.<name>), and the docs generator
PACKAGE_DIRS = ("plant", "controller", "stimuli", "fmus", "orchestrator", "softarm", "docs")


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


def _calls_of(name: str) -> list[str]:
    """``file:line`` of every use of ``name`` in the package's code (a call, an attribute, an import)."""
    found = []
    for folder in PACKAGE_DIRS:
        for path in sorted((ROOT / folder).rglob("*.py")):
            tree = ast.parse(path.read_text(encoding="utf-8"), str(path))
            for node in ast.walk(tree):
                used = (
                    (isinstance(node, ast.Name) and node.id == name)
                    or (isinstance(node, ast.Attribute) and node.attr == name)
                    or (isinstance(node, ast.alias) and name in (node.name, node.name.rpartition(".")[2]))
                )
                if used:
                    found.append(f"{path.relative_to(ROOT)}:{getattr(node, 'lineno', '?')}")
    return found


def test_fmpy_reads_a_model_description_in_one_place_only() -> None:
    """``fmpy.read_model_description`` appears once: in ``interface.fmpy_description`` (import and call)."""
    uses = _calls_of("read_model_description")
    assert {u.partition(":")[0] for u in uses} == {"orchestrator/interface.py"}, uses
    assert len(uses) == 2, uses  # `from fmpy import read_model_description` and its one call
    # and nothing parses modelDescription.xml by hand outside the reader
    for folder in PACKAGE_DIRS:
        for path in sorted((ROOT / folder).rglob("*.py")):
            if path.name == "interface.py" and path.parent.name == "orchestrator":
                continue
            text = path.read_text(encoding="utf-8")
            parsed = re.search(r"ET\.(parse|fromstring)\([^)]*modelDescription", text)
            assert parsed is None, f"{path.relative_to(ROOT)} parses modelDescription.xml itself"


#: additions to the plant's description that our FMUs do not declare: a declared type with a range, own
#: min/max/nominal, a model-exchange interface, Derivatives with dependenciesKind
_TYPES = (
    '<TypeDefinitions><SimpleType name="Angle" description="a joint angle">'
    '<Real quantity="Angle" unit="rad" displayUnit="deg" min="-3.5" max="3.5" nominal="1.5"/>'
    "</SimpleType></TypeDefinitions>"
)


def _enriched(xml: str) -> str:
    xml = xml.replace("</UnitDefinitions>", "</UnitDefinitions>" + _TYPES, 1)
    xml, n = re.subn(r'(<ScalarVariable name="q1"[^>]*>\s*<Real)', r'\1 declaredType="Angle"', xml, count=1)
    assert n == 1, "the plant's modelDescription changed: adapt this test"
    # m1's own declared range (> 0) replaced by another
    xml = re.sub(r'(<ScalarVariable name="m1"[^>]*>\s*<Real[^>]*?) min="[^"]*"', r"\1", xml, count=1)
    xml, n = re.subn(
        r'(<ScalarVariable name="m1"[^>]*>\s*<Real)', r'\1 min="0.5" max="20" nominal="2"', xml, count=1
    )
    assert n == 1, "the plant's modelDescription changed: adapt this test"
    xml = xml.replace(
        "<UnitDefinitions>",
        '<ModelExchange modelIdentifier="SoftArmPlantME" providesDirectionalDerivative="true" />'
        "<UnitDefinitions>",
        1,
    )
    names = re.findall(r'<ScalarVariable name="([^"]+)"', xml)
    q1, q2 = names.index("q1") + 1, names.index("q2") + 1
    derivatives = (
        f'<Derivatives><Unknown index="{q2}" dependencies="{q1} {q2}" dependenciesKind="fixed dependent"/>'
    )
    return xml.replace("<InitialUnknowns>", derivatives + "</Derivatives><InitialUnknowns>", 1)


@pytest.fixture(scope="module")
def enriched_fmu(tmp_path_factory: pytest.TempPathFactory, plant_fmu: Path) -> Path:
    path = tmp_path_factory.mktemp("enriched") / "enriched.fmu"
    with zipfile.ZipFile(plant_fmu) as zin, zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as zout:
        for info in zin.infolist():
            data = zin.read(info)
            if info.filename == "modelDescription.xml":
                data = _enriched(data.decode("utf-8")).encode("utf-8")
            zout.writestr(info, data)
    return path


def _unknowns(fmpy_unknowns) -> list[tuple]:
    def names(variables):
        return None if variables is None else tuple(v.name for v in variables)

    return [
        (
            u.variable.name,
            names(u.dependencies),
            None if u.dependenciesKind is None else tuple(u.dependenciesKind),
        )
        for u in fmpy_unknowns
    ]


@pytest.mark.parametrize("which", ["plant", "controller", "enriched"])
def test_the_new_fields_equal_fmpys_reading(
    which: str, plant_fmu: Path, controller_fmu: Path, enriched_fmu: Path
) -> None:
    from fmpy import read_model_description

    path = {"plant": plant_fmu, "controller": controller_fmu, "enriched": enriched_fmu}[which]
    mine, theirs = fmu_interface(path), read_model_description(str(path), validate=False)
    for v in theirs.modelVariables:
        got = mine.variables[v.name]
        declared = v.declaredType.name if v.declaredType is not None else None
        assert (got.min, got.max, got.nominal, got.declared_type, got.initial) == (
            v.min,
            v.max,
            v.nominal,
            declared,
            v.initial if re.search(r'\sinitial="', _attributes(path, v.name)) else None,
        ), v.name
        assert (got.description, got.quantity, got.display_unit) == (
            v.description or "",
            v.quantity,
            v.displayUnit,
        ), v.name
    assert {
        t.name: (t.type, t.quantity, t.unit, t.displayUnit, t.min, t.max, t.nominal)
        for t in theirs.typeDefinitions
    } == {
        t.name: (t.type, t.quantity, t.unit, t.display_unit, t.min, t.max, t.nominal)
        for t in mine.types.values()
    }
    for section, ours in (
        (theirs.outputs, mine.outputs),
        (theirs.derivatives, mine.derivatives),
        (theirs.initialUnknowns, mine.initial_unknowns),
    ):
        assert [(u.name, u.dependencies, u.dependencies_kind) for u in ours] == _unknowns(section)
    fields = ("kg", "m", "s", "A", "K", "mol", "cd", "rad", "factor", "offset")
    assert {u.name: tuple(getattr(u.baseUnit, f) for f in fields) for u in theirs.unitDefinitions} == {
        name: tuple(getattr(b, f) for f in fields) for name, b in mine.base_units.items()
    }
    for ours, fmpys in (
        (mine.co_simulation, theirs.coSimulation),
        (mine.model_exchange, theirs.modelExchange),
    ):
        assert (ours is None) == (fmpys is None)
        if ours is None:
            continue
        assert ours.model_identifier == fmpys.modelIdentifier
        assert (
            ours.can_get_and_set_fmu_state,
            ours.can_serialize_fmu_state,
            ours.provides_directional_derivative,
            ours.needs_execution_tool,
            ours.can_be_instantiated_only_once_per_process,
            ours.can_not_use_memory_management_functions,
        ) == (
            fmpys.canGetAndSetFMUstate,
            fmpys.canSerializeFMUstate,
            fmpys.providesDirectionalDerivative,
            fmpys.needsExecutionTool,
            fmpys.canBeInstantiatedOnlyOncePerProcess,
            fmpys.canNotUseMemoryManagementFunctions,
        )
    if theirs.coSimulation is not None:
        assert mine.co_simulation.can_handle_variable_communication_step_size == (
            theirs.coSimulation.canHandleVariableCommunicationStepSize
        )
        assert mine.co_simulation.can_interpolate_inputs == theirs.coSimulation.canInterpolateInputs
        assert mine.co_simulation.max_output_derivative_order == theirs.coSimulation.maxOutputDerivativeOrder
    assert (mine.guid, mine.fmi_version, mine.description) == (
        theirs.guid,
        theirs.fmiVersion,
        theirs.description,
    )
    experiment = theirs.defaultExperiment
    assert (mine.default_experiment is None) == (experiment is None)
    if experiment is not None:
        got = mine.default_experiment
        assert (got.start_time, got.stop_time, got.tolerance, got.step_size) == (
            experiment.startTime,
            experiment.stopTime,
            experiment.tolerance,
            experiment.stepSize,
        )


def _attributes(path: Path, name: str) -> str:
    """The ScalarVariable element of ``name`` as text (fmpy fills in ``initial``; the reader keeps what
    is declared)."""
    with zipfile.ZipFile(path) as archive:
        xml = archive.read("modelDescription.xml").decode("utf-8")
    return re.search(rf'<ScalarVariable name="{re.escape(name)}"[^>]*>', xml).group(0)


def test_the_enriched_description_reads_as_written(enriched_fmu: Path) -> None:
    """The values the additions declare, spelled out (not only equal to fmpy's reading)."""
    mine = fmu_interface(enriched_fmu)
    q1, m1 = mine.variables["q1"], mine.variables["m1"]
    assert q1.declared_type == "Angle" and q1.min is None
    assert (mine.declared(q1, "min"), mine.declared(q1, "max"), mine.declared(q1, "nominal")) == (
        "-3.5",
        "3.5",
        "1.5",
    )
    assert mine.declared(q1, "unit") == "rad" and mine.declared(q1, "display_unit") == "deg"
    assert (m1.min, m1.max, m1.nominal) == ("0.5", "20", "2") and mine.declared(m1, "min") == "0.5"
    assert mine.kinds == ("co-simulation", "model exchange")
    assert mine.model_identifiers == ("SoftArmPlant", "SoftArmPlantME")
    assert mine.model_exchange.provides_directional_derivative
    assert not mine.co_simulation.provides_directional_derivative
    assert mine.co_simulation.can_get_and_set_fmu_state and mine.co_simulation.can_serialize_fmu_state
    assert mine.derivatives[0].name == "q2" and mine.derivatives[0].dependencies == ("q1", "q2")
    assert mine.derivatives[0].dependencies_kind == ("fixed", "dependent")
    assert mine.base_units["N.m"].as_tuple() == (1.0, 2.0, -2.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0)
    assert (
        mine.variables["q1"].index == list(mine.variables).index("q1") + 1
    )  # every ScalarVariable has a type


def test_the_slave_reads_its_variables_through_the_reader(plant_fmu: Path) -> None:
    """``FMUSlave`` builds its variables from :func:`fmu_interface` (dependencies and base units too)."""
    from softarm.orchestrator.slaves import FMUSlave

    slave, declared = FMUSlave(plant_fmu, "p", validate=False), fmu_interface(plant_fmu)
    assert list(slave.variables) == list(declared.variables)
    q1 = slave.variables["q1"]
    assert q1.depends_on == () and q1.base_unit == (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0, 1.0, 0.0)
    assert q1.value_reference == declared.variables["q1"].value_reference

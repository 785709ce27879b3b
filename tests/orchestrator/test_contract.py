"""``check_fmu``: the built FMUs against the S12 contract, and broken copies of them."""

from __future__ import annotations

import zipfile
from collections.abc import Callable
from pathlib import Path
from xml.etree import ElementTree as ET

import pytest
from softarm.orchestrator.errors import FMULoadError
from softarm.orchestrator.study.contract import CONTRACTS, ContractError, check_fmu


def _broken(src: Path, dest: Path, edit: Callable[[ET.Element], None]) -> Path:
    """A copy of ``src`` at ``dest`` whose modelDescription.xml has been passed through ``edit``."""
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dest, "w", zipfile.ZIP_DEFLATED) as zout:
        for info in zin.infolist():
            data = zin.read(info)
            if info.filename == "modelDescription.xml":
                root = ET.fromstring(data)
                edit(root)
                data = ET.tostring(root, encoding="UTF-8", xml_declaration=True)
            zout.writestr(info, data)
    return dest


def _var(root: ET.Element, name: str) -> ET.Element:
    return next(v for v in root.iter("ScalarVariable") if v.get("name") == name)


def _index(root: ET.Element, name: str) -> int:
    return [v.get("name") for v in root.iter("ScalarVariable")].index(name) + 1


def _set_unit(root: ET.Element, var: str, unit: str, factor: float | None = None, **base: int) -> None:
    """Give ``var`` the unit ``unit``; with base exponents, also define it in UnitDefinitions."""
    _var(root, var)[0].set("unit", unit)
    if base:
        attrib = {k: str(e) for k, e in base.items()} | ({} if factor is None else {"factor": str(factor)})
        ET.SubElement(ET.SubElement(root.find("UnitDefinitions"), "Unit", name=unit), "BaseUnit", attrib)


def _depend(root: ET.Element, output: str, on: str) -> None:
    unknown = next(
        u for u in root.find("ModelStructure/Outputs") if u.get("index") == str(_index(root, output))
    )
    unknown.set("dependencies", str(_index(root, on)))
    unknown.set("dependenciesKind", "dependent")


def _rename(root: ET.Element, old: str, new: str) -> None:
    _var(root, old).set("name", new)


@pytest.mark.parametrize(("fixture", "role"), [("plant_fmu", "plant"), ("controller_fmu", "controller")])
def test_built_fmus_pass_their_own_role(request: pytest.FixtureRequest, fixture: str, role: str) -> None:
    report = check_fmu(request.getfixturevalue(fixture), role)
    assert report.ok, report.format()
    assert (report.errors, report.warnings) == ((), ())
    assert (
        report.format()
        .splitlines()[-1]
        .endswith(f"passes the {role} contract: 0 error(s), 0 warning(s), 0 note(s)")
    )


@pytest.mark.parametrize(("fixture", "role"), [("plant_fmu", "controller"), ("controller_fmu", "plant")])
def test_built_fmus_fail_the_other_role_with_every_error_listed(
    request: pytest.FixtureRequest, fixture: str, role: str
) -> None:
    report = check_fmu(request.getfixturevalue(fixture), role)
    assert not report.ok
    flipped = ("q1", "q2", "q1dot", "q2dot", "S1", "S2", "P1a", "P1b", "P2a", "P2b")
    assert len(report.errors) == len(flipped)  # all reported together, not only the first
    for name in flipped:
        assert any(e.startswith(f"{name}: causality ") for e in report.errors), name
    assert report.warnings  # the absent optional signals of the other side are tolerated, not errors
    lines = report.format().splitlines()
    assert len(lines) == len(report.errors) + len(report.warnings) + len(report.notes) + 1
    assert "FAILS" in lines[-1]


def test_missing_variable_is_an_error_with_a_suggestion(plant_fmu: Path, tmp_path: Path) -> None:
    fmu = _broken(plant_fmu, tmp_path / "p.fmu", lambda r: _rename(r, "q1", "q_1"))
    report = check_fmu(fmu, "plant")
    assert report.errors == (
        "plant output q1 [rad] is missing (did you mean 'q_1'?); map another name to it with rename",
    )


def test_missing_plant_stiffness_is_a_warning_pointing_to_the_estimate_source(
    plant_fmu: Path, tmp_path: Path
) -> None:
    fmu = _broken(plant_fmu, tmp_path / "p.fmu", lambda r: _rename(r, "S1", "stiffness_joint1"))
    report = check_fmu(fmu, "plant")
    assert report.ok
    assert "stiffness_source=estimate" in report.warnings[0] and report.warnings[0].startswith("optional")


def test_unit_in_degrees_is_an_error_without_a_definition_and_a_note_with_one(
    plant_fmu: Path, tmp_path: Path
) -> None:
    def edit(root: ET.Element) -> None:
        _set_unit(root, "q1", "deg")  # no UnitDefinitions entry
        _set_unit(root, "q2", "deg2", factor=0.017453292519943295, rad=1)  # defined, with its factor

    report = check_fmu(_broken(plant_fmu, tmp_path / "p.fmu", edit), "plant")
    assert "q1: unit 'deg', expected 'rad'" in "\n".join(report.errors)
    # the factor is pi/180 as the message prints it (format :g, 6 significant digits); convertible: a note
    assert not any(e.startswith("q2:") for e in report.errors)
    assert any(
        n.startswith("q2: unit 'deg2' is 0.0174533 x rad") and "converts it on the connection" in n
        for n in report.notes
    )
    assert not report.ok  # q1 still fails


def test_equivalent_unit_spelling_is_accepted_by_base_units(plant_fmu: Path, tmp_path: Path) -> None:
    def edit(root: ET.Element) -> None:
        _set_unit(root, "tau1", "N*m", kg=1, m=2, s=-2)
        _set_unit(root, "S1", "Nm/rad", kg=1, m=2, s=-2, rad=-1)
        _set_unit(root, "tau2", "J", kg=1, m=1, s=-2)  # wrong exponents: not N.m

    report = check_fmu(_broken(plant_fmu, tmp_path / "p.fmu", edit), "plant")
    assert report.errors == (
        "tau2: unit 'J' has base units kg1.m1.s-2, expected 'N.m' (kg1.m2.s-2): "
        "different base units cannot be converted",
    )
    assert report.notes[0].startswith("tau1: unit 'N*m' is 'N.m' spelled differently")
    assert report.warnings[0].startswith("S1: unit 'Nm/rad' is 'N.m/rad' spelled differently")  # wired


def test_wrong_causality_and_feedthrough_are_reported_together(plant_fmu: Path, tmp_path: Path) -> None:
    def edit(root: ET.Element) -> None:
        _var(root, "P2b").set("causality", "parameter")
        _var(root, "P2b").set("variability", "fixed")
        _depend(root, "q1", "P1a")

    report = check_fmu(_broken(plant_fmu, tmp_path / "p.fmu", edit), "plant")
    text = "\n".join(report.errors)
    assert "P2b: causality 'parameter', expected 'input'" in text
    assert "q1: declares a direct dependency on input(s) P1a" in text and "Gauss-Seidel" in text
    assert not any(e.startswith("P2b: variability") for e in report.errors)  # one cause, one line


def test_undeclared_dependencies_and_flags_are_warnings_and_notes(plant_fmu: Path, tmp_path: Path) -> None:
    def edit(root: ET.Element) -> None:
        unknown = next(
            u for u in root.find("ModelStructure/Outputs") if u.get("index") == str(_index(root, "q2"))
        )
        del unknown.attrib["dependencies"]
        root.find("CoSimulation").set("needsExecutionTool", "true")
        root.find("CoSimulation").set("canHandleVariableCommunicationStepSize", "false")

    report = check_fmu(_broken(plant_fmu, tmp_path / "p.fmu", edit), "plant")
    assert report.ok, report.format()
    assert report.warnings[0].startswith("q2: declares no dependencies")
    assert [n.split("=")[0] for n in report.notes] == [
        "needsExecutionTool",
        "canHandleVariableCommunicationStepSize",
    ]


def test_rename_makes_a_renamed_fmu_pass(controller_fmu: Path, tmp_path: Path) -> None:
    names = {"q1": "theta1", "P1a": "p_1a", "S1hat": "S_hat_1"}
    fmu = _broken(controller_fmu, tmp_path / "c.fmu", lambda r: [_rename(r, a, b) for a, b in names.items()])
    assert len(check_fmu(fmu, "controller").errors) == 2  # q1 and P1a; S1hat is optional
    report = check_fmu(fmu, "controller", rename=names)
    assert report.ok and not report.warnings, report.format()


def test_bad_rename_role_and_file(plant_fmu: Path, tmp_path: Path) -> None:
    report = check_fmu(plant_fmu, "plant", rename={"q_1": "q1"})
    assert report.errors == ("rename key 'q_1' is not a plant contract name (did you mean 'q1'?)",)
    with pytest.raises(ContractError, match="unknown role 'plnt' \\(did you mean 'plant'\\?\\)"):
        check_fmu(plant_fmu, "plnt")
    with pytest.raises(ContractError, match="rename values"):
        check_fmu(plant_fmu, "plant", rename={"q1": 3})  # type: ignore[dict-item]
    with pytest.raises(FMULoadError, match="no such file"):
        check_fmu(tmp_path / "none.fmu", "plant")


def test_contract_tables_match_s12() -> None:
    plant = {s.name: (s.causality, s.unit, s.required) for s in CONTRACTS["plant"]}
    assert plant["P1a"] == ("input", "Pa", True) and plant["tau_ext2"] == ("input", "N.m", False)
    assert plant["S1"] == ("output", "N.m/rad", False) and plant["q2dot"] == ("output", "rad/s", True)
    required = {s.name for s in CONTRACTS["controller"] if s.required}
    assert required == {"q1", "q2", "q1dot", "q2dot", "P1a", "P1b", "P2a", "P2b"}
    # S12 controller rows: 6 measurements, 4 pressures, 4 references, pihat1..8, nu1..2, S1hat..S2hat
    assert len(CONTRACTS["controller"]) == 6 + 4 + 4 + 8 + 2 + 2

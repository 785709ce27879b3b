"""Problems are records (kind, where, message): their lines are what users read, their kinds what
callers filter on; no caller sorts problems by their wording."""

from __future__ import annotations

import re
import zipfile
from pathlib import Path
from xml.etree import ElementTree as ET

import pytest
from softarm.orchestrator.preflight import PreflightError, _check_files, check_fmu_file, fmu_file_problems
from softarm.orchestrator.problems import PROBLEM_KINDS, Problem, problems_of
from softarm.orchestrator.study.contract import check_fmu

ROOT = Path(__file__).resolve().parents[2]


def _copy(src: Path, dest: Path, *, xml=None, drop: str | None = None) -> Path:
    """A copy of the FMU ``src``: its description passed through ``xml``, without the members whose name
    contains ``drop``."""
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dest, "w", zipfile.ZIP_DEFLATED) as zout:
        for info in zin.infolist():
            if drop is not None and drop in info.filename:
                continue
            data = zin.read(info)
            if info.filename == "modelDescription.xml" and xml is not None:
                root = ET.fromstring(data)
                xml(root)
                data = ET.tostring(root, encoding="UTF-8", xml_declaration=True)
            zout.writestr(info, data)
    return dest


def _var(root: ET.Element, name: str) -> ET.Element:
    return next(v for v in root.iter("ScalarVariable") if v.get("name") == name)


def test_a_problem_reads_as_its_line() -> None:
    inner = Problem("unit", "q1", "unit 'm' has base units m1, expected 'rad'")
    assert str(inner) == "q1: unit 'm' has base units m1, expected 'rad'"
    assert str(Problem("file", "", "not an FMU: not a zip archive")) == "not an FMU: not a zip archive"
    outer = inner.within("--plant /x.fmu does not meet the plant contract")
    assert (outer.kind, outer.level) == ("unit", "error")
    assert (
        str(outer)
        == "--plant /x.fmu does not meet the plant contract: q1: unit 'm' has base units m1, expected 'rad'"
    )
    assert problems_of("wiring", ["a", inner]) == [Problem("wiring", "", "a"), inner]
    error = PreflightError([inner, "experiment.stop is required"])
    assert error.problems == (str(inner), "experiment.stop is required")
    assert [p.kind for p in error.records] == ["unit", "scenario"]
    assert str(error) == "\n".join(error.problems)


def test_the_file_check_names_each_problem_s_kind(tmp_path: Path, plant_fmu: Path) -> None:
    garbage = tmp_path / "g.fmu"
    garbage.write_bytes(b"garbage")
    nobinary = _copy(plant_fmu, tmp_path / "noso.fmu", drop="linux64")
    invalid = _copy(plant_fmu, tmp_path / "dup.fmu", xml=lambda r: _var(r, "q1").set("name", "q2"))
    cases = {garbage: ["file"], nobinary: ["binary"], invalid: ["validation"]}
    for path, kinds in cases.items():
        problems, binary = fmu_file_problems(path)
        assert [p.kind for p in problems][: len(kinds)] == kinds, problems
        assert all(p.kind in PROBLEM_KINDS for p in problems)
        assert check_fmu_file(path) == ([str(p) for p in problems], binary)  # the lines stay as they were
    assert all(str(p).startswith("fmpy validation: ") for p in fmu_file_problems(invalid)[0])
    assert fmu_file_problems(plant_fmu) == ([], "binaries/linux64/SoftArmPlant.so")


def test_the_files_check_names_the_file_in_where(tmp_path: Path, plant_fmu: Path) -> None:
    nobinary = _copy(plant_fmu, tmp_path / "noso.fmu", drop="linux64")
    (problem,) = _check_files([("--plant", nobinary)], {})
    assert (problem.kind, problem.where) == ("binary", f"--plant {nobinary}")
    assert problem.message.startswith("has no binary for this platform (binaries/linux64/SoftArmPlant.so)")


def test_the_contract_report_holds_its_findings_as_records(tmp_path: Path, plant_fmu: Path) -> None:
    def edit(root: ET.Element) -> None:
        _var(root, "tau1")[0].tag = "Integer"
        _var(root, "q2").set("causality", "input")

    report = check_fmu(_copy(plant_fmu, tmp_path / "p.fmu", xml=edit), "plant")
    for level, lines in (("error", report.errors), ("warning", report.warnings), ("note", report.notes)):
        assert tuple(str(p) for p in report.of_level(level)) == lines  # type: ignore[arg-type]
    kinds = {(p.kind, p.where) for p in report.of_level("error")}
    assert {("type", "tau1"), ("causality", "q2")} <= kinds, report.problems
    assert "tau1: type Integer, expected Real" in report.errors
    assert not report.of_level("error", besides=("type", "causality", "validation"))


@pytest.mark.parametrize(
    "module",
    [
        "orchestrator/preflight.py",
        "orchestrator/study/preflight.py",
        "orchestrator/study/contract.py",
        *sorted(str(p.relative_to(ROOT)) for p in (ROOT / "orchestrator/study/qualify").glob("*.py")),
    ],
)
def test_no_caller_sorts_problems_by_their_wording(module: str) -> None:
    text = (ROOT / module).read_text(encoding="utf-8")
    assert not re.search(r"startswith\(\s*\"fmpy validation", text), module
    assert not re.search(r"\"binary\" in p\b", text), module
    assert "for p in _check_files" not in text or ".split(" not in text, module


def test_a_problem_of_an_unknown_kind_or_level_is_refused() -> None:
    """A misspelt kind would pass every filter by kind unseen: it is refused where it is made."""
    from softarm.orchestrator.problems import Problem

    with pytest.raises(ValueError, match="problem kind 'unts'"):
        Problem("unts", "plant.q1", "no unit")
    with pytest.raises(ValueError, match="problem level 'fatal'"):
        Problem("unit", "plant.q1", "no unit", "fatal")

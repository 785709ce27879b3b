"""``softarm qualify`` of the native FMUs, each in its role, with the pythonfmu FMUs as the reference and
as the other role: every level runs and every check passes.

The candidate is the native FMU given to :func:`qualify`; the reference and the other role are the
pythonfmu FMUs of ``fmu_dir`` (the session's build), so the closed-loop level runs mixed loops (a native
plant with the pythonfmu controller, and the other way round). One qualification per role, shared by the
tests of this module; our own loop's runs are cached between the two in a folder of this module only.
"""

from __future__ import annotations

import json
import zipfile
from pathlib import Path
from xml.etree import ElementTree as ET

import pytest

pytestmark = pytest.mark.slow

ROLES = {"plant": "SoftArmPlant", "controller": "SoftArmController"}


@pytest.fixture(scope="module")
def reports(native_fmus: dict[str, Path], qualify_roles) -> dict[str, object]:
    """``role -> QualifyReport`` of the native FMU of that role, every level."""
    return qualify_roles({role: native_fmus[model] for role, model in ROLES.items()}, "qualify")


def _generation_tool(fmu: Path) -> str:
    with zipfile.ZipFile(fmu) as zf:
        return ET.fromstring(zf.read("modelDescription.xml")).get("generationTool", "")


def test_the_candidates_are_native_and_the_reference_is_pythonfmu(
    fmu_dir: Path, native_fmus: dict[str, Path]
) -> None:
    # what the qualifications below compare: not a native FMU against itself
    for model in ROLES.values():
        assert _generation_tool(native_fmus[model]) == "softarm build --native"
        assert _generation_tool(fmu_dir / f"{model}.fmu").lower().startswith("pythonfmu")


@pytest.mark.parametrize("role", list(ROLES))
def test_every_level_runs_and_every_check_passes(reports, role: str) -> None:
    from softarm.orchestrator.study.qualify import LEVELS

    report = reports[role]
    not_passed = [(c.id, c.verdict, c.value, c.why) for c in report.checks if c.verdict != "PASS"]
    assert not_passed == [] and report.passed
    assert {c.level for c in report.checks} == set(LEVELS)
    for file in ("html", "json", "junit"):
        assert Path(report.paths[file]).is_file()


@pytest.mark.parametrize("role", list(ROLES))
def test_the_behavioural_levels_find_no_difference_from_the_reference(reports, role: str) -> None:
    # the native FMUs repeat the Python's operations in order: every open-loop difference from the
    # reference and every closed-loop distance from our loop is 0 (tolerance 0, bit for bit), far inside
    # qualify's own tolerances
    compared = [
        c
        for c in reports[role].checks
        if (c.level == "reference" and c.id.count(".") == 2) or c.id.endswith(".distance")
    ]
    assert len(compared) >= 3 + 5  # the closed-loop's three runs and at least five reference signals
    for c in compared:
        assert float(c.value.split()[0]) == 0.0, (c.id, c.value)


def test_the_report_names_the_native_candidate(reports) -> None:
    for role, report in reports.items():
        identity = json.loads(Path(report.paths["json"]).read_text(encoding="utf-8"))["identity"]
        assert identity["generationTool"] == "softarm build --native"
        assert Path(identity["fmu"]).name == f"{ROLES[role]}Native.fmu"
        assert identity["role"] == role

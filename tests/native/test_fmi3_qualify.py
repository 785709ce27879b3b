"""``softarm qualify`` of the FMI 3.0 native FMUs against ours (the pythonfmu FMI 2.0 FMUs as the
reference and as the other role): every level runs, the fmi level with its FMI 3.0 cases, and every check
passes; the reference and closed-loop levels find no difference at all.

The controller is the case that matters: its pressures are clocked, so the reference and closed-loop
runs step it in Event Mode at each tick of its clock, and the fmi level compares its Event Mode run with
its plain co-simulation run. One qualification per role, shared by the tests of this module.
"""

from __future__ import annotations

from pathlib import Path

import pytest

pytestmark = pytest.mark.slow

ROLES = {"plant": "SoftArmPlantNative3", "controller": "SoftArmControllerNative3"}


@pytest.fixture(scope="module")
def reports(fmu_dir: Path, native_fmus: dict[str, Path], qualify_roles) -> dict[str, object]:
    """``role -> QualifyReport`` of the FMI 3.0 native FMU of that role, every level (``native_fmus``:
    built with the FMI 2.0 ones, into ``fmu_dir``)."""
    return qualify_roles({role: fmu_dir / f"{model}.fmu" for role, model in ROLES.items()}, "qualify3")


@pytest.mark.parametrize("role", list(ROLES))
def test_every_level_runs_and_every_check_passes(reports, role: str) -> None:
    from softarm.orchestrator.study.qualify import LEVELS

    report = reports[role]
    not_passed = [(c.id, c.verdict, c.value, c.why) for c in report.checks if c.verdict != "PASS"]
    allowed = {"fmi.event-mode"} if role == "plant" else set()  # N/A: the plant has no clocks
    assert [n for n in not_passed if n[0] not in allowed] == [] and report.passed
    assert {c.level for c in report.checks} == set(LEVELS)


def test_the_fmi_level_plays_the_fmi3_cases(reports) -> None:
    checks = {c.id: c for c in reports["controller"].checks if c.level == "fmi"}
    assert {"fmi.step-mode", "fmi.event-mode"} <= set(checks)
    assert checks["fmi.event-mode"].value == "identical"  # Event Mode at the ticks = plain co-simulation
    assert "Event Mode, its clock active" in checks["fmi.wrong-type"].why  # every output is clocked
    assert reports["plant"].check("fmi.event-mode").verdict == "N/A"


@pytest.mark.parametrize("role", list(ROLES))
def test_the_behavioural_levels_find_no_difference_from_ours(reports, role: str) -> None:
    # the FMI 3.0 FMUs run the C models that repeat the Python's operations in order: every open-loop
    # difference and every closed-loop distance is 0 (bit for bit), far inside qualify's tolerances
    compared = [
        c
        for c in reports[role].checks
        if (c.level == "reference" and c.id.count(".") == 2) or c.id.endswith(".distance")
    ]
    assert len(compared) >= 3 + 5
    for c in compared:
        assert float(c.value.split()[0]) == 0.0, (c.id, c.value)

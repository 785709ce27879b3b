"""A sweep validates each FMU once per machine, not at every sample (a marker beside the unpacked FMU)."""

from __future__ import annotations

from pathlib import Path

import fmpy.validation
from softarm.orchestrator.study.sweep.task import passed_validation


def _unpacked(tmp_path: Path, plant_fmu: Path) -> Path:
    path = tmp_path / "0123abcd.fmu"
    path.write_bytes(plant_fmu.read_bytes())
    return path


def test_an_fmu_that_passes_is_validated_once(tmp_path, plant_fmu, monkeypatch):
    path = _unpacked(tmp_path, plant_fmu)
    assert passed_validation(path)
    markers = [p.name for p in tmp_path.iterdir() if p.name.endswith(".valid")]
    assert markers == [f"0123abcd.fmpy-{fmpy.__version__}.valid"]

    def never(*args, **kwargs):
        raise AssertionError("validated again")

    monkeypatch.setattr(fmpy.validation, "validate_fmu", never)
    assert passed_validation(path)


def test_an_fmu_with_problems_is_left_to_the_master_to_report(tmp_path, plant_fmu, monkeypatch):
    path = _unpacked(tmp_path, plant_fmu)
    monkeypatch.setattr(fmpy.validation, "validate_fmu", lambda filename: ["a problem"])
    assert not passed_validation(path)
    assert not any(p.name.endswith(".valid") for p in tmp_path.iterdir())  # validated again next time

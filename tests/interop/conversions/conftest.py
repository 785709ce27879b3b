"""Fixtures of the worked example of docs/guide/connections.md: ArmSim (``examples/foreign_plant``), a plant
from "another
tool" (plain C, its own names, bar, degrees, a clockwise elbow), built here with the machine's C compiler.
"""

from __future__ import annotations

import importlib.util
from collections.abc import Callable
from pathlib import Path

import pytest
from softarm.orchestrator.system import System, apply_overrides, load_system, replace_fmu

EXAMPLE = Path(__file__).resolve().parents[3] / "examples" / "foreign_plant"


@pytest.fixture(scope="session")
def armsim_fmu(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """``ArmSim.fmu`` compiled from ``examples/foreign_plant/armsim.c`` (a missing compiler fails)."""
    spec = importlib.util.spec_from_file_location("armsim_build", EXAMPLE / "build.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module.build_armsim(tmp_path_factory.mktemp("armsim"))


@pytest.fixture(scope="session")
def worked_example(armsim_fmu: Path, controller_fmu: Path) -> Callable[..., System]:
    """``worked_example(*overrides)``: ``examples/foreign_plant/scenario.toml`` with the session's FMUs."""

    def load(*overrides: str) -> System:
        system = load_system(EXAMPLE / "scenario.toml", {"fmus": controller_fmu.parent})
        return apply_overrides(replace_fmu(system, "plant", armsim_fmu), overrides)

    return load

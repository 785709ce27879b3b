"""The FMU behaviour suites of ``tests/fmus`` run on the native FMUs: ``plant_fmu`` and
``controller_fmu`` are the native FMUs here (built once per session into a folder of their own)."""

from __future__ import annotations

from pathlib import Path

import pytest


@pytest.fixture(scope="session")
def native_suite_fmus(tmp_path_factory: pytest.TempPathFactory, prerequisite) -> dict[str, Path]:
    from softarm.fmus.build import c_compiler
    from softarm.fmus.native_build import build_native

    if c_compiler() is None:
        prerequisite("a C compiler (cc, gcc or $CC)", "apt-get install gcc")
    folder = tmp_path_factory.mktemp("native_suite_fmus")
    paths = build_native(folder, models=("SoftArmPlant", "SoftArmController"), fmi3=False)
    return {p.stem.removesuffix("Native"): p for p in paths}


@pytest.fixture(scope="session")
def plant_fmu(native_suite_fmus: dict[str, Path]) -> Path:
    """``SoftArmPlantNative.fmu`` in place of the pythonfmu plant."""
    return native_suite_fmus["SoftArmPlant"]


@pytest.fixture(scope="session")
def controller_fmu(native_suite_fmus: dict[str, Path]) -> Path:
    """``SoftArmControllerNative.fmu`` in place of the pythonfmu controller."""
    return native_suite_fmus["SoftArmController"]

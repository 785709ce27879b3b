"""Fixtures of the native FMUs' tests: both kinds of FMU built once per session into one folder."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest


@pytest.fixture(scope="session")
def native_fmus(fmu_dir: Path, plant_fmu: Path, controller_fmu: Path, prerequisite) -> dict[str, Path]:
    """``class name -> native FMU``, built by ``softarm build --native``'s function into the session's
    FMU folder, beside the pythonfmu FMUs (``plant_fmu``, ``controller_fmu``, and the pulse built here)."""
    from softarm.fmus.build import build_fmu, c_compiler, fmu_spec
    from softarm.fmus.native_build import build_native

    if c_compiler() is None:
        prerequisite("a C compiler (cc, gcc or $CC)", "apt-get install gcc")
    build_fmu(fmu_spec("TorquePulse"), fmu_dir)
    return {p.stem.removesuffix("Native"): p for p in build_native(fmu_dir)}


def native_system(system):
    """``system`` with every softarm FMU replaced by its native twin (same folder, ``...Native.fmu``)."""
    from softarm.orchestrator.system import replace_fmu

    for comp in system.components:
        path = Path(comp.fmu)
        system = replace_fmu(system, comp.name, path.with_name(f"{path.stem}Native.fmu"))
    return system


@pytest.fixture(scope="session")
def run_both(fmu_dir: Path, native_fmus: dict[str, Path]):
    """``run_both(scenario, overrides) -> (system, python results, native results)``."""
    from softarm.orchestrator.master import simulate
    from softarm.orchestrator.study.runs import load_scenario
    from softarm.orchestrator.system import apply_overrides

    def run(scenario: str, overrides: list[str]):
        system, _ = load_scenario(scenario, fmu_dir)
        system = apply_overrides(system, overrides)
        python = simulate(system, validate=False)
        native = simulate(native_system(system), validate=False)
        return system, python, native

    return run


#: the SPEC's tolerances of the comparison: q in rad (absolute), S, P and pihat relative
Q_TOLERANCE = 1e-12
RELATIVE_TOLERANCE = 1e-9


def exchange_differences(a: np.ndarray, b: np.ndarray) -> dict[str, float]:
    """Max difference per exchange column: absolute for q (rad), relative for the rest."""
    from softarm.orchestrator.study.direct import EXCHANGE_COLUMNS

    out = {}
    for j, name in enumerate(EXCHANGE_COLUMNS):
        diff = np.abs(a[:, j] - b[:, j])
        if name in ("q1", "q2"):
            out[name] = float(np.max(diff))
        else:
            scale = np.maximum(np.abs(a[:, j]), 1e-300)
            out[name] = float(np.max(diff / scale))
    return out


def assert_same_exchange(a: np.ndarray, b: np.ndarray) -> dict[str, float]:
    """The native run's exchange table equals the pythonfmu run's within the SPEC's tolerances."""
    assert a.shape == b.shape, (a.shape, b.shape)
    diffs = exchange_differences(a, b)
    for name, d in diffs.items():
        limit = Q_TOLERANCE if name in ("q1", "q2") else RELATIVE_TOLERANCE
        assert d <= limit, (name, d, diffs)
    return diffs


@pytest.fixture(scope="session")
def to_native():
    """:func:`native_system`, for the test modules (conftest helpers are reached through fixtures)."""
    return native_system


@pytest.fixture(scope="session")
def same_exchange():
    """:func:`assert_same_exchange`, for the test modules."""
    return assert_same_exchange


@pytest.fixture(scope="session")
def me_plant(native_fmus: dict[str, Path], tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The native plant with its CoSimulation element removed: a model-exchange-only FMU."""
    from softarm.fmus.native_build import model_exchange_only

    return model_exchange_only(native_fmus["SoftArmPlant"], tmp_path_factory.mktemp("me") / "PlantME.fmu")


def plant_as(system, interface: str | None = None, solver=None, fmu: Path | None = None):
    """``system`` with its plant run as ``interface`` by ``solver`` (and from ``fmu`` if given)."""
    import dataclasses

    def changed(comp):
        if comp.name != "plant":
            return comp
        return dataclasses.replace(
            comp, interface=interface, solver=solver, fmu=comp.fmu if fmu is None else fmu
        )

    return dataclasses.replace(system, components=tuple(changed(c) for c in system.components))


@pytest.fixture(scope="session")
def with_plant():
    """:func:`plant_as`, for the test modules."""
    return plant_as

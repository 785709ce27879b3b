"""Fixtures of the native FMUs' tests, over the native FMUs built once per session (``native_builds``,
tests/conftest.py)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest


@pytest.fixture(scope="session")
def native_fmus(native_builds: list[Path]) -> dict[str, Path]:
    """``class name -> FMI 2.0 native FMU`` (``SoftArmPlantNative.fmu`` ...)."""
    return {p.stem.removesuffix("Native"): p for p in native_builds if p.stem.endswith("Native")}


@pytest.fixture(scope="session")
def native3_fmus(native_builds: list[Path]) -> dict[str, Path]:
    """``class name -> FMI 3.0 native FMU`` (``SoftArmPlantNative3.fmu`` ...)."""
    return {p.stem.removesuffix("Native3"): p for p in native_builds if p.stem.endswith("Native3")}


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
def qualify_roles(fmu_dir: Path, tmp_path_factory: pytest.TempPathFactory):
    """``qualify_roles(candidates, tag) -> {role: QualifyReport}``: ``softarm qualify`` of each candidate
    FMU (``role -> .fmu``) in its role, every level, with the pythonfmu FMUs of ``fmu_dir`` as the
    reference and the other role; our own loop's runs cached between the roles in a folder of this call
    only (``<tag>_cache``), each report in a folder of its own (``<tag>_<role>``)."""

    def run(candidates: dict[str, Path], tag: str) -> dict[str, object]:
        from softarm.orchestrator.study.qualify import LEVELS, qualify

        cache = tmp_path_factory.mktemp(f"{tag}_cache")
        found = {}
        with pytest.MonkeyPatch.context() as mp:
            mp.setenv("SOFTARM_QUALIFY_CACHE", str(cache))
            for role, fmu in candidates.items():
                report = tmp_path_factory.mktemp(f"{tag}_{role}")
                found[role] = qualify(fmu, role, report, only=LEVELS, fmu_dir=fmu_dir)
        return found

    return run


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


class Fmi3Driver:
    """One instance of an FMI 3.0 native FMU through fmpy, every status and log message kept.

    ``interface`` is ``"CoSimulation"`` or ``"ModelExchange"``; ``event_mode`` is the co-simulation
    instance's ``eventModeUsed``.
    """

    def __init__(
        self,
        path: Path,
        unzipped: str,
        interface: str = "CoSimulation",
        event_mode: bool = False,
        logging=True,
    ):
        import fmpy
        from fmpy.fmi3 import FMU3Model, FMU3Slave, fmi3LogMessageCallback

        self.path = path
        self.md = fmpy.read_model_description(str(path))
        self.vr = {v.name: v.valueReference for v in self.md.modelVariables}
        self.log: list[tuple[int, str]] = []
        self.interface, self.event_mode = interface, event_mode

        def logger(env, status, category, message):
            self.log.append((status, (message or b"").decode()))

        self._logger = fmi3LogMessageCallback(logger)
        part = self.md.modelExchange if interface == "ModelExchange" else self.md.coSimulation
        kind = FMU3Model if interface == "ModelExchange" else FMU3Slave
        self.fmu = kind(
            guid=self.md.guid,
            unzipDirectory=unzipped,
            modelIdentifier=part.modelIdentifier,
            instanceName="fmi3",
        )
        if interface == "ModelExchange":
            self.fmu.instantiate(loggingOn=logging, logMessage=logger)
        else:
            self.fmu.instantiate(loggingOn=logging, eventModeUsed=event_mode, logMessage=logger)

    def status(self, call) -> int:
        """The status of one call (fmpy raises on a status above fmi3Warning)."""
        from fmpy.fmi1 import FMICallException

        try:
            call()
        except FMICallException as exc:
            return exc.status
        return 0

    def messages(self) -> list[str]:
        return [m for _, m in self.log]

    def tick(self) -> None:
        """The controller's clock tick at the current time: activate it, end the event iteration."""
        self.fmu.setClock([self.vr["sample_clock"]], [True])
        self.fmu.updateDiscreteStates()

    def to(self, state: str) -> None:
        """Drive the fresh instance into ``state`` (a state of fmus/fmi3_states.py) as a host does."""
        from softarm.fmus.fmi3_states import STEP_MODE
        from softarm.fmus.model_exchange_states import CONTINUOUS_TIME_MODE, EVENT_MODE
        from softarm.fmus.slave_base import INITIALIZATION_MODE, INSTANTIATED, TERMINATED

        f = self.fmu
        if state == INSTANTIATED:
            return
        f.enterInitializationMode(startTime=0.0)
        if state == INITIALIZATION_MODE:
            return
        f.exitInitializationMode()
        if state == EVENT_MODE:
            return
        if self.interface == "ModelExchange":
            f.enterContinuousTimeMode()
            if state == CONTINUOUS_TIME_MODE:
                return
        elif self.event_mode:
            self.tick()
            f.enterStepMode()
        if state == STEP_MODE:
            return
        f.terminate()
        assert state == TERMINATED, state

    def close(self) -> None:
        self.fmu.fmi3FreeInstance(self.fmu.component)  # the library stays loaded for the next driver


@pytest.fixture(scope="session")
def native3_unzipped(
    native3_fmus: dict[str, Path], tmp_path_factory: pytest.TempPathFactory
) -> dict[str, str]:
    """``class name -> folder`` of each FMI 3.0 native FMU, extracted once."""
    import fmpy

    root = tmp_path_factory.mktemp("native3_unzipped")
    return {name: fmpy.extract(str(path), unzipdir=str(root / name)) for name, path in native3_fmus.items()}


@pytest.fixture
def open_fmi3(native3_fmus: dict[str, Path], native3_unzipped: dict[str, str]):
    """``open_fmi3(class name, interface="CoSimulation", event_mode=False, logging=True)``: a
    :class:`Fmi3Driver` of the FMI 3.0 native FMU, freed at the end of the test."""
    drivers: list[Fmi3Driver] = []

    def factory(name: str, interface: str = "CoSimulation", event_mode: bool = False, logging: bool = True):
        drivers.append(Fmi3Driver(native3_fmus[name], native3_unzipped[name], interface, event_mode, logging))
        return drivers[-1]

    yield factory
    for driver in drivers:
        driver.close()

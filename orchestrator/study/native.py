"""The native FMUs in a run or a sweep: ``softarm run --native``, ``softarm sweep --native``.

:func:`use_native` is the one hook: it returns the system with every shipped softarm FMU replaced by its
native twin (``SoftArmPlant.fmu`` -> ``SoftArmPlantNative.fmu`` in the same folder), building the native
FMUs first when they are missing or older than their sources. FMUs that are not softarm's (a ``--plant``
of another tool) are left as they are. The Python API takes the same path.
"""

from __future__ import annotations

import sys
from pathlib import Path

from ..system import System, replace_fmu

__all__ = ["native_plant", "native_twin", "stale_native_fmus", "use_native"]


def native_twin(fmu: Path, fmu_dir: Path) -> Path | None:
    """The native FMU standing for ``fmu``, or None when ``fmu`` is not one of softarm's in ``fmu_dir``."""
    from ...fmus.build import FMUS
    from ...fmus.native_build import native_fmu_name

    fmu = Path(fmu)
    if fmu.parent.resolve() != Path(fmu_dir).resolve():
        return None
    for spec in FMUS:
        if fmu.name == f"{spec.class_name}.fmu":
            return fmu.with_name(native_fmu_name(spec.class_name))
    return None


def stale_native_fmus(paths: list[Path]) -> list[Path]:
    """The native FMUs among ``paths`` that are missing or older than a source they are generated from
    (the C model files and the Python FMU classes)."""
    from ...fmus.build import PACKAGE_ROOT
    from ...fmus.c_sources import models_sources

    sources = models_sources()
    sources += [
        p for d in ("plant", "controller", "stimuli", "fmus") for p in (PACKAGE_ROOT / d).glob("*.py")
    ]
    newest = max((p.stat().st_mtime for p in sources), default=0.0)
    return [p for p in paths if not p.is_file() or p.stat().st_mtime < newest]


def use_native(system: System, fmu_dir: Path | None = None) -> System:
    """``system`` with softarm's FMUs replaced by the native ones (built first when needed).

    Parameters
    ----------
    system
        A checked system whose components use the FMUs of ``fmu_dir``.
    fmu_dir
        The folder of the shipped FMUs; default :func:`softarm.fmus.build.default_fmu_dir`.

    Raises
    ------
    softarm.orchestrator.study.runs.StudyError
        The native FMUs must be built and cannot be (no C compiler: the message says so).
    """
    from ...fmus.build import default_fmu_dir

    folder = default_fmu_dir() if fmu_dir is None else Path(fmu_dir)
    twins = {c.name: native_twin(Path(c.fmu), folder) for c in system.components if c.fmu is not None}
    twins = {name: path for name, path in twins.items() if path is not None}
    _build_stale(sorted(set(twins.values())), folder, "--native")
    for name, path in twins.items():
        system = replace_fmu(system, name, path)
    return system


def native_plant(fmu_dir: Path | None = None) -> Path:
    """The native plant ``SoftArmPlantNative.fmu`` of ``fmu_dir``, built first when it is missing or
    older than its sources (the one softarm FMU with Model Exchange and directional derivatives).

    Parameters
    ----------
    fmu_dir
        The folder of the shipped FMUs; default :func:`softarm.fmus.build.default_fmu_dir`.

    Raises
    ------
    softarm.orchestrator.study.runs.StudyError
        It must be built and cannot be (no C compiler: the message says so).
    """
    from ...fmus.build import default_fmu_dir
    from ...fmus.native_build import native_fmu_name

    folder = default_fmu_dir() if fmu_dir is None else Path(fmu_dir)
    path = folder / native_fmu_name("SoftArmPlant")
    _build_stale([path], folder, "the native plant")
    return path


def _build_stale(paths: list[Path], folder: Path, what: str) -> None:
    """Build the native FMUs into ``folder`` when one of ``paths`` is stale (:func:`stale_native_fmus`)."""
    stale = stale_native_fmus(paths)
    if not stale:
        return
    from ...fmus.build import BuildError
    from ...fmus.native_build import build_native
    from .runs import StudyError

    names = ", ".join(p.name for p in stale)
    print(
        f"building the native FMUs into {folder} (missing or older than their source: {names})",
        file=sys.stderr,
    )
    try:
        build_native(folder)
    except BuildError as exc:  # no C compiler: the message says so
        raise StudyError(f"{what}: {exc}") from exc

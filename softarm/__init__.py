"""softarm: FMI 2.0 co-simulation components for a soft robot arm with antagonistic McKibben muscles.

The installed distribution has this one import package. Its sub-packages are the repository's top-level
folders: :mod:`softarm.plant` and :mod:`softarm.controller` (the pure model math),
:mod:`softarm.stimuli`, :mod:`softarm.fmus` (the FMU classes and their build) and
:mod:`softarm.orchestrator` (the co-simulation engine, with the paper's study in
:mod:`softarm.orchestrator.study`).
"""

from __future__ import annotations

#: the Python API (:mod:`softarm.orchestrator.study.app.api`), imported on first use (a fast `import softarm`)
_API = (
    "ApiError",
    "Interrupted",
    "RunFailedError",
    "RunResult",
    "StopToken",
    "StudyResult",
    "build",
    "check",
    "cross_check",
    "fmu_builds",
    "fmu_path",
    "linearize",
    "load",
    "parameters",
    "run",
    "scenarios",
    "sweep",
)
__all__ = ["__version__", *_API]


def __getattr__(name: str) -> object:
    """The API's names (:mod:`softarm.orchestrator.study.app.api`), imported when first used, and
    ``__version__``, read when first asked for (``importlib.metadata`` alone costs every process that
    imports softarm, a run's and a sweep worker's too, about 30 ms)."""
    if name == "__version__":
        from softarm.orchestrator.provenance import softarm_version

        return softarm_version()
    if name in _API:
        from softarm.orchestrator.study.app import api

        return getattr(api, name)
    raise AttributeError(f"module 'softarm' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted({*globals(), "__version__", *_API})

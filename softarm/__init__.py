"""softarm: FMI 2.0 co-simulation components for a soft robot arm with antagonistic McKibben muscles.

The installed distribution has this one import package. Its sub-packages are the repository's top-level
folders: :mod:`softarm.plant` and :mod:`softarm.controller` (the pure model math),
:mod:`softarm.stimuli`, :mod:`softarm.fmus` (the FMU classes and their build) and
:mod:`softarm.orchestrator` (the co-simulation engine, with the paper's study in
:mod:`softarm.orchestrator.study`).
"""

from __future__ import annotations

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("softarm")
except PackageNotFoundError:  # a source tree that was never installed
    __version__ = "0+unknown"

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
    """The API's names (:mod:`softarm.orchestrator.study.app.api`), imported when first used."""
    if name in _API:
        from softarm.orchestrator.study.app import api

        return getattr(api, name)
    raise AttributeError(f"module 'softarm' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted({*globals(), *_API})

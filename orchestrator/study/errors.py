"""Typed exceptions of the study (the engine's are in :mod:`orchestrator.errors`)."""

from __future__ import annotations

__all__ = ["AcceptanceError"]


class AcceptanceError(ValueError):
    """Malformed exchange data or inconsistent check arguments (:mod:`.acceptance`).

    Defined here, numpy-free, so that the ``softarm`` command can catch it without importing the checks.
    """

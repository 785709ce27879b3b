"""The recorded values of a run in memory: :class:`Results` (its files: :mod:`.results`)."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    import numpy as np

__all__ = ["Results"]


@dataclass(frozen=True, eq=False)
class Results:
    """A table of recorded values.

    Attributes
    ----------
    columns
        ``"time"`` then ``"instance.variable"`` for each recorded variable.
    units
        Unit per column (None: not declared).
    data
        float64 array, shape (rows, len(columns)); column 0 is the time [s].
    status
        ``"ok"``, ``"error"`` or ``"interrupted"``.
    error
        The error that stopped the run, or None.
    time_reached
        Last communication point the run completed [s].
    wall_time
        Wall-clock duration of the stepping loop [s].
    messages
        The warnings and errors the instances logged during the run (``[STATUS] instance (category):
        message``), in the order they arrived per instance; wiring warnings (a unit on one end of a
        connection only) come first as ``[WARNING] wiring: ...``.
    conversions
        One entry per connection that converts or transforms: ``{"input", "unit", "from", "from_unit",
        "factor", "offset"}`` (column names, units, and ``input = factor * from + offset``).
    snapshots
        The snapshots the run took (``snapshot_at``), in time order.
    rows_copied
        The first rows of ``data`` that a run continued from a snapshot took from it (those before the
        snapshot's time, recorded by the run that took it); the rows after them were stepped.
    """

    columns: tuple[str, ...]
    units: tuple[str | None, ...]
    data: np.ndarray
    status: str = "ok"
    # a SimulationError: errors.py refers to this table, so this module names no error class of its own
    error: Exception | None = field(default=None, repr=False)
    time_reached: float | None = None
    wall_time: float = 0.0
    messages: tuple[str, ...] = ()
    conversions: tuple[Mapping[str, Any], ...] = ()
    #: the snapshots the run took (:class:`orchestrator.snapshot.Snapshot`), in time order
    snapshots: tuple[Any, ...] = field(default=(), repr=False)
    rows_copied: int = 0

    @property
    def time(self) -> np.ndarray:
        """The time column [s]."""
        return self.data[:, 0]

    def __getitem__(self, name: str) -> np.ndarray:
        """The column called ``name`` (``"time"`` or ``"instance.variable"``)."""
        try:
            return self.data[:, self.columns.index(name)]
        except ValueError:
            raise KeyError(f"no column '{name}' in the results") from None

    def __len__(self) -> int:
        return self.data.shape[0]

    def unit(self, name: str) -> str | None:
        """Unit of column ``name``."""
        return self.units[self.columns.index(name)]

"""Recorded results: an in-memory table, and its files.

Files (one run per folder)::

    results.csv    header ``time,instance.var,...``; one row per recorded communication point;
                   values written with 17 significant digits (float64 round trip is exact)
    units.json     {"time": "s", "instance.var": "rad" or null, ...}; each column in its own variable's
                   unit: a source output in the source's unit, a converted input in the input's unit.
                   A run whose connections convert also has "conversions": {input column:
                   {"from": source column, "from_unit", "unit", "factor", "offset"}}: input = factor *
                   source + offset (a key without a dot, so never a column name)

A run that stopped early has fewer rows; writing it is the same call.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from orchestrator.errors import OrchestratorError

if TYPE_CHECKING:
    from orchestrator.errors import SimulationError

__all__ = ["CONVERSIONS_KEY", "CSV_NAME", "UNITS_NAME", "Results", "read_results", "write_results"]

CSV_NAME = "results.csv"
UNITS_NAME = "units.json"
CONVERSIONS_KEY = "conversions"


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
    """

    columns: tuple[str, ...]
    units: tuple[str | None, ...]
    data: np.ndarray
    status: str = "ok"
    error: SimulationError | None = field(default=None, repr=False)
    time_reached: float | None = None
    wall_time: float = 0.0
    messages: tuple[str, ...] = ()
    conversions: tuple[Mapping[str, Any], ...] = ()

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


def write_results(results: Results, directory: str | Path) -> Path:
    """Write ``results.csv`` and ``units.json`` into ``directory`` (created if needed).

    Returns
    -------
    Path
        The CSV file.
    """
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    csv = directory / CSV_NAME
    np.savetxt(
        csv,
        results.data.reshape(-1, len(results.columns)),
        fmt="%.17g",
        delimiter=",",
        header=",".join(results.columns),
        comments="",
    )
    units: dict[str, Any] = dict(zip(results.columns, results.units, strict=True))
    if results.conversions:
        units[CONVERSIONS_KEY] = {
            c["input"]: {k: v for k, v in c.items() if k != "input"} for c in results.conversions
        }
    (directory / UNITS_NAME).write_text(json.dumps(units, indent=1) + "\n", encoding="utf-8")
    return csv


def read_results(path: str | Path) -> Results:
    """Read results written by :func:`write_results` (``path``: the folder or the CSV file).

    The units come from ``units.json`` beside the CSV when present, else they are None.
    """
    path = Path(path)
    csv = path / CSV_NAME if path.is_dir() else path
    try:
        with csv.open(encoding="utf-8") as f:
            columns = tuple(f.readline().strip().split(","))
            body = f.read()
        data = (
            np.loadtxt(body.splitlines(), delimiter=",", ndmin=2)
            if body.strip()
            else np.empty((0, len(columns)))
        )
    except (OSError, ValueError) as exc:
        raise OrchestratorError(f"cannot read results from {csv}: {exc}") from exc
    if data.shape[1] != len(columns):
        raise OrchestratorError(f"{csv}: {data.shape[1]} values per row but {len(columns)} column names")
    units_file = csv.with_name(UNITS_NAME)
    units_map = json.loads(units_file.read_text(encoding="utf-8")) if units_file.exists() else {}
    conversions = tuple(
        {"input": name, **entry} for name, entry in units_map.get(CONVERSIONS_KEY, {}).items()
    )
    return Results(columns, tuple(units_map.get(c) for c in columns), data, conversions=conversions)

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

The writers format blocks of rows column by column, each column in one C-level call (:func:`format_rows`),
instead of one Python call per row or per value; a column equal to one already formatted and a constant
column are formatted once. They produce the same bytes as the per-row writers they replace
(``numpy.savetxt(fmt="%.17g")`` here, ``csv.writer`` of ``repr`` values for ``exchange.csv``): the tests
compare both byte for byte. The readers parse with numpy's C parser.

Parsing text stays the slow part of reading (about 0.2 us per value, 0.2 s for a 40 s exchange.csv),
so ``exchange.csv`` gets a binary copy beside it, ``exchange.npz`` (:func:`write_binary_copy`): the same
float64 table and the sha256 of the CSV's bytes. :func:`read_binary_copy` returns the table only while
the CSV still has exactly those bytes, so an edited or replaced CSV is always parsed, never shadowed.
"""

from __future__ import annotations

import hashlib
import json
import warnings
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from softarm.orchestrator.errors import OrchestratorError

if TYPE_CHECKING:
    import numpy as np
    from softarm.orchestrator.errors import SimulationError

__all__ = [
    "BINARY_SUFFIX",
    "CONVERSIONS_KEY",
    "CSV_NAME",
    "RECORDED_NAME",
    "UNITS_NAME",
    "Results",
    "format_rows",
    "read_binary_copy",
    "read_recorded",
    "read_results",
    "write_binary_copy",
    "write_recorded",
    "write_results",
]

CSV_NAME = "results.csv"
UNITS_NAME = "units.json"
#: the rows of an interrupted run as recorded (float64, exact), written instead of its CSV files
RECORDED_NAME = "rows.npz"
#: suffix of the binary copy of a CSV table (``exchange.csv`` -> ``exchange.npz``)
BINARY_SUFFIX = ".npz"
#: rows formatted per call: large enough that the per-call cost vanishes, small enough to bound memory
_BLOCK_ROWS = 4096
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


def format_rows(data: np.ndarray, style: str, newline: str = "\n") -> Iterator[str]:
    """The rows of a float table as CSV text, in blocks of up to ``_BLOCK_ROWS`` rows.

    Parameters
    ----------
    data : numpy.ndarray, shape (rows, columns)
        The values (float64).
    style : {"%.17g", "repr"}
        ``"%.17g"``: 17 significant digits as ``numpy.savetxt(fmt="%.17g")`` writes them (``0``,
        ``0.10000000000000001``, ``nan``); ``"repr"``: Python's shortest round-trip ``repr`` as
        ``csv.writer`` writes ``repr(float(v))`` (``0.0``, ``0.1``, ``nan``). Both read back exactly.
    newline : str
        Row terminator.

    Yields
    ------
    str
        Consecutive blocks of whole rows, each ending with ``newline``.

    Raises
    ------
    OrchestratorError
        Unknown ``style`` or a table that is not two-dimensional.
    """
    if style not in ("%.17g", "repr"):
        raise OrchestratorError(f"unknown number format {style!r}, expected '%.17g' or 'repr'")
    if data.ndim != 2:
        raise OrchestratorError(f"a table of rows must be two-dimensional, got shape {data.shape}")
    import numpy as np

    rows, cols = data.shape
    for start in range(0, rows, _BLOCK_ROWS):
        block = data[start : start + _BLOCK_ROWS]
        n = len(block)
        if not cols:  # rows without values: empty lines, as a %-format of no value made them
            yield newline * n
            continue
        # column by column: a column equal to one already formatted (a connected input is a copy of
        # its source output) and a constant one are formatted once. Same bit pattern, same text.
        bits = np.ascontiguousarray(block.T, dtype=np.float64).view(np.uint64)
        done: dict[bytes, list[str]] = {}
        texts: list[list[str]] = []
        for col in bits:
            key = col.tobytes()
            text = done.get(key)
            if text is None:
                values = col.view(np.float64).tolist()
                if (col == col[0]).all():
                    text = [_format_one(values[0], style)] * n
                elif style == "%.17g":
                    # one %-format over the whole column: the conversion savetxt's ``fmt % row`` made
                    text = ("\n".join(["%.17g"] * n) % tuple(values)).split("\n")
                else:
                    # repr of a list holds repr(float) of every value, separated by ", " (a float's
                    # repr holds no comma): the conversion csv.writer of repr(value) made
                    text = repr(values)[1:-1].split(", ")
                done[key] = text
            texts.append(text)
        yield newline.join(map(",".join, zip(*texts, strict=True))) + newline


def _format_one(value: float, style: str) -> str:
    return style % value if style == "%.17g" else repr(value)


def write_results(results: Results, directory: str | Path) -> Path:
    """Write ``results.csv`` and ``units.json`` into ``directory`` (created if needed).

    The CSV is byte-identical to ``numpy.savetxt(fmt="%.17g", delimiter=",", header=..., comments="")``
    of the same table (the writer before), written faster (:func:`format_rows`). The header is UTF-8,
    as :func:`read_results` reads it (savetxt wrote Latin-1: the same bytes for ASCII names).

    Returns
    -------
    Path
        The CSV file.
    """
    import numpy as np

    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    csv = directory / CSV_NAME
    data = np.asarray(results.data, dtype=float).reshape(-1, len(results.columns))
    with csv.open("w", encoding="utf-8", newline="") as fh:
        fh.write(",".join(results.columns) + "\n")
        for block in format_rows(data, "%.17g"):
            fh.write(block)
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
    import numpy as np

    path = Path(path)
    csv = path / CSV_NAME if path.is_dir() else path
    try:
        with csv.open(encoding="utf-8") as f:
            columns = tuple(f.readline().strip().split(","))
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", UserWarning)  # numpy's "input contained no data"
                data = np.loadtxt(f, delimiter=",", ndmin=2, dtype=float)
        if data.size == 0:
            data = np.empty((0, len(columns)))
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


def write_binary_copy(csv_path: str | Path, data: np.ndarray, csv_sha256: str) -> Path:
    """Write ``data`` beside ``csv_path`` as ``<stem>.npz``, tied to the CSV by its sha256.

    Parameters
    ----------
    csv_path : str or Path
        The CSV file ``data`` was written to.
    data : numpy.ndarray
        The table exactly as written (float64).
    csv_sha256 : str
        Hex sha256 of the CSV file's bytes.

    Returns
    -------
    Path
        The ``.npz`` file.
    """
    import numpy as np

    path = Path(csv_path).with_suffix(BINARY_SUFFIX)
    with path.open("wb") as fh:  # a file object: np.savez would otherwise append ".npz" itself
        np.savez(fh, data=np.asarray(data, dtype=np.float64), csv_sha256=np.array(csv_sha256))
    return path


def read_binary_copy(csv_path: str | Path) -> np.ndarray | None:
    """The table of the binary copy beside ``csv_path``, or None.

    None when there is no copy, it cannot be read, or the CSV's bytes are not the ones it was written
    for (edited, replaced, or written by another program): then the CSV must be parsed.
    """
    import numpy as np

    csv_path = Path(csv_path)
    path = csv_path.with_suffix(BINARY_SUFFIX)
    if not path.is_file():
        return None
    try:
        with np.load(path, allow_pickle=False) as archive:
            expected, data = str(archive["csv_sha256"]), archive["data"]
        actual = hashlib.sha256(csv_path.read_bytes()).hexdigest()
    except (OSError, ValueError, KeyError, EOFError):  # unreadable or foreign: parse the CSV
        return None
    if actual != expected or data.dtype != np.float64 or data.ndim != 2:
        return None
    return data


def write_recorded(results: Results, directory: str | Path) -> Path:
    """Write the rows of ``results`` as recorded into ``directory/rows.npz`` (fast; reads back exactly).

    What an interrupted run keeps: the float64 table with its column names, units and conversions.
    :func:`read_recorded` gives them back as :class:`Results`, from which :func:`write_results` writes
    the same ``results.csv`` the run would have written.

    Returns
    -------
    Path
        The ``.npz`` file.
    """
    import numpy as np

    path = Path(directory) / RECORDED_NAME
    header = {
        "columns": list(results.columns),
        "units": list(results.units),
        CONVERSIONS_KEY: list(results.conversions),
    }
    with path.open("wb") as fh:  # a file object: np.savez would otherwise append ".npz" itself
        np.savez(fh, data=np.asarray(results.data, dtype=np.float64), header=np.array(json.dumps(header)))
    return path


def read_recorded(directory: str | Path) -> Results:
    """The rows :func:`write_recorded` kept in ``directory`` (status ``"interrupted"``).

    Raises
    ------
    OrchestratorError
        There is no ``rows.npz`` or it cannot be read.
    """
    import numpy as np
    from softarm.orchestrator.errors import OrchestratorError

    path = Path(directory) / RECORDED_NAME
    try:
        with np.load(path, allow_pickle=False) as archive:
            data, header = archive["data"], json.loads(str(archive["header"]))
        columns, units = tuple(header["columns"]), tuple(header["units"])
    except (OSError, ValueError, KeyError, EOFError, TypeError) as exc:
        raise OrchestratorError(f"cannot read the kept rows from {path}: {exc}") from exc
    if data.dtype != np.float64 or data.ndim != 2 or data.shape[1] != len(columns):
        raise OrchestratorError(f"{path}: not a table of {len(columns)} float64 columns")
    conversions = tuple(header.get(CONVERSIONS_KEY, ()))
    return Results(columns, units, data, "interrupted", conversions=conversions)

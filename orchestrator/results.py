"""Recorded results: an in-memory table, and its files.

Files (one run per folder)::

    results.npz    every recorded value as float64, each distinct column once (:func:`write_columns`):
                   a column equal bit for bit to one before it (a connected input is a copy of its
                   source output) and a constant column are stored once; the column names, units and
                   conversions in its header. The default file.
    results.csv    (on request) header ``time,instance.var,...``; one row per recorded communication
                   point; each value in the shortest text that reads back as the same float64
    units.json     {"time": "s", "instance.var": "rad" or null, ...}; each column in its own variable's
                   unit: a source output in the source's unit, a converted input in the input's unit.
                   A run whose connections convert also has "conversions": {input column:
                   {"from": source column, "from_unit", "unit", "factor", "offset"}}: input = factor *
                   source + offset (a key without a dot, so never a column name)

A run that stopped early has fewer rows; writing it is the same call.

The writers (:func:`write_csv_table`) format blocks of rows with Arrow's C++ CSV writer (pyarrow),
each value in its shortest round-trip text (``0.1``, ``0``, ``-0``, ``1e+300``, ``nan``, ``inf``); a
column equal to one already formatted and a constant column are formatted once. Every float64 reads
back bit for bit (NaN as NaN); the readers parse with numpy's C parser.

Parsing text stays the slow part of reading (about 0.2 us per value, 0.2 s for a 40 s exchange.csv),
and formatting it the slow part of writing, so a run writes the binary columnar files by default and
the CSV text only on request. A CSV written with a binary copy beside it (:func:`write_binary_copy`,
the format of earlier runs' ``exchange.npz``: the same float64 table and the sha256 of the CSV's bytes)
is read from the copy only while the CSV still has exactly those bytes (:func:`read_binary_copy`), so
an edited or replaced CSV is always parsed, never shadowed.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import warnings
import zipfile
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from .errors import OrchestratorError
from .table import Results

if TYPE_CHECKING:
    import numpy as np
    import pyarrow as pa

__all__ = [
    "BINARY_SUFFIX",
    "COLUMNS_FORMAT",
    "CONVERSIONS_KEY",
    "CSV_NAME",
    "RECORDED_NAME",
    "RESULTS_NAME",
    "UNITS_NAME",
    "Results",
    "format_blocks",
    "read_binary_copy",
    "read_columns",
    "read_recorded",
    "read_results",
    "write_binary_copy",
    "write_columns",
    "write_csv_table",
    "write_recorded",
    "write_results",
]

CSV_NAME = "results.csv"
#: the default file of the recorded values (binary, columnar; :func:`write_columns`)
RESULTS_NAME = "results.npz"
#: the ``format`` entry of the header of a file of :func:`write_columns`
COLUMNS_FORMAT = "softarm-columns-1"
UNITS_NAME = "units.json"
#: the rows of an interrupted run as recorded (float64, exact), written instead of its CSV files
RECORDED_NAME = "rows.npz"
#: suffix of the binary copy of a CSV table (``exchange.csv`` -> ``exchange.npz``)
BINARY_SUFFIX = ".npz"
#: rows formatted per call: large enough that the per-call cost vanishes, small enough to bound memory
_BLOCK_ROWS = 4096
CONVERSIONS_KEY = "conversions"
#: the date of every member of a file of :func:`write_columns` (the zip format's earliest)
_MEMBER_DATE = (1980, 1, 1, 0, 0, 0)


def format_blocks(data: np.ndarray, newline: str = "\n") -> Iterator[bytes]:
    """The rows of a float table as CSV text (ASCII), in blocks of up to ``_BLOCK_ROWS`` rows.

    Each value is written in its shortest form that reads back as the same float64 (Arrow's C++
    float-to-text conversion, the shortest round trip of the double-conversion library): ``0``,
    ``-0``, ``0.1``, ``1.5``, ``100``, ``1e+300``, ``5e-324``, ``0.00001``, ``nan``, ``inf``, ``-inf``.
    Every finite value, ``-0.0`` and both infinities read back bit for bit with ``float``,
    ``numpy.loadtxt`` and :func:`read_results`; every NaN is written ``nan`` (its sign and payload
    are not kept).

    Parameters
    ----------
    data : numpy.ndarray, shape (rows, columns)
        The values (float64).
    newline : str
        Row terminator (``"\n"`` or ``"\r\n"``).

    Yields
    ------
    bytes
        Consecutive blocks of whole rows, each ending with ``newline``.

    Raises
    ------
    OrchestratorError
        A table that is not two-dimensional.
    """
    if data.ndim != 2:
        raise OrchestratorError(f"a table of rows must be two-dimensional, got shape {data.shape}")
    import numpy as np
    import pyarrow as pa
    import pyarrow.csv as pcsv

    rows, cols = data.shape
    options = pcsv.WriteOptions(
        include_header=False, batch_size=_BLOCK_ROWS, delimiter=",", eol=newline, quoting_style="none"
    )
    names = [f"c{j}" for j in range(cols)]
    for start in range(0, rows, _BLOCK_ROWS):
        block = np.ascontiguousarray(data[start : start + _BLOCK_ROWS].T, dtype=np.float64)
        n = block.shape[1]
        if not cols:  # rows without values: empty lines
            yield (newline * n).encode("ascii")
            continue
        # a column equal, bit for bit, to one before it (a connected input is a copy of its source
        # output) takes that one's text; a constant column is converted from its first value; the
        # other columns are converted in one call (one array of them all, one slice each)
        bits = block.view(np.uint64)
        constant = (bits == bits[:, :1]).all(axis=1)
        first: dict[bytes, int] = {}
        source = [first.setdefault(bits[j].tobytes(), j) for j in range(cols)]
        texts: dict[int, pa.Array] = {}
        varying = [j for j in range(cols) if source[j] == j and not constant[j]]
        if varying:
            converted = _to_text(np.ascontiguousarray(block[varying]).reshape(-1))
            texts.update((j, converted.slice(i * n, n)) for i, j in enumerate(varying))
        fixed = [j for j in range(cols) if source[j] == j and constant[j]]
        if fixed:
            converted = _to_text(np.ascontiguousarray(block[fixed, 0]))
            texts.update((j, pa.repeat(converted[i], n)) for i, j in enumerate(fixed))
        table = pa.Table.from_arrays([texts[source[j]] for j in range(cols)], names=names)
        sink = pa.BufferOutputStream()
        pcsv.write_csv(table, sink, options)  # the columns are text already: copied as they are
        yield sink.getvalue().to_pybytes()


def _to_text(values: np.ndarray) -> pa.Array:
    """Arrow's shortest round-trip text of each value of a contiguous float64 array (no copy of it;
    no nulls, so a NaN stays a value and is written ``nan``)."""
    import pyarrow as pa
    import pyarrow.compute as pc

    floats = pa.Array.from_buffers(pa.float64(), values.size, [None, pa.py_buffer(values)])
    return pc.cast(floats, pa.string())


def write_csv_table(
    path: str | Path, columns: Sequence[str], data: np.ndarray, newline: str = "\n", *, sha256: bool = False
) -> str | None:
    """Write a header line and the rows of ``data`` (:func:`format_blocks`) to ``path``, block by block.

    The header is the column names joined by ``,`` as they are (no quotes; UTF-8). At most one block
    of text is held in memory; a write cut short leaves the rows written so far.

    Parameters
    ----------
    path : str or Path
        The CSV file (created or replaced).
    columns : sequence of str
        Column names, one per column of ``data``.
    data : numpy.ndarray, shape (rows, len(columns))
        The values (float64).
    newline : str
        Row terminator, also of the header.
    sha256 : bool
        Hash the bytes as they are written (for a binary copy tied to them); hashing costs about a
        fifth of the formatting, so it is asked for only where needed.

    Returns
    -------
    str or None
        Hex sha256 of the bytes written (``sha256``), else None.

    Raises
    ------
    OrchestratorError
        ``data`` has not one column per name.
    """
    if data.ndim != 2 or data.shape[1] != len(columns):
        raise OrchestratorError(f"a table of {len(columns)} columns cannot hold values of shape {data.shape}")
    digest = hashlib.sha256() if sha256 else None
    with Path(path).open("wb") as fh:
        header = (",".join(columns) + newline).encode("utf-8")
        for chunk in itertools.chain((header,), format_blocks(data, newline)):
            fh.write(chunk)
            if digest is not None:
                digest.update(chunk)
    return None if digest is None else digest.hexdigest()


def write_columns(
    path: str | Path, columns: Sequence[str], data: np.ndarray, header: dict[str, Any] | None = None
) -> Path:
    """Write a float64 table as a binary columnar file (``.npz``, uncompressed), each distinct column once.

    A column equal, bit for bit, to one before it is stored as a reference to that one, a constant
    column as its one value; every other column as its float64 values. :func:`read_columns` gives back
    the same table, every value (NaN payloads and signed zeros included) with the same bits.

    Members of the archive (``numpy.load`` reads them): ``values``, shape (distinct columns, rows);
    ``constants``, shape (constant columns,); ``layout``, one int64 per column: ``i >= 0`` is row ``i``
    of ``values``, ``i < 0`` is ``constants[-1 - i]``; ``header``, a JSON text with ``format``
    (:data:`COLUMNS_FORMAT`), ``columns`` (the names), ``rows`` and the entries of ``header``.

    Parameters
    ----------
    path : str or Path
        The file (created or replaced; the name is kept as given).
    columns : sequence of str
        Column names, one per column of ``data``.
    data : numpy.ndarray, shape (rows, len(columns))
        The values (float64).
    header : dict, optional
        More JSON entries of the header (e.g. ``units``), besides ``format``, ``columns`` and ``rows``.

    Returns
    -------
    Path
        The file.

    Raises
    ------
    OrchestratorError
        ``data`` has not one column per name.
    """
    import numpy as np

    data = np.asarray(data, dtype=np.float64)
    if data.ndim != 2 or data.shape[1] != len(columns):
        raise OrchestratorError(f"a table of {len(columns)} columns cannot hold values of shape {data.shape}")
    rows = data.shape[0]
    bits = np.ascontiguousarray(data.T).view(np.uint64)  # one row per column, compared by their bits
    constant = (bits == bits[:, :1]).all(axis=1) if rows else np.ones(len(columns), dtype=bool)
    layout = np.empty(len(columns), dtype=np.int64)
    # a column is looked up by a fingerprint (constant: its value's bits; else the sum of its bits,
    # wrapping) and taken as a copy only when equal bit for bit to the stored one
    fingerprints = bits.sum(axis=1, dtype=np.uint64)
    seen: dict[tuple[bool, int], list[int]] = {}
    varying: list[int] = []
    constants: list[int] = []
    for j in range(len(columns)):
        is_constant = bool(constant[j] and rows)
        key = (is_constant, int(bits[j, 0]) if is_constant else int(fingerprints[j]))
        stored = constants if is_constant else varying
        match = next(
            (i for i in seen.get(key, ()) if is_constant or np.array_equal(bits[stored[i]], bits[j])), None
        )
        if match is None:
            match = len(stored)
            stored.append(j)
            seen.setdefault(key, []).append(match)
        layout[j] = -1 - match if is_constant else match
    entries = {"format": COLUMNS_FORMAT, "columns": list(columns), "rows": rows, **(header or {})}
    arrays = {
        "values": bits[varying].view(np.float64),
        "constants": data[0, constants] if rows else np.empty(0),
        "layout": layout,
        "header": np.array(json.dumps(entries)),
    }
    path = Path(path)
    # numpy.savez's format, with a fixed date on each member: the same table gives the same bytes
    with zipfile.ZipFile(path, "w", compression=zipfile.ZIP_STORED, allowZip64=True) as archive:
        for name, array in arrays.items():
            member = zipfile.ZipInfo(f"{name}.npy", date_time=_MEMBER_DATE)
            with archive.open(member, "w", force_zip64=True) as fh:
                np.lib.format.write_array(fh, array, allow_pickle=False)
    return path


def read_columns(path: str | Path) -> tuple[tuple[str, ...], np.ndarray, dict[str, Any]]:
    """The table of a file :func:`write_columns` wrote: column names, float64 data (rows, columns) and
    the header's entries.

    Raises
    ------
    OrchestratorError
        The file cannot be read or is not such a file.
    """
    import numpy as np

    path = Path(path)
    try:
        with np.load(path, allow_pickle=False) as archive:
            header = json.loads(str(archive["header"]))
            values, constants, layout = archive["values"], archive["constants"], archive["layout"]
        columns, rows = tuple(header["columns"]), int(header["rows"])
        if header.get("format") != COLUMNS_FORMAT:
            raise ValueError(f"format {header.get('format')!r}, expected {COLUMNS_FORMAT!r}")
    except (OSError, ValueError, KeyError, EOFError, TypeError, zipfile.BadZipFile) as exc:
        raise OrchestratorError(f"cannot read the table in {path}: {exc}") from exc
    if layout.shape != (len(columns),) or values.dtype != np.float64 or values.shape[1:] != (rows,):
        raise OrchestratorError(f"{path}: not a table of {len(columns)} float64 columns of {rows} rows")
    data = np.empty((rows, len(columns)))
    stored = layout >= 0
    data[:, stored] = values[layout[stored]].T
    if rows:
        data[:, ~stored] = constants[-1 - layout[~stored]]
    return columns, data, header


def write_results(results: Results, directory: str | Path, *, binary: bool = True, csv: bool = False) -> Path:
    """Write ``results.npz`` (``binary``), ``results.csv`` (``csv``) and ``units.json`` into ``directory``
    (created if needed).

    ``results.npz`` (:func:`write_columns`): every value once, its header holding the column names,
    units and conversions. The CSV (:func:`write_csv_table`): the header line ``time,instance.var,...``,
    then one row per recorded communication point, every value in the shortest text that reads back as
    the same float64 (:func:`format_blocks`), ``\n`` row ends.

    Returns
    -------
    Path
        The first file written: ``results.npz``, or the CSV without ``binary``.

    Raises
    ------
    OrchestratorError
        Neither ``binary`` nor ``csv``.
    """
    import numpy as np

    if not (binary or csv):
        raise OrchestratorError("write_results needs binary=True or csv=True: nothing would be written")
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    data = np.asarray(results.data, dtype=float).reshape(-1, len(results.columns))
    conversions = {c["input"]: {k: v for k, v in c.items() if k != "input"} for c in results.conversions}
    written = []
    if binary:
        header = {"units": list(results.units), CONVERSIONS_KEY: conversions}
        written.append(write_columns(directory / RESULTS_NAME, results.columns, data, header))
    if csv:
        write_csv_table(directory / CSV_NAME, results.columns, data)
        written.append(directory / CSV_NAME)
    units: dict[str, Any] = dict(zip(results.columns, results.units, strict=True))
    if conversions:
        units[CONVERSIONS_KEY] = conversions
    (directory / UNITS_NAME).write_text(json.dumps(units, indent=1) + "\n", encoding="utf-8")
    return written[0]


def read_results(path: str | Path) -> Results:
    """Read results written by :func:`write_results` (``path``: the folder, ``results.npz`` or a CSV).

    A folder is read from its ``results.npz``, or from its ``results.csv`` when it has no
    ``results.npz`` (folders of earlier runs). A CSV's units come from ``units.json`` beside it when
    present, else they are None.
    """
    import numpy as np

    path = Path(path)
    binary = path / RESULTS_NAME if path.is_dir() else path
    if binary.suffix == BINARY_SUFFIX and (binary.is_file() or not path.is_dir()):
        columns, data, header = read_columns(binary)
        units = tuple(header.get("units") or (None,) * len(columns))
        conversions = tuple({"input": k, **v} for k, v in (header.get(CONVERSIONS_KEY) or {}).items())
        return Results(columns, units, data, conversions=conversions)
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
    except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile):  # unreadable, foreign: parse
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

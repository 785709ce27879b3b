"""The writers of results.npz, exchange.npz and their CSV text (results.csv, exchange.csv): every
float64 reads back exactly, in the same layout.

The binary columnar files (:func:`write_columns`) keep every value's bits, NaN payloads and signed
zeros included, with copied and constant columns stored once.

Each value is written in its shortest round-trip text (Arrow's C++ CSV writer). What must hold:
every finite value, -0.0 and both infinities read back bit for bit (``view(np.int64)``, so that
-0.0 is told from 0.0) through :func:`read_results`, the exchange reader, ``numpy.loadtxt`` and
``float``; NaN reads back as NaN (text keeps no sign or payload); the header is the column names
joined by commas, unquoted; rows end with LF (``results.csv``) or CRLF (``exchange.csv``). Checked on
random bit patterns (every exponent, subnormals, NaN payloads), awkward values, copied and constant
columns across block boundaries, and the default study run through the FMUs.
"""

from __future__ import annotations

import hashlib
from pathlib import Path

import numpy as np
import pytest
from softarm.orchestrator.errors import OrchestratorError
from softarm.orchestrator.results import (
    _BLOCK_ROWS,
    CSV_NAME,
    RESULTS_NAME,
    Results,
    format_blocks,
    read_binary_copy,
    read_columns,
    read_results,
    write_columns,
    write_csv_table,
    write_results,
)
from softarm.orchestrator.study.acceptance import AcceptanceError, load_exchange, load_exchange_csv
from softarm.orchestrator.study.direct import EXCHANGE_COLUMNS, write_exchange_csv
from softarm.orchestrator.study.runs import (
    COMPANION_DIR,
    EXCHANGE_CSV_NAME,
    EXCHANGE_NAME,
    exchange_from_results,
    load_scenario,
)


def _bits(a: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(a, dtype=np.float64).view(np.int64)


AWKWARD = np.array(
    [
        0.0, -0.0, 1.0, -1.0, 0.1, 1 / 3, 2.5, 100.0, 1e-3, 1e-4, 1e-5, 0.00012345678901234567,
        1e15, 1e16, 1e17, 9007199254740993.0, 123456789012345678.0, 1e22, 1e300, -1e-300,
        5e-324, 2.2250738585072014e-308, 1.7976931348623157e308, 6e5, 1.3397110000000001,
        np.nextafter(1.0, 2.0), np.nextafter(1.0, 0.0), 40.0, 39.999, 3.0000000000000004,
    ]
)  # fmt: skip


def _table(rows: int, cols: int, seed: int) -> np.ndarray:
    """Rows spanning many decades and signs, with every awkward value somewhere, time in column 0."""
    rng = np.random.default_rng(seed)
    data = rng.standard_normal((rows, cols)) * 10.0 ** rng.integers(-12, 12, (rows, cols))
    data[:, 0] = np.arange(rows) * 1e-3
    flat = data.reshape(-1)
    where = np.arange(1, flat.size, 7)[: AWKWARD.size]
    flat[where] = AWKWARD[: where.size]
    return data


def _assert_reads_back(back: np.ndarray, data: np.ndarray) -> None:
    """Exact (no tolerance: the format's promise): the same bits for every value but NaN, NaN as NaN."""
    assert back.shape == data.shape
    nan = np.isnan(data)
    assert np.array_equal(np.isnan(back), nan)  # NaN keeps no sign or payload in text
    assert np.array_equal(_bits(back)[~nan], _bits(data)[~nan])  # -0.0, subnormals, +-inf included


def _random_bits(rows: int, cols: int, seed: int) -> np.ndarray:
    """Random float64 bit patterns (every exponent, subnormals, NaN payloads, infinities rarely), with
    ordinary magnitudes in every third row and every awkward value somewhere."""
    rng = np.random.default_rng(seed)
    data = rng.integers(0, 2**64, size=(rows, cols), dtype=np.uint64).view(np.float64)
    data[::3] = rng.standard_normal((len(data[::3]), cols)) * 10.0 ** rng.integers(
        -8, 8, (len(data[::3]), cols)
    )
    flat = data.reshape(-1)
    where = np.arange(1, flat.size, 7)[: AWKWARD.size + 4]
    flat[where] = np.concatenate([AWKWARD, [np.nan, -np.nan, np.inf, -np.inf]])[: where.size]
    return data


def _parse_each(path: Path, newline: str) -> np.ndarray:
    """The body of a CSV file parsed value by value with Python's ``float``."""
    lines = path.read_bytes().decode("ascii").split(newline)
    assert lines[-1] == ""  # the last row ends with the newline too
    return np.array([[float(v) for v in line.split(",")] for line in lines[1:-1]], dtype=np.float64)


# rows: none, one, across the block boundary of format_blocks and more than two blocks
@pytest.mark.parametrize("rows", [0, 1, 2, _BLOCK_ROWS - 1, _BLOCK_ROWS, _BLOCK_ROWS + 1, 9000])
def test_results_csv_reads_back_exactly_with_its_header(tmp_path: Path, rows: int) -> None:
    columns = ("time", "plant.q1", "plant.q2", "controller.P1a", "controller.n_saturated")
    data = _random_bits(rows, len(columns), seed=rows)
    results = Results(columns, ("s", "rad", "rad", "Pa", None), data)
    write_results(results, tmp_path / "run", binary=False, csv=True)
    csv_path = tmp_path / "run" / CSV_NAME
    assert not (tmp_path / "run" / RESULTS_NAME).exists()
    raw = csv_path.read_bytes()
    assert raw.startswith(b"time,plant.q1,plant.q2,controller.P1a,controller.n_saturated\n")
    assert b"\r" not in raw and b'"' not in raw and raw.count(b"\n") == rows + 1
    back = read_results(tmp_path / "run")
    assert back.columns == columns and back.units == ("s", "rad", "rad", "Pa", None)
    _assert_reads_back(back.data, data)
    if rows:  # numpy warns on a file without rows
        _assert_reads_back(np.loadtxt(csv_path, delimiter=",", skiprows=1, ndmin=2), data)
        _assert_reads_back(_parse_each(csv_path, "\n"), data)


@pytest.mark.parametrize("rows", [1, 2, _BLOCK_ROWS, _BLOCK_ROWS + 1, 9000])
def test_exchange_csv_reads_back_exactly_with_its_header(tmp_path: Path, rows: int) -> None:
    data = _random_bits(rows, len(EXCHANGE_COLUMNS), seed=100 + rows)
    path = write_exchange_csv(tmp_path / "exchange.csv", data)
    raw = path.read_bytes()
    assert raw.startswith((",".join(EXCHANGE_COLUMNS) + "\r\n").encode())
    assert b'"' not in raw and raw.count(b"\r\n") == raw.count(b"\n") == rows + 1
    _assert_reads_back(np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2), data)
    _assert_reads_back(_parse_each(path, "\r\n"), data)
    copy = read_binary_copy(path)  # tied to exactly these bytes
    assert copy is not None and np.array_equal(_bits(copy), _bits(data))
    # the exchange reader refuses non-finite values: a finite table through its text parser
    finite = np.where(np.isfinite(data), data, 0.5)
    path = write_exchange_csv(tmp_path / "finite.csv", finite)
    (tmp_path / "finite.npz").unlink()
    assert np.array_equal(_bits(load_exchange_csv(path)), _bits(finite))


def test_values_are_written_in_their_shortest_round_trip_text(tmp_path: Path) -> None:
    """The documented forms (docs: result files), and the digits of Python's ``repr`` for random values:
    the same shortest digits, so no value is written with more digits than it needs."""
    values = [0.0, -0.0, 0.1, 1.5, 100.0, 1e300, 5e-324, 1e-5, np.nan, np.inf, -np.inf, 1 / 3, 40.0, 1e16]
    text = b"".join(format_blocks(np.array([values]))).decode()
    assert text.split(",") == [
        "0", "-0", "0.1", "1.5", "100", "1e+300", "5e-324", "0.00001", "nan", "inf", "-inf",
        "0.3333333333333333", "40", "1e+16\n",
    ]  # fmt: skip
    rng = np.random.default_rng(7)
    data = rng.integers(0, 2**64, size=(3000, 7), dtype=np.uint64).view(np.float64)
    data = np.where(np.isfinite(data), data, 1.0)
    tokens = b"".join(format_blocks(data)).decode().split()
    for token, value in zip(
        (t for line in tokens for t in line.split(",")), data.reshape(-1).tolist(), strict=True
    ):
        assert float(token) == value
        digits = token.split("e")[0].lstrip("-").replace(".", "").strip("0")
        assert digits == repr(value).split("e")[0].lstrip("-").replace(".", "").strip("0"), (token, value)


def test_write_csv_table_returns_the_sha256_of_its_bytes_on_request(tmp_path: Path) -> None:
    data = _random_bits(_BLOCK_ROWS + 3, 4, seed=5)
    digest = write_csv_table(tmp_path / "a.csv", ("a", "b", "c", "d"), data, "\r\n", sha256=True)
    assert digest == hashlib.sha256((tmp_path / "a.csv").read_bytes()).hexdigest()
    assert write_csv_table(tmp_path / "b.csv", ("a", "b", "c", "d"), data, "\r\n") is None
    assert (tmp_path / "b.csv").read_bytes() == (tmp_path / "a.csv").read_bytes()


def test_format_blocks_streams_blocks_of_whole_rows() -> None:
    """Bounded memory: the text comes block by block, each of at most _BLOCK_ROWS whole rows."""
    data = _random_bits(2 * _BLOCK_ROWS + 5, 3, seed=9)
    blocks = format_blocks(data, "\r\n")
    first = next(blocks)  # a generator: the first block exists before the others are formatted
    rest = list(blocks)
    assert [b.count(b"\r\n") for b in (first, *rest)] == [_BLOCK_ROWS, _BLOCK_ROWS, 5]
    assert all(b.endswith(b"\r\n") for b in (first, *rest))


def _repeating_table(rows: int, seed: int) -> np.ndarray:
    """Columns the writers format once: copies of another column, constant ones (0.0, -0.0, NaN, inf),
    one constant in its first block only, one that differs from another by the sign of its zeros, and
    zeros of both signs."""
    data = _random_bits(rows, 13, seed)
    data[:, 2] = data[:, 1]  # a connected input: the same values as its source
    data[:, 3] = 0.0
    data[:, 4] = -0.0  # the same value as column 3, not the same bits: written "-0"
    data[:, 5] = np.nan
    data[:, 6] = -np.inf
    data[:, 7] = 0.1
    data[:, 8] = 0.1
    data[_BLOCK_ROWS:, 8] = 0.2  # constant in the first block of rows, not in the second
    data[:, 9] = np.where(np.arange(rows) % 2, 0.0, 1.5)  # few distinct values
    data[:, 10] = np.where(np.arange(rows) % 2, -0.0, 1.5)  # column 9 with -0.0 for 0.0
    data[:, 11] = data[:, 0]
    data[:, 12] = np.where(np.arange(rows) % 2, -0.0, 0.0)  # equal values, not equal bits: not constant
    return data


@pytest.mark.parametrize("rows", [1, 2, _BLOCK_ROWS, _BLOCK_ROWS + 1, 9000])
def test_repeated_and_constant_columns_read_back_exactly(tmp_path: Path, rows: int) -> None:
    data = _repeating_table(rows, seed=200 + rows)
    columns = ("time", *(f"x.c{j}" for j in range(1, data.shape[1])))
    write_results(Results(columns, (None,) * len(columns), data), tmp_path / "run")
    _assert_reads_back(read_results(tmp_path / "run").data, data)
    exchange = np.tile(data, 2)[:, : len(EXCHANGE_COLUMNS)]
    path = write_exchange_csv(tmp_path / "exchange.csv", exchange)
    _assert_reads_back(np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2), exchange)
    first = path.read_text().splitlines()[1].split(",")
    assert first[3:7] == ["0", "-0", "nan", "-inf"]


def test_exchange_csv_of_no_rows_is_the_header_alone(tmp_path: Path) -> None:
    write_exchange_csv(tmp_path / "new.csv", np.empty((0, len(EXCHANGE_COLUMNS))))
    assert (tmp_path / "new.csv").read_bytes() == (",".join(EXCHANGE_COLUMNS) + "\r\n").encode()
    with pytest.raises(AcceptanceError, match="no data rows"):
        load_exchange_csv(tmp_path / "new.csv")


def test_non_finite_exchange_values_are_written_and_refused_on_reading(tmp_path: Path) -> None:
    data = _random_bits(3, len(EXCHANGE_COLUMNS), seed=7)
    data = np.where(np.isfinite(data), data, 0.0)
    data[1, 2:5] = (np.nan, np.inf, -np.inf)
    path = write_exchange_csv(tmp_path / "new.csv", data)
    assert path.read_text().splitlines()[2].split(",")[2:5] == ["nan", "inf", "-inf"]
    with pytest.raises(AcceptanceError, match="non-finite values"):
        load_exchange_csv(path)
    (tmp_path / "new.npz").unlink()  # the text parser refuses them as well
    with pytest.raises(AcceptanceError, match="non-finite values"):
        load_exchange_csv(path)


def test_the_writers_refuse_a_flat_array_and_a_wrong_column_count(tmp_path: Path) -> None:
    with pytest.raises(OrchestratorError, match=r"two-dimensional, got shape \(3,\)"):
        next(format_blocks(np.zeros(3)))
    with pytest.raises(OrchestratorError, match=r"a table of 2 columns cannot hold values of shape \(1, 3\)"):
        write_csv_table(tmp_path / "x.csv", ("a", "b"), np.zeros((1, 3)))
    assert not (tmp_path / "x.csv").exists()


def test_exchange_reader_takes_other_layouts_and_names_a_bad_line(tmp_path: Path) -> None:
    """Files not in softarm's plain layout go through the row-by-row parser, with its errors."""
    data = _table(4, len(EXCHANGE_COLUMNS), seed=3)
    header = ",".join(("extra", *reversed(EXCHANGE_COLUMNS)))
    lines = [",".join([repr(9.5), *(repr(v) for v in reversed(row))]) for row in data.tolist()]
    path = tmp_path / "reordered.csv"
    path.write_text("\n".join([header, *lines]) + "\n")  # columns in another order, one more, LF ends
    assert np.array_equal(_bits(load_exchange_csv(path)), _bits(data))
    quoted = tmp_path / "quoted.csv"  # quoted fields, as a spreadsheet may save them
    quoted.write_text("\n".join([header, *(",".join(f'"{f}"' for f in ln.split(",")) for ln in lines)]))
    assert np.array_equal(_bits(load_exchange_csv(quoted)), _bits(data))
    extra = tmp_path / "extra.csv"  # a column softarm does not read may hold anything
    extra.write_text("\n".join([header, *(ln.replace(repr(9.5), "n/a", 1) for ln in lines)]) + "\n")
    assert np.array_equal(_bits(load_exchange_csv(extra)), _bits(data))
    short = tmp_path / "short.csv"
    short.write_text("\n".join([header, *lines[:2], lines[2].rsplit(",", 1)[0], lines[3]]) + "\n")
    with pytest.raises(AcceptanceError, match=r"short.csv:4: non-numeric or short row"):
        load_exchange_csv(short)
    text = tmp_path / "text.csv"
    text.write_text("\n".join([header, lines[0], lines[1].rsplit(",", 1)[0] + ",abc"]) + "\n")
    with pytest.raises(AcceptanceError, match=r"text.csv:3: non-numeric or short row"):
        load_exchange_csv(text)


# ------------------------------------------------------------------ the default study through the FMUs
@pytest.fixture(scope="module")
def default_study(
    tmp_path_factory: pytest.TempPathFactory, plant_fmu: Path, controller_fmu: Path, write_study
):
    """Runs A and B of the default study (40 s each) through the FMUs, written as ``softarm run`` writes
    them; each with the rows the master returns for it in this process (the same deterministic run)."""
    from types import SimpleNamespace

    from softarm.orchestrator.master import simulate

    out = tmp_path_factory.mktemp("writers") / "run"
    study = [
        (name, *load_scenario(name, plant_fmu.parent), rel)
        for name, rel in (("default", ""), ("constant-stiffness", COMPANION_DIR))
    ]
    status, lines = write_study(out, [(system, label, rel) for _, system, label, rel in study], csv=True)
    assert status == 0, lines
    runs = {}
    for name, system, _, rel in study:
        results = simulate(system)
        runs[name] = (system, SimpleNamespace(directory=out / rel, results=results))
    return runs


@pytest.mark.slow
@pytest.mark.parametrize("scenario", ["default", "constant-stiffness"])
def test_default_study_files_read_back_exactly(default_study, scenario: str) -> None:
    system, outcome = default_study[scenario]
    results = outcome.results
    assert results.data.shape == (40001, len(results.columns))
    csv_path = outcome.directory / CSV_NAME
    assert csv_path.read_text().splitlines()[0] == ",".join(results.columns)
    back = read_results(outcome.directory)  # results.npz
    assert back.columns == results.columns and back.units == results.units
    assert np.array_equal(_bits(back.data), _bits(results.data))  # exact: the format's promise
    assert np.array_equal(_bits(read_results(csv_path).data), _bits(results.data))
    assert np.array_equal(_bits(np.loadtxt(csv_path, delimiter=",", skiprows=1)), _bits(results.data))
    exchange = exchange_from_results(results, system)
    binary = outcome.directory / EXCHANGE_NAME  # what verify and plot read
    assert np.array_equal(_bits(load_exchange(binary)), _bits(exchange))
    exchange_path = outcome.directory / EXCHANGE_CSV_NAME
    assert exchange_path.read_bytes().startswith((",".join(EXCHANGE_COLUMNS) + "\r\n").encode())
    parsed = np.loadtxt(exchange_path, delimiter=",", skiprows=1)  # the text
    assert np.array_equal(_bits(parsed), _bits(exchange))
    assert np.array_equal(_bits(load_exchange_csv(exchange_path)), _bits(exchange))
    # every value once: results.npz stores each distinct column once, so it is smaller than the table
    distinct = {_bits(results.data)[:, j].tobytes() for j in range(results.data.shape[1])}
    assert (outcome.directory / RESULTS_NAME).stat().st_size < 8 * len(results) * (len(distinct) + 1)


# ------------------------------------------------------------------ the binary copy beside exchange.csv
def test_binary_copy_is_used_only_while_the_csv_is_unchanged(tmp_path: Path) -> None:
    data = _table(50, len(EXCHANGE_COLUMNS), seed=11)
    path = write_exchange_csv(tmp_path / "exchange.csv", data)
    copy = read_binary_copy(path)
    assert copy is not None and np.array_equal(_bits(copy), _bits(data))
    from_copy = load_exchange_csv(path)
    (tmp_path / "exchange.npz").unlink()
    assert np.array_equal(_bits(from_copy), _bits(load_exchange_csv(path)))  # parsed: the same bits
    write_exchange_csv(path, data)
    edited = data.copy()
    edited[3, 1] = 0.5
    lines = path.read_text().splitlines()  # one value edited by hand: the copy no longer applies
    lines[4] = ",".join([lines[4].split(",")[0], "0.5", *lines[4].split(",")[2:]])
    path.write_text("\r\n".join(lines) + "\r\n")
    assert read_binary_copy(path) is None
    assert np.array_equal(_bits(load_exchange_csv(path)), _bits(edited))


def test_a_damaged_or_foreign_binary_copy_is_ignored(tmp_path: Path) -> None:
    data = _table(20, len(EXCHANGE_COLUMNS), seed=12)
    path = write_exchange_csv(tmp_path / "exchange.csv", data)
    (tmp_path / "exchange.npz").write_bytes(b"not a zip archive")
    assert read_binary_copy(path) is None
    assert np.array_equal(_bits(load_exchange_csv(path)), _bits(data))
    np.savez(tmp_path / "exchange.npz", data=data[:, :5])  # another program's file: no checksum
    assert read_binary_copy(path) is None
    assert np.array_equal(_bits(load_exchange_csv(path)), _bits(data))


def test_binary_copy_keeps_the_readers_checks(tmp_path: Path) -> None:
    data = _table(5, len(EXCHANGE_COLUMNS), seed=13)
    data[2, 3] = np.inf
    path = write_exchange_csv(tmp_path / "exchange.csv", data)
    assert read_binary_copy(path) is not None
    with pytest.raises(AcceptanceError, match="non-finite values"):
        load_exchange_csv(path)


# ------------------------------------------------------------------ the binary columnar files
@pytest.mark.parametrize("rows", [0, 1, 2, 1000])
def test_columns_file_reads_back_every_bit(tmp_path: Path, rows: int) -> None:
    """Random bit patterns (NaN payloads, signed zeros, subnormals), copied and constant columns."""
    data = _random_bits(rows, 7, seed=rows + 100)
    if rows:
        data[:, 3] = data[:, 1]  # a copy
        data[:, 4] = data[0, 2]  # a constant (any bit pattern, a NaN payload too)
        data[:, 5] = data[:, 4]  # a copy of a constant
        data[:, 6] = -0.0
    columns = tuple(f"c{j}" for j in range(7))
    path = write_columns(tmp_path / "t.npz", columns, data, {"units": ["s"] * 7})
    back_columns, back, header = read_columns(path)
    assert back_columns == columns and header["units"] == ["s"] * 7 and header["rows"] == rows
    assert back.shape == data.shape and np.array_equal(_bits(back), _bits(data))  # identity
    with np.load(path) as archive:  # each distinct column once
        stored = archive["values"].shape[0] + archive["constants"].shape[0]
    # without rows every column is the same empty column, stored once
    assert stored == (len({_bits(data)[:, j].tobytes() for j in range(7)}) if rows else 1)


def test_results_npz_is_the_default_and_reads_back_with_units(tmp_path: Path) -> None:
    columns = ("time", "plant.q1", "controller.q1")
    data = _random_bits(300, 3, seed=5)
    data[:, 2] = data[:, 1]
    conversions = ({"input": "controller.q1", "from": "plant.q1", "factor": 1.0, "offset": 0.0},)
    write_results(Results(columns, ("s", "rad", None), data, conversions=conversions), tmp_path)
    assert (tmp_path / RESULTS_NAME).is_file() and not (tmp_path / CSV_NAME).exists()
    back = read_results(tmp_path)
    assert back.columns == columns and back.units == ("s", "rad", None)
    assert back.conversions == conversions
    assert np.array_equal(_bits(back.data), _bits(data))


def test_a_damaged_columns_file_is_an_error_naming_it(tmp_path: Path) -> None:
    path = tmp_path / "results.npz"
    path.write_bytes(b"PK\x03\x04 not a zip")
    with pytest.raises(OrchestratorError, match=r"results\.npz"):
        read_columns(path)
    exchange = tmp_path / "exchange.npz"
    exchange.write_bytes(b"x")
    with pytest.raises(AcceptanceError, match=r"exchange\.npz"):
        load_exchange(exchange)


def test_an_earlier_runs_exchange_files_are_still_read(tmp_path: Path) -> None:
    """A folder of an earlier softarm: exchange.csv with its binary copy exchange.npz (the CSV's sha256)."""
    data = _table(30, len(EXCHANGE_COLUMNS), seed=21)
    csv_path = write_exchange_csv(tmp_path / "exchange.csv", data)  # the earlier layout: CSV + copy
    with np.load(tmp_path / "exchange.npz") as archive:
        assert "csv_sha256" in archive.files
    assert np.array_equal(_bits(load_exchange(tmp_path / "exchange.npz")), _bits(data))
    assert np.array_equal(_bits(load_exchange(csv_path)), _bits(data))

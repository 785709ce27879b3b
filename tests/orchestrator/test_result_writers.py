"""The fast writers of results.csv and exchange.csv write the same bytes as the writers they replace.

Reference: the writers of main at 20010ed, kept below verbatim in behaviour (``_savetxt_results``,
``_csv_writer_exchange``). A reference implementation rather than a stored digest of a run, so that the
check keeps holding when the models or the recorded variables change: it compares the formatting of the
same values, on hand-made tables with the awkward values and on the default study run through the FMUs.
Read-back is checked bit for bit (``view(np.int64)``, so that -0.0 is told from 0.0), from the CSV and
from the binary copy ``exchange.npz`` beside it.
"""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
import pytest
from softarm.orchestrator.errors import OrchestratorError
from softarm.orchestrator.results import (
    CSV_NAME,
    Results,
    format_rows,
    read_binary_copy,
    read_results,
    write_results,
)
from softarm.orchestrator.study.acceptance import AcceptanceError, load_exchange_csv
from softarm.orchestrator.study.direct import EXCHANGE_COLUMNS, write_exchange_csv
from softarm.orchestrator.study.runs import (
    COMPANION_DIR,
    EXCHANGE_NAME,
    exchange_from_results,
    load_scenario,
)


# ------------------------------------------------------------------ the writers of main 20010ed
def _savetxt_results(data: np.ndarray, columns: tuple[str, ...], path: Path) -> None:
    """results.csv as orchestrator.results.write_results wrote it at 20010ed."""
    np.savetxt(
        path,
        data.reshape(-1, len(columns)),
        fmt="%.17g",
        delimiter=",",
        header=",".join(columns),
        comments="",
    )


def _csv_writer_exchange(data: np.ndarray, path: Path) -> None:
    """exchange.csv as orchestrator.study.direct.write_exchange_csv wrote it at 20010ed."""
    with path.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(EXCHANGE_COLUMNS)
        w.writerows([repr(float(v)) for v in row] for row in data)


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


# rows: none, one, across the block boundary of format_rows (4096) and more than two blocks
@pytest.mark.parametrize("rows", [0, 1, 2, 4095, 4096, 4097, 9000])
def test_results_csv_equals_savetxt_bytes(tmp_path: Path, rows: int) -> None:
    columns = ("time", "plant.q1", "plant.q2", "controller.P1a", "controller.n_saturated")
    data = _table(rows, len(columns), seed=rows)
    if rows:
        data[-1, 1:] = (np.nan, np.inf, -np.inf, -0.0)
    csv_path = write_results(Results(columns, ("s", "rad", "rad", "Pa", None), data), tmp_path / "new")
    _savetxt_results(data, columns, tmp_path / "old.csv")
    assert csv_path.read_bytes() == (tmp_path / "old.csv").read_bytes()
    back = read_results(tmp_path / "new")
    assert back.data.shape == (rows, len(columns))
    finite = np.isfinite(data)
    assert np.array_equal(_bits(back.data)[finite], _bits(data)[finite])  # exact, -0.0 included
    assert np.array_equal(np.isnan(back.data), np.isnan(data))  # NaN keeps no sign in text
    assert np.array_equal(back.data[~np.isnan(data)], data[~np.isnan(data)])  # inf and -inf


@pytest.mark.parametrize("rows", [1, 2, 4096, 4097, 9000])
def test_exchange_csv_equals_csv_writer_bytes(tmp_path: Path, rows: int) -> None:
    data = _table(rows, len(EXCHANGE_COLUMNS), seed=100 + rows)
    write_exchange_csv(tmp_path / "new.csv", data)
    _csv_writer_exchange(data, tmp_path / "old.csv")
    assert (tmp_path / "new.csv").read_bytes() == (tmp_path / "old.csv").read_bytes()
    assert np.array_equal(_bits(load_exchange_csv(tmp_path / "new.csv")), _bits(data))


def _repeating_table(rows: int, seed: int) -> np.ndarray:
    """Columns the writers format once: copies of another column, constant ones (0.0, -0.0, NaN, inf),
    one constant in its first block only, and one that differs from another by the sign of its zeros."""
    data = _table(rows, 12, seed)
    data[:, 2] = data[:, 1]  # a connected input: the same values as its source
    data[:, 3] = 0.0
    data[:, 4] = -0.0  # the same value as column 3, not the same bits: written "-0" / "-0.0"
    data[:, 5] = np.nan
    data[:, 6] = -np.inf
    data[:, 7] = 0.1
    data[:, 8] = 0.1
    data[4096:, 8] = 0.2  # constant in the first block of rows, not in the second
    data[:, 9] = np.where(np.arange(rows) % 2, 0.0, 1.5)  # few distinct values
    data[:, 10] = np.where(np.arange(rows) % 2, -0.0, 1.5)  # column 9 with -0.0 for 0.0
    data[:, 11] = data[:, 0]
    return data


@pytest.mark.parametrize("rows", [1, 2, 4096, 4097, 9000])
def test_repeated_and_constant_columns_are_written_like_before(tmp_path: Path, rows: int) -> None:
    data = _repeating_table(rows, seed=200 + rows)
    columns = ("time", *(f"x.c{j}" for j in range(1, data.shape[1])))
    csv_path = write_results(Results(columns, (None,) * len(columns), data), tmp_path / "new")
    _savetxt_results(data, columns, tmp_path / "old.csv")
    assert csv_path.read_bytes() == (tmp_path / "old.csv").read_bytes()
    exchange = np.tile(data, 2)[:, : len(EXCHANGE_COLUMNS)]
    write_exchange_csv(tmp_path / "new_exchange.csv", exchange)
    _csv_writer_exchange(exchange, tmp_path / "old_exchange.csv")
    assert (tmp_path / "new_exchange.csv").read_bytes() == (tmp_path / "old_exchange.csv").read_bytes()


def test_many_random_values_are_formatted_like_repr_and_savetxt() -> None:
    """Random bit patterns (every exponent, subnormals, NaN payloads), against the per-value reference."""
    rng = np.random.default_rng(2026)
    data = rng.integers(0, 2**64, size=(5000, 40), dtype=np.uint64).view(np.float64)
    data[::3, 1::2] = rng.standard_normal((len(data[::3]), 20))  # ordinary magnitudes too
    text = "".join(format_rows(data, "%.17g"))
    g17 = "%.17g"  # savetxt's per-value conversion
    assert text == "".join(",".join(g17 % v for v in row) + "\n" for row in data.tolist())
    text = "".join(format_rows(data, "repr", "\r\n"))
    assert text == "".join(",".join(repr(v) for v in row) + "\r\n" for row in data.tolist())


def test_exchange_csv_of_no_rows_is_the_header_alone(tmp_path: Path) -> None:
    empty = np.empty((0, len(EXCHANGE_COLUMNS)))
    write_exchange_csv(tmp_path / "new.csv", empty)
    _csv_writer_exchange(empty, tmp_path / "old.csv")
    assert (tmp_path / "new.csv").read_bytes() == (tmp_path / "old.csv").read_bytes()
    with pytest.raises(AcceptanceError, match="no data rows"):
        load_exchange_csv(tmp_path / "new.csv")


def test_non_finite_exchange_values_are_written_like_before_and_refused_on_reading(tmp_path: Path) -> None:
    data = _table(3, len(EXCHANGE_COLUMNS), seed=7)
    data[1, 2:5] = (np.nan, np.inf, -np.inf)
    write_exchange_csv(tmp_path / "new.csv", data)
    _csv_writer_exchange(data, tmp_path / "old.csv")
    assert (tmp_path / "new.csv").read_bytes() == (tmp_path / "old.csv").read_bytes()
    with pytest.raises(AcceptanceError, match="non-finite values"):
        load_exchange_csv(tmp_path / "new.csv")


def test_format_rows_refuses_an_unknown_style_and_a_flat_array() -> None:
    with pytest.raises(OrchestratorError, match=r"unknown number format '%\.6f'"):
        next(format_rows(np.zeros((1, 2)), "%.6f"))
    with pytest.raises(OrchestratorError, match=r"two-dimensional, got shape \(3,\)"):
        next(format_rows(np.zeros(3), "repr"))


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
    status, lines = write_study(out, [(system, label, rel) for _, system, label, rel in study])
    assert status == 0, lines
    runs = {}
    for name, system, _, rel in study:
        results = simulate(system)
        runs[name] = (system, SimpleNamespace(directory=out / rel, results=results))
    return runs


@pytest.mark.slow
@pytest.mark.parametrize("scenario", ["default", "constant-stiffness"])
def test_default_study_files_equal_the_old_writers(default_study, tmp_path: Path, scenario: str) -> None:
    system, outcome = default_study[scenario]
    results = outcome.results
    assert results.data.shape == (40001, len(results.columns))
    _savetxt_results(results.data, results.columns, tmp_path / "results.csv")
    assert (outcome.directory / CSV_NAME).read_bytes() == (tmp_path / "results.csv").read_bytes()
    exchange = exchange_from_results(results, system)
    _csv_writer_exchange(exchange, tmp_path / "exchange.csv")
    assert (outcome.directory / EXCHANGE_NAME).read_bytes() == (tmp_path / "exchange.csv").read_bytes()
    # read back: bit for bit what was written
    back = read_results(outcome.directory)
    assert back.columns == results.columns and back.units == results.units
    assert np.array_equal(_bits(back.data), _bits(results.data))
    assert np.array_equal(_bits(load_exchange_csv(outcome.directory / EXCHANGE_NAME)), _bits(exchange))
    copy = read_binary_copy(outcome.directory / EXCHANGE_NAME)  # what verify and plot read
    assert copy is not None and np.array_equal(_bits(copy), _bits(exchange))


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

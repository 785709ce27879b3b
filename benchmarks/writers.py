"""Benchmark the writers of ``results.csv`` and ``exchange.csv`` against the writers they replaced,
and the binary columnar writer ``softarm run`` uses by default (``results.npz``, ``exchange.npz``).

    python benchmarks/writers.py [--from DIR] [--repeat 3] [--end-to-end]

The tables are those of ``softarm run default --native``: read from the result folder ``--from DIR``,
else made by such a run in a temporary folder (built native FMUs needed). Each writer writes the same
table into a temporary folder, the writers interleaved over the repeats, best of ``--repeat``:

- ``savetxt %.17g`` / ``csv.writer repr``: the per-row writers of the first versions
  (``numpy.savetxt(fmt="%.17g")`` for ``results.csv``; ``csv.writer`` of ``repr(value)`` for
  ``exchange.csv``, plus the sha256 of its bytes the binary copy needs);
- ``format_rows``: the column-wise Python formatter that replaced them (the same bytes), kept here
  verbatim in behaviour; with the sha256 for ``exchange.csv``;
- ``arrow``: the writers now (:func:`orchestrator.results.write_csv_table`, Arrow's C++ CSV writer,
  shortest round-trip text), with the sha256 for ``exchange.csv`` as ``softarm run --csv`` wrote it
  beside its binary copy before the binary files became the default (``--csv`` now writes no hash);
- ``npz columns``: :func:`orchestrator.results.write_columns`, the default files now (each distinct
  column once), read back with :func:`orchestrator.results.read_columns`;
- ``raw bytes``: the table's float64 bytes written as they are (``ndarray.tofile``), the disk's speed
  for the same data, which the binary writer is compared with.

Every new file is read back (``numpy.loadtxt``) and compared bit for bit with the table. Target: the
new writers at least 3x faster than ``format_rows`` for each file (wall clock; the CPU time of the
benchmark's process is printed beside it, the steadier figure on a loaded machine).
``--end-to-end`` also times ``softarm run default --native --out X`` (best of ``--repeat``) and
prints the writers' phases from its ``metadata.json``. The core count and load average are printed
with the figures: on a shared machine, compare ratios measured in one run, not times from different
runs.
"""

from __future__ import annotations

import argparse
import csv
import hashlib
import json
import os
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import numpy as np

TARGET = 3.0
_BLOCK_ROWS = 4096


# ------------------------------------------------------------------------- the writers before
def _savetxt_results(path: Path, columns: tuple[str, ...], data: np.ndarray) -> None:
    np.savetxt(path, data, fmt="%.17g", delimiter=",", header=",".join(columns), comments="")


def _csv_writer_exchange(path: Path, columns: tuple[str, ...], data: np.ndarray) -> None:
    with path.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(columns)
        for row in data:
            w.writerow([repr(float(v)) for v in row])
    hashlib.sha256(path.read_bytes()).hexdigest()


def _format_rows(data: np.ndarray, style: str, newline: str = "\n") -> Iterator[str]:
    """The column-wise formatter of the writers before Arrow's (bytes of savetxt and csv.writer)."""
    rows = data.shape[0]
    for start in range(0, rows, _BLOCK_ROWS):
        block = data[start : start + _BLOCK_ROWS]
        n = len(block)
        bits = np.ascontiguousarray(block.T, dtype=np.float64).view(np.uint64)
        done: dict[bytes, list[str]] = {}
        texts: list[list[str]] = []
        for col in bits:
            key = col.tobytes()
            text = done.get(key)
            if text is None:
                values = col.view(np.float64).tolist()
                if (col == col[0]).all():
                    one = style % values[0] if style == "%.17g" else repr(values[0])
                    text = [one] * n
                elif style == "%.17g":
                    text = ("\n".join(["%.17g"] * n) % tuple(values)).split("\n")
                else:
                    text = repr(values)[1:-1].split(", ")
                done[key] = text
            texts.append(text)
        yield newline.join(map(",".join, zip(*texts, strict=True))) + newline


def _format_rows_results(path: Path, columns: tuple[str, ...], data: np.ndarray) -> None:
    with path.open("w", encoding="utf-8", newline="") as fh:
        fh.write(",".join(columns) + "\n")
        for block in _format_rows(data, "%.17g"):
            fh.write(block)


def _format_rows_exchange(path: Path, columns: tuple[str, ...], data: np.ndarray) -> None:
    digest = hashlib.sha256()
    with path.open("wb") as fh:
        for text in (",".join(columns) + "\r\n", *_format_rows(data, "repr", newline="\r\n")):
            chunk = text.encode("ascii")
            fh.write(chunk)
            digest.update(chunk)


# ------------------------------------------------------------------------------ the writers now
def _arrow_results(path: Path, columns: tuple[str, ...], data: np.ndarray) -> None:
    from softarm.orchestrator.results import write_csv_table

    write_csv_table(path, columns, data)


def _arrow_exchange(path: Path, columns: tuple[str, ...], data: np.ndarray) -> None:
    from softarm.orchestrator.results import write_csv_table

    write_csv_table(path, columns, data, newline="\r\n", sha256=True)


def _npz_columns(path: Path, columns: tuple[str, ...], data: np.ndarray) -> None:
    from softarm.orchestrator.results import write_columns

    write_columns(path, columns, data)


def _raw_bytes(path: Path, columns: tuple[str, ...], data: np.ndarray) -> None:
    np.ascontiguousarray(data).tofile(path)


Writer = Callable[[Path, tuple[str, ...], np.ndarray], None]
WRITERS: dict[str, tuple[tuple[str, Writer], ...]] = {
    "results.csv": (
        ("savetxt %.17g", _savetxt_results),
        ("format_rows", _format_rows_results),
        ("arrow", _arrow_results),
        ("npz columns", _npz_columns),
        ("raw bytes", _raw_bytes),
    ),
    "exchange.csv": (
        ("csv.writer repr", _csv_writer_exchange),
        ("format_rows", _format_rows_exchange),
        ("arrow", _arrow_exchange),
        ("npz columns", _npz_columns),
        ("raw bytes", _raw_bytes),
    ),
}


# ------------------------------------------------------------------------------------ driver
def _run_default(out: Path) -> float:
    """``softarm run default --native --out out``: wall clock [s]."""
    started = time.perf_counter()
    subprocess.run(
        [sys.executable, "-m", "softarm", "run", "default", "--native", "--out", str(out)],
        check=True,
        stdout=subprocess.DEVNULL,
    )
    return time.perf_counter() - started


def _tables(folder: Path) -> dict[str, tuple[tuple[str, ...], np.ndarray]]:
    from softarm.orchestrator.results import read_results
    from softarm.orchestrator.study.direct import EXCHANGE_COLUMNS
    from softarm.orchestrator.study.runs import load_exchange_of

    results = read_results(folder)  # results.npz (or results.csv of an earlier run)
    return {
        "results.csv": (results.columns, results.data),
        "exchange.csv": (EXCHANGE_COLUMNS, load_exchange_of(folder)),
    }


def _machine() -> str:
    load = ", ".join(f"{x:.2f}" for x in os.getloadavg())
    return f"{os.cpu_count()} cores, load average {load} (1, 5, 15 min)"


def _phases(folder: Path) -> str:
    timings = json.loads((folder / "metadata.json").read_text())["timings"]
    parts = []
    for name in ("results.npz", "exchange.npz", "results.csv", "exchange.csv"):
        span = timings.get(name, {})
        if span:
            parts.append(f"{name} {span['end'] - span['start']:.2f} s wall / {span['cpu_s']:.2f} s CPU")
    return "; ".join(parts)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--from", dest="source", type=Path, help="result folder of softarm run default")
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--end-to-end", action="store_true", help="also time softarm run default --native")
    args = parser.parse_args(argv)
    # imported once before timing, as a run's process does before it writes
    import pyarrow.compute
    import pyarrow.csv  # noqa: F401

    with tempfile.TemporaryDirectory(prefix="softarm-writers-") as tmp:
        tmp_path = Path(tmp)
        source = args.source
        if source is None:
            source = tmp_path / "run"
            print(f"softarm run default --native: {_run_default(source):.2f} s")
        tables = _tables(source)
        best: dict[tuple[str, str], float] = {}  # wall clock [s]
        best_cpu: dict[tuple[str, str], float] = {}  # CPU time of this process [s], steadier under load
        for _ in range(args.repeat):
            for name, writers in WRITERS.items():
                columns, data = tables[name]
                for label, writer in writers:
                    path = tmp_path / f"{label.split()[0]}-{name}"
                    started, cpu = time.perf_counter(), time.process_time()
                    writer(path, columns, data)
                    elapsed, cpu = time.perf_counter() - started, time.process_time() - cpu
                    best[name, label] = min(elapsed, best.get((name, label), float("inf")))
                    best_cpu[name, label] = min(cpu, best_cpu.get((name, label), float("inf")))
                    if label in ("arrow", "npz columns"):
                        if label == "arrow":
                            back = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
                        else:
                            from softarm.orchestrator.results import read_columns

                            back = read_columns(path)[1]
                        if back.shape != data.shape or not np.array_equal(
                            back.view(np.uint64), data.view(np.uint64)
                        ):
                            print(f"{name}: the new file does not read back bit for bit", file=sys.stderr)
                            return 1
                    path.unlink()
        print(f"writers, best of {args.repeat}; {_machine()}")
        met = True
        for name, writers in WRITERS.items():
            rows, cols = tables[name][1].shape
            new, new_cpu = best[name, "arrow"], best_cpu[name, "arrow"]
            print(f"  {name} ({rows} x {cols}; {rows * cols * 8 / 1e6:.1f} MB of float64)")
            for label, _writer in writers:
                t, c = best[name, label], best_cpu[name, label]
                print(
                    f"    {label:<16} wall {t:7.3f} s  {t / new:5.2f}x the CSV writer's;"
                    f"  CPU {c:7.3f} s  {c / new_cpu:5.2f}x"
                )
            npz, raw = best[name, "npz columns"], best[name, "raw bytes"]
            print(f"    the binary file: {npz / raw:.2f}x the time of writing the raw bytes")
            ratio = best[name, "format_rows"] / new
            met = met and ratio >= TARGET
        verdict = "met" if met else "NOT met"
        print(f"target: the new writers >= {TARGET:.1f}x faster than format_rows: {verdict}")
        if args.end_to_end:
            walls = []
            for i in range(args.repeat):
                out = tmp_path / f"e2e{i}"
                walls.append(_run_default(out))
                print(f"  softarm run default --native --out X: {walls[-1]:.2f} s ({_phases(out)})")
            print(f"end to end, best of {args.repeat}: {min(walls):.2f} s; {_machine()}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""The result table of a sweep: journal (rows as they arrive), CSV, Parquet and metadata.json.

``rows.jsonl`` is written as samples finish (a header line naming the description's sha256, then one
JSON row per line; floats round-trip exactly), so an interrupted sweep keeps every finished row and
``--resume`` knows what is missing. ``samples.csv`` and ``samples.parquet`` are rewritten from it at the
end: one row per sample in id order, columns ``sample``, the varied parameters, ``status``, ``error``,
``attempts``, ``wall_time_s``, ``worker``, then the metrics. Read with ``pandas.read_parquet(path)``.
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

from ...outdir import METADATA_NAME, OutputFolderError
from .task import SampleRow, SampleRowError

__all__ = [
    "CSV_NAME",
    "JOURNAL_NAME",
    "METADATA_NAME",
    "PARQUET_NAME",
    "Journal",
    "SweepTableError",
    "read_journal",
    "rows_to_frame",
    "write_table",
]

JOURNAL_NAME, CSV_NAME, PARQUET_NAME = ("rows.jsonl", "samples.csv", "samples.parquet")
#: columns that differ between two runs of the same sweep by nature (timing, placement, retries)
RUN_COLUMNS = ("attempts", "wall_time_s", "worker")


class SweepTableError(OutputFolderError):
    """A journal or output folder that does not belong to this sweep, or cannot be written."""


class Journal:
    """Append-only ``rows.jsonl``: one line per finished sample, flushed at once."""

    def __init__(self, path: Path, digest: str, fresh: bool) -> None:
        self.path = path
        mode = "w" if fresh else "a"
        self._fh = path.open(mode, encoding="utf-8")
        if fresh:
            self._write({"sweep": digest})

    def _write(self, obj: Mapping[str, Any]) -> None:
        self._fh.write(json.dumps(obj, allow_nan=True) + "\n")
        self._fh.flush()

    def add(self, row: SampleRow) -> None:
        """Append one row (without its full results, which are written under runs/)."""
        self._fh.write(row.to_json() + "\n")
        self._fh.flush()

    def close(self) -> None:
        """Close the file."""
        self._fh.close()


def read_journal(path: Path, digest: str) -> dict[int, SampleRow]:
    """The rows in a journal by sample id (the last line of a sample wins).

    Raises
    ------
    SweepTableError
        The journal belongs to another description, or is unreadable.
    """
    rows: dict[int, SampleRow] = {}
    try:
        lines = path.read_text(encoding="utf-8").splitlines()
    except OSError as exc:
        raise SweepTableError(f"{path} cannot be read: {exc}") from exc
    if not lines:
        raise SweepTableError(f"{path} is empty: not a sweep journal")
    try:
        header = json.loads(lines[0])
    except json.JSONDecodeError as exc:
        raise SweepTableError(f"{path}: first line is not a sweep header ({exc})") from exc
    if not isinstance(header, dict) or header.get("sweep") != digest:
        raise SweepTableError(
            f"{path} belongs to another sweep description (sha256 {str(header.get('sweep'))[:12]}..., this "
            f"one {digest[:12]}...): --resume needs the same description; use another --out folder"
        )
    for n, line in enumerate(lines[1:], start=2):
        try:
            row = SampleRow.from_json(line)
        except json.JSONDecodeError:
            if n == len(lines):
                break  # a line cut short by a kill: that sample is simply not done
            raise SweepTableError(f"{path}:{n}: not a JSON row") from None
        except SampleRowError as exc:
            raise SweepTableError(f"{path}:{n}: {exc}") from None
        rows[row.sample] = row
    return rows


def rows_to_frame(
    rows: Iterable[SampleRow],
    parameters: Sequence[str],
    metrics: Sequence[str],
    values: Mapping[int, Mapping],
) -> Any:
    """A pandas DataFrame of the rows in sample order (parameter values from the samples)."""
    import pandas as pd

    records = []
    for row in sorted(rows, key=lambda r: r.sample):
        rec: dict[str, Any] = {"sample": row.sample}
        rec.update({p: values[row.sample][p] for p in parameters})
        rec["status"] = row.status
        rec["error"] = row.error
        rec["attempts"] = row.attempts
        rec["wall_time_s"] = row.wall_time_s
        rec["worker"] = row.worker
        rec.update({name: float(row.metrics.get(name, math.nan)) for name in metrics})
        records.append(rec)
    columns = ["sample", *parameters, "status", "error", *RUN_COLUMNS, *metrics]
    return pd.DataFrame.from_records(records, columns=columns)


def write_table(frame: Any, out_dir: Path, metadata: Mapping[str, Any]) -> list[Path]:
    """Write ``samples.csv``, ``samples.parquet`` and ``metadata.json``; return the paths."""
    csv_path, pq_path, meta_path = out_dir / CSV_NAME, out_dir / PARQUET_NAME, out_dir / METADATA_NAME
    frame.to_csv(csv_path, index=False, float_format="%.17g")
    frame.to_parquet(pq_path, index=False)
    meta_path.write_text(json.dumps(metadata, indent=1, default=str) + "\n", encoding="utf-8")
    return [csv_path, pq_path, meta_path]

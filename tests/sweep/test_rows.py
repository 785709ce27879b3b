"""A sweep's row is a record: one journal line per row that reads back equal, a status from a closed
set, and an error message built from the simulation error's fields."""

from __future__ import annotations

import json
import math

import pytest
from softarm.orchestrator.errors import LogMessage, SimulationError, SimulationInterruptedError
from softarm.orchestrator.study.sweep.task import SAMPLE_STATUSES, SampleRow, SampleRowError


def test_a_row_round_trips_through_its_journal_line() -> None:
    row = SampleRow(
        7,
        "ok",
        worker="host:12",
        metrics={"AC1": 0.1 + 0.2, "rms": math.nan},
        wall_time_s=1.5,
        attempts=2,
        worker_address="tcp://1.2.3.4:5",
        results={"columns": ["time"], "data": []},
    )
    line = row.to_json()
    assert "worker_address" not in json.loads(line) and "results" not in json.loads(line)
    back = SampleRow.from_json(line)
    assert back.metrics["AC1"] == 0.1 + 0.2  # floats written as repr: exact (no tolerance)
    assert math.isnan(back.metrics["rms"])
    same = {"metrics": row.metrics, "worker_address": row.worker_address}
    assert back.replace(**same) == row  # every other field equal (results are not compared)
    assert list(json.loads(line)) == [
        "sample",
        "status",
        "error",
        "worker",
        "metrics",
        "wall_time_s",
        "attempts",
    ]


def test_a_row_status_is_one_of_a_closed_set() -> None:
    assert set(SAMPLE_STATUSES) == {"ok", "error", "interrupted", "lost"}
    with pytest.raises(SampleRowError, match="status 'done' is not one of ok, error, interrupted, lost"):
        SampleRow(1, "done")  # type: ignore[arg-type]  # what the check is for
    with pytest.raises(SampleRowError, match="status 'done'"):
        SampleRow.from_json(json.dumps({"sample": 1, "status": "done"}))
    with pytest.raises(SampleRowError, match="lacks its sample or status"):
        SampleRow.from_json(json.dumps({"sample": 1}))
    with pytest.raises(SampleRowError, match="malformed"):
        SampleRow.from_json(json.dumps({"sample": 1, "status": "ok", "metrics": {"a": "x"}}))


def test_the_row_of_a_failed_run_is_built_from_the_error_fields() -> None:
    log = [LogMessage("plant", "ERROR", "logStatusError", "q1 left its range\n  detail")]
    failed = SampleRow.of_error(
        3, SimulationError("step refused", instance="plant", call="doStep", time=0.2, log=log)
    )
    assert failed.status == "error"
    assert failed.error == (
        "instance 'plant' in doStep at t = 0.2 s: step refused"
        " | [ERROR] plant (logStatusError): q1 left its range | detail"
    )
    stopped = SampleRow.of_error(4, SimulationInterruptedError("interrupted by the user", time=1.0))
    assert stopped.status == "interrupted"
    assert stopped.error == "interrupted: at t = 1 s: interrupted by the user"

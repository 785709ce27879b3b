"""Errors carry their fields: a one-line form is built from them, never parsed from the text; the FMU
log messages they carry are records with a closed set of statuses."""

from __future__ import annotations

import json

import pytest
from softarm.orchestrator.errors import (
    LOG_STATUSES,
    LogMessage,
    OrchestratorError,
    SimulationError,
    SimulationInterruptedError,
)


def _log() -> list[LogMessage]:
    return [LogMessage("plant", "ERROR", "x", "a"), LogMessage("plant", "WARNING", "y", " b ")]


def test_an_error_on_one_line_is_built_from_its_fields_not_parsed() -> None:
    error = SimulationError(
        "the step failed\nsee below", instance="plant", call="doStep", time=0.5, log=_log()
    )
    assert (
        error.one_line()
        == "instance 'plant' in doStep at t = 0.5 s: the step failed | see below | [ERROR] plant (x): a"
        " | [WARNING] plant (y):  b"  # each line stripped at its ends only
    )
    # the multi-line text, as before: the headline, then the log messages indented
    assert str(error) == (
        "instance 'plant' in doStep at t = 0.5 s: the step failed\nsee below\n  last FMU log messages:\n"
        "    [ERROR] plant (x): a\n    [WARNING] plant (y):  b "
    )
    assert error.reason == "the step failed\nsee below" and error.log == tuple(_log())
    assert error.status == "error" and not error.interrupted


def test_an_interruption_is_a_field_of_the_error() -> None:
    error = SimulationInterruptedError("interrupted by the user", time=1.25)
    assert error.interrupted and error.status == "interrupted"
    assert error.one_line() == "at t = 1.25 s: interrupted by the user" == str(error)


def test_a_log_message_round_trips_through_json() -> None:
    for message in _log():
        assert LogMessage.from_json(message.to_json()) == message


@pytest.mark.parametrize(
    ("code", "status"),
    [(0, "OK"), (1, "WARNING"), (3, "ERROR"), (5, "PENDING"), (6, "ILLEGAL"), (-1, "ILLEGAL")],
)
def test_a_log_status_is_one_of_a_closed_set(code: int, status: str) -> None:
    assert LogMessage.of_code("c", code, "cat", "m").status == status
    assert status in LOG_STATUSES


@pytest.mark.parametrize(
    ("data", "problem"),
    [
        ({"instance": "c", "status": "LOUD", "category": "", "message": "m"}, "status 'LOUD', not one of OK"),
        ({"instance": "c", "status": "OK", "category": ""}, "lacks message"),
        ({"instance": "c", "status": "OK", "category": "", "message": 3}, "not text"),
        ([1, 2], "not a JSON object"),
    ],
)
def test_a_log_message_that_is_not_one_is_refused(data: object, problem: str) -> None:
    with pytest.raises(OrchestratorError, match=problem):
        LogMessage.from_json(json.dumps(data))

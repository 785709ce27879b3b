"""Errors carry their fields: a one-line form is built from them, never parsed from the text."""

from __future__ import annotations


def test_an_error_on_one_line_is_built_from_its_fields_not_parsed() -> None:
    from softarm.orchestrator.errors import SimulationError

    error = SimulationError(
        "the step failed\nsee below",
        instance="plant",
        call="doStep",
        time=0.5,
        log=["[ERROR] plant (x): a", " b "],
    )
    assert (
        error.one_line()
        == "instance 'plant' in doStep at t = 0.5 s: the step failed | see below | [ERROR] plant (x): a | b"
    )
    assert "last FMU log messages" in str(error)  # the multi-line text is unchanged

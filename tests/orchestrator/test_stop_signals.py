"""Stop signals in-process: StopSignals hands SIGINT to the master's deferred handler and back.

The fakes use h = 0.5 s, so communication points are exact binary fractions and compared exactly.
"""

from __future__ import annotations

import os
import signal

import pytest
from softarm.orchestrator.master import simulate
from softarm.orchestrator.outdir import StopSignals


def _signal_at(slaves: dict, t_signal: float, signum: int) -> None:
    """Make the plant send ``signum`` to this process from inside its doStep at ``t_signal``."""
    plant = slaves["plant"]
    original = plant._step_fn

    def step(t: float, h: float, inputs):
        if t == t_signal:
            os.kill(os.getpid(), signum)  # handled inside "FMU code": must only be noted
        return original(t, h, inputs)

    plant._step_fn = step


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM, signal.SIGHUP])
def test_a_signal_while_stepping_stops_at_the_next_communication_point(loop, signum: int) -> None:
    system, slaves = loop("gauss-seidel", stop=10.0)
    _signal_at(slaves, 2.0, signum)
    with StopSignals() as stop:
        result = simulate(system, slaves, raise_on_error=False)
        assert signal.getsignal(signal.SIGINT) is stop  # handed back after the run
    assert result.status == "interrupted", result.error
    assert result.error.time == 2.5  # the step at 2.0 completed; exact: binary fractions
    assert result.time[-1] == 2.0 and len(result) == 5
    assert stop.first == (None if signum == signal.SIGINT else signum)  # SIGINT goes to the master directly


def test_a_stop_noted_before_the_run_stops_it_before_the_first_step(loop) -> None:
    system, slaves = loop("gauss-seidel", stop=10.0)
    with StopSignals() as stop:
        os.kill(os.getpid(), signal.SIGINT)  # e.g. while the FMUs were loaded
        assert stop.requested
        result = simulate(system, slaves, raise_on_error=False)
    assert result.status == "interrupted" and len(result) == 0 and result.error.time == 0.0


def test_the_second_signal_interrupts_at_once_outside_the_master() -> None:
    with StopSignals(raise_on_second=True) as stop:
        os.kill(os.getpid(), signal.SIGTERM)
        assert stop.count == 1 and stop.describe() == "SIGTERM"
        with pytest.raises(KeyboardInterrupt):
            os.kill(os.getpid(), signal.SIGINT)
            signal.getsignal(signal.SIGINT)  # a bytecode after the kill: the handler has run
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler

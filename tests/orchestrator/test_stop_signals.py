"""Stopping in-process: a StopToken polled by the master; StopSignals, the token set by signal handlers.

The fakes use h = 0.5 s, so communication points are exact binary fractions and compared exactly.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest
from softarm.orchestrator.master import simulate
from softarm.orchestrator.stopping import StopSignals


@pytest.fixture(autouse=True)
def default_dispositions() -> Iterator[None]:
    """Every test starts from Python's own dispositions, however pytest was started (e.g. with SIGINT
    ignored, as a background job is), and leaves them as it found them."""
    found = {sig: signal.getsignal(sig) for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)}
    signal.signal(signal.SIGINT, signal.default_int_handler)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    signal.signal(signal.SIGHUP, signal.SIG_DFL)
    yield
    for sig, handler in found.items():
        signal.signal(sig, handler)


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
        result = simulate(system, slaves, raise_on_error=False, stop=stop)
        assert signal.getsignal(signal.SIGINT) is stop  # given a token, the master installs nothing
    assert result.status == "interrupted", result.error
    assert result.error.time == 2.5  # the step at 2.0 completed; exact: binary fractions
    assert result.time[-1] == 2.0 and len(result) == 5
    assert stop.first == signum


def test_a_stop_noted_before_the_run_stops_it_before_the_first_step(loop) -> None:
    system, slaves = loop("gauss-seidel", stop=10.0)
    with StopSignals() as stop:
        os.kill(os.getpid(), signal.SIGINT)  # e.g. while the FMUs were loaded
        assert stop.requested
        result = simulate(system, slaves, raise_on_error=False, stop=stop)
    assert result.status == "interrupted" and len(result) == 0 and result.error.time == 0.0


def test_the_second_signal_interrupts_at_once_outside_the_master() -> None:
    with StopSignals(raise_on_second=True) as stop:
        os.kill(os.getpid(), signal.SIGTERM)
        assert stop.count == 1 and stop.describe() == "SIGTERM"
        with pytest.raises(KeyboardInterrupt):
            os.kill(os.getpid(), signal.SIGINT)
            signal.getsignal(signal.SIGINT)  # a bytecode after the kill: the handler has run
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler


def test_a_signal_ignored_at_start_stays_ignored(loop) -> None:
    """A background job's SIGINT (or nohup's SIGHUP) is ignored: softarm does not take it over."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    system, slaves = loop("gauss-seidel", stop=10.0)
    _signal_at(slaves, 2.0, signal.SIGINT)
    with StopSignals() as stop:
        assert signal.getsignal(signal.SIGINT) == signal.SIG_IGN
        assert signal.getsignal(signal.SIGTERM) is stop  # not ignored: handled
        result = simulate(system, slaves, raise_on_error=False, stop=stop)
    assert result.status == "ok" and not stop.requested  # the ignored SIGINT changed nothing
    assert signal.getsignal(signal.SIGINT) == signal.SIG_IGN


def test_the_signal_tests_pass_when_pytest_starts_with_sigint_ignored(tmp_path: Path) -> None:
    """Started as ``nohup pytest &`` would be: SIGINT (and SIGHUP) ignored from the start. The signal
    tests of this module, a Ctrl-C of a ``softarm run`` process and of a ``softarm sweep`` (each resets
    the dispositions of the processes it starts)."""

    def ignore() -> None:
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        signal.signal(signal.SIGHUP, signal.SIG_IGN)

    repo = Path(__file__).resolve().parents[2]
    others = [
        "tests/orchestrator/test_output_transaction.py::"
        "test_ctrl_c_while_stepping_stops_at_the_next_communication_point",
        "tests/sweep/test_interrupt.py::test_each_stop_signal_ends_a_serial_sweep_with_its_table[SIGINT]",
    ]
    done = subprocess.run(
        [sys.executable, "-m", "pytest", "-q", "-n", "0", "-p", "no:randomly", "-p", "no:cacheprovider",
         f"--basetemp={tmp_path / 'inner'}", str(Path(__file__)), *others, "-k", "not sigint_ignored"],
        cwd=repo, capture_output=True, text=True, timeout=1800, preexec_fn=ignore,
    )  # fmt: skip
    assert done.returncode == 0, done.stdout + done.stderr
    assert "passed" in done.stdout and "skipped" not in done.stdout, done.stdout


def test_a_token_set_from_anywhere_stops_the_run_at_the_next_communication_point(loop) -> None:
    """The Python API's stop (a notebook's interrupt, another thread): no signal, no handler."""
    from softarm.orchestrator.stopping import StopToken

    system, slaves = loop("gauss-seidel", stop=10.0)
    token = StopToken()
    plant = slaves["plant"]
    original = plant._step_fn

    def step(t: float, h: float, inputs):
        if t == 3.0:
            token.request()  # inside "FMU code": the master acts on it after this step
        return original(t, h, inputs)

    plant._step_fn = step
    result = simulate(system, slaves, raise_on_error=False, stop=token)
    assert result.status == "interrupted" and result.error.time == 3.5  # exact: binary fractions
    assert result.time[-1] == 3.0 and signal.getsignal(signal.SIGINT) is signal.default_int_handler


def test_without_a_token_the_master_handles_ctrl_c_itself(loop) -> None:
    system, slaves = loop("gauss-seidel", stop=10.0)
    _signal_at(slaves, 1.0, signal.SIGINT)
    result = simulate(system, slaves, raise_on_error=False)
    assert result.status == "interrupted" and result.error.time == 1.5 and len(result) == 3
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler  # put back


def test_a_token_wakes_its_waiters_and_listeners_in_the_requesting_thread() -> None:
    """``wait`` returns as soon as another thread requests a stop; listeners hear each request."""
    import threading

    from softarm.orchestrator.stopping import StopToken

    token = StopToken()
    heard: list[tuple[int | None, str]] = []
    woke = threading.Event()

    def waiter() -> None:
        if token.wait(120):  # s: generous, the machine may be busy
            woke.set()

    with token.listening(lambda signum: heard.append((signum, threading.current_thread().name))):
        thread = threading.Thread(target=waiter)
        thread.start()
        requester = threading.Thread(target=token.request, name="requester")
        requester.start()
        requester.join(120)
        thread.join(120)
    token.request(signal.SIGTERM)  # after the listener left: not heard
    assert woke.is_set() and heard == [(None, "requester")]
    assert token.count == 2


def test_stop_signals_outside_the_main_thread_install_nothing() -> None:
    """Python lets only the main thread set a handler: elsewhere the token is set by other means."""
    import threading

    found: list[object] = []

    def run() -> None:
        with StopSignals() as stop:
            found.append(signal.getsignal(signal.SIGINT))
            stop.request()
            found.append(stop.requested)

    before = signal.getsignal(signal.SIGINT)  # the main thread's, whatever the test runner set
    thread = threading.Thread(target=run)
    thread.start()
    thread.join(120)  # s: generous
    assert found == [before, True]


def test_while_raising_a_first_signal_interrupts_at_once() -> None:
    """For waits that poll nothing (connecting to a cluster): Ctrl-C raises there, and is counted."""
    with StopSignals() as stop:
        with pytest.raises(KeyboardInterrupt), stop.raising():
            signal.raise_signal(signal.SIGTERM)  # its handler runs before raise_signal returns
        assert stop.count == 1 and stop.first == signal.SIGTERM
        signal.raise_signal(signal.SIGINT)  # outside: only counted
        assert stop.count == 2
        with pytest.raises(KeyboardInterrupt), stop.raising():  # requested already: raises on entry
            pass


def test_over_default_only_keeps_a_host_application_s_own_handler() -> None:
    def host(signum: int, frame: object) -> None:
        pass

    previous = signal.signal(signal.SIGTERM, host)
    try:
        with StopSignals(over_default_only=True) as stop:
            assert signal.getsignal(signal.SIGINT) is stop and signal.getsignal(signal.SIGTERM) is host
        assert signal.getsignal(signal.SIGINT) is signal.default_int_handler
    finally:  # the test process's SIGTERM as it was (xdist workers run many tests)
        signal.signal(signal.SIGTERM, previous)

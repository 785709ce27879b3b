"""``softarm.run(..., stop=)``: a stop token set from another thread ends the run at its next
communication point, and :class:`softarm.Interrupted` (a ``KeyboardInterrupt``) carries what was recorded.

Each test hands the token to a thread once the run is known to be stepping (an event, never a delay),
and the run waits for that thread's request where it is: the stop lands at a known point whatever the
machine's load.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest
from softarm.orchestrator import master

import softarm

TIMEOUT = 600  # s, generous: the machine may be busy
STOP = 2.0  # s of simulated time, far more than the run reaches before the stop


@pytest.fixture(scope="module")
def fmus(fmu_dir: Path) -> Iterator[dict[str, Path]]:
    """The FMUs built into the session's folder, found through SOFTARM_FMU_DIR (by the run processes too)."""
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("SOFTARM_FMU_DIR", str(fmu_dir))
        yield softarm.build(fmu_dir)


def _request_when(reached: threading.Event, token: softarm.StopToken) -> threading.Thread:
    """A thread that requests a stop on ``token`` once ``reached`` is set."""

    def request() -> None:
        if reached.wait(TIMEOUT):
            token.request()

    thread = threading.Thread(target=request, daemon=True)
    thread.start()
    return thread


def _stepping_until_stopped(
    monkeypatch: pytest.MonkeyPatch, token: softarm.StopToken, at_step: int
) -> threading.Event:
    """The in-memory run's master reports progress; at step ``at_step`` it sets the returned event and
    waits (inside the progress call, between two steps) until the token is set from elsewhere."""
    reached = threading.Event()
    real: Callable = master.simulate

    def simulate(*args, **kwargs):
        def progress(k: int, n: int, t: float) -> None:
            if k == at_step:
                reached.set()
                assert token.wait(TIMEOUT), "the other thread never requested the stop"

        return real(*args, **{**kwargs, "progress": progress})

    monkeypatch.setattr(master, "simulate", simulate)
    return reached


def test_a_token_set_from_another_thread_stops_an_in_memory_run(
    fmus: dict[str, Path], monkeypatch: pytest.MonkeyPatch
) -> None:
    token = softarm.StopToken()
    reached = _stepping_until_stopped(monkeypatch, token, at_step=200)
    thread = _request_when(reached, token)
    with pytest.raises(softarm.Interrupted) as info:
        softarm.run("default", set={"experiment.stop": STOP}, stop=token)
    thread.join(TIMEOUT)
    assert isinstance(info.value, KeyboardInterrupt)  # `except KeyboardInterrupt` still catches a stop
    study = info.value.result
    assert list(study.runs) == ["main"]  # run B was not started after the stop
    assert study.main.status == "interrupted" and study.directory is None
    times = study.table["time"]
    # progress is called after step 200 (t = 0.2 s) and the stop is acted on right after it: the rows
    # end there, far from the end (0.25 s: at most one more step and recording interval on either side)
    assert len(times) > 1 and 0.0 < times.iloc[-1] < 0.25, times.iloc[-1]
    assert study.exchange is not None and len(study.exchange) == len(times)
    assert "interrupted" in str(info.value)


def test_a_token_set_before_the_run_stops_it_before_its_first_step(fmus: dict[str, Path]) -> None:
    token = softarm.StopToken()
    token.request()
    with pytest.raises(softarm.Interrupted) as info:
        softarm.run("default", set={"experiment.stop": STOP}, stop=token)
    study = info.value.result
    assert list(study.runs) == ["main"] and study.main.status == "interrupted"
    assert len(study.table) == 0  # stopped before the first communication point's step


def test_a_token_set_from_another_thread_stops_a_run_into_a_folder(
    fmus: dict[str, Path], tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The run steps in its own process; the token is passed on to it as SIGINT would be. The run
    pauses at a step (the test hook) until the signal arrives; its rows are kept in the partial folder,
    and the exception carries them."""
    pause = tmp_path / "paused"
    monkeypatch.setenv("SOFTARM_TEST_PAUSE", "step")
    monkeypatch.setenv("SOFTARM_TEST_PAUSE_FILE", str(pause))
    token = softarm.StopToken()
    out = tmp_path / "results"

    def request() -> None:
        deadline = time.monotonic() + TIMEOUT
        while not pause.exists() and time.monotonic() < deadline:
            time.sleep(0.05)  # polling for the child's pause file, not a wait for an outcome
        token.request()

    thread = threading.Thread(target=request, daemon=True)
    thread.start()
    with pytest.raises(softarm.Interrupted) as info:
        softarm.run("default", set={"experiment.stop": STOP}, out=out, companion=False, stop=token)
    thread.join(TIMEOUT)
    assert not out.exists()  # nothing was there: a run that stopped puts nothing there
    [partial] = tmp_path.glob("results.partial-*")
    assert str(partial) in str(info.value)
    study = info.value.result
    assert study is not None and list(study.runs) == ["main"] and study.main.status == "interrupted"
    assert (partial / "rows.npz").is_file()  # the rows as recorded
    times = study.table["time"]
    assert len(times) > 1 and times.iloc[-1] < STOP  # stopped early; exact rows depend on the pause step
    assert study.exchange is not None and len(study.exchange) == len(times)


def test_without_a_token_a_failed_run_is_not_an_interruption(fmus: dict[str, Path]) -> None:
    with pytest.raises(softarm.RunFailedError) as info:
        softarm.run("default", set={"experiment.stop": 0.1, "plant.q1_0": 0.0}, companion=False)
    assert not isinstance(info.value, KeyboardInterrupt)

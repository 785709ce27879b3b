"""``softarm.sweep(..., stop=)``: a stop token set from another thread stops a sweep, serial or on Dask
(a local cluster: real worker processes), and :class:`softarm.Interrupted` carries its finished rows.

The token is set once the first sample is recorded (an event), while the sweep waits in that record for
it: the stop lands after exactly one finished sample, whatever the machine's load. Metrics need no
tolerance here: only statuses and counts are compared.
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from pathlib import Path

import pytest
from softarm.orchestrator.study.sweep import runner

import softarm

TIMEOUT = 600  # s, generous: the machine may be busy
SWEEP = {
    "base": "default",
    "set": {"experiment.stop": 0.2},
    "grid": {"controller.Lambda1": [8.0, 9.0, 10.0, 11.0]},
}


def _stop_after_first_row(monkeypatch: pytest.MonkeyPatch, token: softarm.StopToken) -> threading.Thread:
    """Once the sweep has recorded its first sample, a thread sets ``token``; the sweep waits for it in
    that record (in this process, serial or Dask alike)."""
    reached = threading.Event()
    real: Callable = runner._Recorder.finish

    def finish(self, row) -> None:
        real(self, row)
        if not reached.is_set():
            reached.set()
            assert token.wait(TIMEOUT), "the other thread never requested the stop"

    def request() -> None:
        if reached.wait(TIMEOUT):
            token.request()

    monkeypatch.setattr(runner._Recorder, "finish", finish)
    thread = threading.Thread(target=request, daemon=True)
    thread.start()
    return thread


@pytest.mark.parametrize("mode", ["serial", "dask"])
def test_a_token_set_from_another_thread_stops_a_sweep(
    built_fmus: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch, mode: str
) -> None:
    token = softarm.StopToken()
    thread = _stop_after_first_row(monkeypatch, token)
    out = tmp_path / "sweep"
    options = {"serial": True} if mode == "serial" else {"workers": 2}
    with pytest.raises(softarm.Interrupted) as info:
        softarm.sweep(SWEEP, out=out, stop=token, **options)
    thread.join(TIMEOUT)
    assert isinstance(info.value, KeyboardInterrupt)
    outcome = info.value.result
    assert outcome.interrupted and outcome.status == "interrupted" and outcome.total == 4
    frame = outcome.frame
    # serial: exactly the first sample; on Dask the sample in flight beside it may finish in the same batch
    assert (len(frame) == 1) if mode == "serial" else (1 <= len(frame) <= 2), frame
    assert set(frame["status"]) == {"ok"} and outcome.not_run == 4 - len(frame)
    assert not out.exists()  # nothing was there: a stopped sweep puts nothing there
    assert outcome.out_dir.name.startswith("sweep.partial-") and (outcome.out_dir / "samples.csv").is_file()
    assert f"{outcome.not_run} of 4 samples not run" in str(info.value)


def test_a_token_set_before_a_dask_sweep_starts_changes_nothing(built_fmus: Path, tmp_path: Path) -> None:
    """Stopped while connecting (here: before): no cluster is waited for, no folder is made."""
    token = softarm.StopToken()
    token.request()
    with pytest.raises(softarm.Interrupted) as info:
        softarm.sweep(SWEEP, out=tmp_path / "sweep", stop=token, workers=1)
    assert info.value.result is None and "before the sweep started" in str(info.value)
    assert sorted(p.name for p in tmp_path.iterdir()) == []

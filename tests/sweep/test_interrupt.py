"""Ctrl-C stops a sweep and keeps its finished rows in its partial folder, the previous sweep in ``--out``
untouched; ``--resume`` completes it to the uninterrupted table.

The sweep runs as ``softarm sweep`` on its own local Dask cluster. Ctrl-C is sent the way a terminal
sends it: SIGINT to the whole process group (the command and its worker processes), once the first row
is in the journal (an event, not a delay). Metrics are compared exactly: no tolerance.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pandas as pd
import pytest
from softarm.orchestrator.study.sweep.description import load_sweep
from softarm.orchestrator.study.sweep.runner import run_sweep
from softarm.orchestrator.study.sweep.table import JOURNAL_NAME, PARQUET_NAME, RUN_COLUMNS

TIMEOUT = 900  # s, generous: the machine may be busy

# samples 0 and 1 simulate 0.5 s, samples 2 and 3 4 s: Ctrl-C after the first row leaves work undone
SWEEP = 'base = "default"\n[grid]\n"experiment.stop" = [0.5, 4.0]\n"controller.Lambda1" = [9.0, 11.0]\n'


def _cli(*args: str, **kwargs) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "softarm", "sweep", *args],
        stderr=subprocess.PIPE,
        text=True,
        preexec_fn=_default_signals,
        **kwargs,
    )


def _default_signals() -> None:
    """In a started process before it runs: the stop signals at their defaults, whatever this test
    process inherited (e.g. SIGINT ignored by a background job), so each signal test holds anywhere."""
    for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP):
        signal.signal(sig, signal.SIG_DFL)


def _rows(journal: Path) -> int:
    try:
        return max(0, len(journal.read_text(encoding="utf-8").splitlines()) - 1)  # minus the header line
    except OSError:
        return 0


def _partials(out: Path) -> list[Path]:
    return sorted(out.parent.glob(f"{out.name}.partial-*"))


def _staged_rows(out: Path) -> int:
    """Rows in the journal of the sweep's staging folder (the sweep writes there, never into ``out``)."""
    return max((_rows(p / JOURNAL_NAME) for p in _partials(out)), default=0)


def _snapshot(folder: Path) -> dict[str, bytes]:
    """Every file under ``folder`` by relative path, with its bytes (byte identity of a whole sweep)."""
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


def test_ctrl_c_then_resume_equals_an_uninterrupted_sweep(
    built_fmus: Path, sweep_file, tmp_path: Path
) -> None:
    """The interrupted sweep goes into ``--out`` holding an earlier sweep (of another description),
    which stays byte for byte as it was; the finished rows are kept in the partial folder named on the
    console, and ``--resume`` continues from there into ``--out``."""
    path = sweep_file(SWEEP)
    out = tmp_path / "interrupted"
    earlier = 'base = "default"\nset = { "experiment.stop" = 0.1 }\n[grid]\n"controller.Lambda1" = [9.0]\n'
    done = _cli(str(sweep_file(earlier)), "--out", str(out), "--serial")
    assert done.wait(TIMEOUT) == 0
    previous = _snapshot(out)
    first = _cli(str(path), "--out", str(out), "--workers", "1", "--no-figures", start_new_session=True)
    deadline = time.monotonic() + TIMEOUT
    while _staged_rows(out) < 1 and first.poll() is None and time.monotonic() < deadline:
        time.sleep(0.05)  # polling the staging journal for the first row
    os.killpg(first.pid, signal.SIGINT)
    _, err = first.communicate(timeout=TIMEOUT)
    assert first.returncode == 130, err
    assert _snapshot(out) == previous  # the earlier sweep, every byte
    [partial] = _partials(out)
    assert f"the partial sweep is in {partial}" in err and f"previous sweep in {out} is untouched" in err
    kept = pd.read_parquet(partial / PARQUET_NAME)
    meta = json.loads((partial / "metadata.json").read_text())
    assert 1 <= len(kept) < 4 and set(kept["status"]) == {"ok"}, kept
    assert meta["interrupted"] is True and meta["counts"]["not_run"] == 4 - len(kept)
    assert meta["complete"] is False and meta["status"] == "interrupted" and meta["target"] == str(out)
    assert f"interrupted: {4 - len(kept)} sample(s) not run" in err
    assert "--resume" in err and "Traceback" not in err

    second = _cli(str(path), "--out", str(out), "--resume", "--workers", "2", "--no-figures")
    _, err = second.communicate(timeout=TIMEOUT)
    assert second.returncode == 0, err
    assert f"resuming from {partial}: {len(kept)} of 4 samples are done, {4 - len(kept)} to run" in err
    assert not _partials(out)  # its rows are in --out now
    resumed = pd.read_parquet(out / PARQUET_NAME)
    assert json.loads((out / "metadata.json").read_text())["complete"] is True
    # the rows of the first session are kept as they were (same worker, same wall time)
    pd.testing.assert_frame_equal(resumed.iloc[: len(kept)].reset_index(drop=True), kept, check_exact=True)

    spec, system = load_sweep(path, built_fmus)
    with open(os.devnull, "w") as quiet:
        whole = run_sweep(
            spec, system, tmp_path / "whole", serial=True, draw=False, log=lambda _: None, stream=quiet
        )
    pd.testing.assert_frame_equal(
        resumed.drop(columns=list(RUN_COLUMNS)), whole.frame.drop(columns=list(RUN_COLUMNS)), check_exact=True
    )


def test_resume_refuses_another_description(built_fmus: Path, sweep_file, tmp_path: Path) -> None:
    out = tmp_path / "one"
    small = 'base = "default"\nset = { "experiment.stop" = 0.2 }\n[grid]\n"controller.Lambda1" = [9.0]\n'
    done = _cli(str(sweep_file(small)), "--out", str(out), "--serial", "--no-figures")
    assert done.wait(TIMEOUT) == 0
    other = _cli(str(sweep_file(small.replace("9.0", "9.5"))), "--out", str(out), "--resume", "--serial")
    _, err = other.communicate(timeout=TIMEOUT)
    assert other.returncode == 1
    assert "belongs to another sweep description" in err and "Traceback" not in err


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM, signal.SIGHUP], ids=lambda s: s.name)
def test_each_stop_signal_ends_a_serial_sweep_with_its_table(
    built_fmus: Path, sweep_file, tmp_path: Path, signum: signal.Signals
) -> None:
    """SIGTERM (a service manager) and SIGHUP (a closed terminal) stop a sweep as Ctrl-C does."""
    out = tmp_path / "stopped"
    proc = _cli(str(sweep_file(SWEEP)), "--out", str(out), "--serial", "--no-figures")
    deadline = time.monotonic() + TIMEOUT
    while _staged_rows(out) < 1 and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.05)  # polling the staging journal for the first row
    proc.send_signal(signum)  # to the command only: no terminal, no process group
    _, err = proc.communicate(timeout=TIMEOUT)
    assert proc.returncode == 130, err
    assert not out.exists()  # nothing was there before: nothing is put there by a sweep that stopped
    [partial] = _partials(out)
    kept = pd.read_parquet(partial / PARQUET_NAME)
    assert 1 <= len(kept) < 4 and set(kept["status"]) == {"ok"}, kept
    assert json.loads((partial / "metadata.json").read_text())["interrupted"] is True
    assert f"interrupted: {4 - len(kept)} sample(s) not run" in err and "Traceback" not in err
    assert f"wrote samples.csv, samples.parquet, metadata.json into {partial}" in err

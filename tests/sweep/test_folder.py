"""A sweep's folder: one lock per tree with runs, and an older sweep untouched until the new one starts.

The older sweep is the files a sweep leaves (its journal's header line marks it as softarm's); the new
sweep is refused, or cannot reach its scheduler, and every byte of the older one must stay.
"""

from __future__ import annotations

import json
import os
import socket
from pathlib import Path

import pytest
from softarm.orchestrator.outdir import OutputBusyError, output_lock
from softarm.orchestrator.study.sweep import runner
from softarm.orchestrator.study.sweep.description import load_sweep
from softarm.orchestrator.study.sweep.runner import SchedulerError, check_scheduler_address, run_sweep

SWEEP = 'base = "default"\nset = { "experiment.stop" = 0.02 }\n[grid]\n"controller.Lambda1" = [9.0, 11.0]\n'


def _older_sweep(out: Path) -> dict[str, bytes]:
    out.mkdir(parents=True)
    (out / "rows.jsonl").write_text('{"sweep": "0123"}\n{"sample": 0, "status": "ok"}\n')
    (out / "samples.csv").write_text("sample,status\n0,ok\n")
    (out / "fig_failures.png").write_bytes(b"\x89PNG")
    return {p.name: p.read_bytes() for p in out.iterdir()}


def _files(out: Path) -> dict[str, bytes]:
    """The sweep's files (not a lock file a test's holder left)."""
    return {p.name: p.read_bytes() for p in out.iterdir() if not p.name.endswith(".lock")}


@pytest.mark.parametrize("address", ["notaurl", "tcp://127.0.0.1", "tcp://127.0.0.1:99999", "http://x:1/a"])
def test_a_malformed_scheduler_address_is_a_clear_error(address: str) -> None:
    with pytest.raises(SchedulerError, match=r"give it as tcp://HOST:PORT"):
        check_scheduler_address(address)


def test_a_scheduler_that_does_not_speak_dask_leaves_the_older_sweep_untouched(
    built_fmus: Path, sweep_file, tmp_path: Path, monkeypatch
) -> None:
    out = tmp_path / "sweep"
    before = _older_sweep(out)
    spec, system = load_sweep(sweep_file(SWEEP), built_fmus)
    monkeypatch.setattr(runner, "CONNECT_TIMEOUT_S", 1.0)  # the listener below never answers
    with socket.socket() as listener:  # accepts connections (the kernel's backlog) and never speaks
        listener.bind(("127.0.0.1", 0))
        listener.listen(4)
        address = f"tcp://127.0.0.1:{listener.getsockname()[1]}"
        with pytest.raises(SchedulerError, match="no Dask scheduler answered within 1 s"):
            run_sweep(spec, system, out, scheduler=address, log=lambda _: None, stream=open(os.devnull, "w"))
    assert _files(out) == before
    with pytest.raises(SchedulerError, match="not a Dask scheduler address"):
        run_sweep(spec, system, out, scheduler="notaurl", log=lambda _: None)
    assert _files(out) == before


@pytest.mark.parametrize("held", ["same", "parent", "child"])
def test_a_sweep_takes_the_tree_lock(built_fmus: Path, sweep_file, tmp_path: Path, held: str) -> None:
    out = tmp_path / "sweep"
    before = _older_sweep(out)
    spec, system = load_sweep(sweep_file(SWEEP), built_fmus)
    folder = {"same": out, "parent": tmp_path, "child": out / "run"}[held]
    with output_lock(folder), pytest.raises(OutputBusyError, match=f"pid {os.getpid()}"):
        run_sweep(spec, system, out, serial=True, log=lambda _: None, stream=open(os.devnull, "w"))
    assert _files(out) == before


def test_a_sweep_lists_its_files_and_resume_refuses_a_changed_journal(
    built_fmus: Path, sweep_file, tmp_path: Path
) -> None:
    import hashlib
    import json

    from softarm.orchestrator.outdir import OutputFolderError

    out = tmp_path / "sweep"
    spec, system = load_sweep(sweep_file(SWEEP), built_fmus)
    quiet = open(os.devnull, "w")
    run_sweep(spec, system, out, serial=True, draw=False, log=lambda _: None, stream=quiet)
    listed = json.loads((out / "metadata.json").read_text())["written"]
    assert set(listed) == {"rows.jsonl", "samples.csv", "samples.parquet"}
    for name, entry in listed.items():  # an independent digest of each listed file
        assert entry["sha256"] == hashlib.sha256((out / name).read_bytes()).hexdigest()
    journal = out / "rows.jsonl"
    journal.write_text(journal.read_text().splitlines(keepends=True)[0])  # its rows removed by hand
    with pytest.raises(OutputFolderError, match=r"rows\.jsonl changed after the run wrote it"):
        run_sweep(spec, system, out, serial=True, resume=True, log=lambda _: None, stream=quiet)


def test_a_sweep_refuses_a_folder_holding_other_files_untouched(
    built_fmus: Path, sweep_file, tmp_path: Path
) -> None:
    """A sweep replaces its whole folder: one that also holds a user's file is refused, never replaced."""
    out = tmp_path / "sweep"
    before = _older_sweep(out)
    (out / "notes.txt").write_text("mine\n")
    spec, system = load_sweep(sweep_file(SWEEP), built_fmus)
    with pytest.raises(
        runner.SweepTableError, match=r"holds notes\.txt but no softarm sweep there wrote them"
    ):
        run_sweep(spec, system, out, serial=True, log=lambda _: None, stream=open(os.devnull, "w"))
    assert _files(out) == {**before, "notes.txt": b"mine\n"}
    assert not list(tmp_path.glob("sweep.partial-*"))


def test_a_kill_inside_the_exchange_without_atomic_swap_is_completed_by_the_next_sweep(
    built_fmus: Path, sweep_file, tmp_path: Path
) -> None:
    """Where the file system has no atomic swap, a sweep killed (SIGKILL) while exchanging the entries
    of its folder leaves a mix of both sweeps there; the next sweep into it completes the exchange (the
    new sweep was complete before it began) and says so, then runs."""
    import json
    import signal
    import subprocess
    import sys
    import time

    from softarm.orchestrator.outdir import check_written

    out = tmp_path / "sweep"
    first = sweep_file(SWEEP)
    second = sweep_file(SWEEP.replace("11.0", "10.0"))
    command = [sys.executable, "-m", "softarm", "sweep"]
    done = subprocess.run(
        [*command, str(first), "--out", str(out), "--serial"], capture_output=True, text=True
    )
    assert done.returncode == 0, done.stderr
    ready = tmp_path / "ready"
    env = {
        **os.environ,
        "SOFTARM_TEST_NO_SWAP": "1",
        "SOFTARM_TEST_PAUSE": "exchange",
        "SOFTARM_TEST_PAUSE_FILE": str(ready),
    }
    proc = subprocess.Popen(
        [*command, str(second), "--out", str(out), "--serial", "--no-figures"],
        stderr=subprocess.DEVNULL,
        env=env,
    )
    try:
        deadline = time.monotonic() + 600  # s: generous, the machine may be busy
        while not ready.exists() and proc.poll() is None and time.monotonic() < deadline:
            time.sleep(0.01)  # polling for the ready file of the test hook
        assert proc.poll() is None
        os.kill(proc.pid, signal.SIGKILL)
        assert proc.wait(timeout=600) == -signal.SIGKILL
    finally:
        if proc.poll() is None:
            proc.kill()
    assert (tmp_path / ".sweep.exchange").is_file() and out.is_dir()
    spec, system = load_sweep(second, built_fmus)
    said: list[str] = []
    again = run_sweep(
        spec, system, out, serial=True, resume=True, draw=False, log=said.append, stream=open(os.devnull, "w")
    )
    assert any("completed the exchange of results that a killed process left half done" in s for s in said)
    assert not (tmp_path / ".sweep.exchange").exists()
    # the repaired folder is the second sweep, complete: --resume finds both of its rows done
    assert f"resuming from {out}: 2 of 2 samples are done, 0 to run" in said, said
    assert again.ok == 2 and again.out_dir == out
    meta = json.loads((out / "metadata.json").read_text())
    assert meta["complete"] is True and meta["status"] == "ok"
    check_written(out)
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(("sweep.partial-", "sweep.replaced-"))]


def test_a_sweep_that_fails_while_writing_keeps_its_rows_beside_the_older_sweep(
    built_fmus: Path, sweep_file, tmp_path: Path, monkeypatch
) -> None:
    """A full disk while the table is written: the older sweep stays, byte for byte; the rows so far
    stay in the partial folder, whose metadata.json says why, and the message names it."""
    import json

    out = tmp_path / "sweep"
    before = _older_sweep(out)
    spec, system = load_sweep(sweep_file(SWEEP), built_fmus)

    def disk_full(*args, **kwargs):
        raise OSError(28, "No space left on device")  # ENOSPC, as a full disk reports it

    monkeypatch.setattr(runner, "write_table", disk_full)
    said: list[str] = []
    with pytest.raises(OSError, match="No space left on device"):
        run_sweep(spec, system, out, serial=True, log=said.append, stream=open(os.devnull, "w"))
    assert _files(out) == before
    [partial] = tmp_path.glob("sweep.partial-*")
    meta = json.loads((partial / "metadata.json").read_text())
    assert meta["status"] == "error" and meta["complete"] is False and "No space left" in meta["study_error"]
    assert len((partial / "rows.jsonl").read_text().splitlines()) == 3  # the header and both rows
    assert any(f"the sweep's rows so far are in {partial}" in s and "untouched" in s for s in said), said


def test_resume_names_a_partial_sweep_whose_journal_is_gone(tmp_path: Path) -> None:
    """A partial folder an interrupted sweep left, its rows.jsonl removed since: --resume says that it
    found it and why it cannot continue from it, not that there was no earlier run."""
    from softarm.orchestrator.study.sweep.runner import resumed_rows
    from softarm.orchestrator.study.sweep.table import SweepTableError

    out = tmp_path / "sweep"
    partial = tmp_path / "sweep.partial-20261224T000000.000000Z"
    partial.mkdir()
    (partial / "metadata.json").write_text(json.dumps({"sweep": "s.toml", "sha256": "0" * 64}))
    (partial / "samples.csv").write_text("id,status\n0,ok\n")
    with pytest.raises(SweepTableError, match=rf"{partial.name} beside .* hold no rows\.jsonl"):
        resumed_rows(out, "0" * 64, True)
    partial.rename(tmp_path / "elsewhere")  # without it: no earlier run, as before
    with pytest.raises(SweepTableError, match=r"holds no rows\.jsonl \(no earlier run of this sweep\)"):
        resumed_rows(out, "0" * 64, True)

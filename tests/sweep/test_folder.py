"""A sweep's folder: one lock per tree with runs, and an older sweep untouched until the new one starts.

The older sweep is the files a sweep leaves (its journal's header line marks it as softarm's); the new
sweep is refused, or cannot reach its scheduler, and every byte of the older one must stay.
"""

from __future__ import annotations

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

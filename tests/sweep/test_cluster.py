"""Sweeps through a real Dask cluster of separate processes (``dask scheduler``, two ``dask worker``).

Every comparison of metrics is exact (``check_exact=True``, no tolerance): a sample is the same
co-simulation whichever process runs it, so its metrics must be bit-identical.
"""

from __future__ import annotations

import json
import os
import subprocess
from pathlib import Path

import pandas as pd
from softarm.orchestrator.study.sweep.description import load_sweep
from softarm.orchestrator.study.sweep.runner import run_sweep
from softarm.orchestrator.study.sweep.table import PARQUET_NAME, RUN_COLUMNS

TIMEOUT = 900  # s: a whole sweep on a busy machine


def _sweep(path: Path, out: Path, fmus: Path, **kwargs):
    spec, system = load_sweep(path, fmus)
    return run_sweep(
        spec, system, out, draw=False, log=lambda _: None, stream=open(os.devnull, "w"), **kwargs
    )


def _same(a: pd.DataFrame, b: pd.DataFrame) -> None:
    pd.testing.assert_frame_equal(
        a.drop(columns=list(RUN_COLUMNS)), b.drop(columns=list(RUN_COLUMNS)), check_exact=True
    )


def test_cluster_sweep_equals_the_serial_sweep(
    dask_cluster: str, built_fmus: Path, sweep_file, tmp_path
) -> None:
    path = sweep_file(
        'base = "default"\nset = { "experiment.stop" = 0.5 }\n'
        '[grid]\n"controller.Lambda1" = [8.0, 12.0]\n'
        "[random]\nseed = 11\nsamples = 3\nlatin_hypercube = true\n"
        '[random.parameters]\n"plant.m2" = { relative = 0.2 }\n'
        '"plant.K1" = { relative = 0.1, distribution = "normal" }\n'
    )
    on_dask = _sweep(path, tmp_path / "dask", built_fmus, scheduler=dask_cluster)
    serial = _sweep(path, tmp_path / "serial", built_fmus, serial=True)
    assert (on_dask.ok, on_dask.failed, on_dask.lost, on_dask.not_run) == (6, 0, 0, 0)
    _same(on_dask.frame, serial.frame)
    assert on_dask.frame["worker"].nunique() == 2  # both worker processes ran samples
    assert serial.frame["worker"].nunique() == 1
    # the table reads back with one line of pandas, equal to what was computed
    _same(pd.read_parquet(tmp_path / "dask" / PARQUET_NAME), on_dask.frame)
    meta = json.loads((tmp_path / "dask" / "metadata.json").read_text())
    assert meta["execution"]["scheduler"] == dask_cluster
    assert meta["counts"] == {"samples": 6, "ok": 6, "failed": 0, "lost": 0, "not_run": 0}
    assert set(meta["fmus"]) == {"plant", "controller"} and len(meta["fmus"]["plant"]["sha256"]) == 64


def test_samples_run_in_batches_give_the_serial_sweep(
    dask_cluster: str, built_fmus: Path, sweep_file, tmp_path, monkeypatch
) -> None:
    from softarm.orchestrator.study.sweep import runner

    # batches as long as the samples left allow (each worker thread's share), whatever a sample takes
    monkeypatch.setattr(runner, "_BATCH_S", 1e9)
    path = sweep_file(
        'base = "default"\nset = { "experiment.stop" = 0.2 }\n'
        '[grid]\n"controller.Lambda1" = [8.0, 9.0, 10.0, 11.0, 12.0, 13.0, 14.0, 15.0]\n'
        '"plant.m2" = [0.7, 0.9]\n'
    )
    batched = _sweep(path, tmp_path / "batched", built_fmus, scheduler=dask_cluster)
    assert (batched.ok, batched.failed, batched.lost, batched.not_run) == (16, 0, 0, 0)
    meta = json.loads((tmp_path / "batched" / "metadata.json").read_text())
    assert meta["execution"]["batches"] < 16  # some task ran several samples
    assert list(batched.frame["attempts"]) == [1] * 16
    _same(batched.frame, _sweep(path, tmp_path / "serial", built_fmus, serial=True).frame)
    # every sample is in the journal once
    lines = (tmp_path / "batched" / "rows.jsonl").read_text().splitlines()[1:]
    assert sorted(json.loads(line)["sample"] for line in lines) == list(range(16))


def test_a_killed_worker_has_its_sample_retried(
    dask_cluster: str,
    built_fmus: Path,
    sweep_file,
    tmp_path: Path,
    kill_worker,
    sweep_cli,
    sweep_events_digest,
) -> None:
    # sample 2 is a long one (6 s simulated): it is still running when its worker is killed
    path = sweep_file(
        'base = "default"\n[grid]\n"experiment.stop" = [0.5, 6.0]\n"controller.Lambda1" = [9.0, 11.0]\n'
    )
    digest = sweep_events_digest(path, built_fmus)
    out = tmp_path / "killed"
    cli = subprocess.Popen(
        sweep_cli(path, out, "--scheduler", dask_cluster, "--no-figures"),
        stderr=subprocess.PIPE,
        text=True,
    )
    killed = kill_worker(dask_cluster, digest, 2, cli)
    _, err = cli.communicate(timeout=TIMEOUT)
    assert killed is not None, err
    assert cli.returncode == 0, err
    table = pd.read_parquet(out / PARQUET_NAME)
    assert list(table["status"]) == ["ok"] * 4, table[["status", "error"]]
    assert table.loc[2, "attempts"] == 2  # the retry is recorded
    assert not table.loc[2, "worker"].endswith(f":{killed}")  # another process finished it
    assert "4 ok, 0 failed, 0 lost; 0 not run" in err
    serial = _sweep(path, tmp_path / "serial", built_fmus, serial=True)
    _same(table, serial.frame)


def test_a_failing_sample_is_a_row_with_its_error(dask_cluster: str, sweep_file, tmp_path, sweep_cli) -> None:
    # a link-2 mass of 30 kg (nominal 0.8) drives joint 2 out of its range in about 0.1 s
    path = sweep_file(
        'base = "default"\nset = { "experiment.stop" = 1.0 }\n[grid]\n"plant.m2" = [0.8, 30.0]\n'
    )
    out = tmp_path / "failing"
    proc = subprocess.run(
        sweep_cli(path, out, "--scheduler", dask_cluster),
        capture_output=True,
        text=True,
        timeout=TIMEOUT,
    )
    assert proc.returncode == 1, proc.stderr
    assert "1 ok, 1 failed, 0 lost; 0 not run" in proc.stderr
    table = pd.read_csv(out / "samples.csv")
    assert list(table["status"]) == ["ok", "error"]
    assert "joint 2 angle" in table.loc[1, "error"] and "left its admissible range" in table.loc[1, "error"]
    assert (
        table.loc[1, "q1_err_max_0_1"] != table.loc[1, "q1_err_max_0_1"]
    )  # NaN: no metrics for a failed run
    assert (out / "fig_failures.png").is_file()


def test_workers_are_recycled_after_n_samples(
    dask_cluster: str, built_fmus: Path, sweep_file, tmp_path
) -> None:
    path = sweep_file(
        'base = "default"\nset = { "experiment.stop" = 0.5 }\nrecycle_after = 1\n'
        '[grid]\n"controller.Lambda1" = [8.0, 10.0, 12.0]\n'
    )
    recycled = _sweep(path, tmp_path / "recycled", built_fmus, scheduler=dask_cluster)
    assert recycled.ok == 3
    assert recycled.frame["worker"].nunique() == 3  # every sample ran in a fresh process
    meta = json.loads((tmp_path / "recycled" / "metadata.json").read_text())
    assert meta["execution"]["recycled_workers"] == 3
    _same(recycled.frame, _sweep(path, tmp_path / "serial", built_fmus, serial=True).frame)

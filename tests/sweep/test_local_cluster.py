"""softarm's local Dask cluster: workers launched before the scheduler listens, and the way back when
the port picked for it is taken meanwhile."""

from __future__ import annotations

import socket

import dask.config
from softarm.orchestrator.study.sweep.cluster import local_cluster
from softarm.orchestrator.study.sweep.launch import HOST, launch_workers
from softarm.orchestrator.study.sweep.runner import _LOCAL_CLUSTER_CONFIG

PRELOAD = ("softarm.orchestrator.study.sweep.worker_setup",)


def _workers_config(client) -> dict:
    import dask as worker_dask  # the name the function is pickled with: resolved in the worker

    return client.run(
        lambda: (
            worker_dask.config.get("distributed.scheduler.allowed-failures"),
            worker_dask.config.get("distributed.worker.multiprocessing-method"),
        )
    )


def _frozen_objects(client) -> dict:
    import gc as worker_gc  # resolved in the worker

    return client.run(worker_gc.get_freeze_count)


def test_launched_workers_join_their_scheduler() -> None:
    with dask.config.set(_LOCAL_CLUSTER_CONFIG):
        launched = launch_workers(2, PRELOAD)
    with dask.config.set(_LOCAL_CLUSTER_CONFIG):
        cluster, client = local_cluster(2, PRELOAD, launched)
    try:
        assert cluster.scheduler_address == launched.address
        assert len(client.nthreads()) == 2
        # the sweep's configuration reached the workers through their nannies
        assert set(_workers_config(client).values()) == {
            (
                _LOCAL_CLUSTER_CONFIG["distributed.scheduler.allowed-failures"],
                _LOCAL_CLUSTER_CONFIG["distributed.worker.multiprocessing-method"],
            )
        }
        # the preload froze what each worker imported out of the garbage collector's walks: Dask's,
        # fmpy's, numpy's and softarm's objects, about 72 000 (after importing numpy alone, 19 000)
        frozen = _frozen_objects(client)
        assert all(count > 50_000 for count in frozen.values()), frozen
    finally:
        client.close()
        cluster.close()
    assert all(w.process.poll() is not None for w in launched.workers)  # closed with the cluster


def test_a_port_taken_meanwhile_starts_the_cluster_without_the_launched_workers() -> None:
    with dask.config.set(_LOCAL_CLUSTER_CONFIG):
        launched = launch_workers(1, PRELOAD)
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as taker:
        taker.bind((HOST, launched.port))  # another program took the port before the scheduler
        taker.listen()
        with dask.config.set(_LOCAL_CLUSTER_CONFIG):
            cluster, client = local_cluster(1, PRELOAD, launched)
        try:
            assert cluster.scheduler_address != launched.address
            assert len(client.nthreads()) == 1
            assert all(w.process.poll() is not None for w in launched.workers)  # killed
        finally:
            client.close()
            cluster.close()


def test_the_dashboard_is_drawn_when_started() -> None:
    import time
    import urllib.error
    import urllib.request

    from softarm.orchestrator.study.sweep.cluster import start_dashboard

    def status(link: str) -> int:
        try:
            return urllib.request.urlopen(link, timeout=30).status
        except urllib.error.HTTPError as exc:
            return exc.code

    with dask.config.set(_LOCAL_CLUSTER_CONFIG):
        cluster, client = local_cluster(1, PRELOAD)
    try:
        link = client.dashboard_link  # listening from the start, its pages not drawn yet
        assert status(link) == 404
        assert start_dashboard(cluster)
        deadline = time.monotonic() + 120  # added on the scheduler's event loop: wait for it
        while status(link) != 200 and time.monotonic() < deadline:
            time.sleep(0.1)
        assert status(link) == 200
    finally:
        client.close()
        cluster.close()


def test_a_sweep_on_the_local_cluster_leaves_no_temporary_file(
    built_fmus, sweep_file, sweep_cli, tmp_path
) -> None:
    """The workers are killed when the sweep ends, so their own clean-up never runs: what they unpack
    (each FMU they keep between samples) goes into a folder of each worker's own, removed with it. In
    the sweep's temporary folder (``TMPDIR``) there are then only the two caches kept on purpose:
    the FMU files by their sha256 (with fmpy's verdicts), which the workers found there, and Dask's
    scratch space."""
    import os
    import subprocess

    temp = tmp_path / "tmp"
    temp.mkdir()
    path = sweep_file(
        'base = "default"\nset = { "experiment.stop" = 0.05 }\nmetrics = ["AC_all"]\n'
        '[grid]\n"controller.Lambda1" = [8.0, 9.0, 10.0, 11.0]\n'
    )
    proc = subprocess.run(
        sweep_cli(path, tmp_path / "out", "--workers", "2", "--no-figures"),
        capture_output=True, text=True, timeout=600, check=False, env={**os.environ, "TMPDIR": str(temp)},
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    assert "4 ok" in proc.stderr, proc.stderr
    fmus = temp / f"softarm-sweep-fmus-{os.getuid()}"
    assert sorted(p.name for p in temp.iterdir()) == ["dask-scratch-space", fmus.name]
    kept = sorted(p.suffix for p in fmus.iterdir())
    assert kept == [".fmu", ".fmu", ".valid", ".valid"], kept  # plant, controller: no unpacked folder
    # Dask's own lock files only: no worker's folder (those are in the workers' own temporary folders)
    assert sorted(p.name for p in (temp / "dask-scratch-space").iterdir()) == ["global.lock", "purge.lock"]

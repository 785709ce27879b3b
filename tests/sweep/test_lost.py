"""A sample whose worker dies more often than the scheduler allows is recorded as lost; the sweep goes on.

The cluster's scheduler allows no failure (``distributed.scheduler.allowed-failures = 0``), so one
SIGKILL of the worker running the sample is enough.
"""

from __future__ import annotations

import subprocess
from pathlib import Path

import pandas as pd
from softarm.orchestrator.study.sweep.table import PARQUET_NAME


def test_a_sample_killed_beyond_the_allowed_failures_is_lost(
    built_fmus: Path,
    sweep_file,
    tmp_path: Path,
    kill_worker,
    start_strict_cluster,
    sweep_cli,
    sweep_events_digest,
) -> None:
    path = sweep_file('base = "default"\n[grid]\n"experiment.stop" = [0.5, 6.0]\n')
    digest = sweep_events_digest(path, built_fmus)
    out = tmp_path / "lost"
    cli = subprocess.Popen(
        sweep_cli(path, out, "--scheduler", start_strict_cluster, "--no-figures"),
        stderr=subprocess.PIPE,
        text=True,
    )
    killed = kill_worker(start_strict_cluster, digest, 1, cli)
    _, err = cli.communicate(timeout=900)
    assert killed is not None, err
    assert cli.returncode == 1, err
    assert "1 ok, 0 failed, 1 lost; 0 not run" in err, err
    table = pd.read_parquet(out / PARQUET_NAME)
    assert list(table["status"]) == ["ok", "lost"]
    assert "the worker running it died 1 times" in table.loc[1, "error"]

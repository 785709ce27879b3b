"""Serial sweeps (no Dask): full results kept per run, and the figures of grid and random sweeps."""

from __future__ import annotations

import os
from pathlib import Path

import pandas as pd
from softarm.orchestrator.study.sweep.description import load_sweep
from softarm.orchestrator.study.sweep.runner import run_sweep


def _run(path: Path, out: Path, fmus: Path):
    spec, system = load_sweep(path, fmus)
    with open(os.devnull, "w") as quiet:
        return run_sweep(spec, system, out, serial=True, log=lambda _: None, stream=quiet)


def test_grid_sweep_keeps_results_and_draws_heat_maps(built_fmus: Path, sweep_file, tmp_path: Path) -> None:
    path = sweep_file(
        'base = "default"\nset = { "experiment.stop" = 0.2 }\nkeep_results = true\n'
        'metrics = ["q1_err_max_0_0.2", "P_max", "AC_all"]\n'
        '[grid]\n"controller.Lambda1" = [8.0, 12.0]\n"controller.K_d1" = [1000.0, 1500.0]\n'
    )
    outcome = _run(path, tmp_path / "grid", built_fmus)
    assert outcome.ok == 4
    names = {p.name for p in outcome.files}
    assert {"fig_heatmap_q1_err_max_0_0_2.png", "fig_heatmap_P_max.png"} <= names
    assert "fig_failures.png" not in names  # every sample ok: no empty failures figure
    assert {"fig_metrics_controller_Lambda1.png", "fig_metrics_controller_K_d1.png"} <= names
    full = pd.read_parquet(tmp_path / "grid" / "runs" / "sample-00003.parquet")
    exchange = pd.read_parquet(tmp_path / "grid" / "runs" / "sample-00003-exchange.parquet")
    assert len(full) == len(exchange) == 201 and "plant.q1" in full.columns
    assert "controller.P1a" in full.columns
    assert list(outcome.frame.columns[-3:]) == ["q1_err_max_0_0.2", "P_max", "AC_all"]
    # a sample's metric is a function of its exchange table: the kept table gives it back exactly
    err = (exchange["q1d"] - exchange["q1"]).abs().max()
    assert err == outcome.frame.loc[3, "q1_err_max_0_0.2"]


def test_random_sweep_draws_histograms(built_fmus: Path, sweep_file, tmp_path: Path) -> None:
    path = sweep_file(
        'base = "default"\nset = { "experiment.stop" = 0.2 }\n'
        '[grid]\n"controller.stiffness_source" = ["estimate", "measured"]\n'
        '[random]\nseed = 5\nsamples = 2\n[random.parameters]\n"plant.R1" = { relative = 0.1 }\n'
    )
    outcome = _run(path, tmp_path / "random", built_fmus)
    assert outcome.ok == 4
    names = {p.name for p in outcome.files}
    assert {"fig_histograms.png", "fig_metrics_plant_R1.png"} <= names and "fig_failures.png" not in names
    frame = outcome.frame
    assert list(frame["plant.R1"].iloc[:2]) == list(frame["plant.R1"].iloc[2:])  # same draws per source

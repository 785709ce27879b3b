"""``softarm export-ssp`` then ``softarm run X.ssp``: the same exchange table as the TOML scenario run as
a Jacobi master, bit for bit, for every shipped scenario (the commands as a user types them)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from softarm.orchestrator.results import read_results
from softarm.orchestrator.study.app.cli import main

pytestmark = pytest.mark.interop

RUN = ["--no-companion", "--no-figures", "--jobs", "1", "--set", "experiment.stop=0.3"]
# the export is set up for Jacobi hosts: algorithm jacobi and the controller's delay compensation
AS_EXPORTED = ["--set", "experiment.algorithm=jacobi", "--set", "controller.delay_compensation=model"]
# the disturbance's first pulse moved into the short run, so that the pulse FMU's path is compared too
EXTRA = {"disturbance": ["--set", "pulse.start=0.1"]}


@pytest.fixture(scope="module")
def fmus_here(fmu_dir: Path, plant_fmu: Path, controller_fmu: Path) -> Path:
    from softarm.fmus.build import build_fmu, fmu_spec

    build_fmu(fmu_spec("TorquePulse"), fmu_dir)
    return fmu_dir


@pytest.mark.parametrize("name", ["default", "constant-stiffness", "disturbance"])
def test_export_then_run_gives_the_toml_scenarios_exchange_table(
    name: str, fmus_here: Path, tmp_path: Path, monkeypatch
) -> None:
    monkeypatch.setattr("softarm.orchestrator.study.runs.default_fmu_dir", lambda: fmus_here)
    extra = EXTRA.get(name, [])
    ssp = tmp_path / f"{name}.ssp"
    assert main(["export-ssp", name, str(ssp), *extra]) == 0
    assert main(["run", name, "--out", str(tmp_path / "toml"), *RUN, *AS_EXPORTED, *extra]) == 0
    assert main(["run", str(ssp), "--out", str(tmp_path / "ssp"), *RUN]) == 0
    meta = json.loads((tmp_path / "ssp" / "metadata.json").read_text())
    assert meta["algorithm"] == "jacobi" and meta["rows"] == 301
    # bit for bit: the same FMU files, parameters and loop (no tolerance)
    toml_table = (tmp_path / "toml" / "exchange.npz").read_bytes()  # the same table: the same bytes
    assert (tmp_path / "ssp" / "exchange.npz").read_bytes() == toml_table
    if name == "disturbance":  # the pulse reached the plant in this window
        assert np.any(read_results(tmp_path / "ssp")["plant.tau_ext1"] != 0.0)
    if name == "default":  # the comparison can fail: the Gauss-Seidel run of the scenario differs
        assert main(["run", name, "--out", str(tmp_path / "gs"), *RUN]) == 0
        assert (tmp_path / "gs" / "exchange.npz").read_bytes() != toml_table

"""Writing and reading results files."""

from __future__ import annotations

import json

import numpy as np
import pytest
from softarm.orchestrator.errors import OrchestratorError, SimulationError
from softarm.orchestrator.master import simulate
from softarm.orchestrator.results import (
    CSV_NAME,
    RESULTS_NAME,
    UNITS_NAME,
    Results,
    read_results,
    write_results,
)


def test_round_trip_is_exact(tmp_path):
    rng = np.random.default_rng(1)
    data = np.column_stack([np.arange(5) * 0.1, rng.normal(size=(5, 2))])
    data[2, 1] = np.nan
    res = Results(("time", "plant.q1", "controller.P1a"), ("s", "rad", None), data)
    binary = write_results(res, tmp_path / "run", csv=True)
    assert binary == tmp_path / "run" / RESULTS_NAME
    csv = tmp_path / "run" / CSV_NAME
    assert csv.read_text().splitlines()[0] == "time,plant.q1,controller.P1a"
    assert json.loads((tmp_path / "run" / UNITS_NAME).read_text()) == {
        "time": "s",
        "plant.q1": "rad",
        "controller.P1a": None,
    }
    back = read_results(tmp_path / "run")  # results.npz: every bit
    assert back.columns == res.columns and back.units == res.units
    assert np.array_equal(back.data.view(np.int64), res.data.view(np.int64))
    # the shortest round-trip text reads back as the same float64 (NaN as NaN)
    np.testing.assert_array_equal(read_results(csv).data, res.data)
    np.testing.assert_array_equal(back["plant.q1"], data[:, 1])
    with pytest.raises(KeyError, match="no column 'q3'"):
        back["q3"]


def test_a_failed_run_writes_the_rows_it_has(tmp_path, make_system, make_integrator, make_negator):
    plant = make_integrator()
    plant._step_fn = lambda t, h, i: {"x": np.inf if t >= 1.5 else 0.25}
    with pytest.raises(SimulationError) as info:
        simulate(make_system(), {"plant": plant, "controller": make_negator()})
    write_results(info.value.result, tmp_path)
    back = read_results(tmp_path / RESULTS_NAME)
    np.testing.assert_array_equal(back.time, [0.0, 0.5, 1.0])  # rows before t_3 = 1.5, exact
    assert back.columns == info.value.result.columns


def test_empty_results_and_bad_files(tmp_path):
    write_results(Results(("time", "a.x"), ("s", None), np.empty((0, 2))), tmp_path)
    assert len(read_results(tmp_path)) == 0
    (tmp_path / "bad.csv").write_text("time,a.x\n0.0,1.0,2.0\n")
    with pytest.raises(OrchestratorError, match="3 values per row but 2 column names"):
        read_results(tmp_path / "bad.csv")

"""A run's metadata.json is assembled by one function (``provenance.run_metadata``): its entries and
their order are pinned here, for a run written to disk and for one kept in memory."""

from __future__ import annotations

import json
from pathlib import Path

PROVENANCE = [
    "scenario", "created", "command", "status", "error", "time_reached", "rows", "rows_from_snapshot",
    "last_row_time", "messages",
    "conversions", "algorithm", "step", "start", "stop", "wall_time_s", "stepping_wall_time_s", "fmus",
    "held_inputs", "system",
]  # fmt: skip
WRITTEN = ["write_error", "complete", "files", "not_written", "pid", "timings"]


def _system(plant_fmu: Path):
    from softarm.orchestrator.system import system_from_dict

    return system_from_dict(
        {"components": {"arm": {"fmu": str(plant_fmu)}}, "experiment": {"stop": 0.01, "step": 0.001}}
    )


def test_a_written_run_has_its_entries_in_one_order(plant_fmu: Path, tmp_path: Path) -> None:
    from softarm.orchestrator.runner import execute_run
    from softarm.orchestrator.study.products import RUN_PRODUCTS

    out = tmp_path / "run"
    out.mkdir()
    _, _, meta = execute_run(_system(plant_fmu), out, "one arm", products=RUN_PRODUCTS, command=["x", "y"])
    on_disk = json.loads((out / "metadata.json").read_text(encoding="utf-8"))
    assert list(on_disk) == [*PROVENANCE, "exchange", "versions", *WRITTEN]
    assert on_disk == json.loads(json.dumps(meta))  # the file holds what the run returned
    assert on_disk["command"] == ["x", "y"] and on_disk["files"] == ["results.npz", "units.json"]
    assert on_disk["complete"] is True and on_disk["write_error"] is None and on_disk["not_written"] == []
    assert on_disk["fmus"]["arm"]["generation_tool"].startswith("PythonFMU")  # read by fmu_interface


def test_a_run_in_memory_lists_no_files(plant_fmu: Path) -> None:
    from softarm.orchestrator.master import simulate
    from softarm.orchestrator.provenance import run_metadata

    system = _system(plant_fmu)
    meta = run_metadata(system, "one arm", simulate(system), 0.0)
    assert list(meta) == [*PROVENANCE, "versions", "files"] and meta["files"] == []


def test_a_stop_while_writing_sets_the_status_and_says_where(plant_fmu: Path) -> None:
    from softarm.orchestrator.master import simulate
    from softarm.orchestrator.provenance import RunWriting, run_metadata

    system = _system(plant_fmu)
    results = simulate(system)
    why = "interrupted by SIGINT while writing the files (not written: exchange.csv)"
    cut = RunWriting(files=["results.csv"], not_written=["exchange.csv"], interrupted=why)
    meta = run_metadata(system, "one arm", results, 0.0, writing=cut)
    assert (meta["status"], meta["error"], meta["complete"]) == ("interrupted", {"message": why}, False)
    failed = run_metadata(system, "one arm", results, 0.0, writing=RunWriting(write_error="disk full"))
    assert (failed["status"], failed["error"], failed["write_error"]) == (
        "error",
        {"message": "disk full"},
        "disk full",
    )

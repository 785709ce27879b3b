"""A sweep from a snapshot: each sample steps from the snapshot's time only, and its table equals the
same samples run from 0, bit for bit.

The sweep varies the plant's external torque ``tau_ext1``, an input no connection drives in the default
study (held at 0): from the snapshot at 1 s each sample sets it once the state is restored, so the
torque acts from step 1000 on. The same samples from 0 are runs where a TorquePulse FMU drives that
input with a pulse that starts between t = 0.999 s and 1 s and outlasts the run: the plant receives 0.0
before step 1000 and the amplitude from step 1000 on, exactly as from the snapshot. The metrics
compared are those of the rows after the snapshot (the error window [1.5, 2] s, the final estimate
error, the controller's counters, which the FMU state carries), and those that look before it (the
window [0, 1] s, the pressures' extremes, the stiffness errors, AC4 and AC6), which a sample from the
snapshot computes on the whole table (the rows before 1 s come from the snapshot); ``np.array_equal``
(identity): the plant and controller make the same calls with the same values on the same states.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest
from softarm.orchestrator.study.sweep.description import SweepDescriptionError, load_sweep
from softarm.orchestrator.study.sweep.runner import run_sweep

import softarm

METRICS = [
    "q1_err_max_1.5_2",
    "q2_err_max_1.5_2",
    "q1_err_rms_1.5_2",
    "q2_err_rms_1.5_2",
    "pihat_err_final",
    "n_saturated",
    "n_nu_clamped",
]
TORQUES = [0.0, 0.4, -0.6]

#: the default study with the torque from a TorquePulse FMU, the benchmark's too (the samples from 0)
PULSED = Path(__file__).resolve().parents[2] / "benchmarks" / "pulsed.toml"
ONSET = 0.9995  # s: the pulse's start, between t = 0.999 s and the snapshot's 1 s


def _sweep(path: Path, out: Path, fmus: Path):
    spec, system = load_sweep(path, fmus)
    with open(os.devnull, "w") as quiet:
        outcome = run_sweep(spec, system, out, serial=True, log=lambda _: None, stream=quiet)
    assert outcome.ok == len(TORQUES), outcome.frame
    return outcome.frame


@pytest.fixture(scope="module")
def snapshot(built_fmus: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    study = softarm.run(set={"experiment.stop": 2.0}, companion=False, snapshot_at=1.0)
    return study.snapshots[0].write(tmp_path_factory.mktemp("snap") / "at1.snapshot")


def _both(snapshot: Path, sweep_file, tmp_path: Path, fmus: Path, names: list[str], window: str):
    """The sweep of :data:`TORQUES` from the snapshot and the same samples from 0 (pulsed)."""
    metrics = ", ".join(f'"{m}"' for m in names)
    values = ", ".join(map(repr, TORQUES))
    late = sweep_file(
        f'base = "default"\nset = {{ "experiment.stop" = 2.0 }}\nfrom_snapshot = "{snapshot}"\n'
        f"metrics = [{metrics}]\nwindows = [{window}]\n"
        f'[grid]\n"plant.tau_ext1" = [{values}]\n'
    )
    whole = sweep_file(
        f'base = "{PULSED}"\nset = {{ "experiment.stop" = 2.0, "pulse.start" = {ONSET!r} }}\n'
        f"metrics = [{metrics}]\nwindows = [{window}]\n"
        f'[grid]\n"pulse.amplitude1" = [{values}]\n'
    )
    return _sweep(late, tmp_path / "late", fmus), _sweep(whole, tmp_path / "whole", fmus)


def test_sweep_from_a_snapshot_equals_the_samples_from_zero(
    built_fmus: Path, snapshot: Path, sweep_file, tmp_path: Path
) -> None:
    from_snapshot, from_zero = _both(snapshot, sweep_file, tmp_path, built_fmus, METRICS, "[1.5, 2.0]")
    assert np.array_equal(from_snapshot[METRICS].to_numpy(), from_zero[METRICS].to_numpy())
    # the torque matters: the samples differ from one another
    assert len(set(from_snapshot["q1_err_max_1.5_2"])) == len(TORQUES)
    # the API's from_snapshot gives the same table as the description's key
    api = softarm.sweep(
        {
            "base": "default",
            "set": {"experiment.stop": 2.0},
            "metrics": METRICS,
            "windows": [[1.5, 2.0]],
            "grid": {"plant.tau_ext1": TORQUES},
        },
        serial=True,
        from_snapshot=snapshot,
    )
    assert np.array_equal(api[METRICS].to_numpy(), from_snapshot[METRICS].to_numpy())


BEFORE = ["q1_err_max_0_1", "q2_err_rms_0_1", "S1_err_settled", "P_max", "P_min", "AC4", "AC6"]


def test_metrics_that_look_before_the_snapshot_see_the_whole_run(
    built_fmus: Path, snapshot: Path, sweep_file, tmp_path: Path
) -> None:
    from_snapshot, from_zero = _both(snapshot, sweep_file, tmp_path, built_fmus, BEFORE, "[0.0, 1.0]")
    got, want = from_snapshot[BEFORE].to_numpy(), from_zero[BEFORE].to_numpy()
    assert np.array_equal(got, want, equal_nan=True)  # identity (NaN: a check that does not apply)
    # the window [0, 1] s lies wholly before the snapshot: a number, the same for every torque
    window = from_snapshot["q1_err_max_0_1"].to_numpy()
    assert np.all(np.isfinite(window)) and np.all(window == window[0]) and window[0] > 0
    assert np.all(np.isfinite(from_snapshot["AC6"]))  # AC6 applies: its ideal response starts at t0


def test_a_sweep_from_a_snapshot_varies_only_what_may_change(
    built_fmus: Path, snapshot: Path, sweep_file
) -> None:
    path = sweep_file(
        f'base = "default"\nset = {{ "experiment.stop" = 2.0 }}\nfrom_snapshot = "{snapshot}"\n'
        '[grid]\n"controller.Lambda1" = [8.0, 12.0]\n"experiment.step" = [0.002]\n'
    )
    with pytest.raises(SweepDescriptionError) as refused:
        load_sweep(path, built_fmus)
    problems = refused.value.problems
    assert problems[0].startswith("controller.Lambda1: cannot vary in a sweep from a snapshot: ")
    assert "it is a fixed parameter" in problems[0]
    assert problems[1].startswith("experiment.step: cannot vary in a sweep from a snapshot: ")
    assert len(problems) == 2
    driven = sweep_file(
        f'base = "default"\nset = {{ "experiment.stop" = 2.0 }}\nfrom_snapshot = "{snapshot}"\n'
        '[grid]\n"plant.P1a" = [1e5]\n'
    )
    with pytest.raises(SweepDescriptionError, match=r"grid.plant.P1a: unknown parameter"):
        load_sweep(driven, built_fmus)  # a driven input is no parameter, from a snapshot or not
    other = sweep_file(
        f'base = "disturbance"\nfrom_snapshot = "{snapshot}"\n[grid]\n"experiment.stop" = [1.5, 2.0]\n'
    )
    with pytest.raises(SweepDescriptionError, match=r"from_snapshot: .*a snapshot of another system"):
        load_sweep(other, built_fmus)

"""FMU state files between fmusim (the Reference-FMUs' C host) and softarm's master, both ways.

fmusim writes an FMU's serialized state to ``--final-fmu-state-file`` and reads one with
``--initial-fmu-state-file``: the bytes of ``fmi2SerializeFMUstate``, nothing else, which is what a
softarm snapshot keeps as ``fmu-states/<instance>.fmustate``. Here the plant of a snapshot at 1 s goes
to fmusim, which makes the next step with the inputs the master applied there and writes its state,
which seeds the plant of a master run starting at 1 s + h: its first row must be the uninterrupted
run's row there, bit for bit (the same doubles through two hosts' set and get of the state). The step
is h = 2**-10 s, for which fmusim's step size ``(t + h) - t`` is h exactly.

fmusim is not packaged: the test runs where it is installed (on ``PATH``, or ``SOFTARM_FMUSIM`` names
it) and is skipped elsewhere, saying so.
"""

from __future__ import annotations

import os
import shutil
import subprocess
from pathlib import Path

import pytest

PRESSURES = ("P1a", "P1b", "P2a", "P2b")
STATES = ("q1", "q2", "q1dot", "q2dot")


@pytest.fixture(scope="module")
def fmusim() -> str:
    found = os.environ.get("SOFTARM_FMUSIM") or shutil.which("fmusim")
    if not found:
        pytest.skip("fmusim is not installed (not on PATH, SOFTARM_FMUSIM not set)")
    return found


def test_states_go_to_fmusim_and_back(
    fmusim: str, fmu_dir: Path, plant_fmu: Path, controller_fmu, tmp_path
) -> None:
    from softarm.orchestrator.hostenv import host_process_environment
    from softarm.orchestrator.master import simulate
    from softarm.orchestrator.study.runs import load_scenario
    from softarm.orchestrator.system import apply_overrides

    system, _ = load_scenario("default", fmu_dir)
    # a step of 2**-10 s: fmusim steps by (t + h) - t, which is h only for such a step at t = 1 s
    h = 2.0**-10
    system = apply_overrides(
        system, [f"experiment.step={h!r}", f"controller.T={h!r}", "experiment.stop=1.125"]
    )
    whole = simulate(system, validate=False)
    (snap,) = simulate(system, validate=False, snapshot_at=[1.0]).snapshots
    k = snap.step
    state_in = tmp_path / "plant.fmustate"
    state_in.write_bytes(snap.component("plant").state)
    inputs = tmp_path / "inputs.csv"
    values = ",".join(repr(float(whole[f"plant.{p}"][k])) for p in PRESSURES)
    inputs.write_text(f"time,{','.join(PRESSURES)}\n1.0,{values}\n{1 + h!r},{values}\n", encoding="ascii")
    state_out = tmp_path / "after.fmustate"
    command = [
        fmusim,
        "--interface-type", "cs",
        "--initial-fmu-state-file", str(state_in),
        "--final-fmu-state-file", str(state_out),
        "--input-file", str(inputs),
        "--start-time", "1.0",
        "--stop-time", repr(1 + h),
        "--output-interval", repr(h),
        "--output-file", str(tmp_path / "out.csv"),
        str(plant_fmu),
    ]  # fmt: skip
    done = subprocess.run(
        command, env=host_process_environment(), capture_output=True, text=True, timeout=120
    )
    assert done.returncode == 0, done.stdout + done.stderr
    later = apply_overrides(system, [f"experiment.start={1 + h!r}"])
    seeded = simulate(later, validate=False, initial_states={"plant": state_out.read_bytes()})
    assert seeded.error is None
    for name in STATES:  # identity: the state fmusim stepped and wrote is the master's next one
        assert seeded[f"plant.{name}"][0] == whole[f"plant.{name}"][k + 1], name
    assert seeded.time[0] == whole.time[k + 1]  # 1 + h, and 0 + 1025 h: the same double

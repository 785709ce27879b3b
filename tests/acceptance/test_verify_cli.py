"""``softarm verify``'s exit status, both ways, through the real command in a subprocess.

``.ci/run`` relies on it: 0 only when all of AC1-AC10 pass, 1 when one fails. The passing folder holds
the no-FMI loop's exchange tables (a folder without metadata.json is verified as it is, README "softarm
verify"); the failing ones differ from it in one value. AC8's counters come from a real co-simulated run.
"""

from __future__ import annotations

import itertools
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from softarm.orchestrator.outdir import record_written
from softarm.orchestrator.results import read_columns, write_columns
from softarm.orchestrator.study.acceptance import TABLE_WIDTH
from softarm.orchestrator.study.direct import (
    EXCHANGE_COLUMNS,
    constant_stiffness,
    run_direct,
    write_exchange_csv,
)

REPO = Path(__file__).resolve().parents[2]


def softarm(*args: str) -> subprocess.CompletedProcess:
    """The installed command's entry point in a fresh interpreter (``softarm ARGS``)."""
    return subprocess.run(
        [sys.executable, "-m", "softarm", *args],
        capture_output=True,
        text=True,
        cwd=REPO,
        timeout=600,
        check=False,
    )


def verdict_lines(out: str) -> dict[str, str]:
    return {line.split()[0]: line.split()[1] for line in out.splitlines() if line.startswith("AC")}


@pytest.fixture(scope="module")
def tables() -> tuple[np.ndarray, np.ndarray]:
    """Exchange tables of runs A and B of the default study, from the no-FMI loop (they pass AC1-AC10)."""
    from softarm.controller.parameters import ControllerParameters

    return run_direct().exchange, run_direct(constant_stiffness(ControllerParameters())).exchange


def write_folder(root: Path, a: np.ndarray, b: np.ndarray) -> Path:
    root.mkdir(parents=True, exist_ok=True)
    write_exchange_csv(root / "exchange.csv", a)
    (root / "constant-stiffness").mkdir(parents=True, exist_ok=True)
    write_exchange_csv(root / "constant-stiffness" / "exchange.csv", b)
    return root


@pytest.mark.slow
def test_verify_exits_0_when_every_check_passes(tables, tmp_path: Path) -> None:
    folder = write_folder(tmp_path / "ok", *tables)
    proc = softarm("verify", str(folder))
    assert proc.returncode == 0, proc.stdout + proc.stderr
    verdicts = verdict_lines(proc.stdout)
    assert verdicts == {f"AC{i}": "PASS" for i in range(1, 11)}, proc.stdout


@pytest.mark.slow
@pytest.mark.parametrize(
    ("column", "value", "check"),
    [("P2a", 4.5e5, "AC8"), ("pihat4", 0.0, "AC9")],
)
def test_verify_exits_1_when_one_check_fails(
    tables, tmp_path: Path, column: str, value: float, check: str
) -> None:
    a, b = (t.copy() for t in tables)
    a[-1, EXCHANGE_COLUMNS.index(column)] = value
    folder = write_folder(tmp_path / "bad", a, b)
    proc = softarm("verify", str(folder))
    assert proc.returncode == 1, proc.stdout + proc.stderr
    verdicts = verdict_lines(proc.stdout)
    assert {k for k, v in verdicts.items() if v == "FAIL"} == {check}, proc.stdout


@pytest.mark.slow
def test_verify_says_n_a_without_run_b_and_strict_fails(tables, tmp_path: Path) -> None:
    folder = tmp_path / "no-b"
    folder.mkdir()
    write_exchange_csv(folder / "exchange.csv", tables[0])
    proc = softarm("verify", str(folder))
    assert proc.returncode == 0, proc.stdout + proc.stderr  # every applicable check passes
    verdicts = verdict_lines(proc.stdout)
    assert verdicts == {f"AC{i}": "N/A" if i == 7 else "PASS" for i in range(1, 11)}, proc.stdout
    assert "not applicable: no run B" in proc.stdout and "9 passed, 0 failed, 1 N/A of 10" in proc.stdout
    strict = softarm("verify", "--strict", str(folder))
    assert strict.returncode == 1 and "the full set does not pass" in strict.stdout, strict.stdout


@pytest.mark.slow
def test_verify_strict_passes_the_full_set(tables, tmp_path: Path) -> None:
    proc = softarm("verify", "--strict", str(write_folder(tmp_path / "ok", *tables)))
    assert proc.returncode == 0 and "10 passed, 0 failed, 0 N/A of 10" in proc.stdout, proc.stdout


def test_verify_exits_1_on_a_folder_without_results(tmp_path: Path) -> None:
    proc = softarm("verify", str(tmp_path))
    assert proc.returncode == 1
    assert f"{tmp_path} holds no exchange.npz nor exchange.csv" in proc.stderr


def _run(out: Path, fmu_dir: Path, *sets: str) -> None:
    command = ["run", "--no-figures", "--no-companion", "--out", str(out), "--set", "experiment.stop=0.1"]
    for item in sets:
        command += ["--set", item]
    command += [
        "--plant",
        str(fmu_dir / "SoftArmPlant.fmu"),
        "--controller",
        str(fmu_dir / "SoftArmController.fmu"),
    ]
    proc = softarm(*command)
    assert proc.returncode == 0, proc.stderr[-3000:]


def ac8_line(folder: Path) -> str:
    proc = softarm("verify", str(folder))
    # a 0.1 s run: AC1-AC5, AC7 and AC9 are N/A (empty windows, all in AC4's 2 s settling, no step, no
    # run B, end ratios specified at 40 s)
    not_applicable = {k for k, v in verdict_lines(proc.stdout).items() if v == "N/A"}
    assert not_applicable == {"AC1", "AC2", "AC3", "AC4", "AC5", "AC7", "AC9"}, proc.stdout
    lines = proc.stdout.splitlines()
    start = next(i for i, line in enumerate(lines) if line.startswith("AC8"))
    block = [lines[start], *itertools.takewhile(lambda line: line.startswith(" "), lines[start + 1 :])]
    assert max(map(len, lines)) <= TABLE_WIDTH, proc.stdout
    return " ".join(" ".join(block).split())  # its lines joined: the wrapped details read as one


def test_verify_counts_the_controllers_nu_clamp(
    tmp_path: Path, plant_fmu: Path, controller_fmu: Path
) -> None:
    """AC8 "no nu-clamp, no clipping": verify reads the controller's counters from results.npz.

    A real clamp (S_d1 = S_init1 = 1 N.m/rad, below the feasible band of the null-space clamp (docs/model.md))
    is counted; and a
    clean run's results.npz with the last row's ``n_nu_clamped`` set to 1 fails AC8 on the counter alone.
    """
    fmu_dir = plant_fmu.parent
    plain, clamped = tmp_path / "plain", tmp_path / "clamped"
    _run(plain, fmu_dir)
    _run(clamped, fmu_dir, "controller.Sd1_initial=1.0", "controller.S_init1=1.0")
    line = ac8_line(plain)
    assert line.startswith("AC8 PASS") and "; 0 clamped, 0 clipped" in line, line
    line = ac8_line(clamped)
    assert line.startswith("AC8 FAIL") and int(line.split("; ")[-1].split()[0]) > 0, line
    # the counter alone: the plain run, its last row saying one sample was clamped
    binary = plain / "results.npz"
    columns, data, header = read_columns(binary)
    data[-1, columns.index("controller.n_nu_clamped")] = 1.0
    write_columns(binary, columns, data, {k: v for k, v in header.items() if k not in ("columns", "rows")})
    refused = softarm("verify", str(plain))  # the folder no longer holds what its run wrote
    assert refused.returncode == 1 and "results.npz" in refused.stderr, refused.stderr
    record_written(plain, [binary])  # as if the run had written that row: the file list takes the new file
    line = ac8_line(plain)
    assert line.startswith("AC8 FAIL") and "; 1 clamped, 0 clipped" in line, line

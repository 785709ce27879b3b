"""`softarm --help` and `softarm verify` start without the heavy packages (start-up time).

No timing here: what each command imports is checked in a fresh interpreter, which is what its start-up
time follows (numpy about 0.1 s, matplotlib 0.3 s, fmpy 0.1 s, scipy more). The timing itself is in
``benchmarks/end_to_end.py``.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

# runs the command in-process, then reports which of the packages were imported (stdout's last line)
PROBE = """
import json, sys
from softarm.orchestrator.study.app.cli import main
try:
    status = main(sys.argv[1:])
except SystemExit as exc:  # argparse's --help
    status = exc.code
names = ("numpy", "matplotlib", "fmpy", "scipy", "pythonfmu.builder", "lark")
print(json.dumps({"status": status, "imported": [n for n in names if n in sys.modules]}))
"""


def _imported(*args: str, cwd: Path) -> tuple[int, list[str]]:
    proc = subprocess.run(
        [sys.executable, "-c", PROBE, *args],
        capture_output=True,
        text=True,
        check=False,
        cwd=cwd,
        timeout=300,
    )
    assert proc.returncode == 0, proc.stderr
    report = json.loads(proc.stdout.strip().splitlines()[-1])
    return report["status"], report["imported"]


def test_help_imports_no_numpy_and_no_fmi_or_plotting_package(tmp_path: Path) -> None:
    status, imported = _imported("--help", cwd=tmp_path)
    assert status == 0
    assert imported == []  # not even numpy: the command list needs none of it


def test_verify_imports_neither_fmpy_nor_matplotlib(
    tmp_path: Path, plant_fmu: Path, controller_fmu: Path
) -> None:
    out = tmp_path / "run"
    options = ["--no-figures", "--plant", str(plant_fmu), "--controller", str(controller_fmu)]
    run = subprocess.run(
        [
            sys.executable,
            "-m",
            "softarm.orchestrator.study.app.cli",
            "run",
            "--out",
            str(out),
            *options,
            "--set",
            "experiment.stop=0.2",
        ],
        capture_output=True,
        text=True,
        check=False,
        cwd=tmp_path,
        timeout=600,
    )
    assert run.returncode == 0, run.stderr
    status, imported = _imported("verify", str(out), cwd=tmp_path)
    # 0.2 s of the 40 s study: the windowed checks are N/A, the others pass; verify ran them all
    assert status == 0
    assert "numpy" in imported
    # pythonfmu comes with the controller's parameter tables in fmus/controller_fmu.py (known, small)
    assert not set(imported) & {"matplotlib", "fmpy", "scipy", "lark"}, imported


# a run's warm-up (products._warm_run) with a job that arrives after ``steps`` of its checks
WARM_PROBE = """
import json, sys
from softarm.orchestrator.study.products import _warm_run
asked = []
def job_arrived():
    asked.append(1)
    return len(asked) > int(sys.argv[1])
_warm_run(job_arrived)
names = ("matplotlib", "matplotlib.figure", "softarm.orchestrator.study.figures")
print(json.dumps([n for n in names if n in sys.modules]))
"""


def _warmed(steps: int) -> list[str]:
    proc = subprocess.run(
        [sys.executable, "-c", WARM_PROBE, str(steps)], capture_output=True, text=True, timeout=300
    )
    assert proc.returncode == 0, proc.stderr
    return json.loads(proc.stdout.strip().splitlines()[-1])


def test_a_runs_warm_up_stops_when_the_job_arrives() -> None:
    """Before the job it imports what the figures need, module by module; once the job has arrived it
    starts no further module (the stepping shares the interpreter with one at most)."""
    assert _warmed(0) == []  # the job was there at once: nothing of matplotlib imported
    assert _warmed(2) == ["matplotlib"]  # two steps (the exchange writer, matplotlib), then the job
    assert _warmed(100) == ["matplotlib", "matplotlib.figure", "softarm.orchestrator.study.figures"]

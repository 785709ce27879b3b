"""The ``ecos`` command-line host from the ecospy wheel runs our exported SSP from an empty environment.

It is a native C++ program started like any FMI tool, without Python variables (``env -i``): the FMU
binaries must find and start Python themselves (``fmus/c/python_host/fmi2_python_host.c``). Before our
binary it died with SIGSEGV and no message. Ecos is a Jacobi master; through ecospy's API it is
bit-identical to our master in Jacobi mode (tests/interop/test_cosim_hosts.py), so its CSV is compared
with that master. The CSV holds every value with six decimals (``%f``), so the tolerance is half a unit
of the sixth decimal (5e-7, in rad, rad/s and Pa) plus 1e-10, which covers the API comparison's
tolerance and the rounding of a printed ~1e5 Pa back to a double (ulp 1.5e-11; over 40 s the largest
difference seen was 5.00004e-7 Pa): a shifted sample or a different coupling moves q by more than
1e-4 rad and P by more than 1 Pa within 5 s.
"""

from __future__ import annotations

import csv
import importlib.util
import subprocess
from pathlib import Path

import numpy as np
import pytest
from softarm.orchestrator.master import simulate
from softarm.orchestrator.ssp import PARAMETER_SET
from softarm.orchestrator.study.ssp import export_ssp

pytestmark = pytest.mark.interop

STOP = 5.0  # s, at the SSP's 1 ms step
JACOBI = ("experiment.algorithm=jacobi", "controller.delay_compensation=model")
COMPARED = ("plant.q1", "plant.q2", *(f"controller.{p}" for p in ("P1a", "P1b", "P2a", "P2b")))
PRINTED = 5e-7  # half a unit of the sixth decimal that Ecos's CSV writes
API_TOL = 1e-10  # Ecos through ecospy against our Jacobi master (test_cosim_hosts.py)


def read_ecos_csv(path: Path) -> dict[str, np.ndarray]:
    """The Real columns of Ecos's CSV as ``instance.variable``, and ``time``."""
    with path.open(encoding="utf-8") as f:
        rows = [row for row in csv.reader(f) if row]
    header = [h.strip() for h in rows[0]]
    keep = [j for j, h in enumerate(header) if h == "time" or h.endswith("[REAL]")]
    data = np.array([[float(row[j]) for j in keep] for row in rows[1:]])
    return {header[j].replace("::", ".").removesuffix("[REAL]"): data[:, i] for i, j in enumerate(keep)}


def test_ecos_cli_runs_the_exported_ssp_in_a_clean_environment(ecos_ready, scenario, tmp_path) -> None:
    ecos = Path(importlib.util.find_spec("ecospy").origin).parent / "binaries" / "ecos"
    ssp = export_ssp(scenario("default"), tmp_path / "default.ssp")
    argv = [str(ecos), "simulate", "--path", str(ssp), "--stepSize", "0.001", "--stopTime", str(STOP)]
    argv += ["--noParallel", "--parameterSet", PARAMETER_SET]
    proc = subprocess.run(argv, cwd=tmp_path, env={}, capture_output=True, text=True, timeout=1200)
    assert proc.returncode == 0, (proc.returncode, proc.stdout[-3000:], proc.stderr[-3000:])
    (out,) = tmp_path.glob("*.csv")
    run = read_ecos_csv(out)
    # sample 0 after init, then one per step; Ecos accumulates time in floats and may stop one step
    # short of stopTime, so the last sample can be at 4.999 s
    n = len(run["time"])
    assert n in (round(STOP / 1e-3), round(STOP / 1e-3) + 1), n
    np.testing.assert_allclose(run["time"], np.arange(n) * 1e-3, rtol=0, atol=PRINTED)
    master = simulate(scenario("default", *JACOBI, f"experiment.stop={STOP}"))
    for column in COMPARED:
        np.testing.assert_allclose(
            run[column], master[column][:n], rtol=0, atol=PRINTED + API_TOL, err_msg=column
        )
    assert np.ptp(run["plant.q1"]) > 0.1  # the arm moved: the comparison is not of constants

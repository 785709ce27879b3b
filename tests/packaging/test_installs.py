"""softarm installed from a wheel and by ``pip install .``, used from a folder outside the checkout.

Each install kind gets a fresh venv (``conftest.py``); every command runs in an empty folder of its
own, with no ``SOFTARM_FMU_DIR``, so the FMUs go to the user cache (``platformdirs``) and every command
must find them there: the runs in their child processes, the sweep on its Dask workers, export-ssp.
"""

from __future__ import annotations

import json
import zipfile
from pathlib import Path

import numpy as np
import pytest

pytestmark = pytest.mark.slow

GENERIC = ("plant", "controller", "fmus", "orchestrator", "stimuli")


def test_the_distribution_installs_one_top_level_name(installed) -> None:
    probe = (
        "import json, importlib.metadata as m\n"
        "d = m.distribution('softarm')\n"
        "tops = sorted({f.parts[0] for f in d.files if not f.parts[0].endswith(('.dist-info', '.egg-info'))"
        " and f.parts[0] != '..'})\n"
        "print(json.dumps({'top_level': d.read_text('top_level.txt').split(), 'files': tops}))"
    )
    found = json.loads(installed.run("python", "-c", probe).stdout)
    assert found == {"top_level": ["softarm"], "files": ["softarm"]}, found


def test_generic_names_are_not_importable_and_softarm_comes_from_the_venv(installed) -> None:
    for name in GENERIC:
        proc = installed.run("python", "-c", f"import {name}", check=False)
        assert proc.returncode == 1 and f"No module named '{name}'" in proc.stderr, (name, proc.stderr)
    where = installed.run("python", "-c", "import softarm.plant, softarm; print(softarm.__file__)").stdout
    assert where.startswith(str(installed.venv)), where


def test_build_run_verify_sweep_and_export_from_an_unrelated_folder(installed) -> None:
    built = installed.run("softarm", "build").stdout
    for name in ("SoftArmPlant", "SoftArmController", "TorquePulse"):
        assert f"built {installed.fmu_dir / name}.fmu" in built, built
    # the paper's study: runs A and B in child processes of the installed command
    installed.run("softarm", "run", "--out", "r", "--no-figures")
    assert (installed.work / "r" / "exchange.npz").is_file()
    assert (installed.work / "r" / "constant-stiffness" / "exchange.npz").is_file()
    meta = json.loads((installed.work / "r" / "metadata.json").read_text())
    assert meta["fmus"]["plant"]["path"] == str(installed.fmu_dir / "SoftArmPlant.fmu")
    verified = installed.run("softarm", "verify", "--strict", "r").stdout
    verdicts = {line.split()[0]: line.split()[1] for line in verified.splitlines() if line.startswith("AC")}
    assert verdicts == {f"AC{i}": "PASS" for i in range(1, 11)}, verified
    # a short sweep on a local Dask cluster: its workers load the FMUs from the user cache too
    (installed.work / "short.toml").write_text(
        'base = "default"\nset = { "experiment.stop" = 0.5 }\n[grid]\n"controller.Lambda1" = [8.0, 12.0]\n'
    )
    installed.run("softarm", "sweep", "short.toml", "--out", "sw", "--workers", "1", "--no-figures")
    samples = (installed.work / "sw" / "samples.csv").read_text().splitlines()
    assert len(samples) == 3 and all(",ok," in line for line in samples[1:]), samples
    installed.run("softarm", "export-ssp", "default", "d.ssp")
    with zipfile.ZipFile(installed.work / "d.ssp") as archive:
        names = archive.namelist()
    assert "SystemStructure.ssd" in names and any(n.endswith("SoftArmPlant.fmu") for n in names), names
    # the commands wrote what they were asked to, nothing else (the output folders' lock files aside)
    written = sorted(p.name for p in installed.work.iterdir() if not p.name.endswith(".lock"))
    assert written == ["d.ssp", "r", "short.toml", "sw"], written


def test_the_python_api_prints_a_summary(installed) -> None:
    before = sorted(p.name for p in installed.work.iterdir())
    code = "import softarm; print(softarm.run('default', set={'experiment.stop': 2.0}))"
    out = installed.run("python", "-c", code).stdout
    assert out.startswith("softarm study of 'default' (nothing written)"), out
    assert "main: default, ok, 2001 rows" in out and "constant-stiffness" in out, out
    assert sorted(p.name for p in installed.work.iterdir()) == before  # out=None writes nothing


def test_the_installed_package_carries_every_c_source(installed) -> None:
    """Both FMU binaries are compiled from the installed package's ``fmus/c/`` (every C file)."""
    checkout = Path(__file__).resolve().parents[2] / "fmus" / "c"
    expected = sorted(p.relative_to(checkout).as_posix() for p in checkout.rglob("*.[ch]"))
    probe = (
        "import json\n"
        "from softarm.fmus.c_sources import C_ROOT as r\n"
        "print(json.dumps(sorted(p.relative_to(r).as_posix() for p in r.rglob('*.[ch]'))))"
    )
    found = json.loads(installed.run("python", "-c", probe).stdout)
    assert found == expected and len(expected) >= 8, found


def test_python_m_softarm_and_version(installed) -> None:
    out = installed.run("python", "-m", "softarm", "--version").stdout
    assert out.splitlines()[0] == f"softarm {installed.version}", out


def test_an_fmu_built_by_a_wheel_install_runs_in_the_c_host_with_an_empty_environment(
    wheel_install, native_host, make_plan, fmu_info_factory, tmp_path
) -> None:
    plant = wheel_install.fmu_dir / "SoftArmPlant.fmu"
    if not plant.is_file():
        wheel_install.run("softarm", "build")
    info = fmu_info_factory(plant)
    values = {"P1a": 2.0e5, "P1b": 1.5e5, "P2a": 2.2e5, "P2b": 1.0e5, "tau_ext1": 0.05}
    plan = make_plan(
        t0=0.0,
        h=1e-3,
        n_steps=50,
        fmus={"plant": info},
        starts=[("plant", k, v) for k, v in values.items()],
        outputs=[("plant", name) for name in ("q1", "q2")],
    )
    run = native_host.run(plan, tmp_path / "run", env={})  # env -i: the binary finds Python itself
    assert run.returncode == 0, run.stderr
    assert run.data is not None and run.data.shape == (51, 3)
    assert np.all(np.isfinite(run.data)) and np.ptp(run.data[:, 1]) > 0.0  # the arm moved

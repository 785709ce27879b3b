"""README claims no other test checked: the FMUs import numpy only, slave_base.py is identical in all three
FMUs, `softarm run` builds missing or stale FMUs, and the disturbance study (no-pulse/, fig_deflection.png
and its deflection figures)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest
from softarm.fmus.build import bundle_files, bundle_name
from softarm.orchestrator.study.acceptance import load_exchange
from softarm.orchestrator.study.app.cli import main

REPO = Path(__file__).resolve().parents[2]
FMU_NAMES = ("SoftArmPlant", "SoftArmController", "TorquePulse")
#: the package every FMU bundles (its name is derived from its content); the entry module itself is
#: executed in a namespace of its own by the FMU binary, so it never appears in sys.modules
BUNDLE = bundle_name(bundle_files())
#: names an FMU must never bring into a process: the installed package and the repository's folders
SHADOWING = {"softarm", "plant", "controller", "fmus", "stimuli", "orchestrator"}

# In a fresh interpreter: fmpy runs the FMU for 10 ms; prints the top-level modules the run imported.
# fmpy's own imports (lxml, zipfile, ...) are loaded before the baseline by reading the model description.
PROBE = """
import json, sys
import fmpy
fmpy.read_model_description(sys.argv[1])
fmpy.extract(sys.argv[1])
before = set(sys.modules)
result = fmpy.simulate_fmu(sys.argv[1], stop_time=0.01, output_interval=1e-3, step_size=1e-3)
new = sorted({m.split(".")[0] for m in set(sys.modules) - before})
print(json.dumps({"new": new, "t_end": float(result["time"][-1])}))
"""


@pytest.fixture(scope="module")
def all_fmus(fmu_dir: Path, plant_fmu: Path, controller_fmu: Path) -> dict[str, Path]:
    from softarm.fmus.build import build_fmu, fmu_spec

    pulse = fmu_dir / "TorquePulse.fmu"
    if not pulse.is_file():
        build_fmu(fmu_spec("TorquePulse"), fmu_dir)
    return {"SoftArmPlant": plant_fmu, "SoftArmController": controller_fmu, "TorquePulse": pulse}


@pytest.mark.parametrize("name", FMU_NAMES)
def test_the_fmus_import_numpy_only(all_fmus: dict[str, Path], name: str, tmp_path: Path) -> None:
    """README: "The FMUs import numpy only (no scipy, which crashes native hosts at exit)"."""
    proc = subprocess.run(
        [sys.executable, "-c", PROBE, str(all_fmus[name])],
        capture_output=True,
        text=True,
        cwd=tmp_path,
        timeout=300,
        check=False,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    report = json.loads(proc.stdout.strip().splitlines()[-1])
    new = set(report["new"])
    assert report["t_end"] == pytest.approx(0.01, abs=1e-12)  # the FMU really stepped to the end
    assert BUNDLE in new, f"the FMU's own code did not run in this interpreter: {sorted(new)}"
    assert not new & SHADOWING, f"the FMU imported {sorted(new & SHADOWING)}"
    third_party = {m for m in new - {BUNDLE} - set(sys.stdlib_module_names) if not m.startswith("_cython")}
    # numpy (already loaded by fmpy) and pythonfmu's Python side are all an FMU may bring in
    assert third_party <= {"numpy", "pythonfmu", "cython_runtime"}, sorted(third_party)
    assert "scipy" not in new


def _bundled_sources(fmu: Path) -> dict[str, bytes]:
    with zipfile.ZipFile(fmu) as z:
        return {
            n.removeprefix("resources/"): z.read(n)
            for n in z.namelist()
            if n.startswith("resources/") and n.endswith(".py") and not n.startswith("resources/pythonfmu/")
        }


def test_slave_base_is_identical_in_all_three_fmus(all_fmus: dict[str, Path]) -> None:
    """README: the shared plumbing fmus/slave_base.py is bundled "identical in all three"; and "no two FMUs
    bundle different code under one module name"."""
    sources = {name: _bundled_sources(path) for name, path in all_fmus.items()}
    source = (REPO / "fmus" / "slave_base.py").read_bytes()
    for name, files in sources.items():
        assert files.get(f"{BUNDLE}/fmus/slave_base.py") == source, f"{name} bundles another slave_base.py"
        assert not {path.split("/")[0] for path in files} & SHADOWING, f"{name} bundles {sorted(files)}"
    names = list(sources)
    for i, first in enumerate(names):
        for second in names[i + 1 :]:
            shared = set(sources[first]) & set(sources[second])
            assert f"{BUNDLE}/fmus/slave_base.py" in shared
            differ = sorted(p for p in shared if sources[first][p] != sources[second][p])
            assert not differ, f"{first} and {second} bundle different {differ}"


def _quick_run(out: Path) -> str:
    return str(out), "--no-figures", "--no-companion", "--set", "experiment.stop=0.01"


def test_softarm_run_builds_missing_or_stale_fmus(tmp_path: Path, capsys, monkeypatch) -> None:
    """README: "softarm run builds the FMUs if they are missing or older than their source"."""
    fmu_dir = tmp_path / "fmus"
    fmu_dir.mkdir()
    monkeypatch.setattr("softarm.orchestrator.study.runs.default_fmu_dir", lambda: fmu_dir)
    # missing: both FMUs of the default scenario are built before the run
    assert main(["run", "--out", *_quick_run(tmp_path / "r1")]) == 0
    err = capsys.readouterr().err
    assert f"building the FMUs into {fmu_dir}" in err, err
    plant, controller = fmu_dir / "SoftArmPlant.fmu", fmu_dir / "SoftArmController.fmu"
    assert plant.is_file() and controller.is_file()
    # up to date: nothing is built
    built = {p: p.stat().st_mtime_ns for p in (plant, controller)}
    assert main(["run", "--out", *_quick_run(tmp_path / "r2")]) == 0
    assert "building the FMUs" not in capsys.readouterr().err
    assert {p: p.stat().st_mtime_ns for p in built} == built
    # older than the newest source (here: the FMU's time set back to 1970): rebuilt, and named
    os.utime(plant, (0, 0))
    assert main(["run", "--out", *_quick_run(tmp_path / "r3")]) == 0
    err = capsys.readouterr().err
    assert "building the FMUs" in err and "SoftArmPlant.fmu" in err.split("building the FMUs")[1], err
    assert plant.stat().st_mtime > 0


#: README "Scenarios are data": the deflection the pulses cause, max |q(pulse) - q(no pulse)| of joints 1
#: and 2 [mrad], soft joints (pulse at 30 s, window [30, 35)) and stiff (pulse at 35 s, [35, 40])
DEFLECTION_MRAD = {"soft": (5.2, 10.0), "stiff": (4.1, 10.8)}
#: printed with one decimal: the half unit of that digit
DEFLECTION_TOL_MRAD = 0.05


@pytest.mark.slow
def test_disturbance_study_writes_no_pulse_and_the_deflection(
    all_fmus: dict[str, Path], tmp_path: Path, capsys, monkeypatch
) -> None:
    fmu_dir = all_fmus["TorquePulse"].parent
    monkeypatch.setattr("softarm.orchestrator.study.runs.default_fmu_dir", lambda: fmu_dir)
    out = tmp_path / "disturbance"
    assert main(["run", "disturbance", "--out", str(out)]) == 0, capsys.readouterr().err[-3000:]
    twin = out / "no-pulse"
    meta = json.loads((twin / "metadata.json").read_text())
    assert meta["status"] == "ok" and meta["rows"] == 40001
    pulse = meta["system"]["components"]["pulse"]["parameters"]
    assert pulse["amplitude1"] == 0.0 and pulse["amplitude2"] == 0.0
    figure = out / "fig_deflection.png"
    assert figure.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and figure.stat().st_size > 10_000
    assert not (twin / "fig_deflection.png").exists()
    a, b = load_exchange(out / "exchange.npz"), load_exchange(twin / "exchange.npz")
    # row k is t_k = k ms: before the first pulse (k < 30000) the two runs compute the same values
    assert np.array_equal(a[:30_000], b[:30_000])
    d = np.abs(a[:, 1:3] - b[:, 1:3]) * 1e3
    soft, stiff = d[30_000:35_000].max(axis=0), d[35_000:].max(axis=0)
    assert soft == pytest.approx(DEFLECTION_MRAD["soft"], abs=DEFLECTION_TOL_MRAD), soft
    assert stiff == pytest.approx(DEFLECTION_MRAD["stiff"], abs=DEFLECTION_TOL_MRAD), stiff

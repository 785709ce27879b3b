"""The references of ``softarm cross-check`` hold on every platform: the platform's binaries, in the C host
compiled for it (Wine for win64, qemu-user for aarch64-linux), run the references' closed loop and give
the ``_ref.csv`` of the platform's folder back.

FMPy imports only this machine's binaries, so the folder's ``results/`` have no win64 or aarch64-linux
entry; this is where those binaries meet the published references. The host couples the controller and
the plant as the master did (Gauss-Seidel, controller first, 1 ms, every FMU at its start values) and
reads each row at t_k before any step: the plant's state at t_k and the controller's outputs from its
step at t_k-1, which is the communication-point view the references are written in.

Tolerances: linux64 and aarch64-linux are bit for bit (the same calls with the same doubles; aarch64 gives
linux64's bits, ``test_platform_runs.py``); win64 within 1e-9 relative to each signal's range,
docs/model.md's tolerance for two implementations (its ``sin`` and ``cos`` are mingw-w64's, which differ
from glibc's in the last bit now and then).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from fmpy.util import read_csv

pytestmark = pytest.mark.interop

MEASURED = ("q1", "q2", "q1dot", "q2dot", "S1", "S2")
PRESSURES = ("P1a", "P1b", "P2a", "P2b")
MODELS = {"plant": "SoftArmPlantNative", "controller": "SoftArmControllerNative"}


@pytest.fixture(scope="module")
def vendor(native_builds: list[Path], fmu_dir: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The cross-check folder of the session's native FMUs (the API ``softarm cross-check`` runs)."""
    from softarm.orchestrator.study.crosscheck import write_cross_check

    return write_cross_check(tmp_path_factory.mktemp("vendor") / "xcheck", fmu_dir).path


def _references(vendor: Path, platform: str) -> dict[str, np.ndarray]:
    from softarm.orchestrator.provenance import softarm_version

    base = vendor / "fmus" / "2.0" / "cs" / platform / "softarm" / softarm_version()
    return {role: read_csv(str(base / name / f"{name}_ref.csv")) for role, name in MODELS.items()}


def _plan(host, unzipped, refs: dict[str, np.ndarray]) -> str:
    """The host plan of the references' loop: no parameters set, the references' variables recorded."""
    t = refs["plant"]["time"]
    step = float(t[1] - t[0])
    lines = [f"experiment\t0.0\t{step!r}\t{len(t) - 1}"]
    fmus = {role: unzipped[name.removesuffix("Native")] for role, name in MODELS.items()}
    for role, fmu in fmus.items():
        uri = (fmu.folder / "resources").as_uri()
        binary = host.path(fmu.binary(host.platform))
        lines.append(f"fmu\t{role}\t{fmu.identifier}\t{fmu.guid}\t{binary}\t{uri}")
    p, c = fmus["plant"], fmus["controller"]
    lines += [f"connect\tplant\t{p.vr[v]}\tcontroller\t{c.vr[v]}" for v in MEASURED]
    lines += [f"connect\tcontroller\t{c.vr[v]}\tplant\t{p.vr[v]}" for v in PRESSURES]
    for role, fmu in fmus.items():
        lines += [f"output\t{role}\t{fmu.vr[v]}\t{role}.{v}" for v in refs[role].dtype.names[1:]]
    lines.append("order\tcontroller\tplant")
    return "\n".join(lines) + "\n"


@pytest.mark.parametrize("platform", ["linux64", "win64", "aarch64-linux"])
def test_the_platform_gives_the_published_references(
    platform: str, vendor: Path, platform_host, unzipped_native, tmp_path: Path
) -> None:
    refs = _references(vendor, platform)
    host = platform_host(platform)
    plan = tmp_path / "plan.txt"
    plan.write_text(_plan(host, unzipped_native, refs), encoding="utf-8")
    proc, wall = host.run(plan, tmp_path / "out.csv")
    assert proc.returncode == 0, proc.stderr[-3000:]
    got = read_csv(str(tmp_path / "out.csv"))
    np.testing.assert_allclose(got["time"], refs["plant"]["time"], rtol=0, atol=1e-12)
    largest = 0.0
    for role, ref in refs.items():
        # the controller's row at t_0 holds what it computed in initialisation, where the host (unlike a
        # player of _in.csv) has set none of its inputs yet: compared from t_1
        rows = slice(1, None) if role == "controller" else slice(None)
        for name in ref.dtype.names[1:]:
            a, b = got[f"{role}.{name}"][rows], ref[name][rows]
            if platform in ("linux64", "aarch64-linux"):
                np.testing.assert_array_equal(a, b, err_msg=f"{platform} {role}.{name}")
                continue
            scale = max(np.ptp(b), np.max(np.abs(b)), 1.0)
            largest = max(largest, float(np.max(np.abs(a - b)) / scale))
            assert largest <= 1e-9, (role, name, largest)
    print(f"{platform}: the references' loop in the C host, {wall:.2f} s; largest difference {largest:.3g}")
    assert np.ptp(refs["plant"]["q1"]) > 0.1  # the arm moved: the comparison is not of constants

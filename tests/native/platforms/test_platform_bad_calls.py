"""The bad-call suite (``tests/fmus/test_call_sequences.py``'s cases, as ``tests/native/test_hardened.py``
checks them on the native FMUs) on each platform's binary, called by the C host built for that platform:
under Wine for win64, under qemu-user for aarch64-linux, directly for linux64 (which fmpy already covers:
the same verdicts through a second host). Each case in its own host process, as in the original suite."""

from __future__ import annotations

import importlib.util
import json
import subprocess
import sys
from pathlib import Path
from types import ModuleType

import pytest

pytestmark = pytest.mark.interop

HERE = Path(__file__).resolve().parent
DRIVER = HERE / "remote_child.py"


def _module(path: Path) -> ModuleType:
    spec = importlib.util.spec_from_file_location(f"platforms_{path.stem}", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


HARDENED = _module(HERE.parent / "test_hardened.py")
CASES = HARDENED.CALLS.CASES
PARAMS = [
    pytest.param(platform, which, case, id=f"{platform}-{which}-{case}")
    for platform in ("linux64", "win64", "aarch64-linux")
    for case, (fmus, *_rest) in CASES.items()
    for which in fmus
]


@pytest.mark.parametrize(("platform", "which", "case"), PARAMS)
def test_bad_call_on_the_platform(
    platform: str, which: str, case: str, platform_host, native_fmus: dict[str, Path], tmp_path: Path
) -> None:
    host = platform_host(platform)
    plant, controller = native_fmus["SoftArmPlant"], native_fmus["SoftArmController"]
    fmu, other = (plant, controller) if which == "plant" else (controller, plant)
    config = tmp_path / "host.json"
    config.write_text(
        json.dumps(
            {
                "platform": platform,
                "argv": [*host.launcher, str(host.executable)],
                "env": host.env,
                "windows": host.windows,
                "workdir": str(tmp_path),
            }
        ),
        encoding="utf-8",
    )
    proc = subprocess.run(
        [sys.executable, str(DRIVER), str(config), str(fmu), str(other), case],
        capture_output=True,
        text=True,
        timeout=900,
        check=False,
    )
    # the driver and the C host both exit normally, after gc, freeInstance and the host's unload
    assert proc.returncode == 0, f"{case}: exit {proc.returncode}\n{proc.stderr[-3000:]}"
    lines = proc.stdout.strip().splitlines()
    assert lines and lines[-1] == "clean", proc.stdout[-2000:] + proc.stderr[-2000:]
    HARDENED.assert_native_report(case, json.loads(lines[-2]), fmu)


def test_every_case_on_every_platform() -> None:
    assert len(PARAMS) == 3 * 47  # the native suite's 47 (test_hardened.py), on each platform

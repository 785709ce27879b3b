"""A missing interop prerequisite skips outside CI, fails in CI (``CI=true``, ``SOFTARM_REQUIRE_INTEROP=1``).

Run through pytest itself in a subprocess, on a test that asks ``tests/conftest.py``'s ``prerequisite``
fixture for something absent, so the real skip/fail path and the reason ``.ci/run`` counts are checked.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

TESTS = Path(__file__).resolve().parents[1]
PROBE = """
def test_needs_a_tool(prerequisite):
    prerequisite("the frobnicator", "apt-get install frobnicator")
"""


def run_probe(tmp_path: Path, **env: str) -> subprocess.CompletedProcess:
    (tmp_path / "test_probe.py").write_text(PROBE)
    environment = {
        k: v
        for k, v in os.environ.items()
        if k not in ("CI", "SOFTARM_REQUIRE_INTEROP", "SOFTARM_REQUIRE_VALGRIND")
    }
    environment |= {"PYTHONPATH": os.pathsep.join([str(TESTS), str(TESTS.parent)])} | env
    return subprocess.run(
        [sys.executable, "-m", "pytest", "-p", "conftest", "-ra", "-p", "no:randomly",
         "-p", "no:cacheprovider", "--rootdir", str(tmp_path), str(tmp_path / "test_probe.py")],
        cwd=tmp_path, env=environment, capture_output=True, text=True, timeout=300, check=False,
    )  # fmt: skip


def test_outside_ci_a_missing_prerequisite_skips_with_its_reason(tmp_path: Path) -> None:
    proc = run_probe(tmp_path)
    assert proc.returncode == 0, proc.stdout
    assert "SKIPPED [1]" in proc.stdout and "missing prerequisite: the frobnicator" in proc.stdout, (
        proc.stdout
    )
    assert "1 skipped" in proc.stdout


@pytest.mark.parametrize(
    "env", [{"CI": "true"}, {"SOFTARM_REQUIRE_INTEROP": "1"}, {"SOFTARM_REQUIRE_VALGRIND": "1"}]
)
def test_in_ci_a_missing_prerequisite_fails(tmp_path: Path, env: dict[str, str]) -> None:
    proc = run_probe(tmp_path, **env)
    assert proc.returncode == 1, proc.stdout
    assert "1 failed" in proc.stdout and "missing prerequisite: the frobnicator is required" in proc.stdout
    assert "SKIPPED" not in proc.stdout

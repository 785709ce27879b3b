"""Fresh virtual environments with softarm installed as a user installs it, outside the checkout.

One environment per install kind (a wheel built from the checkout, ``pip install .``), made once per
session: ``python -m venv`` and ``pip install``, which takes the dependencies from the package index
(pip's cache is reused). Every command then runs in a folder of its own with ``HOME`` and
``XDG_CACHE_HOME`` in the test's temporary folder, so the FMUs go to a user cache of the test's own.

The native C host of ``tests/interop`` is reached through its conftest, loaded here by path
(``--import-mode=importlib`` shares fixtures only down a folder tree).
"""

from __future__ import annotations

import importlib.util
import os
import shutil
import subprocess
import sys
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
#: pip install of the dependencies on a busy 2-core machine takes minutes: generous, never the limit
INSTALL_TIMEOUT = 3600.0
COMMAND_TIMEOUT = 1800.0

_spec = importlib.util.spec_from_file_location(
    "softarm_tests_interop_conftest", REPO / "tests/interop/conftest.py"
)
_interop = importlib.util.module_from_spec(_spec)
sys.modules[_spec.name] = _interop  # its dataclasses look their module up there
_spec.loader.exec_module(_interop)
native_host = _interop.native_host
make_plan = _interop.make_plan
fmu_info_factory = _interop.fmu_info_factory


@dataclass(frozen=True)
class Installed:
    """softarm installed into a fresh venv; :meth:`run` runs a command there, in ``work``."""

    kind: str
    venv: Path
    work: Path
    home: Path

    @property
    def python(self) -> Path:
        return self.venv / "bin" / "python"

    @property
    def fmu_dir(self) -> Path:
        """Where ``softarm build`` puts the FMUs outside a checkout: the user cache, per version."""
        return self.home / "cache" / "softarm" / self.version / "fmus"

    @property
    def version(self) -> str:
        return self.run("python", "-c", "import softarm; print(softarm.__version__)").stdout.strip()

    def env(self) -> dict[str, str]:
        keep = {k: v for k, v in os.environ.items() if k in ("LANG", "LC_ALL", "TMPDIR", "CC")}
        return {
            **keep,
            "PATH": f"{self.venv / 'bin'}{os.pathsep}/usr/bin{os.pathsep}/bin",
            "HOME": str(self.home),
            "XDG_CACHE_HOME": str(self.home / "cache"),
            "VIRTUAL_ENV": str(self.venv),
        }

    def run(self, *argv: str, check: bool = True) -> subprocess.CompletedProcess:
        exe = str(self.venv / "bin" / argv[0])
        proc = subprocess.run(
            [exe, *argv[1:]],
            cwd=self.work,
            env=self.env(),
            capture_output=True,
            text=True,
            timeout=COMMAND_TIMEOUT,
            check=False,
        )
        if check:
            assert proc.returncode == 0, (
                f"{' '.join(argv)}: {proc.returncode}\n{proc.stdout[-3000:]}{proc.stderr[-3000:]}"
            )
        return proc


def _pip(*args: str) -> None:
    proc = subprocess.run(
        list(args), capture_output=True, text=True, timeout=INSTALL_TIMEOUT, check=False, cwd="/"
    )
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]


@pytest.fixture(scope="session")
def source_copy(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The checkout's tracked files (and uncommitted changes to them) copied: a build writes build/ and
    egg-info into its source folder, which must not be the checkout other tests run from."""
    dest = tmp_path_factory.mktemp("source") / "softarm"
    listed = subprocess.run(
        ["git", "ls-files", "-z", "--cached", "--others", "--exclude-standard"],
        cwd=REPO,
        capture_output=True,
        check=True,
    ).stdout.decode()
    for name in filter(None, listed.split("\0")):
        src = REPO / name
        if src.is_file():
            (dest / name).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(src, dest / name)
    return dest


def _fresh(tmp_path_factory: pytest.TempPathFactory, kind: str) -> tuple[Path, Path, Path]:
    root = tmp_path_factory.mktemp(kind)
    venv, work, home = root / "venv", root / "work", root / "home"
    work.mkdir()
    home.mkdir()
    subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True, timeout=600)
    return venv, work, home


@pytest.fixture(scope="session")
def wheel_install(tmp_path_factory: pytest.TempPathFactory, source_copy: Path) -> Iterator[Installed]:
    """A wheel built from the checkout (``pip wheel``), installed into a fresh venv."""
    dist = tmp_path_factory.mktemp("dist")
    _pip(sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", "-w", str(dist), str(source_copy))
    (wheel,) = dist.glob("softarm-*.whl")
    venv, work, home = _fresh(tmp_path_factory, "wheel")
    _pip(str(venv / "bin" / "pip"), "install", "-q", "--no-compile", str(wheel))
    yield Installed("wheel", venv, work, home)


@pytest.fixture(scope="session")
def plain_install(tmp_path_factory: pytest.TempPathFactory, source_copy: Path) -> Iterator[Installed]:
    """``pip install <checkout>`` (not editable) into a fresh venv."""
    venv, work, home = _fresh(tmp_path_factory, "plain")
    _pip(str(venv / "bin" / "pip"), "install", "-q", "--no-compile", str(source_copy))
    yield Installed("pip install .", venv, work, home)


@pytest.fixture(params=["wheel", "plain"], scope="session")
def installed(request: pytest.FixtureRequest) -> Installed:
    """Each install kind in turn."""
    return request.getfixturevalue(f"{request.param}_install")

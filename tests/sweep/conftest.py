"""Fixtures of the sweep tests: the repository's FMUs built, sweep files, a real Dask cluster.

The cluster is started as separate processes, as a user would: ``dask scheduler`` on 127.0.0.1 with
port 0 (the scheduler picks a free one; the fixture reads it from the scheduler's own log line) and two
``dask worker`` processes (each with its nanny, which restarts a killed worker process).
"""

from __future__ import annotations

import contextlib
import os
import re
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest

DASK = str(Path(sys.executable).with_name("dask"))
STARTUP_TIMEOUT = 180.0  # s: generous, the machine may be busy


def sweep_command(path: Path, out: Path, *options: str) -> list[str]:
    """``softarm sweep PATH --out OUT OPTIONS`` as a subprocess command of this interpreter."""
    return [sys.executable, "-m", "softarm", "sweep", str(path), "--out", str(out), *options]


def events_digest(path: Path, fmu_dir: Path) -> str:
    """The digest that tags the sweep's task events on a cluster (earlier sweeps there differ in it)."""
    from softarm.orchestrator.study.sweep.description import load_sweep
    from softarm.orchestrator.study.sweep.runner import sweep_digest
    from softarm.orchestrator.study.sweep.task import make_job

    spec, system = load_sweep(path, fmu_dir)
    return sweep_digest(spec, make_job(system, spec.base, spec.metrics, spec.windows, spec.keep_results))


@pytest.fixture
def sweep_cli() -> Callable[..., list[str]]:
    """:func:`sweep_command`, for the tests (conftest modules are not importable by name here)."""
    return sweep_command


@pytest.fixture
def sweep_events_digest() -> Callable[[Path, Path], str]:
    """:func:`events_digest`, for the tests."""
    return events_digest


@pytest.fixture(scope="session")
def built_fmus() -> Path:
    """softarm's FMUs in ``fmus/`` (built if missing or stale, as ``softarm sweep`` itself does)."""
    from softarm.orchestrator.study.app.api import ensure_fmus

    return ensure_fmus()


@pytest.fixture
def sweep_file(tmp_path: Path) -> Callable[[str], Path]:
    """``sweep_file(text)`` writes a sweep description into the test's folder and returns its path."""
    counter = iter(range(1000))

    def write(text: str) -> Path:
        path = tmp_path / f"sweep{next(counter)}.toml"
        path.write_text(text, encoding="utf-8")
        return path

    return write


def _wait_line(proc: subprocess.Popen, pattern: str, lines: list[str]) -> re.Match[str]:
    """Read ``proc``'s stderr until a line matches ``pattern`` (the rest keeps being drained)."""
    found: dict[str, re.Match[str]] = {}
    event = threading.Event()

    def drain() -> None:
        assert proc.stderr is not None
        for line in proc.stderr:
            lines.append(line)
            match = re.search(pattern, line)
            if match and not event.is_set():
                found["m"] = match
                event.set()
        event.set()

    threading.Thread(target=drain, daemon=True).start()
    if not event.wait(STARTUP_TIMEOUT) or "m" not in found:
        raise RuntimeError(f"{proc.args} did not print {pattern!r}:\n{''.join(lines)}")
    return found["m"]


@contextlib.contextmanager
def start_cluster(workers: int = 2, config: dict[str, str] | None = None) -> Iterator[str]:
    """``dask scheduler`` and ``workers`` single-threaded ``dask worker`` processes; yields the address.

    ``config`` adds environment variables (Dask reads ``DASK_...`` variables as configuration).
    """
    from distributed import Client

    env = {**os.environ, **(config or {})}
    procs: list[subprocess.Popen] = []
    logs: list[list[str]] = []
    try:
        sched = subprocess.Popen(
            [DASK, "scheduler", "--host", "127.0.0.1", "--port", "0", "--no-dashboard"],
            stderr=subprocess.PIPE,
            text=True,
            env=env,
        )
        procs.append(sched)
        logs.append([])
        address = _wait_line(sched, r"Scheduler at:\s+(tcp://\S+)", logs[-1]).group(1)
        for _ in range(workers):
            worker = subprocess.Popen(
                [
                    DASK,
                    "worker",
                    address,
                    "--nthreads",
                    "1",
                    "--nworkers",
                    "1",
                    "--host",
                    "127.0.0.1",
                    "--no-dashboard",
                ],
                stderr=subprocess.PIPE,
                text=True,
                env=env,
            )
            procs.append(worker)
            logs.append([])
            _wait_line(worker, r"Registered to:", logs[-1])
        with Client(address, timeout=STARTUP_TIMEOUT) as client:
            client.wait_for_workers(workers, timeout=STARTUP_TIMEOUT)
        yield address
    finally:
        for proc in reversed(procs):
            proc.terminate()
        deadline = time.monotonic() + 60
        for proc in procs:
            try:
                proc.wait(max(1.0, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                proc.kill()


@pytest.fixture(scope="module")
def dask_cluster(built_fmus: Path) -> Iterator[str]:
    """A scheduler and two single-threaded workers on 127.0.0.1, separate processes; yields the address."""
    with start_cluster() as address:
        yield address


def kill_when_started(scheduler: str, digest: str, sample: int, proc: subprocess.Popen) -> int | None:
    """SIGKILL the worker process in which ``sample`` of sweep ``digest`` starts; its pid (None: never)."""
    from distributed import Client
    from softarm.orchestrator.study.sweep.task import EVENT_TOPIC

    with Client(scheduler, timeout=120) as client:
        deadline = time.monotonic() + 900
        while time.monotonic() < deadline and proc.poll() is None:
            for _, msg in client.get_events(EVENT_TOPIC):
                if msg["sweep"] == digest and msg["sample"] == sample:  # started in this process
                    os.kill(msg["pid"], signal.SIGKILL)
                    return int(msg["pid"])
            time.sleep(0.05)  # polling interval of the event log, not a wait for an outcome
    return None


@pytest.fixture
def kill_worker() -> Callable[[str, str, int, subprocess.Popen], int | None]:
    """:func:`kill_when_started` as a fixture (test modules do not import each other)."""
    return kill_when_started


@pytest.fixture(scope="module")
def start_strict_cluster(built_fmus: Path) -> Iterator[str]:
    """A cluster (scheduler + two workers) whose scheduler allows no worker death per task."""
    with start_cluster(config={"DASK_DISTRIBUTED__SCHEDULER__ALLOWED_FAILURES": "0"}) as address:
        yield address

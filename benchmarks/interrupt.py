"""Benchmark: how fast ``softarm run`` ends after the first Ctrl-C while it steps.

    python benchmarks/interrupt.py [--repeat 3]

Each repeat starts ``softarm run default --out DIR`` (runs A and B, figures on) as a user does, waits
until run A is stepping (the ``step`` phase of the output folder's test hook, an event: its ready file),
sends SIGINT to the command and measures the wall time until the command has exited, and the CPU time
its processes used meanwhile (which depends less on the load). Printed: each repeat, the best wall
time, and the load average (the target is for an idle machine).

Target: <= 2.0 s from SIGINT to exit, best of ``--repeat``.
"""

from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
TARGET_S = 2.0  # s: from the first SIGINT to the command's exit
TIMEOUT_S = 600.0  # s: to reach the stepping, on a busy machine


def _tree_cpu(root: int) -> float:
    """CPU seconds (user + system) used so far by ``root`` and every process below it (Linux /proc)."""
    parents: dict[int, int] = {}
    cpu: dict[int, float] = {}
    tick = os.sysconf("SC_CLK_TCK")
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            fields = (entry / "stat").read_text().rsplit(")", 1)[1].split()
        except OSError:  # ended meanwhile
            continue
        parents[int(entry.name)] = int(fields[1])
        # utime, stime, and those of its children already reaped (cutime, cstime)
        cpu[int(entry.name)] = sum(int(v) for v in fields[11:15]) / tick
    tree, todo = set(), [root]
    while todo:
        pid = todo.pop()
        tree.add(pid)
        todo += [child for child, parent in parents.items() if parent == pid and child not in tree]
    return sum(cpu.get(pid, 0.0) for pid in tree)


def once(folder: Path) -> tuple[float, float]:
    """One ``softarm run`` stopped by SIGINT while stepping: wall seconds from the signal to its exit,
    and the CPU seconds its processes used meanwhile (less dependent on the machine's load)."""
    import resource

    ready = folder / "ready"
    env = {**os.environ, "SOFTARM_TEST_PAUSE": "step", "SOFTARM_TEST_PAUSE_FILE": str(ready)}
    proc = subprocess.Popen(
        [sys.executable, "-m", "softarm", "run", "default", "--out", str(folder / "out")],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        cwd=REPO,
        env=env,
    )
    try:
        deadline = time.monotonic() + TIMEOUT_S
        while not ready.exists():
            if proc.poll() is not None or time.monotonic() > deadline:
                raise RuntimeError("softarm run ended or never reached its stepping")
            time.sleep(0.005)
        before = resource.getrusage(resource.RUSAGE_CHILDREN)
        cpu_before = _tree_cpu(proc.pid)
        started = time.perf_counter()
        proc.send_signal(signal.SIGINT)
        proc.wait(timeout=TIMEOUT_S)
        wall = time.perf_counter() - started
        after = resource.getrusage(resource.RUSAGE_CHILDREN)  # the whole tree, each process reaped
        total = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
        return wall, total - cpu_before
    finally:
        if proc.poll() is None:
            proc.kill()


def main() -> int:
    """Run the repeats, print the times and whether the best meets :data:`TARGET_S`."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args()
    times = []
    for n in range(args.repeat):
        with tempfile.TemporaryDirectory(prefix="softarm_interrupt_") as tmp:
            wall, cpu = once(Path(tmp))
        times.append(wall)
        print(f"  repeat {n + 1}: {wall:.2f} s from SIGINT to exit, {cpu:.2f} CPU-s meanwhile", flush=True)
    best = min(times)
    load = ", ".join(f"{v:.1f}" for v in os.getloadavg())
    verdict = "meets" if best <= TARGET_S else "misses"
    print(f"softarm run, Ctrl-C while stepping: best {best:.2f} s wall (load average {load})")
    print(f"  {verdict} the target <= {TARGET_S} s (on an idle machine)")
    return 0 if best <= TARGET_S else 1


if __name__ == "__main__":
    sys.exit(main())

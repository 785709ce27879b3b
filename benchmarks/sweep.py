"""Benchmark: ``softarm sweep`` on Dask against the same runs one after the other.

16 samples (a grid over ``controller.Lambda1``) of the default scenario cut to 10 s. Measured:

* serial: the same 16 co-simulations as 16 ``softarm run`` commands, one after the other (what a user
  would do without ``sweep``), and as one ``softarm sweep --serial`` (in one process, no Dask);
* the sweep on a local Dask cluster of 1 and 2 worker processes (and more with ``--workers``), the
  whole command's wall time, cluster start and stop included.

Printed per cluster size: wall time, speed-up over the 16 ``softarm run``s, and the per-sample overhead
``wall x workers / samples - one run``, where one run is the median co-simulation wall time of a
sample in the serial sweep (``wall_time_s``), next to the issue-11 targets (speed-up >= 1.8 on 2 cores,
overhead <= 10 % of a run).

    python benchmarks/sweep.py [--samples 16] [--stop 10] [--workers 1 2]
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def _timed(argv: list[str]) -> float:
    started = time.perf_counter()
    subprocess.run(argv, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    return time.perf_counter() - started


def main() -> None:
    """Run the benchmark and print the figures."""
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--samples", type=int, default=16)
    parser.add_argument("--stop", type=float, default=10.0, help="simulated time per sample [s]")
    parser.add_argument("--workers", type=int, nargs="+", default=[1, 2])
    args = parser.parse_args()
    softarm = [sys.executable, "-m", "softarm"]
    import pandas as pd

    with tempfile.TemporaryDirectory(prefix="softarm-bench-sweep-") as tmp:
        root = Path(tmp)
        values = ", ".join(f"{8.0 + 0.25 * i:g}" for i in range(args.samples))
        desc = root / "bench.toml"
        desc.write_text(
            f'base = "default"\nset = {{ "experiment.stop" = {args.stop} }}\n'
            f'metrics = ["AC_all"]\n[grid]\n"controller.Lambda1" = [{values}]\n',
            encoding="utf-8",
        )
        subprocess.run([*softarm, "build"], check=True, stdout=subprocess.DEVNULL)
        runs = 0.0
        for i in range(args.samples):
            runs += _timed(
                [
                    *softarm,
                    "run",
                    "--set",
                    f"experiment.stop={args.stop}",
                    "--set",
                    f"controller.Lambda1={8.0 + 0.25 * i:g}",
                    "--no-companion",
                    "--no-figures",
                    "--out",
                    str(root / f"run{i}"),
                ]
            )
        serial_wall = _timed(
            [*softarm, "sweep", str(desc), "--out", str(root / "serial"), "--serial", "--no-figures"]
        )
        table = pd.read_parquet(root / "serial" / "samples.parquet")
        one_run = statistics.median(table["wall_time_s"])
        print(f"{args.samples} samples of the default scenario cut to {args.stop:g} s")
        print(f"  {args.samples} x softarm run, one after the other   wall {runs:7.2f} s")
        print(
            f"  softarm sweep --serial (one process)       wall {serial_wall:7.2f} s   "
            f"one run (median co-simulation) {one_run:.3f} s"
        )
        for n in args.workers:
            wall = _timed(
                [
                    *softarm,
                    "sweep",
                    str(desc),
                    "--out",
                    str(root / f"w{n}"),
                    "--workers",
                    str(n),
                    "--no-figures",
                ]
            )
            overhead = wall * n / args.samples - one_run
            print(
                f"  softarm sweep --workers {n:<2}                  wall {wall:7.2f} s   "
                f"speed-up {runs / wall:5.2f}x over the softarm runs, {serial_wall / wall:5.2f}x over "
                f"--serial; per-sample overhead {overhead:+.3f} s = "
                f"{100 * overhead / one_run:+.1f} % of a run"
            )
        print(
            "targets (2 cores): speed-up >= 1.8x (wall <= 0.55 x the softarm runs), overhead <= 10 % of a run"
        )


if __name__ == "__main__":
    main()

"""Benchmark: a sweep of what happens after t = T, from a snapshot at T against every sample from 0.

The study: the default scenario (40 s), a constant external torque on joint 1 from T = 30 s on, its
size swept over ``--samples`` values (``plant.tau_ext1``, an input no connection drives). From the
snapshot, each sample restores the state at T and steps 10 s; from 0, each sample steps 40 s, the
torque coming from a TorquePulse FMU that switches on between T - h and T (``pulsed.toml``; the same
numbers, which the benchmark checks: the two tables are compared bit for bit). Both sweeps run serially
in this process (``softarm.sweep(serial=True)``), so the figures are the stepping itself, not a
cluster's start-up.

Printed: the wall time of the snapshot run (once), of each sweep, per sample, and the saving.

    python benchmarks/snapshot_sweep.py [--samples 8] [--stop 40] [--at 30] [--native]
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np

METRICS = ["q1_err_max_{a:g}_{b:g}", "q1_err_rms_{a:g}_{b:g}", "pihat_err_final", "n_saturated"]

#: the default study with the torque from a TorquePulse FMU (the samples from 0)
PULSED = Path(__file__).resolve().parent / "pulsed.toml"


def main() -> None:
    """Run the benchmark and print the figures."""
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--samples", type=int, default=8)
    parser.add_argument("--stop", type=float, default=40.0, help="simulated time per sample [s]")
    parser.add_argument("--at", type=float, default=30.0, help="the snapshot's time T [s]")
    parser.add_argument("--native", action="store_true", help="the native FMUs (C)")
    args = parser.parse_args()
    from softarm.orchestrator.study.app.api import ensure_fmus

    import softarm

    ensure_fmus()  # built when missing, before anything is timed
    window = (args.at, args.stop)
    metrics = [m.format(a=window[0], b=window[1]) for m in METRICS]
    torques = [round(0.1 * (i + 1) * (-1) ** i, 6) for i in range(args.samples)]
    with tempfile.TemporaryDirectory(prefix="softarm-bench-snapshot-") as tmp:
        root = Path(tmp)
        started = time.perf_counter()
        study = softarm.run(
            set={"experiment.stop": args.stop}, companion=False, native=args.native, snapshot_at=args.at
        )
        snap_wall = time.perf_counter() - started
        snapshot = study.snapshots[0].write(root / "at.snapshot")
        late = {
            "base": "default",
            "set": {"experiment.stop": args.stop},
            "metrics": metrics,
            "windows": [list(window)],
            "grid": {"plant.tau_ext1": torques},
        }
        onset = args.at - 0.5e-3  # between t_(K-1) and t_K: the plant gets the torque from step K on
        whole = {
            "base": str(PULSED),
            "set": {"experiment.stop": args.stop, "pulse.start": onset},
            "metrics": metrics,
            "windows": [list(window)],
            "grid": {"pulse.amplitude1": torques},
        }
        started = time.perf_counter()
        from_snapshot = softarm.sweep(late, serial=True, from_snapshot=snapshot, native=args.native)
        late_wall = time.perf_counter() - started
        started = time.perf_counter()
        from_zero = softarm.sweep(whole, serial=True, native=args.native)
        whole_wall = time.perf_counter() - started
    same = np.array_equal(from_snapshot[metrics].to_numpy(), from_zero[metrics].to_numpy())
    n = args.samples
    kind = "native" if args.native else "pythonfmu"
    print(f"{n} samples of {args.stop:g} s ({kind} FMUs), what happens after T = {args.at:g} s")
    print(f"  snapshot run (0 .. {args.stop:g} s, once): {snap_wall:.2f} s")
    print(f"  sweep from the snapshot: {late_wall:.2f} s ({late_wall / n:.3f} s per sample)")
    print(f"  sweep from 0:            {whole_wall:.2f} s ({whole_wall / n:.3f} s per sample)")
    print(
        f"  saving: {whole_wall - late_wall:.2f} s ({1 - late_wall / whole_wall:.0%} of the sweep, "
        f"x{whole_wall / late_wall:.2f}); with the snapshot run counted: "
        f"x{whole_wall / (late_wall + snap_wall):.2f}"
    )
    print(f"  tables equal bit for bit: {same}")


if __name__ == "__main__":
    main()

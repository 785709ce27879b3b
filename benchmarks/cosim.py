"""Benchmark: the default 40 s scenario co-simulated through the FMUs vs the same math in-process.

Prints wall times, their ratio, the real-time factors and the peak memory of each side. Each side runs
in its own child process (so peak RSS is its own) and is repeated; the best wall time counts, as the
least disturbed by other load on the machine.

    python benchmarks/cosim.py [--repeat 3] [--stop 40]

Targets (issue 4): co-simulation <= 1.3x the direct loop, and >= 20x faster than real time.
"""

from __future__ import annotations

import argparse
import json
import resource
import subprocess
import sys
import time
from pathlib import Path


def _direct(stop: float) -> dict[str, float]:
    from orchestrator.direct import run_direct

    started = time.perf_counter()
    run_direct(t_end=stop)
    return {"wall": time.perf_counter() - started}


def _cosim(stop: float) -> dict[str, float]:
    from fmus.build import build_all
    from orchestrator.master import simulate
    from orchestrator.study import default_fmu_dir, load_scenario, missing_fmus
    from orchestrator.system import apply_overrides

    system, _ = load_scenario("default", default_fmu_dir())
    if missing_fmus(system):
        build_all(default_fmu_dir())
    system = apply_overrides(system, [f"experiment.stop={stop}"])
    started = time.perf_counter()
    results = simulate(system)
    total = time.perf_counter() - started
    return {"wall": results.wall_time, "wall_with_loading": total}


def _child(part: str, stop: float) -> dict[str, float]:
    out = (_direct if part == "direct" else _cosim)(stop)
    out["peak_rss_mib"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    return out


def _run_part(part: str, stop: float) -> dict[str, float]:
    proc = subprocess.run(
        [sys.executable, str(Path(__file__).resolve()), "--child", part, "--stop", str(stop)],
        check=True,
        capture_output=True,
        text=True,
    )
    return json.loads(proc.stdout.strip().splitlines()[-1])


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=3, help="runs per side (best wall time counts)")
    parser.add_argument("--stop", type=float, default=40.0, help="simulated time [s]")
    parser.add_argument("--child", choices=("direct", "cosim"), help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.child:
        print(json.dumps(_child(args.child, args.stop)))
        return 0
    runs = {part: [_run_part(part, args.stop) for _ in range(args.repeat)] for part in ("direct", "cosim")}
    best = {part: min(r["wall"] for r in rs) for part, rs in runs.items()}
    steps = round(args.stop / 1e-3)
    print(f"default scenario, {args.stop:g} s simulated, {steps} steps of 1 ms, best of {args.repeat}")
    for part, label in (("direct", "direct loop (no FMI)"), ("cosim", "co-simulation via FMUs")):
        walls = ", ".join(f"{r['wall']:.2f}" for r in runs[part])
        peak = max(r["peak_rss_mib"] for r in runs[part])
        print(
            f"  {label:24s} wall {best[part]:6.2f} s  ({walls})  {1e6 * best[part] / steps:6.1f} us/step  "
            f"real-time factor {args.stop / best[part]:5.1f}x  peak RSS {peak:6.0f} MiB"
        )
    loading = min(r["wall_with_loading"] for r in runs["cosim"])
    print(f"  co-simulation incl. FMU loading and initialisation: {loading:.2f} s")
    ratio = best["cosim"] / best["direct"]
    print(f"  ratio co-simulation / direct: {ratio:.2f}  (target <= 1.3)")
    print(f"  co-simulation real-time factor: {args.stop / best['cosim']:.1f}x  (target >= 20x)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

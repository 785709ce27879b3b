"""Benchmark: the default 40 s scenario co-simulated through the FMUs vs the same math in-process.

Prints wall times, their ratio, the real-time factors and the peak memory of each side. Each side runs
in its own child process (so peak RSS is its own) and is repeated; the best wall time counts, as the
least disturbed by other load on the machine.

To show where the difference goes, it also steps the FMU classes of ``fmus/`` in-process, wired as in
the controller-first order (docs/model.md) but without FMI (the cost of the FMU wrappers: input checks,
clipping, time guard, outputs),
and measures the FMI bridge: the FMI calls the master makes per step and the cost of one bare
fmi2GetReal through the FMU binary.

    python benchmarks/cosim.py [--repeat 3] [--stop 40] [--no-end-to-end]

With the parts of ``benchmarks/end_to_end.py`` interleaved into the same rounds, it prints every ratio
in one run, with the machine's core count: end to end / stepping of run A, co-simulation /
direct loop, ours vs Ecos and libcosim, the start-up of ``softarm --help`` and ``softarm verify``, and
``softarm run default`` with the pythonfmu FMUs and with ``--native`` against the stepping of its longer
run, with the bytes a run writes (``end_to_end.py --ratios``).

Targets: co-simulation <= 1.6x the direct loop (an earlier target was 1.3x), >= 20x faster than real
time; the others in ``end_to_end.py``.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path


def stepping_cpu_probe() -> tuple[dict[str, float], object]:
    """A progress callback for ``simulate`` that notes the CPU time at the first and the last step.

    CPU seconds of this process between them (``cpu``) are the stepping's own, which other load on the
    machine inflates far less than its wall time.
    """
    marks: dict[str, float] = {}

    def progress(k: int, n: int, t: float) -> None:
        marks.setdefault("first", time.process_time())
        if k >= n:
            marks["cpu"] = time.process_time() - marks["first"]

    return marks, progress


def _direct(stop: float) -> dict[str, float]:
    from softarm.orchestrator.study.direct import run_direct

    started, cpu = time.perf_counter(), time.process_time()
    run_direct(t_end=stop)
    return {"wall": time.perf_counter() - started, "cpu": time.process_time() - cpu}


def _cosim(stop: float) -> dict[str, float]:
    from softarm.fmus.build import build_all
    from softarm.orchestrator.master import simulate
    from softarm.orchestrator.study.runs import default_fmu_dir, load_scenario, missing_fmus
    from softarm.orchestrator.system import apply_overrides

    system, _ = load_scenario("default", default_fmu_dir())
    if missing_fmus(system):
        build_all(default_fmu_dir())
    system = apply_overrides(system, [f"experiment.stop={stop}"])
    marks, progress = stepping_cpu_probe()
    started = time.perf_counter()
    results = simulate(system, progress=progress, progress_every=1000)
    total = time.perf_counter() - started
    return {"wall": results.wall_time, "wall_with_loading": total, "cpu": marks["cpu"]}


def _classes(stop: float) -> dict[str, float]:
    """The plant and controller FMU classes stepped in-process in the S13 order, no FMI in between."""
    from softarm.fmus.controller_fmu import SoftArmController
    from softarm.fmus.plant_fmu import SoftArmPlant

    plant = SoftArmPlant(instance_name="plant", resources=".", visible=False)
    controller = SoftArmController(instance_name="controller", resources=".", visible=False)
    for slave in (controller, plant):
        slave.setup_experiment(0.0, stop, None)
        slave.enter_initialization_mode()
        slave.exit_initialization_mode()
    measured = ("q1", "q2", "q1dot", "q2dot", "S1", "S2")
    pressures = ("P1a", "P1b", "P2a", "P2b")
    h, n = 1e-3, round(stop / 1e-3)
    started, cpu = time.perf_counter(), time.process_time()
    for k in range(n):
        t = k * h
        controller.__dict__.update(zip(measured, plant.values(measured), strict=True))
        ok = controller.do_step(t, h)
        plant.__dict__.update(zip(pressures, controller.values(pressures), strict=True))
        if not (ok and plant.do_step(t, h)):
            raise RuntimeError(f"in-process step failed at t = {t} s")
    return {"wall": time.perf_counter() - started, "cpu": time.process_time() - cpu}


def _bridge(stop: float) -> dict[str, object]:
    """FMI calls per step of the master (counted on a short run) and the cost of one bare call."""
    import softarm.orchestrator.slaves as slaves
    from softarm.orchestrator.master import simulate
    from softarm.orchestrator.study.runs import default_fmu_dir, load_scenario
    from softarm.orchestrator.system import apply_overrides

    counts: dict[str, int] = {}
    bare = slaves.bare_functions

    def counted(name: str, function: Callable[..., int]) -> Callable[..., int]:
        def call(*args: object) -> int:
            counts[name] = counts.get(name, 0) + 1
            return function(*args)

        return call

    def counting(fmu: object) -> object:  # the master's hot FMI functions, counted
        functions = bare(fmu)
        wrapped = {name: counted(name, f) for name, f in functions.functions.items()}
        return slaves.BareFunctions(wrapped, functions.addresses)

    def calls_in_run(n: int) -> dict[str, int]:
        counts.clear()
        system, _ = load_scenario("default", default_fmu_dir())
        simulate(apply_overrides(system, [f"experiment.stop={n * 1e-3}"]), validate=False)
        return dict(counts)

    slaves.bare_functions = counting
    try:
        short, long = calls_in_run(100), calls_in_run(300)
    finally:
        slaves.bare_functions = bare
    # the difference of two run lengths leaves out the calls of initialisation and the last row
    per_step = {name: (long[name] - short.get(name, 0)) / 200 for name in long}
    return {"wall": 0.0, "calls_per_step": per_step, "bare_call_us": _bare_call_us()}


def _bare_call_us(calls: int = 20000, blocks: int = 5) -> float:
    """Best per-call time of fmi2GetReal of one Real output of SoftArmPlant [us]."""
    import ctypes

    import fmpy
    from fmpy.fmi2 import FMU2Slave
    from softarm.orchestrator.slaves import bare_functions, free_instance
    from softarm.orchestrator.study.runs import default_fmu_dir

    path = str(default_fmu_dir() / "SoftArmPlant.fmu")
    md = fmpy.read_model_description(path)
    fmu = FMU2Slave(
        guid=md.guid,
        unzipDirectory=fmpy.extract(path),
        modelIdentifier=md.coSimulation.modelIdentifier,
        instanceName="floor",
    )
    fmu.instantiate()
    fmu.setupExperiment(startTime=0.0)
    fmu.enterInitializationMode()
    fmu.exitInitializationMode()
    bare = bare_functions(fmu)  # called as the master calls it
    get = bare.functions["fmi2GetReal"]
    vrs = (ctypes.c_uint * 1)(next(v.valueReference for v in md.modelVariables if v.name == "q1"))
    values = (ctypes.c_double * 1)()
    args = bare.values_args(fmu.component, vrs, 1, values)
    best = float("inf")
    for _ in range(blocks):
        started = time.perf_counter()
        for _ in range(calls):
            get(*args)
        best = min(best, (time.perf_counter() - started) / calls)
    fmu.terminate()
    free_instance(fmu)
    return 1e6 * best


def _child(part: str, stop: float) -> dict[str, float]:
    out = {"direct": _direct, "cosim": _cosim, "classes": _classes, "bridge": _bridge}[part](stop)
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


#: co-simulation / direct loop, per step
PER_STEP_TARGET = 1.6

PARTS = (
    ("direct", "direct loop (no FMI)"),
    ("classes", "FMU classes, no FMI"),
    ("cosim", "co-simulation via FMUs"),
)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=3, help="runs per side (best wall time counts)")
    parser.add_argument("--stop", type=float, default=40.0, help="simulated time [s]")
    parser.add_argument("--child", choices=("direct", "classes", "cosim", "bridge"), help=argparse.SUPPRESS)
    parser.add_argument(
        "--no-end-to-end",
        action="store_true",
        help="per-step parts only",
    )
    args = parser.parse_args(argv)
    if args.child:
        print(json.dumps(_child(args.child, args.stop)))
        return 0
    print(f"machine: {os.cpu_count()} cores (os.cpu_count), load average {_load()}")
    runs: dict[str, list[dict]] = {part: [] for part, _ in PARTS}

    def one_round() -> None:
        for part, _ in PARTS:
            runs[part].append(_run_part(part, args.stop))

    end_to_end = None
    if args.no_end_to_end:
        for _ in range(args.repeat):  # interleaved, so that a slow spell of the machine hits every side
            one_round()
    else:
        sys.path.insert(0, str(Path(__file__).resolve().parent))
        import end_to_end

        measured = end_to_end.measure(args.repeat, args.stop, between=one_round)  # rounds interleaved
    bridge = _run_part("bridge", args.stop)
    best = {part: min(r["wall"] for r in rs) for part, rs in runs.items()}
    steps = round(args.stop / 1e-3)
    us = {part: 1e6 * wall / steps for part, wall in best.items()}
    print(f"default scenario, {args.stop:g} s simulated, {steps} steps of 1 ms, best of {args.repeat}")
    for part, label in PARTS:
        walls = ", ".join(f"{r['wall']:.2f}" for r in runs[part])
        peak = max(r["peak_rss_mib"] for r in runs[part])
        print(
            f"  {label:24s} wall {best[part]:6.2f} s  ({walls})  {us[part]:6.1f} us/step  "
            f"real-time factor {args.stop / best[part]:5.1f}x  peak RSS {peak:6.0f} MiB"
        )
    loading = min(r["wall_with_loading"] for r in runs["cosim"])
    print(f"  co-simulation incl. FMU loading and initialisation: {loading:.2f} s")
    ratio = best["cosim"] / best["direct"]
    verdict = "met" if ratio <= PER_STEP_TARGET else "NOT met"
    print(f"  ratio co-simulation / direct: {ratio:.2f}  (target <= {PER_STEP_TARGET:g}: {verdict})")
    cpu = {part: min(r["cpu"] for r in rs) for part, rs in runs.items()}
    print(
        f"  the same by CPU time (steadier on a loaded machine): direct {cpu['direct']:.2f} s, classes "
        f"{cpu['classes']:.2f} s, co-simulation {cpu['cosim']:.2f} s, "
        f"ratio {cpu['cosim'] / cpu['direct']:.2f}"
    )
    print(f"  co-simulation real-time factor: {args.stop / best['cosim']:.1f}x  (target >= 20x)")
    calls = bridge["calls_per_step"]
    total_calls = sum(calls.values())
    floor = total_calls * bridge["bare_call_us"]
    listing = ", ".join(f"{name.removeprefix('fmi2')} {count:g}" for name, count in sorted(calls.items()))
    print("where the time goes, per step:")
    print(f"  model math (direct loop)                 {us['direct']:6.1f} us")
    print(f"  + FMU wrappers (classes without FMI)     {us['classes'] - us['direct']:6.1f} us")
    print(f"  + FMI bridge (co-simulation - classes)   {us['cosim'] - us['classes']:6.1f} us")
    print(
        f"  FMI calls per step: {total_calls:g} ({listing}); one fmi2GetReal of one value as the master "
        f"calls it (the binary's built-in, answered in C): {bridge['bare_call_us']:.2f} us, so "
        f"{floor:.1f} us of the bridge at least; the rest is the Python around the calls (the master's "
        "copies and recording, the slave objects' methods, the binary's entry into the Python slave at "
        "each doStep)"
    )
    if end_to_end is not None:
        print(f"end to end, best of {args.repeat}, interleaved with the runs above:")
        print("\n".join(end_to_end.report(measured, stepping_a=best["cosim"], stepping_a_cpu=cpu["cosim"])))
        import tempfile

        work = Path(tempfile.mkdtemp(prefix="softarm-ratios-"))
        try:  # the pythonfmu and --native ratios and the output's size (end_to_end.py --ratios)
            print("\n".join(end_to_end.ratio_lines(end_to_end.measure_ratios(args.repeat, args.stop, work))))
        finally:
            import shutil

            shutil.rmtree(work, ignore_errors=True)
    print(f"machine load average at the end: {_load()}")
    return 0


def _load() -> str:
    """The 1, 5 and 15 minute load averages (other work on the machine skews every wall time)."""
    try:
        return ", ".join(f"{v:.1f}" for v in os.getloadavg())
    except OSError:
        return "unknown"


if __name__ == "__main__":
    raise SystemExit(main())

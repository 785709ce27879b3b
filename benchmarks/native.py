"""Benchmark: the native FMUs (models in C) beside the pythonfmu FMUs, in one run.

1. One plant doStep of 1 ms and one controller doStep, timed in a small C host (compiled here) that
   loads each FMU's binary itself: the native binary, and the pythonfmu FMU's binary (which starts
   Python inside the same host). Target: <= 2 us per native doStep.
2. The default study's stepping through softarm's master (``orchestrator.master.simulate``), native vs
   pythonfmu FMUs, in this process; wall and CPU seconds. Target: >= 10x. With native FMUs the master is
   the floor: the script prints what the FMI calls themselves cost per step (from 1.) and what is left,
   and the native FMUs' stepping in the master's Python loop (what its compiled loop saves).
3. ``softarm sweep`` of a subset of the robustness study (``--samples`` per stiffness source; the full
   study is 600 runs of 40 s) end to end, with and without ``--native``, and the median time of one
   sample on its worker; from these, the whole study's end-to-end time extrapolated (the subset's time
   beyond its samples, mostly the Dask cluster's start, plus 600 median samples over the workers).
   Target: >= 5x for the whole study.

    python benchmarks/native.py [--stop 40] [--samples 2] [--no-sweep] [--steps 20000]

The machine's core count and load average are printed first: the figures are only as quiet as the
machine (CPU seconds are less disturbed by other load than wall seconds).
"""

from __future__ import annotations

import argparse
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HOST = r"""
#define _POSIX_C_SOURCE 200809L
#include <dlfcn.h>
#include <stdio.h>
#include <stdlib.h>
#include <time.h>
#include "fmi2Functions.h"

static void logger(fmi2ComponentEnvironment e, fmi2String n, fmi2Status s, fmi2String c, fmi2String m, ...)
{
    (void)e, (void)n, (void)c;
    if (s >= fmi2Warning) fprintf(stderr, "%s\n", m);
}

static double now(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_PROCESS_CPUTIME_ID, &ts); /* CPU time: other load on the machine inflates it less */
    return ts.tv_sec + 1e-9 * ts.tv_nsec;
}

/* usage: host BINARY GUID RESOURCE_URI STEPS [VR VALUE]...  (Real inputs set once, before initialization) */
int main(int argc, char **argv)
{
    if (argc < 5) return 1;
    void *lib = dlopen(argv[1], RTLD_NOW | RTLD_LOCAL);
    if (!lib) { fprintf(stderr, "%s\n", dlerror()); return 2; }
#define SYM(name) fmi2##name##TYPE *name = (fmi2##name##TYPE *)dlsym(lib, "fmi2" #name)
    SYM(Instantiate); SYM(SetupExperiment); SYM(EnterInitializationMode); SYM(ExitInitializationMode);
    SYM(DoStep); SYM(SetReal); SYM(Terminate); SYM(FreeInstance);
    fmi2CallbackFunctions cb = {logger, calloc, free, NULL, NULL};
    fmi2Component c = Instantiate("bench", fmi2CoSimulation, argv[2], argv[3], &cb, fmi2False, fmi2False);
    if (!c) return 3;
    long steps = atol(argv[4]);
    SetupExperiment(c, fmi2False, 0.0, 0.0, fmi2False, 0.0);
    EnterInitializationMode(c);
    for (int i = 5; i + 1 < argc; i += 2) {
        fmi2ValueReference vr = (fmi2ValueReference)atoi(argv[i]);
        fmi2Real v = atof(argv[i + 1]);
        SetReal(c, &vr, 1, &v);
    }
    if (ExitInitializationMode(c) != fmi2OK) return 4;
    double t0 = now();
    for (long k = 0; k < steps; k++) {
        if (DoStep(c, k * 1e-3, 1e-3, fmi2True) != fmi2OK) {
            fprintf(stderr, "doStep %ld failed\n", k);
            return 5;
        }
    }
    double t1 = now();
    printf("%.6f\n", (t1 - t0) / steps * 1e6);
    Terminate(c);
    FreeInstance(c);
    return 0;
}
"""


def machine() -> str:
    load = os.getloadavg()
    return f"{os.cpu_count()} cores, load average {load[0]:.2f} / {load[1]:.2f} / {load[2]:.2f} (1/5/15 min)"


def compile_host(folder: Path) -> Path:
    from softarm.fmus.build import c_compiler, fmi_headers

    compiler = c_compiler()
    if compiler is None:
        raise SystemExit("benchmarks/native.py needs a C compiler")
    (folder / "host.c").write_text(HOST, encoding="ascii")
    exe = folder / "host"
    argv = [compiler, "-O2", "-std=c11", f"-I{fmi_headers()}", "-o", str(exe), str(folder / "host.c"), "-ldl"]
    subprocess.run(argv, check=True)
    return exe


def do_step_us(host: Path, fmu: Path, folder: Path, steps: int, inputs: dict[str, float]) -> float:
    """Microseconds per doStep of ``fmu`` in the C host (its inputs held at ``inputs``)."""
    import fmpy

    md = fmpy.read_model_description(str(fmu))
    dest = folder / fmu.stem
    fmpy.extract(str(fmu), str(dest))
    binary = dest / "binaries" / "linux64" / f"{md.coSimulation.modelIdentifier}.so"
    vr = {v.name: v.valueReference for v in md.modelVariables}
    args = [str(a) for name, value in inputs.items() for a in (vr[name], repr(value))]
    uri = (dest / "resources").as_uri()
    out = subprocess.run(
        [str(host), str(binary), md.guid, uri, str(steps), *args], capture_output=True, text=True, check=True
    )
    return float(out.stdout.strip())


def stepping(system, native: bool, compiled: bool = True) -> tuple[float, float, int]:
    """Wall and CPU seconds of the stepping of one run (set-up excluded), and the number of steps.

    ``compiled=False``: the master's Python loop (bare FMI calls through ctypes) instead of its compiled
    loop. The run is timed from the progress call after step 0 to the one after the final row (the
    only two: a progress call ends a chunk of the compiled loop).
    """
    from softarm.orchestrator import master, stepping
    from softarm.orchestrator.study.native import use_native

    if native:
        system = use_native(system)
    marks: dict[str, tuple[float, float]] = {}

    def progress(k: int, n: int, t: float) -> None:
        marks.setdefault("first", (time.perf_counter(), time.process_time()))
        marks["last"] = (time.perf_counter(), time.process_time())
        marks["n"] = (n, n)

    planned = stepping.compiled_plan
    if not compiled:
        stepping.compiled_plan = lambda plan, bare: None
    try:
        master.simulate(system, validate=False, progress=progress, progress_every=system.experiment.n_steps)
    finally:
        stepping.compiled_plan = planned
    (w0, c0), (w1, c1) = marks["first"], marks["last"]
    return w1 - w0, c1 - c0, int(marks["n"][0])


def sweep_seconds(description: Path, out: Path, native: bool) -> tuple[float, float, float]:
    """Wall seconds of ``softarm sweep`` end to end, the CPU seconds of it and its workers, and the
    median wall seconds of one sample on its worker (``wall_time_s`` of the sweep's table, each
    worker's first sample left out when it ran others)."""
    import pandas as pd

    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    argv = [sys.executable, "-m", "softarm", "sweep", str(description), "--out", str(out), "--no-figures"]
    start = time.perf_counter()
    subprocess.run([*argv, *(["--native"] if native else [])], check=True, capture_output=True)
    wall = time.perf_counter() - start
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    table = pd.read_parquet(out / "samples.parquet")
    # each worker's first sample also pays for its imports: left out when there are others
    later = table[table["sample"] != table.groupby("worker")["sample"].transform("min")]
    sample = float((later if len(later) else table)["wall_time_s"].median())
    return wall, (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime), sample


def full_study(wall: float, sample: float, runs: int, workers: int, total: int = 600) -> float:
    """The end-to-end seconds of ``total`` runs extrapolated from a subset of ``runs``: what the subset
    took beyond its samples (the cluster's start, each worker's first sample, the table) plus ``total``
    samples of the median time shared by ``workers``."""
    fixed = max(0.0, wall - runs * sample / workers)
    return fixed + total * sample / workers


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--stop", type=float, default=40.0, help="stop time of the stepping benchmark [s]")
    parser.add_argument("--samples", type=int, default=2, help="robustness draws per stiffness source")
    parser.add_argument("--steps", type=int, default=20000, help="doSteps per FMU in the C host")
    parser.add_argument("--no-sweep", action="store_true", help="skip the sweep (the longest part)")
    args = parser.parse_args()

    from softarm.fmus.build import build_all, default_fmu_dir
    from softarm.fmus.native_build import build_native
    from softarm.orchestrator.study.runs import load_scenario
    from softarm.orchestrator.system import apply_overrides

    print(f"machine: {machine()}")
    fmu_dir = default_fmu_dir()
    if not (fmu_dir / "SoftArmPlant.fmu").is_file():
        build_all(fmu_dir)
    build_native(fmu_dir)

    # 1. doStep in a C host
    with tempfile.TemporaryDirectory(prefix="softarm_bench_") as tmp:
        folder = Path(tmp)
        host = compile_host(folder)
        pressures = {"P1a": 2e5, "P1b": 2e5, "P2a": 2e5, "P2b": 2e5}
        print(
            f"\n1. one doStep of 1 ms in a C host ({args.steps} steps each), CPU microseconds (target <= 2):"
        )
        per_step = {}
        for model, inputs in (("SoftArmPlant", pressures), ("SoftArmController", {})):
            native = do_step_us(host, fmu_dir / f"{model}Native.fmu", folder, args.steps, inputs)
            python = do_step_us(host, fmu_dir / f"{model}.fmu", folder, max(1000, args.steps // 20), inputs)
            per_step[model] = native
            ratio = python / native
            print(
                f"   {model:18s} native {native:8.3f} us   pythonfmu {python:8.1f} us   ratio {ratio:6.0f}x"
            )

    # 2. the default study's stepping through the master
    system, _ = load_scenario("default", fmu_dir)
    system = apply_overrides(system, [f"experiment.stop={args.stop!r}"])
    pw, pc, n = stepping(system, native=False)
    nw, nc, _ = stepping(system, native=True)
    lw, lc, _ = stepping(system, native=True, compiled=False)
    print(f"\n2. stepping of the default study ({args.stop:g} s, {n} steps) through the master:")
    print(f"   pythonfmu {pw:7.2f} s wall {pc:7.2f} s CPU   ({pc / n * 1e6:6.1f} us CPU per step)")
    print(f"   native    {nw:7.2f} s wall {nc:7.2f} s CPU   ({nc / n * 1e6:6.1f} us CPU per step)")
    print(f"   ratio     {pw / nw:7.1f}x wall {pc / nc:6.1f}x CPU   (target >= 10x)")
    print(
        f"   native FMUs, the master's Python loop instead of its compiled one: {lw:.2f} s wall "
        f"{lc:.2f} s CPU ({lc / n * 1e6:.1f} us CPU per step, ratio {pc / lc:.1f}x CPU)"
    )
    fmi = per_step["SoftArmPlant"] + per_step["SoftArmController"]
    print(
        f"   per step with native FMUs: {nc / n * 1e6:.2f} us CPU, of which the two doSteps' model work "
        f"is {fmi:.2f} us (from 1.); the rest is the 2 sets, 3 gets and the recorded snapshot of the "
        f"compiled loop ({max(0.0, nc / n * 1e6 - fmi):.2f} us). In the Python loop the same calls cost "
        f"{max(0.0, (lc - nc) / n * 1e6):.1f} us more: ctypes' argument handling and the interpreter"
    )

    # 3. a subset of the robustness sweep, end to end
    if not args.no_sweep:
        from softarm.orchestrator.study.sweep.description import resolve_sweep_path

        text = resolve_sweep_path("robustness").read_text(encoding="utf-8")
        text = text.replace("samples = 200", f"samples = {args.samples}")
        with tempfile.TemporaryDirectory(prefix="softarm_bench_sweep_") as tmp:
            description = Path(tmp) / "robustness_subset.toml"
            description.write_text(text, encoding="utf-8")
            runs = 3 * args.samples
            pw, pc, ps = sweep_seconds(description, Path(tmp) / "python", native=False)
            nw, nc, ns = sweep_seconds(description, Path(tmp) / "native", native=True)
        workers = os.cpu_count() or 1  # the local cluster's default: one worker process per core
        pf, nf = full_study(pw, ps, runs, workers), full_study(nw, ns, runs, workers)
        print(
            f"\n3. softarm sweep robustness, subset of {runs} runs of 40 s (the study has 600), end to end:"
        )
        print(f"   pythonfmu {pw:7.1f} s wall {pc:7.1f} s CPU   one sample {ps:6.2f} s wall (median)")
        print(f"   native    {nw:7.1f} s wall {nc:7.1f} s CPU   one sample {ns:6.2f} s wall (median)")
        print(f"   ratio     {pw / nw:7.1f}x wall {pc / nc:6.1f}x CPU   one sample {ps / ns:5.1f}x")
        print(
            f"   the 600 runs, extrapolated ({workers} workers; the subset's time beyond its samples kept): "
            f"pythonfmu {pf / 60:.1f} min, native {nf / 60:.1f} min, ratio {pf / nf:.1f}x (target >= 5x)"
        )
    print(f"\nmachine at the end: {machine()}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

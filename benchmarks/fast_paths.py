"""Benchmark: every algorithm and system on the master's fast path, the native SSP beside Ecos and
libcosim, sweeps against their floor, and the start of ``softarm --help``, in one run.

Each figure is printed beside its peer, its target and the figure measured before this work (the
"before" column, from the issue that set the targets: 2 idle cores, 2026-12-23). The machine's core
count and load average are printed first and last: wall times are only as quiet as the machine, so
CPU times are printed beside them.

1. **The master's own cost per step**, per algorithm and system: the CPU time of a run's steps through
   softarm's master (``orchestrator.master.simulate``, every step recorded; the CPU of the thread
   that steps, each the first run of its own process as in ``softarm run``, best of ``--repeat``)
   minus the models' own cost (one doStep of the native plant and of the native controller, timed in
   a small C host that loads each binary itself, as ``benchmarks/native.py`` does, in the same
   rounds). Systems: the default study (Gauss-Seidel), the same in Jacobi, the exported native SSP
   (Jacobi, loaded from the archive), the disturbance study (three components), linear transforms on
   the pressures (factor and offset), and a recording subset. Target <= 0.5 us.
2. **``softarm run SSP`` beside Ecos and libcosim**: the stepping of the exported native SSP of the
   default study (40 000 steps) in our master (every variable recorded at every step), in Ecos
   (``ecospy``, ``step(n)``) and libcosim (``libcosimpy``, ``step(n)``), which run without observers.
   Each in its own process, interleaved over ``--repeat`` rounds, best wall time. Target: ours >= 2x
   faster than each.
3. **Sweeps**: ``softarm sweep`` of the shipped 600-sample robustness study with ``--native`` on 2
   workers, end to end as a user starts it (``--no-figures``: the figures are drawn after the samples
   and are not part of the floor), against its floor: 600 x one run's stepping / 2, one run's stepping
   being the best wall time of the default study's native stepping in 1. The same for 60 samples (20 draws per
   stiffness source). Targets <= 1.5x and <= 3x.
4. **``softarm --help``**: wall clock of the command (best of ``--repeat``, after one untimed call that
   leaves Python's bytecode cache). Target <= 0.3 s.

    python benchmarks/fast_paths.py [--repeat 5] [--no-sweep] [--no-600] [--sweeps-only] [--stop 40]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import ClassVar

HERE = Path(__file__).resolve().parent
REPO = HERE.parent
sys.path.insert(0, str(HERE))

#: the figures before this work (the issue's, 2 idle cores) and the targets
BEFORE = {
    "master_us": {
        "jacobi": 7.0,
        "ssp": 7.0,
    },  # "Jacobi from an SSP costs about 7 us a step beyond the models"
    "peers": {"ecos": 0.11 / 0.32, "libcosim": 1.8 / 0.32},  # their time / ours: Ecos 2.9x faster than us
    "sweep_600": 2.7,
    "sweep_60": 4.0,
}
TARGETS = {"master_us": 0.5, "peers": 2.0, "sweep_600": 1.5, "sweep_60": 3.0, "help_s": 0.3}
VARIANTS = (
    ("gauss-seidel", "default study, Gauss-Seidel"),
    ("jacobi", "default study, Jacobi"),
    ("ssp", "exported native SSP (Jacobi)"),
    ("three", "disturbance study, 3 components"),
    ("transforms", "factor and offset on the pressures"),
    ("subset", "recording subset (4 variables)"),
)


def machine() -> str:
    load = os.getloadavg()
    return f"{os.cpu_count()} cores, load average {load[0]:.2f} / {load[1]:.2f} / {load[2]:.2f} (1/5/15 min)"


# --------------------------------------------------------------------------------- child parts
def _system(variant: str, stop: float, ssp: Path):
    from softarm.fmus.build import default_fmu_dir
    from softarm.orchestrator.study.native import use_native
    from softarm.orchestrator.study.runs import load_scenario
    from softarm.orchestrator.system import apply_overrides

    fmus = default_fmu_dir()
    if variant == "ssp":
        system, _ = load_scenario(str(ssp), ssp.parent)
    elif variant == "three":
        system = use_native(load_scenario("disturbance", fmus)[0])
    else:
        system = use_native(load_scenario("default", fmus)[0])
    if variant == "jacobi":
        system = apply_overrides(
            system, ["experiment.algorithm=jacobi", "controller.delay_compensation=model"]
        )
    if variant == "transforms":
        changed = {"P1a": (1.01, 1000.0), "P2b": (0.99, -500.0)}
        connections = tuple(
            dataclasses.replace(c, factor=changed[c.target_var][0], offset=changed[c.target_var][1])
            if c.target_var in changed
            else c
            for c in system.connections
        )
        system = dataclasses.replace(system, connections=connections)
    if variant == "subset":
        system = dataclasses.replace(
            system, record=("plant.q1", "plant.q2", "controller.P1a", "controller.P2a")
        )
    return apply_overrides(system, [f"experiment.stop={stop!r}"])


def _stepping(variant: str, stop: float, ssp: Path) -> dict[str, object]:
    """The stepping of one run (set-up and initialisation excluded): wall and CPU seconds (of the
    thread that steps) from the progress call after step 0 to the one after the final row, and the
    stepper that made it."""
    from softarm.orchestrator import master, stepping

    system = _system(variant, stop, ssp)
    chosen: list[str] = []
    choose = stepping.choose_stepper

    def noted(plan, generic):
        stepper = choose(plan, generic)
        chosen.append(type(stepper).__name__)
        return stepper

    marks: dict[str, tuple[float, float]] = {}

    def progress(k: int, n: int, t: float) -> None:
        # the stepping thread's own CPU: numpy's OpenBLAS threads spin for a while after its import,
        # which the process's CPU time would count
        marks.setdefault("first", (time.perf_counter(), time.thread_time()))
        marks["last"] = (time.perf_counter(), time.thread_time())

    master.choose_stepper = noted
    n = system.experiment.n_steps
    results = master.simulate(system, validate=False, progress=progress, progress_every=n)
    (w0, c0), (w1, c1) = marks["first"], marks["last"]
    return {
        "wall": w1 - w0,
        "cpu": c1 - c0,
        "steps": n,
        "stepper": chosen[0],
        "status": results.status,
        "with_setup": results.wall_time,
    }


def _child(part: str, stop: float, ssp: Path) -> dict[str, object]:
    return _stepping(part.removeprefix("step:"), stop, ssp)


def run_child(part: str, stop: float, ssp: Path) -> dict[str, object] | str:
    """``part`` in a fresh process: its result, or why it could not run."""
    proc = subprocess.run(
        [
            sys.executable,
            str(Path(__file__).resolve()),
            "--child",
            part,
            "--stop",
            str(stop),
            "--ssp",
            str(ssp),
        ],
        capture_output=True,
        text=True,
        check=False,
        cwd=REPO,
    )
    if proc.returncode != 0:
        lines = (proc.stderr or proc.stdout).strip().splitlines()
        return lines[-1] if lines else f"exit status {proc.returncode}"
    return json.loads(proc.stdout.strip().splitlines()[-1])


# --------------------------------------------------------------------------------- parts
class ModelHost:
    """The C host of ``benchmarks/native.py``, compiled once: CPU microseconds of one doStep of each
    native FMU (its inputs held), the models' own cost."""

    MODELS: ClassVar[dict[str, tuple[str, dict[str, float]]]] = {
        "plant": ("SoftArmPlantNative.fmu", {"P1a": 2e5, "P1b": 2e5, "P2a": 2e5, "P2b": 2e5}),
        "controller": ("SoftArmControllerNative.fmu", {}),
        "pulse": ("TorquePulseNative.fmu", {}),
    }

    def __init__(self, folder: Path) -> None:
        import native
        from softarm.fmus.build import default_fmu_dir

        self.native, self.fmus, self.folder = native, default_fmu_dir(), folder
        self.host = native.compile_host(folder)
        self.best = {model: float("inf") for model in self.MODELS}

    def measure(self, steps: int = 40000) -> None:
        """One doStep of each model, ``steps`` times; the best per model is kept."""
        for model, (name, inputs) in self.MODELS.items():
            us = self.native.do_step_us(self.host, self.fmus / name, self.folder, steps, inputs)
            self.best[model] = min(self.best[model], us)

    def floor(self, variant: str) -> float:
        """The models' cost of one step of ``variant`` [us]."""
        return (
            self.best["plant"] + self.best["controller"] + (self.best["pulse"] if variant == "three" else 0.0)
        )


#: Linux prctl option: orphaned descendants are reparented to this process instead of init
_PR_SET_CHILD_SUBREAPER = 36


def _adopt_orphans() -> bool:
    """Make this process the subreaper of its descendants (Linux), so that the CPU of a sweep's worker
    processes counts in ``RUSAGE_CHILDREN`` once they are reaped here: the local cluster kills each
    worker process and then its nanny, which never waits for it. Whether it worked."""
    import ctypes

    try:
        return ctypes.CDLL(None, use_errno=True).prctl(_PR_SET_CHILD_SUBREAPER, 1, 0, 0, 0) == 0
    except (OSError, AttributeError):
        return False


def _reap_orphans(timeout: float = 30.0) -> None:
    """Wait for the descendants reparented to this process (:func:`_adopt_orphans`) to end."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        try:
            pid, _ = os.waitpid(-1, os.WNOHANG)
        except ChildProcessError:
            return  # none left
        if pid == 0:
            time.sleep(0.01)  # one is still ending


def sweep_seconds(description: Path, out: Path) -> dict[str, float]:
    """``softarm sweep DESCRIPTION --native --workers 2 --no-figures``: wall clock, CPU of the command
    and all its processes (the workers included: :func:`_adopt_orphans`), and the median time of one
    sample on its worker."""
    import pandas as pd
    from end_to_end import softarm_command, user_environment

    adopting = _adopt_orphans()
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    argv = [*softarm_command(), "sweep", str(description), "--out", str(out), "--native", "--workers", "2"]
    started = time.perf_counter()
    subprocess.run([*argv, "--no-figures"], check=True, capture_output=True, env=user_environment(), cwd=REPO)
    wall = time.perf_counter() - started
    if adopting:
        _reap_orphans()
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    table = pd.read_parquet(out / "samples.parquet")
    cpu = (after.ru_utime + after.ru_stime) - (before.ru_utime + before.ru_stime)
    meta = json.loads((out / "metadata.json").read_text(encoding="utf-8"))
    timeline = meta.get("execution", {}).get("timeline_s", {})
    return {
        "wall": wall,
        "cpu": cpu,
        "sample": float(table["wall_time_s"].median()),
        "n": len(table),
        "timeline": timeline,
        "sweep_wall": float(meta.get("wall_time_s", float("nan"))),
    }


def help_seconds(repeat: int) -> tuple[float, float]:
    """Best wall clock and CPU of ``softarm --help`` (one untimed call first)."""
    from end_to_end import softarm_command, user_environment

    command = [*softarm_command(), "--help"]
    subprocess.run(command, check=True, capture_output=True, env=user_environment())
    best, best_cpu = float("inf"), float("inf")
    for _ in range(repeat):
        before = resource.getrusage(resource.RUSAGE_CHILDREN)
        started = time.perf_counter()
        subprocess.run(command, check=True, capture_output=True, env=user_environment())
        best = min(best, time.perf_counter() - started)
        after = resource.getrusage(resource.RUSAGE_CHILDREN)
        best_cpu = min(best_cpu, (after.ru_utime + after.ru_stime) - (before.ru_utime + before.ru_stime))
    return best, best_cpu


def _verdict(ok: bool) -> str:
    return "met" if ok else "NOT met"


def print_master(models: ModelHost, runs: dict, best: dict, peers: dict, args: argparse.Namespace) -> None:
    """Print 1. (the master's own cost per step) and 2. (the native SSP beside Ecos and libcosim)."""
    m = models.best
    print(
        f"\n1. the master's own cost per step: CPU of the stepping (best of {args.repeat}) minus "
        "the models' doSteps in a C host, measured in the same rounds "
        f"(plant {m['plant']:.3f} us + controller {m['controller']:.3f} us = "
        f"{models.floor('default'):.3f} us; the three-component study adds its pulse, "
        f"{m['pulse']:.3f} us)"
    )
    for variant, label in VARIANTS:
        if variant not in best:
            print(f"   {label:38s} not run: {runs[variant][0]}")
            continue
        b = best[variant]
        per_step = 1e6 * b["cpu"] / b["steps"]
        own = per_step - models.floor(variant)
        before = BEFORE["master_us"].get(variant)
        was = f"before {before:g} us" if before is not None else "before: at the floor"
        print(
            f"   {label:38s} {b['stepper']:15s} {per_step:6.2f} us/step  master {own:5.2f} us  "
            f"(target <= {TARGETS['master_us']:g}: {_verdict(own <= TARGETS['master_us'])}; {was})  "
            f"wall {b['wall']:.3f} s"
        )

    print(
        f"\n2. stepping of the exported native SSP ({round(args.stop / 1e-3)} steps), best of {args.repeat}:"
    )
    ours = best.get("ssp")
    if ours is not None:
        cpu = ours["cpu"]
        print(
            f"   softarm master      wall {ours['wall']:6.3f} s  CPU {cpu:6.3f} s  (with set-up and "
            f"initialisation: {min(r['with_setup'] for r in runs['ssp'] if isinstance(r, dict)):.3f} s)"
        )
    for peer, label in (("ecos", "Ecos (ecospy)"), ("libcosim", "libcosim")):
        done = [r for r in peers[peer] if isinstance(r, dict)]
        if not done:
            print(f"   {label:18s} not run: {peers[peer][0]}")
            continue
        wall, cpu = min(r["wall"] for r in done), min(r["cpu"] for r in done)
        text = f"   {label:18s}  wall {wall:6.3f} s  CPU {cpu:6.3f} s"
        if ours is not None:
            ratio = wall / ours["wall"]
            text += (
                f"  = {ratio:.2f}x ours (target >= {TARGETS['peers']:g}: "
                f"{_verdict(ratio >= TARGETS['peers'])}; before {BEFORE['peers'][peer]:.2f}x); "
                f"by CPU {cpu / ours['cpu']:.2f}x"
            )
        print(text)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=5, help="runs per part (the best counts)")
    parser.add_argument("--stop", type=float, default=40.0, help="simulated time of the stepping parts [s]")
    parser.add_argument("--no-sweep", action="store_true", help="leave the sweeps out")
    parser.add_argument("--no-600", action="store_true", help="the 60-sample sweep only")
    parser.add_argument(
        "--sweeps-only", action="store_true", help="the sweeps only (3., with 1.'s stepping for the floor)"
    )
    parser.add_argument("--child", help=argparse.SUPPRESS)
    parser.add_argument("--ssp", type=Path, help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.child:
        print(json.dumps(_child(args.child, args.stop, args.ssp)))
        return 0

    from end_to_end import run_child as peer_child
    from softarm.fmus.build import build_all, default_fmu_dir
    from softarm.fmus.native_build import build_native
    from softarm.orchestrator.study.native import use_native
    from softarm.orchestrator.study.runs import load_scenario
    from softarm.orchestrator.study.ssp import export_ssp

    print(f"machine: {machine()}")
    fmus = default_fmu_dir()
    if not (fmus / "SoftArmPlant.fmu").is_file():
        build_all(fmus)
    build_native(fmus)
    work = Path(tempfile.mkdtemp(prefix="softarm_bench_fast_"))
    try:
        ssp = export_ssp(use_native(load_scenario("default", fmus)[0]), work / "default_native.ssp")

        # 1. the master's own cost, per algorithm and system; 2. the native SSP beside the peers
        runs: dict[str, list] = {v: [] for v, _ in VARIANTS}
        peers: dict[str, list] = {"ecos": [], "libcosim": []}
        variants = (VARIANTS[0],) if args.sweeps_only else VARIANTS  # the first: the sweeps' floor
        models = None if args.sweeps_only else ModelHost(work)
        for _ in range(args.repeat):  # interleaved: a slow spell of the machine hits every part
            if models is not None:
                models.measure()
            for variant, _ in variants:
                runs[variant].append(run_child(f"step:{variant}", args.stop, ssp))
            for peer in peers if models is not None else ():
                peers[peer].append(peer_child(peer, ssp, args.stop))
        best: dict[str, dict] = {}
        for variant, _ in variants:
            done = [r for r in runs[variant] if isinstance(r, dict)]
            if done:
                best[variant] = min(done, key=lambda r: r["cpu"])
        if models is not None:
            print_master(models, runs, best, peers, args)
        # 3. sweeps against their floor
        if not args.no_sweep and "gauss-seidel" in best:
            from softarm.orchestrator.study.sweep.description import resolve_sweep_path

            done = [r for r in runs["gauss-seidel"] if isinstance(r, dict)]
            one_run = min(r["wall"] for r in done)  # the best of the runs in 1.
            one_cpu = min(r["cpu"] for r in done)
            text = resolve_sweep_path("robustness").read_text(encoding="utf-8")
            sizes = [(60, "sweep_60")] + ([] if args.no_600 else [(600, "sweep_600")])
            print(
                "\n3. softarm sweep robustness --native --workers 2 --no-figures, end to end; one run's "
                f"stepping {one_run:.4f} s wall ({one_cpu:.4f} s CPU), from 1."
            )
            for samples, key in sizes:
                description = work / f"robustness_{samples}.toml"
                description.write_text(
                    text.replace("samples = 200", f"samples = {samples // 3}"), encoding="utf-8"
                )
                print(f"   ({machine()})")
                measured = sweep_seconds(description, work / f"sweep_{samples}")
                floor = samples * one_run / 2
                ratio = measured["wall"] / floor
                cpu_ratio = measured["cpu"] / (samples * one_cpu)
                print(
                    f"   {samples:4d} samples  wall {measured['wall']:6.2f} s  floor {floor:6.2f} s  "
                    f"ratio {ratio:5.2f}x (target <= {TARGETS[key]:g}: {_verdict(ratio <= TARGETS[key])}; "
                    f"before {BEFORE[key]:g}x)  CPU of all its processes {measured['cpu']:6.2f} s = "
                    f"{cpu_ratio:4.2f}x {samples} runs' stepping CPU; one sample on its worker "
                    f"{measured['sample'] * 1e3:5.1f} ms (median)"
                )
                line = measured["timeline"]
                if line:
                    # where the fixed time goes: the cluster's start, the samples, the rest of the command
                    rest = measured["wall"] - measured["sweep_wall"]
                    print(
                        f"{'':16s} from the sweep's start: workers ready "
                        f"{line.get('workers_ready', math.nan):5.2f} s, first sample "
                        f"{line.get('first_sample', math.nan):5.2f} s, last "
                        f"{line.get('last_sample', math.nan):5.2f} s; the rest of the command (start-up, "
                        f"the table, exit) {rest:5.2f} s"
                    )

        # 4. start-up
        if not args.sweeps_only:
            wall, cpu = help_seconds(args.repeat)
            print(
                f"\n4. softarm --help  wall {wall:.3f} s  CPU {cpu:.3f} s  "
                f"(target <= {TARGETS['help_s']:g} s: {_verdict(wall <= TARGETS['help_s'])})"
            )
        print(f"\nmachine at the end: {machine()}")
    finally:
        shutil.rmtree(work, ignore_errors=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

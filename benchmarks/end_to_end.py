"""Benchmark parts beyond the per-step ratio: end to end, the peers, start-up.

Called by ``benchmarks/cosim.py`` (which prints every ratio in one run); runnable alone:

    python benchmarks/end_to_end.py [--repeat 3] [--stop 40]

Parts, each in its own process, interleaved over the repeats, best of ``--repeat``:

- ``e2e``: ``softarm run default`` (runs A and B, every figure) as a user starts it, wall clock of the
  whole command; compared with the stepping of run A alone (the ``cosim`` part of ``cosim.py``).
- ``ours_ssp``, ``ecos``, ``libcosim``: stepping only of the exported SSP of the default scenario (the
  same FMUs, Jacobi with one sample of loop delay compensated in the controller) in our master, Ecos
  (``ecospy``) and libcosim (``libcosimpy``). Ours records every variable of every step (its normal
  run); the peers run without observers, so they do less work. ``ours_ssp_bare`` is our master
  recording only the first and the last row (``experiment.record_every``), the peers' workload.
- ``startup``: ``softarm --help`` and ``softarm verify DIR`` (on the folder ``e2e`` wrote), wall clock.

Targets: end to end <= 2.0x the stepping of run A; ours >= 1.2x faster than each peer;
``--help`` and ``verify`` < 0.5 s.

``--ratios`` (also part of the whole run): ``softarm run default`` with the pythonfmu FMUs and with
``--native``, wall clock of the command against the stepping of its longer run (runs A and B step side
by side; each run's stepping as its ``metadata.json`` records it), beside the targets (pythonfmu <= 1.5x,
native <= 10x) and the figures measured before the binary result files, the decimated figures and the
parallel writers (2.45x and 15.7x); and the bytes each run writes by default, beside the 52 MB of before
(``results.csv`` 31 MB, ``exchange.csv`` 15 MB, ``exchange.npz`` 7 MB). ``--baseline SOFTARM`` (the
``softarm`` command of another installation, e.g. of an earlier commit) measures that one too, in the
same rounds, so that the before and after share the machine's load.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Sequence
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
#: ratio targets
E2E_TARGET, PEER_TARGET, STARTUP_TARGET = 2.0, 1.2, 0.5
PEERS = (
    ("ours_ssp", "softarm master (SSP, jacobi)"),
    ("ours_ssp_bare", "  the same, rows t0, tN only"),
    ("ecos", "Ecos (ecospy)"),
    ("libcosim", "libcosim"),
)


# --------------------------------------------------------------------------------- child parts
def _ours_ssp(ssp: Path, stop: float, bare: bool = False) -> dict[str, float]:
    """Our master on the SSP; ``bare``: recording only t0 and tN, as the peers without observers."""
    from softarm.orchestrator.master import simulate
    from softarm.orchestrator.study.runs import load_scenario
    from softarm.orchestrator.system import apply_overrides

    system, _ = load_scenario(str(ssp), ssp.parent)
    overrides = [f"experiment.stop={stop}"]
    if bare:
        overrides.append(f"experiment.record_every={round(stop / system.experiment.step)}")
    system = apply_overrides(system, overrides)
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from cosim import stepping_cpu_probe

    marks, progress = stepping_cpu_probe()
    results = simulate(system, progress=progress, progress_every=1000)
    return {"wall": results.wall_time, "cpu": marks["cpu"], "algorithm": system.experiment.algorithm}


def _ecos(ssp: Path, stop: float) -> dict[str, float]:
    from ecospy.EcosSimulation import EcosSimulation
    from ecospy.lib import EcosLib

    EcosLib.set_log_level("warn")
    h = 1e-3
    n = round(stop / h)
    sim = EcosSimulation(ssp_path=str(ssp), step_size=h)
    if not sim.init(parameter_set="softarm"):  # the SSP's inline parameter set (delay compensation)
        raise RuntimeError(f"Ecos init failed: {EcosLib.get_last_error()}")
    started, cpu = time.perf_counter(), time.process_time()
    sim.step(n)  # step(n), not step_until(t): float time drift stops one step short
    wall, cpu = time.perf_counter() - started, time.process_time() - cpu
    reached = sim.get_time()
    sim.terminate()
    sim.free()
    if abs(reached - n * h) > 0.5 * h:
        raise RuntimeError(f"Ecos stopped at t = {reached} s instead of {n * h} s")
    return {"wall": wall, "cpu": cpu}


def _libcosim(ssp: Path, stop: float) -> dict[str, float]:
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level

    log_output_level(CosimLogLevel.WARNING)
    h_ns = 1_000_000
    n = round(stop / 1e-3)
    ex = CosimExecution.from_ssp_file(ssp_path=str(ssp), step_size=h_ns)
    started, cpu = time.perf_counter(), time.process_time()
    if not ex.step(n):
        raise RuntimeError("libcosim: a step failed")
    wall, cpu = time.perf_counter() - started, time.process_time() - cpu
    reached = ex.status().current_time
    if reached != n * h_ns:
        raise RuntimeError(f"libcosim stopped at {reached} ns instead of {n * h_ns} ns")
    return {"wall": wall, "cpu": cpu}


CHILDREN: dict[str, Callable[[Path, float], dict[str, float]]] = {
    "ours_ssp": _ours_ssp,
    "ours_ssp_bare": lambda ssp, stop: _ours_ssp(ssp, stop, bare=True),
    "ecos": _ecos,
    "libcosim": _libcosim,
}


def run_child(part: str, ssp: Path, stop: float) -> dict[str, float] | str:
    """One peer part in a fresh process: its result, or the reason it could not run (a string)."""
    here = str(Path(__file__).resolve())
    proc = subprocess.run(
        [sys.executable, here, "--child", part, "--ssp", str(ssp), "--stop", str(stop)],
        capture_output=True,
        text=True,
        check=False,
        cwd=REPO,
    )
    if proc.returncode != 0:
        lines = (proc.stderr or proc.stdout).strip().splitlines()
        return lines[-1] if lines else f"exit status {proc.returncode}"
    return json.loads(proc.stdout.strip().splitlines()[-1])


# --------------------------------------------------------------------------------- commands
def softarm_command() -> list[str]:
    """The ``softarm`` console script of this interpreter's environment (else ``python -m``)."""
    script = Path(sys.executable).with_name("softarm")
    if script.is_file():
        return [str(script)]
    found = shutil.which("softarm")
    return [found] if found else [sys.executable, "-m", "softarm"]


def user_environment() -> dict[str, str]:
    """This environment with Python's bytecode cache on, as an installed softarm has it.

    Without it (``PYTHONDONTWRITEBYTECODE=1``, as on the shared build machine) every start compiles
    every imported source file again, about 0.1 s more for ``softarm --help``.
    """
    env = dict(os.environ)
    env.pop("PYTHONDONTWRITEBYTECODE", None)
    return env


def timed(command: list[str], cwd: Path) -> tuple[float, subprocess.CompletedProcess]:
    """Wall clock of one command [s] and its completed process (output captured)."""
    started = time.perf_counter()
    proc = subprocess.run(
        command, capture_output=True, text=True, check=False, cwd=cwd, env=user_environment()
    )
    return time.perf_counter() - started, proc


#: the runs of ``softarm run default``: label, folder below the output folder
RUNS = (("run A", ""), ("run B", "constant-stiffness"))

#: ``softarm run default`` variants: name, extra arguments, target ratio, the ratio measured before
#: (2026-12-23, 2 idle cores)
VARIANTS = (("pythonfmu", (), 1.5, 2.45), ("native", ("--native",), 10.0, 15.7))
#: bytes one run wrote by default before (results.csv, exchange.csv, exchange.npz of the 40 s default run)
BYTES_BEFORE = {"results.csv": 31_128_667, "exchange.csv": 15_336_481, "exchange.npz": 7_360_954}
ROWS_BEFORE = 40001


def ratio_run(
    out: Path, stop: float, extra: Sequence[str], softarm: Sequence[str] | None = None
) -> dict[str, object]:
    """``softarm run default`` (with ``extra`` arguments; ``softarm``: the command, default this
    environment's) into ``out``: its wall clock [s], the stepping of its longer run [s] (from each run's
    metadata.json) and the bytes per file of run A's folder."""
    shutil.rmtree(out, ignore_errors=True)
    softarm = list(softarm) if softarm is not None else softarm_command()
    command = [*softarm, "run", "default", *extra, "--set", f"experiment.stop={stop}"]
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    wall, proc = timed([*command, "--out", str(out)], out.parent)
    after = resource.getrusage(resource.RUSAGE_CHILDREN)  # every finished child process of this one
    if proc.returncode != 0:
        raise RuntimeError(f"softarm run default failed (exit {proc.returncode}): {proc.stderr[-500:]}")
    metas = [json.loads((out / rel / "metadata.json").read_text(encoding="utf-8")) for _, rel in RUNS]
    stepping = [m["stepping_wall_time_s"] for m in metas]
    stepping_cpu = [m["timings"]["step"]["cpu_s"] for m in metas]
    sizes = {p.name: p.stat().st_size for p in sorted(out.iterdir()) if p.is_file()}
    cpu = (after.ru_utime + after.ru_stime) - (before.ru_utime + before.ru_stime)
    return {
        "wall": wall,
        "stepping": max(stepping),
        "cpu": cpu,
        "stepping_cpu": max(stepping_cpu),
        "sizes": sizes,
        "rows": metas[0]["rows"],
    }


def measure_ratios(
    repeat: int, stop: float, work: Path, baseline: Path | None = None
) -> dict[str, list[dict[str, object]]]:
    """Each of :data:`VARIANTS` ``repeat`` times, interleaved (a slow spell of the machine hits all);
    with ``baseline`` (a ``softarm`` command), the same with it, keyed ``"<variant> baseline"``."""
    out: dict[str, list[dict[str, object]]] = {}
    for _ in range(repeat):
        for name, extra, *_ in VARIANTS:
            out.setdefault(name, []).append(ratio_run(work / f"ratio-{name}", stop, extra))
            if baseline is not None:
                run = ratio_run(work / f"base-{name}", stop, extra, [str(baseline)])
                out.setdefault(f"{name} baseline", []).append(run)
    return out


def ratio_lines(measured: dict[str, list[dict[str, object]]]) -> list[str]:
    """The end-to-end ratios beside their targets and the ratios before; the output's size before and
    after.

    The ratio is the best wall clock of the command over the least disturbed stepping of its longer run:
    the smallest, over the rounds (and the baseline's rounds, the same stepping), of the longer run's
    stepping. A run's own stepping is slowed by what its process prepares beside it (the figures'
    warm-up thread) and by other load, so each round's own ratio (listed) would flatter a slow round.
    """
    lines = ["softarm run default, wall clock of the command / stepping of its longer run:"]
    for name, _, target, before in VARIANTS:
        rounds = measured[name] + measured.get(f"{name} baseline", [])
        stepping = min(r["stepping"] for r in rounds)
        wall = min(r["wall"] for r in measured[name])
        ratio = wall / stepping
        own = ", ".join(f"{r['wall'] / r['stepping']:.2f}" for r in measured[name])
        walls = ", ".join(f"{r['wall']:.2f}" for r in measured[name])
        verdict = "met" if ratio <= target else "NOT met"
        lines.append(
            f"  {name:9s} {ratio:5.2f}x  (wall {wall:.2f} s of {walls}; stepping {stepping:.3f} s; each "
            f"round's own ratio {own})  target <= {target:g}x: {verdict}; before {before:g}x (idle)"
        )
        cpu = min(r["cpu"] for r in measured[name])
        cores = os.cpu_count() or 1
        step_cpu = min(r["stepping_cpu"] for r in rounds)
        lines.append(
            f"    by CPU (steadier under load): the command {cpu:.2f} s, {cpu / step_cpu:.1f}x the "
            f"stepping's {step_cpu:.3f} s; on {cores} idle cores the wall ratio cannot go below "
            f"{cpu / cores / step_cpu:.1f}x"
        )
        if f"{name} baseline" in measured:
            base = min(r["wall"] for r in measured[f"{name} baseline"])
            walls = ", ".join(f"{r['wall']:.2f}" for r in measured[f"{name} baseline"])
            base_cpu = min(r["cpu"] for r in measured[f"{name} baseline"])
            lines.append(
                f"    baseline, same rounds: {base / stepping:5.2f}x  (wall {base:.2f} s of {walls}; CPU "
                f"{base_cpu:.2f} s); after / baseline: wall {wall / base:.2f}, CPU {cpu / base_cpu:.2f}"
            )
    last = measured[VARIANTS[0][0]][-1]
    data = {k: v for k, v in last["sizes"].items() if not k.endswith((".png", ".json"))}
    scale = last["rows"] / ROWS_BEFORE  # the sizes before are of the 40 s run: scaled to these rows
    after, was = sum(data.values()), scale * sum(BYTES_BEFORE.values())
    listing = ", ".join(f"{k} {v / 1e6:.1f} MB" for k, v in data.items())
    before = ", ".join(f"{k} {scale * v / 1e6:.1f} MB" for k, v in BYTES_BEFORE.items())
    if last["rows"] != ROWS_BEFORE:
        before += f"; scaled from the {ROWS_BEFORE} rows of the 40 s run to {last['rows']}"
    verdict = "met" if after <= was / 2 else "NOT met"
    lines.append(f"  output of run A (data files): {after / 1e6:.1f} MB ({listing})")
    lines.append(
        f"    before {was / 1e6:.1f} MB ({before}); after / before {after / was:.2f} "
        f"(target <= 0.5: {verdict})"
    )
    return lines


def end_to_end(out: Path, stop: float) -> tuple[float, float, dict[str, object]]:
    """``softarm run default`` into ``out`` (A, B, figures): wall clock and CPU of all its processes [s],
    and where they went (:func:`breakdown`)."""
    shutil.rmtree(out, ignore_errors=True)
    command = [*softarm_command(), "run", "default", "--set", f"experiment.stop={stop}", "--out", str(out)]
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    began = time.time()
    wall, proc = timed(command, REPO)
    after = resource.getrusage(resource.RUSAGE_CHILDREN)  # every finished child process of this one
    if proc.returncode != 0:
        raise RuntimeError(f"softarm run default failed (exit {proc.returncode}): {proc.stderr[-500:]}")
    cpu = (after.ru_utime + after.ru_stime) - (before.ru_utime + before.ru_stime)
    return wall, cpu, breakdown(out, began, cpu)


def breakdown(out: Path, began: float, cpu: float) -> dict[str, object]:
    """Per run, the CPU [s] and the wall-clock span [s from ``began``] of each phase, as the run recorded
    them in its ``metadata.json`` (``timings``); ``rest``: the CPU of everything else (``softarm run``
    itself: start, checks, the preflight's loader processes, the comparison figure, the commit)."""
    runs: dict[str, dict[str, tuple[float, float, float]]] = {}
    for label, rel in RUNS:
        meta = json.loads((out / rel / "metadata.json").read_text(encoding="utf-8"))
        runs[label] = {
            phase: (t["cpu_s"], t["start"] - began, t["end"] - began)
            for phase, t in (meta.get("timings") or {}).items()
        }
    in_runs = sum(c for phases in runs.values() for c, _, _ in phases.values())
    return {"runs": runs, "rest": cpu - in_runs}


def breakdown_lines(parts: dict[str, object], wall: float) -> list[str]:
    """The breakdown of one ``softarm run default`` as printed lines."""
    lines = ["  where its CPU goes [s] (each run's phases as it recorded them; wall span from the start):"]
    for label, phases in parts["runs"].items():
        cells = ", ".join(f"{name} {c:.2f}" for name, (c, _, _) in phases.items())
        total = sum(c for c, _, _ in phases.values())
        lines.append(f"    {label}: {cells}; total {total:.2f}")
        spans = ", ".join(f"{name} {a:.2f}-{b:.2f}" for name, (_, a, b) in phases.items())
        lines.append(f"      wall: {spans} s")
    lines.append(
        "    softarm run itself (start, checks, preflight loaders, comparison figure, commit, the runs' "
        f"exits): {parts['rest']:.2f}; the command ended at {wall:.2f} s"
    )
    return lines


def startup(result_dir: Path) -> dict[str, float]:
    """Wall clock and CPU time of ``softarm --help`` and ``softarm verify result_dir`` [s], each after
    one untimed call (so that the bytecode cache exists, as after a user's first call)."""
    out = {}
    for name, args in (("help", ["--help"]), ("verify", ["verify", str(result_dir)])):
        timed([*softarm_command(), *args], REPO)
        before = resource.getrusage(resource.RUSAGE_CHILDREN)
        out[name], proc = timed([*softarm_command(), *args], REPO)
        after = resource.getrusage(resource.RUSAGE_CHILDREN)
        out[f"{name}_cpu"] = (after.ru_utime + after.ru_stime) - (before.ru_utime + before.ru_stime)
        # verify: exit 1 is a failed check, still a measured start-up; anything else is an error
        if proc.returncode not in ((0,) if name == "help" else (0, 1)):
            raise RuntimeError(f"softarm {' '.join(args)} failed (exit {proc.returncode}): {proc.stderr}")
    return out


def export_default_ssp(folder: Path) -> Path:
    """The default scenario exported as an SSP archive (with its FMUs) into ``folder``."""
    from softarm.fmus.build import build_all
    from softarm.orchestrator.study.runs import default_fmu_dir, load_scenario, stale_fmus
    from softarm.orchestrator.study.ssp import export_ssp

    system, _ = load_scenario("default", default_fmu_dir())
    if stale_fmus(system, default_fmu_dir()):
        build_all(default_fmu_dir())
    return export_ssp(system, folder / "default.ssp")


# --------------------------------------------------------------------------------- the whole measurement
def measure(
    repeat: int, stop: float, between: Callable[[], None] | None = None, peers: bool = True
) -> dict[str, object]:
    """Every part of this file, interleaved over ``repeat`` rounds; ``between`` runs once per round;
    ``peers=False`` leaves the peers out.

    Returns
    -------
    dict
        ``e2e`` and ``help``/``verify`` wall lists [s], ``peers``: part -> list of results or the
        reason a part could not run.
    """
    work = Path(tempfile.mkdtemp(prefix="softarm-bench-"))
    try:
        ssp = export_default_ssp(work)
        out: dict[str, object] = {"e2e": [], "e2e_cpu": [], "help": [], "verify": [], "help_cpu": []}
        out["e2e_parts"] = []
        out["verify_cpu"] = []
        out["peers"] = {p: [] for p, _ in PEERS}
        for _ in range(repeat):  # interleaved, so that a slow spell of the machine hits every part
            if between is not None:
                between()
            for part, _ in PEERS if peers else ():
                out["peers"][part].append(run_child(part, ssp, stop))
            wall, cpu, parts = end_to_end(work / "run", stop)
            out["e2e"].append(wall)
            out["e2e_cpu"].append(cpu)
            out["e2e_parts"].append(parts)
            for name, value in startup(work / "run").items():
                out[name].append(value)
        return out
    finally:
        shutil.rmtree(work, ignore_errors=True)


def _walls(runs: list[dict[str, float] | str]) -> tuple[list[float], str | None]:
    walls = [r["wall"] for r in runs if isinstance(r, dict)]
    errors = [r for r in runs if isinstance(r, str)]
    return walls, (errors[0] if errors else None)


def report(
    measured: dict[str, object], stepping_a: float | None = None, stepping_a_cpu: float | None = None
) -> list[str]:
    """Lines of the end-to-end, peer and start-up figures, each ratio against its target.

    ``stepping_a`` and ``stepping_a_cpu``: wall and CPU time of the stepping of run A alone [s].
    """
    lines = []
    e2e = min(measured["e2e"])
    listing = ", ".join(f"{w:.2f}" for w in measured["e2e"])
    cpu = min(measured["e2e_cpu"])
    lines.append(f"  softarm run default (A, B, figures)  wall {e2e:6.2f} s  ({listing}), CPU {cpu:.2f} s")
    best = measured["e2e"].index(e2e)
    if measured.get("e2e_parts"):
        lines += breakdown_lines(measured["e2e_parts"][best], e2e)
    if stepping_a is not None:
        ratio = e2e / stepping_a
        lines.append(
            f"  ratio end to end / stepping of run A alone ({stepping_a:.2f} s): {ratio:.2f}  "
            f"(target <= {E2E_TARGET:g}: {'met' if ratio <= E2E_TARGET else 'NOT met'})"
        )
    if stepping_a_cpu is not None:
        cores = os.cpu_count() or 1
        lines.append(
            f"  CPU of the whole command / CPU of run A's stepping ({stepping_a_cpu:.2f} s): "
            f"{cpu / stepping_a_cpu:.2f}; by CPU, on {cores} cores the ratio above cannot go below "
            f"{cpu / cores / stepping_a_cpu:.2f}"
        )
    if not any(measured["peers"].values()):
        return lines + _startup_lines(measured)
    lines.append("stepping only, exported SSP of the default scenario, each in its own process:")
    ours, ours_error = _walls(measured["peers"]["ours_ssp"])
    bare, _ = _walls(measured["peers"]["ours_ssp_bare"])
    ours_cpu = [r["cpu"] for r in measured["peers"]["ours_ssp"] if isinstance(r, dict)]
    for part, label in PEERS:
        walls, error = _walls(measured["peers"][part])
        if not walls:
            lines.append(f"  {label:30s} not run: {error}")
            continue
        cpus = [r["cpu"] for r in measured["peers"][part] if isinstance(r, dict)]
        listing = ", ".join(f"{w:.2f}" for w in walls)
        text = f"  {label:30s} wall {min(walls):6.2f} s  ({listing}), CPU {min(cpus):.2f} s"
        if part in ("ecos", "libcosim") and ours:
            ratio = min(walls) / min(ours)
            verdict = "met" if ratio >= PEER_TARGET else "NOT met"
            text += f"  {ratio:.2f}x ours  (target >= {PEER_TARGET:g}: {verdict})"
            if bare:
                text += f"; {min(walls) / min(bare):.2f}x ours without recording"
            if ours_cpu:
                text += f"; by CPU {min(cpus) / min(ours_cpu):.2f}x"
        lines.append(text)
    if ours_error:
        lines.append(f"  (softarm master on the SSP failed once: {ours_error})")
    return lines + _startup_lines(measured)


def _startup_lines(measured: dict[str, object]) -> list[str]:
    lines = ["start-up, wall clock of the command:"]
    for name, label in (("help", "softarm --help"), ("verify", "softarm verify DIR")):
        best = min(measured[name])
        listing = ", ".join(f"{w:.2f}" for w in measured[name])
        verdict = "met" if best < STARTUP_TARGET else "NOT met"
        cpu = min(measured[f"{name}_cpu"])
        lines.append(
            f"  {label:22s} {best:5.2f} s  ({listing}), CPU {cpu:.2f} s  "
            f"(target < {STARTUP_TARGET:g} s: {verdict})"
        )
    return lines


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=3, help="runs per part (best wall time counts)")
    parser.add_argument("--stop", type=float, default=40.0, help="simulated time [s]")
    parser.add_argument(
        "--no-peers", action="store_true", help="end to end and start-up only (no Ecos, no libcosim)"
    )
    parser.add_argument(
        "--ratios", action="store_true", help="only the end-to-end ratios (pythonfmu, --native) and sizes"
    )
    parser.add_argument(
        "--baseline", type=Path, help="another installation's softarm command, measured in the same rounds"
    )
    parser.add_argument("--child", choices=tuple(CHILDREN), help=argparse.SUPPRESS)
    parser.add_argument("--ssp", type=Path, help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.child:
        print(json.dumps(CHILDREN[args.child](args.ssp, args.stop)))
        return 0
    print(f"machine: {os.cpu_count()} cores; best of {args.repeat}; {args.stop:g} s simulated")
    print(f"load average at the start: {_load()}")
    work = Path(tempfile.mkdtemp(prefix="softarm-ratios-"))
    try:
        ratios = measure_ratios(args.repeat, args.stop, work, args.baseline)
    finally:
        shutil.rmtree(work, ignore_errors=True)
    print("\n".join(ratio_lines(ratios)))
    if args.ratios:
        print(f"load average at the end: {_load()}")
        return 0
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from cosim import _run_part

    alone: list[dict[str, float]] = []  # run A's stepping alone, in its own process, once per round
    measured = measure(
        args.repeat,
        args.stop,
        between=lambda: alone.append(_run_part("cosim", args.stop)),
        peers=not args.no_peers,
    )
    walls = ", ".join(f"{r['wall']:.2f}" for r in alone)
    print(f"  stepping of run A alone: wall {walls} s")
    best_wall, best_cpu = min(r["wall"] for r in alone), min(r["cpu"] for r in alone)
    print("\n".join(report(measured, stepping_a=best_wall, stepping_a_cpu=best_cpu)))
    print(f"load average at the end: {_load()}")
    return 0


def _load() -> str:
    """The 1, 5 and 15 minute load averages (other work on the machine skews every wall time)."""
    try:
        return ", ".join(f"{v:.1f}" for v in os.getloadavg())
    except OSError:
        return "unknown"


if __name__ == "__main__":
    raise SystemExit(main())

"""Instructions per co-simulation step, counted with valgrind's cachegrind: independent of machine load.

Wall and CPU times on a loaded 2-core machine vary by tens of percent; instruction counts do not. This
script runs the default loop's per-step work (controller then plant, the seven FMI calls the master makes
per step) in a child process under ``valgrind --tool=cachegrind`` for two numbers of steps and reports
the difference per step, for:

``direct``
    the model math called directly (``orchestrator.study.direct``);
``classes``
    the FMU classes of ``fmus/`` called in-process, without FMI;
``pythonfmu``
    the built FMUs with pythonfmu's binary (repaired), through fmpy's bare ctypes functions;
``ours``
    the built FMUs with our binary (``fmus/c/python_host/fmi2_python_host.c``), the same calls;
``ours-gil``
    the same, called holding the GIL (``ctypes.PyDLL``): what the GIL hand-over of fmpy's ``ctypes.CDLL``
    calls costs;
``ours-builtins``
    the same seven calls through the binary's Python built-ins (``softarm_fmu_python_api``), as the
    master calls them: no ctypes, no libffi;
``master``
    the whole co-simulation of the default scenario by the master (``orchestrator.master.simulate``):
    the calls above plus recording every variable at every step, i.e. what ``benchmarks/cosim.py``
    times.

Apart from ``master``, the master's own bookkeeping (recording rows, copies) is not included. Usage:
``python benchmarks/fmi_instructions.py [--steps 100 400]`` (needs valgrind; takes minutes).
"""

from __future__ import annotations

import argparse
import ctypes
import os
import re
import shutil
import subprocess
import sys
import tempfile
import warnings
import zipfile
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
MODES = ("direct", "classes", "pythonfmu", "ours", "ours-gil", "ours-builtins", "master")
MEASURED = ("q1", "q2", "q1dot", "q2dot", "S1", "S2")
PRESSURES = ("P1a", "P1b", "P2a", "P2b")
CONTROLLER_OUT = (*PRESSURES, "q1d", "q2d", "Sd1", "Sd2", *(f"pihat{j}" for j in range(1, 9)))
COUNTERS = ("n_nu_clamped", "n_saturated")


def _classes(n: int) -> None:
    from softarm.fmus.controller_fmu import SoftArmController
    from softarm.fmus.plant_fmu import SoftArmPlant

    p = SoftArmPlant(instance_name="plant", resources=".", visible=False)
    c = SoftArmController(instance_name="controller", resources=".", visible=False)
    for s in (c, p):
        s.setup_experiment(0.0, None, None)
        s.enter_initialization_mode()
        s.exit_initialization_mode()
    pv = {v.name: v.value_reference for v in p.vars.values()}
    cv = {v.name: v.value_reference for v in c.vars.values()}
    p_out = [pv[x] for x in (*MEASURED, "tau1", "tau2")]
    c_in, c_out = [cv[x] for x in MEASURED], [cv[x] for x in CONTROLLER_OUT]
    c_int, p_in = [cv[x] for x in COUNTERS], [pv[x] for x in PRESSURES]
    y = p.get_real(p_out)
    for k in range(n):
        t = k * 1e-3
        c.set_real(c_in, y[:6])
        c.do_step(t, 1e-3)
        out = c.get_real(c_out)
        c.get_integer(c_int)
        p.set_real(p_in, out[:4])
        p.do_step(t, 1e-3)
        y = p.get_real(p_out)


def _master(n: int, fmu_dir: Path) -> None:
    from softarm.orchestrator.master import simulate
    from softarm.orchestrator.study.runs import load_scenario
    from softarm.orchestrator.system import apply_overrides

    system, _ = load_scenario("default", fmu_dir)
    simulate(apply_overrides(system, [f"experiment.stop={n * 1e-3}"]), validate=False)


def _fmi(n: int, fmu_dir: Path, holding_gil: bool, builtins: bool = False) -> None:
    import fmpy
    from fmpy.fmi2 import FMU2Slave
    from softarm.orchestrator.slaves import bare_functions

    slaves = {}
    for model in ("SoftArmPlant", "SoftArmController"):
        fmu = fmu_dir / f"{model}.fmu"
        md = fmpy.read_model_description(str(fmu), validate=False)
        unzipped = Path(tempfile.mkdtemp(prefix="softarm_bench_"))
        with zipfile.ZipFile(fmu) as archive:
            archive.extractall(unzipped)
        s = FMU2Slave(guid=md.guid, unzipDirectory=str(unzipped), modelIdentifier=model, instanceName=model)
        s.instantiate(loggingOn=True)
        s.setupExperiment(startTime=0.0)
        s.enterInitializationMode()
        s.exitInitializationMode()
        lib = ctypes.PyDLL(s.dll._name) if holding_gil else None

        bare = bare_functions(s) if builtins else None

        def fn(name: str, s=s, lib=lib, bare=bare):
            raw = s._functions[name]
            if bare is not None:
                return bare.functions[name]
            if lib is None:
                return raw
            fast = getattr(lib, name)
            fast.argtypes, fast.restype = raw.argtypes, raw.restype
            return fast

        vr = {v.name: v.valueReference for v in md.modelVariables}
        slaves[model] = (s, vr, fn, bare)
    (p, pv, pf, pb), (c, cv, cf, cb) = slaves["SoftArmPlant"], slaves["SoftArmController"]

    def refs(names, vr):
        return (ctypes.c_uint * len(names))(*[vr[x] for x in names])

    p_out, p_in = refs((*MEASURED, "tau1", "tau2"), pv), refs(PRESSURES, pv)
    c_in, c_out, c_int = refs(MEASURED, cv), refs(CONTROLLER_OUT, cv), refs(COUNTERS, cv)
    pg, ps, pd = pf("fmi2GetReal"), pf("fmi2SetReal"), pf("fmi2DoStep")
    cg, cs, cd, ci = cf("fmi2GetReal"), cf("fmi2SetReal"), cf("fmi2DoStep"), cf("fmi2GetInteger")
    y, out = (ctypes.c_double * 8)(), (ctypes.c_double * 16)()
    counters, u = (ctypes.c_int * 2)(), (ctypes.c_double * 4)()
    pc, cc = p.component, c.component

    def args(component, bare, vrs, values):  # the built-ins take addresses, ctypes takes the arrays
        if bare is not None:
            return (component, ctypes.addressof(vrs), len(vrs), ctypes.addressof(values))
        return (component, vrs, len(vrs), values)

    cs_a, cg_a, ci_a = args(cc, cb, c_in, y), args(cc, cb, c_out, out), args(cc, cb, c_int, counters)
    ps_a, pg_a = args(pc, pb, p_in, u), args(pc, pb, p_out, y)
    pg(*pg_a)
    for k in range(n):
        t = k * 1e-3
        cs(*cs_a)
        cd(cc, t, 1e-3, 1)
        cg(*cg_a)
        ci(*ci_a)
        u[0], u[1], u[2], u[3] = out[0], out[1], out[2], out[3]
        ps(*ps_a)
        pd(pc, t, 1e-3, 1)
        pg(*pg_a)


def _build(dest: Path, native: bool) -> None:
    from softarm.fmus import build

    if not native:
        build.c_compiler = lambda: None  # this child process only
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", build.NoCompilerWarning)
        for spec in build.FMUS[:2]:
            build.build_fmu(spec, dest)


def _child(mode: str, n: int, fmu_root: Path) -> None:
    if mode == "direct":
        from softarm.orchestrator.study.direct import run_direct

        run_direct(t_end=n * 1e-3)
    elif mode == "classes":
        _classes(n)
    elif mode == "master":
        _master(n, fmu_root / "ours")
    else:
        kind = "pythonfmu" if mode == "pythonfmu" else "ours"
        _fmi(n, fmu_root / kind, holding_gil=mode == "ours-gil", builtins=mode == "ours-builtins")


def _instructions(valgrind: str, mode: str, n: int, fmu_root: Path, work: Path) -> int:
    out = work / f"cg.{mode}.{n}"
    argv = [valgrind, "--tool=cachegrind", "--cache-sim=no", f"--cachegrind-out-file={out}"]
    argv += [sys.executable, __file__, "--child", mode, str(n), str(fmu_root)]
    env = {**os.environ, "OPENBLAS_NUM_THREADS": "1"}  # idle BLAS threads spin and add noise
    proc = subprocess.run(argv, capture_output=True, text=True, env=env, check=False)
    match = re.search(r"I\s+refs:\s+([\d,]+)", proc.stderr)
    if proc.returncode != 0 or match is None:
        raise RuntimeError(f"{mode} {n}: cachegrind failed:\n{proc.stderr[-2000:]}")
    return int(match.group(1).replace(",", ""))


def main(argv: list[str] | None = None) -> int:
    """Print instructions per step for each mode and its ratio to the direct loop."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, nargs=2, default=(100, 400), help="two step counts")
    parser.add_argument("--child", nargs=3, help=argparse.SUPPRESS)
    parser.add_argument("--build", nargs=2, help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    sys.path.insert(0, str(REPO))
    if args.child:
        _child(args.child[0], int(args.child[1]), Path(args.child[2]))
        return 0
    if args.build:
        _build(Path(args.build[0]), args.build[1] == "ours")
        return 0
    valgrind = shutil.which("valgrind")
    if valgrind is None:
        print("valgrind is needed (apt-get install valgrind)", file=sys.stderr)
        return 1
    n0, n1 = args.steps
    with tempfile.TemporaryDirectory(prefix="softarm_instr_") as tmp:
        root = Path(tmp)
        for kind in ("pythonfmu", "ours"):  # each build in its own process (the fallback patches build)
            subprocess.run([sys.executable, __file__, "--build", str(root / kind), kind], check=True)
        per_step = {}
        for mode in MODES:
            counts = [_instructions(valgrind, mode, n, root, root) for n in (n0, n1)]
            per_step[mode] = (counts[1] - counts[0]) / (n1 - n0)
    print(f"instructions per step (cachegrind, difference of {n0} and {n1} steps)")
    for mode in MODES:
        ratio = per_step[mode] / per_step["direct"]
        print(f"  {mode:14s} {per_step[mode] / 1e3:8.1f} k   {ratio:5.2f} x direct")
    fmi_modes = ("pythonfmu", "ours", "ours-gil", "ours-builtins")
    bridge = {m: per_step[m] - per_step["classes"] for m in fmi_modes}
    listing = ", ".join(f"{m} {v / 1e3:.1f} k" for m, v in bridge.items())
    print(f"  FMI layer (7 calls) over the classes: {listing}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""Run one co-simulation in libcosim or Ecos and save every sample: ``python host_runner.py REQUEST.json``.

Started as a subprocess by the interop tests, so that a host that aborts the process (libcosim calls
``std::terminate`` on some FMU failures, Ecos segfaults on an FMU that fails to instantiate) cannot take
the test session with it, and so that several hosts run in parallel.

REQUEST (JSON)::

    {"host": "libcosim" | "ecos",
     "ssp": "/path/x.ssp" or null,              # load the system from an SSP archive, or else
     "fmus": {"plant": "/path/SoftArmPlant.fmu", ...},
     "parameters": [["controller", "delay_compensation", "String", "model"], ...],
     "connections": [["plant", "q1", "controller", "q1"], ...],   # Real
     "parameter_set": "softarm",                # Ecos + SSP: the set named in init()
     "step": 0.001, "n_steps": 40000,
     "record": {"plant": ["q1", ...], "controller": ["P1a", ...]},   # Real variables
     "out": "/path/result.npz"}

Result (npz): ``"<instance>.<variable>"`` arrays of length n_steps + 1, sample j taken after j host steps
(j = 0: after initialisation), ``"wall"`` the stepping wall time [s]. What a sample shows differs per
host: libcosim's time-series observer samples before connections are transferred,
so an input at sample j is the value applied on [t_j-1, t_j); Ecos shows after a step the inputs the
FMU will hold on the next step. Outputs are the same in both: the values at t_j.

Exit status 0 on success; 1 if the host reports a failure (message on stderr).
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np


class HostRunError(RuntimeError):
    """The host refused a set-up call or a step."""


def run_libcosim(req: dict[str, Any]) -> tuple[dict[str, np.ndarray], float]:
    """Run ``req`` in libcosim (fixed-step algorithm) with a time-series observer on every variable."""
    from libcosimpy.CosimEnums import CosimVariableType
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimObserver import CosimObserver
    from libcosimpy.CosimSlave import CosimLocalSlave

    log_output_level(CosimLogLevel.WARNING)
    ns = round(req["step"] * 1e9)
    n = int(req["n_steps"])
    if req.get("ssp"):
        ex = CosimExecution.from_ssp_file(ssp_path=req["ssp"], step_size=ns)
    else:
        ex = CosimExecution.from_step_size(step_size=ns)
        for name, path in req["fmus"].items():
            ex.add_local_slave(CosimLocalSlave(fmu_path=path, instance_name=name))
    index = {name: ex.slave_index_from_instance_name(name) for name in req["record"]}
    for name in req.get("fmus") or {}:
        index.setdefault(name, ex.slave_index_from_instance_name(name))
    refs = {name: {v.name.decode(): v.reference for v in ex.slave_variables(i)} for name, i in index.items()}
    if not req.get("ssp"):
        setters = {
            "Real": ex.real_initial_value,
            "Integer": ex.integer_initial_value,
            "Boolean": ex.boolean_initial_value,
            "String": ex.string_initial_value,
        }
        for inst, var, vtype, value in req["parameters"]:
            if not setters[vtype](index[inst], refs[inst][var], value):
                raise HostRunError(f"libcosim refused the initial value {inst}.{var} = {value!r}")
        for src, out, dst, inp in req["connections"]:
            # returns the C status (0 = success), unlike the *_initial_value calls (bool)
            if ex.connect_real_variables(index[src], refs[src][out], index[dst], refs[dst][inp]) != 0:
                raise HostRunError(f"libcosim refused the connection {src}.{out} -> {dst}.{inp}")
    observer = CosimObserver.create_time_series(buffer_size=n + 8)
    ex.add_observer(observer)
    for inst, names in req["record"].items():
        for var in names:
            observer.start_time_series(index[inst], refs[inst][var], CosimVariableType.REAL)
    wall = time.perf_counter()
    if not ex.step(n):
        raise HostRunError("libcosim: a step failed (see the FMU log above)")
    wall = time.perf_counter() - wall
    samples = {}
    for inst, names in req["record"].items():
        for var in names:
            # libcosimpy trims its result by counting step numbers equal to 0, so sample 0 is read
            # together with sample 1 and the rest from step 1 on
            _, steps0, first = observer.time_series_real_samples(index[inst], refs[inst][var], 0, 2)
            _, steps, rest = observer.time_series_real_samples(index[inst], refs[inst][var], 1, n)
            if list(steps0[:1]) != [0] or list(steps) != list(range(1, n + 1)):
                raise HostRunError(
                    f"libcosim observer returned steps {steps0[:1]} + {steps[:3]}... for {inst}.{var}"
                )
            samples[f"{inst}.{var}"] = np.array([first[0], *rest])
    return samples, wall


def run_ecos(req: dict[str, Any]) -> tuple[dict[str, np.ndarray], float]:
    """Run ``req`` in Ecos, reading every recorded variable after init() and after each step(1)."""
    from ecospy.EcosSimulation import EcosSimulation
    from ecospy.EcosSimulationStructure import EcosSimulationStructure
    from ecospy.lib import EcosLib

    EcosLib.set_log_level("warn")
    n = int(req["n_steps"])
    if req.get("ssp"):
        sim = EcosSimulation(ssp_path=req["ssp"], step_size=req["step"])
        parameter_set = req.get("parameter_set")
    else:
        structure = EcosSimulationStructure()
        for name, path in req["fmus"].items():
            structure.add_model(name, path)
        for src, out, dst, inp in req["connections"]:
            structure.make_real_connection(f"{src}::{out}", f"{dst}::{inp}")
        parameter_set = None
        if req["parameters"]:
            parameter_set = "request"
            typed = {"Real": float, "Integer": int, "Boolean": bool, "String": str}
            values = {f"{inst}::{var}": typed[vtype](value) for inst, var, vtype, value in req["parameters"]}
            structure.add_parameter_set(parameter_set, values)
        sim = EcosSimulation(structure=structure, step_size=req["step"])
    if not sim.init(parameter_set=parameter_set):
        raise HostRunError(f"Ecos init failed: {EcosLib.get_last_error()}")
    ids = [f"{inst}::{var}" for inst, names in req["record"].items() for var in names]
    data = np.empty((n + 1, len(ids)))
    get = sim.get_real
    data[0] = [get(i) for i in ids]
    wall = time.perf_counter()
    for j in range(1, n + 1):
        sim.step(1)  # step(n), not step_until(t): float time drift stops one step short
        data[j] = [get(i) for i in ids]
    wall = time.perf_counter() - wall
    reached = sim.get_time()
    sim.terminate()
    sim.free()
    if abs(reached - n * req["step"]) > 0.5 * req["step"]:
        raise HostRunError(f"Ecos stopped at t = {reached} s instead of {n * req['step']} s")
    return {i.replace("::", "."): data[:, k] for k, i in enumerate(ids)}, wall


def main(argv: list[str]) -> int:
    """Run the request named on the command line; write its npz."""
    req = json.loads(Path(argv[1]).read_text(encoding="utf-8"))
    runner = {"libcosim": run_libcosim, "ecos": run_ecos}[req["host"]]
    try:
        samples, wall = runner(req)
    except HostRunError as err:
        print(f"host_runner: {err}", file=sys.stderr)
        return 1
    np.savez(req["out"], wall=np.array(wall), **samples)
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv))

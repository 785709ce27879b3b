"""Simulations of the kit, each in a child process: a crashing or hanging candidate costs one result.

``python -m softarm.orchestrator.study.qualify.sim JOB OUT`` unpickles a :class:`OpenLoop` or
:class:`ClosedLoop` job from the file JOB, runs it with the engine (:func:`orchestrator.master.simulate`)
and pickles a :class:`Outcome` into OUT. :func:`run_in_child` is the parent's side, with a time-out.
"""

from __future__ import annotations

import os
import pickle
import signal
import sys
import tempfile
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .children import Children
from .stimuli import Stimulus

__all__ = ["ClosedLoop", "OpenLoop", "Outcome", "run_in_child"]


@dataclass(frozen=True)
class OpenLoop:
    """One component of a role under a stimulus, its outputs read in the contract's SI units.

    Attributes
    ----------
    role
        ``"plant"`` or ``"controller"``.
    fmu
        The FMU file.
    rename
        Contract name -> the FMU's variable name.
    transforms
        Contract name -> ``(factor, offset)`` of the connection at that port, as in the scenario
        (applied in the source's unit, before the unit conversion).
    stimulus
        The inputs over time (contract names, SI units).
    outputs
        Contract names of the outputs to record (those the FMU lacks are left out).
    parameters
        Parameter values for the FMU (its own names).
    unpacked
        The folder the FMU was unpacked into once for the qualification (None: it is unpacked here).
    """

    role: str
    fmu: Path
    stimulus: Stimulus
    outputs: tuple[str, ...]
    rename: Mapping[str, str] = field(default_factory=dict)
    transforms: Mapping[str, tuple[float, float]] = field(default_factory=dict)
    parameters: Mapping[str, Any] = field(default_factory=dict)
    unpacked: Path | None = None


@dataclass(frozen=True)
class ClosedLoop:
    """A whole system (the study's loop with the candidate in its place) and the exchange table wanted.

    Attributes
    ----------
    system
        The :class:`~orchestrator.system.System` to simulate.
    exchange
        Also return the study's exchange table (the plant and controller instances are ``plant`` and
        ``controller``).
    plant_rate
        The plant's own step as a multiple of the communication step: 0.5 (two sub-steps per step), 1,
        or 2 (one step of two communication steps every second step, its outputs held in between).
    unpacked
        Instance name -> the folder its FMU was unpacked into once for the qualification (the others are
        unpacked here).
    """

    system: Any
    exchange: bool = True
    plant_rate: float = 1.0
    unpacked: Mapping[str, Path] = field(default_factory=dict)


@dataclass(frozen=True)
class Outcome:
    """What a simulation gave.

    Attributes
    ----------
    columns, data
        Recorded columns (``"time"`` then ``instance.variable``, or contract names for an open loop) and
        the rows; empty when nothing ran.
    exchange
        The exchange table of a closed loop (rows up to the failure), or None.
    error
        One line: why the run stopped early (the engine's message: instance, call, time), or the child's
        death or time-out; empty when the run completed.
    messages
        The instances' warnings and errors, the last ones.
    present
        Open loop: the contract names of the outputs the FMU has.
    """

    columns: tuple[str, ...] = ()
    data: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))
    exchange: np.ndarray | None = None
    error: str = ""
    messages: tuple[str, ...] = ()
    present: tuple[str, ...] = ()

    def column(self, name: str) -> np.ndarray:
        """One recorded column by name."""
        return self.data[:, self.columns.index(name)]


# --------------------------------------------------------------------------------------- the child
def _si_slave(
    name: str, names: tuple[str, ...], causality: str, step: Any, values: Mapping[str, float]
) -> Any:
    """A function slave whose variables carry the contract's SI units (with base units, so that the
    engine converts to and from an FMU's own units)."""
    import dataclasses

    from ...slaves import FunctionSlave
    from ..contract import _BASE_UNITS, CONTRACTS

    units = {s.name: s.unit for role in CONTRACTS.values() for s in role}
    if causality == "output":
        slave = FunctionSlave(name, dict(values), step, units=units, feedthrough=False)
    else:
        slave = FunctionSlave(name, {}, step, inputs=dict.fromkeys(names, 0.0), units=units)
    slave.variables = {
        n: dataclasses.replace(v, base_unit=(*map(float, _BASE_UNITS[units[n]]), 1.0, 0.0))
        for n, v in slave.variables.items()
    }
    return slave


def _open_loop(job: OpenLoop) -> Outcome:
    from ...loader import fmu_slave
    from ...master import simulate
    from ...system import Component, Connection, Experiment, System
    from ..contract import CONTRACTS

    fmu_vars = fmu_slave(job.fmu, "dut", validate=False).variables
    has = {s.name for s in CONTRACTS[job.role] if job.rename.get(s.name, s.name) in fmu_vars}
    stim = job.stimulus
    driven = tuple(n for n in stim.names if n in has)
    read = tuple(n for n in job.outputs if n in has)
    ts, table = stim.grid()

    def step(t: float, h: float, inputs: Mapping[str, float]) -> Mapping[str, float]:
        k = round((t + h - stim.start) / stim.step)
        return {n: float(table[min(k, len(ts) - 1), stim.names.index(n)]) for n in driven}

    source = _si_slave(
        "stim", driven, "output", step, {n: float(table[0, stim.names.index(n)]) for n in driven}
    )
    probe = _si_slave("probe", read, "input", lambda t, h, u: {}, {})

    def conn(src: str, svar: str, dst: str, dvar: str, port: str) -> Connection:
        factor, offset = job.transforms.get(port, (1.0, 0.0))
        return Connection(src, svar, dst, dvar, factor, offset)

    connections = [conn("stim", n, "dut", n, n) for n in driven] + [
        conn("dut", n, "probe", n, n) for n in read
    ]
    # the plant's outputs at t_k are read before its step; the controller's after its step (P_k from
    # the inputs at t_k); the source is stepped last so that every step sees its value at t_k
    order = ("probe", "dut", "stim") if job.role == "plant" else ("dut", "probe", "stim")
    system = System(
        Experiment(stim.stop, stim.step, stim.start, "gauss-seidel", order),
        (
            Component("dut", job.fmu, dict(job.parameters), dict(job.rename)),
            Component("stim"),
            Component("probe"),
        ),
        tuple(connections),
        ("probe.*",),
    )
    given: dict[str, Any] = {"stim": source, "probe": probe}
    if job.unpacked is not None:
        given["dut"] = fmu_slave(job.fmu, "dut", validate=False, unpacked=job.unpacked)
    results = simulate(system, given, raise_on_error=False, validate=False)
    columns = ("time", *(c.split(".", 1)[1] for c in results.columns[1:]))
    error = "" if results.error is None else " ".join(str(results.error).split())
    return Outcome(columns, results.data, None, error, tuple(results.messages[-20:]), read)


def _closed_loop(job: ClosedLoop) -> Outcome:
    from ...loader import fmu_slave
    from ...master import simulate
    from ..runs import exchange_from_results

    given: dict[str, Any] = {
        name: fmu_slave(job.system.component(name).fmu, name, validate=False, unpacked=folder)
        for name, folder in job.unpacked.items()
    }
    if job.plant_rate != 1.0:
        plant = given.get("plant") or fmu_slave(job.system.component("plant").fmu, "plant", validate=False)
        given["plant"] = _Rate(plant, job.plant_rate)
    results = simulate(job.system, given, raise_on_error=False, validate=False)
    exchange = None
    if job.exchange and len(results.data):
        exchange = exchange_from_results(results, job.system)
    error = "" if results.error is None else " ".join(str(results.error).split())
    return Outcome(results.columns, results.data, exchange, error, tuple(results.messages[-20:]))


class _Rate:
    """A slave stepped at another rate than the master's: ``ratio`` 1/n takes n sub-steps per
    communication step; an integer n takes one step of n communication steps every n-th step, from the
    inputs set at its start, and holds its outputs in between (a multi-rate host's zero-order hold)."""

    def __init__(self, inner: Any, ratio: float) -> None:
        self._inner, self._k = inner, 0
        self._sub = round(1 / ratio) if ratio < 1 else 1
        self._every = round(ratio) if ratio > 1 else 1

    def __getattr__(self, name: str) -> Any:
        return getattr(self._inner, name)

    def hot_calls(self, inputs: np.ndarray, outputs: np.ndarray) -> None:
        """None: the master steps this slave through :meth:`set_inputs` and :meth:`do_step` (its rate).
        Forwarded to an FMU slave, its bare calls would step the FMU at the master's rate."""
        return None

    def set_inputs(self, values: np.ndarray) -> None:
        if self._k % self._every == 0:
            self._inner.set_inputs(values)

    def do_step(self, t: float, h: float) -> None:
        if self._k % self._every == 0:
            for i in range(self._sub):
                self._inner.do_step(t + i * h / self._sub, h * self._every / self._sub)
        self._k += 1


def main(argv: list[str]) -> int:
    from ...errors import describe  # a slave's own errors as they are, any other with its type

    job = pickle.loads(Path(argv[0]).read_bytes())
    try:
        outcome = _open_loop(job) if isinstance(job, OpenLoop) else _closed_loop(job)
    except Exception as exc:  # a load or wiring failure: the parent reports it as the check's reason
        outcome = Outcome(error=" ".join(describe(exc).split()))
    Path(argv[1]).write_bytes(pickle.dumps(outcome))
    return 0


# -------------------------------------------------------------------------------------- the parent
def run_in_child(job: OpenLoop | ClosedLoop, timeout: float, children: Children) -> Outcome:
    """Run ``job`` in a child process; a death (the signal) or a time-out becomes the outcome's error.

    Parameters
    ----------
    job
        The simulation.
    timeout
        Seconds the child may take [s].
    children
        The qualification's child processes (this one is killed with them on Ctrl-C).
    """
    with tempfile.TemporaryDirectory(prefix="softarm_qualify_") as folder:
        job_file, out_file = Path(folder, "job.pickle"), Path(folder, "outcome.pickle")
        job_file.write_bytes(pickle.dumps(job))
        env = {**os.environ, "TMPDIR": folder}  # what the FMUs unpack goes with the folder
        module = "softarm.orchestrator.study.qualify.sim"
        done = children.run([sys.executable, "-m", module, str(job_file), str(out_file)], timeout, env)
        if done.hung:
            return Outcome(error=f"the simulation did not finish within {timeout:g} s (time-out)")
        tail = tuple(line for line in done.output.splitlines() if line.strip())[-20:]
        if done.status < 0:
            died = f"the simulation process died of {_signal_name(-done.status)}"
            return Outcome(error=died, messages=tail)
        if not out_file.is_file():
            last = tail[-1] if tail else ""
            return Outcome(
                error=f"the simulation process exited with status {done.status}: {last}", messages=tail
            )
        outcome: Outcome = pickle.loads(out_file.read_bytes())
        return outcome


def _signal_name(number: int) -> str:
    try:
        return signal.Signals(number).name
    except ValueError:
        return f"signal {number}"


if __name__ == "__main__":
    # through the package's module, so that pickled classes have their importable names
    from . import sim

    raise SystemExit(sim.main(sys.argv[1:]))

"""Fixed-step co-simulation master: Gauss-Seidel and Jacobi.

The grid is ``t_k = start + k * step`` for integer ``k = 0 ... N`` (never ``t += step``). Each step every
slave gets one ``set_inputs``, one ``do_step`` and one ``get_outputs`` call on pre-computed index arrays.

Algorithms (order = ``experiment.order`` or :func:`orchestrator.wiring.derive_order`)
--------------------------------------------------------------------------------------
Gauss-Seidel, step k: for each instance in order, set its inputs from the latest outputs, ``doStep(t_k, h)``,
read its outputs. An instance earlier in the order thus sees the *pre-step* outputs (at t_k) of those after
it, and a later instance the *post-step* outputs of those before it. With the order [controller, plant]
(the study's loop): the controller gets the plant's state at t_k, computes P_k; the plant integrates
[t_k, t_k+1) with P_k.

Jacobi, step k: every instance's inputs are set from the outputs at t_k, then all ``doStep(t_k, h)``, then all
outputs are read (a one-step delay on every connection).

What a recorded row contains
----------------------------
The row at t_k holds every value **as the exchange of step k used it**; so in every row a connected input
equals its source output, and an input is the value applied over [t_k, t_k+1).

* Jacobi: outputs of every instance at t_k (read after the step that ended at t_k, or after
  initialisation for k = 0), and the inputs set from them.
* Gauss-Seidel: an instance whose outputs feed an instance *later* in the order, or feed nobody but depend
  directly on its inputs ("after-step" instance, e.g. the controller), is recorded after its
  ``doStep(t_k)``: the outputs it computed from its inputs at t_k (P_k, the Π̂ used for P_k). Every other
  instance ("before-step", e.g. the plant) is recorded before its ``doStep(t_k)``: its outputs at t_k
  (q_k). This is the row convention of the study's exchange table. Unconnected outputs follow their
  instance. (With an explicit order that puts an instance without feedthrough before its consumer,
  that instance is an after-step one and its row at t_k shows its outputs at t_k+1, the values its
  consumers used.)

The final row at t_N: before-step instances hold their outputs at t_N and inputs are set from the latest
outputs. After-step instances (Gauss-Seidel only) have no step at t_N; ``experiment.final_row`` chooses:
``"step"`` (default) sets their inputs at t_N and steps them once more over [t_N, t_N + h) so the row holds
the outputs they compute from the state at t_N (these instances are set up with stop time t_N + h; the
others are not stepped past t_N); ``"hold"`` repeats their last computed outputs (from step N-1).

Outputs are read once per step, after the doStep (one ``get_outputs`` per slave): an output of a
before-step instance that depends on its inputs (e.g. a plant's stiffness "with the pressures now
applied") therefore shows the inputs of step k-1 in the row at t_k. At t_0 it shows the inputs set
during initialisation (see ``_Run._initialize``).

Connections that convert units or carry a ``factor``/``offset`` (:mod:`orchestrator.units`) apply
``u = factor * y + offset`` where the inputs are set from the outputs, as one multiply (and add) on
each instance's input array; an instance whose inputs are all plain copies pays nothing. A recorded
input is the converted value, in the input's unit; its source output stays in the source's unit.

Rows are recorded at k = 0, n, 2n, ... and always at k = N (n = ``record_every``). A row is kept only once
its step has completed: after a failure in step k the rows before t_k are kept.

Failures
--------
An exception from a slave (an FMU status of discard or worse, a Python error in a fake) or a NaN/inf in
anything read stops the run: :class:`SimulationError` names the instance, the call, the communication
point and carries the slave's last log messages and the :class:`~orchestrator.results.Results` so far.
Ctrl-C gives :class:`SimulationInterruptedError` likewise. With ``raise_on_error=False`` the results are
returned with ``status`` ``"error"``/``"interrupted"`` and ``error`` set instead.

How the steps are made
----------------------
Each step's calls are the same, and the results are the same bit for bit, in three loops: a generic
one calling each slave's ``set_inputs``/``do_step``/``get_outputs`` (any slave, Jacobi, the final row);
for Gauss-Seidel with FMUs only, one loop that makes the bare FMI calls itself (:meth:`FMUSlave.hot_calls`);
and, where the FMU binaries are loaded through ctypes (FMUs whose model is C) and a C compiler is at
hand, the same loop compiled (:mod:`orchestrator.stepping`), which runs up to :data:`CHUNK` steps per
call and polls the stop request between two such calls.
"""

from __future__ import annotations

import contextlib
import ctypes
import math
import signal
import threading
import time as _time
from collections.abc import Callable, Mapping
from typing import Any

import numpy as np

from .errors import (
    SimulationError,
    SimulationInterruptedError,
    SystemDescriptionError,
)
from .results import Results
from .slaves import FMUSlave, Slave
from .stopping import StopToken
from .system import System
from .wiring import Wiring, has_feedthrough, resolve

__all__ = ["MAX_ROW_BYTES", "MAX_STEPS", "ProgressCallback", "check_size", "create_slaves", "simulate"]

#: the largest run the master starts: communication steps, and memory for the recorded rows [bytes]
MAX_STEPS = 10**9
MAX_ROW_BYTES = 2 << 30

ProgressCallback = Callable[[int, int, float], None]
"""``progress(k, n_steps, t_k)``."""

#: the most steps the compiled loop makes between two polls of the stop request
CHUNK = 1000
_LOG_LINES = 10  # FMU log messages attached to an error
_OK_OR_WARNING = 1  # the worst FMI status (fmi2Warning) a step continues after
_REPORTED_STATUSES = frozenset({"WARNING", "ERROR", "FATAL", "DISCARD"})  # kept in Results.messages


class _DeferredInterrupt:
    """The master's own stop handling, for a run given no :class:`StopToken`: Ctrl-C acted on between
    two steps.

    Python raises ``KeyboardInterrupt`` wherever the main thread happens to be, and during a
    co-simulation that is mostly inside an FMU's own Python code (pythonfmu, in this process). An
    exception there reaches pythonfmu's C++ layer, which corrupts the heap: the process then segfaults.
    So while the master runs, SIGINT only requests a stop on :attr:`token`; the loop stops at the next
    communication point. A second Ctrl-C raises ``KeyboardInterrupt`` at once, wherever that lands (an
    FMU that never returns can still be stopped; a step it interrupts is reported as interrupted).

    The handler is installed only over Python's own default one, in the main thread: a process that
    ignores SIGINT (``nohup``) or a host application with its own handler keeps its behaviour. Given a
    token, the master installs nothing and only polls it.
    """

    def __init__(self, token: StopToken | None = None) -> None:
        self.token = token if token is not None else StopToken()
        self._own = token is None
        self._installed = False
        self._previous: object = signal.default_int_handler

    def __enter__(self) -> StopToken:
        current = signal.getsignal(signal.SIGINT)
        if (
            self._own
            and threading.current_thread() is threading.main_thread()
            and current is signal.default_int_handler
        ):
            self._previous = current
            signal.signal(signal.SIGINT, self._note)
            self._installed = True
        return self.token

    def __exit__(self, *exc: object) -> None:
        if self._installed:
            signal.signal(signal.SIGINT, self._previous)
            self._installed = False

    def _note(self, signum: int, frame: object) -> None:
        if self.token.requested:
            signal.default_int_handler(signum, frame)  # second Ctrl-C: raises KeyboardInterrupt
        self.token.request(signum)


def create_slaves(
    system: System, given: Mapping[str, Slave] | None = None, *, validate: bool = True
) -> dict[str, Slave]:
    """One slave per component: those in ``given``, else an :class:`FMUSlave` from the component's FMU."""
    given = dict(given or {})
    slaves: dict[str, Slave] = {}
    for comp in system.components:
        if comp.name in given:
            slaves[comp.name] = given.pop(comp.name)
        elif comp.fmu is None:
            raise SystemDescriptionError(
                f"components.{comp.name}.fmu is required (no slave object was given)"
            )
        else:
            slaves[comp.name] = FMUSlave(comp.fmu, comp.name, validate=validate)
    if given:
        raise SystemDescriptionError(f"slaves given for unknown instances: {', '.join(sorted(given))}")
    return slaves


def recorded_steps(n: int, every: int) -> np.ndarray:
    """The recorded step indices k = 0, every, 2 every, ... and always N (an array, never a set of all k)."""
    ks = np.arange(0, n + 1, every, dtype=np.int64)
    return ks if ks[-1] == n else np.append(ks, np.int64(n))


def run_size(system: System, wiring: Wiring) -> tuple[int, int, int]:
    """``(steps, recorded rows, bytes)`` of a run: an upper bound of the memory its rows take.

    Per row the master keeps the outputs it reads (before and, Gauss-Seidel, after the steps), the
    inputs it sets and the assembled table: at most ``2 (c + r) + c + 1 + r`` floats for ``c``
    connections and ``r`` recorded variables.
    """
    exp = system.experiment
    n = exp.n_steps
    rows = n // exp.record_every + 1 + (1 if n % exp.record_every else 0)
    c, r = len(wiring.connections), len(wiring.record)
    floats = (2 if exp.algorithm == "gauss-seidel" else 1) * (c + r) + c + 1 + r
    return n, rows, rows * floats * 8


def check_size(system: System, wiring: Wiring) -> None:
    """Refuse a run beyond :data:`MAX_STEPS` steps or :data:`MAX_ROW_BYTES` of recorded rows.

    Raises
    ------
    SystemDescriptionError
        Naming the steps or rows, the memory they need, the limit and what to change.
    """
    exp = system.experiment
    span = f"stop - start = {exp.stop - exp.start:g} s at step {exp.step:g} s"
    n = exp.n_steps
    if n > MAX_STEPS:
        raise SystemDescriptionError(
            f"experiment: {n:.3g} communication steps ({span}), more than the limit of {MAX_STEPS:.0e}; "
            "shorten the run or lengthen the step"
        )
    _, rows, size = run_size(system, wiring)
    if size > MAX_ROW_BYTES:
        factor = math.ceil(size / MAX_ROW_BYTES) * exp.record_every
        raise SystemDescriptionError(
            f"experiment: {rows} recorded rows ({span}, record_every = {exp.record_every}) need about "
            f"{size / 2**30:.3g} GiB of memory, more than the limit of {MAX_ROW_BYTES / 2**30:g} GiB; "
            f"set experiment.record_every >= {factor} or shorten the run"
        )


def simulate(
    system: System,
    slaves: Mapping[str, Slave] | None = None,
    *,
    progress: ProgressCallback | None = None,
    progress_every: int = 1000,
    raise_on_error: bool = True,
    validate: bool = True,
    stop: StopToken | None = None,
) -> Results:
    """Check, set up and run ``system``; return the recorded results.

    Parameters
    ----------
    system
        The system description.
    slaves
        Slave objects by instance name (e.g. fakes); the other components are loaded from their FMUs.
        The master drives their whole life cycle, so a slave object serves one run.
    progress
        Called as ``progress(k, n_steps, t_k)`` every ``progress_every`` steps and at the end.
    progress_every
        Steps between progress calls.
    raise_on_error
        Raise :class:`SimulationError` (with ``.result``) on failure; else return the partial results
        with ``status`` and ``error`` set.
    validate
        Validate FMUs with fmpy when loading them.
    stop
        Polled before each communication point (by the compiled loop, before every :data:`CHUNK`
        steps and after each progress call): once ``stop.requested``, the run ends there (status
        ``"interrupted"``). None: the master handles Ctrl-C itself while it runs (in the main thread,
        where SIGINT has Python's default handler).

    Raises
    ------
    SystemDescriptionError, FMULoadError, WiringError
        Before anything runs.
    SimulationError
        The run stopped early (``raise_on_error``); ``SimulationInterruptedError`` for Ctrl-C.
    """
    all_slaves = create_slaves(system, slaves, validate=validate)
    wiring = resolve(system, all_slaves)
    result = _Run(system, wiring, all_slaves).execute(progress, max(1, int(progress_every)), stop)
    if result.error is not None and raise_on_error:
        raise result.error
    return result


class _StepError(Exception):
    """Internal: a slave call failed; carries where."""

    def __init__(self, index: int, call: str, t: float, message: str) -> None:
        super().__init__(message)
        self.index, self.call, self.t, self.message = index, call, t, message


class _Run:
    """Index arrays and buffers for one run (see the module docstring for the semantics)."""

    def __init__(self, system: System, wiring: Wiring, slaves: Mapping[str, Slave]) -> None:
        exp = system.experiment
        self.exp = exp
        self.gauss_seidel = exp.algorithm == "gauss-seidel"
        self.order = wiring.order
        self.slaves = [slaves[n] for n in self.order]
        pos = {n: i for i, n in enumerate(self.order)}
        self.parameters = [dict(wiring.parameters[n]) for n in self.order]

        src_of = {(d.instance, d.fmu_name): s for s, d in wiring.connections}
        inputs: list[list[str]] = [[] for _ in self.order]
        reads: list[list[str]] = [[] for _ in self.order]
        maps: list[list[tuple[float, float]]] = [[] for _ in self.order]  # (factor, offset) per input
        for c, (s, d) in enumerate(wiring.connections):
            t = wiring.transform(c)
            maps[pos[d.instance]].append((t.factor, t.offset))
            inputs[pos[d.instance]].append(d.fmu_name)
            if s.fmu_name not in reads[pos[s.instance]]:
                reads[pos[s.instance]].append(s.fmu_name)
        for p in wiring.record:
            if (p.instance, p.fmu_name) not in src_of and p.fmu_name not in reads[pos[p.instance]]:
                reads[pos[p.instance]].append(p.fmu_name)

        y_at: dict[tuple[str, str], int] = {}
        u_at: dict[tuple[str, str], int] = {}
        for i, n in enumerate(self.order):
            y_at.update({(n, v): len(y_at) + j for j, v in enumerate(reads[i])})
            u_at.update({(n, v): len(u_at) + j for j, v in enumerate(inputs[i])})
        starts = [slaves[n].variables[v].start for n, v in y_at]
        self.y = np.array([float(v) if isinstance(v, int | float) else 0.0 for v in starts])
        self.u = np.zeros(len(u_at))
        self.y_owner = [(i, name) for i, names in enumerate(reads) for name in names]
        self.ys, self.us, self.srcs = [], [], []
        for i, n in enumerate(self.order):
            y0 = y_at[(n, reads[i][0])] if reads[i] else 0
            u0 = u_at[(n, inputs[i][0])] if inputs[i] else 0
            self.ys.append(self.y[y0 : y0 + len(reads[i])])
            self.us.append(self.u[u0 : u0 + len(inputs[i])])
            srcs = [src_of[(n, v)] for v in inputs[i]]
            self.srcs.append(np.array([y_at[(s.instance, s.fmu_name)] for s in srcs], dtype=np.intp))
            self.slaves[i].bind(inputs[i], reads[i])

        # after-step instances (Gauss-Seidel): outputs consumed by an instance later in the order, or
        # not consumed at all but depending directly on the inputs
        consumers: dict[str, list[int]] = {n: [] for n in self.order}
        for s, d in wiring.connections:
            consumers[s.instance].append(pos[d.instance])
        self.after = [
            self.gauss_seidel
            and (any(c > i for c in consumers[n]) or (not consumers[n] and has_feedthrough(slaves[n])))
            for i, n in enumerate(self.order)
        ]
        cols: dict[str, list[int]] = {"before": [], "after": [], "input": []}
        idx: dict[str, list[int]] = {"before": [], "after": [], "input": []}
        for c, p in enumerate(wiring.record, start=1):
            key = (p.instance, p.fmu_name)
            group = "input" if key in src_of else "after" if self.after[pos[p.instance]] else "before"
            cols[group].append(c)
            idx[group].append(u_at[key] if group == "input" else y_at[key])
        self.cols = {g: np.array(v, dtype=np.intp) for g, v in cols.items()}
        self.idx = {g: np.array(v, dtype=np.intp) for g, v in idx.items()}

        self.columns = ("time", *(p.ref for p in wiring.record))
        self.units = ("s", *(p.variable.unit for p in wiring.record))
        n = exp.n_steps
        check_size(system, wiring)  # before any buffer is allocated
        self.recorded_k = recorded_steps(n, exp.record_every)
        # snapshots per recorded row: y before the steps, y after them (Gauss-Seidel), the inputs applied
        rows = len(self.recorded_k)
        self.y_before = np.zeros((rows, self.y.size))
        self.y_after = np.zeros((rows, self.y.size if self.gauss_seidel else 0))
        self.u_rows = np.zeros((rows, self.u.size))
        self.final_step = [a and exp.final_row == "step" for a in self.after]
        # unit conversions and transformations: (factors, offsets) arrays per instance, None when all of
        # its inputs are plain copies (the default loop), so the hot path pays nothing for them
        self.convert = [
            (np.array([f for f, _ in m]), np.array([o for _, o in m]) if any(o for _, o in m) else None)
            if any(f != 1.0 or o != 0.0 for f, o in m)
            else None
            for m in maps
        ]
        self.plan = tuple(
            (
                i,
                s,
                self.us[i],
                _as_slice(self.srcs[i]) if self.us[i].size else None,
                self.ys[i],
                self.final_step[i],
                self.convert[i],
            )
            for i, s in enumerate(self.slaves)
        )
        self.conversions = tuple(
            {
                "input": d.ref,
                "unit": d.variable.unit,
                "from": s.ref,
                "from_unit": s.variable.unit,
                "factor": wiring.transform(c).factor,
                "offset": wiring.transform(c).offset,
            }
            for c, (s, d) in enumerate(wiring.connections)
            if not wiring.transform(c).identity
        )
        self.wiring_warnings = tuple(f"[WARNING] wiring: {w}" for w in wiring.warnings)

    # -- one sweep per communication point (the hot path) -------------------------------------
    def _sweep_gauss_seidel(self, t: float, h: float, row: int, final: bool) -> None:
        y = self.y
        if row >= 0:
            self.y_before[row] = y
        i, call = 0, "setReal"
        try:
            for entry in self.plan:
                i, slave, u_i, src_i, y_i, step_final, conv = entry
                if src_i is not None:
                    u_i[:] = y[src_i]
                    if conv is not None:
                        _convert(u_i, conv)
                if final and not step_final:
                    continue
                if src_i is not None:
                    call = "setReal"
                    slave.set_inputs(u_i)
                call = "doStep"
                slave.do_step(t, h)
                call = "getReal"
                slave.get_outputs(y_i)
        except Exception as exc:
            raise self._failure(i, call, t, exc) from exc
        if not math.isfinite(sum(y.tolist())) and not np.isfinite(y).all():  # cheap test first
            raise self._failure(0, "getReal", t, None)
        if row >= 0:
            self.y_after[row] = y
            self.u_rows[row] = self.u

    def _sweep_jacobi(self, t: float, h: float, row: int, final: bool) -> None:
        y = self.y
        for _, _, u_i, src_i, _, _, conv in self.plan:
            if src_i is not None:
                u_i[:] = y[src_i]
                if conv is not None:
                    _convert(u_i, conv)
        if row >= 0:
            self.y_before[row] = y
            self.u_rows[row] = self.u
        if final:
            return
        i, call = 0, "setReal"
        try:
            for entry in self.plan:
                i, slave, u_i, src_i, *_ = entry
                if src_i is not None:
                    call = "setReal"
                    slave.set_inputs(u_i)
                call = "doStep"
                slave.do_step(t, h)
            call = "getReal"
            for entry in self.plan:
                i, slave, _, _, y_i, *_ = entry
                slave.get_outputs(y_i)
        except Exception as exc:
            raise self._failure(i, call, t, exc) from exc
        if not math.isfinite(sum(y.tolist())) and not np.isfinite(y).all():
            raise self._failure(0, "getReal", t, None)

    def _hot_plan(self) -> tuple[tuple, bool] | None:
        """Per instance in order, the bare calls of its exchange (:meth:`FMUSlave.hot_calls`), and
        whether the inputs are set straight from the outputs' memory; None unless every slave offers
        its calls.

        Straight from the outputs (no copy into the inputs' array) when every connection is a plain copy
        and every instance's sources are consecutive outputs; the recorded inputs are then taken from
        the recorded outputs (:meth:`_rows_from_outputs`).
        """
        direct = all(
            src_i is None or (isinstance(src_i, slice) and conv is None)
            for _, _, _, src_i, _, _, conv in self.plan
        )
        hot = []
        for i, slave, u_i, src_i, y_i, _, conv in self.plan:
            offer = getattr(slave, "hot_calls", None)
            source = self.y[src_i] if direct and src_i is not None else u_i
            calls = offer(source, y_i) if offer is not None else None
            if calls is None:
                return None
            sets = calls.sets if src_i is not None else ()
            copy = None if direct else src_i
            c = calls
            hot.append((i, copy, u_i, conv, sets, c.do_step, c.component, c.gets, c.scatters, c.fail))
        return tuple(hot), direct

    def _steps_hot(
        self,
        hot: tuple[tuple, bool],
        interrupt: StopToken,
        progress: ProgressCallback | None,
        progress_every: int,
    ) -> tuple[int, int, BaseException | None]:
        """Gauss-Seidel steps k = 0 ... N-1 as :meth:`_sweep_gauss_seidel` makes them, each slave's calls
        made here, in one loop (no Python call per slave and exchange). Returns ``(k, rows, stop)``: the
        step reached, the rows recorded and what stopped the loop (a :class:`_StepError` or
        ``KeyboardInterrupt``) or None after step N-1.

        Recording every step, the outputs before step k are those after step k-1 and only the latter are
        kept here (:meth:`_rows_from_outputs` fills in the rest when the loop ends).
        """
        plan, direct = hot
        exp = self.exp
        n, h, t0, every = exp.n_steps, exp.step, exp.start, exp.record_every
        y, u, y_before, y_after, u_rows = self.y, self.u, self.y_before, self.y_after, self.u_rows
        failure, isfinite, to_list = self._failure, math.isfinite, y.tolist
        chain = every == 1
        initial = y.copy()
        rows = k = i = 0
        call, t = "setReal", t0
        try:
            for k in range(n):
                if interrupt.requested:
                    raise KeyboardInterrupt
                t = t0 + k * h
                record = not k % every
                if record and not chain:
                    y_before[rows] = y
                for i, copy, u_i, conv, sets, do_step, component, gets, scatters, fail in plan:  # noqa: B007
                    if copy is not None:
                        u_i[:] = y[copy]
                        if conv is not None:
                            _convert(u_i, conv)
                    call = "setReal"
                    for function, args, name in sets:
                        status = function(*args)
                        if status > _OK_OR_WARNING:
                            raise fail(name, status)
                    call = "doStep"
                    status = do_step(component, t, h, 1)
                    if status > _OK_OR_WARNING:
                        raise fail("fmi2DoStep", status)
                    call = "getReal"
                    for function, args, name in gets:
                        status = function(*args)
                        if status > _OK_OR_WARNING:
                            raise fail(name, status)
                    for out, where, view in scatters:
                        out[where] = view
                if not isfinite(sum(to_list())) and not np.isfinite(y).all():  # cheap test first
                    raise failure(0, "getReal", t, None)
                if record:
                    y_after[rows] = y
                    if not direct:
                        u_rows[rows] = u
                    rows += 1
                if progress is not None and k % progress_every == 0:
                    progress(k, n, exp.time(k))
        except (_StepError, KeyboardInterrupt) as exc:
            stop: BaseException | None = exc
        except Exception as exc:
            stop = failure(i, call, t, exc)
        else:
            k, stop = n, None
        self._rows_from_outputs(rows, initial if chain else None, direct)
        return k, rows, stop

    def _compiled_plan(self, hot: tuple[tuple, bool]) -> tuple | None:
        """The operations of :meth:`_steps_hot` for the compiled loop (:mod:`orchestrator.stepping`):
        ``(kernel, ops, where, keep)``: ``where`` per operation ``(instance, call, FMI function, fail)``,
        ``keep`` the arrays the operations point into; None
        without the compiled loop, or unless the inputs are set straight from the outputs and every call
        is a ctypes function of an FMU binary."""
        from . import stepping

        plan, direct = hot
        if not direct:
            return None
        kernel = stepping.load_kernel()
        if kernel is None:
            return None
        ops: list[stepping.Op] = []
        where: list[tuple[int, str, str, Callable[[str, int], BaseException]]] = []
        keep: list[np.ndarray] = []  # the position arrays the operations point into

        def values_op(kind: int, function: Any, args: tuple, i: int, call: str, name: str, fail: Any) -> bool:
            if not isinstance(function, ctypes._CFuncPtr) or len(args) != 4:
                return False
            component, vr, count, values = args
            if not isinstance(component, ctypes.c_void_p) or not isinstance(count, ctypes.c_size_t):
                return False
            address = values.value if isinstance(values, ctypes.c_void_p) else ctypes.addressof(values)
            ops.append(
                stepping.Op(
                    kind, _address(function), component.value, ctypes.addressof(vr), count.value, address
                )
            )
            where.append((i, call, name, fail))
            return True

        y_address = self.y.ctypes.data
        for i, _, _, _, sets, do_step, component, gets, scatters, fail in plan:
            for function, args, name in sets:
                if not values_op(stepping.SET, function, args, i, "setReal", name, fail):
                    return None
            if not isinstance(do_step, ctypes._CFuncPtr) or not isinstance(component, int):
                return None
            ops.append(stepping.Op(stepping.DO_STEP, _address(do_step), component))
            where.append((i, "doStep", "fmi2DoStep", fail))
            for function, args, name in gets:
                if not values_op(stepping.GET, function, args, i, "getReal", name, fail):
                    return None
            for out, positions, view in scatters:
                if view.dtype != np.dtype(ctypes.c_int) or out.base is not self.y:
                    return None
                first = (out.ctypes.data - y_address) // out.itemsize
                pos = np.ascontiguousarray(first + np.arange(out.size)[positions], dtype=np.int64)
                keep.append(pos)
                ops.append(
                    stepping.Op(stepping.INTS, None, None, None, pos.size, view.ctypes.data, pos.ctypes.data)
                )
                where.append((i, "getReal", "", fail))
        return kernel, (stepping.Op * len(ops))(*ops), tuple(where), keep

    def _steps_compiled(
        self,
        compiled: tuple,
        interrupt: StopToken,
        progress: ProgressCallback | None,
        progress_every: int,
    ) -> tuple[int, int, BaseException | None]:
        """:meth:`_steps_hot` through the compiled loop, in chunks that end at each progress call and
        after at most :data:`CHUNK` steps: a stop request is acted on between two chunks."""
        kernel, ops, where, _ = compiled
        exp = self.exp
        n, h, t0, every = exp.n_steps, exp.step, exp.start, exp.record_every
        y, chain = self.y, every == 1
        initial = y.copy()
        rows, at = ctypes.c_longlong(0), ctypes.c_longlong(0)
        failed_op, failed_status = ctypes.c_int(-1), ctypes.c_int(0)
        refs = [ctypes.addressof(x) for x in (rows, at, failed_op, failed_status)]
        arrays = (y.ctypes.data, y.size, self.y_before.ctypes.data, self.y_after.ctypes.data)
        k, stop = 0, None
        while k < n and stop is None:
            if interrupt.requested:
                stop = KeyboardInterrupt()
                break
            due = -(-k // progress_every) * progress_every  # the next progress call, after step `due`
            end = min(n, due + 1, k + CHUNK)
            code = kernel(ctypes.addressof(ops), len(ops), k, end, t0, h, every, chain, *arrays, *refs)
            if code:
                k = at.value
                t = t0 + k * h
                if code == 1:
                    i, call, name, fail = where[failed_op.value]
                    stop = self._failure(i, call, t, fail(name, failed_status.value))
                else:
                    stop = self._failure(0, "getReal", t, None)
                break
            k = end
            if progress is not None and (k - 1) % progress_every == 0:
                progress(k - 1, n, exp.time(k - 1))
        self._rows_from_outputs(rows.value, initial if chain else None, True)
        return k, rows.value, stop

    def _rows_from_outputs(self, rows: int, initial: np.ndarray | None, inputs: bool) -> None:
        """Complete the first ``rows`` recorded rows of :meth:`_steps_hot` from the outputs after each step.

        ``initial`` (the outputs after initialisation) given, the outputs before each step are those
        after the previous one. ``inputs``: each instance's inputs are its sources' outputs as it saw
        them, those after the step for sources earlier in the order, else those before it.
        """
        if not rows:
            return
        if initial is not None:
            self.y_before[0] = initial
            self.y_before[1:rows] = self.y_after[: rows - 1]
        if not inputs:
            return
        for i, (_, _, u_i, src_i, _, _, _) in enumerate(self.plan):
            if src_i is None:
                continue
            first = int(u_i.ctypes.data - self.u.ctypes.data) // self.u.itemsize
            for p, q in enumerate(range(src_i.start, src_i.stop), start=first):
                source = self.y_after if self.y_owner[q][0] < i else self.y_before
                self.u_rows[:rows, p] = source[:rows, q]

    def _failure(self, i: int, call: str, t: float, exc: BaseException | None) -> _StepError:
        """Locate the failure; a non-finite value read earlier in the sweep is reported as the cause."""
        bad = np.flatnonzero(~np.isfinite(self.y))
        if bad.size:
            owner, name = self.y_owner[int(bad[0])]
            message = f"non-finite value {name} = {self.y[bad[0]]}"
            if exc is not None:
                message += f" (then {self.order[i]}.{call} failed: {_describe(exc)})"
            return _StepError(owner, "getReal", t, message)
        return _StepError(i, call, t, _describe(exc) if exc is not None else "non-finite value")

    def _initialize(self, started: list[Slave]) -> None:
        """Set up every slave (appending it to ``started``), then leave initialisation mode one by one.

        Instances without direct feedthrough (e.g. the plant) leave first, then the others in execution
        order; before each leaves, its inputs are set from its sources: their outputs after initialisation
        if they have left already, else their start values. So a controller computes its initial
        outputs from the plant's initial state (Jacobi hosts step every instance from the initial
        outputs). Finally every instance's inputs are set once more from the initial outputs of all, and
        its outputs re-read.
        """
        exp = self.exp
        i, call = 0, "setup"
        try:
            for entry in self.plan:
                i, slave, *_ = entry
                started.append(slave)
                stop = exp.time(exp.n_steps + 1 if self.final_step[i] else exp.n_steps)
                slave.setup(exp.start, stop, self.parameters[i])
            for entry in sorted(self.plan, key=lambda e: has_feedthrough(e[1])):  # stable: keeps the order
                i, slave, u_i, src_i, y_i, _, conv = entry
                if src_i is not None:
                    call = "setReal (initialization mode)"
                    u_i[:] = self.y[src_i]
                    if conv is not None:
                        _convert(u_i, conv)
                    slave.set_inputs(u_i)
                call = "exitInitializationMode"
                slave.exit_initialization()
                call = "getReal"
                slave.get_outputs(y_i)
            for entry in self.plan:  # all have left: give every instance its sources' initial outputs
                i, slave, u_i, src_i, y_i, _, conv = entry
                if src_i is not None:
                    call = "setReal"
                    u_i[:] = self.y[src_i]
                    if conv is not None:
                        _convert(u_i, conv)
                    slave.set_inputs(u_i)
                    call = "getReal"
                    slave.get_outputs(y_i)
        except Exception as exc:
            raise self._failure(i, call, exp.start, exc) from exc
        if not np.isfinite(self.y).all():
            raise self._failure(0, "getReal", exp.start, None)

    # -- the run ------------------------------------------------------------------------------
    def execute(
        self, progress: ProgressCallback | None, progress_every: int, stop: StopToken | None = None
    ) -> Results:
        exp = self.exp
        n, h, t0, every = exp.n_steps, exp.step, exp.start, exp.record_every
        sweep = self._sweep_gauss_seidel if self.gauss_seidel else self._sweep_jacobi
        rows = k = 0
        started: list[Slave] = []
        error: SimulationError | None = None
        wall = _time.perf_counter()
        with _DeferredInterrupt(stop) as interrupt:  # over teardown too: Ctrl-C there must not hit an FMU
            try:
                self._initialize(started)
                first = 0
                hot = self._hot_plan() if self.gauss_seidel else None
                if hot is not None:  # steps 0 ... N-1 with bare FMI calls, the final row as below
                    compiled = self._compiled_plan(hot)
                    steps = self._steps_hot if compiled is None else self._steps_compiled
                    k, rows, stopped = steps(compiled or hot, interrupt, progress, progress_every)
                    if stopped is not None:
                        raise stopped
                    first = k
                for k in range(first, n + 1):
                    if interrupt.requested:
                        raise KeyboardInterrupt
                    t = t0 + k * h
                    if k == n:
                        sweep(exp.time(n), h, rows, True)
                        rows += 1
                    elif k % every:
                        sweep(t, h, -1, False)
                    else:
                        sweep(t, h, rows, False)
                        rows += 1
                    if progress is not None and (k % progress_every == 0 or k == n):
                        progress(k, n, exp.time(k))
            except _StepError as f:
                error = SimulationError(
                    f.message,
                    instance=self.order[f.index],
                    call=f.call,
                    time=f.t,
                    log=list(self.slaves[f.index].log)[-_LOG_LINES:],
                )
                if interrupt.requested:  # a second Ctrl-C stopped that step: say so
                    error = SimulationInterruptedError(
                        f"interrupted by the user during that step ({f.message})", time=f.t
                    )
            except KeyboardInterrupt:
                error = SimulationInterruptedError(
                    "interrupted by the user (the last completed communication point)", time=exp.time(k)
                )
            finally:
                wall = _time.perf_counter() - wall
                terminate = error is None or isinstance(error, SimulationInterruptedError)
                teardown_error = _teardown(started, terminate)
                error = error or teardown_error
        status = "ok" if error is None else error.status
        messages = (*self.wiring_warnings, *(line for slave in self.slaves for line in _warnings(slave)))
        result = Results(
            self.columns,
            self.units,
            self._table(rows),
            status,
            error,
            exp.time(k),
            wall,
            messages,
            self.conversions,
        )
        if error is not None:
            error.result = result
        return result

    def _table(self, rows: int) -> np.ndarray:
        """The first ``rows`` recorded rows, assembled from the snapshots."""
        data = np.empty((rows, len(self.columns)))
        data[:, 0] = self.exp.start + self.recorded_k[:rows] * self.exp.step  # = start + k * step
        for group, source in (("before", self.y_before), ("after", self.y_after), ("input", self.u_rows)):
            data[:, self.cols[group]] = source[:rows][:, self.idx[group]]
        return data


def _address(function: Any) -> int:
    """The address of the C function behind a ctypes function object."""
    return int(ctypes.cast(function, ctypes.c_void_p).value or 0)


def _as_slice(index: np.ndarray) -> np.ndarray | slice:
    """``index`` as the slice it spans if its entries are consecutive and ascending (``y[a:b]`` copies
    faster than ``y[index]``), else unchanged."""
    if index.size and np.array_equal(index, np.arange(index[0], index[0] + index.size)):
        return slice(int(index[0]), int(index[0]) + index.size)
    return index


def _convert(u: np.ndarray, conv: tuple[np.ndarray, np.ndarray | None]) -> None:
    """Apply ``u = factor * u + offset`` in place (the connections' unit conversions; offsets None when
    all are 0, the usual case). An identity entry in a converted group computes ``x * 1.0 (+ 0.0)``,
    which is ``x`` for every finite x."""
    np.multiply(u, conv[0], out=u)
    if conv[1] is not None:
        np.add(u, conv[1], out=u)


def _warnings(slave: Slave) -> list[str]:
    """The warnings and errors ``slave`` logged: all that an FMU slave kept, else those still in its log."""
    kept = getattr(slave, "warnings", None)
    if kept is None:
        return [str(m) for m in slave.log if m.status in _REPORTED_STATUSES]
    lines = [str(m) for m in kept]
    dropped = getattr(slave, "warnings_dropped", 0)
    if dropped:
        lines.append(f"[WARNING] {slave.name}: {dropped} more warning(s) or error(s) not kept")
    return lines


def _teardown(started: list[Slave], terminate: bool) -> SimulationError | None:
    """Terminate (if the run did not fail) and free every slave that was set up; report a failed terminate."""
    error = None
    for slave in started:
        if terminate:
            try:
                slave.terminate()
            except Exception as exc:
                error = error or SimulationError(
                    _describe(exc),
                    instance=slave.name,
                    call="terminate",
                    log=list(slave.log)[-_LOG_LINES:],
                )
        with contextlib.suppress(Exception):
            slave.free()
    return error


def _describe(exc: BaseException) -> str:
    text = str(exc)
    return text if type(exc).__module__.startswith("orchestrator") else f"{type(exc).__name__}: {text}"

"""The master's steppers: one interface, three ways to make the steps of a :class:`~orchestrator.plan.Plan`.

Each communication step is "set the inputs from the outputs (converted), set, doStep, get, check,
record"; the three steppers make the same calls on the same memory, so their results are the same bit
for bit:

* :class:`GenericStepper` calls each slave's ``set_inputs``/``do_step``/``get_outputs``, in the stages
  of the plan's order (Gauss-Seidel or Jacobi). It also initialises the slaves and makes the final row.
* :class:`BareStepper` (either order, every slave offering :meth:`FMUSlave.hot_calls`) makes the bare
  FMI calls itself, in one loop without a Python call per slave and exchange.
* :class:`CompiledStepper` runs that loop compiled (``stepping.c`` beside this module, no Python API),
  where the FMU binaries are loaded through ctypes and a C compiler is at hand: up to :data:`CHUNK`
  steps per call, the stop request polled between two calls. The source is compiled once per version
  into the user's cache folder; the time of step k is ``t0 + k * h`` in double precision as in Python
  (compiled with ``-ffp-contract=off``), the copies are copies, and a converted input is
  ``factor * y`` then ``+ offset``, one rounding each as in numpy. Its operations follow the plan's
  order: Gauss-Seidel member by member, Jacobi every member's sets and doStep, then every member's
  gets. Any number of members, converted or gathered inputs and any recorded subset take it.

Only a member whose slave offers no bare calls (model exchange, FMI 3.0, a Python object), or whose
inputs need more than a copy and a linear conversion (an Integer or Boolean input), leaves the run to
the generic stepper.

:func:`choose_stepper` picks one, once per run. A stepper never raises to say how the steps ended: it
returns a :class:`StepOutcome` (completed, stopped at step k, or failed at step k with a
:class:`StepFailure`).
"""

from __future__ import annotations

import ctypes
import dataclasses
import functools
import hashlib
import math
import os
import platform
import subprocess
import sys
import tempfile
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from .errors import describe
from .plan import Conversion, Member, Plan
from .slaves import HotCalls, Slave
from .stopping import StopToken
from .toolchain import c_compiler

__all__ = [
    "CHUNK",
    "KERNEL_FILE",
    "BarePlan",
    "BareStepper",
    "CompiledPlan",
    "CompiledStepper",
    "GenericStepper",
    "Op",
    "ProgressCallback",
    "Span",
    "StepFailure",
    "StepOutcome",
    "Stepper",
    "bare_plan",
    "choose_stepper",
    "compiled_plan",
    "kernel_path",
    "kernel_source",
    "load_kernel",
]

ProgressCallback = Callable[[int, int, float], None]
"""``progress(k, n_steps, t_k)``."""

#: the most steps the compiled loop makes between two polls of the stop request
CHUNK = 1000
_OK_OR_WARNING = 1  # the worst FMI status (fmi2Warning) a step continues after


# -- how the steps ended ----------------------------------------------------------------------------
@dataclass(frozen=True, slots=True)
class StepFailure:
    """A call failed, or a value read was not finite.

    Attributes
    ----------
    index
        The member (position in the execution order) whose call failed.
    call
        The call: ``"setup"``, ``"setReal"``, ``"doStep"``, ``"getReal"`` ...
    time
        The communication point [s].
    message
        What went wrong.
    """

    index: int
    call: str
    time: float
    message: str


@dataclass(frozen=True, slots=True)
class StepOutcome:
    """How a stepper's steps ended.

    Attributes
    ----------
    k
        The step reached: the steps before ``k`` were made (``N`` once all were, the final row
        included); the run's time reached is ``t_k``.
    rows
        The rows recorded.
    stopped
        A stop request (or Ctrl-C) ended the steps before step ``k``.
    failure
        Step ``k`` failed.
    """

    k: int
    rows: int
    stopped: bool = False
    failure: StepFailure | None = None

    @property
    def completed(self) -> bool:
        """Every step was made."""
        return not self.stopped and self.failure is None


def locate_failure(plan: Plan, index: int, call: str, t: float, exc: BaseException | None) -> StepFailure:
    """The failure of member ``index``'s ``call`` at ``t`` (``exc``: what it raised, None for a non-finite
    value); a non-finite value read earlier in the step is reported as the cause."""
    y = plan.buffers.y
    bad = np.flatnonzero(~np.isfinite(y))
    if bad.size:
        slot = plan.slots[int(bad[0])]
        message = f"non-finite value {slot.name} = {y[bad[0]]}"
        if exc is not None:
            message += f" (then {plan.members[index].name}.{call} failed: {describe(exc)})"
        return StepFailure(slot.member, "getReal", t, message)
    return StepFailure(index, call, t, describe(exc) if exc is not None else "non-finite value")


def _finite(y: np.ndarray) -> bool:
    """Every value of ``y`` is finite (the cheap test first: a sum is finite unless a value is not, or
    the values overflow)."""
    return math.isfinite(sum(y.tolist())) or bool(np.isfinite(y).all())


class Stepper(Protocol):
    """Makes the steps k = first ... last-1 of a run (default: 0 ... N-1 from the state after
    initialisation)."""

    def steps(
        self,
        stop: StopToken,
        progress: ProgressCallback | None,
        progress_every: int,
        span: Span | None = None,
    ) -> StepOutcome:
        """Make the steps of ``span`` (None: all); poll ``stop`` before each (at least every
        :data:`CHUNK` steps), call ``progress`` after every ``progress_every``-th."""
        ...


@dataclass(frozen=True, slots=True)
class Span:
    """Steps ``first <= k < last`` of a run, the first of them recorded as row ``rows`` (the rows before
    it were recorded already): a run cut where a snapshot is taken (:mod:`orchestrator.snapshot`), or
    one continued from one. The steps are those of the uncut run, ``t_k = t0 + k * h`` with the same k."""

    first: int
    last: int
    rows: int = 0


def _span(plan: Plan, span: Span | None) -> Span:
    """``span``, or every step of ``plan``'s run."""
    return span if span is not None else Span(0, plan.experiment.n_steps, 0)


# -- through the Slave objects ----------------------------------------------------------------------
class GenericStepper:
    """Every call through the :class:`~orchestrator.slaves.Slave` interface, for any slave and order;
    also the initialisation and the final row of every run."""

    def __init__(self, plan: Plan) -> None:
        self.plan = plan
        self.stages = plan.order.stages(plan.members)

    def initialize(self, started: list[Slave]) -> StepOutcome:
        """Set up every slave (appending it to ``started``), then leave initialisation mode one by one.

        They leave in the plan's order (:func:`~orchestrator.plan.exit_order`): an instance after those
        whose outputs it reads that do not depend directly on their inputs (e.g. a plant's state), else
        instances without direct feedthrough first, then in execution order; before each leaves, its
        inputs are set from its sources: their outputs after initialisation if they have left already,
        else their start values. So a controller computes its initial outputs from the plant's initial
        state (Jacobi hosts step every instance from the initial outputs). Finally every instance's
        inputs are set once more from the initial outputs of all, and its outputs re-read.
        """
        plan, exp, y = self.plan, self.plan.experiment, self.plan.buffers.y
        index, call = 0, "setup"
        try:
            for m in plan.members:
                index = m.index
                started.append(m.slave)
                stop_time = exp.time(exp.n_steps + 1 if m.final_step else exp.n_steps)
                m.slave.setup(exp.start, stop_time, m.parameters)
            for m in plan.exit_members():
                index = m.index
                if m.sources is not None:
                    call = "setReal (initialization mode)"
                    m.copy_inputs(y)
                    m.slave.set_inputs(m.inputs)
                call = "exitInitializationMode"
                m.slave.exit_initialization()
                call = "getReal"
                m.slave.get_outputs(m.outputs)
            for m in plan.members:  # all have left: give every instance its sources' initial outputs
                index = m.index
                if m.sources is not None:
                    call = "setReal"
                    m.copy_inputs(y)
                    m.slave.set_inputs(m.inputs)
                    call = "getReal"
                    m.slave.get_outputs(m.outputs)
        except KeyboardInterrupt:  # a second Ctrl-C
            return StepOutcome(0, 0, stopped=True)
        except Exception as exc:
            return StepOutcome(0, 0, failure=locate_failure(plan, index, call, exp.start, exc))
        if not np.isfinite(y).all():
            return StepOutcome(0, 0, failure=locate_failure(plan, 0, "getReal", exp.start, None))
        return StepOutcome(0, 0)

    def steps(
        self,
        stop: StopToken,
        progress: ProgressCallback | None,
        progress_every: int,
        span: Span | None = None,
    ) -> StepOutcome:
        exp, span = self.plan.experiment, _span(self.plan, span)
        n, h, t0, every = exp.n_steps, exp.step, exp.start, exp.record_every
        rows, k = span.rows, span.first
        try:
            for k in range(span.first, span.last):
                if stop.requested:
                    return StepOutcome(k, rows, stopped=True)
                row = -1 if k % every else rows
                failure = self.sweep(t0 + k * h, h, row, final=False)
                if failure is not None:
                    return StepOutcome(k, rows, failure=failure)
                if row >= 0:
                    rows += 1
                if progress is not None and k % progress_every == 0:
                    progress(k, n, exp.time(k))
        except KeyboardInterrupt:  # a second Ctrl-C, in a slave or a progress call
            return StepOutcome(k, rows, stopped=True)
        return StepOutcome(span.last, rows)

    def final_row(self, rows: int, stop: StopToken, progress: ProgressCallback | None) -> StepOutcome:
        """The row at t_N after ``rows`` rows: inputs set from the latest outputs, the after-step
        instances stepped once more if the experiment says so (see :mod:`orchestrator.master`)."""
        exp = self.plan.experiment
        n = exp.n_steps
        try:
            if stop.requested:
                return StepOutcome(n, rows, stopped=True)
            failure = self.sweep(exp.time(n), exp.step, rows, final=True)
            if failure is not None:
                return StepOutcome(n, rows, failure=failure)
            rows += 1
            if progress is not None:
                progress(n, n, exp.time(n))
        except KeyboardInterrupt:
            return StepOutcome(n, rows, stopped=True)
        return StepOutcome(n, rows)

    def sweep(self, t: float, h: float, row: int, final: bool) -> StepFailure | None:
        """One step at ``t``, stage by stage; recorded as row ``row`` (-1: not recorded). ``final``: only
        the members with :attr:`~orchestrator.plan.Member.final_step` are stepped."""
        b = self.plan.buffers
        y = b.y
        if row >= 0:
            b.y_before[row] = y
        index, call = 0, "setReal"
        try:
            for stage in self.stages:
                for m in stage:
                    m.copy_inputs(y)
                stepped = tuple(m for m in stage if m.final_step) if final else stage
                for m in stepped:
                    index = m.index
                    if m.sources is not None:
                        call = "setReal"
                        m.slave.set_inputs(m.inputs)
                    call = "doStep"
                    m.slave.do_step(t, h)
                call = "getReal"
                for m in stepped:
                    index = m.index
                    m.slave.get_outputs(m.outputs)
        except Exception as exc:
            return locate_failure(self.plan, index, call, t, exc)
        if not _finite(y):
            return locate_failure(self.plan, 0, "getReal", t, None)
        if row >= 0:
            if self.plan.order.records_after:
                b.y_after[row] = y
            b.u_rows[row] = b.u
        return None


def chained(plan: Plan) -> bool:
    """Whether the bare and compiled loops keep only the outputs after each step: every step recorded
    and the outputs after it recorded too (Gauss-Seidel), so those before it are the previous step's
    (:attr:`~orchestrator.plan.Buffers.chained`: the same memory)."""
    return plan.experiment.record_every == 1 and plan.order.records_after


def rows_from_outputs(plan: Plan, rows: int, initial: np.ndarray | None, inputs: bool, row0: int = 0) -> None:
    """Complete the recorded rows ``row0 ... rows - 1`` of the bare or compiled loop from the outputs
    around each step (``row0``: the row of the span's first step, :class:`Span`).

    ``initial`` (the outputs after initialisation) given, the outputs before each step are those after
    the previous one. ``inputs``: each recorded input is its source's output as its instance saw it
    (after the source's step where the plan's order says it sees so, :meth:`Order.sees_after_step`;
    else before it), converted as at each step (the same multiply and add per value, so the same bits);
    inputs that are not recorded are left out.
    """
    if rows <= row0:
        return
    b = plan.buffers
    if initial is not None:
        b.y_before[row0] = initial
        if not b.chained:  # chained: the same memory already
            b.y_before[row0 + 1 : rows] = b.y_after[row0 : rows - 1]
    if not inputs:
        return
    # the recorded inputs' positions (a set of small ints: np.unique would import numpy.ma, 15 ms)
    recorded = {int(p) for g in plan.recording.groups if g.source == "input" for p in g.positions}
    wanted = np.array(sorted(recorded), dtype=np.intp)
    positions = np.arange(b.y.size)
    for m in plan.members:
        if m.sources is None:
            continue
        local = wanted[(wanted >= m.input_start) & (wanted < m.input_start + m.inputs.size)] - m.input_start
        if not local.size:
            continue
        sources = positions[m.sources][local]
        after = np.array([plan.order.sees_after_step(plan.slots[q].member, m.index) for q in sources])
        # runs of consecutive inputs from consecutive outputs of one snapshot: copied as slices
        breaks = np.flatnonzero((np.diff(local) != 1) | (np.diff(sources) != 1) | (after[1:] != after[:-1]))
        for run in np.split(np.arange(local.size), breaks + 1):
            first, last = int(run[0]), int(run[-1]) + 1
            snapshot = b.y_after if after[first] else b.y_before
            source = snapshot[row0:rows, sources[first] : sources[last - 1] + 1]
            target = b.u_rows[row0:rows, m.input_start + local[first] : m.input_start + local[last - 1] + 1]
            if m.conversion is None:
                target[:] = source
                continue
            # as Conversion.apply: the member's factors, then its offsets (if it has any)
            np.multiply(source, m.conversion.factors[local[first:last]], out=target)
            if m.conversion.offsets is not None:
                np.add(target, m.conversion.offsets[local[first:last]], out=target)


# -- bare FMI calls ----------------------------------------------------------------------------------
@dataclass(frozen=True, slots=True)
class BareMember:
    """One member's exchange as the bare calls of its slave (:class:`~orchestrator.slaves.HotCalls`).

    Attributes
    ----------
    index
        The member's position in the execution order.
    copy
        The sources copied into :attr:`inputs` before the sets; None: the sets read the outputs' memory.
    inputs
        The member's inputs (:attr:`Member.inputs`).
    conversion
        Their conversion (:attr:`Member.conversion`).
    calls
        The calls.
    """

    index: int
    copy: np.ndarray | slice | None
    inputs: np.ndarray
    conversion: Conversion | None
    calls: HotCalls


@dataclass(frozen=True, slots=True)
class BarePlan:
    """The bare calls of every member; ``direct``: the inputs are set straight from the outputs' memory
    (every connection a plain copy of consecutive outputs), their rows taken from the outputs' rows."""

    members: tuple[BareMember, ...]
    direct: bool


def _bare_member(m: Member, y: np.ndarray, direct: bool) -> BareMember | None:
    offer = getattr(m.slave, "hot_calls", None)
    source = y[m.sources] if direct and m.sources is not None else m.inputs
    calls = offer(source, m.outputs) if offer is not None else None
    if calls is None:
        return None
    if m.sources is None:
        calls = dataclasses.replace(calls, sets=())
    return BareMember(m.index, None if direct else m.sources, m.inputs, m.conversion, calls)


def bare_plan(plan: Plan) -> BarePlan | None:
    """The bare calls of the plan's members; None unless every slave offers them."""
    direct = all(
        m.sources is None or (isinstance(m.sources, slice) and m.conversion is None) for m in plan.members
    )
    members = tuple(_bare_member(m, plan.buffers.y, direct) for m in plan.members)
    if any(b is None for b in members):
        return None
    return BarePlan(members, direct)  # type: ignore[arg-type]  # no None left


class BareStepper:
    """The steps as :meth:`GenericStepper.sweep` makes them (Gauss-Seidel or Jacobi: the stages of the
    plan's order), each slave's calls made here.

    Recording every step of Gauss-Seidel, the outputs before step k are those after step k-1 and only
    the latter are kept in the loop (:func:`rows_from_outputs` fills in the rest when it ends).
    """

    def __init__(self, plan: Plan, bare: BarePlan) -> None:
        self.plan, self.bare = plan, bare
        self.stages = plan.order.stages(bare.members)  # type: ignore[arg-type]  # any sequence serves

    def steps(
        self,
        stop: StopToken,
        progress: ProgressCallback | None,
        progress_every: int,
        span: Span | None = None,
    ) -> StepOutcome:
        chain, span = chained(self.plan), _span(self.plan, span)
        initial = self.plan.buffers.y.copy()
        outcome = self._loop(stop, progress, progress_every, span)
        rows_from_outputs(self.plan, outcome.rows, initial if chain else None, self.bare.direct, span.rows)
        return outcome

    def _loop(
        self, stop: StopToken, progress: ProgressCallback | None, progress_every: int, span: Span
    ) -> StepOutcome:
        exp, b = self.plan.experiment, self.plan.buffers
        n, h, t0, every = exp.n_steps, exp.step, exp.start, exp.record_every
        y, u, y_before, y_after, u_rows = b.y, b.u, b.y_before, b.y_after, b.u_rows
        stages, direct, chain = self.stages, self.bare.direct, chained(self.plan)
        after = self.plan.order.records_after
        rows, k, index = span.rows, span.first, 0
        call, t = "setReal", t0
        try:
            for k in range(span.first, span.last):
                if stop.requested:
                    return StepOutcome(k, rows, stopped=True)
                t = t0 + k * h
                record = not k % every
                if record and not chain:
                    y_before[rows] = y
                for stage in stages:
                    for m in stage:
                        index, calls = m.index, m.calls
                        if m.copy is not None:
                            m.inputs[:] = y[m.copy]
                            if m.conversion is not None:
                                m.conversion.apply(m.inputs)
                        call = "setReal"
                        for function, args, name in calls.sets:
                            status = function(*args)
                            if status > _OK_OR_WARNING:
                                return self._failed(k, rows, index, call, t, calls.fail(name, status))
                        call = "doStep"
                        status = calls.do_step(calls.component, t, h, 1)
                        if status > _OK_OR_WARNING:
                            return self._failed(k, rows, index, call, t, calls.fail("fmi2DoStep", status))
                    call = "getReal"
                    for m in stage:
                        index, calls = m.index, m.calls
                        for function, args, name in calls.gets:
                            status = function(*args)
                            if status > _OK_OR_WARNING:
                                return self._failed(k, rows, index, call, t, calls.fail(name, status))
                        for out, where, view in calls.scatters:
                            out[where] = view
                if not _finite(y):
                    return self._failed(k, rows, 0, "getReal", t, None)
                if record:
                    if after:
                        y_after[rows] = y
                    if not direct:
                        u_rows[rows] = u
                    rows += 1
                if progress is not None and k % progress_every == 0:
                    progress(k, n, exp.time(k))
        except KeyboardInterrupt:  # a second Ctrl-C, in a slave or a progress call
            return StepOutcome(k, rows, stopped=True)
        except Exception as exc:
            return self._failed(k, rows, index, call, t, exc)
        return StepOutcome(span.last, rows)

    def _failed(
        self, k: int, rows: int, index: int, call: str, t: float, exc: BaseException | None
    ) -> StepOutcome:
        return StepOutcome(k, rows, failure=locate_failure(self.plan, index, call, t, exc))


# -- the compiled loop -------------------------------------------------------------------------------
KERNEL_FILE = Path(__file__).with_name("stepping.c")
_FLAGS = ("-shared", "-fPIC", "-O2", "-ffp-contract=off", "-std=c11")


class Op(ctypes.Structure):
    """One operation of a step (``sa_op`` in ``stepping.c``)."""

    _fields_ = (
        ("kind", ctypes.c_int),
        ("fn", ctypes.c_void_p),
        ("component", ctypes.c_void_p),
        ("vr", ctypes.c_void_p),
        ("n", ctypes.c_size_t),
        ("values", ctypes.c_void_p),
        ("pos", ctypes.c_void_p),
        ("factors", ctypes.c_void_p),
        ("offsets", ctypes.c_void_p),
    )


SET, DO_STEP, GET, INTS, COPY = 0, 1, 2, 3, 4


@dataclass(frozen=True, slots=True)
class OpSite:
    """Whose call an operation of the compiled loop is: the member, the call (``"setReal"``,
    ``"doStep"``, ``"getReal"``), the FMI function, and how its slave describes a failed status."""

    index: int
    call: str
    function: str
    fail: Callable[[str, int], BaseException]


@dataclass(frozen=True)
class CompiledPlan:
    """The compiled loop and its operations: ``ops`` a ctypes array of :class:`Op`, ``sites`` one per
    operation, ``keep`` the arrays the operations point into (alive as long as the plan)."""

    kernel: Any
    ops: Any
    sites: tuple[OpSite, ...]
    keep: tuple[np.ndarray, ...]


def _address(function: Any) -> int:
    """The address of the C function behind a ctypes function object."""
    return int(ctypes.cast(function, ctypes.c_void_p).value or 0)


def _values_op(kind: int, function: Any, args: tuple[Any, ...]) -> Op | None:
    """The operation of a bare ``fmi2Set<T>``/``fmi2Get<T>`` call; None unless it is a ctypes function
    called with ctypes arguments."""
    if not isinstance(function, ctypes._CFuncPtr) or len(args) != 4:
        return None
    component, vr, count, values = args
    if not isinstance(component, ctypes.c_void_p) or not isinstance(count, ctypes.c_size_t):
        return None
    address = values.value if isinstance(values, ctypes.c_void_p) else ctypes.addressof(values)
    return Op(kind, _address(function), component.value, ctypes.addressof(vr), count.value, address)


def _kept(keep: list[np.ndarray], array: np.ndarray, dtype: Any) -> int:
    """The address of ``array`` as a contiguous array of ``dtype``, kept alive in ``keep``."""
    kept = np.ascontiguousarray(array, dtype=dtype)
    keep.append(kept)
    return int(kept.ctypes.data)


_Ops = tuple[list["Op | None"], list[OpSite]]


def _member_ops(m: BareMember, y: np.ndarray, keep: list[np.ndarray]) -> tuple[_Ops, _Ops] | None:
    """The operations of one member: those up to its doStep (its inputs' copy when they do not read the
    outputs' memory, the sets, the doStep) and its gets; None unless the compiled loop can make them."""
    calls = m.calls
    ops: list[Op | None] = []
    sites: list[OpSite] = []
    if m.copy is not None:
        if m.inputs.dtype != np.float64 or not m.inputs.flags.c_contiguous:
            return None
        pos = _kept(keep, np.arange(y.size)[m.copy], np.int64)
        factors = offsets = None
        if m.conversion is not None:
            factors = _kept(keep, m.conversion.factors, np.float64)
            if m.conversion.offsets is not None:
                offsets = _kept(keep, m.conversion.offsets, np.float64)
        ops.append(Op(COPY, None, None, None, m.inputs.size, m.inputs.ctypes.data, pos, factors, offsets))
        sites.append(OpSite(m.index, "setReal", "", calls.fail))
    for function, args, name in calls.sets:
        ops.append(_values_op(SET, function, args))
        sites.append(OpSite(m.index, "setReal", name, calls.fail))
    if not isinstance(calls.do_step, ctypes._CFuncPtr) or not isinstance(calls.component, int):
        return None
    ops.append(Op(DO_STEP, _address(calls.do_step), calls.component))
    sites.append(OpSite(m.index, "doStep", "fmi2DoStep", calls.fail))
    get_ops: list[Op | None] = []
    get_sites: list[OpSite] = []
    for function, args, name in calls.gets:
        get_ops.append(_values_op(GET, function, args))
        get_sites.append(OpSite(m.index, "getReal", name, calls.fail))
    for out, positions, view in calls.scatters:
        if view.dtype != np.dtype(ctypes.c_int) or out.base is not y:
            return None
        first = (out.ctypes.data - y.ctypes.data) // out.itemsize
        pos = _kept(keep, first + np.arange(out.size)[positions], np.int64)
        get_ops.append(Op(INTS, None, None, None, view.size, view.ctypes.data, pos))
        get_sites.append(OpSite(m.index, "getReal", "", calls.fail))
    return (ops, sites), (get_ops, get_sites)


def compiled_plan(plan: Plan, bare: BarePlan) -> CompiledPlan | None:
    """The operations of the bare calls for the compiled loop, stage by stage of the plan's order (in a
    stage: each member's copy, sets and doStep, then every member's gets); None without the compiled
    loop, or unless every call is a ctypes function of an FMU binary."""
    kernel = load_kernel()
    if kernel is None:
        return None
    y = plan.buffers.y
    ops: list[Op | None] = []
    sites: list[OpSite] = []
    keep: list[np.ndarray] = []
    for stage in plan.order.stages(bare.members):  # type: ignore[arg-type]  # any sequence serves
        parts = [_member_ops(m, y, keep) for m in stage]
        if any(part is None for part in parts):
            return None
        for phase in (0, 1):
            for part in parts:
                ops += part[phase][0]  # type: ignore[index]  # no None left
                sites += part[phase][1]  # type: ignore[index]
    if any(op is None for op in ops):
        return None
    return CompiledPlan(kernel, (Op * len(ops))(*ops), tuple(sites), tuple(keep))


class CompiledStepper:
    """:class:`BareStepper`'s loop compiled, in chunks that end at each progress call and after at most
    :data:`CHUNK` steps: a stop request is acted on between two chunks."""

    def __init__(self, plan: Plan, compiled: CompiledPlan) -> None:
        self.plan, self.compiled = plan, compiled

    def steps(
        self,
        stop: StopToken,
        progress: ProgressCallback | None,
        progress_every: int,
        span: Span | None = None,
    ) -> StepOutcome:
        plan, exp, b, c = self.plan, self.plan.experiment, self.plan.buffers, self.compiled
        n, h, t0, every = exp.n_steps, exp.step, exp.start, exp.record_every
        chain, span = chained(plan), _span(plan, span)
        last = span.last
        initial = b.y.copy()
        rows, at = ctypes.c_longlong(span.rows), ctypes.c_longlong(span.first)
        failed_op, failed_status = ctypes.c_int(-1), ctypes.c_int(0)
        refs = [ctypes.addressof(x) for x in (rows, at, failed_op, failed_status)]
        y_after = b.y_after.ctypes.data if plan.order.records_after else None
        arrays = (b.y.ctypes.data, b.y.size, b.y_before.ctypes.data, y_after)
        k, outcome = span.first, None
        try:
            while k < last and outcome is None:
                if stop.requested:
                    outcome = StepOutcome(k, rows.value, stopped=True)
                    break
                due = -(-k // progress_every) * progress_every  # the next progress call, after step `due`
                end = min(last, due + 1, k + CHUNK)
                code = c.kernel(
                    ctypes.addressof(c.ops), len(c.ops), k, end, t0, h, every, chain, *arrays, *refs
                )
                if code:
                    k = at.value
                    outcome = StepOutcome(
                        k, rows.value, failure=self._failure(code, t0 + k * h, failed_op, failed_status)
                    )
                    break
                k = end
                if progress is not None and (k - 1) % progress_every == 0:
                    progress(k - 1, n, exp.time(k - 1))
        except KeyboardInterrupt:  # a second Ctrl-C: the steps up to the one reached were made
            outcome = StepOutcome(at.value, rows.value, stopped=True)
        outcome = outcome or StepOutcome(last, rows.value)
        rows_from_outputs(plan, outcome.rows, initial if chain else None, True, span.rows)
        return outcome

    def _failure(
        self, code: int, t: float, failed_op: ctypes.c_int, failed_status: ctypes.c_int
    ) -> StepFailure:
        """The failure the loop returned ``code`` for: 1 an operation's status, 2 a non-finite value."""
        if code == 1:
            site = self.compiled.sites[failed_op.value]
            exc = site.fail(site.function, failed_status.value)
            return locate_failure(self.plan, site.index, site.call, t, exc)
        return locate_failure(self.plan, 0, "getReal", t, None)


def choose_stepper(plan: Plan, generic: GenericStepper) -> Stepper:
    """The stepper of a run, chosen once after initialisation: the compiled loop if it can make the
    plan's calls, else the bare calls if every slave offers them (either order), else ``generic`` (any
    slave: model exchange, FMI 3.0, Python objects)."""
    bare = bare_plan(plan)
    if bare is None:
        return generic
    compiled = compiled_plan(plan, bare)
    return BareStepper(plan, bare) if compiled is None else CompiledStepper(plan, compiled)


def kernel_source() -> str:
    """The compiled loop's C source (``stepping.c``)."""
    return KERNEL_FILE.read_text(encoding="ascii")


def kernel_path() -> Path:
    """Where the compiled loop of this source version and platform lives (the user's cache folder)."""
    key = " ".join((kernel_source(), *_FLAGS, sys.platform, platform.machine()))  # a shared home: one each
    digest = hashlib.sha256(key.encode()).hexdigest()[:16]
    try:
        import platformdirs

        folder = Path(platformdirs.user_cache_path("softarm")) / "master"
    except ImportError:  # pragma: no cover - platformdirs is a dependency
        folder = Path(tempfile.gettempdir()) / f"softarm-master-{os.getuid()}"
    return folder / f"steps-{digest}.so"


@functools.lru_cache(maxsize=1)
def load_kernel() -> ctypes._CFuncPtr | None:  # type: ignore[name-defined]
    """The compiled loop ``softarm_master_steps`` (compiled first if needed), or None without a C
    compiler or when compiling or loading fails (the master then steps in Python)."""
    try:
        path = kernel_path()
    except OSError:  # the source is missing (a broken install): step in Python
        return None
    if not path.is_file():
        compiler = c_compiler()
        if compiler is None:
            return None
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            source = path.with_name(f".{path.stem}.{os.getpid()}.c")
            tmp = path.with_name(f".{path.stem}.{os.getpid()}.so")
            source.write_text(kernel_source(), encoding="ascii")  # the source the digest was made of
            subprocess.run(
                [compiler, *_FLAGS, "-o", str(tmp), str(source)], check=True, capture_output=True, timeout=120
            )
            os.replace(tmp, path)  # atomic: processes compiling at once never load half a file
            source.unlink(missing_ok=True)
        except (OSError, subprocess.SubprocessError):
            return None
    try:
        library = ctypes.CDLL(str(path))
    except OSError:
        return None
    function = library.softarm_master_steps
    function.restype = ctypes.c_int
    c_ll, c_p = ctypes.c_longlong, ctypes.c_void_p
    function.argtypes = (
        c_p,  # ops
        ctypes.c_int,  # n_ops
        c_ll,  # k0
        c_ll,  # k1
        ctypes.c_double,  # t0
        ctypes.c_double,  # h
        c_ll,  # every
        ctypes.c_int,  # chain
        c_p,  # y
        c_ll,  # ny
        c_p,  # y_before
        c_p,  # y_after
        c_p,  # rows
        c_p,  # at
        c_p,  # failed_op
        c_p,  # failed_status
    )
    return function

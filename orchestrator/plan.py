"""A run as data: the frozen plan the master's steppers follow, built once from the system and its wiring.

The plan names everything a communication step touches: per instance in execution order a
:class:`Member` (its slave, its inputs and outputs as views into the run's two exchange arrays, where
its inputs come from, their unit conversion, whether it is recorded before or after its step), the
:class:`Recording` (which array and position each recorded column is taken from) and the
:class:`Buffers` the values live in. The two algorithms are two :class:`Order` s over the same plan:
they differ only in how a step visits the members and what a row keeps (see
:mod:`orchestrator.master` for the semantics).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from .slaves import Slave
from .system import Experiment, System
from .wiring import Wiring, feeds_through, has_feedthrough

__all__ = [
    "ORDERS",
    "Buffers",
    "ColumnGroup",
    "Conversion",
    "GaussSeidel",
    "Jacobi",
    "Member",
    "Order",
    "OutputSlot",
    "Plan",
    "Recording",
    "build_plan",
    "exit_order",
    "recorded_steps",
]


@dataclass(frozen=True, slots=True)
class Conversion:
    """The unit conversions and transformations of one instance's inputs: ``u = factor * y + offset``.

    Attributes
    ----------
    factors
        One factor per input (1.0 for a plain copy).
    offsets
        One offset per input, in the input's unit; None when all are 0 (the usual case).
    """

    factors: np.ndarray
    offsets: np.ndarray | None

    def apply(self, u: np.ndarray) -> None:
        """Convert ``u`` in place. An identity entry in a converted group computes ``x * 1.0 (+ 0.0)``,
        which is ``x`` for every finite x."""
        np.multiply(u, self.factors, out=u)
        if self.offsets is not None:
            np.add(u, self.offsets, out=u)


@dataclass(frozen=True, slots=True)
class Member:
    """One instance of the run, at its place in the execution order.

    Attributes
    ----------
    index
        Its position in the execution order.
    name
        Its instance name.
    slave
        The slave that runs it (bound to :attr:`input_names` and :attr:`output_names`).
    parameters
        The parameter values given to its ``setup``.
    input_names, output_names
        The FMU's names of its connected inputs and of the outputs the run reads.
    inputs
        Its connected inputs' values: a view into :attr:`Buffers.u`, in :attr:`input_names` order.
    input_start
        The position of its first input in :attr:`Buffers.u`.
    sources
        Where in :attr:`Buffers.y` its inputs' sources are (a slice when consecutive); None without
        connected inputs.
    outputs
        The outputs it reads: a view into :attr:`Buffers.y`, in :attr:`output_names` order.
    conversion
        How its inputs are converted from their sources; None when all are plain copies.
    feedthrough
        Some output depends directly on its inputs (it leaves initialisation after those without).
    after
        Recorded after its step (Gauss-Seidel: its outputs feed an instance later in the order).
    final_step
        Stepped once more for the final row (``experiment.final_row = "step"``).
    """

    index: int
    name: str
    slave: Slave
    parameters: Mapping[str, Any]
    input_names: tuple[str, ...]
    output_names: tuple[str, ...]
    inputs: np.ndarray
    input_start: int
    sources: np.ndarray | slice | None
    outputs: np.ndarray
    conversion: Conversion | None
    feedthrough: bool
    after: bool
    final_step: bool

    def copy_inputs(self, y: np.ndarray) -> None:
        """Set :attr:`inputs` from their sources' values in ``y``, converted."""
        if self.sources is not None:
            self.inputs[:] = y[self.sources]
            if self.conversion is not None:
                self.conversion.apply(self.inputs)


@dataclass(frozen=True, slots=True)
class OutputSlot:
    """Whose output a position of :attr:`Buffers.y` holds: the member's index and the FMU's name."""

    member: int
    name: str


@dataclass(frozen=True, slots=True)
class ColumnGroup:
    """Recorded columns taken from one snapshot array of :class:`Buffers`.

    Attributes
    ----------
    source
        ``"before"`` (:attr:`Buffers.y_before`), ``"after"`` (:attr:`Buffers.y_after`) or ``"input"``
        (:attr:`Buffers.u_rows`).
    columns
        The columns of the results table.
    positions
        Per column, the position in that array's rows.
    """

    source: str
    columns: np.ndarray
    positions: np.ndarray


@dataclass(frozen=True, slots=True)
class Recording:
    """What the results table holds: its columns and units, the recorded steps and where each column
    comes from."""

    columns: tuple[str, ...]
    units: tuple[str, ...]
    steps: np.ndarray
    groups: tuple[ColumnGroup, ...]


@dataclass(frozen=True, slots=True)
class Buffers:
    """The run's values (the arrays are written; the record is not).

    Attributes
    ----------
    y
        Every output the run reads, instance by instance in execution order.
    u
        Every connected input, likewise.
    y_before, y_after
        Per recorded row, ``y`` before and (Gauss-Seidel; else no columns) after the steps.
    u_rows
        Per recorded row, the inputs applied.
    chained
        ``y_before[r + 1]`` is ``y_after[r]``, the same memory: every step is recorded (Gauss-Seidel,
        ``record_every = 1``), so the outputs before a step are those after the step before and are
        kept once.
    """

    y: np.ndarray
    u: np.ndarray
    y_before: np.ndarray
    y_after: np.ndarray
    u_rows: np.ndarray
    chained: bool = False


class Order:
    """How one communication step visits the plan's members: the algorithm, as small overrides.

    A step goes through :meth:`stages` one after the other; in a stage every member's inputs are set
    from the outputs as they are, then each member is set and stepped, then its outputs are read.
    """

    #: the ``experiment.algorithm`` it implements
    name: ClassVar[str]
    #: a row keeps the outputs after the step too (for the :attr:`Member.after` members)
    records_after: ClassVar[bool]

    def stages(self, members: Sequence[Member]) -> tuple[tuple[Member, ...], ...]:
        """The members grouped into the stages of one step."""
        raise NotImplementedError

    def after_step(self, position: int, consumers: Sequence[int], feedthrough: bool) -> bool:
        """Whether the member at ``position`` is recorded after its step (``consumers``: the positions
        of the members its outputs feed)."""
        raise NotImplementedError

    def sees_after_step(self, source: int, target: int) -> bool:
        """Whether the member at ``target`` sets its inputs from the outputs of the member at ``source``
        as they are after that member's step of the same communication point (else: before it)."""
        raise NotImplementedError


class GaussSeidel(Order):
    """One member after the other, each seeing the outputs its predecessors computed in this step."""

    name = "gauss-seidel"
    records_after = True

    def stages(self, members: Sequence[Member]) -> tuple[tuple[Member, ...], ...]:
        return tuple((m,) for m in members)

    def after_step(self, position: int, consumers: Sequence[int], feedthrough: bool) -> bool:
        # outputs consumed by a member later in the order, or by none but depending on the inputs
        return any(c > position for c in consumers) or (not consumers and feedthrough)

    def sees_after_step(self, source: int, target: int) -> bool:
        return source < target


class Jacobi(Order):
    """All members at once, from the outputs of the previous step (a one-step delay on every connection)."""

    name = "jacobi"
    records_after = False

    def stages(self, members: Sequence[Member]) -> tuple[tuple[Member, ...], ...]:
        return (tuple(members),)

    def after_step(self, position: int, consumers: Sequence[int], feedthrough: bool) -> bool:
        return False

    def sees_after_step(self, source: int, target: int) -> bool:
        return False


#: the orders by ``experiment.algorithm``
ORDERS: Mapping[str, type[Order]] = {GaussSeidel.name: GaussSeidel, Jacobi.name: Jacobi}


@dataclass(frozen=True, slots=True)
class Plan:
    """Everything a run's steppers need, built once by :func:`build_plan`.

    Attributes
    ----------
    experiment
        The time grid, recording and final-row choice.
    order
        The algorithm.
    members
        The instances in execution order.
    slots
        Per position of :attr:`Buffers.y`, whose output it is.
    buffers
        The values.
    recording
        The results table's layout.
    conversions
        The connections that convert (for the results): input, unit, source, its unit, factor, offset.
    warnings
        The wiring's warnings, as the results list them.
    leaving
        The members' indices in the order they leave initialisation mode (:func:`exit_order`); empty:
        those without direct feedthrough first, then in execution order.
    """

    experiment: Experiment
    order: Order
    members: tuple[Member, ...]
    slots: tuple[OutputSlot, ...]
    buffers: Buffers
    recording: Recording
    conversions: tuple[dict[str, Any], ...]
    warnings: tuple[str, ...]
    leaving: tuple[int, ...] = ()

    def exit_members(self) -> tuple[Member, ...]:
        """The members in the order they leave initialisation mode (see :attr:`leaving`)."""
        if self.leaving:
            return tuple(self.members[i] for i in self.leaving)
        return tuple(sorted(self.members, key=lambda m: m.feedthrough))  # stable: keeps the order


def recorded_steps(n: int, every: int) -> np.ndarray:
    """The recorded step indices k = 0, every, 2 every, ... and always N (an array, never a set of all k)."""
    ks = np.arange(0, n + 1, every, dtype=np.int64)
    return ks if ks[-1] == n else np.append(ks, np.int64(n))


def _as_slice(index: np.ndarray) -> np.ndarray | slice:
    """``index`` as the slice it spans if its entries are consecutive and ascending (``y[a:b]`` copies
    faster than ``y[index]``), else unchanged."""
    if index.size and np.array_equal(index, np.arange(index[0], index[0] + index.size)):
        return slice(int(index[0]), int(index[0]) + index.size)
    return index


def _conversion(maps: Sequence[tuple[float, float]]) -> Conversion | None:
    """The conversion of one instance's inputs from their ``(factor, offset)``; None when all are plain
    copies, so that the hot path pays nothing for them."""
    if not any(f != 1.0 or o != 0.0 for f, o in maps):
        return None
    offsets = np.array([o for _, o in maps]) if any(o for _, o in maps) else None
    return Conversion(np.array([f for f, _ in maps]), offsets)


@dataclass(frozen=True)
class _Layout:
    """Per instance in execution order, its connected inputs, the outputs read and the inputs'
    ``(factor, offset)``; the position of each in the exchange arrays, and each input's source."""

    inputs: tuple[tuple[str, ...], ...]
    reads: tuple[tuple[str, ...], ...]
    maps: tuple[tuple[tuple[float, float], ...], ...]
    y_at: Mapping[tuple[str, str], int]
    u_at: Mapping[tuple[str, str], int]
    src_of: Mapping[tuple[str, str], Any]


def _layout(wiring: Wiring) -> _Layout:
    """The read outputs are those connected and those recorded (an unconnected input is recorded from
    its slave's outputs as it reports them); each instance's values are consecutive, in execution order."""
    names = wiring.order
    pos = {n: i for i, n in enumerate(names)}
    src_of = {(d.instance, d.fmu_name): s for s, d in wiring.connections}
    inputs: list[list[str]] = [[] for _ in names]
    reads: list[list[str]] = [[] for _ in names]
    maps: list[list[tuple[float, float]]] = [[] for _ in names]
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
    for i, n in enumerate(names):
        y_at.update({(n, v): len(y_at) + j for j, v in enumerate(reads[i])})
        u_at.update({(n, v): len(u_at) + j for j, v in enumerate(inputs[i])})
    return _Layout(
        tuple(map(tuple, inputs)), tuple(map(tuple, reads)), tuple(map(tuple, maps)), y_at, u_at, src_of
    )


def _after(order: Order, wiring: Wiring, feedthrough: Sequence[bool]) -> list[bool]:
    """Per instance in execution order, whether it is recorded after its step."""
    pos = {n: i for i, n in enumerate(wiring.order)}
    consumers: dict[str, list[int]] = {n: [] for n in wiring.order}
    for s, d in wiring.connections:
        consumers[s.instance].append(pos[d.instance])
    return [order.after_step(i, consumers[n], feedthrough[i]) for i, n in enumerate(wiring.order)]


def exit_order(wiring: Wiring, slaves: Mapping[str, Slave]) -> tuple[int, ...]:
    """The order in which the instances (by position in the execution order) leave initialisation mode.

    An instance leaves after the instances whose outputs it reads where those outputs do not depend
    directly on their instance's inputs: such a value is final once its instance has left (e.g. a
    plant's joint state, even when another of its outputs depends on the pressures). Where that leaves
    a choice, and to break a cycle, instances without direct feedthrough come first, then the
    execution order; a system with only all-or-nothing feedthrough thus keeps that rule.
    """
    names = wiring.order
    pos = {n: i for i, n in enumerate(names)}
    feedthrough = [has_feedthrough(slaves[n]) for n in names]
    needs: list[set[int]] = [set() for _ in names]
    for src, dst in wiring.connections:
        if src.instance != dst.instance and not feeds_through(src, slaves[src.instance]):
            needs[pos[dst.instance]].add(pos[src.instance])
    left: list[int] = []
    remaining = list(range(len(names)))
    while remaining:
        ready = [i for i in remaining if needs[i] <= set(left)]
        pick = min(ready or remaining, key=lambda i: (feedthrough[i], i))
        left.append(pick)
        remaining.remove(pick)
    return tuple(left)


def _conversions(wiring: Wiring) -> tuple[dict[str, Any], ...]:
    """The connections that convert, as the results list them."""
    return tuple(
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


def _recording(wiring: Wiring, after: Sequence[bool], lay: _Layout) -> tuple[ColumnGroup, ...]:
    """Per snapshot array, the recorded columns it gives and their positions in it."""
    pos = {n: i for i, n in enumerate(wiring.order)}
    inputs = {(d.instance, d.fmu_name) for _, d in wiring.connections}
    cols: dict[str, list[int]] = {"before": [], "after": [], "input": []}
    idx: dict[str, list[int]] = {"before": [], "after": [], "input": []}
    for c, p in enumerate(wiring.record, start=1):
        key = (p.instance, p.fmu_name)
        group = "input" if key in inputs else "after" if after[pos[p.instance]] else "before"
        cols[group].append(c)
        idx[group].append(lay.u_at[key] if group == "input" else lay.y_at[key])
    return tuple(
        ColumnGroup(g, np.array(cols[g], dtype=np.intp), np.array(idx[g], dtype=np.intp)) for g in cols
    )


def build_plan(system: System, wiring: Wiring, slaves: Mapping[str, Slave], first_step: int = 0) -> Plan:
    """The plan of a run of ``system`` wired as ``wiring``; binds each slave to its inputs and outputs.

    ``first_step``: the run goes on from step k = ``first_step`` (a run continued from a snapshot,
    :mod:`orchestrator.snapshot`): only the rows from there on are recorded, on the same grid.

    Call :func:`orchestrator.master.check_size` first: this allocates the recorded rows.
    """
    exp = system.experiment
    order = ORDERS[exp.algorithm]()
    names = wiring.order
    lay = _layout(wiring)
    starts = [slaves[n].variables[v].start for n, v in lay.y_at]
    y = np.array([float(v) if isinstance(v, int | float) else 0.0 for v in starts])
    u = np.zeros(len(lay.u_at))
    feedthrough = [has_feedthrough(slaves[n]) for n in names]
    after = _after(order, wiring, feedthrough)
    members = []
    for i, n in enumerate(names):
        ins, reads = lay.inputs[i], lay.reads[i]
        y0 = lay.y_at[(n, reads[0])] if reads else 0
        u0 = lay.u_at[(n, ins[0])] if ins else 0
        sources = [lay.src_of[(n, v)] for v in ins]
        positions = np.array([lay.y_at[(s.instance, s.fmu_name)] for s in sources], dtype=np.intp)
        slaves[n].bind(ins, reads)
        members.append(
            Member(
                index=i,
                name=n,
                slave=slaves[n],
                parameters=dict(wiring.parameters[n]),
                input_names=ins,
                output_names=reads,
                inputs=u[u0 : u0 + len(ins)],
                input_start=u0,
                sources=_as_slice(positions) if ins else None,
                outputs=y[y0 : y0 + len(reads)],
                conversion=_conversion(lay.maps[i]),
                feedthrough=feedthrough[i],
                after=after[i],
                final_step=after[i] and exp.final_row == "step",
            )
        )
    steps = recorded_steps(exp.n_steps, exp.record_every)
    if first_step:
        steps = steps[steps >= first_step]
    rows = len(steps)
    chained = order.records_after and exp.record_every == 1
    if chained:  # one array: the outputs after step k are those before step k + 1
        snapshots = np.zeros((rows + 1, y.size))
        y_before, y_after = snapshots[:-1], snapshots[1:]
    else:
        y_before = np.zeros((rows, y.size))
        y_after = np.zeros((rows, y.size if order.records_after else 0))
    buffers = Buffers(
        y=y, u=u, y_before=y_before, y_after=y_after, u_rows=np.zeros((rows, u.size)), chained=chained
    )
    recording = Recording(
        columns=("time", *(p.ref for p in wiring.record)),
        units=("s", *(p.variable.unit for p in wiring.record)),
        steps=steps,
        groups=_recording(wiring, after, lay),
    )
    slots = tuple(OutputSlot(i, v) for i, reads in enumerate(lay.reads) for v in reads)
    warnings = tuple(f"[WARNING] wiring: {w}" for w in wiring.warnings)
    return Plan(
        exp,
        order,
        tuple(members),
        slots,
        buffers,
        recording,
        _conversions(wiring),
        warnings,
        exit_order(wiring, slaves),
    )

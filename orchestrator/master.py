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
during initialisation (see :meth:`orchestrator.stepping.GenericStepper.initialize`).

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
The run is data plus strategies: :func:`orchestrator.plan.build_plan` makes the frozen plan of the run
once (the members in order, where each input comes from, the conversions, the recording), the
algorithm is one of two orders over it, and one stepper (:mod:`orchestrator.stepping`), chosen once
after initialisation, makes the steps: the generic one through the slaves' calls (any slave, the
final row), one making the bare FMI calls itself (either algorithm with FMUs,
:meth:`FMUSlave.hot_calls`), or the same loop compiled where the FMU binaries are loaded through
ctypes and a C compiler is at hand (conversions, any number of instances and recorded subsets
included), which runs up to :data:`CHUNK` steps per call and polls the stop request between two such
calls. Each step's calls are the same, and the results are the same bit for
bit. A stepper returns how the steps ended as a value; this module turns it into the results and
their error.

A component whose FMU runs as model exchange (``interface = "model-exchange"``, or an FMU that has
nothing else) is a :class:`~orchestrator.model_exchange.ModelExchange` slave of its FMI version
(``ModelExchangeSlave`` for FMI 2.0, ``FMI3ModelExchangeSlave`` for FMI 3.0): the master integrates its
states over each step with the component's solver. It offers no bare calls, so a run with one is
stepped by the generic stepper; everything else above holds for it unchanged.
"""

from __future__ import annotations

import contextlib
import math
import time as _time
from collections.abc import Iterable, Mapping, Sequence

import numpy as np

from .errors import (
    SimulationError,
    SimulationInterruptedError,
    SystemDescriptionError,
    describe,
)
from .model_exchange import make_slave
from .plan import Plan, build_plan, recorded_steps
from .pool import SlavePool
from .results import Results
from .slaves import Slave
from .snapshot import (
    ComponentState,
    Snapshot,
    SnapshotError,
    check_snapshot,
    fmu_sha256,
    snapshot_steps,
    why_not_serializable,
)
from .stepping import CHUNK, GenericStepper, ProgressCallback, Span, StepFailure, StepOutcome, choose_stepper
from .stopping import StopToken, deferred_interrupt
from .system import System, Value, system_to_dict
from .wiring import Wiring, resolve

__all__ = [
    "CHUNK",
    "MAX_ROW_BYTES",
    "MAX_STEPS",
    "ProgressCallback",
    "check_size",
    "create_slaves",
    "execute",
    "recorded_steps",
    "simulate",
]

#: the largest run the master starts: communication steps, and memory for the recorded rows [bytes]
MAX_STEPS = 10**9
MAX_ROW_BYTES = 2 << 30

_LOG_LINES = 10  # FMU log messages attached to an error
_REPORTED_STATUSES = frozenset({"WARNING", "ERROR", "FATAL", "DISCARD"})  # kept in Results.messages


def create_slaves(
    system: System,
    given: Mapping[str, Slave] | None = None,
    *,
    validate: bool = True,
    pool: SlavePool | None = None,
) -> dict[str, Slave]:
    """One slave per component: those in ``given``, else one from the component's FMU
    (:func:`~orchestrator.model_exchange.make_slave`): the model-exchange slave of its FMI version
    (:class:`~orchestrator.model_exchange.ModelExchange`) for a component that runs as model
    exchange (:func:`~orchestrator.model_exchange.run_as`), else the co-simulation slave of its FMI
    version (:func:`~orchestrator.loader.fmu_slave`: :class:`FMUSlave` for FMI 2.0,
    :class:`~orchestrator.fmi3.FMI3Slave` for FMI 3.0); taken from ``pool`` when given (a kept
    instance, reset, where it has one)."""
    given = dict(given or {})
    slaves: dict[str, Slave] = {}
    taken: list[Slave] = []
    try:
        for comp in system.components:
            if comp.name in given:
                slaves[comp.name] = given.pop(comp.name)
            elif comp.fmu is None:
                raise SystemDescriptionError(
                    f"components.{comp.name}.fmu is required (no slave object was given)"
                )
            elif pool is not None:
                slaves[comp.name] = pool.take(comp, validate=validate)
                taken.append(slaves[comp.name])
            else:
                slaves[comp.name] = make_slave(comp, validate=validate)
        if given:
            raise SystemDescriptionError(f"slaves given for unknown instances: {', '.join(sorted(given))}")
    except BaseException:
        _give_back(pool, taken)
        raise
    return slaves


def _give_back(pool: SlavePool | None, slaves: Iterable[Slave]) -> None:
    """Those of ``slaves`` taken from ``pool`` for a run that never set them up: back, freed."""
    for slave in slaves if pool is not None else ():
        pool.give_back(slave, keep=False)  # type: ignore[union-attr]  # not None here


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
    pool: SlavePool | None = None,
    snapshot_at: Sequence[float] = (),
    resume: Snapshot | None = None,
    resume_inputs: Mapping[str, Mapping[str, Value]] | None = None,
    initial_states: Mapping[str, bytes] | None = None,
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
    pool
        Where the components' slaves come from and go back to after the run
        (:class:`~orchestrator.pool.SlavePool`: FMU instances kept between the runs of a process and
        reset between them); None: each run makes and frees its own.
    snapshot_at
        Communication points [s] at which the run takes a snapshot (:mod:`orchestrator.snapshot`),
        listed in the results' ``snapshots``; the run itself is the same bit for bit.
    resume
        A snapshot of this system to go on from: the run is set up, every FMU is put back in the
        snapshot's state, and the steps go on from its time. The table starts with the rows the
        snapshot's run recorded before its time (the columns this run records, taken by name), then
        the rows stepped from its time on: bit for bit the uninterrupted run's whole table
        (``Results.rows_copied`` counts the rows taken from the snapshot). ``system`` may differ from
        the snapshot's only in what FMI allows after initialisation
        (:func:`~orchestrator.snapshot.check_snapshot`), and record no column the snapshot's run did
        not record.
    resume_inputs
        ``{instance: {FMU input name: value}}``: inputs no connection drives (held inputs, e.g.
        references) set once the snapshot's state is restored
        (:func:`~orchestrator.snapshot.held_input_overrides`).
    initial_states
        ``{instance: serialized FMU state}``: those instances are put in that state once every
        instance has left initialisation (a state file of another host, e.g. fmusim's
        ``--final-fmu-state-file``, of the same FMU), their outputs read again and every input set from
        them; then the steps start at ``experiment.start``.

    Raises
    ------
    SnapshotError
        Before anything runs: a snapshot time off the grid, a slave whose state cannot be saved, or a
        ``resume`` snapshot that does not fit ``system``.
    SystemDescriptionError, FMULoadError, WiringError
        Before anything runs.
    SimulationError
        The run stopped early (``raise_on_error``); ``SimulationInterruptedError`` for Ctrl-C.
    """
    cuts = snapshot_steps(system.experiment, snapshot_at) if len(snapshot_at) else ()
    changes = check_snapshot(resume, system) if resume is not None else {}
    for name, values in (resume_inputs or {}).items():
        changes[name] = {**changes.get(name, {}), **values}
    if resume is not None:
        cuts = tuple(k for k in cuts if k > resume.step)
    if initial_states and resume is not None:
        raise SnapshotError("a run goes on from a snapshot or starts from FMU states, not both")
    unknown = sorted(set(initial_states or {}) - set(system.names))
    if unknown:
        raise SnapshotError(f"initial FMU states for unknown instances: {', '.join(unknown)}")
    all_slaves = create_slaves(system, slaves, validate=validate, pool=pool)
    try:
        wiring = resolve(system, all_slaves)
        check_size(system, wiring)  # before any buffer is allocated
        saving = None
        if cuts or resume is not None or initial_states:
            saving = _Saving(system, all_slaves, cuts, resume, changes, initial_states)
        plan = build_plan(system, wiring, all_slaves, resume.step if resume is not None else 0)
        if resume is not None:
            _check_fit(plan, resume)
            saving.before = _rows_before(plan, resume)  # type: ignore[union-attr]  # set with resume
    except BaseException:
        _give_back(pool, all_slaves.values())
        raise
    result = execute(plan, progress, max(1, int(progress_every)), stop, pool, saving)
    if result.error is not None and raise_on_error:
        raise result.error
    return result


def execute(
    plan: Plan,
    progress: ProgressCallback | None,
    progress_every: int,
    stop: StopToken | None = None,
    pool: SlavePool | None = None,
    saving: _Saving | None = None,
) -> Results:
    """Run ``plan``: initialise, step, make the final row, free the slaves (or give them back to
    ``pool``); the results (see :func:`simulate` for the arguments, ``progress_every`` >= 1;
    ``saving``: the snapshots to take and the one to go on from)."""
    exp = plan.experiment
    started: list[Slave] = []
    outcome: StepOutcome | None = None
    error: SimulationError | None = None
    wall = _time.perf_counter()
    with deferred_interrupt(stop) as token:  # over teardown too: Ctrl-C there must not hit an FMU
        try:
            outcome = _steps(plan, started, token, progress, progress_every, saving)
        except KeyboardInterrupt:  # a second Ctrl-C between the loops (while the stepper is chosen)
            outcome = StepOutcome(0, 0, stopped=True)
        finally:
            wall = _time.perf_counter() - wall
            error = _error(plan, outcome, token) if outcome is not None else None
            teardown_error, back = _teardown(started, error is None or error.interrupted, pool, error is None)
            error = error or teardown_error
            # read before a slave goes back to the pool, where the next run's reset clears its log
            messages = (*plan.warnings, *(line for m in plan.members for line in _warnings(m.slave)))
            for slave, keep in back:
                pool.give_back(slave, keep=keep)  # type: ignore[union-attr]  # back is empty without
            # taken from the pool, never set up (an earlier one failed to)
            _give_back(pool, (m.slave for m in plan.members if all(m.slave is not s for s in started)))
    status = "ok" if error is None else error.status
    rec = plan.recording
    data = _table(plan, outcome.rows)
    before = saving.before if saving is not None else None
    if before is not None:  # a continued run: the rows before the snapshot's time, then its own
        data = np.concatenate((before, data))
    result = Results(
        rec.columns,
        rec.units,
        data,
        status,
        error,
        exp.time(outcome.k),
        wall,
        messages,
        plan.conversions,
        tuple(saving.taken) if saving is not None else (),
        len(before) if before is not None else 0,
    )
    if error is not None:
        error.result = result
    return result


def _steps(
    plan: Plan,
    started: list[Slave],
    stop: StopToken,
    progress: ProgressCallback | None,
    progress_every: int,
    saving: _Saving | None = None,
) -> StepOutcome:
    """Initialise, make steps 0 ... N-1 with the stepper chosen for the plan, then the final row.

    With ``saving``: the FMUs are put back in the state of the snapshot to go on from (the steps
    start there), and the steps are cut at each snapshot step K (made up to K, the snapshot taken,
    then on from K with the same stepper: the same calls as without the cut)."""
    generic = GenericStepper(plan)
    outcome = generic.initialize(started)
    n = plan.experiment.n_steps
    if outcome.completed and saving is not None and saving.resume is not None:
        outcome = saving.restore(plan)
    elif outcome.completed and saving is not None and saving.seeds:
        outcome = saving.seed(plan)
    if outcome.completed:
        stepper = choose_stepper(plan, generic)
        cuts = saving.cuts if saving is not None else ()
        for last in (*cuts, n):
            outcome = stepper.steps(stop, progress, progress_every, Span(outcome.k, last, outcome.rows))
            if not outcome.completed or last == n:
                break
            outcome = saving.take(plan, outcome)  # type: ignore[union-attr]  # cuts: saving is set
            if not outcome.completed:
                break
    if outcome.completed:
        outcome = generic.final_row(outcome.rows, stop, progress)
    return outcome


class _Saving:
    """The snapshots a run takes and the one it goes on from (:func:`simulate`'s ``snapshot_at`` and
    ``resume``), with what they need of the system: each FMU's identity, read once before the run."""

    def __init__(
        self,
        system: System,
        slaves: Mapping[str, Slave],
        cuts: tuple[int, ...],
        resume: Snapshot | None,
        changes: Mapping[str, Mapping[str, Value]],
        seeds: Mapping[str, bytes] | None = None,
    ) -> None:
        from .interface import fmu_interface

        self.cuts, self.resume, self.changes = cuts, resume, changes
        self.seeds = dict(seeds or {})
        self.system = system_to_dict(system)
        self.taken: list[Snapshot] = []
        self.identity: dict[str, tuple[str, str, str, str]] = {}
        for comp in system.components:
            slave = slaves[comp.name]
            if not hasattr(slave, "serialize_state"):
                raise SnapshotError(
                    f"{comp.name}: its state cannot be saved in a snapshot (not an FMU; snapshots take "
                    "FMUs that can serialize their state)"
                )
            interface = fmu_interface(comp.fmu)  # type: ignore[arg-type]  # an FMU slave has its file
            # a model-exchange slave's own state (its integrator's) goes in the snapshot's host record
            kind = "model-exchange" if getattr(slave, "kind", None) == "model-exchange" else "co-simulation"
            why = why_not_serializable(comp.fmu, interface, kind)  # type: ignore[arg-type]
            if why is not None:
                raise SnapshotError(f"{comp.name}: {why}")
            self.identity[comp.name] = (
                str(comp.fmu),
                interface.fmi_version,
                interface.guid,
                fmu_sha256(comp.fmu),  # type: ignore[arg-type]
            )
        #: rows recorded before this run's first step (the continued run's rows follow the snapshot's)
        self.row_offset = resume.rows if resume is not None else 0
        #: those rows, in this run's columns (:func:`_rows_before`; set once the plan is made)
        self.before: np.ndarray | None = None

    def take(self, plan: Plan, outcome: StepOutcome) -> StepOutcome:
        """The snapshot at step ``outcome.k`` (the steps before it made); ``outcome``, or the failure of
        an FMU that could not serialize its state."""
        from .provenance import softarm_version

        k = outcome.k
        states = []
        for m in plan.members:
            try:
                state = m.slave.serialize_state()  # type: ignore[attr-defined]  # checked in __init__
                record = getattr(m.slave, "host_record", None)
                host = record() if record is not None else {}
                states.append(ComponentState(m.name, *self.identity[m.name], state, host))
            except Exception as exc:
                failure = StepFailure(m.index, "serializeFMUstate", plan.experiment.time(k), describe(exc))
                return StepOutcome(k, outcome.rows, failure=failure)
        b = plan.buffers
        table = _table(plan, outcome.rows)
        if self.before is not None:  # a continued run's snapshot holds the rows before its own too
            table = np.concatenate((self.before, table))
        self.taken.append(
            Snapshot(
                time=plan.experiment.time(k),
                step=k,
                rows=self.row_offset + outcome.rows,
                system=self.system,
                version=softarm_version(),
                components=tuple(states),
                outputs=tuple(b.y.tolist()),
                inputs=tuple(b.u.tolist()),
                conversions=plan.conversions,
                output_names=_output_names(plan),
                input_names=_input_names(plan),
                columns=plan.recording.columns,
                table=table,
            )
        )
        return outcome

    def restore(self, plan: Plan) -> StepOutcome:
        """Every FMU back in the state of :attr:`resume`, the changes set, the master's values as they
        were; the outcome of the steps before the snapshot's (or the failure of a call)."""
        snap = self.resume
        k = snap.step  # type: ignore[union-attr]  # restore is called with a snapshot to go on from
        t = plan.experiment.time(k)
        for m in plan.members:
            call = "setFMUstate"
            try:
                saved = snap.component(m.name)  # type: ignore[union-attr]
                m.slave.restore_state(saved.state)  # type: ignore[attr-defined]
                if saved.host:
                    m.slave.restore_host_record(saved.host)  # type: ignore[attr-defined]
                call = "set (after the snapshot)"
                m.slave.set_values(self.changes.get(m.name, {}))  # type: ignore[attr-defined]
            except Exception as exc:
                return StepOutcome(k, 0, failure=StepFailure(m.index, call, t, describe(exc)))
        outputs = dict(zip(snap.output_names, snap.outputs, strict=True))  # type: ignore[union-attr]
        inputs = dict(zip(snap.input_names, snap.inputs, strict=True))  # type: ignore[union-attr]
        plan.buffers.y[:] = [outputs[name] for name in _output_names(plan)]
        plan.buffers.u[:] = [inputs[name] for name in _input_names(plan)]
        return StepOutcome(k, 0)

    def seed(self, plan: Plan) -> StepOutcome:
        """The instances of :attr:`seeds` put in their states after initialisation, their outputs read
        again, every instance's inputs set from the outputs as they are then (as at the end of
        :meth:`GenericStepper.initialize`); the outcome, or the failure of a call."""
        t, y = plan.experiment.start, plan.buffers.y
        index, call = 0, "setFMUstate"
        try:
            for m in plan.members:
                if m.name in self.seeds:
                    index, call = m.index, "setFMUstate"
                    m.slave.restore_state(self.seeds[m.name])  # type: ignore[attr-defined]
                    call = "getReal"
                    m.slave.get_outputs(m.outputs)
            for m in plan.members:
                if m.sources is not None:
                    index, call = m.index, "setReal"
                    m.copy_inputs(y)
                    m.slave.set_inputs(m.inputs)
                    call = "getReal"
                    m.slave.get_outputs(m.outputs)
        except Exception as exc:
            return StepOutcome(0, 0, failure=StepFailure(index, call, t, describe(exc)))
        return StepOutcome(0, 0)


def _output_names(plan: Plan) -> tuple[str, ...]:
    """``instance.variable`` of each position of the plan's outputs."""
    return tuple(f"{plan.members[s.member].name}.{s.name}" for s in plan.slots)


def _input_names(plan: Plan) -> tuple[str, ...]:
    """``instance.variable`` of each position of the plan's connected inputs."""
    return tuple(f"{m.name}.{name}" for m in plan.members for name in m.input_names)


def _check_fit(plan: Plan, snapshot: Snapshot) -> None:
    """Refuse a snapshot whose master values or conversions are not those of ``plan``'s run."""
    missing = sorted(set(_output_names(plan)) - set(snapshot.output_names))
    if missing:
        raise SnapshotError(
            f"{snapshot.name}: this run reads {', '.join(missing[:3])}, which the snapshot's run did not "
            "read (record only what it recorded, or less)"
        )
    if sorted(_input_names(plan)) != sorted(snapshot.input_names):
        raise SnapshotError(f"{snapshot.name}: a snapshot of another system (its connected inputs differ)")
    if [dict(c) for c in snapshot.conversions] != [dict(c) for c in plan.conversions]:
        raise SnapshotError(f"{snapshot.name}: a snapshot of another system (its unit conversions differ)")


def _rows_before(plan: Plan, snapshot: Snapshot) -> np.ndarray:
    """The rows ``snapshot``'s run recorded before its time, in the columns of ``plan``'s run (taken by
    name); SnapshotError if this run records a column that the snapshot's run did not."""
    where = {name: i for i, name in enumerate(snapshot.columns)}
    missing = [c for c in plan.recording.columns if c not in where]
    if missing:
        raise SnapshotError(
            f"{snapshot.name}: this run records {', '.join(missing[:3])}, which the snapshot's run did "
            "not record (record only what it recorded, or less)"
        )
    if plan.recording.columns == snapshot.columns:  # the same record: the rows as they are
        return snapshot.table
    return snapshot.table[:, [where[c] for c in plan.recording.columns]]


def _error(plan: Plan, outcome: StepOutcome, stop: StopToken) -> SimulationError | None:
    """The error of a run that ended with ``outcome``; None if it completed."""
    failure = outcome.failure
    if failure is not None:
        if stop.requested:  # a second Ctrl-C stopped that step: say so
            return SimulationInterruptedError(
                f"interrupted by the user during that step ({failure.message})", time=failure.time
            )
        member = plan.members[failure.index]
        return SimulationError(
            failure.message,
            instance=member.name,
            call=failure.call,
            time=failure.time,
            log=list(member.slave.log)[-_LOG_LINES:],
        )
    if outcome.stopped:
        return SimulationInterruptedError(
            "interrupted by the user (the last completed communication point)",
            time=plan.experiment.time(outcome.k),
        )
    return None


def _table(plan: Plan, rows: int) -> np.ndarray:
    """The first ``rows`` recorded rows, assembled from the snapshots."""
    exp, rec, b = plan.experiment, plan.recording, plan.buffers
    data = np.empty((rows, len(rec.columns)))
    data[:, 0] = exp.start + rec.steps[:rows] * exp.step  # = start + k * step
    snapshots = {"before": b.y_before, "after": b.y_after, "input": b.u_rows}
    for group in rec.groups:
        source = snapshots[group.source]
        # runs of consecutive columns from consecutive positions copy as slices, without a temporary
        breaks = np.flatnonzero((np.diff(group.columns) != 1) | (np.diff(group.positions) != 1)) + 1
        for c, p in zip(np.split(group.columns, breaks), np.split(group.positions, breaks), strict=True):
            if c.size:
                data[:, c[0] : c[-1] + 1] = source[:rows, p[0] : p[-1] + 1]
    return data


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


def _teardown(
    started: list[Slave], terminate: bool, pool: SlavePool | None = None, completed: bool = False
) -> tuple[SimulationError | None, list[tuple[Slave, bool]]]:
    """Terminate (if the run did not fail) and free every slave that was set up, except those taken
    from ``pool``: they are listed with whether the pool may keep them (the run ``completed`` and they
    terminated). The error of a failed terminate, and that list."""
    error = None
    back: list[tuple[Slave, bool]] = []
    for slave in started:
        terminated = False
        if terminate:
            try:
                slave.terminate()
                terminated = True
            except Exception as exc:
                error = error or SimulationError(
                    describe(exc),
                    instance=slave.name,
                    call="terminate",
                    log=list(slave.log)[-_LOG_LINES:],
                )
        if pool is not None and pool.lent(slave):
            back.append((slave, completed and terminated))
            continue
        with contextlib.suppress(Exception):
            slave.free()
    return error, back
